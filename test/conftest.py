"""Shared fixtures. Any test that starts ROS nodes gets a private DDS domain on loopback only."""

import os
import random
from pathlib import Path

import pytest

# DDS stays on this machine, and parallel runs do not see each other: set before any rclpy import.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(100, 200)))


@pytest.fixture(scope='module')
def ws_env():
    """The built workspace's environment (install/, or $EHCASCADE_INSTALL) on this run's
    private domain, for the tests that start the installed executables."""
    from ehcascade_ros.graph import private_dds_env, workspace_env
    install = Path(os.environ.get('EHCASCADE_INSTALL', Path(__file__).resolve().parents[1] /
                                  'install'))
    if not (install / 'setup.bash').is_file():
        pytest.fail(f'no colcon workspace at {install}: run `make install` (make test does)')
    return private_dds_env(workspace_env(install), int(os.environ['ROS_DOMAIN_ID']))
