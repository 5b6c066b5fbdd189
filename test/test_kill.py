"""Every node killed in turn: SIGKILL each of plant, reference, position loop, force loop
and recorder mid-run, in lockstep and in real time, on the real graph with recording. Asserted:
the safety outcome (the trip and what it names; the actuator at rest inside the stroke; the
recording readable; the survivors alive and exiting 0 on SIGINT), read from the recording and the
plant's log, not from what this process hears: its own reception can go deaf at a kill (the row's
``heard_the_end``). Measured and printed, not asserted (these machines are shared): how long after
the kill the trip came, where the actuator ended, what the recording holds. The manual's kill
table (doc/safety.md) is these printed rows.

Real time runs at 125 Hz with the gains of test_faults' real-time test (the separate graph does not
keep 2 kHz on two cores: the manual, Real time) on ideal sensors (at 125 Hz the cascade does not
hold on the rig's: the oil column's ~150 Hz is above the Nyquist frequency; this is a test of the
fault path), a constant reference, and its staleness limit of 50 periods (0.4 s).
"""

from __future__ import annotations

import json
import os
import signal
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from ehcascade_ros.tools.graph import Graph

from helpers import CONFIG, HALF_STROKE, interlock_state

REPO = Path(__file__).resolve().parents[1]
INSTALL = Path(os.environ.get('EHCASCADE_INSTALL', REPO / 'install'))
VICTIMS = ('plant', 'reference', 'position_loop', 'force_loop', 'recorder')
LOCKSTEP = 'plant:\n  ros__parameters:\n    duration: 30.0\n    command_timeout: 1.0\n'
REALTIME = ('/**:\n  ros__parameters:\n    use_sim_time: false\n    control_rate: 125.0\n'
            'plant:\n  ros__parameters:\n    mode: realtime\n    duration: 60.0\n'
            '    stale_command_periods: 50\n    position_error_limit: 0.02\n'
            'reference:\n  ros__parameters:\n    kind: constant\n'
            'force_loop:\n  ros__parameters:\n    K: 5.0e+5\n    phi: 5000.0\n'
            'position_loop:\n  ros__parameters:\n    k_p: 1.0e+5\n    k_v: 3000.0\n')
#: what the trip must name, per victim (the plant's death leaves nobody to trip)
NAMES = {'reference': '/reference', 'position_loop': '/servovalve_current',
         'force_loop': '/servovalve_current', 'recorder': 'recorder is gone'}
#: the plant's log lines at the trip and at the run's end (nodes/plant_interlock.py, plant.py)
TRIPPED, ENDED = '[plant]: INTERLOCK TRIPPED', '[plant]: ended by the interlock'


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
@pytest.mark.parametrize('victim', VICTIMS)
def test_a_node_killed_mid_run(tmp_path, mode, victim, figures):
    from ehcascade_ros.recording.mcapio import TruncatedRecording
    from ehcascade_ros.recording.run import load_run
    extra = tmp_path / 'kill.yaml'
    extra.write_text(LOCKSTEP if mode == 'lockstep' else REALTIME)
    files = ([CONFIG / 'scenarios' / 'nominal.yaml']
             + ([] if mode == 'lockstep' else [CONFIG / 'scenarios' / 'ideal_sensors.yaml'])
             + [CONFIG / 'gains' / 'simulation.yaml', CONFIG / 'controllers' / 'robust.yaml',
                extra])
    rate = 2000.0 if mode == 'lockstep' else 125.0
    path = tmp_path / 'kill.mcap'
    with Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', record=path,
               node_args={'recorder': ['-p', 'flush_period:=0.2']}) as g:
        state = interlock_state(g)
        g.start()
        col = g.collector
        at = 600 if mode == 'lockstep' else 250            # 0.3 s / 2 s in
        assert g.spin_until(lambda: len(col.data['current']) > at, 120), (
            f"{len(col.data['current'])} of {at + 1} currents heard in 120 s; "
            f"plant's log: {g.procs['plant'].log()[-1500:]}")
        os.killpg(g.procs[victim].proc.pid, signal.SIGKILL)
        t_kill = time.monotonic()
        k_kill = max(col.data['lvdt']) - min(col.data['lvdt'])    # [ns] after sample 0
        heard = None          # (whether this process heard the trip and the run's end)
        if victim == 'plant':
            # nobody is left to trip: the others wait; the recorder's counts stop moving
            assert g.spin_until(g.recorder_settled(), 60, stop_on_death=False), \
                col.diagnostics.get('recorder')
            alive = sorted(n for n, p in g.procs.items() if p.alive())
            assert alive == sorted(n for n in g.procs if n != 'plant'), alive
        else:
            # the trip and the run's end as this process hears them, or as the plant logs them:
            # this process's own reception has gone deaf at a kill (once in 90 kills on clean
            # clones, for over 60 s, the force loop killed; the plant tripped and the recorder
            # recorded it all), and what is asserted below is read from the recording; with the
            # recorder dead, this process is the only record and must hear it
            plant_log = g.procs['plant'].log
            logged = (lambda line: False) if victim == 'recorder' else \
                (lambda line: line in plant_log())
            assert g.spin_until(lambda: 't_trip' in state or logged(TRIPPED), 60,
                                stop_on_death=False), (state, col.diagnostics.get('plant'))
            # the trip's end (trip_end_after 0.5 s, the valve at null) and the final counters
            assert g.spin_until(lambda: (col.completed and col.plant_finished())
                                or logged(ENDED), 60, stop_on_death=False), \
                col.diagnostics.get('plant')
            if victim != 'recorder':
                g.drain()
            heard = 't_trip' in state and col.plant_finished()
        t_done = time.monotonic()
    codes = dict(g.exit_codes)
    assert codes.pop(victim) == -signal.SIGKILL
    assert all(c == 0 for c in codes.values()), (codes, {n: g.logs[n][-800:] for n in codes})
    with warnings.catch_warnings(record=True) as warned:
        warnings.simplefilter('always')
        run = load_run(path)
    truncated = any(issubclass(w.category, TruncatedRecording) for w in warned)
    assert truncated == (victim == 'recorder'), [str(w.message) for w in warned]
    period = 1.0 / rate
    # where the actuator ended: the recording, or (recorder dead) what this test heard
    series = col.series() if victim == 'recorder' else run.series
    x = series['x_meas']
    n = max(5, int(0.05 / period))
    # at rest: the mean speed over the last 50 ms, from the LVDT (the velocity signal at 125 Hz
    # samples the locked oil column's ringing, aliased: ±2 mm/s while x moves 0.1 mm/s)
    creep = abs(float(x[-1] - x[-n])) / ((n - 1) * period)
    row = dict(mode=mode, victim=victim, kill_at_sample=int(round(k_kill * 1e-9 * rate)),
               recorded_samples=len(run.series['t']),
               last_recorded_sample=int(round(run.series['t'][-1] * rate)),
               trip=(state.get('message', '') if heard is not False
                     else run.diagnostics['plant']['interlock']),
               detected_after_s=round(state['t_trip'] - t_kill, 3) if 't_trip' in state else None,
               x_end_mm=round(float(x[-1]) * 1e3, 3),
               creep_end_mm_s=round(creep * 1e3, 3),
               wall_s=round(t_done - t_kill, 1), heard_the_end=heard)
    figures('kill row: ' + json.dumps(row), **row)
    assert np.all(np.abs(x) < HALF_STROKE), 'outside the stroke'
    if victim == 'plant':
        # the recording ends with the plant, at what the recorder had received of it (a reader
        # that lagged loses what was in flight when the writer died: doc/recording.md): a
        # prefix of the run without a gap, whatever its length
        t = run.series['t']
        assert len(t) > 0 and np.all(np.diff(t) > 0)
        if mode == 'lockstep':
            assert np.array_equal(np.round(t * rate), np.arange(len(t))), t
        else:
            # real time (wall-clock stamps, no sample index to count by): the recording and
            # this test, both reliable readers of the plant (at 125 Hz neither falls 1000
            # samples behind), hold the same samples up to the last both have; beyond it the
            # one or the other may hold what was in flight when the writer died (it sends to
            # each reader in turn: seen, one sample the recorder got and this test not), at
            # most 3: the sample being sent, and a loopback drop or two awaiting a repair that
            # no longer comes (none seen)
            from ehcascade_ros.recording.mcapio import read_info, read_messages, stamp_of
            recorded = [stamp_of(r.data) for r in read_messages(path, read_info(path),
                                                                {'/lvdt'})]
            heard = sorted(col.data['lvdt'])
            assert recorded == sorted(recorded), 'out of order'
            both = min(recorded[-1], heard[-1])
            common = [s for s in heard if s <= both]
            assert [s for s in recorded if s <= both] == common, (len(recorded), len(common))
            assert len(recorded) - len(common) <= 3 and len(heard) - len(common) <= 3, \
                (len(recorded), len(heard), len(common))
        return
    reason = run.diagnostics['plant']['interlock'] if victim != 'recorder' else state['message']
    assert NAMES[victim] in reason, reason
    if victim in ('position_loop', 'force_loop'):
        # the trip names /servovalve_current either way (the force loop publishes it, and it
        # falls silent when the position loop dies): the recording tells them apart. 0.1 s past
        # the kill (what was in flight at it), the dead loop's state topic holds nothing more,
        # while the position loop, alive, answers the samples the plant goes on taking
        t = run.series['t'] - run.series['t'][0]
        after = t > k_kill * 1e-9 + 0.1
        position_on = bool(np.isfinite(run.series['position.position_error'][after]).any())
        force_on = bool(np.isfinite(run.series['force.sliding_surface'][after]).any())
        assert not force_on and position_on == (victim == 'force_loop'), \
            (victim, position_on, force_on)
    assert creep < 1e-3, f'still moving: {creep} m/s over the last 50 ms'


def test_a_sigint_to_the_whole_graph_mid_run_loses_nothing(tmp_path):
    """SIGINT to every node of the graph at once, mid-run (lockstep, recorder on): each node's
    loop ends, it reports its final counts on /diagnostics, and its reliable publishers wait for
    their subscribers' acknowledgements before it goes; the recorder drains what its readers
    hold. The recording then holds, on every topic, exactly what each node says it published.
    (Without the wait a lagging recorder lost what was in flight: doc/recording.md.)"""
    from ehcascade_ros.recording.mcapio import read_info
    from ehcascade_ros.recording.run import load_run
    extra = tmp_path / 'long.yaml'
    extra.write_text(LOCKSTEP)
    files = [CONFIG / 'scenarios' / 'nominal.yaml', CONFIG / 'gains' / 'simulation.yaml',
             CONFIG / 'controllers' / 'robust.yaml', extra]
    path = tmp_path / 'sigint.mcap'
    g = Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', record=path)
    with g:
        g.start()
        assert g.spin_until(lambda: len(g.collector.data['current']) > 2000, 120)
        for p in g.procs.values():                   # all at once, as a Ctrl-C to the launch
            os.killpg(p.proc.pid, signal.SIGINT)
        for p in g.procs.values():
            p.proc.wait(timeout=60)
    assert all(c == 0 for c in g.exit_codes.values()), g.exit_codes
    counts = read_info(path).counts
    finals = load_run(path).diagnostics
    checked = {}
    for node in ('plant', 'reference', 'position_loop', 'force_loop'):
        # (/diagnostics has five publishers, and its own count is the message's before it)
        published = {k.split(' ', 1)[1]: int(v) for k, v in finals[node].items()
                     if k.startswith('published ') and k.split(' ', 1)[1] in counts
                     and k != 'published /diagnostics'}
        assert published, (node, finals[node])
        for topic, n in published.items():
            checked[topic] = (n, counts.get(topic, 0))
    lost = {t: c for t, c in checked.items() if c[0] != c[1]}
    assert not lost, f'published / recorded: {lost}'
    assert checked['/lvdt'][0] > 2000, checked


@pytest.mark.parametrize('victim', ['plant', 'reference', 'position_loop', 'force_loop'])
def test_a_sigint_to_one_node_mid_run_loses_nothing_it_published(tmp_path, victim):
    """SIGINT to one node mid-run (lockstep, recorder on), the others left running: it exits 0,
    and the recording holds every message it says (its final /diagnostics, recorded) it
    published on its per-sample topics, on each of which it is the only publisher."""
    from ehcascade_ros.core import topics
    from ehcascade_ros.recording.mcapio import read_info
    from ehcascade_ros.recording.run import load_run
    extra = tmp_path / 'long.yaml'
    extra.write_text(LOCKSTEP)
    files = [CONFIG / 'scenarios' / 'nominal.yaml', CONFIG / 'gains' / 'simulation.yaml',
             CONFIG / 'controllers' / 'robust.yaml', extra]
    path = tmp_path / 'one.mcap'
    per_sample = {t.path for t in topics.SAMPLE_TOPICS} | {topics.CLOCK.path}
    with Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', record=path) as g:
        g.start()
        assert g.spin_until(lambda: len(g.collector.data['current']) > 2000, 120)
        g.procs[victim].interrupt()
        assert g.procs[victim].proc.wait(timeout=60) == 0, g.procs[victim].log()
        # the survivors: the plant trips on the silence (command_timeout 1 s) and ends, or,
        # the plant gone, the recorder's counts stop moving
        if victim == 'plant':
            assert g.spin_until(g.recorder_settled(), 60, stop_on_death=False)
        else:
            assert g.spin_until(lambda: g.collector.plant_finished(), 60, stop_on_death=False), \
                g.collector.diagnostics.get('plant')
    counts = read_info(path).counts
    final = load_run(path).diagnostics[victim]
    published = {k.split(' ', 1)[1]: int(v) for k, v in final.items()
                 if k.startswith('published ') and k.split(' ', 1)[1] in per_sample}
    assert published and max(published.values()) > 2000, (victim, final)   # (/clock: every 10th)
    recorded = {t: counts.get(t, 0) for t in published}
    assert recorded == published, f'{victim}: published {published}, recorded {recorded}'
