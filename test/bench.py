"""The benchmark behind `make bench` (not a test): prints a table of measured figures next to their
targets and, as its last line, the same figures as one JSON object.

    python test/bench.py [--quick]

Figures: real-time factors (simulated s per wall s) of the separate-process graph (lockstep,
recording on, with each node's CPU per sample and the bound that CPU puts on 2 cores), of the
composed rig (lockstep, recording on and off) and of the in-process runner; real time beside the
machine's floor measured in the same run (a bare loop waiting for absolute deadlines at 2 kHz for
20 s): the composed rig at 2 kHz with command_delay 1 and recording (share of ticks ending after
their deadline or skipped, late commands, max error against its lockstep twin, recorder = published, RSS),
the separate graph at 2 kHz for command_delay 1 ... 4 and at 1 kHz with the experiment gains; the
predictor's error ratios in-process; per-hop latency of the graph next to a Python ping-pong over
the same DDS and the CPU of one delivery (publish, take) of a bare rclpy pair; recording throughput, loss and CPU share; memory. It also checks that the graph and
the rig reproduce the in-process runner and prints the difference.

Every process keeps DDS on loopback in a private domain. The machine is shared: figures vary by
±30 % between runs; ratios taken in the same run are steadier.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(REPO))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))

import numpy as np  # noqa: E402

from ehcascade_ros.core.runner import Scenario, run_scenario  # noqa: E402
from ehcascade_ros.tools.graph import (Graph, find_executable, private_dds_env,  # noqa: E402
                                 workspace_env)
from helpers import CONFIG  # noqa: E402

INSTALL = Path(os.environ.get('EHCASCADE_INSTALL', REPO / 'install'))
BASE = [CONFIG / 'scenarios' / 'nominal.yaml', CONFIG / 'gains' / 'rate_aware.yaml',
        CONFIG / 'controllers' / 'robust.yaml']


def extra(tmp: Path, name: str, text: str) -> list[Path]:
    f = tmp / f'{name}.yaml'
    f.write_text(text)
    return BASE + [f]


def duration_file(tmp, seconds, rate=2000.0):
    return extra(tmp, f'd{seconds}_{rate}', f'/**:\n  ros__parameters:\n    control_rate: {rate!r}\n'
                 f'plant:\n  ros__parameters:\n    duration: {float(seconds)!r}\n')


def cpu_seconds(pid: int) -> float:
    with open(f'/proc/{pid}/stat') as fh:
        v = fh.read().rsplit(')', 1)[1].split()
    return (int(v[11]) + int(v[12])) / os.sysconf('SC_CLK_TCK')


def rss_kib(pid: int, key: str = 'VmRSS') -> int:
    with open(f'/proc/{pid}/status') as fh:
        for line in fh:
            if line.startswith(key + ':'):
                return int(line.split()[1])
    return 0


def inprocess(files, repeat=1):
    sc = Scenario.from_files(files)
    best = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = run_scenario(sc)
        wall = time.perf_counter() - t0
        best = wall if best is None else min(best, wall)
    return sc.run.duration / best, best, res


def graph(files, tmp, tag, record=True, sample_rss=False, collect=False):
    """One lockstep run of the separate-process graph; wall time from sample 0 to completion."""
    rec = tmp / f'{tag}.mcap' if record else None
    if rec is not None and rec.exists():
        rec.unlink()
    rss = {}
    with Graph(files, install_dir=INSTALL, log_dir=tmp / 'logs' / tag, record=rec,
               collect=collect) as g:
        g.start()
        cpu0 = {n: cpu_seconds(p.proc.pid) for n, p in g.procs.items()}
        t0 = time.monotonic()
        last = t0
        while not g.collector.completed:
            g.spin_until(lambda: g.collector.completed, 5.0)
            if sample_rss and time.monotonic() - last >= 5.0:
                last = time.monotonic()
                for n in ('plant', 'recorder'):
                    if n in g.procs:
                        rss.setdefault(n, []).append((last - t0, rss_kib(g.procs[n].proc.pid)))
            if not all(p.alive() for p in g.procs.values()):
                raise RuntimeError(f'{tag}: a node died: {g.exit_codes or "see logs"}')
        wall = time.monotonic() - t0
        cpu = {n: cpu_seconds(p.proc.pid) - cpu0[n] for n, p in g.procs.items()}
        peak = {n: rss_kib(p.proc.pid, 'VmHWM') for n, p in g.procs.items()}
        g.drain(0.3)
    return dict(wall=wall, cpu=cpu, peak_rss_kib=peak, rss_series=rss, recording=rec,
                collector=g.collector, exit_codes=g.exit_codes)


def rig(files, tmp, tag, record=True, sample_rss=False):
    """One run of the composed rig; wall time from sample 0 to completion (the plant's own figure),
    and with ``sample_rss`` the RSS of its two processes every 5 s."""
    env = private_dds_env(workspace_env(INSTALL), int(os.environ['ROS_DOMAIN_ID']))
    rec = tmp / f'{tag}.mcap'
    if rec.exists():
        rec.unlink()
    args = [find_executable(env, 'rig')] + (['--record', str(rec)] if record else []) + \
        ['--ros-args'] + sum((['--params-file', str(f)] for f in files), [])
    p = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         start_new_session=True)
    rss = {}
    import threading
    ended = threading.Event()
    if sample_rss:
        def sample():        # every 5 s until the rig has ended (not a readiness wait)
            while not ended.wait(5.0):
                for pid, name in _process_tree(p.pid):
                    rss.setdefault(name, []).append(rss_kib(pid))
        threading.Thread(target=sample, daemon=True).start()
    try:
        out, _ = p.communicate(timeout=3600)
    finally:
        ended.set()
    if p.returncode != 0:
        raise RuntimeError(f'rig failed: {out[-2000:]}')
    line = [ln for ln in out.splitlines() if 'scenario complete' in ln or 'ended by' in ln][-1]
    wall = float(line.split(' in ')[-1].split(' s wall')[0])   # the plant's own figure, from sample 0
    return (wall, rec if record else None) if not sample_rss else (wall, rec, rss)


def _process_tree(pid):
    """(pid, name) of a process and its descendants (the rig re-execs once, then starts rig_io)."""
    out, todo = [], [pid]
    while todo:
        q = todo.pop()
        try:
            name = Path(f'/proc/{q}/cmdline').read_bytes().split(b'\0')
            label = 'rig_io' if b'ehcascade_ros.nodes.rig_io' in name else 'rig'
            out.append((q, label))
            for t in Path(f'/proc/{q}/task').iterdir():
                kids = (t / 'children').read_text().split()
                todo += [int(k) for k in kids]
        except (OSError, ValueError):
            pass
    return out


def floor(rate: float, seconds: float) -> dict:
    """The machine's floor: a bare Python loop waiting for absolute deadlines at ``rate`` and doing
    nothing. Share of ticks started more than one period late, and lateness p50 / p99 / max [s]."""
    T = 1.0 / rate
    n = int(seconds * rate)
    late = np.empty(n)
    t0 = time.monotonic()
    for k in range(n):
        due = t0 + k * T
        w = due - time.monotonic()
        if w > 0:
            time.sleep(w)      # to the absolute deadline: the wait is what the floor measures
        late[k] = time.monotonic() - due
    return dict(late_share=float(np.mean(late > T)), p50=float(np.median(late)),
                p99=float(np.percentile(late, 99)), max=float(np.max(late)))


def rt_files(tmp, tag, seconds, delay, rate=2000.0, gains='rate_aware', interlocks=True,
             controller='robust'):
    """A real-time run of the nominal scenario on the rig's measured sensors, the gains
    designed for the rate and the delay (rate_aware) unless a fixed set is named."""
    f = tmp / f'{tag}.yaml'
    f.write_text(f'/**:\n  ros__parameters:\n    use_sim_time: false\n    control_rate: {rate!r}\n'
                 f'    command_delay: {delay}\nplant:\n  ros__parameters:\n    mode: realtime\n'
                 f'    duration: {float(seconds)!r}\n' + ('' if interlocks else
                                                           '    interlocks: false\n'))
    return [CONFIG / 'scenarios' / 'nominal.yaml', CONFIG / 'gains' / f'{gains}.yaml',
            CONFIG / 'controllers' / f'{controller}.yaml', f]


def graph_realtime(tmp, tag, seconds, delay, rate, controller) -> dict:
    """The separate-process graph in real time, recording on: share of late commands, max error
    over its lockstep twin's, whether it tripped."""
    files = rt_files(tmp, tag, seconds, delay, rate=rate, controller=controller)
    r = graph(files, tmp, tag, record=True)
    rr = recorded_run(r['recording'])
    pd = rr['plant']
    n = max(1, int(pd.get('sample', 0)))
    return dict(late=int(pd.get('late_commands', 0)) / n,
                ratio=rr['metrics']['max_error_mm'] / twin_error(files),
                error=rr['metrics']['max_error_mm'],
                tripped=pd.get('interlock', '?') != 'armed', interlock=pd.get('interlock', ''))


def observer_cost_us() -> float:
    """CPU per sample of the motion observer's update [µs] (the default rig at 2 kHz, best of
    5 runs of 20,000 samples)."""
    from bench_inprocess import best as _best
    from ehcascade_ros.core.observer import MotionObserver, ObserverParams
    from ehcascade_ros.core.rig import SensorChainParams
    obs = MotionObserver(ObserverParams(), SensorChainParams(), 12.0, 0.5 * (1.0e-3 + 1.0e-3),
                         5e-4)
    xs = [1e-3 * math.sin(k / 50.0) for k in range(20000)]
    acc = [-0.4 * math.sin(k / 50.0) for k in range(20000)]

    def run():
        for x, a in zip(xs, acc):
            obs.update(x, a)
    return _best(run, 5) / len(xs) * 1e6


def twin_error(files) -> float:
    """Max error [mm] of the run's lockstep twin (the in-process runner, same files and delay)."""
    return run_scenario(Scenario.from_files(files)).metrics['max_error_mm']


def recorded_run(path) -> dict:
    """Metrics and the plant's final counters of a recording."""
    from ehcascade_ros.recording.run import load_run
    from ehcascade_ros.tools.report import run_metrics
    run = load_run(path)
    return dict(metrics=run_metrics(run), plant=run.diagnostics.get('plant', {}), run=run)


def recorded_positions(path):
    from ehcascade_ros.recording.run import load_run
    return load_run(path).series['x_meas']


def pingpong(tmp, n=3000):
    """Median and p99 one-hop latency [µs] of a Python ping-pong over the same DDS."""
    code = r'''
import rclpy, sys, time
from rclpy.node import Node
from rclpy.experimental import EventsExecutor
from sensor_msgs.msg import JointState
from ehcascade_ros.nodes.common import SAMPLE_QOS
rclpy.init()
role, n = sys.argv[1], int(sys.argv[2])
node = Node('bench_' + role)
ex = EventsExecutor(); ex.add_node(node)
if role == 'echo':
    pub = node.create_publisher(JointState, 'bench_pong', SAMPLE_QOS)
    node.create_subscription(JointState, 'bench_ping', pub.publish, SAMPLE_QOS)
    t0 = time.time()
    while time.time() - t0 < 60: ex.spin_once(timeout_sec=0.1)
else:
    pub = node.create_publisher(JointState, 'bench_ping', SAMPLE_QOS)
    got = []
    node.create_subscription(JointState, 'bench_pong', lambda m: got.append(time.perf_counter()), SAMPLE_QOS)
    while pub.get_subscription_count() < 1: ex.spin_once(timeout_sec=0.05)
    t = time.time()
    while time.time() - t < 1.0: ex.spin_once(timeout_sec=0.05)
    m = JointState(name=['piston'], position=[0.0]); r = []
    for i in range(n):
        got.clear(); t = time.perf_counter(); m.header.stamp.nanosec = i; pub.publish(m)
        while not got: ex.spin_once(timeout_sec=1.0)
        r.append((got[0] - t) / 2 * 1e6)
    r.sort(); print(r[len(r) // 2], r[int(len(r) * 0.99)])
'''
    env = private_dds_env(dict(os.environ), int(os.environ['ROS_DOMAIN_ID']) + 1)
    env['PYTHONPATH'] = str(REPO)
    echo = subprocess.Popen([sys.executable, '-c', code, 'echo', '0'], env=env,
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        out = subprocess.run([sys.executable, '-c', code, 'ping', str(n)], env=env, text=True,
                             capture_output=True, timeout=120).stdout.split()
    finally:
        os.killpg(echo.pid, 2)
        echo.wait()
    return float(out[0]), float(out[1])


def delivery_cost(n=10000, rate=2000.0):
    """CPU per message [µs] of a bare rclpy publisher and subscriber (EventsExecutor, the nodes'
    QoS) in two processes at the control rate: the publisher's CPU inside publish() and the
    subscriber's process CPU per message taken (its wake-up included: one wake a message, as on the
    control path). The cost of each delivery the graph makes, without any of its work."""
    code = r'''
import rclpy, sys, time
from rclpy.node import Node
from rclpy.experimental import EventsExecutor
from sensor_msgs.msg import JointState
from ehcascade_ros.nodes.common import SAMPLE_QOS
rclpy.init()
role, n, rate = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
node = Node('bench_cost_' + role)
ex = EventsExecutor(); ex.add_node(node)
if role == 'take':
    got, last = [0], [-1]
    def take(m):
        got[0] += 1; last[0] = m.header.stamp.nanosec
    node.create_subscription(JointState, 'bench_cost', take, SAMPLE_QOS)
    print('ready', flush=True)
    while got[0] < 1: ex.spin_once(timeout_sec=1.0)
    c0, first = time.process_time(), got[0]
    while last[0] < n - 1: ex.spin_once(timeout_sec=1.0)   # up to the last one, however many came
    print((time.process_time() - c0) / (got[0] - first) * 1e6, flush=True)
else:
    pub = node.create_publisher(JointState, 'bench_cost', SAMPLE_QOS)
    while pub.get_subscription_count() < 1: ex.spin_once(timeout_sec=0.05)
    m = JointState(name=['piston'], position=[0.0]); spent = 0.0; t0 = time.monotonic()
    for i in range(n):
        m.header.stamp.nanosec = i; m.position = [i * 1e-6]
        c = time.thread_time(); pub.publish(m); spent += time.thread_time() - c
        due = t0 + (i + 1) / rate
        time.sleep(max(0.0, due - time.monotonic()))   # pacing to the rate: the stimulus
    print(spent / n * 1e6, flush=True)
    from rclpy.duration import Duration
    pub.wait_for_all_acked(Duration(seconds=30))   # the last one delivered before this exits
'''
    env = private_dds_env(dict(os.environ), int(os.environ['ROS_DOMAIN_ID']) + 2)
    env['PYTHONPATH'] = str(REPO)
    take = subprocess.Popen([sys.executable, '-c', code, 'take', str(n), str(rate)], env=env,
                            start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
    try:
        assert take.stdout.readline().strip() == 'ready'
        pub = subprocess.run([sys.executable, '-c', code, 'publish', str(n), str(rate)], env=env,
                             text=True, capture_output=True, timeout=120).stdout.split()
        take_us = float(take.communicate(timeout=60)[0].split()[0])
    finally:
        if take.poll() is None:
            os.killpg(take.pid, 2)
            take.wait()
    return float(pub[0]), take_us


def hops(col):
    """Per-link latency [µs] seen by an observer: /lvdt k -> /desired_force k (plant to position
    loop, including its work), -> /servovalve_current k (to the force loop), -> /lvdt k+1 (to the
    plant, including its period). The observer's own delivery delay cancels in each difference."""
    a = col.arrivals
    stamps = sorted(a['lvdt'])
    links = {'plant -> position_loop': [], 'position_loop -> force_loop': [],
             'force_loop -> plant': []}
    for s, s_next in zip(stamps, stamps[1:]):
        try:
            t0, t1, t2, t3 = a['lvdt'][s], a['desired_force'][s], a['current'][s], a['lvdt'][s_next]
        except KeyError:
            continue
        links['plant -> position_loop'].append((t1 - t0) * 1e6)
        links['position_loop -> force_loop'].append((t2 - t1) * 1e6)
        links['force_loop -> plant'].append((t3 - t2) * 1e6)
    return {k: (float(np.median(v)), float(np.percentile(v, 99))) for k, v in links.items() if v}


def realtime(tmp, seconds):
    """1 kHz real time, gains for 1 kHz (K/Phi 500 1/s), interlocks off so a slow chain is counted,
    not stopped: period jitter from the recorded wall-clock stamps, late commands from the plant."""
    files = extra(tmp, 'rt', '/**:\n  ros__parameters:\n    use_sim_time: false\n'
                  '    control_rate: 1000.0\nplant:\n  ros__parameters:\n    mode: realtime\n'
                  f'    duration: {float(seconds)!r}\n    interlocks: false\n'
                  'force_loop:\n  ros__parameters:\n    K: 1.5e+6\n    phi: 3000.0\n'
                  'position_loop:\n  ros__parameters:\n    k_p: 3.0e+5\n    k_v: 2000.0\n')
    r = graph(files, tmp, 'rt', record=True)
    from ehcascade_ros.recording.run import load_run
    run = load_run(r['recording'])
    st = run.series['stamp_ns']
    jitter = np.abs(np.diff(st) / 1e3 - 1000.0)     # µs off the 1 ms period
    late = int(run.diagnostics['plant']['late_commands'])
    return dict(jitter_p50_us=float(np.median(jitter)), jitter_p99_us=float(np.percentile(jitter, 99)),
                jitter_max_us=float(np.max(jitter)), late_share=late / len(st), samples=len(st))


def report_memory(path):
    """Peak RSS [MiB] of the report command on a recording, run as its own process."""
    env = private_dds_env(workspace_env(INSTALL), int(os.environ['ROS_DOMAIN_ID']))
    with tempfile.TemporaryDirectory() as d:
        code = ('import resource, subprocess, sys; p = subprocess.run(sys.argv[1:], '
                'capture_output=True); print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss,'
                ' p.returncode)')
        out = subprocess.run([sys.executable, '-c', code, find_executable(env, 'report'), str(path),
                              '--out', d], env=env, capture_output=True, text=True,
                             timeout=1800).stdout.split()
    return int(out[0]) / 1024.0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('--quick', action='store_true', help='shorter runs (no 60 s runs)')
    ap.add_argument('--only', choices=('batch', 'realtime'),
                    help='only the batch core and sweep figures, or only the composed rig in '
                         'real time (five runs on sim, one over udp)')
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix='ehcascade_bench_'))
    F: dict[str, object] = {}
    rows = []

    def row(name, value, unit, target='', note=''):
        rows.append((name, value, unit, target, note))

    if args.only == 'realtime':
        realtime_figures(tmp, F, row, 10 if args.quick else 60)
        return print_figures(F, rows)
    batch_figures(tmp, F, row)
    if args.only == 'batch':
        return print_figures(F, rows)

    # in-process
    rtf, wall, res = inprocess(duration_file(tmp, 10), repeat=3)
    F['inprocess_rtf_2khz'] = rtf
    row('in-process real-time factor, 2 kHz, 10 s', f'{rtf:.1f}', '-', '>= 10')
    from bench_inprocess import best as _best  # plant cost per control period
    from ehcascade_ros.core.plant import Plant
    sc = Scenario.from_files(BASE)
    cur = [float(c) for c in res.series['current'][:4000]]

    def plant_only():
        pl = Plant(sc.plant, 1 / 2000.0)
        for c in cur:
            pl.advance(c)
    F['plant_cost_us_per_period'] = _best(plant_only, 5) / len(cur) * 1e6
    row('plant cost per 0.5 ms control period (4 RK4 steps)', f'{F["plant_cost_us_per_period"]:.1f}',
        'µs')
    F['observer_cost_us_per_sample'] = observer_cost_us()
    row('motion observer cost per sample (velocity estimate, 2 kHz)',
        f'{F["observer_cost_us_per_sample"]:.1f}', 'µs')
    lengths = [1, 10] if args.quick else [1, 10, 60]
    for L in lengths:
        F[f'inprocess_wall_s_{L}s'] = inprocess(duration_file(tmp, L))[1]
        row(f'in-process wall time, {L} s at 2 kHz', f'{F[f"inprocess_wall_s_{L}s"]:.2f}', 's')
    for rate in (1000.0, 2000.0, 5000.0):
        k = int(rate / 1000)
        F[f'inprocess_rtf_{k}khz'] = inprocess(duration_file(tmp, 2, rate))[0]
        row(f'in-process real-time factor, {k} kHz', f'{F[f"inprocess_rtf_{k}khz"]:.1f}', '-')

    # graph, recording on: 10 s at 2 kHz, with the equivalence check
    g10 = graph(duration_file(tmp, 10), tmp, 'graph10')
    F['graph_rtf_2khz'] = 10.0 / g10['wall']
    row('graph real-time factor, 2 kHz, lockstep, recording on', f'{F["graph_rtf_2khz"]:.2f}', '-',
        '>= 0.6', 'CPU-bound: see per-node CPU below')
    x_graph = recorded_positions(g10['recording'])
    x_in = run_scenario(Scenario.from_files(duration_file(tmp, 10))).series['x_meas']
    F['graph_vs_inprocess_max_diff_m'] = float(np.max(np.abs(x_graph - x_in)))
    row('graph vs in-process, max position difference', f'{F["graph_vs_inprocess_max_diff_m"]:.3g}',
        'm', '0 (bit-identical)')
    F['graph_over_inprocess_wall'] = g10['wall'] / inprocess(duration_file(tmp, 10))[1]
    row('graph / in-process wall-time ratio', f'{F["graph_over_inprocess_wall"]:.0f}', '-')
    for n, c in g10['cpu'].items():
        F[f'cpu_us_per_sample_{n}'] = c / 20000 * 1e6
        row(f'  CPU per sample: {n}', f'{F[f"cpu_us_per_sample_{n}"]:.0f}', 'µs')
    total_cpu = sum(g10['cpu'].values()) / 20000          # CPU seconds per sample, all nodes
    F['graph_rtf_bound_2_cores'] = 2.0 / (total_cpu * 2000.0)
    row('  bound on 2 cores from that CPU (2 / CPU per simulated second)',
        f'{F["graph_rtf_bound_2_cores"]:.2f}', '-')
    for n, kib in g10['peak_rss_kib'].items():
        F[f'peak_rss_mib_{n}'] = kib / 1024
        row(f'  peak RSS: {n}', f'{kib / 1024:.0f}', 'MiB')
    from ehcascade_ros.recording.mcapio import read_info
    info = read_info(g10['recording'])
    total = sum(info.counts.values())
    F['recording_msgs_per_s'] = total / g10['wall']
    F['recorder_cpu_share'] = g10['cpu']['recorder'] / g10['wall']
    row('recording: messages per second sustained', f'{F["recording_msgs_per_s"]:.0f}', '1/s')
    row('recording: recorder CPU share (of one core)', f'{100 * F["recorder_cpu_share"]:.0f}', '%')
    from ehcascade_ros.recording.run import load_run
    run10 = load_run(g10['recording'])
    published = {}
    for values in run10.diagnostics.values():
        for k, v in values.items():
            if k.startswith('published '):
                published[k.split(' ', 1)[1]] = int(v)
    lost = sum(max(0, published[t] - info.counts.get(t, 0)) for t in published)
    F['recording_lost_messages'] = lost
    row('recording: messages lost (published - recorded)', str(lost), '-', '0')

    # scaling of the graph
    for L in ([1] if args.quick else [1, 60]):
        r = graph(duration_file(tmp, L), tmp, f'graph{L}', sample_rss=(L == 60))
        F[f'graph_wall_s_{L}s'] = r['wall']
        row(f'graph wall time, {L} s at 2 kHz', f'{r["wall"]:.1f}', 's')
        if L == 60:
            for n, series in r['rss_series'].items():
                mib = [kib / 1024 for _, kib in series]
                F[f'rss_growth_mib_{n}_60s'] = mib[-1] - mib[0]
                row(f'  {n} RSS over the 60 s run (first -> last sample)',
                    f'{mib[0]:.0f} -> {mib[-1]:.0f}', 'MiB', 'flat')
            F['report_peak_rss_mib_60s_log'] = report_memory(r['recording'])
            F['report_peak_rss_mib_10s_log'] = report_memory(g10['recording'])
            row('report command peak RSS: 10 s log / 60 s log',
                f'{F["report_peak_rss_mib_10s_log"]:.0f} / {F["report_peak_rss_mib_60s_log"]:.0f}',
                'MiB', 'bounded')
    F['graph_wall_s_10s'] = g10['wall']
    for rate in (1000.0, 5000.0):
        k = int(rate / 1000)
        r = graph(duration_file(tmp, 2, rate), tmp, f'graph_{k}k', record=True)
        F[f'graph_rtf_{k}khz'] = 2.0 / r['wall']
        row(f'graph real-time factor, {k} kHz', f'{F[f"graph_rtf_{k}khz"]:.2f}', '-')

    # the composed rig, lockstep
    wall, rec = rig(duration_file(tmp, 10), tmp, 'rig10', record=True)
    F['rig_rtf_2khz'] = 10.0 / wall
    row('rig (composed) real-time factor, 2 kHz, lockstep, recording on', f'{F["rig_rtf_2khz"]:.2f}',
        '-', '>= 3.0')
    F['rig_vs_inprocess_max_diff_m'] = float(np.max(np.abs(recorded_positions(rec) - x_in)))
    row('rig vs in-process, max position difference', f'{F["rig_vs_inprocess_max_diff_m"]:.3g}',
        'm', '0')
    wall, _ = rig(duration_file(tmp, 10), tmp, 'rig10n', record=False)
    F['rig_rtf_2khz_no_recording'] = 10.0 / wall
    row('rig (composed) real-time factor, 2 kHz, lockstep, no recording',
        f'{F["rig_rtf_2khz_no_recording"]:.2f}', '-')

    # real time: the floor, then the composed rig and the separate graph beside it
    fl = floor(2000.0, 20.0)
    F['floor_late_share_2khz'] = fl['late_share']
    F['floor_late_p99_ms_2khz'], F['floor_late_max_ms_2khz'] = fl['p99'] * 1e3, fl['max'] * 1e3
    row('floor: bare loop at 2 kHz, 20 s: ticks > 1 period late (p99 / max lateness)',
        f'{100 * fl["late_share"]:.2f} % ({fl["p99"] * 1e3:.2f} / {fl["max"] * 1e3:.1f} ms)', '-',
        'the floor')
    secs = 10 if args.quick else 60
    d_rig = 1
    files = rt_files(tmp, 'rig_rt', secs, d_rig)
    wall, rec, rss = rig(files, tmp, 'rig_rt', record=True, sample_rss=True)
    rr = recorded_run(rec)
    pd = rr['plant']
    # every tick counts: a tick skipped (its answer could no longer come in time) missed its
    # deadline as much as a cycle that ended after it
    skipped = int(pd.get('cycles_skipped', 0))
    ticks = int(pd.get('cycles', 0)) + skipped
    F['rig_rt_late_share_2khz'] = (int(pd.get('cycle_overruns', 0)) + skipped) / max(1, ticks)
    F['rig_rt_skipped_share_2khz'] = skipped / max(1, ticks)
    F['rig_rt_late_commands_share_2khz'] = int(pd.get('late_commands', 0)) / max(1, ticks)
    F['rig_rt_tripped'] = pd.get('interlock', '?') != 'armed'
    F['rig_rt_max_error_ratio'] = rr['metrics']['max_error_mm'] / twin_error(files)
    target = 2 * F['floor_late_share_2khz'] + 0.002
    F['rig_rt_late_within_target'] = F['rig_rt_late_share_2khz'] <= target
    row(f'rig, real time 2 kHz, d = {d_rig}, recording, {secs} s: ticks ending after their '
        f'deadline or skipped', f'{100 * F["rig_rt_late_share_2khz"]:.2f}', '%', f'<= {100 * target:.2f} '
        f'(2 x floor + 0.2)', f'skipped {100 * F["rig_rt_skipped_share_2khz"]:.2f} %, '
        f'late commands {100 * F["rig_rt_late_commands_share_2khz"]:.2f} %; '
        f'{"TRIPPED: " + pd.get("interlock", "") if F["rig_rt_tripped"] else "no trip"}')
    row('  max error / its lockstep twin', f'{F["rig_rt_max_error_ratio"]:.3f}', '-', '<= 1.25')
    F['rig_rt_cycle_start_lateness_p99_ms'] = float(pd.get('cycle_start_lateness_p99_ms', 'nan'))
    F['rig_rt_cycle_time_p50_ms'] = float(pd.get('cycle_time_p50_ms', 'nan'))
    row('  cycle start after its tick p99 / cycle time p50',
        f'{F["rig_rt_cycle_start_lateness_p99_ms"]:.3f} / {F["rig_rt_cycle_time_p50_ms"]:.3f}', 'ms')
    from ehcascade_ros.recording.mcapio import read_info as _ri
    counts = _ri(rec).counts
    pub = {k.split(' ', 1)[1]: int(v) for k, v in
           rr['run'].diagnostics.get('rig_publisher', {}).items() if k.startswith('published ')}
    F['rig_rt_recorded_equals_published'] = all(counts.get(t, 0) == n for t, n in pub.items()) \
        and bool(pub)
    F['rig_rt_samples_not_published'] = int(pd.get('samples_not_published', -1))
    row('  recorder received = published, every topic (samples not handed over)',
        f'{F["rig_rt_recorded_equals_published"]} ({F["rig_rt_samples_not_published"]})', '-',
        'True (0)')
    for name, series in rss.items():
        if len(series) >= 2:
            F[f'rig_rt_rss_growth_mib_{name}'] = (series[-1] - series[1]) / 1024
            row(f'  {name} RSS over the run (from 5 s on)',
                f'{series[1] / 1024:.0f} -> {series[-1] / 1024:.0f}', 'MiB', 'flat')

    realtime_figures(tmp, F, row, secs)

    # the separate-process graph in real time, recording on, d = 1 ... 4
    gsecs = 5 if args.quick else 30
    F['graph_rt_delay_periods'] = None
    for d in (1, 2, 3, 4):
        files = rt_files(tmp, f'graph_rt{d}', gsecs, d)
        try:
            r = graph(files, tmp, f'graph_rt{d}', record=True)
            rr = recorded_run(r['recording'])
        except RuntimeError as exc:
            row(f'graph, real time 2 kHz, d = {d}', 'failed', '', '', str(exc)[:60])
            continue
        pd = rr['plant']
        n = max(1, int(pd.get('sample', 0)))
        late = int(pd.get('late_commands', 0)) / n
        ratio = rr['metrics']['max_error_mm'] / twin_error(files)
        tripped = pd.get('interlock', '?') != 'armed'
        F[f'graph_rt_late_share_2khz_d{d}'], F[f'graph_rt_max_error_ratio_d{d}'] = late, ratio
        works = not tripped and late <= 0.01 and ratio <= 1.5
        row(f'graph, real time 2 kHz, d = {d}, recording, {gsecs} s: late commands '
            f'(max error / twin)', f'{100 * late:.1f} % ({ratio:.2f})', '-',
            '<= 1 % (<= 1.5)', 'TRIPPED: ' + pd.get('interlock', '') if tripped else 'no trip')
        if works and F['graph_rt_delay_periods'] is None:
            F['graph_rt_delay_periods'] = d
            F['graph_rt_late_share_2khz'], F['graph_rt_max_error_ratio'] = late, ratio
    if F['graph_rt_delay_periods'] is None:
        F['graph_rt_late_share_2khz'] = F['graph_rt_late_share_2khz_d4']
        F['graph_rt_max_error_ratio'] = F['graph_rt_max_error_ratio_d4']
    # with gains made for the rate: where the message cost allows it (250 Hz, the PIDF's three
    # nodes), at the edge (500 Hz), and 1 kHz beside them; the cascade reported at each
    for rate, controller, key in ((250.0, 'pidf', '250hz'), (250.0, 'adaptive_robust', None),
                                  (500.0, 'pidf', '500hz'), (500.0, 'adaptive_robust',
                                                             '500hz_adaptive_robust'),
                                  (1000.0, 'adaptive_robust', '1khz')):
        tag = f'graph_rt_{int(rate)}_{controller}'
        try:
            g = graph_realtime(tmp, tag, 30, 1, rate, controller)
        except RuntimeError as exc:
            row(f'graph, real time {rate:g} Hz, {controller}', 'failed', '', '', str(exc)[:60])
            if key:
                F[f'graph_rt_tripped_{key}'] = True
            continue
        if key:
            F[f'graph_rt_late_share_{key}'] = g['late']
            F[f'graph_rt_max_error_ratio_{key}'] = g['ratio']
            F[f'graph_rt_tripped_{key}'] = g['tripped']
        row(f'graph, real time {rate:g} Hz, {controller}, designed gains, d = 1, recording, 30 s: '
            f'late commands (max error / twin)', f'{100 * g["late"]:.1f} % ({g["ratio"]:.2f})', '-',
            '<= 1 % (<= 1.5)' if key == '250hz' else '',
            f'max error {g["error"]:.3f} mm; '
            + ('TRIPPED: ' + g['interlock'] if g['tripped'] else 'no trip'))

    # the predictor, in-process (deterministic)
    worst = {1: 0.0, 3: 0.0}
    for scen in ('nominal', 'cv_friction', 'supply_valve'):
        sfiles = [CONFIG / 'scenarios' / 'nominal.yaml'] + (
            [CONFIG / 'scenarios' / f'{scen}.yaml'] if scen != 'nominal' else []) + \
            [CONFIG / 'gains' / 'rate_aware.yaml', CONFIG / 'controllers' / 'robust.yaml']
        base = twin_error(sfiles)
        for d in (1, 3):
            f = tmp / f'pred_{scen}_{d}.yaml'
            f.write_text(f'/**:\n  ros__parameters:\n    command_delay: {d}\n')
            worst[d] = max(worst[d], twin_error(sfiles + [f]) / base)
    F['predictor_error_ratio_d1'], F['predictor_error_ratio_d3'] = worst[1], worst[3]
    row('predictor: robust max error at d = 1 / d = 3 over d = 0 (worst of 3 scenarios)',
        f'{worst[1]:.2f} / {worst[3]:.2f}', '-', '<= 2.0 / <= 3.0')

    # latency: the graph's links and the ping-pong floor, in the same run
    r = graph(duration_file(tmp, 4), tmp, 'hops', record=False, collect=True)
    for link, (med, p99) in hops(r['collector']).items():
        key = link.replace(' -> ', '_to_')
        F[f'hop_us_median_{key}'], F[f'hop_us_p99_{key}'] = med, p99
        row(f'hop {link} (median / p99)', f'{med:.0f} / {p99:.0f}', 'µs')
    med, p99 = pingpong(tmp)
    F['pingpong_hop_us_median'], F['pingpong_hop_us_p99'] = med, p99
    row('Python ping-pong over the same DDS, one hop (median / p99)', f'{med:.0f} / {p99:.0f}',
        'µs', 'floor')
    pub_us, take_us = delivery_cost()
    F['delivery_publish_cpu_us'], F['delivery_take_cpu_us'] = pub_us, take_us
    row('one delivery at 2 kHz, bare rclpy pair: CPU to publish / to take (with its wake-up)',
        f'{pub_us:.0f} / {take_us:.0f}', 'µs', '-',
        f'{1e6 / (2000 * take_us):.1f} takes a sample fill 1 core')

    # real time at 1 kHz
    rt = realtime(tmp, 10 if args.quick else 30)
    for k, v in rt.items():
        F[f'realtime_1khz_{k}'] = v
    row('real time 1 kHz: period jitter p50 / p99 / max',
        f'{rt["jitter_p50_us"]:.0f} / {rt["jitter_p99_us"]:.0f} / {rt["jitter_max_us"]:.0f}', 'µs')
    row('real time 1 kHz: share of late commands', f'{100 * rt["late_share"]:.1f}', '%')

    return print_figures(F, rows)


def batch_figures(tmp: Path, F: dict, row) -> None:
    """The batch core's real-time factor beside the scalar runner's, in the same run, and the
    sweep's throughput on a LocalCluster."""
    from ehcascade_ros.core import batch
    F['batch_compile_or_load_s'] = batch.compile_batch_core()
    sc = Scenario.from_files(BASE)
    walls = []
    for _ in range(30):
        t0 = time.perf_counter()
        batch.run_scenario_fast(sc)
        walls.append(time.perf_counter() - t0)
    walls.sort()
    F['batch_rtf_2khz'] = sc.run.duration / walls[0]
    F['batch_rtf_2khz_median'] = sc.run.duration / walls[len(walls) // 2]
    scalar = inprocess(BASE, repeat=3)[0]
    F['batch_over_scalar_speed'] = F['batch_rtf_2khz'] / scalar
    row('batch core (compiled), nominal 1.2 s at 2 kHz: real-time factor (best / median of 30)',
        f'{F["batch_rtf_2khz"]:.0f} / {F["batch_rtf_2khz_median"]:.0f}', '-', '>= 200',
        f'{F["batch_over_scalar_speed"]:.0f}x the scalar runner in this run ({scalar:.1f})')
    row('batch core: compile, or load from its cache', f'{F["batch_compile_or_load_s"]:.1f}', 's')
    sweep_figures(tmp, F, row)


def rig_rt_figures(rr: dict, files) -> dict:
    """Late share (cycles ending after their deadline + skipped, of every tick), max error over
    the lockstep twin's, trip, of a real-time rig recording."""
    pd = rr['plant']
    skipped = int(pd.get('cycles_skipped', 0))
    ticks = int(pd.get('cycles', 0)) + skipped
    return dict(late_share=(int(pd.get('cycle_overruns', 0)) + skipped) / max(1, ticks),
                max_error_ratio=rr['metrics']['max_error_mm'] / twin_error(files),
                tripped=pd.get('interlock', '?') != 'armed')


def hil(files, tmp, tag):
    """``hil --mode clock`` on a free loopback port, in its own process: (process, port)."""
    env = private_dds_env(workspace_env(INSTALL), int(os.environ['ROS_DOMAIN_ID']))
    port_file = tmp / f'{tag}.port'
    port_file.unlink(missing_ok=True)      # (a stale one would name another run's port)
    p = subprocess.Popen([find_executable(env, 'hil'), '--mode', 'clock', '--bind',
                          '127.0.0.1:0', '--port-file', str(port_file)]
                         + sum((['--params-file', str(f)] for f in files), []),
                         env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         start_new_session=True)
    t0 = time.monotonic()
    while not port_file.exists():       # written whole once the socket is bound
        if p.poll() is not None or time.monotonic() - t0 > 60:
            raise RuntimeError(f'hil did not start: {p.communicate()[0][-2000:]}')
        time.sleep(0.01)
    return p, int(port_file.read_text())


def realtime_figures(tmp: Path, F: dict, row, secs: float) -> None:
    """The composed rig in real time at 2 kHz, d = 1, recording, ``secs`` s a run: five runs in a
    row on the simulated hardware, the floor (10 s) measured before and after each, then one over
    the udp component against hil in a second process (its clock paces the rig), the floor
    before and after it."""
    floors = [floor(2000.0, 10.0)['late_share']]
    runs = []
    for i in range(5):
        files = rt_files(tmp, f'rig_rep{i}', secs, 1)
        _, rec = rig(files, tmp, f'rig_rep{i}', record=True)
        fig = rig_rt_figures(recorded_run(rec), files)
        floors.append(floor(2000.0, 10.0)['late_share'])
        fig.update(floor_before=floors[-2], floor_after=floors[-1])
        fig['within'] = (fig['late_share'] <= 2 * max(floors[-2:]) + 0.002 and
                         fig['max_error_ratio'] <= 1.25 and not fig['tripped'])
        runs.append(fig)
        row(f'rig repeat {i + 1}/5, real time 2 kHz, d = 1, recording, {secs:g} s: late '
            f'(max error / twin)', f'{100 * fig["late_share"]:.2f} % ({fig["max_error_ratio"]:.2f})',
            '-', f'<= {100 * (2 * max(floors[-2:]) + 0.002):.2f} % (<= 1.25)',
            f'floors {100 * floors[-2]:.2f} / {100 * floors[-1]:.2f} %'
            + ('; TRIPPED' if fig['tripped'] else ''))
    F['rig_rt_repeat'] = [{k: (round(v, 6) if isinstance(v, float) else v) for k, v in r.items()
                           if k != 'within'} for r in runs]
    F['rig_rt_repeat_within_target'] = all(r['within'] for r in runs)

    # over UDP: hil (the simulated rig on its own clock) in a second process
    fl0 = floor(2000.0, 10.0)['late_share']
    base = rt_files(tmp, 'rig_udp_hil', secs, 1)
    server, port = hil(base, tmp, 'rig_udp')
    udp = tmp / 'rig_udp_hw.yaml'
    udp.write_text('plant:\n  ros__parameters:\n    hardware: udp\n    hardware_parameters: '
                   f"['address:=127.0.0.1:{port}', 'bind:=127.0.0.1:0']\n")
    files = base + [udp]
    try:
        _, rec = rig(files, tmp, 'rig_udp', record=True)
    finally:
        hil_out = server.communicate(timeout=60)[0]
    fl1 = floor(2000.0, 10.0)['late_share']
    rr = recorded_run(rec)
    pd = rr['plant']
    ticks = max(1, int(pd.get('sample', 0)))
    # late: a tick whose command had not reached the hil by the tick (the hil's count; a tick
    # whose sample the rig never computed, lost or overtaken while it was behind, is one too)
    F['rig_udp_late_share_2khz'] = int(pd.get('rig_late_commands', 0)) / ticks
    F['rig_udp_ticks_missed_share'] = int(pd.get('hardware_ticks_missed', 0)) / ticks
    F['rig_udp_frames_lost_share'] = int(pd.get('frames_lost', 0)) / ticks
    F['rig_udp_max_error_ratio'] = rr['metrics']['max_error_mm'] / twin_error(base)
    F['rig_udp_tripped'] = pd.get('interlock', '?') != 'armed'
    F['rig_udp_floor_late_share_2khz'] = max(fl0, fl1)
    F['rig_udp_late_within_target'] = F['rig_udp_late_share_2khz'] <= 2 * max(fl0, fl1)
    row(f'rig over udp, hil in a second process, real time 2 kHz, d = 1, recording, {secs:g} s: '
        f'late commands at the hil',
        f'{100 * F["rig_udp_late_share_2khz"]:.2f}', '%', f'<= {200 * max(fl0, fl1):.2f} (2 x floor)',
        f'floors {100 * fl0:.2f} / {100 * fl1:.2f} %; '
        + ('TRIPPED: ' + pd.get('interlock', '') if F['rig_udp_tripped'] else 'no trip'))
    row('  frames lost (ticks the rig did not compute: lost or overtaken)',
        f'{100 * F["rig_udp_frames_lost_share"]:.3f} ({100 * F["rig_udp_ticks_missed_share"]:.3f})',
        '%', '<= 0.1')
    row('  max error / its lockstep twin', f'{F["rig_udp_max_error_ratio"]:.3f}', '-', '<= 1.25')
    summary = [ln for ln in hil_out.splitlines() if 'late commands' in ln]
    if summary:
        row('  the hil says', summary[-1].replace('hil: ', '')[:60], '', '')


def print_figures(F: dict, rows: list) -> int:
    print(f'machine: {platform.machine()}, {os.cpu_count()} CPUs, Python '
          f'{platform.python_version()}; {time.strftime("%Y-%m-%d")}')
    w = max(len(r[0]) for r in rows)
    print(f'{"figure":<{w}}  {"measured":>14} {"unit":<5} {"target":<18} note')
    for name, value, unit, target, note in rows:
        print(f'{name:<{w}}  {value:>14} {unit:<5} {target:<18} {note}')
    print(json.dumps({k: (round(v, 6) if isinstance(v, float) else v) for k, v in F.items()}))
    missed = [f'{key} = {F.get(key)!r} (target: {text})' for key, ok, text in TARGETS
              if key in F and not _meets(F[key], ok)]
    for m in missed:
        print(f'MISSED: {m}')
    return 1 if missed else 0


def _meets(value, ok) -> bool:
    try:
        return bool(ok(value))
    except TypeError:           # a figure that could not be measured (None)
        return False


#: the targets a figure must meet (checked where it was measured): key, predicate, the target
TARGETS = (
    ('inprocess_rtf_2khz', lambda v: v >= 10.0, '>= 10'),
    ('batch_rtf_2khz', lambda v: v >= 200.0, '>= 200'),
    ('sweep_10k_wall_s', lambda v: v <= 60.0, '<= 60 s'),
    ('sweep_10k_client_peak_rss_mib', lambda v: v <= 300.0, '<= 300 MiB'),
    ('graph_vs_inprocess_max_diff_m', lambda v: v == 0.0, '0, bit-identical'),
    ('recording_lost_messages', lambda v: v == 0, '0'),
    ('rig_rtf_2khz', lambda v: v >= 3.0, '>= 3.0'),
    ('rig_vs_inprocess_max_diff_m', lambda v: v == 0.0, '0'),
    ('rig_rt_tripped', lambda v: v is False, 'no trip'),
    ('rig_rt_late_within_target', lambda v: v is True, 'late ticks <= 2 x the floor + 0.2 %'),
    ('rig_rt_max_error_ratio', lambda v: v <= 1.25, '<= 1.25 x its lockstep twin'),
    ('rig_rt_repeat_within_target', lambda v: v is True,
     'each of five runs: late <= 2 x the worse floor + 0.2 %, error <= 1.25 x twin, no trip'),
    ('rig_udp_late_within_target', lambda v: v is True, 'late <= 2 x the floor'),
    ('rig_udp_frames_lost_share', lambda v: v <= 0.001, '<= 0.1 %'),
    ('rig_udp_max_error_ratio', lambda v: v <= 1.25, '<= 1.25 x its lockstep twin'),
    ('rig_udp_tripped', lambda v: v is False, 'no trip'),
    ('graph_rt_late_share_250hz', lambda v: v <= 0.01, '<= 1 % late commands'),
    ('graph_rt_max_error_ratio_250hz', lambda v: v <= 1.5, '<= 1.5 x its lockstep twin'),
    ('graph_rt_tripped_250hz', lambda v: v is False, 'no trip'),
    ('predictor_error_ratio_d1', lambda v: v <= 2.0, '<= 2.0'),
    ('predictor_error_ratio_d3', lambda v: v <= 3.0, '<= 3.0'),
)


def sweep_figures(tmp: Path, F: dict, row) -> None:
    """`sweep` as a user runs it (its own process, the default LocalCluster, the compiled core
    loaded from its cache, which batch_figures filled): a 10,000-run Monte Carlo of the nominal
    1.2 s scenario with the robust cascade (the plant_and_sensors spread), and 2,000 runs of it at
    1 and at 2 workers for the runs/s (the same design's first points)."""
    def study(n):
        f = tmp / f'bench_mc_{n}.yaml'
        f.write_text(f'name: bench_mc_{n}\nbase:\n  name: nominal\n  scenario: [nominal]\n'
                     f'  gains: rate_aware\ncontrollers: [robust]\ndesign:\n  kind: monte_carlo\n'
                     f'  n: {n}\n  seed: 15\n  spread: plant_and_sensors\n')
        return f

    env = dict(os.environ, PYTHONPATH=str(REPO))

    def sweep(n, workers=None):
        out = tmp / f'sweep_{n}_{workers}'
        summary = tmp / f'sweep_{n}_{workers}.json'
        cmd = [sys.executable, '-m', 'ehcascade_ros.tools.sweep', str(study(n)), '--out', str(out),
               '--no-progress', '--summary-json', str(summary)]
        if workers is not None:
            cmd += ['--workers', str(workers)]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
        return dict(json.loads(summary.read_text()), process_wall_s=wall)

    big = sweep(10000)
    F['sweep_10k_wall_s'] = big['process_wall_s']
    F['sweep_10k_runs_per_s'] = big['runs_per_s']
    F['sweep_10k_client_peak_rss_mib'] = big['peak_rss_mib']
    F['sweep_10k_failures'] = big['failures']
    row('sweep: 10,000-run Monte Carlo, nominal 1.2 s, robust, default LocalCluster: wall',
        f'{big["process_wall_s"]:.1f}', 's', '<= 60',
        f'{big["workers"]} workers, {big["runs_per_s"]:.0f} runs/s in the runs, '
        f'{big["failures"]} failed, start-up and warm-up {big["wall_s"] - big["compute_s"]:.1f} s')
    row('sweep: client peak RSS at 10,000 rows', f'{big["peak_rss_mib"]:.0f}', 'MiB', '<= 300')
    for w in (1, 2):
        r = sweep(2000, w)
        F[f'sweep_runs_per_s_{w}w'] = r['runs_per_s']
        row(f'sweep: runs/s at {w} worker{"s" if w > 1 else ""} (2,000 runs)',
            f'{r["runs_per_s"]:.0f}', '1/s')
    F['sweep_scaling_2w_over_1w'] = F['sweep_runs_per_s_2w'] / F['sweep_runs_per_s_1w']
    row('sweep: 2 workers over 1', f'{F["sweep_scaling_2w_over_1w"]:.2f}', '-', '',
        '2 shared cores')


if __name__ == '__main__':
    sys.exit(main())
