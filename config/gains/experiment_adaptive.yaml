# adaptive_robust with the experiment gain set: layer after gains/experiment.yaml and
# controllers/adaptive_robust.yaml. From the nominal model (design_gain --adaptive), as in
# simulation_adaptive.yaml: the paper's phi = 5000 N already gives a gain margin > 2, so it stays.
position_loop:
  ros__parameters:
    friction_adaptation_rate: 0.1605    # 1/(N m)
force_loop:
  ros__parameters:
    valve_gain_adaptation_rate: 1.222e-9  # 1/N^2
