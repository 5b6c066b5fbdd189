"""The ROS 2 node graph, as real processes started from their installed executables, over real DDS
on loopback (conftest sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a private ROS_DOMAIN_ID).

Needs the colcon workspace that `make test` builds first (install/, or $EHCASCADE_INSTALL).
"""

import math
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from ehcascade_ros.core.runner import Scenario, run_scenario
from ehcascade_ros.tools.graph import Graph, find_executable, run_graph

from helpers import CONFIG, controller_files

REPO = Path(__file__).resolve().parents[1]
INSTALL = Path(os.environ.get('EHCASCADE_INSTALL', REPO / 'install'))
EXECUTABLES = ('plant', 'force_loop', 'position_loop', 'reference', 'rig')


def _files(tmp_path, scenario='nominal', controller='robust', duration=0.3, extra=None):
    short = tmp_path / 'short.yaml'
    text = f'plant:\n  ros__parameters:\n    duration: {duration!r}\n'
    short.write_text(text + (extra or ''))
    files = [CONFIG / 'scenarios' / 'nominal.yaml']
    if scenario != 'nominal':
        files.append(CONFIG / 'scenarios' / f'{scenario}.yaml')
    return files + controller_files(controller) + [short]


def test_ament_index_finds_the_package_and_its_executables(ws_env):
    """The lookup `ros2 run` does: get_package_prefix, then lib/<pkg>/<exe>, executable."""
    from ament_index_python.packages import get_package_prefix, get_package_share_directory
    old = os.environ.get('AMENT_PREFIX_PATH')
    os.environ['AMENT_PREFIX_PATH'] = ws_env['AMENT_PREFIX_PATH']
    try:
        prefix = Path(get_package_prefix('ehcascade_ros'))
        share = Path(get_package_share_directory('ehcascade_ros'))
    finally:
        if old is None:
            del os.environ['AMENT_PREFIX_PATH']
        else:
            os.environ['AMENT_PREFIX_PATH'] = old
    assert prefix.resolve().is_relative_to(INSTALL.resolve())
    for exe in EXECUTABLES:
        path = prefix / 'lib' / 'ehcascade_ros' / exe
        assert path.is_file() and os.access(path, os.X_OK), path
        assert find_executable(ws_env, exe) == str(path)
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' /
            'ehcascade_ros').is_file()
    assert (share / 'package.xml').is_file()
    assert (share / 'launch' / 'rig.launch.py').is_file()
    for f in ('scenarios/nominal.yaml', 'gains/experiment.yaml', 'controllers/pidf.yaml'):
        assert (share / 'config' / f).is_file()


@pytest.mark.parametrize('scenario,controller', [('cv_friction', 'robust'), ('nominal', 'pidf'),
                                                 ('cv_friction', 'adaptive_robust')])
def test_separate_processes_reproduce_the_inprocess_runner(tmp_path, scenario, controller):
    """Each node in its own process, lockstep: every sample arrives, every node exits 0 on SIGINT,
    and the position trace equals the in-process runner's. The nodes run the same core code on the
    same doubles (CDR carries them exactly), so the traces agree bit for bit; the tolerance allowed
    is 1e-12 m (floating-point noise) all the same."""
    files = _files(tmp_path, scenario, controller)
    g = run_graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', timeout=120)
    assert g.completed, g.logs
    assert all(code == 0 for code in g.exit_codes.values()), (g.exit_codes, g.logs)
    ref = run_scenario(Scenario.from_files(files))
    n = len(ref.series['t'])
    assert n == 600
    assert g.samples['lvdt'] == g.samples['current'] == n
    # the reference answers one sample ahead in lockstep: one more, for the sample after the last
    assert g.samples['reference'] == n + 1
    assert np.max(np.abs(g.series['x_meas'] - ref.series['x_meas'])) <= 1e-12
    assert np.max(np.abs(g.series['current'] - ref.series['current'])) <= 1e-15
    assert np.array_equal(g.series['t'], ref.series['t'])


@pytest.mark.parametrize('controller', ['robust', 'pidf'])
def test_with_a_command_delay_the_graph_equals_the_inprocess_runner(tmp_path, controller):
    """command_delay 2 in lockstep: the plant applies the answer to sample k at tick k + 2 and the
    loops predict over those 2 periods (the reference sends the point 2 periods ahead, the
    position loop its model acceleration to the force loop). With up to 2 samples in flight the
    separate processes still give the in-process runner's trace bit for bit, and the sample
    stamps, desired force and current too; the predicted state in the loops' state topics is
    not the measured one (the prediction did act)."""
    extra = '/**:\n  ros__parameters:\n    command_delay: 2\n'
    files = _files(tmp_path, 'cv_friction', controller, extra=extra)
    g = run_graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', timeout=120,
                  collect_valve=True)
    assert g.completed and all(c == 0 for c in g.exit_codes.values()), (g.exit_codes, g.logs)
    ref = run_scenario(Scenario.from_files(files))
    n = len(ref.series['t'])
    assert n == 600 and g.samples['lvdt'] == g.samples['current'] == g.samples['valve'] == n
    assert np.array_equal(g.series['t'], ref.series['t'])
    assert np.array_equal(g.series['x_meas'], ref.series['x_meas'])
    assert np.array_equal(g.series['current'], ref.series['current'])
    # what reached the valve: the answer two ticks on (0 A before the first), as the runner
    assert np.array_equal(g.series['valve'], ref.series['valve'])
    assert not np.array_equal(ref.series['valve'], ref.series['current'])
    if controller == 'robust':
        assert np.array_equal(g.series['F_pd'], ref.series['F_pd'])
        assert np.array_equal(g.series['S'], ref.series['S'])
    # and it is not the undelayed run
    (tmp_path / 'u').mkdir()
    undelayed = run_scenario(Scenario.from_files(_files(tmp_path / 'u', 'cv_friction', controller)))
    assert not np.array_equal(undelayed.series['x_meas'], ref.series['x_meas'])


def test_same_config_twice_gives_identical_payloads(tmp_path):
    files = _files(tmp_path, 'nominal', 'robust', duration=0.2)
    a = run_graph(files, install_dir=INSTALL, log_dir=tmp_path / 'a', timeout=120)
    b = run_graph(files, install_dir=INSTALL, log_dir=tmp_path / 'b', timeout=120)
    for run in (a, b):      # both ran the whole scenario: two runs failing alike must not pass
        assert run.completed and all(c == 0 for c in run.exit_codes.values()), run.logs
        assert len(run.series['t']) == 400                      # 0.2 s at 2 kHz
    for k in ('x_meas', 'p_b_abs', 'p_t_abs', 'x_d', 'F_pd', 'current', 'F_p', 'S'):
        assert np.all(np.isfinite(a.series[k])), k             # every sample answered
    for k in a.series:
        # NaN only where the topic carries no value (v_meas: no ideal velocity), in both alike
        assert np.array_equal(a.series[k], b.series[k], equal_nan=True), k


def test_nodes_with_no_parameters_run_the_default_scenario(tmp_path):
    """`ros2 run` of the four executables with nothing else is a working first try: the default
    rig's nominal scenario, robust cascade, lockstep, 1.2 s."""
    g = run_graph([], install_dir=INSTALL, log_dir=tmp_path / 'logs', timeout=180)
    assert g.completed and all(c == 0 for c in g.exit_codes.values()), g.logs
    ref = run_scenario(Scenario.from_files([]))
    assert len(ref.series['t']) == 2400
    assert np.array_equal(g.series['x_meas'], ref.series['x_meas'])


def _set(node, target, **values):
    """Call target's rcl_interfaces/SetParameters service, as `ros2 param set` does."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    cli = node.node.create_client(SetParameters, f'/{target}/set_parameters')
    req = SetParameters.Request()
    req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
    res = node.call(cli, req)
    assert res is not None, (target, values)
    return res.results


def _get(node, target, *names):
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    cli = node.node.create_client(GetParameters, f'/{target}/get_parameters')
    res = node.call(cli, GetParameters.Request(names=list(names)))
    assert res is not None, (target, names)
    return [parameter_value_to_python(v) for v in res.values]


def _uses(sample, K, phi):
    """Whether a force_loop/state sample was computed with gains (K, Phi): its switching part is
    i_sw = -K·sat(S/Phi)/g_F (eq 16). Samples with |S| < 50 N cannot tell gains apart: None."""
    from ehcascade_ros.core.force_loop import sat
    from ehcascade_ros.nodes.force_loop import STATE_FIELDS
    names = [n for n, _ in STATE_FIELDS]
    S, i_sw, g_F = (sample[names.index(k)] for k in ('sliding_surface', 'current_switching', 'g_F'))
    if abs(S) < 50.0:
        return None
    return -i_sw * g_F == pytest.approx(K * sat(S / phi), rel=1e-9)


def test_live_tuning_of_K_and_phi_through_set_parameters(tmp_path):
    """K and Phi changed on a running force_loop through its SetParameters service (what `ros2 param
    set` calls) show in the published state: the samples switch once from (3e6 N/s, 3000 N) to
    (2e6 N/s, 4000 N), and every sample uses either the old pair or the new one (applied at a tick
    boundary, never half-way).
    Refused values (negative, NaN, an integer for a double, out of range, read-only, not a choice)
    keep the old ones."""
    files = _files(tmp_path, 'nominal', 'robust', duration=60.0)
    with Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', collect_valve=True) as g:
        g.start()
        col = g.collector
        assert g.spin_until(lambda: len(col.data['force_state']) > 200, 60)
        K0, phi0 = _get(g, 'force_loop', 'K', 'phi')
        assert (K0, phi0) != (2.0e6, 4000.0)
        res = _set(g, 'force_loop', K=2.0e6, phi=4000.0)
        assert all(r.successful for r in res), [r.reason for r in res]
        n_then = len(col.data['force_state'])
        assert g.spin_until(lambda: len(col.data['force_state']) > n_then + 400, 60)
        for bad in (dict(K=-1.0), dict(K=math.nan), dict(K=5), dict(phi=0.0), dict(K=1.0e13),
                    dict(control_rate=1000.0), dict(mode='fast')):
            r = _set(g, 'force_loop', **bad)
            assert not r[0].successful and r[0].reason, bad
        assert _get(g, 'force_loop', 'K', 'phi', 'control_rate', 'mode') == [
            2.0e6, 4000.0, 2000.0, 'sliding']
        n_bad = len(col.data['force_state'])
        assert g.spin_until(lambda: len(col.data['force_state']) > n_bad + 200, 60)
        assert _set(g, 'position_loop', k_p=5.0e5)[0].successful
        assert _get(g, 'position_loop', 'k_p') == [5.0e5]
        seq = []
        for stamp in sorted(col.data['force_state']):
            sample = col.data['force_state'][stamp]
            old, new = _uses(sample, K0, phi0), _uses(sample, 2.0e6, 4000.0)
            if old is None:
                continue
            seq.append('old' if old else 'new' if new else f'neither at {stamp} ns')
    assert all(c == 0 for c in g.exit_codes.values()), g.logs
    assert 'old' in seq and 'new' in seq
    first_new = seq.index('new')
    assert set(seq[:first_new]) == {'old'} and set(seq[first_new:]) == {'new'}, seq


def test_rig_runs_a_scenario_in_one_process_and_exits_zero(tmp_path, ws_env):
    files = _files(tmp_path, 'supply_valve', 'nominal', duration=0.2)
    args = [find_executable(ws_env, 'rig'), '--ros-args']
    for f in files:
        args += ['--params-file', str(f)]
    out = subprocess.run(args, env=ws_env, capture_output=True, text=True, timeout=120,
                         start_new_session=True)
    assert out.returncode == 0, out.stderr + out.stdout
    assert 'scenario complete: 400 samples' in out.stderr + out.stdout


def test_rig_stops_cleanly_on_sigint_mid_run(tmp_path, ws_env):
    """Ctrl-C while the rig runs a scenario without end: exit 0, and no error from the deliveries
    still in flight when the context shut down (seen before the fix: 'publishing on
    /desired_force failed: publisher's context is invalid')."""
    files = _files(tmp_path, 'nominal', 'robust', duration=0.0)
    args = [find_executable(ws_env, 'rig'), '--ros-args']
    for f in files:
        args += ['--params-file', str(f)]
    from helpers import Watch
    p = subprocess.Popen(args, env=ws_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True, start_new_session=True)
    try:
        with Watch(ws_env, 'sigint_watch') as w:
            w.plant_running(p)                 # running: 2000 samples done
        assert p.poll() is None
        os.killpg(p.pid, signal.SIGINT)
        out, _ = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 0, out
    assert 'until stopped' in out
    for bad in ('ERROR', 'FATAL', 'Traceback', 'Error occurred'):
        assert bad not in out, out


def test_rig_publishes_its_samples_on_dds_for_outside_subscribers(tmp_path):
    """In the rig the cycle calls the core directly; a subscriber in another process (here this
    test's collector; ros2 topic echo, PlotJuggler live) still gets every per-sample topic over
    DDS from its publishing process, with the in-process runner's values at their stamps.
    autostart off: the rig's plant is configured, and activated through its lifecycle service
    once this collector's readers have matched its publisher and its writers report (rig_io's
    once-a-second /diagnostics) that they have matched the collector: matching is pairwise, and a
    rig that started on its own ran its 4 s in about 1 s and a loaded machine matched the
    collector after the end (0 heard); so did a clean clone's CI run that waited for the reader
    side only. What is heard must be right."""
    from ehcascade_ros.nodes import common as c
    files = _files(tmp_path, 'nominal', 'robust', duration=4.0, extra='    autostart: false\n')
    ref = run_scenario(Scenario.from_files(files))
    at = {int(round(t * 1e9)): i for i, t in enumerate(ref.series['t'])}
    with Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', nodes=('rig',)) as g:
        rig = g.procs['rig']
        col = g.collector
        topics = [c.LVDT, c.CURRENT]
        g.transition('configure')       # (the rig's publishing process starts with it)
        assert g.spin_until(lambda: not col.unmatched(topics) and not col.unmatched_writers(topics),
                            60), (col.unmatched(topics), col.unmatched_writers(topics),
                                  col.diagnostics)
        g.transition('activate')
        assert g.spin_until(lambda: not rig.alive(), 120, stop_on_death=False)   # it ends on its own
        g.drain()
    assert g.exit_codes == {'rig': 0}, g.logs
    assert 'scenario complete: 8000 samples' in g.logs['rig']
    heard = g.collector.data
    # most of the 8000 samples: both sides matched before the start, but the writers keep the
    # last 1000 (SAMPLE_QOS) and a rig at several times real time can run past a collector
    # sharing two cores; 200 is far above none and far below all
    assert len(heard['lvdt']) > 200 and len(heard['current']) > 200
    assert all(x[0] == ref.series['x_meas'][at[s]] for s, x in heard['lvdt'].items())
    assert all(c[0] == ref.series['current'][at[s]] for s, c in heard['current'].items())


def test_separate_nodes_stop_quietly_on_sigint_mid_run(tmp_path):
    """SIGINT to every node of a real-time graph while it runs (no end set): each exits 0, and none
    reports the KeyboardInterrupt that lands inside a callback as a FATAL callback exception
    (seen in the plant's log before the fix: the 2 kHz tick timer is busy much of the time)."""
    extra = ('    mode: realtime\n    interlocks: false\n'
             '/**:\n  ros__parameters:\n    use_sim_time: false\n')
    files = _files(tmp_path, 'nominal', 'robust', duration=0.0, extra=extra)
    with Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', collect=False) as g:
        g.start()
        # mid-run: the plant's once-a-second /diagnostics report it past 1000 samples (0.5 s)
        assert g.spin_until(lambda: g.collector.plant_samples() >= 1000, 60), g.collector.diagnostics
        assert all(p.alive() for p in g.procs.values())
    assert all(c == 0 for c in g.exit_codes.values()), (g.exit_codes, g.logs)
    for node, log in g.logs.items():
        for bad in ('FATAL', 'Error occurred', 'Traceback'):
            assert bad not in log, (node, log[-3000:])


def test_realtime_mode_advances_on_the_wall_clock_and_counts_late_commands(tmp_path, figures):
    """Real time, 2 kHz: the samples are stamped with the wall clock and paced by the plant's timer,
    and late commands are counted: the force loop is stopped (SIGSTOP) while the plant publishes
    400 samples, so every tick in that window finds its sample unanswered. The count is bounded by
    an independent record, what the plant gave its valve each tick (/plant/valve_command) against
    the answers (/servovalve_current), both as heard here, over the ticks the count covers: at
    least the samples heard stamped in the window (5 ms inside each end, for the signal and the
    answers already on their way) less one, and the ticks whose valve got something else than its
    sample's answer; at most the ticks whose valve did not get its sample's answer (or whose answer
    was never heard) plus those where a late command cannot be seen (the answer given instead,
    the newest that came, equals the one due: an answer equal to an earlier one)."""
    # interlocks off: at 2 kHz on two shared cores the Python chain can fall 10 ms behind, which
    # the staleness interlock would (rightly) trip on, and the stop is 0.2 s of no commands
    extra = '    mode: realtime\n    interlocks: false\n/**:\n  ros__parameters:\n    use_sim_time: false\n'
    # 120 s: the run must outlast every wait below however slowly the chain starts and this
    # process takes its samples (seen: a 4 s run nearly over before the first answer; on a clean
    # clone, a 30 s run over, 51391 samples heard, before an answer past the last tick counted
    # came); the test stops the graph (about 11 s on a quiet machine)
    files = _files(tmp_path, 'nominal', 'robust', duration=120.0, extra=extra)
    margin_ns = 5_000_000
    with Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', collect_valve=True) as g:
        g.start()
        col = g.collector
        # the chain answers (on a loaded machine the loops take the newest sample and may answer
        # few: seen, under 200 answers in a whole 2 s run)
        assert g.spin_until(lambda: len(col.data['current']) >= 1, 60), col.counts
        force = g.procs['force_loop'].proc.pid
        os.killpg(force, signal.SIGSTOP)
        t_stop_ns = time.time_ns()
        try:
            assert g.spin_until(lambda: sum(s > t_stop_ns + margin_ns for s in col.data['lvdt'])
                                >= 400, 60), col.counts
        finally:
            t_cont_ns = time.time_ns()
            os.killpg(force, signal.SIGCONT)
        # the plant's counts (its once-a-second /diagnostics) from 1000 samples past the stop on:
        # past every sample heard so far (a loaded plant's heartbeat can lag its samples by
        # seconds: seen, a count of 152 while 1240 samples of the stop had been heard)
        n_cont = max(col.plant_samples(), len(col.data['lvdt']))
        assert g.spin_until(lambda: col.plant_samples() >= n_cont + 1000, 60), col.diagnostics
        d = dict(col.diagnostics['plant'])
        n = int(d['sample'])             # the ticks the same message's count covers: 0 ... n - 1
        # every tick's valve heard, and the answers up to the last tick's sample (one writer,
        # reliable: in order, so an answer past it means all before it have come)
        assert g.spin_until(lambda: len(col.data['valve']) >= n and len(col.data['lvdt']) >= n,
                            60), (n, col.counts)
        ticks = sorted(col.data['lvdt'])[:n]
        assert g.spin_until(lambda: max(col.data['current'], default=0) >= ticks[-1], 60), \
            col.counts
    assert all(c == 0 for c in g.exit_codes.values()), (g.exit_codes, g.logs)
    late = int(d['late_commands'])
    # (this collector loses nothing unless 1000 samples behind: the two records name the same
    # ticks)
    assert sorted(col.data['valve'])[:n] == ticks, 'the collector lost samples'
    in_stop = [s for s in col.data['lvdt'] if t_stop_ns + margin_ns <= s <= t_cont_ns - margin_ns]
    # the plant ticked on while the force loop was stopped (400 heard after the stop, the last
    # 10 or so within the margin)
    assert len(in_stop) >= 200
    # command_delay 0: tick k's valve gets the answer to sample k, or, late, the newest before it
    answer = col.data['current']
    seen_off = unheard = unseen = 0
    earlier = {0.0}                  # (0 A acts before the first answer)
    for stamp in ticks:
        due = answer.get(stamp)
        if due is None:
            unheard += 1
        elif col.data['valve'][stamp][0] != due[0]:
            seen_off += 1
        elif due[0] in earlier:
            unseen += 1
        if due is not None:
            earlier.add(due[0])
    lower = max(len(in_stop) - 1, seen_off)
    upper = seen_off + unheard + unseen
    assert lower <= late <= upper, (len(in_stop), seen_off, late, unheard, unseen, n)
    # the samples are stamped with the wall clock (system time, use_sim_time false) and the 2 kHz
    # timer paces them: an rcl timer skips the periods it missed instead of catching up, so the m
    # samples heard span at least (m - 2) periods (the first tick may come anywhere in its period).
    # How much longer they take depends on the machine's load: not asserted here (make bench)
    stamps = np.array(sorted(col.data['lvdt']), dtype=np.int64)
    assert np.all(np.diff(stamps) > 0)
    assert abs(stamps[0] / 1e9 - time.time()) < 600.0          # system time, not simulated time
    m = len(stamps)
    assert stamps[-1] - stamps[0] >= (m - 2) * 500_000
    figures(f'real time at 2 kHz: {late} of {n} commands late ({seen_off} seen given another '
            f'answer, {unheard} unanswered, {unseen} repeating an earlier answer), '
            f'{len(in_stop)} samples in the {(t_cont_ns - t_stop_ns) / 1e6:.0f} ms stop of the '
            f'force loop', late_commands=late, samples=n, seen_off=seen_off, unanswered=unheard,
            repeats=unseen, samples_in_stop=len(in_stop), stop_ms=(t_cont_ns - t_stop_ns) / 1e6)


def test_bad_params_file_stops_the_node_naming_the_key(tmp_path, ws_env):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('force_loop:\n  ros__parameters:\n    K_gain: 1.0\n')
    out = subprocess.run([find_executable(ws_env, 'force_loop'), '--ros-args', '--params-file',
                          str(bad)], env=ws_env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 1
    assert 'K_gain' in out.stderr
    bad.write_text('force_loop:\n  ros__parameters:\n    K: 5\n')
    out = subprocess.run([find_executable(ws_env, 'force_loop'), '--ros-args', '--params-file',
                          str(bad)], env=ws_env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 1 and 'K' in out.stderr and 'double' in out.stderr
    bad.write_text('force_loop:\n  ros__parameters:\n    K: [1.0\n')
    out = subprocess.run([find_executable(ws_env, 'force_loop'), '--ros-args', '--params-file',
                          str(bad)], env=ws_env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 1 and 'bad.yaml' in out.stderr and 'Traceback' not in out.stderr


def test_launch_file_names_installed_executables():
    """The launch file cannot run in the tests (no `launch` package on the registries; it was
    run by hand with the genuine launch and launch_ros, doc/nodes.md); check it parses and that
    every executable it starts is one this package installs."""
    import ast
    src = (REPO / 'launch' / 'rig.launch.py').read_text()
    tree = ast.parse(src)
    calls = [c for c in ast.walk(tree) if isinstance(c, ast.Call)]
    names = {c.args[0].value for c in calls if getattr(c.func, 'id', '') == 'node' and c.args}
    names |= {k.value.value for c in calls for k in c.keywords     # LifecycleNode(executable=)
              if k.arg == 'executable' and isinstance(k.value, ast.Constant)}
    assert names == {'reference', 'position_loop', 'force_loop', 'plant', 'recorder'}
    lib = INSTALL / 'ehcascade_ros' / 'lib' / 'ehcascade_ros'
    assert all((lib / n).is_file() for n in names), sorted(p.name for p in lib.iterdir())


def test_a_node_asked_for_its_counts_after_sigint_shut_its_context_does_not_raise():
    """rclpy's SIGINT handler shuts the context down under a running callback; a /diagnostics
    publish in that callback asked each per-sample writer for its subscription count, and rcl
    raised 'publisher's context is invalid' (a node exited 1 in a clean-clone run). The counts
    are then left out; before the shutdown they are there."""
    import rclpy

    from ehcascade_ros.nodes.reference import ReferenceNode
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ['ROS_DOMAIN_ID']))
    node = ReferenceNode(context=ctx)
    try:
        before = node.published_counts()
        assert any(k.startswith('subscribers ') for k in before), before
        rclpy.shutdown(context=ctx)
        after = node.published_counts()
        assert not any(k.startswith('subscribers ') for k in after), after
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


#: a node whose destroy_node blocks in C holding the GIL for 120 s, as rclpy's destroy_node was
#: seen to block inside the middleware; argv[1]: the exit code its caller would return
STUCK_IN_DESTROY = '''
import ctypes, sys
from rclpy.node import Node
from ehcascade_ros.nodes.process import run_nodes

class StuckInDestroy(Node):
    def __init__(self):
        super().__init__('stuck_in_destroy')
        self.get_logger().info('up')

    def destroy_node(self):
        ctypes.PyDLL(None).sleep(120)      # a C call that keeps the GIL
        return super().destroy_node()

raise SystemExit(run_nodes(lambda: [StuckInDestroy()], [], status=lambda: int(sys.argv[1])))
'''


@pytest.mark.parametrize('status', [0, 3])
def test_a_teardown_that_hangs_holding_the_gil_ends_the_process_with_its_status(tmp_path, ws_env,
                                                                             status):
    """After SIGINT a node whose destroy_node blocks holding the GIL (which stops every Python
    thread, a timed wait too) still ends within its own stop limits (process.STOP_WAIT) and the
    Graph's slack, with every thread's stack in its log and the exit code its caller would have
    returned (3: the rig's, when its rig_io failed); without the timers outside Python it is
    held the 120 s of the block and SIGKILLed."""
    import datetime
    import sys
    from ehcascade_ros.nodes.process import DESTROY_WAIT, STOP_WAIT
    from ehcascade_ros.tools.graph import STOP_SLACK, NodeProcess
    script = tmp_path / 'stuck_in_destroy.py'
    script.write_text(STUCK_IN_DESTROY)
    p = NodeProcess('stuck_in_destroy', sys.executable, [str(script), str(status)], ws_env,
                    tmp_path / 'logs')
    from helpers import Watch
    with Watch(ws_env, 'stuck_watch') as w:     # the node discovered (run_nodes sets its SIGINT
        up = w.spin_until(lambda: 'stuck_in_destroy' in w.node.get_node_names(), 60, p.proc)
    assert up, p.log()                         # handler before it builds the nodes)
    p.interrupt()
    try:
        code = p.proc.wait(STOP_WAIT + STOP_SLACK)
    except subprocess.TimeoutExpired:
        p.stop(0.0)
        pytest.fail(f'still running {STOP_WAIT + STOP_SLACK:g} s after SIGINT:\n{p.log()}')
    log = p.log()
    assert code == status, log
    assert f'Timeout ({datetime.timedelta(seconds=DESTROY_WAIT)})!' in log, log
    assert 'in destroy_node' in log, log        # the stack names where it was held
