"""The main job: every paper scenario with every controller through the ROS node graph, each run
recorded to MCAP, then the report (metrics table and paper-style plots) from the recordings.

    python -m ehcascade_ros.tools.demo [--out out] [--install install] [--inprocess] [--only NAME ...]

Runs are listed in ``config/demo.yaml``; each node runs as its own process from the colcon
workspace under ``--install``, the recorder included. Each run is checked against the in-process
runner and ``regress`` (it must reproduce the recorded current exactly). Then the studies on the
batch core through ``sweep`` and ``report --sweep``. ``--inprocess`` skips ROS altogether. The
manual: doc/demo.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from ..core.config import config_dir
from ..core.runner import Scenario, run_scenario
from .report import format_table



def demo_runs(cfg_dir: Path) -> list[dict]:
    """The (name, controller, files) of every run in demo.yaml."""
    doc = yaml.safe_load((cfg_dir / 'demo.yaml').read_text())
    runs = []
    for entry in doc['runs']:
        for ctl in entry['controllers']:
            files = [cfg_dir / 'scenarios' / f'{s}.yaml' for s in entry['scenario']]
            files += [cfg_dir / 'gains' / f'{entry["gains"]}.yaml',
                      cfg_dir / 'controllers' / f'{ctl}.yaml']
            # a controller's own gains for this gain set, layered last (adaptive_robust's)
            extra = entry.get('controller_gains', {}).get(ctl)
            if extra:
                files.append(cfg_dir / 'gains' / f'{extra}.yaml')
            runs.append(dict(name=entry['name'], controller=ctl, files=[str(f) for f in files]))
    return runs


def demo_figures(cfg_dir: Path) -> list[dict]:
    return yaml.safe_load((cfg_dir / 'demo.yaml').read_text()).get('figures', [])


def record_one(run: dict, args, out: Path) -> tuple[Path, dict]:
    """One run through the graph with the recorder on; returns the recording and a check row."""
    from .graph import run_graph
    from ..recording.mcapio import read_info
    tag = f'{run["name"]}_{run["controller"]}'
    path = out / f'{tag}.mcap'
    g = run_graph(run['files'], install_dir=args.install, log_dir=out / 'logs' / tag,
                  timeout=args.timeout, record=path, collect=False,
                  node_args={'recorder': ['-p', f'scenario:={run["name"]}', '-p',
                                          f'controller:={run["controller"]}', '-p',
                                          'overwrite:=true']})
    problems = []
    if not g.completed:
        problems.append('the plant did not report completion')
    bad = {k: v for k, v in g.exit_codes.items() if v != 0}
    if bad:
        problems.append(f'exit codes {bad}')
    info = read_info(path)
    if info.truncated:
        problems.append('the recording is truncated')
    if problems:
        raise RuntimeError(f'{tag}: ' + '; '.join(problems) + f' (logs in {out / "logs" / tag})')
    return path, dict(wall_time_s=g.wall_time, counts=info.counts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--out', default='out', help='output directory (default: out)')
    ap.add_argument('--install', default='install', help='colcon install directory (default: '
                    'install)')
    ap.add_argument('--inprocess', action='store_true', help='in-process runner only, no ROS')
    ap.add_argument('--timeout', type=float, default=600.0, help='wall-time limit per run [s]')
    ap.add_argument('--only', nargs='*', help='run only these scenario names')
    ap.add_argument('--no-study', action='store_true', help='skip the studies on the batch core '
                    '(config/studies/demo_montecarlo.yaml and the latency_*.yaml grids of rate x '
                    'command delay x controller)')
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = config_dir()
    rows, recordings = [], {}
    for run in demo_runs(cfg):
        if args.only and run['name'] not in args.only:
            continue
        sc = Scenario.from_files(run['files'], run['name'], run['controller'])
        t0 = time.perf_counter()
        inproc = run_scenario(sc)
        wall_in = time.perf_counter() - t0
        if args.inprocess:
            rows.append(dict(inproc.metrics, wall_time_s=wall_in, files=run['files'],
                             mode='in-process'))
            continue
        path, check = record_one(run, args, out)
        recordings[f'{run["name"]}/{run["controller"]}'] = (path, inproc, sc, run, check)
        print(f'ran {run["name"]} / {run["controller"]} through the graph: '
              f'{sc.run.duration:.2f} s simulated in {check["wall_time_s"]:.2f} s wall '
              f'(real-time factor {sc.run.duration / check["wall_time_s"]:.2f}), recorded to '
              f'{path}', file=sys.stderr, flush=True)
    if not args.inprocess:
        rows = report_recordings(recordings, cfg, out)
    (out / 'metrics.json').write_text(json.dumps(rows, indent=2) + '\n')
    print(format_table(rows))
    print(f'\nwritten: {out / "metrics.json"}' + ('' if args.inprocess else
                                                   f', recordings and plots in {out}/'))
    if not args.no_study:
        study(cfg / 'studies' / 'demo_montecarlo.yaml', out)
        for path in sorted((cfg / 'studies').glob('latency_*.yaml')):
            study(path, out)           # its map: max |e| over rate x delay, per controller
    return 0


def study(path: Path, out: Path) -> None:
    """The robustness study: ``sweep`` of a study file on its default LocalCluster (the batch
    core), then ``report --sweep`` (maps, bound, distribution, summary) into out/<study>/, each
    as a user runs it, in its own process. The results start afresh each time (a kept directory
    would be resumed)."""
    import shutil
    import subprocess
    results = out / f'{path.stem}.parquet'
    shutil.rmtree(results, ignore_errors=True)
    for cmd in (['-m', 'ehcascade_ros.tools.sweep', str(path), '--out', str(results), '--no-progress'],
                ['-m', 'ehcascade_ros.tools.report', '--sweep', str(results), '--out',
                 str(out / path.stem)]):
        r = subprocess.run([sys.executable, *cmd])
        if r.returncode != 0:
            raise RuntimeError(f'{" ".join(cmd[1:3])} of {path} failed (exit {r.returncode})')
    print(f'written: the study {path.stem}: {results}/ and its maps in {out / path.stem}/')


def report_recordings(recordings: dict, cfg: Path, out: Path) -> list[dict]:
    """The report over the recordings: metrics rows (with the in-process comparison) and figures."""
    from ..recording.run import load_run
    from .regress import regress
    from .report import plot_runs, run_metrics
    rows, loaded = [], {}
    for key, (path, inproc, sc, run, check) in recordings.items():
        rec = load_run(path)
        loaded[key] = rec
        row = run_metrics(rec)
        n = len(inproc.series['t'])
        if len(rec.series['x_meas']) != n:
            raise RuntimeError(f'{path}: {len(rec.series["x_meas"])} samples recorded, {n} expected')
        # the recording reproduces its controllers: regress (the cycle's update on the recorded
        # readings, reference and parameters) gives the recorded current on every sample
        res = regress(rec).summary()
        if not res['current_identical']:
            raise RuntimeError(f'{path}: regress does not reproduce the recorded current '
                               f'({res})')
        row.update(mode='graph (separate processes), from the recording',
                   wall_time_s=check['wall_time_s'],
                   real_time_factor=sc.run.duration / check['wall_time_s'],
                   inprocess_max_position_diff_m=float(np.max(np.abs(
                       rec.series['x_meas'] - inproc.series['x_meas']))),
                   recording=str(path), files=run['files'])
        rows.append(row)
    for fig in demo_figures(cfg):
        chosen = [loaded[k] for k in fig['runs'] if k in loaded]
        if len(chosen) == len(fig['runs']):
            plot_runs(chosen, out / f'{fig["name"]}.png', fig.get('title', ''))
    (out / 'metrics.txt').write_text(format_table(rows) + '\n')
    return rows


if __name__ == '__main__':
    sys.exit(main())
