# Scenario "experiment" (paper Fig 5): the paper's rig, where the hydraulic power supply reaches the
# valve through 3.048 m of SAE 100R2 hose to a manifold with supply and return accumulators, and
# another 3.048 m of hose to the valve. The valve sees the line pressures at its ports; the
# controller keeps its constant nominal p_S. The sensors are the rig's default chain (transducer
# filters, a one-period acquisition delay, noise and resolution: core/rig.py, ESTIMATES).
# Layer after scenarios/nominal.yaml, with a gain file: gains/rate_aware.yaml (designed for the rate
# and the delay), or gains/experiment.yaml for the paper's Fig 5 gains.
plant:
  ros__parameters:
    supply_lines: true
    accumulator_location: manifold
