"""The package's commands (``ros2 run ehcascade_ros <name>``, ``python -m ehcascade_ros.tools.<name>``):
the main job (``demo``), the graph as separate processes (``graph``, the harness the demo and the
tests start nodes with), ``report``, ``regress``, ``sweep`` with its studies and report,
``design_gain``, ``docs`` (the manual's parameter tables) and ``hil`` (the UDP rig's server). The
library they use: ``core/``, ``nodes/``, ``recording/``, ``hardware/``."""
