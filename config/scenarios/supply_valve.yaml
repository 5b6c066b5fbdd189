# Scenario "supply_valve" (paper Fig 7): the supply pressure at the valve is 20 % below the 21 MPa
# the controller assumes, and the servovalve is slower (corner 200 Hz instead of 240 Hz).
# Everything else as scenarios/nominal.yaml; layer this file after it.
plant:
  ros__parameters:
    p_S: 16.8e+6                  # Pa
    valve_frequency: 200.0        # Hz
