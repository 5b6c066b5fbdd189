"""The composed rig driving the simulated rig over UDP: the ``udp`` hardware component in the rig,
``hil`` serving the simulated rig in a process of its own (loopback only).

In lockstep the two ends exchange one frame and one command a period, so the run is the run of
the rig with its simulated rig in-process, bit for bit; in real time the hil's clock paces the
rig; silence of the hil trips the interlock and ends the run with what was recorded kept."""

import os
import signal
import subprocess
from pathlib import Path

import numpy as np

from ehcascade_ros.tools.graph import find_executable
from ehcascade_ros.recording.run import load_run

from helpers import CONFIG, Watch, controller_files, finish as _finish

REPO = Path(__file__).resolve().parents[1]
INSTALL = Path(os.environ.get('EHCASCADE_INSTALL', REPO / 'install'))


def _files(tmp_path, name, duration=0.3, realtime=False, hardware=''):
    f = tmp_path / f'{name}.yaml'
    f.write_text('/**:\n  ros__parameters:\n    command_delay: 1\n'
                 + ('    use_sim_time: false\n' if realtime else '')
                 + f'plant:\n  ros__parameters:\n    duration: {duration}\n'
                 + ('    mode: realtime\n' if realtime else '') + hardware)
    return [CONFIG / 'scenarios' / 'cv_friction.yaml'] + controller_files('adaptive_robust') + [f]


def _hil(ws_env, tmp_path, files, mode, *extra):
    """hil on a free loopback port; returns the process and its port (from its first line,
    printed once the socket is bound)."""
    args = [find_executable(ws_env, 'hil'), '--mode', mode, '--bind', '127.0.0.1:0'] + sum(
        (['--params-file', str(f)] for f in files), []) + list(extra)
    p = subprocess.Popen(args, env=ws_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True, start_new_session=True)
    line = p.stdout.readline()        # 'hil: serving the simulated rig on 127.0.0.1:PORT at ...'
    assert 'serving' in line, line + _finish(p)
    return p, int(line.split(' on ', 1)[1].split()[0].rsplit(':', 1)[1])


def _rig(ws_env, files, out, timeout=120):
    args = [find_executable(ws_env, 'rig'), '--record', str(out), '--ros-args'] + sum(
        (['--params-file', str(f)] for f in files), [])
    return subprocess.Popen(args, env=ws_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)


def _udp(port, extra=''):
    return (f'    hardware: udp\n    hardware_parameters: [\'address:=127.0.0.1:{port}\', '
            f"'bind:=127.0.0.1:0'{extra}]\n")


def test_lockstep_over_udp_is_the_in_process_rig_bit_for_bit(tmp_path, ws_env):
    """adaptive_robust, cv_friction, measured sensors (noise on: the hil draws the same seeded
    noise), d = 1: every reading, every current and what reached the valve recorded through the
    hil equal the rig's own simulated run (and the hil's truth its plant's); the comparison can
    fail: with another sensor seed in the hil's files the readings differ."""
    base = _files(tmp_path, 'base')
    sim = tmp_path / 'sim.mcap'
    p = _rig(ws_env, base, sim)
    assert p.wait(120) == 0, _finish(p)
    hil, port = _hil(ws_env, tmp_path, base, 'lockstep')
    udp = tmp_path / 'udp.mcap'
    r = _rig(ws_env, _files(tmp_path, 'udp', hardware=_udp(port)), udp)
    out = _finish(r, 120)
    assert r.returncode == 0, out
    hil_out = _finish(hil)
    assert hil.returncode == 0 and 'cleared ENABLE' in hil_out, hil_out
    a, b = load_run(sim), load_run(udp)
    for name in ('x_meas', 'p_b_abs', 'p_t_abs', 'current', 'valve_command', 'x_true', 'v_true'):
        assert len(a.series[name]) == len(b.series[name]) == 600, name
        assert np.array_equal(a.series[name], b.series[name], equal_nan=True), name
    d = b.diagnostics['plant']
    assert int(d['frames_lost']) == int(d['rig_late_commands']) == 0, d
    assert int(d['frames_received']) >= 600 and d['interlock'] == 'armed', d


def test_real_time_over_udp_paced_by_the_hil_clock(tmp_path, ws_env, figures):
    """The hil on its own clock at 2 kHz, the rig paced by its frames (real time, d = 1, 2 s): one
    recorded sample a frame used, and the counts add up: every tick the hil served is a frame the
    rig used, lost, or found overtaken. Whether the run stays untripped is a real-time figure of
    this shared machine, so make bench's target (a stall of the rig can trip the following-error
    limit); here a trip only ends the run early, over which the counts must still add up."""
    hil, port = _hil(ws_env, tmp_path, _files(tmp_path, 'hil', 2.0, True), 'clock')
    files = _files(tmp_path, 'rt', 2.0, True, _udp(port))
    out_path = tmp_path / 'rt.mcap'
    r = _rig(ws_env, files, out_path)
    out = _finish(r, 120)
    assert r.returncode == 0, out
    hil_out = _finish(hil)
    assert hil.returncode == 0, hil_out
    run = load_run(out_path)
    d = run.diagnostics['plant']
    ticks = int(d['sample'])
    tripped = d['interlock'] != 'armed'
    assert ticks == 4000 or (tripped and 0 < ticks < 4000), d
    used = len(run.series['x_meas'])
    missed = int(d['hardware_ticks_missed'])
    assert used + missed == ticks, d
    # every tick missed is a frame never come, dropped from a backlog, or come after its tick
    assert int(d['frames_lost']) + int(d['frames_superseded']) + int(d['frames_late']) == \
        missed, {k: d[k] for k in d if k.startswith('frames_') or k == 'hardware_ticks_missed'}
    figures(f"udp real time: {d['rig_late_commands']} late commands at the hil, "
            f"{d['frames_lost']} lost, {missed} missed of {ticks}, interlock {d['interlock']}; "
            'hil: ' + ' '.join(ln for ln in hil_out.splitlines() if 'late commands' in ln),
            late_commands_at_hil=d['rig_late_commands'], frames_lost=d['frames_lost'],
            ticks_missed=missed, ticks=ticks, interlock=d['interlock'])


def test_silence_of_the_hil_trips_and_ends_the_run_keeping_the_recording(tmp_path, ws_env):
    """The hil killed mid-run (SIGKILL: no last word): the rig's read times out, the interlock
    trips naming the silent address, the run ends trip_end_after later, and the recording holds
    every sample up to the silence. In lockstep (the same read, the same timeout path as in real
    time, ``lockstep_timeout`` for ``timeout``): in real time on this shared 2-core machine a
    stall of the rig before the kill can trip the following-error limit first, which is the
    interlock doing its job but not the event under test (the real-time run is make bench's)."""
    hil, port = _hil(ws_env, tmp_path, _files(tmp_path, 'hil', 60.0), 'lockstep')
    files = _files(tmp_path, 'silence', 60.0, False, _udp(port, ", 'lockstep_timeout:=0.2'"))
    out_path = tmp_path / 'silence.mcap'
    r = _rig(ws_env, files, out_path)
    with Watch(ws_env, 'hil_watch') as w:
        w.plant_running(r, samples=2000)
        os.killpg(hil.pid, signal.SIGKILL)
        hil.wait()
        out = _finish(r, 60)
    assert r.returncode == 0, out
    run = load_run(out_path)
    d = run.diagnostics['plant']
    assert ('no measurement frame for' in d['interlock'] and 'timeout 0.2 s' in d['interlock']
            and f'127.0.0.1:{port}' in d['interlock']), d
    n = len(run.series['x_meas'])
    assert 2000 <= n < 60 * 2000 and np.isfinite(run.series['x_meas']).all(), (n, d)
    assert int(d['sample']) >= n, d


def test_the_separate_graph_plant_node_hosts_the_udp_component(tmp_path, ws_env):
    """The separate graph (plant node, loops, recorder as separate processes) with the plant on
    the udp component against hil in lockstep: the recorded readings and currents are the
    in-process runner's on the simulated rig, bit for bit (the graph on sim is, make bench and
    test_nodes check it)."""
    from ehcascade_ros.core.runner import Scenario, run_scenario
    from ehcascade_ros.tools.graph import run_graph
    base = _files(tmp_path, 'base')
    hil, port = _hil(ws_env, tmp_path, base, 'lockstep')
    out = tmp_path / 'graph_udp.mcap'
    g = run_graph(_files(tmp_path, 'udp', hardware=_udp(port)), install_dir=INSTALL,
                  log_dir=tmp_path / 'logs', timeout=180, record=out, collect=False)
    hil_out = _finish(hil)
    assert g.completed and all(c == 0 for c in g.exit_codes.values()), g.logs
    assert hil.returncode == 0 and 'cleared ENABLE' in hil_out, hil_out
    run = load_run(out)
    ref = run_scenario(Scenario.from_files(base)).series
    for name in ('x_meas', 'current'):
        assert np.array_equal(run.series[name], ref[name]), name
