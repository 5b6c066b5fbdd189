"""Soak run (`make soak`, not a test): the composed `rig` in real time at 2 kHz, command
delay 1, recording on, for 10 minutes, with a live parameter change every second (the force loop's
K and Φ scaled together, so that k_o = K/Φ keeps its value, or the position loop's k_p; each within
0.8-1.25 × its default, inside its range), beside the machine's floor measured just before and
just after.

    python test/soak.py [--minutes 10]

Prints: trip or not, the late-cycle share against 2 × floor + 0.2 percentage points, recorder
received = published per topic, RSS of each process (rig, rig_io) at 30 s and at the end (rig_io's
target allows for the recording's chunk index, which grows with the file), the changes accepted,
answered within 5 s, and applied as the recording says, and the file read through with the mcap
library's reader and mcap_ros2's decoder (independent of the package's reader). Exits 1 naming
each missed target. Last line, and out/soak/soak.json: the figures as one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(REPO))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(200 + os.getpid() % 30))

from bench import INSTALL, _process_tree, floor, rss_kib, rt_files  # noqa: E402

from ehcascade_ros.tools.graph import find_executable, private_dds_env, workspace_env  # noqa: E402


#: RSS growth from 30 s to the end that no process may exceed [MiB] (a leak of a few bytes a cycle
#: reaches it in 10 min at 2 kHz: 5 MiB / 1.2 M cycles = 4.4 B a cycle)
RSS_GROWTH_MIB = 5.0


def independent_read(path: Path) -> dict[str, int]:
    """Messages per topic, every one decoded by mcap_ros2 from the schema text in the file."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    counts: dict[str, int] = {}
    with open(path, 'rb') as fh:
        for _, channel, _, _ in make_reader(fh, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def index_bytes(path: Path, after_s: float) -> tuple[int, int]:
    """The summary index mcap's Writer keeps in memory until the file closes (one ChunkIndex a
    chunk, with a dict of message-index offsets), for the chunks begun ``after_s`` or more into
    the recording: (chunks, bytes), each rebuilt from the file's own as the writer builds it
    (mcap/writer.py, fresh ints) and measured by tracemalloc."""
    import tracemalloc
    from mcap.reader import make_reader
    from mcap.records import ChunkIndex
    with open(path, 'rb') as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    start = min(c.message_start_time for c in chunks)
    late = [c for c in chunks if c.message_start_time - start >= after_s * 1e9]
    fresh = lambda v: int.from_bytes(v.to_bytes(8, 'little'), 'little')     # noqa: E731
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    rebuilt = []
    for c in late:
        ci = ChunkIndex(message_start_time=fresh(c.message_start_time),
                        message_end_time=fresh(c.message_end_time),
                        chunk_start_offset=fresh(c.chunk_start_offset),
                        chunk_length=fresh(c.chunk_length), message_index_offsets={},
                        message_index_length=0, compression=c.compression,
                        compressed_size=fresh(c.compressed_size),
                        uncompressed_size=fresh(c.uncompressed_size))
        for k, v in c.message_index_offsets.items():
            ci.message_index_offsets[k] = fresh(v)
        ci.message_index_length = fresh(c.message_index_length)
        rebuilt.append(ci)
    size = tracemalloc.get_traced_memory()[0] - base
    tracemalloc.stop()
    return len(late), size


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--minutes', type=float, default=10.0)
    ap.add_argument('--out', default=str(REPO / 'out' / 'soak'))
    ap.add_argument('--change-period', type=float, default=1.0,
                    help='wall seconds between live parameter changes')
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    seconds = a.minutes * 60.0
    F: dict = {}
    before = floor(2000.0, 20.0)
    print(f'floor before: {100 * before["late_share"]:.2f} % of 2 kHz ticks more than a period '
          f'late (p99 {before["p99"] * 1e3:.2f} ms, max {before["max"] * 1e3:.1f} ms)', flush=True)
    files = rt_files(out, 'soak', seconds, 1)
    rec = out / 'soak.mcap'
    if rec.exists():
        rec.unlink()
    env = private_dds_env(workspace_env(INSTALL), int(os.environ['ROS_DOMAIN_ID']))
    args = [find_executable(env, 'rig'), '--record', str(rec), '--ros-args'] + \
        sum((['--params-file', str(f)] for f in files), [])
    log = open(out / 'soak.log', 'w')
    p = subprocess.Popen(args, env=env, stdout=log, stderr=subprocess.STDOUT,
                         start_new_session=True)
    rss: dict[str, list] = {}
    ended = threading.Event()

    def sample_rss():          # every 5 s until the rig has ended
        while not ended.wait(5.0):
            for pid, name in _process_tree(p.pid):
                try:
                    rss.setdefault(name, []).append((time.monotonic(), rss_kib(pid)))
                except (OSError, ValueError):
                    pass
    threading.Thread(target=sample_rss, daemon=True).start()
    import numpy as np
    import rclpy
    from rcl_interfaces.srv import SetParametersAtomically
    from rclpy.experimental import EventsExecutor
    from rclpy.parameter import Parameter
    rclpy.init()
    node = rclpy.create_node('soak_tuner')
    ex = EventsExecutor()
    ex.add_node(node)
    # atomically: K and Φ in one on-set call, so they act from the same cycle (SetParameters
    # applies a list one parameter at a time: K and Φ were seen to act 6 cycles apart)
    clients = {n: node.create_client(SetParametersAtomically, f'/{n}/set_parameters_atomically')
               for n in ('force_loop', 'position_loop')}
    rng = np.random.default_rng(13)
    defaults = dict(K=None, phi=None, k_p=None)
    sets = dict(accepted=0, refused=0, unanswered=0, cut_by_the_end=0)
    accepted_by_node = {'force_loop': 0, 'position_loop': 0}
    t0 = time.monotonic()
    try:
        while p.poll() is None and not all(c.service_is_ready() for c in clients.values()):
            ex.spin_once(timeout_sec=0.1)
        from rcl_interfaces.srv import GetParameters
        for n, names in (('force_loop', ['K', 'phi']), ('position_loop', ['k_p'])):
            cli = node.create_client(GetParameters, f'/{n}/get_parameters')
            while p.poll() is None and not cli.service_is_ready():
                ex.spin_once(timeout_sec=0.1)
            fut = cli.call_async(GetParameters.Request(names=names))
            while p.poll() is None and not fut.done():
                ex.spin_once(timeout_sec=0.1)
            if fut.done():
                for k, v in zip(names, fut.result().values):
                    defaults[k] = v.double_value
        i = 0
        next_change = time.monotonic() + a.change_period
        while p.poll() is None:
            ex.spin_once(timeout_sec=min(0.5, max(0.0, next_change - time.monotonic())))
            if time.monotonic() < next_change:
                continue
            next_change += a.change_period    # the stimulus: one change a period of wall time
            f = float(rng.uniform(0.8, 1.25))
            if i % 2 == 0:
                n, values = 'force_loop', dict(K=defaults['K'] * f, phi=defaults['phi'] * f)
            else:
                n, values = 'position_loop', dict(k_p=defaults['k_p'] * f)
            i += 1
            fut = clients[n].call_async(SetParametersAtomically.Request(parameters=[
                Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]))
            t_call = time.monotonic()
            while p.poll() is None and not fut.done() and time.monotonic() - t_call < 5.0:
                ex.spin_once(timeout_sec=0.05)
            if not fut.done():      # (in 5 s while the rig ran, or the run ended meanwhile)
                sets['unanswered' if p.poll() is None else 'cut_by_the_end'] += 1
            elif fut.result().result.successful:
                sets['accepted'] += 1
                accepted_by_node[n] += 1
            else:
                sets['refused'] += 1
        p.wait()
    finally:
        ended.set()
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
            p.wait(timeout=30)
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        log.close()
    wall = time.monotonic() - t0
    after = floor(2000.0, 20.0)
    print(f'floor after: {100 * after["late_share"]:.2f} % (p99 {after["p99"] * 1e3:.2f} ms, max '
          f'{after["max"] * 1e3:.1f} ms)')
    F.update(exit_code=p.returncode, wall_s=wall, floor_before=before['late_share'],
             floor_after=after['late_share'], parameter_sets=sets)
    from ehcascade_ros.recording.run import load_run
    run = load_run(rec)
    pd = run.diagnostics.get('plant', {})
    ticks = int(pd.get('cycles', 0)) + int(pd.get('cycles_skipped', 0))
    late = (int(pd.get('cycle_overruns', 0)) + int(pd.get('cycles_skipped', 0))) / max(1, ticks)
    target = 2 * max(before['late_share'], after['late_share']) + 0.002
    F.update(tripped=pd.get('interlock', '?') != 'armed', interlock=pd.get('interlock', '?'),
             ticks=ticks, late_share=late, late_target=target,
             late_commands=int(pd.get('late_commands', 0)),
             cycle_start_lateness_p99_ms=pd.get('cycle_start_lateness_p99_ms'),
             accepted_by_node=accepted_by_node,
             applied_by_node={n: sum(1 for _, m, _ in run.applied if m == n)
                              for n in accepted_by_node})
    print(f'rig: {ticks} ticks in {wall:.0f} s; '
          f'{"TRIPPED: " + F["interlock"] if F["tripped"] else "no trip"}; late or skipped '
          f'{100 * late:.2f} % (target <= {100 * target:.2f} %: 2 x the worse floor + 0.2 pp); '
          f'late commands {F["late_commands"]}; cycle start p99 '
          f'{F["cycle_start_lateness_p99_ms"]} ms')
    print(f'parameter changes: {sets}; accepted per node {accepted_by_node}, applied per the '
          f'recording (one cycle boundary each) {F["applied_by_node"]}')
    counts = independent_read(rec)
    F['independent_read_messages'] = sum(counts.values())
    pub = {k.split(' ', 1)[1]: int(v) for k, v in
           run.diagnostics.get('rig_publisher', {}).items() if k.startswith('published ')}
    mismatch = {t: (n, counts.get(t, 0)) for t, n in pub.items() if counts.get(t, 0) != n}
    F['recorded_equals_published'] = bool(pub) and not mismatch
    F['samples_not_published'] = int(pd.get('samples_not_published', -1))
    print(f'independent reader (mcap + mcap_ros2): {sum(counts.values())} messages decoded; '
          + (f'recorded = published on all {len(pub)} per-sample topics' if F['recorded_equals_published']
             else f'recorded != published: {mismatch or "no published counts"}')
          + f'; samples not handed over {F["samples_not_published"]}')
    # the target: 5 MiB of growth from 30 s on, beyond what the recording must hold until its
    # file closes (rig_io records: the MCAP summary's chunk index, ~1 kB per 512 KiB chunk, grows
    # with the recording; counted from the warm-up's first sample, measured from t0: the
    # recording starts within ~2 s of t0, ~12 chunks, ~12 kB)
    allowance: dict[str, float] = {}
    for name, series in sorted(rss.items()):
        warm = [(t, kib) for t, kib in series if t - t0 >= 30.0] or series
        F[f'rss_{name}_mib'] = (warm[0][1] / 1024, warm[-1][1] / 1024)
        F[f'rss_{name}_series'] = [(round(t - t0, 1), round(kib / 1024, 2)) for t, kib in series]
        allowance[name] = RSS_GROWTH_MIB
        index = ''
        if name == 'rig_io' and rec.exists():
            n, size = index_bytes(rec, warm[0][0] - t0)
            F['recording_index_after_warmup'] = dict(chunks=n, bytes=size)
            allowance[name] += size / 2**20
            index = (f' + the recording\'s chunk index {size / 2**20:.1f} MiB: {n} chunks x '
                     f'{size / max(1, n):.0f} B')
        print(f'RSS {name}: {warm[0][1] / 1024:.1f} MiB at 30 s, {warm[-1][1] / 1024:.1f} MiB at '
              f'the end (growth {(warm[-1][1] - warm[0][1]) / 1024:.1f} MiB; target <= '
              f'{RSS_GROWTH_MIB:.0f} MiB{index})')
    print(json.dumps(F))
    (out / 'soak.json').write_text(json.dumps(F, indent=1))
    # the targets: each missed one named, and the exit code non-zero
    missed = []
    if p.returncode != 0:
        missed.append(f'the rig exited with code {p.returncode}')
    if F['tripped']:
        missed.append(f'the interlock tripped: {F["interlock"]}')
    if late > target:
        missed.append(f'late or skipped {100 * late:.2f} % > target {100 * target:.2f} %')
    if not F['recorded_equals_published']:
        missed.append(f'recorded != published: {mismatch or "no published counts"}')
    if F['samples_not_published'] != 0:
        missed.append(f'{F["samples_not_published"]} samples not handed over to rig_io')
    # (changes accepted before sample 0 act together at the start: one applied event for them)
    if any(not 0 <= n - F['applied_by_node'][node] <= 1 for node, n in accepted_by_node.items()):
        missed.append(f'parameter changes accepted {accepted_by_node}, applied '
                      f'{F["applied_by_node"]}: not one cycle boundary each')
    if sets['unanswered'] or sets['refused']:
        missed.append(f"parameter changes {sets['refused']} refused, {sets['unanswered']} "
                      f"unanswered in 5 s")
    for name in sorted(rss):
        first, last = F[f'rss_{name}_mib']
        if last - first > allowance[name]:
            missed.append(f'RSS {name} grew {last - first:.2f} MiB > {allowance[name]:.2f} MiB')
    for m in missed:
        print(f'MISSED: {m}')
    print('soak: all targets met' if not missed else f'soak: {len(missed)} target(s) missed')
    return 1 if missed else 0


if __name__ == '__main__':
    sys.exit(main())
