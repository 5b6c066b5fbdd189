# Gains designed at start-up for the control rate, the latency and the model (core/gain_design.py,
# the manual's "Gains for the rate and the delay"): each loop computes its gains from its own
# control_rate, command_delay, measurement_delay and estimates when it starts, logs them, and the
# recorder records them with the node's parameters. This is the default (gain_design rate_aware);
# this file only says so. A gain set here or with -p is kept as given (the log says what the
# design would have given): write `gain_design: fixed` to take every gain as given.
#   position_loop: k_p, k_v (the cascade), pidf_P, pidf_I, pidf_F, pidf_k_dp (the PIDF's rule),
#                  friction_adaptation_rate (adaptive_robust)
#   force_loop:    k_o, K = k_o * phi, valve_gain_adaptation_rate (adaptive_robust)
position_loop:
  ros__parameters:
    gain_design: rate_aware
force_loop:
  ros__parameters:
    gain_design: rate_aware
