# Industrial baseline: PIDF position control with delta-P stabilization and velocity feed-forward,
# driving the valve directly (the force loop is idle). Gains: the tuning rule in ehcascade_ros/core/pidf.py.
position_loop:
  ros__parameters:
    mode: pidf
