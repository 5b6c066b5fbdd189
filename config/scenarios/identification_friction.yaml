# Scenario "identification_friction": a slow sine for the friction law's low speeds (the
# Stribeck hump near v_s, ESTIMATE 5 mm/s on the default rig): 10 mm at 0.25 Hz (at most
# 16 mm/s), two periods. Layer after scenarios/identification.yaml (it replaces its reference); give both
# recordings to `identify`.
plant:
  ros__parameters:
    duration: 8.0               # s
reference:
  ros__parameters:
    kind: sine
    amplitude: 0.010            # m
    frequency: 0.25             # Hz
    ramp_time: 0.5              # s
