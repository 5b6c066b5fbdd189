"""Fuzzing with counts: mutated copies of a genuine recording given to `report`,
`regress` and `replay`. Each copy must give exit code 0 (readable, or read up to the damage with a
warning naming the file) or 1 with a message naming the file; never a traceback, never a hang.
The mutations are seeded; the recording is made fresh by each run (its bytes differ in stamps,
names and compression), so the damaged bytes' contents differ from run to run, not the kinds or
the offsets' law. Each call under a time limit; the counts are printed.

The tools run in this process (their `main`, as the installed executables call it): a process a
call would cost ~1.5 s of Python and rclpy start-up. One copy through the three takes ~0.4 s here,
so `make test` runs 100 copies (EHCASCADE_FUZZ_FILES) and `make fuzz` 1,000. Replay
plays at rate 1000 (its file handling, not its timing, is under test). The recording is a real
one: a 0.05 s lockstep run of the graph with the recorder (100 samples, every topic, the
parameters).
"""

from __future__ import annotations

import contextlib
import os
import signal
import struct
import tempfile
import time
import traceback
import warnings
from pathlib import Path

import numpy as np
import pytest

from ehcascade_ros.tools.graph import run_graph

from helpers import CONFIG

REPO = Path(__file__).resolve().parents[1]
INSTALL = Path(os.environ.get('EHCASCADE_INSTALL', REPO / 'install'))
#: copies per run of the test; `make fuzz` sets EHCASCADE_FUZZ_FILES=1000
COPIES = int(os.environ.get('EHCASCADE_FUZZ_FILES', '100'))
KINDS = ('truncate', 'bit_flips', 'zeroed_range', 'summary', 'swapped_records', 'metadata')
CALL_LIMIT_S = 30.0       # a call longer than this is a hang (a good one takes ~0.1 s)


class _Hang(BaseException):
    """Raised by the alarm inside a call that took longer than CALL_LIMIT_S."""


def _on_alarm(signum, frame):
    raise _Hang()


@pytest.fixture(scope='module')
def recording(tmp_path_factory) -> bytes:
    tmp = tmp_path_factory.mktemp('fuzz')
    short = tmp / 'short.yaml'
    # metrics from t = 0: a report of the good file says nothing of it (a run shorter than the
    # metrics window is reported with a warning naming the file, which would count as 'warned')
    short.write_text('plant:\n  ros__parameters:\n    duration: 0.05\n'
                     'recorder:\n  ros__parameters:\n    metrics_start: 0.0\n')
    files = [CONFIG / 'scenarios' / 'nominal.yaml', CONFIG / 'gains' / 'simulation.yaml',
             CONFIG / 'controllers' / 'robust.yaml', short]
    path = tmp / 'base.mcap'
    g = run_graph(files, install_dir=INSTALL, log_dir=tmp / 'logs', timeout=120, record=path,
                  collect=False)
    assert g.completed and all(c == 0 for c in g.exit_codes.values()), g.logs
    good = {}
    for tool in ('report', 'regress', 'replay'):          # the good file: read clean by each
        outcome, detail, good[tool] = _call(tool, path, tmp / 'report')
        assert (outcome, detail) == ('ok', '') and good[tool], (tool, outcome, detail)
    return path.read_bytes(), good


def _records(data: bytes) -> list[tuple[int, int]]:
    """(start, end) of each top-level MCAP record after the leading magic (opcode u8, length u64)."""
    out, pos = [], 8
    while pos + 9 <= len(data) - 8:
        (length,) = struct.unpack_from('<Q', data, pos + 1)
        end = pos + 9 + length
        if end > len(data) - 8:
            break
        out.append((pos, end))
        pos = end
    return out


def mutate(data: bytes, kind: str, rng: np.random.Generator) -> bytes:
    """One damaged copy of ``data``: cut at a random offset; 1-16 random bits flipped; a random
    64 B-4 KiB range zeroed; 1-8 bytes of the summary section (footer's summary_start on) set at
    random; two neighbouring records of the data section swapped; 1-8 bytes of a metadata record
    set to random printable characters."""
    b = bytearray(data)
    n = len(b)
    if kind == 'truncate':
        return bytes(b[:int(rng.integers(0, n))])
    if kind == 'bit_flips':
        for _ in range(int(rng.integers(1, 17))):
            i = int(rng.integers(0, n))
            b[i] ^= 1 << int(rng.integers(0, 8))
        return bytes(b)
    if kind == 'zeroed_range':
        size = int(rng.integers(64, 4097))
        start = int(rng.integers(0, max(1, n - size)))
        b[start:start + size] = bytes(min(size, n - start))
        return bytes(b)
    if kind == 'summary':
        # footer: opcode, length, summary_start u64, summary_offset_start u64, crc u32; magic
        (summary_start,) = struct.unpack_from('<Q', data, n - 8 - 20)
        lo = summary_start if 8 < summary_start < n - 8 else n // 2
        for _ in range(int(rng.integers(1, 9))):
            b[int(rng.integers(lo, n))] = int(rng.integers(0, 256))
        return bytes(b)
    if kind == 'metadata':
        # the run's metadata and parameter records (opcode 0x0C) carry no CRC: 1-8 bytes of one
        # set at random (seen by bit flips: a garbled parameter list made report raise)
        recs = [r for r in _records(data) if data[r[0]] == 0x0C]
        a0, a1 = recs[int(rng.integers(0, len(recs)))]
        for _ in range(int(rng.integers(1, 9))):
            b[int(rng.integers(a0 + 9, a1))] = int(rng.integers(0x20, 0x7F))
        return bytes(b)
    if kind == 'swapped_records':
        recs = _records(data)
        i = int(rng.integers(1, len(recs) - 2))
        (a0, a1), (b0, b1) = recs[i], recs[i + 1]
        return bytes(b[:a0] + b[b0:b1] + b[a0:a1] + b[b1:])
    raise ValueError(kind)


def _call(tool: str, path: Path, out_dir: Path) -> tuple[str, str, str]:
    """Run the tool's main on ``path``; returns (outcome, detail, what it read): 'ok' (exit 0),
    'warned' (exit 0, its output naming the file: read up to the damage), 'refused' (exit 1
    naming the file), or a failure: 'unnamed' (exit 1 or other without naming the file),
    'traceback' (an exception escaped main), 'hang' (over CALL_LIMIT_S). What it read, with the
    file's path and name left out: report's metrics.json, regress's summary line, replay's count
    of messages sent."""
    from ehcascade_ros.tools import regress, report
    from ehcascade_ros.nodes import replay
    # a file, not StringIO, and descriptor 2 too: rclpy logs (replay's warnings) go to the
    # process's stderr, and the EventsExecutor enables faulthandler on sys.stderr's descriptor
    err = tempfile.TemporaryFile('w+')
    out = tempfile.TemporaryFile('w+')
    (out_dir / 'metrics.json').unlink(missing_ok=True)
    saved_fd2 = os.dup(2)
    os.dup2(err.fileno(), 2)
    old = signal.signal(signal.SIGALRM, _on_alarm)
    old_int = signal.getsignal(signal.SIGINT)
    signal.setitimer(signal.ITIMER_REAL, CALL_LIMIT_S)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out), \
                warnings.catch_warnings():
            warnings.simplefilter('always')
            warnings.showwarning = lambda m, c, *a, **k: print(f'warning: {c.__name__}: {m}',
                                                               file=err)
            if tool == 'report':
                rc = report.main([str(path), '--out', str(out_dir)])
            elif tool == 'regress':
                rc = regress.main([str(path)])
            else:
                rc = replay.main(['replay', '--ros-args', '-p',
                                  f'input:={path}', '-p', 'rate:=1000.0', '-p',
                                  'wait_for_subscribers:=0.0'])
    except _Hang:
        return 'hang', '', ''
    except SystemExit as exc:          # argparse and friends
        rc = exc.code
    except BaseException:              # noqa: BLE001 - what the test looks for
        return 'traceback', traceback.format_exc(), ''
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        signal.signal(signal.SIGINT, old_int)     # replay's main installs its own
        err.flush()
        os.dup2(saved_fd2, 2)
        os.close(saved_fd2)
        err.seek(0)
        text = err.read()
        err.close()
        out.seek(0)
        printed = out.read()
        out.close()
    if tool == 'report':
        metrics = out_dir / 'metrics.json'
        read = metrics.read_text() if metrics.is_file() else ''
    elif tool == 'regress':
        read = printed
    else:
        read = ' '.join(ln.split('replay done: ', 1)[1].split(' in ')[0]
                        for ln in text.splitlines() if 'replay done: ' in ln)
    read = read.replace(str(path), '<file>').replace(path.stem, '<name>')
    if rc == 0:
        said = [ln for ln in text.splitlines() if path.name in ln and ('WARN' in ln or 'warning'
                                                                       in ln.lower())]
        return ('warned' if said else 'ok'), '', read
    if rc == 1 and path.name in text:
        return 'refused', '', read
    return 'unnamed', f'exit {rc}: {text[-500:]}', read


#: damage that always leaves the file short of what it held: never read silently
ALWAYS_SEEN = ('truncate',)


def test_mutated_recordings_get_exit_0_or_1_naming_the_file(recording, tmp_path, monkeypatch,
                                                           figures):
    """COPIES damaged copies (the six kinds in turn, seed 13) to report, regress and replay:
    0 tracebacks, 0 hangs, every exit 1 names the file; and every copy is either refused, or
    read to the damage with a warning naming the file, or read silently to exactly what the good
    file gives (the mutation hit bytes no reader needs: padding, a message index the stream
    reader does not use, the order of two records; never for a truncated copy). Each tool saw
    damage in some copies. The outcomes per kind are printed (the manual's table)."""
    recording, good = recording
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    rng = np.random.default_rng(13)
    counts = {t: {} for t in ('report', 'regress', 'replay')}
    tools = tuple(counts)
    failures = []
    t0 = time.monotonic()
    for k in range(COPIES):
        kind = KINDS[k % len(KINDS)]
        path = tmp_path / f'copy_{k:04d}_{kind}.mcap'
        path.write_bytes(mutate(recording, kind, rng))
        for tool in tools:
            outcome, detail, read = _call(tool, path, tmp_path / 'report')
            if outcome == 'ok' and (kind in ALWAYS_SEEN or read != good[tool]):
                outcome, detail = 'silent', f'read silently, not as the good file: {read[:300]}'
            counts[tool][outcome] = counts[tool].get(outcome, 0) + 1
            per_kind = counts.setdefault((tool, kind), {})
            per_kind[outcome] = per_kind.get(outcome, 0) + 1
            if outcome not in ('ok', 'warned', 'refused'):
                failures.append((tool, path.name, outcome, detail))
        path.unlink()
    wall = time.monotonic() - t0
    by_tool = {t: c for t, c in counts.items() if t in tools}
    by_kind = {f'{t[0]} {t[1]}': c for t, c in counts.items() if t not in tools}
    figures(f'fuzzed files: {COPIES} copies x 3 tools in {wall:.0f} s; ' + '; '.join(
        f'{t}: ' + ', '.join(f'{o} {n}' for o, n in sorted(c.items())) for t, c in by_tool.items())
        + '\n  by kind: ' + '\n  '.join(f'{k}: ' + ', '.join(f'{o} {n}' for o, n in sorted(
            c.items())) for k, c in by_kind.items()),
        copies=COPIES, wall_s=round(wall, 1), by_tool=by_tool, by_kind=by_kind)
    assert not failures, failures[:5]
    for tool, c in by_tool.items():
        assert sum(c.values()) == COPIES, tool
        # the damage was seen, not only survived
        assert c.get('refused', 0) + c.get('warned', 0) >= COPIES // 10, (tool, c)
