"""The floor of a separate-process graph on this machine (a benchmark, not a test; `make bench-layout`).

    python test/bench_layout.py [--seconds 20] [--work-us 100]

Bare rclpy nodes in separate processes with the graph's message pattern and nothing else: each takes
its inputs of a sample (matched by stamp), spends ``--work-us`` of CPU (a stand-in for its control law
and message conversions; 100 µs is an estimate, below what the package's loops spend), and publishes
its outputs (a small ``sensor_msgs/JointState``, the nodes' QoS, EventsExecutor as the nodes use). A
"plant" publishes each sample at absolute deadlines and times the answer: a command is late at delay d
if its answer came more than d periods after the sample's tick. The recorder takes every topic.

Layouts (per sample: publishes / takes on the control path / takes by the recorder):

- ``today``: the graph as it is: three sensor topics, a reference node answering each sample, both
  loops taking the three sensors, the plant taking the current and the reference, two state topics
  (8 / 11 / 8).
- ``one_sensor``: one sensor message, the reference off the path (sent ahead in blocks, not counted),
  the force loop taking the sensors and the desired force, state topics kept (5 / 4 / 5).
- ``chain``: the least a three-process cascade can do: each stage takes only the one before it, no
  state topics (3 / 3 / 3).

Also, in the same run: the machine's floor (a bare loop waiting for absolute deadlines at 2 kHz, the
figure every real-time target is a ratio to), and each layout in lockstep at 2 kHz (the plant
publishes sample k + 1 when the answer to k has come: the real-time factor that layout allows).
Prints a table and, as its last line, the figures as one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

#: role: (inputs, outputs). The plant's first input is the answer it times.
LAYOUTS = {
    'today': {'plant': (['current', 'reference'], ['lvdt', 'p_b', 'p_t']),
              'reference': (['lvdt'], ['reference']),
              'position_loop': (['lvdt', 'p_b', 'p_t', 'reference'], ['desired_force', 'pos_state']),
              'force_loop': (['lvdt', 'p_b', 'p_t', 'desired_force'], ['current', 'force_state']),
              'recorder': (['lvdt', 'p_b', 'p_t', 'reference', 'desired_force', 'pos_state',
                            'current', 'force_state'], [])},
    'one_sensor': {'plant': (['current'], ['sensors']),
                   'position_loop': (['sensors'], ['desired_force', 'pos_state']),
                   'force_loop': (['sensors', 'desired_force'], ['current', 'force_state']),
                   'recorder': (['sensors', 'desired_force', 'pos_state', 'current',
                                 'force_state'], [])},
    'chain': {'plant': (['current'], ['sensors']),
              'position_loop': (['sensors'], ['desired_force']),
              'force_loop': (['desired_force'], ['current']),
              'recorder': (['sensors', 'desired_force', 'current'], [])},
}
DELAYS = (1, 2, 3, 4)


def _busy(seconds: float) -> None:
    end = time.thread_time() + seconds
    while time.thread_time() < end:
        pass


def role_main(role: str, layout: str, n: int, rate: float, work: float, lockstep: bool) -> None:
    """One process of the layout (run as a child of this script)."""
    import numpy as np
    import rclpy
    from rclpy.duration import Duration
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from ehcascade_ros.nodes.common import SAMPLE_QOS
    rclpy.init()
    spec = LAYOUTS[layout]
    inputs, outputs = spec[role]
    node = Node(f'bench_layout_{role}')
    ex = EventsExecutor()
    ex.add_node(node)
    pubs = [node.create_publisher(JointState, t, SAMPLE_QOS) for t in outputs]
    period = 1.0 / rate
    if role != 'plant':
        pending: dict[int, set] = {}
        newest, taken = [-1], [0]
        last_topic = 'current' if role == 'recorder' else None

        def on(msg, topic):
            k = msg.header.stamp.nanosec
            taken[0] += 1
            if role == 'recorder':
                if topic == last_topic:
                    newest[0] = max(newest[0], k)
                return
            got = pending.setdefault(k, set())
            got.add(topic)
            if len(got) == len(inputs):
                del pending[k]
                _busy(work)
                for p in pubs:
                    p.publish(msg)
                newest[0] = k

        for t in inputs:
            node.create_subscription(JointState, t, lambda m, t=t: on(m, t), SAMPLE_QOS)
        print('ready', flush=True)
        c0 = time.process_time()
        while newest[0] < n - 1:
            ex.spin_once(timeout_sec=1.0)
        cpu = time.process_time() - c0
        for p in pubs:
            p.wait_for_all_acked(Duration(seconds=10))
        print(json.dumps(dict(cpu_us=cpu / n * 1e6, taken=taken[0])), flush=True)
        return
    arrive = np.full(n, np.nan)

    def answer(msg):
        k = msg.header.stamp.nanosec
        if np.isnan(arrive[k]):
            arrive[k] = time.monotonic()

    subs = [node.create_subscription(JointState, inputs[0], answer, SAMPLE_QOS)]
    subs += [node.create_subscription(JointState, t, lambda m: None, SAMPLE_QOS)
             for t in inputs[1:]]
    readers = {t: sum(t in ins for ins, _ in spec.values()) for t in outputs}
    deadline = time.monotonic() + 30.0
    while any(p.get_subscription_count() < readers[t] for p, t in zip(pubs, outputs)) \
            or any(s.get_publisher_count() < 1 for s in subs):
        if time.monotonic() > deadline:
            raise SystemExit(f'bench_layout: the {layout} graph did not match in 30 s')
        ex.spin_once(timeout_sec=0.05)
    # the stages' own matching, which the plant cannot see: sample 0 is sent until it is answered
    # (untimed), then the graph idles a second
    msg = JointState(name=['piston'], position=[0.0])
    while np.isnan(arrive[0]):
        if time.monotonic() > deadline:
            raise SystemExit(f'bench_layout: sample 0 of {layout} was not answered in 30 s')
        for p in pubs:
            p.publish(msg)
        ex.spin_once(timeout_sec=0.05)
    settle = time.monotonic() + 1.0
    while (wait := settle - time.monotonic()) > 0:
        ex.spin_once(timeout_sec=wait)
    sent = np.empty(n)
    t0 = time.monotonic() + 0.01
    c0 = time.process_time()
    for k in range(1, n):
        due = t0 + k * period
        if lockstep:
            while k > 0 and np.isnan(arrive[k - 1]):
                ex.spin_once(timeout_sec=1.0)
        else:
            while (wait := due - time.monotonic()) > 0:
                ex.spin_once(timeout_sec=wait)     # take answers until the absolute deadline
        msg.header.stamp.nanosec = k
        _busy(work)
        for p in pubs:
            p.publish(msg)
        sent[k] = time.monotonic()
    wall = time.monotonic() - t0 - period
    cpu = time.process_time() - c0
    end = time.monotonic() + 5.0
    while np.isnan(arrive).any() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.1)
    # real time: after the sample's tick (what the delay d must cover); lockstep: the round trip
    latency = arrive - (sent if lockstep else t0 + np.arange(n) * period)
    out = dict(cpu_us=cpu / n * 1e6, unanswered=int(np.isnan(latency).sum()),
               latency_p50_ms=float(np.nanmedian(latency) * 1e3),
               latency_p99_ms=float(np.nanpercentile(latency, 99) * 1e3))
    if lockstep:
        out['rtf'] = n * period / wall
    else:
        out['late'] = {d: float(np.mean(~(latency <= d * period))) for d in DELAYS}
    print(json.dumps(out), flush=True)


def run_layout(layout: str, rate: float, seconds: float, work_us: float, lockstep: bool,
               domain: int) -> dict:
    from ehcascade_ros.tools.graph import private_dds_env
    env = private_dds_env(dict(os.environ), domain)
    env['PYTHONPATH'] = os.pathsep.join([str(REPO)] + [p for p in [env.get('PYTHONPATH')] if p])
    n = int(seconds * rate)
    argv = [str(n), str(rate), str(work_us), '1' if lockstep else '0', layout]
    procs = {}
    try:
        for role in LAYOUTS[layout]:
            if role == 'plant':
                continue
            p = subprocess.Popen([sys.executable, __file__, '--role', role, *argv], env=env,
                                 start_new_session=True, stdout=subprocess.PIPE, text=True)
            procs[role] = p
            if p.stdout.readline().strip() != 'ready':
                raise RuntimeError(f'bench_layout: {role} of {layout} did not start')
        plant = subprocess.run([sys.executable, __file__, '--role', 'plant', *argv], env=env,
                               capture_output=True, text=True, timeout=seconds * 20 + 60)
        if plant.returncode != 0:
            raise RuntimeError(f'bench_layout: plant of {layout} failed: {plant.stderr[-500:]}')
        res = dict(plant=json.loads(plant.stdout.strip().splitlines()[-1]))
        for role, p in procs.items():
            res[role] = json.loads(p.communicate(timeout=60)[0].strip().splitlines()[-1])
        return res
    finally:
        for p in procs.values():
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
                p.wait(timeout=10)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seconds', type=float, default=20.0, help='real-time run length [s]')
    ap.add_argument('--work-us', type=float, default=100.0,
                    help="each node's CPU per sample besides its messages [µs] (estimate)")
    ap.add_argument('--role', nargs=6, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.role:
        role, n, rate, work, lockstep, layout = a.role
        role_main(role, layout, int(n), float(rate), float(work) * 1e-6, lockstep == '1')
        return 0
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    domain = int(os.environ.get('ROS_DOMAIN_ID', 150 + os.getpid() % 50))
    sys.path.insert(0, str(HERE))
    sys.path.insert(0, str(REPO))
    from bench import floor
    F: dict = {}
    fl = floor(2000.0, a.seconds)
    F['floor_late_share_2khz'] = fl['late_share']
    print(f'floor: bare loop at 2 kHz, {a.seconds:g} s: {100 * fl["late_share"]:.2f} % of ticks '
          f'more than a period late (p99 {fl["p99"] * 1e3:.2f} ms, max {fl["max"] * 1e3:.1f} ms)')
    print(f'each node spends {a.work_us:g} µs a sample besides its messages (estimate); recorder on')
    print(f'{"layout":<11} {"rate":>7} {"late commands at d = 1 / 2 / 3 / 4 [%]":>40} '
          f'{"answer p50/p99 [ms]":>20}  CPU a sample per process [µs]')
    for rate in (1000.0, 2000.0):
        for layout in LAYOUTS:
            r = run_layout(layout, rate, a.seconds, a.work_us, False, domain)
            late = r['plant']['late']
            key = f'layout_{layout}_{int(rate / 1000)}khz'
            F[key + '_late_share_d4'] = late['4']
            F[key + '_late_share_min_d'] = min(
                (d for d in DELAYS if late[str(d)] <= 0.01), default=None)
            cpu = ', '.join(f'{k} {v["cpu_us"]:.0f}' for k, v in r.items())
            print(f'{layout:<11} {rate / 1000:>4g} kHz '
                  f'{" / ".join(f"{100 * late[str(d)]:.2f}" for d in DELAYS):>40} '
                  f'{r["plant"]["latency_p50_ms"]:>9.2f}/{r["plant"]["latency_p99_ms"]:<10.2f}  {cpu}')
    for layout in LAYOUTS:
        r = run_layout(layout, 2000.0, a.seconds / 2, a.work_us, True, domain)
        F[f'layout_{layout}_lockstep_rtf_2khz'] = r['plant']['rtf']
        print(f'{layout:<11} lockstep at 2 kHz: real-time factor {r["plant"]["rtf"]:.2f} '
              f'(round trip p50 {r["plant"]["latency_p50_ms"]:.2f} ms)')
    print(json.dumps(F))
    return 0


if __name__ == '__main__':
    sys.exit(main())
