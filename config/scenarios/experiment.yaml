# Scenario "experiment" (paper Fig 5): the paper's rig, where the hydraulic power supply reaches the
# valve through 3.048 m of SAE 100R2 hose to a manifold with supply and return accumulators, and
# another 3.048 m of hose to the valve. The valve sees the line pressures at its ports; the
# controller keeps its constant nominal p_S. Transducer filters and a one-sample measurement delay
# as on a real rig (ESTIMATES: the paper names "feedback signal filters" without values).
# Layer after scenarios/nominal.yaml, with gains/experiment.yaml.
plant:
  ros__parameters:
    supply_lines: true
    accumulator_location: manifold
    lvdt_filter_frequency: 1000.0       # Hz, estimate
    pressure_filter_frequency: 1000.0   # Hz, estimate
    measurement_delay: 1                # control periods (0.5 ms), estimate
