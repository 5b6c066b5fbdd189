"""The main job: every paper scenario with every controller through the ROS node graph; a metrics
table printed and written.

    python -m ehcascade_ros.demo [--out out] [--install install] [--inprocess] [--only NAME ...]

Runs are listed in ``config/demo.yaml``. Each run layers params files (scenario, gain set,
controller) and starts each node as its own process from its installed executable (a colcon
workspace under ``--install``) with those files as ``--ros-args --params-file``; the metrics come
from what the graph published. Each run is also computed by the in-process runner, and the largest
position difference between the two is reported (``inprocess_max_position_diff_m``).
``--inprocess`` skips the graph.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import yaml

from .core.config import config_dir
from .core.reference import Reference
from .core.runner import Scenario, compute_metrics, run_scenario

COLUMNS = (
    ('scenario', 'scenario', '{:<26}'),
    ('controller', 'controller', '{:<8}'),
    ('max_error_mm', 'max |e| [mm]', '{:>12.4f}'),
    ('rms_error_mm', 'rms e [mm]', '{:>10.4f}'),
    ('max_error_pct', 'max |e| [% A]', '{:>13.2f}'),
    ('rms_force_error_n', 'rms e_F [N]', '{:>11.1f}'),
    ('peak_current_a', 'peak i_v [mA]', '{:>13.2f}'),
    ('current_limit_hits', 'limit hits [-]', '{:>14d}'),
)


def demo_runs(cfg_dir: Path) -> list[dict]:
    """The (name, controller, files) of every run in demo.yaml."""
    doc = yaml.safe_load((cfg_dir / 'demo.yaml').read_text())
    runs = []
    for entry in doc['runs']:
        for ctl in entry['controllers']:
            files = [cfg_dir / 'scenarios' / f'{s}.yaml' for s in entry['scenario']]
            files += [cfg_dir / 'gains' / f'{entry["gains"]}.yaml',
                      cfg_dir / 'controllers' / f'{ctl}.yaml']
            runs.append(dict(name=entry['name'], controller=ctl, files=[str(f) for f in files]))
    return runs


def format_table(rows: list[dict]) -> str:
    head = ' '.join(fmt.replace('.4f', '').replace('.2f', '').replace('.1f', '').replace('d}', '}')
                    .format(title) for _, title, fmt in COLUMNS)
    lines = [head, '-' * len(head)]
    for r in rows:
        cells = []
        for key, _, fmt in COLUMNS:
            val = r.get(key)
            if key == 'peak_current_a':
                val = val * 1e3
            if val is None:
                width = int(''.join(ch for ch in fmt if ch.isdigit())[:2] or 8)
                cells.append('n/a'.rjust(width))
            else:
                cells.append(fmt.format(val))
        lines.append(' '.join(cells))
    return '\n'.join(lines)


def graph_counters(diag: dict) -> dict:
    """The event counters of a graph run, from the nodes' final /diagnostics."""
    def get(node, key):
        v = diag.get(node, {}).get(key)
        return int(v) if v is not None else 0
    return dict(current_limit_hits=get('force_loop', 'current_limit_hits')
                + get('position_loop', 'pidf_current_limit_hits'),
                gain_guard_hits=get('force_loop', 'gain_guard_hits'),
                end_stop_hits=get('plant', 'end_stop_hits'))


def run_one(run: dict, args, out: Path) -> dict:
    sc = Scenario.from_files(run['files'], run['name'], run['controller'])
    t0 = time.perf_counter()
    inproc = run_scenario(sc)
    wall_in = time.perf_counter() - t0
    if args.inprocess:
        return dict(inproc.metrics, wall_time_s=wall_in, files=run['files'], mode='in-process')
    from .graph import run_graph
    tag = f'{run["name"]}_{run["controller"]}'
    g = run_graph(run['files'], install_dir=args.install, log_dir=out / 'logs' / tag,
                  timeout=args.timeout)
    n = len(inproc.series['t'])
    problems = []
    if not g.completed:
        problems.append('the plant did not report completion')
    bad = {k: v for k, v in g.exit_codes.items() if v != 0}
    if bad:
        problems.append(f'exit codes {bad}')
    expected = ['lvdt', 'p_b', 'p_t', 'reference', 'current', 'position_state']
    if sc.position.mode == 'cascade':
        expected += ['desired_force', 'force_state']
    short = {k: g.samples[k] for k in expected if g.samples[k] != n}
    if short:
        problems.append(f'messages received per topic {short}, {n} expected on each')
    if problems:
        raise RuntimeError(f'{tag}: ' + '; '.join(problems) + f' (logs in {out / "logs" / tag})')
    row = compute_metrics(g.series, graph_counters(g.diagnostics), sc.report.metrics_start,
                          Reference(sc.reference).amplitude(), sc.name, sc.controller)
    diff = float(abs(g.series['x_meas'] - inproc.series['x_meas']).max())
    return dict(row, mode='graph (separate processes)', wall_time_s=g.wall_time,
                real_time_factor=sc.run.duration / g.wall_time,
                inprocess_max_position_diff_m=diff, files=run['files'])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--out', default='out', help='output directory (default: out)')
    ap.add_argument('--install', default='install', help='colcon install directory (default: '
                    'install)')
    ap.add_argument('--inprocess', action='store_true', help='in-process runner only, no ROS')
    ap.add_argument('--timeout', type=float, default=600.0, help='wall-time limit per run [s]')
    ap.add_argument('--only', nargs='*', help='run only these scenario names')
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for run in demo_runs(config_dir()):
        if args.only and run['name'] not in args.only:
            continue
        row = run_one(run, args, out)
        rows.append(row)
        extra = ''
        if 'inprocess_max_position_diff_m' in row:
            extra = (f', real-time factor {row["real_time_factor"]:.2f}, max |x_graph - '
                     f'x_inprocess| = {row["inprocess_max_position_diff_m"]:.3g} m')
        print(f'ran {run["name"]} / {run["controller"]} ({row["mode"]}): {row["duration_s"]:.2f} s '
              f'simulated in {row["wall_time_s"]:.2f} s wall{extra}', file=sys.stderr, flush=True)
    (out / 'metrics.json').write_text(json.dumps(rows, indent=2) + '\n')
    print(format_table(rows))
    print(f'\nwritten: {out / "metrics.json"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
