# Industrial baseline: PIDF position control with delta-P stabilization and velocity feed-forward,
# driving the valve directly (the force loop is idle). Gains: the tuning rule in ehcascade_ros/core/pidf.py.
position_loop:
  ros__parameters:
    mode: pidf
recorder:
  ros__parameters:
    # no force loop in this graph: the recorder is ready once these have publishers
    wait_for_topics: ['/lvdt', '/pressure/bottom', '/pressure/top', '/reference',
                      '/servovalve_current', '/position_loop/state']
