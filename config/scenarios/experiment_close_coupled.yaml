# Scenario "experiment_close_coupled": as "experiment", but the accumulators sit at the valve ports
# (close-coupled), which the paper's reference [25] shows is where they remove the port transients.
plant:
  ros__parameters:
    supply_lines: true
    accumulator_location: valve
    lvdt_filter_frequency: 1000.0       # Hz, estimate
    pressure_filter_frequency: 1000.0   # Hz, estimate
    measurement_delay: 1                # control periods (0.5 ms), estimate
