# Scenario "experiment_close_coupled": as "experiment", but the accumulators sit at the valve ports
# (close-coupled), which the paper's reference [25] shows is where they remove the port transients.
plant:
  ros__parameters:
    supply_lines: true
    accumulator_location: valve
