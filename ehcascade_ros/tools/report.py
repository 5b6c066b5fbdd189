"""``report``: metrics and plots from recorded runs.

    report RUN.mcap [RUN.mcap ...] --out DIR [--figure NAME=RUN1.mcap,RUN2.mcap ...]
    report --sweep RESULTS.parquet --out DIR      # a sweep's results: ehcascade_ros.tools.sweep_report

Writes DIR/metrics.json and DIR/metrics.txt (one row per file: max and RMS position error in mm and
% of the reference amplitude, RMS force error, peak current, current-limit hits) and, per
``--figure`` (default: one figure ``runs`` with every file), a PNG in the style of the paper's Figs
5-7: position and reference, position error, servovalve current, desired and actual pressure force,
and sliding surface, the runs overlaid. A missing, empty or foreign file is reported and skipped; a
truncated one is used up to where it ends, with a warning.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import numpy as np

from ..core.config import build_groups
from ..core.reference import Reference, ReferenceParams
from ..core.runner import compute_metrics
from ..core.sensors import filter_coefficient
from ..core.spec import ParamError, infos
from ..recording.mcapio import RecordingError, TruncatedRecording
from ..recording.run import RecordedRun, load_run

COLUMNS = (
    ('scenario', 'scenario', '{:<26}'),
    ('controller', 'controller', '{:<15}'),     # adaptive_robust is the longest name
    ('max_error_mm', 'max |e| [mm]', '{:>12.4f}'),
    ('rms_error_mm', 'rms e [mm]', '{:>10.4f}'),
    ('max_error_pct', 'max |e| [% A]', '{:>13.2f}'),
    ('rms_force_error_n', 'rms e_F [N]', '{:>11.1f}'),
    ('peak_current_a', 'peak i_v [mA]', '{:>13.2f}'),
    ('current_roughness_a', 'roughness [uA]', '{:>14.2f}'),
    ('velocity_estimate_rms_error_m_s', 'rms e_v [mm/s]', '{:>14.2f}'),
    ('current_limit_hits', 'limit hits [-]', '{:>14d}'),
)
#: metrics kept in SI units, shown in the table's (A -> mA, uA; m/s -> mm/s)
DISPLAY_SCALE = {'peak_current_a': 1e3, 'current_roughness_a': 1e6,
                 'velocity_estimate_rms_error_m_s': 1e3}


def counters(diagnostics: dict) -> dict:
    """The event counters of a run, from the nodes' final /diagnostics."""
    def get(node, key):
        v = diagnostics.get(node, {}).get(key)
        return int(v) if v is not None else 0
    return dict(current_limit_hits=get('force_loop', 'current_limit_hits')
                + get('position_loop', 'pidf_current_limit_hits'),
                gain_guard_hits=get('force_loop', 'gain_guard_hits'),
                end_stop_hits=get('plant', 'end_stop_hits'))


def run_metrics(run: RecordedRun) -> dict:
    """The metrics row of a recorded run (the same definition as the in-process runner's)."""
    try:
        # from the file's metadata records (not covered by a CRC: a damaged file can hold
        # anything there)
        names = {i.name for i in infos(ReferenceParams)} | {'control_rate'}
        ref_values = {k: v for k, v in run.parameters.get('reference', {}).items() if k in names}
        amplitude = Reference(build_groups('reference', ref_values)[ReferenceParams]).amplitude() \
            if ref_values else float(np.nanmax(np.abs(run.series['x_d'])))
        metrics_start = float(run.run.get('metrics_start', 0.0))
        fl = run.parameters.get('force_loop', {})
        # the readings' age and the LVDT's filter: the rig's (the plant's; files before had none)
        plant = run.parameters.get('plant', {})
        md = int(plant.get('measurement_delay', 0))
        alpha = filter_coefficient(float(plant.get('lvdt_filter_frequency', 0.0)),
                                   1.0 / float(plant.get('control_rate', 2000.0)))
        latency = int(fl.get('command_delay', 0)) + int(fl.get('measurement_delay', 0))
        lag = int(fl.get('command_delay', 0)) + md if latency and fl.get('predict', True) and \
            run.parameters.get('position_loop', {}).get('mode', 'cascade') == 'cascade' else 0
    except (ParamError, ValueError, TypeError, AttributeError) as exc:
        raise RecordingError(f'{run.path}: its recorded parameters are not valid ({exc})') from None
    t = run.series['t']
    if len(t) == 0:
        raise RecordingError(f'{run.path}: no samples recorded')
    note = None
    if t[-1] < metrics_start:
        note = (f'{run.path}: the run ends at t = {t[-1]:.6g} s, before its metrics window '
                f'(t >= {metrics_start:g} s): its metrics cover the whole run')
        metrics_start = float(t[0])
    scenario = str(run.run.get('scenario') or run.path.stem)
    controller = str(run.run.get('controller') or _controller_of(run))
    series = run.series
    if np.any(np.isfinite(series['v_true'])) and 'position.velocity' in series:
        # a simulation's recording: the loop's velocity estimate against the piston's truth
        series = dict(series, v=series['v_true'], v_est=series['position.velocity'])
    row = compute_metrics(series, counters(run.diagnostics), metrics_start, amplitude,
                          scenario, controller, force_error_lag=lag, measurement_lag=md,
                          lvdt_alpha=alpha)
    row['file'] = str(run.path)
    row['truncated'] = run.info.truncated
    if note:
        row['note'] = note
    return row


def _controller_of(run: RecordedRun) -> str:
    pos = run.parameters.get('position_loop', {}).get('mode')
    if pos == 'pidf':
        return 'pidf'
    mode = run.parameters.get('force_loop', {}).get('mode')
    return {'sliding': 'robust', 'nominal': 'nominal'}.get(mode, '?')


def format_table(rows: list[dict]) -> str:
    head = ' '.join(fmt.replace('.4f', '').replace('.2f', '').replace('.1f', '').replace('d}', '}')
                    .format(title) for _, title, fmt in COLUMNS)
    lines = [head, '-' * len(head)]
    for r in rows:
        cells = []
        for key, _, fmt in COLUMNS:
            val = r.get(key)
            if key in DISPLAY_SCALE and val is not None:
                val = val * DISPLAY_SCALE[key]
            if val is None:
                width = int(''.join(ch for ch in fmt if ch.isdigit())[:2] or 8)
                cells.append('n/a'.rjust(width))
            else:
                cells.append(fmt.format(val))
        lines.append(' '.join(cells))
    return '\n'.join(lines)


def plot_runs(runs: list[RecordedRun], path: Path, title: str = '') -> None:
    """The paper-style figure: five panels over time, the runs overlaid."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    supply = any('p_supply' in r.series for r in runs)
    n = 6 if supply else 5
    fig, ax = plt.subplots(n, 1, figsize=(8.0, 11.0 + (2.0 if supply else 0.0)), sharex=True)
    for k, run in enumerate(runs):
        s = run.series
        t, c = s['t'], f'C{k}'
        label = run.label.replace('$', r'\$')     # a name from the file, never mathtext
        if k == 0:
            ax[0].plot(t, s['x_d'] * 1e3, 'k--', lw=1.0, label='reference x_d')
        ax[0].plot(t, s['x_meas'] * 1e3, color=c, lw=1.0, label=label)
        ax[1].plot(t, (s['x_meas'] - s['x_d']) * 1e3, color=c, lw=1.0, label=label)
        ax[2].plot(t, s['current'] * 1e3, color=c, lw=1.0, label=label)
        if np.any(np.isfinite(s['F_pd'])):
            ax[3].plot(t, s['F_pd'], color=c, lw=1.0, ls='--', label=f'{label}: F_pd')
            ax[3].plot(t, s['F_p'], color=c, lw=1.0, label=f'{label}: F_p')
            ax[4].plot(t, s['S'], color=c, lw=1.0, label=label)
            phi = run.parameters.get('force_loop', {}).get('phi')
            if isinstance(phi, (int, float)) and phi > 0 and \
                    run.parameters.get('force_loop', {}).get('mode') == 'sliding':
                ax[4].axhline(phi, color=c, lw=0.6, ls=':')
                ax[4].axhline(-phi, color=c, lw=0.6, ls=':')
        if supply and 'p_supply' in s:
            ax[5].plot(t, s['p_supply'] / 1e6, color=c, lw=1.0, label=label)
    labels = ('position x_p [mm]', 'error x_p - x_d [mm]', 'current i_v [mA]',
              'pressure force [N]', 'sliding surface S [N]', 'supply port p_S [MPa abs]')
    for a, lab in zip(ax, labels):
        a.set_ylabel(lab)
        a.grid(True, lw=0.3)
        if a.lines:
            a.legend(fontsize=7, loc='upper right')
    ax[-1].set_xlabel('time t [s]')
    ax[4].text(0.01, 0.02, 'dotted: ±Φ (boundary layer)', transform=ax[4].transAxes, fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def load_runs(files) -> tuple[dict[str, RecordedRun], list[str]]:
    """Load each file; problems are collected as messages, never raised."""
    runs, problems = {}, []
    for f in files:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter('always', TruncatedRecording)   # ours only: not a third party's
            try:
                runs[str(f)] = load_run(f)
            except RecordingError as exc:
                problems.append(f'skipped: {exc}')
        for w in caught:
            if issubclass(w.category, TruncatedRecording):
                problems.append(f'warning: {w.message}')
    return runs, problems


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if any(a == '--sweep' or a.startswith('--sweep=') for a in argv):
        from .sweep_report import main as sweep_main
        return sweep_main(argv)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 epilog='report --sweep RESULTS --out DIR: the report of a sweep')
    ap.add_argument('files', nargs='+', help='recorded runs (.mcap)')
    ap.add_argument('--out', default='report', help='output directory (default: report)')
    ap.add_argument('--figure', action='append', default=[], metavar='NAME=F1,F2',
                    help='a figure overlaying these files (repeatable); default: all in "runs"')
    args = ap.parse_args(argv)
    out = Path(args.out)
    runs, problems = load_runs(args.files)
    rows = []
    for f, run in list(runs.items()):
        try:
            rows.append(run_metrics(run))
        except RecordingError as exc:
            problems.append(f'skipped: {exc}')
            del runs[f]
    problems += [f'warning: {r["note"]}' for r in rows if r.get('note')]
    for p in problems:
        print(p, file=sys.stderr)
    if not runs:
        print(f'report: no readable recording among {", ".join(map(str, args.files))}',
              file=sys.stderr)
        return 1
    out.mkdir(parents=True, exist_ok=True)
    (out / 'metrics.json').write_text(json.dumps(rows, indent=2) + '\n')
    table = format_table(rows)
    (out / 'metrics.txt').write_text(table + '\n')
    print(table)
    figures = {}
    for spec in args.figure:
        name, _, files = spec.partition('=')
        figures[name] = [f for f in files.split(',') if f]
    if not figures:
        figures['runs'] = list(runs)
    for name, files in figures.items():
        chosen = [runs[f] for f in files if f in runs]
        if chosen:
            plot_runs(chosen, out / f'{name}.png', title=name)
            print(f'written: {out / (name + ".png")}')
    print(f'written: {out / "metrics.json"}, {out / "metrics.txt"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
