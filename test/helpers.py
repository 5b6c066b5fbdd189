"""Helpers for the tests (importing no ROS at module level: the core tests use them too)."""

import os
import signal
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


class Watch:
    """rclpy in this process with a Collector of /diagnostics and /scenario_complete, on the rig's
    private domain: ``with Watch(ws_env, 'name') as w: ...``."""

    def __init__(self, ws_env, name):
        self.env, self.name = ws_env, name

    def __enter__(self):
        import rclpy
        from rclpy.experimental import EventsExecutor
        os.environ['ROS_DOMAIN_ID'] = self.env['ROS_DOMAIN_ID']
        rclpy.init()
        from ehcascade_ros.tools.graph import Collector
        self.col = Collector(self.name, subscribe_samples=False)
        self.node = self.col.node
        self.ex = EventsExecutor()
        self.ex.add_node(self.node)
        return self

    def spin_until(self, cond, timeout, proc=None) -> bool:
        """Spin until cond() (or timeout [s], or ``proc`` exited)."""
        t0 = time.monotonic()
        while not cond() and time.monotonic() - t0 < timeout and (proc is None or
                                                                 proc.poll() is None):
            self.ex.spin_once(timeout_sec=0.05)
        return cond()

    def plant_running(self, proc, samples: int = 2000) -> None:
        """Wait until the plant's /diagnostics report ``samples`` done (2000: 1 s at 2 kHz)."""
        assert self.spin_until(lambda: self.col.plant_samples() >= samples, 60, proc), \
            finish(proc)

    def __exit__(self, *exc):
        import rclpy
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown()
        return False


def finish(p, timeout=60):
    """What a process started with a pipe printed, once it exited (killed after ``timeout`` s)."""
    try:
        out, _ = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    return out
