"""Hardware components loaded by name: the interface, the loader, and a component written here,
outside the package (a made-up rig), run by the composed rig and by the separate graph's plant
node with no change to the package: once as ``module:Class``, once through an entry point of a
throw-away distribution."""

import os
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pytest

from ehcascade_ros.core.hardware import (ENTRY_POINT_GROUP, HardwareInfo, SimulatedRig,
                                         load_hardware, make_hardware, parse_hardware_parameters)
from ehcascade_ros.core.spec import ParamError
from ehcascade_ros.tools.graph import Graph, find_executable

from helpers import CONFIG, controller_files

REPO = Path(__file__).resolve().parents[1]
INSTALL = Path(os.environ.get('EHCASCADE_INSTALL', REPO / 'install'))

#: the made-up rig: the piston moves at gain x current (an ideal valve into a loadless piston),
#: the chambers at constant pressures; the default gain is the default simulated rig's no-load
#: flow gain near mid-stroke (22.5 m/s per A, measured on it at 2 mA)
PLUGIN = textwrap.dedent('''\
    """A made-up rig: the piston moves at gain x current; chambers at constant pressures."""
    import math

    from ehcascade_ros.core.hardware import Hardware
    from ehcascade_ros.core.sensors import Measurement


    class FlowIntegrator(Hardware):
        def configure(self, info):
            self.info = info
            self.gain = info.parameter('gain', 22.5, float)      # [m/s per A]
            self.x = info.parameter('x0', 0.0, float)            # [m]
            self.T = info.period
            self.activated = False

        def activate(self):
            self.activated = True

        def read(self):
            if not self.activated:
                raise RuntimeError('read before activate')
            return Measurement(self.x, 60e5, 40e5, math.nan)

        def write(self, current):
            self.x += self.gain * current * self.T
    ''')


def _plugin(tmp_path, distribution=True) -> Path:
    """The made-up rig's module in a folder of its own; with ``distribution``, beside it the
    metadata of a throw-away distribution that registers it as ``flow_integrator``."""
    root = tmp_path / 'plugin'
    root.mkdir()
    (root / 'flowrig_test.py').write_text(PLUGIN)
    if distribution:
        dist = root / 'flowrig_test-0.0.dist-info'
        dist.mkdir()
        (dist / 'METADATA').write_text('Metadata-Version: 2.1\nName: flowrig-test\nVersion: 0.0\n')
        (dist / 'entry_points.txt').write_text(
            f'[{ENTRY_POINT_GROUP}]\nflow_integrator = flowrig_test:FlowIntegrator\n')
    return root


# --- the core, without ROS --------------------------------------------------------------------
def test_hardware_parameters_parse_and_bad_ones_are_named():
    assert parse_hardware_parameters(['address:=127.0.0.1:50320', ' timeout := 0.2 ']) == \
        {'address': '127.0.0.1:50320', 'timeout': '0.2'}
    assert parse_hardware_parameters(['none']) == {}
    for bad, name in ((['address=1'], 'address=1'), ([':=3'], ':=3'), (['a:=1', 'a:=2'], 'a')):
        with pytest.raises(ParamError, match=name):
            parse_hardware_parameters(bad)
    info = HardwareInfo('x', 2000.0, True, {'gain': 'fast'})
    with pytest.raises(ParamError, match="gain:='fast'"):
        info.parameter('gain', 1.0, float)
    with pytest.raises(ParamError, match='needs address'):
        info.parameter('address')


def test_components_load_by_module_and_class_and_by_entry_point(tmp_path, monkeypatch):
    root = _plugin(tmp_path)
    monkeypatch.syspath_prepend(str(root))
    by_name = load_hardware('flowrig_test:FlowIntegrator')
    assert by_name.__name__ == 'FlowIntegrator'
    assert load_hardware('flow_integrator') is by_name        # the distribution's entry point
    hw = make_hardware(HardwareInfo('flow_integrator', 1000.0, True, {'gain': '2.0'}))
    hw.activate()
    hw.write(0.5)                                            # 2 m/s/A x 0.5 A x 1 ms
    assert hw.read().position == 2.0 * 0.5 * 1e-3 and hw.lead == 0 and not hw.paced
    for name, what in (('no_such_rig', 'no such component'), ('flowrig_test:Nope', 'has no Nope'),
                       ('no_module_here:X', 'cannot import'), ('math:pi', 'not a component')):
        with pytest.raises(ParamError, match=what):
            load_hardware(name)


def test_the_simulated_rig_takes_no_hardware_parameters():
    with pytest.raises(ParamError, match='takes no hardware_parameters'):
        SimulatedRig().configure(HardwareInfo('sim', 2000.0, True, {'gain': '1'}))


# --- through the real processes ---------------------------------------------------------------
def _files(tmp_path, hardware, duration=0.3):
    f = tmp_path / 'hw.yaml'
    f.write_text(f'plant:\n  ros__parameters:\n    duration: {duration}\n'
                 f'    hardware: {hardware}\n'
                 f"    hardware_parameters: ['gain:=22.5']\n"
                 '/**:\n  ros__parameters:\n    command_delay: 1\n')
    return [CONFIG / 'scenarios' / 'nominal.yaml'] + controller_files('pidf') + [f]


def _check_made_up_rig_ran(path, samples):
    """The recording is the made-up rig's: each LVDT reading is the last plus gain x T x what
    the valve got over the period (the integrator, to rounding), and the loop followed it."""
    from ehcascade_ros.recording.run import load_run
    run = load_run(path)
    x, valve = run.series['x_meas'], run.series['valve_command']
    assert len(x) == samples and np.isfinite(valve).all()
    step = 22.5 * valve[:-1] / 2000.0
    # x + step computed in doubles, recorded in doubles: equal to the rounding of the sum
    assert np.allclose(np.diff(x), step, rtol=0, atol=4 * np.finfo(float).eps * 0.02)
    assert np.abs(valve).max() > 0.0                  # (it moved: the check is not 0 = 0)
    assert 'x_true' not in run.series or not np.isfinite(run.series['x_true']).any()
    err = run.series['x_d'] - x if 'x_d' in run.series else None
    assert err is None or np.nanmax(np.abs(err)) < 5e-3        # (no trip: below the limit)
    return run


def test_a_component_outside_the_package_runs_in_the_composed_rig(tmp_path, ws_env):
    env = dict(ws_env, PYTHONPATH=f'{_plugin(tmp_path, distribution=False)}:'
                                  f'{ws_env.get("PYTHONPATH", "")}')
    out = tmp_path / 'rig.mcap'
    args = [find_executable(env, 'rig'), '--record', str(out), '--ros-args'] + sum(
        (['--params-file', str(f)] for f in _files(tmp_path, 'flowrig_test:FlowIntegrator')), [])
    p = subprocess.run(args, env=env, capture_output=True, text=True, timeout=120,
                       start_new_session=True)
    assert p.returncode == 0, p.stderr
    _check_made_up_rig_ran(out, 600)


def test_a_component_of_another_distribution_runs_in_the_separate_graph(tmp_path, ws_env):
    root = _plugin(tmp_path)
    out = tmp_path / 'graph.mcap'
    g = Graph(_files(tmp_path, 'flow_integrator'), install_dir=INSTALL, log_dir=tmp_path / 'logs',
              record=out, collect=False)
    g.env['PYTHONPATH'] = f'{root}:{g.env.get("PYTHONPATH", "")}'
    with g:
        g.start(120)
        assert g.spin_until(lambda: g.collector.completed, 120), g.logs
        g.spin_until(g.collector.plant_finished, 10.0)
    assert all(c == 0 for c in g.exit_codes.values()), g.logs
    _check_made_up_rig_ran(out, 600)
