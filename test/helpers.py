"""Helpers for the tests (importing no ROS at module level: the core tests use them too)."""

import time
from pathlib import Path

from ehcascade_ros.core.runner import Scenario

CONFIG = Path(__file__).resolve().parents[1] / 'config'
#: the actuator's half stroke [m] (rig sheet: ±51 mm to the end stops)
HALF_STROKE = 0.051
#: the plant's sensors without any imperfection (core.rig.SensorParams: the defaults are the rig
#: sheet's chain), for tests of one imperfection at a time
IDEAL_SENSORS = dict(lvdt_noise=0.0, lvdt_resolution=0.0, lvdt_filter_frequency=0.0,
                     pressure_noise=0.0, pressure_resolution=0.0, pressure_filter_frequency=0.0,
                     measurement_delay=0, ideal_velocity=True)


def velocity_probe(tmp_path):
    """A params file that makes the plant publish its true velocity on /lvdt (its ideal
    velocity sensor), for a test that checks the piston is at rest: a test instrument, the loops
    do not use it (their velocity_source stays the observer)."""
    f = Path(tmp_path) / 'velocity_probe.yaml'
    f.write_text('plant:\n  ros__parameters:\n    ideal_velocity: true\n')
    return f


def controller_files(controller='robust', gains='rate_aware'):
    """The gain set's file and the controller's, layered in that order as demo.yaml does."""
    return [CONFIG / 'gains' / f'{gains}.yaml', CONFIG / 'controllers' / f'{controller}.yaml']


def scenario(name='nominal', controller='robust', gains='rate_aware', extra=(), ideal=False):
    """A scenario of config/ (``name`` layered on the nominal one) with a controller and a gain
    file; ``ideal``: the paper's simulation conditions (scenarios/ideal_sensors.yaml)."""
    files = [CONFIG / 'scenarios' / 'nominal.yaml']
    if name != 'nominal':
        files.append(CONFIG / 'scenarios' / f'{name}.yaml')
    if ideal:
        files.append(CONFIG / 'scenarios' / 'ideal_sensors.yaml')
    files += controller_files(controller, gains) + list(extra)
    return Scenario.from_files(files, name + ('_ideal' if ideal else ''), controller)


def delay_file(tmp_path, d, predict=True, extra=''):
    """A params file setting command_delay d for every node (and predict off in both loops if
    not ``predict``), plus ``extra`` YAML."""
    f = tmp_path / f'delay_{d}_{predict}.yaml'
    text = f'/**:\n  ros__parameters:\n    command_delay: {d}\n'
    if not predict:
        text += ('position_loop:\n  ros__parameters:\n    predict: false\n'
                 'force_loop:\n  ros__parameters:\n    predict: false\n')
    f.write_text(text + extra)
    return f


def interlock_state(g):
    """Subscribe the plant's latched ~/interlock on a Graph's node; returns a dict updated as it
    changes (its values, ``message``, ``level``, and ``t_trip``: when this process first heard
    it tripped [s, monotonic])."""
    from diagnostic_msgs.msg import DiagnosticArray

    from ehcascade_ros.nodes.common import LATCHED_QOS
    state = {}

    def cb(msg):
        st = msg.status[0]
        state.update(level=st.level[0] if isinstance(st.level, bytes) else st.level,
                     message=st.message, **{kv.key: kv.value for kv in st.values})
        if state.get('tripped') == 'True':
            state.setdefault('t_trip', time.monotonic())
    g.node.create_subscription(DiagnosticArray, '/plant/interlock', cb, LATCHED_QOS)
    return state
