# Ideal-sensor comparison (the paper's simulation conditions, Figs 6 and 7), NOT the rig as built:
# the controllers get the plant's true velocity from an ideal velocity sensor, and the LVDT and the
# transducers read the truth with no noise, quantization, filter or delay, which the controllers
# are told. Layer it after a scenario; a run on it carries "ideal" in its name (make demo's
# *_ideal runs). The rig has no velocity sensor: every other run uses the measured sensors.
plant:
  ros__parameters:
    ideal_velocity: true
    lvdt_noise: 0.0
    lvdt_resolution: 0.0
    lvdt_filter_frequency: 0.0
    pressure_noise: 0.0
    pressure_resolution: 0.0
    pressure_filter_frequency: 0.0
    measurement_delay: 0
position_loop:
  ros__parameters:
    velocity_source: ideal
    lvdt_noise: 0.0
    lvdt_resolution: 0.0
    lvdt_filter_frequency: 0.0
    pressure_noise: 0.0
    pressure_resolution: 0.0
    pressure_filter_frequency: 0.0
    measurement_delay: 0
force_loop:
  ros__parameters:
    lvdt_noise: 0.0
    lvdt_resolution: 0.0
    lvdt_filter_frequency: 0.0
    pressure_noise: 0.0
    pressure_resolution: 0.0
    pressure_filter_frequency: 0.0
    measurement_delay: 0
