"""The main job: every paper scenario with every controller; a metrics table printed and written.

    python -m ehcascade_ros.demo [--out out] [--only NAME ...]

Runs are listed in ``config/demo.yaml``. Each run layers params files (scenario, gain set,
controller) exactly as the nodes would take them with ``--ros-args --params-file``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import yaml

from .core.config import config_dir
from .core.runner import Scenario, run_scenario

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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--out', default='out', help='output directory (default: out)')
    ap.add_argument('--only', nargs='*', help='run only these scenario names')
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for run in demo_runs(config_dir()):
        if args.only and run['name'] not in args.only:
            continue
        sc = Scenario.from_files(run['files'], run['name'], run['controller'])
        t0 = time.perf_counter()
        res = run_scenario(sc)
        wall = time.perf_counter() - t0
        row = dict(res.metrics, wall_time_s=wall, files=run['files'])
        rows.append(row)
        print(f'ran {run["name"]} / {run["controller"]}: {sc.run.duration:.2f} s simulated in '
              f'{wall:.2f} s wall', file=sys.stderr)
    (out / 'metrics.json').write_text(json.dumps(rows, indent=2) + '\n')
    print(format_table(rows))
    print(f'\nwritten: {out / "metrics.json"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
