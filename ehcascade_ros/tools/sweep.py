"""``sweep``: a study's parameter sweep, run in parallel, one Parquet row per run.

    sweep config/studies/<study>.yaml --out results.parquet [--scheduler tcp://host:8786]
          [--workers N] [--chunk N] [--limit N] [--no-progress]

Each point x controller of the study (:mod:`ehcascade_ros.tools.study`) is one run of the batch core
(``core.batch.run_scenario_fast``) on Dask (a LocalCluster of ``--workers`` processes, 0: in this
process, or the scheduler at ``--scheduler``) and one row: its parameters, every metric, the eq (21)
bound, ``failure`` (a bad configuration is a row, never the end of the study). ``--out`` is a
directory of Parquet part files written under temporary names and renamed; the same command again
runs only the runs not there yet, and ``_study.json``'s fingerprint refuses another study's
directory. The rows, the resume and the cluster set-up: the manual, doc/studies.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import fcntl
import itertools
import json
import math
import os
import re
import resource
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator

from .study import (Study, StudyError, base_values, design_matrix, fingerprint, load_study,
                    nodes_of, run_id)

#: compute_metrics' row (runner.py) and run_scenario's ``interlock``: key, type, unit
METRICS = (
    ('max_error_mm', float, 'mm'), ('rms_error_mm', float, 'mm'),
    ('max_error_pct', float, '% of the reference amplitude'),
    ('rms_error_pct', float, '% of the reference amplitude'),
    ('rms_force_error_n', float, 'N'), ('peak_current_a', float, 'A'),
    ('current_roughness_a', float, 'A'), ('velocity_estimate_rms_error_m_s', float, 'm/s'),
    ('current_limit_hits', int, 'samples'),
    ('supply_ripple_mpa', float, 'MPa'), ('gain_guard_hits', int, 'samples'),
    ('end_stop_hits', int, 'count'), ('metrics_start_s', float, 's'), ('duration_s', float, 's'),
    ('samples', int, 'samples'), ('interlock', str, ''),
)
#: computed here beside the metrics
EXTRA = (('eq21_bound_mm', float, 'mm'), ('eq21_surface_ratio', float, '1'),
         ('failure', str, ''), ('wall_s', float, 's'))
HEAD = (('run_id', str, ''), ('scenario', str, ''), ('controller', str, ''),
        ('point', int, ''), ('seed', int, ''))
META_KEY = b'ehcascade.sweep'
FLUSH_SECONDS = 1.0


class SweepError(RuntimeError):
    """The sweep cannot start (its message says why)."""


class StoreError(SweepError):
    """A results directory that cannot be used; the message names it."""


# --- the worker's side: one run, one chunk -----------------------------------------------------

def warm_up() -> float:
    """Compile the batch core (or load it from numba's cache) before the first run, so that a
    broken core stops the study before any run and the runs' rate is the runs'. Returns the time
    it took [s]."""
    from ..core.batch import compile_batch_core
    return compile_batch_core()


RUNNER = 'core.batch.run_scenario_fast'


def run_point(values: dict[str, dict[str, Any]], name: str, controller: str,
              files=(), analysis: str | None = None) -> dict[str, Any]:
    """One run of ``values`` (node -> {param: value}, as layered_params gives) -> its row: the
    metrics, the eq (21) bound, ``failure`` and ``wall_s`` (and with ``analysis``
    'identification' the run identified, tools.identify.study_row); never raises for a bad
    run."""
    from ..core import bounds
    from ..core.batch import run_scenario_fast
    from ..core.runner import Scenario
    t0 = time.perf_counter()
    row: dict[str, Any] = dict(scenario=name, controller=controller, failure=None)
    try:
        try:
            sc = Scenario.from_values(values, name, controller, files)
        except ValueError as exc:            # ParamError is one: a value the schema refuses
            row['failure'] = f'configuration: {exc}'
        else:
            res = run_scenario_fast(sc)
            row.update(res.metrics)
            row['eq21_bound_mm'] = bounds.eq21_bound(res) * 1e3
            row['eq21_surface_ratio'] = bounds.surface_ratio(res)
            if res.metrics.get('interlock'):
                row['failure'] = f'interlock: {res.metrics["interlock"]}'
            elif analysis == 'identification':
                from .identify import study_row
                row.update(study_row(values, res))
    except Exception as exc:                # noqa: BLE001 - any failure of a run is its row
        _reraise_interrupt()
        row['failure'] = f'{type(exc).__name__}: {exc}'
    row['wall_s'] = time.perf_counter() - t0
    return row


def _normalized(row: dict, meta: dict) -> dict:
    """The row with every column: missing or None floats NaN, missing ints and strings None."""
    out = {}
    for key, kind in meta['types']:
        v = row.get(key)
        if kind == 'float':
            out[key] = math.nan if v is None else float(v)
        else:
            out[key] = v
    return out


def run_chunk(bases: dict[str, dict], meta: dict, items: list[tuple]) -> list[dict]:
    """Rows of ``items`` (run_id, point, controller, values of the varied parameters), each run on
    a copy of its controller's base values with the point's values in."""
    rows = []
    for rid, point, controller, xs in items:
        values = {n: dict(v) for n, v in bases[controller].items()}
        point_values = _point_values(meta, xs)
        for (node, name, key, _), x in zip(meta['varied'], point_values.values()):
            for n in nodes_of(node):
                values[n][name] = x
        row = run_point(values, meta['scenario'], controller, meta['files'][controller],
                        meta['analysis'])
        rows.append(_normalized(dict(row, **_head(meta, rid, point, point_values)), meta))
    return rows


def failure_row(meta: dict, item: tuple, reason: str) -> dict:
    rid, point, controller, xs = item
    row = dict(scenario=meta['scenario'], controller=controller, failure=reason, wall_s=math.nan)
    return _normalized(dict(row, **_head(meta, rid, point, _point_values(meta, xs))), meta)


def _head(meta: dict, rid: str, point: int, point_values: dict) -> dict:
    """A row's identity: run_id, point, the design's seed, the varied parameters' values."""
    return dict(run_id=rid, point=point, seed=meta['seed'], **point_values)


def _point_values(meta: dict, xs: tuple) -> dict:
    """column -> value of a point's varied parameters (an integer parameter's as an int)."""
    return {key: int(round(x)) if is_int else float(x)
            for (_node, _name, key, is_int), x in zip(meta['varied'], xs)}


def ignore_sigint() -> None:
    """Run on a LocalCluster's workers: a Ctrl-C reaches the whole process group, and it is the
    client's to handle (it writes what came and closes the cluster), not the workers' to die of."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def worker_probe() -> dict:
    """Where a worker's (or this process's) ehcascade_ros is."""
    import ehcascade_ros
    return dict(package=os.path.dirname(os.path.abspath(ehcascade_ros.__file__)))


# --- the columns -------------------------------------------------------------------------------

def columns(study: Study) -> list[tuple[str, type, str]]:
    analysis = []
    if study.analysis == 'identification':
        from .identify import study_columns
        analysis = study_columns()
    return (list(HEAD) + [(v.key, int if v.is_int else float, v.unit) for v in study.varied]
            + list(METRICS) + list(EXTRA) + analysis)


def arrow_schema(study: Study, fp: dict):
    import pyarrow as pa
    kinds = {float: pa.float64(), int: pa.int64(), str: pa.string()}
    fields = [pa.field(k, kinds[t], nullable=True, metadata={'unit': u} if u else None)
              for k, t, u in columns(study)]
    meta = dict(study=study.name, path=study.path, kind=study.kind, n=study.n, seed=study.seed,
                analysis=study.analysis,
                spread=study.spread, scenario=study.scenario, controllers=list(study.controllers),
                varied=[dict(key=v.key, unit=v.unit) for v in study.varied],
                fingerprint=fp, format=1)
    return pa.schema(fields, metadata={META_KEY: json.dumps(meta).encode()})


def worker_meta(study: Study) -> dict:
    """The small, picklable description of the study a worker needs."""
    return dict(scenario=study.scenario, seed=study.seed, analysis=study.analysis,
                files={c: [str(f) for f in fs] for c, fs in study.files.items()},
                varied=[(v.node, v.name, v.key, v.is_int) for v in study.varied],
                types=[(k, t.__name__) for k, t, _ in columns(study)])


# --- the results directory ---------------------------------------------------------------------

def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


_PART = re.compile(r'part-(\d+)\.parquet')


def part_files(out: Path) -> list[Path]:
    """The part files of a results directory, in order."""
    return sorted((p for p in Path(out).glob('part-*.parquet') if _PART.fullmatch(p.name)),
                  key=_part_index)


def _part_index(p: Path) -> int:
    return int(_PART.fullmatch(p.name).group(1))


class ResultStore:
    """The --out directory: locked while open; rows buffered and written as part files, each
    under a temporary name then renamed (a reader or an interrupted writer never sees half a
    part); the run_ids already there."""

    def __init__(self, out: Path, schema, fp: dict, flush_s: float = FLUSH_SECONDS):
        self.out, self.schema, self.fp, self.flush_s = Path(out), schema, fp, flush_s
        if self.out.exists() and not self.out.is_dir():
            raise StoreError(f'{self.out}: exists and is not a directory (--out names a directory '
                             'of Parquet parts)')
        self.out.mkdir(parents=True, exist_ok=True)
        self._lock = open(self.out / '.lock', 'w')
        try:
            try:
                fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise StoreError(f'{self.out}: another sweep is writing to it') from None
            self._open()
        except BaseException:
            self.close()
            raise
        self.buffer: list[dict] = []
        self._last = time.monotonic()

    def _open(self) -> None:
        """Check the directory against the study; read the run_ids already there."""
        import pyarrow.parquet as pq
        for stale in self.out.glob('.part-*.tmp*'):     # a writer killed mid-part
            stale.unlink()
        parts = part_files(self.out)
        info = self.out / '_study.json'
        if info.is_file():
            try:
                old = json.loads(info.read_text())
            except (OSError, ValueError) as exc:
                raise StoreError(f'{info}: unreadable ({exc})') from None
            if old != self.fp:
                raise StoreError(_mismatch(self.out, old, self.fp))
        elif parts:
            raise StoreError(f'{self.out}: holds part files but no _study.json: not written by '
                             'sweep; use another --out')
        else:
            tmp = self.out / '._study.json.tmp'
            tmp.write_text(json.dumps(self.fp, indent=1) + '\n')
            os.replace(tmp, info)
        self.done: set[str] = set()
        self.duplicates = 0
        names = [f.name for f in self.schema]
        for p in parts:
            try:
                got = pq.read_schema(p)
                ids = pq.read_table(p, columns=['run_id']).column('run_id').to_pylist()
            except Exception as exc:         # noqa: BLE001 - pyarrow raises several kinds
                raise StoreError(f'{p}: not a readable Parquet part ({exc}); move it '
                                 'away') from None
            if got.names != names:
                raise StoreError(f'{p}: its columns differ from this version\'s '
                                 f'({sorted(set(got.names) ^ set(names))}); use another --out')
            self.duplicates += len(self.done.intersection(ids))
            self.done.update(ids)
        self.next_index = 1 + max((_part_index(p) for p in parts), default=-1)

    def add(self, rows: list[dict]) -> None:
        self.buffer.extend(rows)

    def due(self) -> bool:
        return bool(self.buffer) and time.monotonic() - self._last >= self.flush_s

    def flush(self) -> None:
        """Write the buffered rows as the next part (nothing if none)."""
        import pyarrow as pa
        import pyarrow.parquet as pq
        self._last = time.monotonic()
        if not self.buffer:
            return
        rows, self.buffer = self.buffer, []
        final = self.out / f'part-{self.next_index:05d}.parquet'
        tmp = self.out / f'.{final.name}.tmp-{os.getpid()}'
        written = False
        try:
            table = pa.Table.from_pylist(rows, schema=self.schema)
            pq.write_table(table, tmp, compression='zstd')
            with open(tmp, 'rb') as fh:
                os.fsync(fh.fileno())
            os.replace(tmp, final)
            written = True
        finally:
            if not written and not final.exists():      # interrupted before the rename
                self.buffer = rows + self.buffer
                tmp.unlink(missing_ok=True)
        _fsync_dir(self.out)
        self.next_index += 1
        self.done.update(r['run_id'] for r in rows)

    def close(self) -> None:
        if not self._lock.closed:
            fcntl.flock(self._lock, fcntl.LOCK_UN)
            self._lock.close()


def _mismatch(out: Path, old: dict, new: dict) -> str:
    what = []
    for k in ('study', 'scenario'):
        if old.get(k) != new[k]:
            what.append(f'{"study name" if k == "study" else "base.name"} {old.get(k)!r} -> '
                        f'{new[k]!r}')
    if old.get('design') != new['design'] or old.get('columns') != new['columns']:
        what.append('the design')
    oc, nc = old.get('controllers', {}), new['controllers']
    if list(oc) != list(nc):
        what.append(f'the controllers {list(oc)} -> {list(nc)}')
    what += [f'the params files of {c}' for c in nc if c in oc and oc[c] != nc[c]]
    if old.get('core') != new.get('core'):
        what.append('the core\'s code (ehcascade_ros/core)')
    return (f'{out}: was written by a different study ({"; ".join(what) or "fingerprint"} '
            f'changed); a resumed study must be the same: write to another --out (or delete it)')


# --- planning and running ----------------------------------------------------------------------

@dataclass
class Plan:
    study: Study
    bases: dict                # controller -> graph-node values
    matrices: dict             # controller -> (n, len(varied)) design points

    def items(self, skip: set[str]) -> Iterator[tuple]:
        """(run_id, point, controller, values) of every run not in ``skip``, point by point."""
        for i in range(self.study.n):
            for c in self.study.controllers:
                rid = run_id(self.study, i, c)
                if rid not in skip:
                    yield rid, i, c, tuple(float(x) for x in self.matrices[c][i])

    def total(self) -> int:
        return self.study.n * len(self.study.controllers)


def make_plan(study: Study) -> Plan:
    bases = {c: base_values(study, c) for c in study.controllers}
    return Plan(study, bases, {c: design_matrix(study, bases[c]) for c in study.controllers})


def default_chunk(runs: int, workers: int) -> int:
    """Up to 100 runs a task (a batch-core run is ~5 ms: a task of 0.5 s), fewer so that each
    worker gets at least 8 tasks (the load stays balanced, the progress bar moves)."""
    return max(1, min(100, math.ceil(runs / (8 * max(1, workers)))))


def _chunks(items: Iterable[tuple], size: int) -> Iterator[list]:
    it = iter(items)
    while chunk := list(itertools.islice(it, size)):
        yield chunk


def serial_results(bases, meta, chunks) -> Iterator[list[dict]]:
    """Every chunk in this process, in order (--workers 0)."""
    for items in chunks:
        yield run_chunk(bases, meta, items)


def dask_results(client, bases, meta, chunks, window: int) -> Iterator[list[dict]]:
    """Every chunk on the cluster, ``window`` tasks in flight, rows as chunks complete. A chunk
    whose task fails (a worker that died: KilledWorker) is run again one run a task, so only the
    run at fault becomes a failure row."""
    from distributed import as_completed
    [bases_f] = client.scatter([bases], broadcast=True)
    ac = as_completed()
    pending: dict[str, tuple] = {}

    def submit(items):
        f = client.submit(run_chunk, bases_f, meta, items, pure=False)
        pending[f.key] = (f, items)
        ac.add(f)

    try:
        for items in itertools.islice(chunks, window):
            submit(items)
        for f in ac:
            _, items = pending.pop(f.key)
            try:
                rows = f.result()
            except Exception as exc:        # noqa: BLE001 - the task's failure, not ours
                _reraise_interrupt()
                if len(items) > 1:
                    for it in items:
                        submit([it])
                    continue
                rows = [failure_row(meta, items[0], f'worker: {type(exc).__name__}: {exc}')]
            f.release()
            yield rows
            nxt = next(chunks, None)
            if nxt is not None:
                submit(nxt)
    finally:
        if pending:
            client.cancel([f for f, _ in pending.values()])


@dataclass
class Summary:
    study: str
    out: str
    runs: int              # in the study
    skipped: int           # there already
    ran: int               # this invocation
    failures: int          # of those
    wall_s: float          # this invocation, cluster start included
    compute_s: float       # first task to last row
    warm_up_s: float       # loading (compiling) the runner, before the runs
    peak_rss_mib: float    # this process's
    runner: str
    workers: int
    interrupted: bool = False

    @property
    def runs_per_s(self) -> float:
        return self.ran / self.compute_s if self.compute_s > 0 else math.nan

    def text(self) -> str:
        where = (f'{self.workers} worker{"s" if self.workers != 1 else ""}' if self.workers
                 else 'in this process')
        return '\n'.join((
            f'sweep {self.study}: {"interrupted" if self.interrupted else "done"}',
            f'  runs:    {self.ran} done now ({self.failures} failed), {self.skipped} skipped '
            f'(already there), {self.runs - self.skipped - self.ran} left, of {self.runs}',
            f'  speed:   {self.runs_per_s:.1f} runs/s over {self.compute_s:.1f} s of runs, '
            f'{where}; wall {self.wall_s:.1f} s (runner loaded in {self.warm_up_s:.1f} s)',
            f'  client:  peak RSS {self.peak_rss_mib:.0f} MiB',
            f'  runner:  {self.runner}',
            f'  results: {self.out}/ (a Parquet dataset: pyarrow.parquet.read_table)'))


def peak_rss_mib() -> float:
    """This process's peak resident set [MiB]: VmHWM (getrusage's ru_maxrss survives an exec on
    Linux, so a sweep started by a big process would report its parent's peak)."""
    try:
        with open('/proc/self/status') as fh:
            for line in fh:
                if line.startswith('VmHWM:'):
                    return int(line.split()[1]) / 1024.0                    # kB
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0     # KiB on Linux


def run_study(plan: Plan, out: Path, *, client=None, workers: int = 0, chunk: int | None = None,
              limit: int | None = None, progress: bool = True, log=None,
              t_start: float | None = None, flush_s: float = FLUSH_SECONDS) -> Summary:
    """Run the plan's runs not in ``out`` yet: on ``client`` (a distributed.Client; ``workers``
    sizes the chunks and the tasks in flight) or, without one, in this process. Rows go to
    ``out`` as they come, a part file every ``flush_s`` seconds at most."""
    from tqdm import tqdm
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    t_start = time.perf_counter() if t_start is None else t_start
    study = plan.study
    fp = fingerprint(study, plan.bases)
    store = ResultStore(out, arrow_schema(study, fp), fp, flush_s)
    try:
        done = store.done
        skipped = sum(1 for i in range(study.n) for c in study.controllers
                      if run_id(study, i, c) in done)
        todo = plan.total() - skipped if limit is None else min(limit, plan.total() - skipped)
        if skipped:
            log(f'sweep {study.name}: {skipped} of {plan.total()} runs already in {out}, skipped'
                + (f' ({store.duplicates} run_ids appear twice there)' if store.duplicates else ''))
        if store.duplicates and not skipped:
            log(f'sweep {study.name}: {store.duplicates} run_ids appear twice in {out}')
        warm = 0.0
        runner = 'none (nothing to run)'
        if todo:
            try:
                warm = max(client.run(warm_up).values()) if client is not None else warm_up()
            except Exception as exc:         # noqa: BLE001 - the runner's own error
                _reraise_interrupt()
                raise SweepError(f'the runner does not load ({type(exc).__name__}: {exc})') \
                    from None
            runner = RUNNER
            if warm > 1.0:
                log(f'sweep {study.name}: the runner ({runner}) loaded in {warm:.1f} s')
        size = chunk or default_chunk(todo, workers)
        items = itertools.islice(plan.items(done), todo)
        chunks = _chunks(items, size)
        meta = worker_meta(study)
        results = (dask_results(client, plan.bases, meta, chunks, window=2 * max(1, workers) + 2)
                   if client is not None else serial_results(plan.bases, meta, chunks))
        failures = ran = 0
        interrupted = False
        t0 = time.perf_counter()
        bar = tqdm(total=todo, unit='run', desc=study.name, file=sys.stderr, mininterval=0.5,
                   smoothing=0.05, disable=not progress)
        try:
            for rows in results:
                store.add(rows)
                ran += len(rows)
                failures += sum(1 for r in rows if r['failure'] is not None)
                bar.update(len(rows))
                if failures:
                    bar.set_postfix(failed=failures, refresh=False)
                if store.due():
                    store.flush()
        except KeyboardInterrupt:
            interrupted = True
        finally:
            bar.close()
            store.flush()
            results.close()
        compute = time.perf_counter() - t0
    finally:
        store.close()
    return Summary(study.name, str(out), plan.total(), skipped, ran, failures,
                   time.perf_counter() - t_start, compute, warm, peak_rss_mib(),
                   runner, workers, interrupted)


def start_client(scheduler: str | None, workers: int):
    """A distributed.Client: to ``scheduler``, or to a new LocalCluster of ``workers`` processes
    with one thread each and no dashboard. Its workers are checked to import ehcascade_ros."""
    import logging

    from distributed import Client, LocalCluster
    if scheduler:
        client = Client(scheduler, timeout='30s')
        client.wait_for_workers(1, timeout=60)
    else:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(cluster)
    try:
        if not scheduler:
            client.run(ignore_sigint)
        probes = client.run(worker_probe)
    except Exception as exc:                # noqa: BLE001 - what the worker said
        client.close()
        raise SweepError(f'a worker cannot import ehcascade_ros ({type(exc).__name__}: {exc}); '
                         'install the package where the workers run') from None
    return client, probes


_INTERRUPTED = False


def _interrupt(signum, frame):
    """SIGINT and SIGTERM in the command: a KeyboardInterrupt, remembered, so that one which C
    code turned into another exception (numba's dispatcher can make it a SystemError) still
    stops the study instead of becoming a failed run's row."""
    global _INTERRUPTED
    _INTERRUPTED = True
    raise KeyboardInterrupt


def _reraise_interrupt() -> None:
    if _INTERRUPTED:
        raise KeyboardInterrupt


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='sweep', description=__doc__.splitlines()[0])
    ap.add_argument('study', help='study file (YAML), e.g. config/studies/demo_montecarlo.yaml')
    ap.add_argument('--out', required=True, help='results: a directory of Parquet parts '
                    '(created; resumed if it holds this study)')
    ap.add_argument('--scheduler', help='address of a running Dask scheduler (default: a '
                    'LocalCluster on this machine)')
    ap.add_argument('--workers', type=int, default=os.cpu_count() or 1,
                    help='LocalCluster worker processes (default: one per CPU, %(default)s here); '
                         '0: run in this process')
    ap.add_argument('--chunk', type=int, help='runs per Dask task (default: up to 100)')
    ap.add_argument('--limit', type=int, help='run at most this many of the runs not done yet')
    ap.add_argument('--no-progress', action='store_true', help='no progress bar')
    ap.add_argument('--summary-json', help='also write the summary (runs, runs/s, wall s, peak '
                    'client RSS MiB, ...) to this JSON file')
    args = ap.parse_args(argv)
    for k in ('workers', 'chunk', 'limit'):
        v = getattr(args, k)
        if v is not None and v < (0 if k != 'chunk' else 1):
            ap.error(f'--{k} must be >= {0 if k != "chunk" else 1}')
    global _INTERRUPTED
    t_start = time.perf_counter()
    _INTERRUPTED = False
    old = {sig: signal.signal(sig, _interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    client = None
    try:
        # every base builds, every scale has a nominal: checked before any worker starts
        plan = make_plan(load_study(args.study))
        workers = args.workers
        if args.scheduler or workers > 0:
            client, probes = start_client(args.scheduler, workers)
            workers = len(probes)
            here = worker_probe()['package']
            other = {p['package'] for p in probes.values()} - {here}
            if other and not args.scheduler:
                print(f'sweep: note: the workers import ehcascade_ros from {sorted(other)}, this '
                      f'process from {here}', file=sys.stderr)
        summary = run_study(plan, Path(args.out), client=client, workers=workers,
                            chunk=args.chunk, limit=args.limit, progress=not args.no_progress,
                            t_start=t_start)
    except (StudyError, SweepError) as exc:
        print(f'sweep: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'sweep: interrupted; what was written is in {args.out} (the same command goes on)',
              file=sys.stderr)
        return 130
    finally:
        if client is not None:
            cluster = client.cluster
            client.close()
            if cluster is not None and not args.scheduler:
                cluster.close()
        for sig, handler in old.items():
            signal.signal(sig, handler)
    print(summary.text())
    if args.summary_json:
        Path(args.summary_json).write_text(json.dumps(
            dict(dataclasses.asdict(summary), runs_per_s=summary.runs_per_s), indent=1) + '\n')
    return 130 if summary.interrupted else 0


if __name__ == '__main__':
    sys.exit(main())
