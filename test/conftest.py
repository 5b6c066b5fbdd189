"""Shared fixtures. Any test that starts ROS nodes gets a private DDS domain on loopback only."""

import os
import random

# DDS stays on this machine, and parallel runs do not see each other: set before any rclpy import.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(100, 200)))
