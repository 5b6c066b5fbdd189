"""Fault injection on the real graph (separate processes, real DDS on loopback; conftest keeps DDS
on this machine in a private domain): a node killed, commands delayed, NaN and out-of-range
messages and parameters, a full output disk, bad MCAP files. Each case checks the trip reason,
that the actuator came to rest inside the stroke, and that the recording up to the fault is
readable."""

import math
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from ehcascade_ros.tools.graph import Graph, find_executable
from ehcascade_ros.recording.mcapio import TruncatedRecording, read_messages

from helpers import CONFIG, HALF_STROKE, interlock_state, velocity_probe

REPO = Path(__file__).resolve().parents[1]
INSTALL = Path(os.environ.get('EHCASCADE_INSTALL', REPO / 'install'))


def _files(tmp, extra='', controller='robust', ideal=False):
    """The nominal rig with the paper's simulation gains and ``extra`` YAML, its true velocity
    on /lvdt for the at-rest checks; ``ideal``: on ideal sensors (scenarios/ideal_sensors.yaml),
    for the real-time runs at 125 Hz, where the cascade does not hold on the rig's sensors (the
    oil column's ~150 Hz is above the Nyquist frequency): those tests are of the fault path."""
    f = Path(tmp) / 'fault.yaml'
    f.write_text(extra)
    return ([CONFIG / 'scenarios' / 'nominal.yaml']
            + ([CONFIG / 'scenarios' / 'ideal_sensors.yaml'] if ideal else [])
            + [CONFIG / 'gains' / 'simulation.yaml', CONFIG / 'controllers' / f'{controller}.yaml',
               velocity_probe(tmp), f])


def _trigger(g, service):
    from std_srvs.srv import Trigger
    cli = g.node.create_client(Trigger, service)
    assert g.spin_until(cli.service_is_ready, 30, stop_on_death=False)
    fut = cli.call_async(Trigger.Request())
    assert g.spin_until(fut.done, 30, stop_on_death=False)
    return fut.result()


def _reset_once_answered(g, col, timeout=30.0):
    """Call ~/reset_interlock; while it is refused because the plant has heard no answer since
    the trip ('controller silent'), call it again at the next answer this test hears (the plant
    may hear it after this test does), for ``timeout`` s at most. Returns the last response."""
    t_end = time.monotonic() + timeout
    while True:
        res = _trigger(g, '/plant/reset_interlock')
        if res.success or 'controller silent' not in res.message or time.monotonic() > t_end:
            return res
        n = len(col.data['current'])
        g.spin_until(lambda: len(col.data['current']) > n, 5)


def _at_rest_inside_stroke(series, seconds=0.05, period=5e-4):
    n = int(seconds / period)
    x, v = series['x_meas'][-n:], series['v_meas'][-n:]
    assert np.all(np.abs(x) < HALF_STROKE), 'outside the stroke'
    assert np.max(np.abs(v)) < 1e-3, f'still moving: |v| up to {np.max(np.abs(v))} m/s'


def test_a_node_that_dies_in_lockstep_trips_the_plant_naming_the_silent_topic(tmp_path):
    files = _files(tmp_path, 'plant:\n  ros__parameters:\n    duration: 30.0\n'
                             '    command_timeout: 1.0\n')
    path = tmp_path / 'dead.mcap'
    with Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', record=path) as g:
        g.start()
        col = g.collector
        assert g.spin_until(lambda: len(col.data['lvdt']) > 600, 60)
        os.killpg(g.procs['force_loop'].proc.pid, signal.SIGKILL)
        t_kill = time.monotonic()
        assert g.spin_until(lambda: col.completed, 30, stop_on_death=False)
        waited = time.monotonic() - t_kill
        # its final counters out (the recorder, stopped last, records them and every sample)
        assert g.spin_until(col.plant_finished, 30, stop_on_death=False), col.diagnostics
        # the recorder is not in the loop and can lag (a clean clone recorded 'armed' as the
        # plant's last word): its /diagnostics say when its file holds the plant's final counters
        # and every sample they count (the Graph waits for it before it stops the nodes too)
        assert g.spin_until(g.recorder_has_the_run, 30, stop_on_death=False), \
            col.diagnostics.get('recorder')
    codes = dict(g.exit_codes)
    assert codes.pop('force_loop') == -signal.SIGKILL
    assert all(c == 0 for c in codes.values()), (codes, g.logs)
    assert 1.0 <= waited < 10.0                  # bounded wait: command_timeout, then 0.5 s held
    from ehcascade_ros.recording.run import load_run
    run = load_run(path)
    reason = run.diagnostics['plant']['interlock']
    assert 'no /servovalve_current answer' in reason and 'silent topic: /servovalve_current' in reason
    assert not run.info.truncated
    _at_rest_inside_stroke(run.series)
    # the samples after the trip are recorded too: the plant ran on, valve at null, for 0.5 s
    assert len(run.series['t']) >= 600 + 900


def test_delayed_commands_in_real_time_trip_and_reset_restores_operation(tmp_path):
    """The force loop is suspended (SIGSTOP) in real time: no fresh command for
    stale_command_periods trips the plant; once it runs again (SIGCONT) the reset service puts the
    rig back in operation. A constant reference, so that no following error blocks the reset.

    At 125 Hz: at 250 Hz four Python nodes and this test's subscriber took all the CPU this VM
    got (measured over 10 s: 0.11 of 2 cores idle, 0.68 stolen by the host) and answered 145 of
    the 250 samples a second; a failed run stayed 10-1000 periods behind for the 30 s after
    SIGCONT. At 125 Hz all 125 are answered with 0.77 cores idle. Gains for that rate (K/Phi = 100 1/s, K/Phi·T = 0.8; k_p 1e5 N/m, k_v 3000
    N·s/m), chosen in-process among 36 sets as the one regulating within 1.4 mm at a command delay
    of 0, 1 and 2 periods (a late command is held, like a delay). The following-error limit is
    20 mm here (5 mm default): at this rate the regulation drifts by mm over seconds on a held
    command, and this test is about the staleness trip; the following-error trip is tested in
    test_interlock.py and test_limits_trip_with_their_reason."""
    extra = ('/**:\n  ros__parameters:\n    use_sim_time: false\n    control_rate: 125.0\n'
             'plant:\n  ros__parameters:\n    mode: realtime\n    duration: 0.0\n'
             '    stale_command_periods: 50\n    trip_end_after: 0.0\n'
             '    position_error_limit: 0.02\n'
             'reference:\n  ros__parameters:\n    kind: constant\n'
             'force_loop:\n  ros__parameters:\n    K: 5.0e+5\n    phi: 5000.0\n'
             'position_loop:\n  ros__parameters:\n    k_p: 1.0e+5\n    k_v: 3000.0\n')
    files = _files(tmp_path, extra, ideal=True)
    with Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs') as g:
        state = interlock_state(g)
        g.start()
        col = g.collector
        assert g.spin_until(lambda: len(col.data['current']) > 200, 60)
        # a stall of the loaded machine longer than the 50 periods (0.4 s) can trip the plant
        # before this test stops the loop (clean clones, more than once in a row at 250 Hz): the
        # same reset brings it back, as often as that happens within 60 s
        t_end = time.monotonic() + 60
        while state.get('tripped') == 'True' and time.monotonic() < t_end:
            assert state['message'].startswith('no fresh /servovalve_current for 50 periods'), \
                state
            res = _reset_once_answered(g, col)
            assert res.success, res.message
            # the loop's condition looks again: armed, or tripped anew meanwhile
            g.spin_until(lambda: state.get('tripped') == 'False', 2)
        assert state['message'] == 'armed', state
        os.killpg(g.procs['force_loop'].proc.pid, signal.SIGSTOP)
        assert g.spin_until(lambda: state.get('tripped') == 'True', 10)
        assert 'no fresh /servovalve_current for 50 periods' in state['message']
        refused = _trigger(g, '/plant/reset_interlock')
        assert not refused.success                       # the controller is still silent
        n_stopped = len(col.data['current'])
        os.killpg(g.procs['force_loop'].proc.pid, signal.SIGCONT)
        # the force loop first works through the samples queued while it was stopped (it skips
        # the stale ones); wait for its answers to flow again, then reset. The plant may hear an
        # answer after this test's subscriber does: a refusal for a silent controller is retried
        # at the next answer heard (bounded).
        assert g.spin_until(lambda: len(col.data['current']) > n_stopped, 30)
        # caught up, not a first answer: the queued samples come interleaved with fresh ones (the
        # plant's writer re-sends its history after SIGCONT), and a reset between two bursts of
        # old samples was seen tripping again 50 periods later. Wait until the newest answer is
        # within 10 periods of the newest sample, and stayed so over 100 new answers heard
        period_ns = 8_000_000
        streak = [0, len(col.data['current'])]

        def caught_up():
            if len(col.data['current']) == streak[1]:
                return False
            streak[1] = len(col.data['current'])
            near = max(col.data['lvdt']) - max(col.data['current']) <= 10 * period_ns
            streak[0] = streak[0] + 1 if near else 0
            return streak[0] >= 100
        assert g.spin_until(caught_up, 30), streak
        res = _reset_once_answered(g, col)
        assert res.success, res.message
        # (the latched state may go armed and trip again in one spin on a loaded machine: the
        # reason is checked at the end)
        n = len(col.data['current'])
        assert g.spin_until(lambda: len(col.data['current']) > n + 150, 30)   # commands flow again
        # armed still, unless another stall of the loaded machine tripped it again, rightly: no
        # command for 0.4 s; any other reason fails
        assert state.get('tripped') == 'False' or state['message'].startswith(
            'no fresh /servovalve_current for 50 periods'), state
    assert all(c == 0 for c in g.exit_codes.values()), g.logs


def test_a_nan_command_trips_and_never_reaches_the_valve(tmp_path):
    """The plant alone, with this test as its controller: a NaN current at sample 200 trips it."""
    from sensor_msgs.msg import FluidPressure, JointState

    from ehcascade_ros.nodes.common import CURRENT, LVDT, PRESSURE_B, PRESSURE_T, SAMPLE_QOS
    files = _files(tmp_path, 'plant:\n  ros__parameters:\n    duration: 5.0\n')
    with Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', nodes=('plant',),
               collect=False) as g:
        state = interlock_state(g)
        pub = g.node.create_publisher(JointState, CURRENT, SAMPLE_QOS)
        seen = []

        def answer(msg):
            seen.append(msg)
            cmd = JointState()
            cmd.header.stamp = msg.header.stamp
            cmd.name = ['servovalve']
            cmd.effort = [math.nan if len(seen) == 200 else 0.0]
            pub.publish(cmd)
        g.node.create_subscription(JointState, LVDT, answer, SAMPLE_QOS)
        for topic in (PRESSURE_B, PRESSURE_T):      # the plant starts once its topics have peers
            g.node.create_subscription(FluidPressure, topic, lambda m: None, SAMPLE_QOS)
        g.start()
        assert g.spin_until(lambda: state.get('tripped') == 'True', 60)
        assert 'non-finite servovalve current command' in state['message']
        assert g.spin_until(lambda: g.collector.completed, 30)
        # every sample the plant published heard (its final count), the ones after the trip too
        assert g.spin_until(lambda: g.collector.plant_finished()
                            and len(seen) >= g.collector.plant_samples(), 30), \
            (len(seen), g.collector.diagnostics.get('plant'))
    assert g.exit_codes['plant'] == 0
    x = np.array([m.position[0] for m in seen])
    v = np.array([m.velocity[0] for m in seen])
    assert np.all(np.abs(x) < HALF_STROKE) and np.max(np.abs(v[-100:])) < 1e-3


def test_limits_trip_with_their_reason(tmp_path):
    """A reference beyond the position limit; a chamber-pressure limit below what the run needs;
    a following-error limit tighter than the perturbed run's error. Each trips with its reason,
    which ends with the exact parameter tag (a bare 'position' would also match the
    following-error limit's '(position_error_limit)')."""
    cases = [
        ('reference:\n  ros__parameters:\n    kind: step\n    amplitude: 0.05\n    step_time: 0.02\n'
         '    rise_time: 0.05\nplant:\n  ros__parameters:\n    position_error_limit: 0.05\n',
         '(position_limit)'),
        ('plant:\n  ros__parameters:\n    pressure_max: 1.08e+7\n', '(pressure_max)'),
        ('plant:\n  ros__parameters:\n    position_error_limit: 1.0e-4\n',
         '(position_error_limit)'),
    ]
    for i, (extra, what) in enumerate(cases):
        d = tmp_path / str(i)
        d.mkdir()
        with Graph(_files(d, extra), install_dir=INSTALL, log_dir=d / 'logs') as g:
            state = interlock_state(g)
            g.start()
            assert g.spin_until(lambda: g.collector.completed, 120)
            assert g.spin_until(lambda: state.get('tripped') == 'True', 30), (what, state)
            g.drain()
        assert state.get('tripped') == 'True' and state['message'].endswith(what), (what, state)
        assert all(c == 0 for c in g.exit_codes.values()), g.logs
        _at_rest_inside_stroke(g.collector.series())


def test_emergency_stop_and_reset_in_lockstep(tmp_path):
    extra = ('plant:\n  ros__parameters:\n    duration: 3.0\n    trip_end_after: 0.0\n'
             'reference:\n  ros__parameters:\n    kind: constant\n')
    with Graph(_files(tmp_path, extra), install_dir=INSTALL, log_dir=tmp_path / 'logs') as g:
        state = interlock_state(g)
        g.start()
        col = g.collector
        assert g.spin_until(lambda: len(col.data['lvdt']) > 300, 60)
        res = _trigger(g, '/plant/emergency_stop')
        assert res.success and 'emergency stop' in res.message
        assert g.spin_until(lambda: state.get('tripped') == 'True', 10)
        # the loops go on answering the samples the tripped plant publishes on the wall clock;
        # the reset needs one of those answers (else 'controller silent'): wait for the event,
        # not a fixed time (0.5 s was seen too short on a loaded machine)
        n = len(col.data['current'])
        assert g.spin_until(lambda: len(col.data['current']) > n, 30)
        res = _reset_once_answered(g, col)
        assert res.success, res.message
        assert g.spin_until(lambda: col.completed, 120)   # lockstep resumed and finished
        assert g.spin_until(col.plant_finished, 10), col.diagnostics.get('plant')   # final counters
        g.drain()
    assert all(c == 0 for c in g.exit_codes.values()), g.logs
    # lockstep resumed after the reset and ran the scenario to its last sample (3 s at 2 kHz). Not
    # a count of what this test's collector heard: while tripped the plant ticks at the wall-clock
    # control rate, and a collector on a loaded machine can fall more than the keep-last 1000
    # history behind and lose samples (seen in CI: 5388 of 6000), which says nothing of the graph.
    assert int(col.diagnostics['plant']['sample']) == 6000, col.diagnostics['plant']
    assert max(col.data['lvdt']) == 5999 * 500_000


def test_nan_and_out_of_range_sensor_messages_are_refused_by_the_loop(tmp_path):
    """The force loop alone, fed by this test (both transducers, the desired force, the position
    loop's state with its motion estimate): the samples with a NaN position, a negative absolute
    pressure and a position outside the stroke get no answer and are counted; the others are
    answered exactly as the core force loop answers the good samples alone (it never saw the bad)."""
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import FluidPressure, JointState

    from ehcascade_ros.core.force_loop import ForceLoop
    from ehcascade_ros.core.runner import Scenario
    from ehcascade_ros.nodes.common import (CURRENT, DESIRED_FORCE, POSITION_STATE, PRESSURE_B,
                                            PRESSURE_T, SAMPLE_QOS, to_time)
    from ehcascade_ros.nodes.position_loop import STATE_NAMES
    files = _files(tmp_path)
    bad = {50: ('x', math.nan), 60: ('p_b', -1000.0), 70: ('x', 0.3)}
    with Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', nodes=('force_loop',),
               collect=False) as g:
        pubs = dict(pos=g.node.create_publisher(JointState, POSITION_STATE, SAMPLE_QOS),
                    p_b=g.node.create_publisher(FluidPressure, PRESSURE_B, SAMPLE_QOS),
                    p_t=g.node.create_publisher(FluidPressure, PRESSURE_T, SAMPLE_QOS),
                    f=g.node.create_publisher(Vector3Stamped, DESIRED_FORCE, SAMPLE_QOS))
        answers = {}
        g.node.create_subscription(JointState, CURRENT, lambda m: answers.__setitem__(
            m.header.stamp.nanosec + m.header.stamp.sec * 10**9, m.effort[0]), SAMPLE_QOS)
        diags = []
        from diagnostic_msgs.msg import DiagnosticArray
        g.node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
        assert g.spin_until(lambda: all(p.get_subscription_count() for p in pubs.values()), 30)
        # matching is pairwise: the force loop's answers reach this test once its writer has
        # matched this subscription (its once-a-second /diagnostics say so); what this test sends
        # is reliable and kept (depth 1000), so it reaches the loop once both sides have matched

        def loop_says(**want):
            for d in reversed(diags):
                for st in d.status:
                    if st.name == '/force_loop':
                        values = {kv.key: kv.value for kv in st.values}
                        return all(values.get(k) == v for k, v in want.items())
            return False
        assert g.spin_until(lambda: any(
            kv.key == f'subscribers /{CURRENT}' and int(kv.value) >= 1
            for d in diags for st in d.status if st.name == '/force_loop' for kv in st.values), 30), \
            [(st.name, [(kv.key, kv.value) for kv in st.values]) for d in diags[-2:] for st in d.status]
        inputs = []
        for k in range(100):
            t = to_time(k * 500_000)
            x, pb, pt = 1e-4 * math.sin(k / 10), 10.7e6 + 1e3 * k, 10.3e6
            kind, val = bad.get(k, (None, None))
            x = val if kind == 'x' else x
            pb = val if kind == 'p_b' else pb
            v, a = 0.01 * math.cos(k / 10), -1e-3 * math.sin(k / 10)
            state = dict.fromkeys(STATE_NAMES, 0.0)
            state.update(position_estimate=x, velocity=v, acceleration_estimate=a,
                         acceleration_ahead=a)
            js = JointState(name=STATE_NAMES, position=[state[n] for n in STATE_NAMES])
            js.header.stamp = t
            pubs['pos'].publish(js)
            fp = FluidPressure(fluid_pressure=pb)
            fp.header.stamp = t
            pubs['p_b'].publish(fp)
            fp = FluidPressure(fluid_pressure=pt)
            fp.header.stamp = t
            pubs['p_t'].publish(fp)
            f = Vector3Stamped()
            f.header.stamp = t
            f.vector.x, f.vector.y = 200.0 + k, 1e4
            pubs['f'].publish(f)
            inputs.append((k, x, v, a, pb, pt, f.vector.x, f.vector.y))
            if k not in bad:             # one sample at a time: its answer before the next
                assert g.spin_until(lambda: k * 500_000 in answers, 30), k
        # the loop's own counts: 3 refused, 97 answers published (so no answer to a bad one)
        assert g.spin_until(lambda: loop_says(refused_samples='3', **{
            f'published /{CURRENT}': '97'}), 30), diags[-1:] if diags else 'no /diagnostics'
    assert sorted(answers) == [k * 500_000 for k in range(100) if k not in bad]
    sc = Scenario.from_files(files)        # the node's parameters, its sensor chain
    core = ForceLoop(sc.force, 1 / 2000.0, sc.common.command_delay,
                     sc.force_sensors.measurement_delay, sc.force_sensors.pressure_filter_frequency)
    for k, x, v, a, pb, pt, F, dF in inputs:
        if k in bad:
            continue
        assert core.step(x, v, a, a, pb, pt, F, dF, math.nan, 0.0).current == answers[k * 500_000]
    errs = [st for d in diags for st in d.status if st.name == '/force_loop' and st.level == b'\x02']
    assert errs and 'refused input' in errs[0].message


def test_parameters_out_of_range_are_refused_on_every_node(tmp_path):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    with Graph(_files(tmp_path, 'plant:\n  ros__parameters:\n    duration: 30.0\n'),
               install_dir=INSTALL, log_dir=tmp_path / 'logs') as g:
        g.start()
        for node, name, value in [('plant', 'm_p', -1.0), ('plant', 'p_S', math.inf),
                                  ('plant', 'p_R', 2.5e7),          # above p_S: cross rule
                                  ('reference', 'amplitude', 0.02),   # read-only while running
                                  ('position_loop', 'k_v', math.nan),
                                  ('force_loop', 'phi', -5.0),
                                  ('plant', 'position_limit', 'far')]:
            cli = g.node.create_client(SetParameters, f'/{node}/set_parameters')
            res = g.call(cli, SetParameters.Request(parameters=[
                Parameter(name, value=value).to_parameter_msg()]))
            assert res is not None, (node, name)
            r = res.results[0]
            assert not r.successful and r.reason, (node, name, value)
    assert all(c == 0 for c in g.exit_codes.values()), g.logs


@pytest.fixture
def small_disk(tmp_path):
    """A 400 kB tmpfs: a real disk that fills up. Mounting needs CAP_SYS_ADMIN (root); elsewhere
    the test is skipped, saying why, and `make test`'s summary lists the skip (pytest -rs)."""
    d = tmp_path / 'small_disk'
    d.mkdir()
    p = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=400k', 'tmpfs', str(d)],
                       capture_output=True, text=True)
    if p.returncode != 0:
        pytest.skip(f'cannot mount a small tmpfs here ({p.stderr.strip()}); needs root')
    try:
        yield d
    finally:
        subprocess.run(['umount', '-l', str(d)], capture_output=True)


def test_a_full_output_disk_trips_the_rig_and_keeps_what_was_recorded(tmp_path, small_disk):
    """The recorder writes to a 400 kB disk: the write fails with 'No space left', the recorder
    says so, the plant (waiting for the recorder) trips, the actuator comes to rest, and the file
    is readable up to its last complete chunk."""
    files = _files(tmp_path, 'plant:\n  ros__parameters:\n    duration: 30.0\n'
                             'recorder:\n  ros__parameters:\n    chunk_size: 65536\n')
    path = small_disk / 'full.mcap'
    with Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', record=path) as g:
        state = interlock_state(g)
        g.start()
        assert g.spin_until(lambda: g.collector.completed, 120)
        # the latched trip itself, not only the completion it causes: delivered reliably, but on
        # a loaded machine a lost first delivery is repeated only at the writer's next heartbeat
        # (a clean clone heard the completion and still held 'armed' after the drain)
        assert g.spin_until(lambda: state.get('tripped') == 'True', 30), state
        g.drain()
        kept = tmp_path / 'kept.mcap'
        kept.write_bytes(path.read_bytes())
    assert 'recorder stopped recording' in state['message']
    assert all(c == 0 for c in g.exit_codes.values()), g.logs
    assert 'RECORDING FAILED' in g.logs['recorder'] and 'No space left' in g.logs['recorder']
    _at_rest_inside_stroke(g.collector.series())
    with pytest.warns(TruncatedRecording):
        n = sum(1 for r in read_messages(kept) if r.topic == '/lvdt')
    assert n > 100


@pytest.mark.parametrize('tool', ['replay', 'report', 'regress'])
def test_bad_mcap_inputs_get_a_message_not_a_traceback(tmp_path, ws_env, tool):
    missing = tmp_path / 'missing.mcap'
    empty = tmp_path / 'empty.mcap'
    empty.write_bytes(b'')
    foreign = tmp_path / 'foreign.mcap'
    foreign.write_bytes(b'%PDF-1.4 not a recording')
    exe = find_executable(ws_env, tool)
    for f in (missing, empty, foreign):
        args = [exe, '--ros-args', '-p', f'input:={f}'] if tool == 'replay' else [exe, str(f)]
        if tool == 'report':
            args += ['--out', str(tmp_path / 'rep')]
        p = subprocess.run(args, env=ws_env, capture_output=True, text=True, timeout=60)
        assert p.returncode == 1, (tool, f, p.stderr)
        assert 'Traceback' not in p.stderr and f.name in p.stderr, p.stderr
