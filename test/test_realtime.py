"""Real time with a command delay, through the real processes: the composed rig (one control cycle
per period, its publishing process beside it) and the separate-process graph.

Timing is not asserted: these machines are shared, and how late a cycle or a command is depends
on the neighbours. What is asserted is what must hold whatever the timing: the runs complete, the
counters count what was done to them, and what was recorded is consistent. The late shares are
printed (make bench measures them against the machine's own floor)."""

import math
import os
import signal
import subprocess
import time
from pathlib import Path


from ehcascade_ros.tools.graph import call_service, find_executable
from ehcascade_ros.recording.mcapio import read_info
from ehcascade_ros.recording.run import load_run

from helpers import CONFIG, Watch, finish as _finish

REPO = Path(__file__).resolve().parents[1]
INSTALL = Path(os.environ.get('EHCASCADE_INSTALL', REPO / 'install'))


def _files(tmp_path, duration, delay, plant_extra=''):
    f = tmp_path / 'rt.yaml'
    f.write_text(f'plant:\n  ros__parameters:\n    mode: realtime\n    duration: {duration}\n'
                 f'{plant_extra}/**:\n  ros__parameters:\n    use_sim_time: false\n'
                 f'    command_delay: {delay}\n')
    return [CONFIG / 'scenarios' / 'nominal.yaml', CONFIG / 'gains' / 'simulation.yaml',
            CONFIG / 'controllers' / 'robust.yaml', f]


def _rig(ws_env, files, record):
    args = [find_executable(ws_env, 'rig'), '--record', str(record), '--ros-args']
    for f in files:
        args += ['--params-file', str(f)]
    return subprocess.Popen(args, env=ws_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)


def test_composed_rig_in_real_time_with_delay_3_equals_its_twin_but_for_late_commands(tmp_path,
                                                                                    ws_env,
                                                                                    figures):
    """The composed rig, real time at 2 kHz, command delay 3, recording, interlocks on, 1 s.
    Every tick is recorded (a tick skipped after a stall without its controller topics), and the
    run is its lockstep twin (the in-process runner with the same files) bit for bit until a
    command comes late: with no late command the whole run, without a trip; with late commands
    (a stall of the machine) every reading up to the first tick whose valve did not get its
    sample's answer (found in the recording: /plant/valve_command against /servovalve_current d
    samples back) equals the twin's, and those ticks are no more than the plant counted late.
    What a late command then does is the controller's business, and is reported, not asserted
    (on a noisy 2-core VM a burst of stalls can trip the following-error interlock, as it would
    trip a real rig)."""
    import numpy as np

    from ehcascade_ros.core.runner import Scenario, run_scenario
    path = tmp_path / 'rt.mcap'
    files = _files(tmp_path, 1.0, 3)
    p = _rig(ws_env, files, path)
    out = _finish(p)
    assert p.returncode == 0, out
    run = load_run(path)
    d = run.diagnostics['plant']
    n = int(d['sample'])
    assert int(d['cycles']) + int(d['cycles_skipped']) == n and int(d['samples_not_published']) == 0
    assert read_info(path).counts['/lvdt'] == n
    late = int(d['late_commands'])
    twin = run_scenario(Scenario.from_files(files)).series
    x, xt = run.series['x_meas'], twin['x_meas'][:n]
    differ = np.nonzero(x != xt)[0]
    # the ticks whose valve got something else than the answer to their sample k - d (a late
    # command: the newest earlier answer, the hold, or, skipped, no answer at all); before
    # tick d the valve holds 0 A as in the twin
    valve, cur = run.series['valve_command'], run.series['current']
    off = np.nonzero(valve[3:n] != cur[:n - 3])[0] + 3
    if late == 0:
        assert len(differ) == 0 and len(off) == 0 and d['interlock'] == 'armed' and n == 2000, d
    else:
        # bit for bit until a command comes late: the first reading that differs is taken after
        # the first tick whose command was late, and that tick is one the plant counted
        assert len(off) > 0, (late, d)
        assert len(differ) == 0 or differ[0] > off[0], (differ[:5], off[:5])
        if d['interlock'] == 'armed':          # (a trip's 0 A differs from the answers too)
            assert len(off) <= late, (len(off), late)
    figures(f"composed rig, real time, d = 3: {d['cycle_overruns']} of {n} cycles ended after "
            f"their deadline, {late} late commands, interlock {d['interlock']}; identical to its "
            f"twin for {differ[0] if len(differ) else n} samples; cycle start lateness p99 "
            f"{d['cycle_start_lateness_p99_ms']} ms", cycles=n, overruns=d['cycle_overruns'],
            late_commands=late, interlock=d['interlock'],
            identical_samples=int(differ[0]) if len(differ) else n,
            start_lateness_p99_ms=d['cycle_start_lateness_p99_ms'])


def test_a_cycle_overrun_is_counted_and_does_not_stop_the_run(tmp_path, ws_env, figures):
    """The rig's process is stopped (SIGSTOP) for 100 ms at its first /diagnostics (1 s in) and
    continued: the ticks more than the rig's catch-up window (20 ms) behind are skipped (no
    controller computes them; the hardware moves on with the command held, and counts a late
    command), the controllers take up the sample there, and the run goes on to its end, with the counts on
    /diagnostics and in the recording: every tick's sensors, the controller topics of the cycles
    computed. The regression reproduces the recorded current, skipping the same samples, and the
    rig warned that its cycle did not keep its period.
    Interlocks off: holding a command 100 ms may trip the following-error interlock, which is not
    what this test is about.

    Bounds: 100 ms is 200 periods, of which the last 40 (the catch-up window) are computed late;
    so at least 200 - 40 ticks are skipped, less a margin of 50 for the precision of the stop
    (signals, the scheduler); the plant's late-command count is what the recording shows."""
    from ehcascade_ros.tools.regress import regress
    path = tmp_path / 'stop.mcap'
    with Watch(ws_env, 'overrun_watch') as w:
        p = _rig(ws_env, _files(tmp_path, 3.0, 3, '    interlocks: false\n'), path)
        w.plant_running(p)
        assert not w.col.completed
        os.kill(p.pid, signal.SIGSTOP)             # the rig's process only, not its publisher
        stopped = time.monotonic()
        w.spin_until(lambda: time.monotonic() - stopped >= 0.1, 1.0)   # the injected stall
        os.kill(p.pid, signal.SIGCONT)
        out = _finish(p)
    assert p.returncode == 0, out
    run = load_run(path)
    d = run.diagnostics['plant']
    cycles, skipped = int(d['cycles']), int(d['cycles_skipped'])
    assert int(d['sample']) == 6000 and cycles + skipped == 6000, d
    assert 200 - 40 - 50 <= skipped, d                                 # the stall, seen
    # the late commands, bounded independently by the recording: at least the ticks whose valve
    # got something else than the answer to their sample k - d (a skipped tick has none), at
    # most those plus the ticks whose answer equals one of the answers before it that a late
    # tick may have been given instead (the newest that came: at most the catch-up window, 40
    # ticks, back, further is skipped; seen once, an answer equal to the one two back): then
    # a late tick cannot be seen (e.g. a current at its limit). A skipped tick is late
    import numpy as np
    valve, cur = run.series['valve_command'], run.series['current']
    seen_off = valve[3:] != cur[:-3]                      # ticks 3 ... (d = 3)
    window = int(round(0.02 * 2000)) + 10
    due = cur[:-3]
    repeats = np.zeros(len(due), bool)
    for m in range(1, window + 1):                        # (tick 3's answer is the first)
        repeats[m:] |= due[m:] == due[:-m]
    off = int(np.count_nonzero(seen_off))
    unseen = int(np.count_nonzero(~seen_off & repeats))
    late = int(d['late_commands'])
    assert skipped <= off <= late <= off + unseen, (skipped, off, late, unseen)
    counts = read_info(path).counts
    assert counts['/lvdt'] == 6000 and counts['/servovalve_current'] == cycles, counts
    assert counts['/desired_force'] == cycles and counts['/position_loop/state'] == cycles
    res = regress(run).summary()
    # (the last 3 samples are not compared: the reference 3 periods ahead of them is not in the
    # file, the rig records the reference at its samples)
    computed = np.isfinite(run.series['position.position_error'])
    assert res['current_identical'] and res['samples_compared'] == np.count_nonzero(computed[:-3]), res
    # and the rig said so while it ran (the main thread's once-a-second look at the cycle)
    assert 'control cycle does not keep its period' in out, out[-2000:]
    figures(f"stall of 100 ms: {skipped} ticks skipped, {d['cycle_overruns']} overruns, "
            f"{d['late_commands']} late commands, max lateness {d['max_cycle_lateness_ms']} ms",
            ticks_skipped=skipped, overruns=d['cycle_overruns'], late_commands=d['late_commands'],
            max_lateness_ms=d['max_cycle_lateness_ms'])


def test_parameters_set_on_the_rig_act_at_a_cycle_boundary(tmp_path, ws_env):
    """`ros2 param set /force_loop K` on the composed rig (its SetParameters service) while it runs
    in real time: accepted, applied at one cycle boundary (the recorded /force_loop/applied_parameters
    names the first sample computed with it), a refused value keeps the old one, and the
    regression, applying the change at that sample, reproduces every recorded current."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    from ehcascade_ros.tools.regress import regress
    path = tmp_path / 'tune.mcap'
    with Watch(ws_env, 'tune_watch') as w:
        p = _rig(ws_env, _files(tmp_path, 3.0, 1, '    interlocks: false\n'), path)
        cli = w.node.create_client(SetParameters, '/force_loop/set_parameters')

        def call(**values):
            req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                    for k, v in values.items()])
            res = call_service(w.spin_until, cli, req)
            assert res is not None, values
            return res.results[0]
        w.plant_running(p)                  # 1 s into the run
        assert call(K=2.0e6).successful
        refused = call(K=-1.0)
        assert not refused.successful and refused.reason.startswith('Parameter K out of range'), \
            refused.reason                  # rclpy's range check of K's descriptor, naming K
        out = _finish(p)
    assert p.returncode == 0, out
    run = load_run(path)
    changes = [(s, node, ch) for s, node, ch in run.applied if node == 'force_loop']
    assert len(changes) == 1 and changes[0][2] == {'K': 2.0e6}, run.applied
    stamp = changes[0][0]
    assert run.series['stamp_ns'][0] < stamp < run.series['stamp_ns'][-1]
    assert run.parameters_final['force_loop']['K'] == 2.0e6
    res = regress(run).summary()
    # every sample the rig computed (a tick skipped after a stall has no current, and the
    # regression skips it too) but the last sample if it was computed (command_delay 1: its
    # reference one period ahead is past the end)
    import numpy as np
    s = run.series
    computed = np.isfinite(s['position.position_error'])
    assert np.count_nonzero(computed) == int(run.diagnostics['plant']['cycles'])
    expected = np.count_nonzero(computed & np.isfinite(s['x_d_ahead']))
    assert expected >= np.count_nonzero(computed) - 1
    assert res['current_identical'] and res['samples_compared'] == expected, res
    run.applied = []
    assert not regress(run).summary()['current_identical']


def test_the_rig_refuses_real_time_with_no_command_delay(tmp_path, ws_env):
    """In real time a command cannot act at the instant its sample was taken: the rig refuses
    command_delay 0 at start-up, says what to set, exits 1 and starts no recording."""
    path = tmp_path / 'rt.mcap'
    p = _rig(ws_env, _files(tmp_path, 1.0, 0), path)
    try:
        out, _ = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
            p.wait(timeout=30)
    assert p.returncode == 1, out
    assert 'command_delay 0' in out and 'Set command_delay: 1' in out, out
    assert not path.exists()


def test_the_cycle_statistics_are_bounded_and_agree_with_the_exact_quantiles():
    """The rig's lateness and cycle-time figures come from a histogram of fixed size (a list
    of every cycle's figures grew without bound: 63 MiB over a 10 min soak): its p50 and p99
    are within one 10 µs bin above the exact nearest-rank quantiles, its max exact, its memory
    the same after 1 or 200,000 values."""
    import numpy as np

    from ehcascade_ros.core.timebase import DurationHistogram
    rng = np.random.default_rng(5)
    values = np.concatenate([rng.gamma(2.0, 5e-5, 199_990), rng.uniform(0.05, 0.3, 10)])
    h = DurationHistogram()
    size = len(h.counts)
    for v in values:
        h.add(float(v))
    assert len(h.counts) == size and len(h) == len(values)
    exact = np.sort(values)
    for q in (0.5, 0.99):
        x = exact[min(len(exact) - 1, int(q * len(exact)))]
        assert x <= h.quantile(q) <= x + h.resolution + 1e-15, (q, x, h.quantile(q))
    assert h.max == exact[-1]
    assert math.isnan(DurationHistogram().quantile(0.5))
