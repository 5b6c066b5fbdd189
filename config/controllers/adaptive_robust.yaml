# Adaptive robust cascade (not in the paper): the robust cascade (eqs 16-17, 20) plus
#  - the valve step (V1): a lead through the servovalve spool model (valve_frequency, valve_damping
#    of the rig sheet), fed with the desired acceleration;
#  - on-line estimates, projected onto known bounds, of the friction scale (A1-A3, outer loop) and
#    of the valve gain scale C_v*sqrt(p_S - p_R) (V2, inner loop); their rates come from the
#    rate-aware design (core.gain_design.design_gains) unless a gain file sets them;
#  - the friction compensation smoothed over 10 mm/s (2 mm/s elsewhere): the current no longer rings
#    at each velocity reversal (current_roughness_a; the manual, doc/demo.md).
# With valve_step, valve_gain_adaptation and friction_adaptation false it is the robust cascade.
position_loop:
  ros__parameters:
    mode: cascade
    friction_adaptation: true
    acceleration_output: desired
    friction_smoothing_velocity: 0.01   # m/s (the estimate's smoothing, a design choice)
force_loop:
  ros__parameters:
    mode: sliding
    phi: 3500.0                         # N
    valve_step: true
    valve_gain_adaptation: true
