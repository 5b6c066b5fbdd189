"""Hardware components beyond the simulated rig (:mod:`ehcascade_ros.core.hardware`):
``udp``, a rig reached over UDP (:mod:`.udp`)."""
