# adaptive_robust with the simulation gain set: layer after gains/simulation.yaml and
# controllers/adaptive_robust.yaml. Every value here is from the nominal model
# (design_gain --adaptive; core.gain_design), none fitted to a perturbed scenario:
#  - phi: the smallest multiple of 500 N >= the paper's 3000 N that gives the nominal model's inner
#    loop a gain margin >= 1.3 (the +-30 % bulk modulus of gain_design.Uncertainty, which scales the
#    inner loop's gain and which no estimate adapts). Measured (design_gain --adaptive): with
#    phi = 3000 N the current limit-cycles at ~220 Hz once K is raised by 1.2x.
#  - the adaptation gains: lambda_a = sqrt(k_p/m_p)/15, core.gain_design.adaptation_gains.
position_loop:
  ros__parameters:
    friction_adaptation_rate: 1.075     # 1/(N m)
force_loop:
  ros__parameters:
    phi: 3500.0                         # N
    valve_gain_adaptation_rate: 3.343e-9  # 1/N^2
