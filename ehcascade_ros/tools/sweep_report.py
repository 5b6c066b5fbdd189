"""``report --sweep``: figures and a summary table from a sweep's results.

    report --sweep results.parquet --out DIR

Reads the Parquet parts ``sweep`` wrote (a directory, or one part file) and writes to DIR
``summary.json`` and ``summary.md`` (per controller: runs, failures, median, 95th percentile and
worst max |e| [mm], the worst run, the eq (21) bound's violations), ``heatmap_<controller>.png``,
``bound_vs_error.png`` and ``max_error_distribution.png``. The manual: doc/studies.md (The
report).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

import numpy as np

from .sweep import META_KEY, part_files


class SweepReadError(RuntimeError):
    """A results path that is not a readable sweep; the message names the file."""


def load_sweep(path: str | Path) -> tuple[dict, dict[str, np.ndarray]]:
    """(the study's metadata, column -> numpy array) of a sweep's results; failed runs keep their
    rows (NaN metrics); a run_id twice (parts copied together) is kept once."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    path = Path(path)
    if path.is_dir():
        parts = part_files(path)
        if not parts:
            raise SweepReadError(f'{path}: no part-*.parquet files: not a sweep result')
    elif path.is_file():
        parts = [path]
    else:
        raise SweepReadError(f'{path}: no such file or directory')
    tables, meta = [], None
    for p in parts:
        try:
            t = pq.read_table(p)
        except Exception as exc:             # noqa: BLE001 - pyarrow's errors vary
            raise SweepReadError(f'{p}: not a readable Parquet file ({exc})') from None
        raw = (t.schema.metadata or {}).get(META_KEY)
        if raw is None:
            raise SweepReadError(f'{p}: not a sweep result (no {META_KEY.decode()} metadata)')
        try:
            m = json.loads(raw)
        except ValueError as exc:
            raise SweepReadError(f'{p}: damaged sweep metadata ({exc})') from None
        if meta is None:
            meta = m
        elif m.get('fingerprint') != meta.get('fingerprint'):
            raise SweepReadError(f'{p}: from another study than {parts[0]}')
        tables.append(t.replace_schema_metadata(None))
    try:
        table = pa.concat_tables(tables)
    except pa.ArrowInvalid as exc:
        raise SweepReadError(f'{path}: its parts have different columns ({exc})') from None
    cols = {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}
    for need in ('run_id', 'controller', 'max_error_mm', 'failure', 'eq21_bound_mm'):
        if need not in cols:
            raise SweepReadError(f'{path}: no column {need!r}: not a sweep result')
    _, first = np.unique(cols['run_id'].astype(str), return_index=True)
    meta['duplicates'] = len(cols['run_id']) - len(first)
    if meta['duplicates']:
        keep = np.sort(first)
        cols = {k: v[keep] for k, v in cols.items()}
    return meta, cols


def _float(a) -> np.ndarray:
    return np.array([math.nan if x is None else x for x in a], dtype=float) \
        if a.dtype == object else a.astype(float)


def summarize(meta: dict, cols: dict) -> dict:
    """The summary table's numbers, per controller (JSON-ready; NaN -> None)."""
    err = _float(cols['max_error_mm'])
    bound = _float(cols['eq21_bound_mm'])
    ratio = _float(cols['eq21_surface_ratio']) if 'eq21_surface_ratio' in cols else \
        np.full(len(err), math.nan)
    failed = np.array([f is not None for f in cols['failure']])
    varied = [v['key'] for v in meta['varied']]
    out = {}
    for ctl in _controllers(meta, cols):
        sel = cols['controller'] == ctl
        ok = sel & ~failed & np.isfinite(err)
        e = err[ok]
        row = dict(runs=int(sel.sum()), failures=int((sel & failed).sum()),
                   median_max_error_mm=_num(np.median(e)) if len(e) else None,
                   p95_max_error_mm=_num(np.percentile(e, 95)) if len(e) else None,
                   worst_max_error_mm=_num(e.max()) if len(e) else None)
        if len(e):
            i = np.flatnonzero(ok)[int(np.argmax(e))]
            row['worst'] = dict(run_id=str(cols['run_id'][i]), point=int(cols['point'][i]),
                                parameters={k: _num(cols[k][i]) for k in varied})
        has_bound = ok & np.isfinite(bound)
        row['bound_defined'] = int(has_bound.sum())
        row['bound_violations'] = int((has_bound & (err > bound)).sum())
        row['bound_premise_failed'] = int((has_bound & (ratio >= 1.0)).sum())
        row['bound_ratio_max'] = _num(np.max(err[has_bound] / bound[has_bound])) \
            if has_bound.any() else None
        failures = [str(f) for f in cols['failure'][sel & failed]]
        row['failure_reasons'] = _reasons(failures)
        if 'identify_s' in cols:
            row['identification'] = _identification(cols, sel & ~failed)
        out[ctl] = row
    return dict(study=meta['study'], kind=meta['kind'], points=meta['n'], seed=meta.get('seed'),
                scenario=meta.get('scenario'), varied=meta['varied'], controllers=out)


def _identification(cols: dict, ok: np.ndarray) -> dict:
    """An identification study's figures over the runs ``ok``: per parameter the runs that
    identified it, the median and worst |error| [%] and how often the truth lay inside its 95 %
    interval; the friction force's worst error [%]."""
    out = {}
    names = [k[len('identified_'):-len('_error_pct')] for k in cols
             if k.startswith('identified_') and k.endswith('_error_pct')
             and k != 'identified_friction_error_pct']
    for name in names:
        err = np.abs(_float(cols[f'identified_{name}_error_pct'])[ok])
        inside = _float(cols[f'identified_{name}_inside'])[ok]       # NaN: not identified
        inside = inside[np.isfinite(inside)]
        out[name] = dict(identified=int(len(inside)),
                         median_abs_error_pct=_num(np.median(err)) if len(err) else None,
                         worst_abs_error_pct=_num(np.max(err)) if len(err) else None,
                         truth_inside=int(np.sum(inside == 1)))
    fe = np.abs(_float(cols['identified_friction_error_pct'])[ok])
    out['friction_force'] = dict(worst_abs_error_pct=_num(np.max(fe)) if len(fe) else None)
    return out


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None


def _reasons(failures: list[str], top: int = 5) -> dict:
    """How often each kind of failure happened: the reasons with their numbers written N."""
    counts: dict[str, int] = {}
    for f in failures:
        key = _NUMBER.sub('N', f)[:160]
        counts[key] = counts.get(key, 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: -kv[1])[:top])


_NUMBER = re.compile(r'[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?')


def _controllers(meta, cols) -> list[str]:
    seen = list(meta.get('controllers', []))
    return seen + sorted(set(cols['controller']) - set(seen))


def _label(v: dict) -> str:
    return f'{v["key"]} [{v["unit"] or "-"}]'


def markdown(s: dict, figures: list[str]) -> str:
    mm = lambda x: 'n/a' if x is None else f'{x:.4f} mm'           # noqa: E731
    lines = [f'# Sweep {s["study"]}: {s["kind"]}, {s["points"]} points'
             + (f' (seed {s["seed"]})' if s.get('seed') is not None else '')
             + f', base scenario {s["scenario"]}', '',
             'Max |e|: the largest position error (LVDT - reference) over the metrics window, of '
             'the runs that did not fail; p95: the 95th percentile (linear interpolation). The '
             'eq (21) bound is the a-priori L1·(Phi + sup|model mismatch|) of core/bounds.py, '
             'defined for the cascades; a violation is a run above it; premise failed: its '
             'sliding surface left the boundary layer (max|S|/Phi >= 1).', '',
             '| controller | runs | failures | median max \\|e\\| | p95 max \\|e\\| | worst max '
             '\\|e\\| | runs with a bound | bound violations | premise failed | largest max '
             '\\|e\\| / bound |',
             '|---|---|---|---|---|---|---|---|---|---|']
    for ctl, r in s['controllers'].items():
        ratio = 'n/a' if r['bound_ratio_max'] is None else f'{r["bound_ratio_max"]:.3f} [1]'
        lines.append(f'| {ctl} | {r["runs"]} runs | {r["failures"]} runs | '
                     f'{mm(r["median_max_error_mm"])} | {mm(r["p95_max_error_mm"])} | '
                     f'{mm(r["worst_max_error_mm"])} | {r["bound_defined"]} runs | '
                     f'{r["bound_violations"]} runs | {r["bound_premise_failed"]} runs | {ratio} |')
    lines += ['', '## Worst run per controller', '']
    units = {v['key']: v['unit'] for v in s['varied']}
    for ctl, r in s['controllers'].items():
        w = r.get('worst')
        if not w:
            lines.append(f'- {ctl}: no run without failure')
            continue
        # (a dimensionless column's unit, '1', is not written after its value)
        unit = lambda k: '' if units.get(k) == '1' else units.get(k, '')      # noqa: E731
        ps = ', '.join(f'{k} = {v:.6g} {unit(k)}'.rstrip() for k, v in
                       w['parameters'].items() if v is not None)
        lines.append(f'- {ctl}: {mm(r["worst_max_error_mm"])} at `{w["run_id"]}` (point '
                     f'{w["point"]}): {ps}')
    for ctl, r in s['controllers'].items():
        ident = r.get('identification')
        if not ident:
            continue
        pct = lambda x: 'n/a' if x is None else f'{x:.3g} %'           # noqa: E731
        lines += ['', f'## Identification ({ctl} in the loop)', '',
                  'Each run identified from its measured LVDT, chamber pressures and valve '
                  'current, against its plant\'s truth. Identified: the runs whose recording '
                  'determined the parameter (else it is left at the controllers\' value).', '',
                  '| parameter | identified | median \\|error\\| | worst \\|error\\| | truth '
                  'inside the 95 % interval |', '|---|---|---|---|---|']
        for name, f in ident.items():
            if name == 'friction_force':
                continue
            lines.append(f'| {name} | {f["identified"]} of {r["runs"] - r["failures"]} runs | '
                         f'{pct(f["median_abs_error_pct"])} | {pct(f["worst_abs_error_pct"])} | '
                         f'{f["truth_inside"]} of {f["identified"]} runs |')
        lines.append(f'| friction force, 10-200 mm/s | | | '
                     f'{pct(ident["friction_force"]["worst_abs_error_pct"])} | |')
    failing = {c: r['failure_reasons'] for c, r in s['controllers'].items() if r['failure_reasons']}
    if failing:
        lines += ['', '## Failures (most frequent reasons)', '']
        for ctl, reasons in failing.items():
            for why, n in reasons.items():
                lines.append(f'- {ctl}: {n} run{"s" if n != 1 else ""}: {why}')
    lines += ['', '## Figures', ''] + [f'- [{f}]({f})' for f in figures]
    return '\n'.join(lines) + '\n'


# --- figures -----------------------------------------------------------------------------------

def _pyplot():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _cells(kind: str, x: np.ndarray, y: np.ndarray, z: np.ndarray, okz: np.ndarray):
    """(x edges or values, y ..., mean z per cell, cells where every run failed, categorical)."""
    if kind == 'grid':
        xs, ys = np.unique(x), np.unique(y)
        ix, iy = np.searchsorted(xs, x), np.searchsorted(ys, y)
        categorical = True
    else:
        nb = int(min(8, max(3, round(math.sqrt(len(x) / 4)))))
        xs = np.linspace(np.nanmin(x), np.nanmax(x), nb + 1)
        ys = np.linspace(np.nanmin(y), np.nanmax(y), nb + 1)
        ix = np.clip(np.searchsorted(xs, x, side='right') - 1, 0, nb - 1)
        iy = np.clip(np.searchsorted(ys, y, side='right') - 1, 0, nb - 1)
        categorical = False
    shape = (len(ys) - (0 if categorical else 1), len(xs) - (0 if categorical else 1))
    total = np.zeros(shape)
    count = np.zeros(shape)
    runs = np.zeros(shape)
    np.add.at(total, (iy[okz], ix[okz]), z[okz])
    np.add.at(count, (iy[okz], ix[okz]), 1)
    np.add.at(runs, (iy, ix), 1)
    with np.errstate(invalid='ignore', divide='ignore'):
        mean = total / count
    return xs, ys, mean, (runs > 0) & (count == 0), categorical


def _proportional(a: np.ndarray, b: np.ndarray) -> bool:
    """a = c·b over every run (c > 0, to 1e-9), both finite and nonzero there."""
    if a.shape != b.shape or not len(a):
        return False
    ok = np.isfinite(a) & np.isfinite(b) & (a != 0) & (b != 0)
    if not ok.all():
        return False
    r = a / b
    return bool(r.min() > 0 and r.max() / r.min() - 1.0 < 1e-9)


def factors(meta, cols) -> list[dict]:
    """The varied parameters as the factors the study varies independently: parameters whose values
    keep one ratio over every run (a Monte Carlo's friction scale draws F_c, F_s and sigma_v
    together) are one factor, shown as the factor of its first parameter's median (``unit`` 'x');
    every other parameter is a factor of its own. Each: key, label, unit, values (per row)."""
    groups: list[list[dict]] = []
    for v in meta['varied']:
        a = _float(cols[v['key']])
        for g in groups:
            if _proportional(a, _float(cols[g[0]['key']])):
                g.append(v)
                break
        else:
            groups.append([v])
    out = []
    for g in groups:
        a = _float(cols[g[0]['key']])
        if len(g) == 1:
            out.append(dict(key=g[0]['key'], unit=g[0]['unit'], label=_label(g[0]), values=a))
        else:
            keys = ', '.join(v['key'] for v in g)
            out.append(dict(key=keys, unit='x', values=a / float(np.median(a)),
                            label=f'{keys} [x median] (one factor)'))
    return out


def heatmaps(meta, cols, out: Path) -> list[str]:
    varied = factors(meta, cols)
    if len(varied) < 2:
        return []
    plt = _pyplot()
    from matplotlib.ticker import FuncFormatter, MaxNLocator
    err = _float(cols['max_error_mm'])
    ok = np.array([f is None for f in cols['failure']]) & np.isfinite(err)
    pairs = [(i, j) for i in range(1, len(varied)) for j in range(i)]
    panels = {}
    for ctl in _controllers(meta, cols):
        sel = cols['controller'] == ctl
        panels[ctl] = [_cells(meta['kind'], varied[j]['values'][sel], varied[i]['values'][sel],
                              err[sel], ok[sel])
                       for i, j in pairs]
    written = []
    what = ('grid cell' + (' (mean over the other parameters)' if len(varied) > 2 else '')
            if meta['kind'] == 'grid' else 'mean over the runs in each bin')
    for ctl, ps in panels.items():
        # one color scale a controller (its own sensitivities; the controllers side by side:
        # max_error_distribution.png)
        allz = np.concatenate([p[2].ravel() for p in ps])
        allz = allz[np.isfinite(allz)]
        vmin, vmax = (float(allz.min()), float(allz.max())) if len(allz) else (0.0, 1.0)
        k = len(varied) - 1
        fig, axes = plt.subplots(k, k, figsize=(3.0 * k + 2.0, 2.7 * k + 0.9), squeeze=False,
                                 layout='constrained')
        mesh = None
        for (i, j), (xs, ys, mean, dead, categorical) in zip(pairs, ps):
            ax = axes[i - 1][j]
            if categorical:
                mesh = ax.pcolormesh(np.arange(len(xs) + 1) - 0.5, np.arange(len(ys) + 1) - 0.5,
                                     mean, vmin=vmin, vmax=vmax, cmap='viridis')
                ax.set_xticks(range(len(xs)), [f'{v:.3g}' for v in xs], fontsize=7,
                              rotation=30)
                ax.set_yticks(range(len(ys)), [f'{v:.3g}' for v in ys], fontsize=7)
                if mean.size <= 64:
                    for (r, c), val in np.ndenumerate(mean):
                        if np.isfinite(val):
                            ax.text(c, r, f'{val:.3g}', ha='center', va='center', fontsize=6,
                                    color='w' if val < (vmin + vmax) / 2 else 'k')
                cy, cx = np.nonzero(dead)
            else:
                mesh = ax.pcolormesh(xs, ys, mean, vmin=vmin, vmax=vmax, cmap='viridis')
                ax.tick_params(labelsize=7)
                ax.tick_params(axis='x', labelrotation=30)
                for axis in (ax.xaxis, ax.yaxis):        # SI values, no '1e-6' offset text
                    axis.set_major_locator(MaxNLocator(4))
                    axis.set_major_formatter(FuncFormatter(lambda v, _: f'{v:.3g}'))
                cy, cx = np.nonzero(dead)
                cx, cy = (xs[cx] + xs[cx + 1]) / 2, (ys[cy] + ys[cy + 1]) / 2
            ax.plot(cx, cy, 'rx', ms=7, mew=1.5)
            ax.set_xlabel(varied[j]['label'], fontsize=8)
            ax.set_ylabel(varied[i]['label'], fontsize=8)
        for i in range(1, k + 1):
            for j in range(i, k):
                axes[i - 1][j].set_visible(False)
        cb = fig.colorbar(mesh, ax=axes, shrink=0.8 if k > 1 else 1.0)
        cb.set_label(f'max |e| [mm] ({what})')
        fig.suptitle(f'{meta["study"]}: {ctl}, max |e| [mm] over each pair of factors\n'
                     '(red x: every run there failed; blank: no run)', fontsize=10)
        name = f'heatmap_{ctl}.png'
        fig.savefig(out / name, dpi=90 if k > 3 else 110, bbox_inches='tight')
        plt.close(fig)
        written.append(name)
    return written


def one_parameter(meta, cols, out: Path) -> list[str]:
    varied = factors(meta, cols)
    if len(varied) != 1:
        return []
    plt = _pyplot()
    v = varied[0]
    err = _float(cols['max_error_mm'])
    ok = np.array([f is None for f in cols['failure']]) & np.isfinite(err)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for ctl in _controllers(meta, cols):
        sel = (cols['controller'] == ctl) & ok
        x = v['values'][sel]
        o = np.argsort(x)
        ax.plot(x[o], err[sel][o], 'o-' if meta['kind'] == 'grid' else 'o', ms=3, label=ctl)
    ax.set_xlabel(v['label'])
    ax.set_ylabel('max |e| [mm]')
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8)
    name = f'max_error_vs_{v["key"].split(", ")[0]}.png'
    fig.tight_layout()
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return [name]


def bound_figure(meta, cols, out: Path) -> list[str]:
    err = _float(cols['max_error_mm'])
    bound = _float(cols['eq21_bound_mm'])
    ok = np.array([f is None for f in cols['failure']]) & np.isfinite(err) & np.isfinite(bound) \
        & (err > 0) & (bound > 0)
    if not ok.any():
        return []
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    for ctl in _controllers(meta, cols):
        sel = ok & (cols['controller'] == ctl)
        if sel.any():
            over = sel & (err > bound)
            ax.scatter(bound[sel], err[sel], s=10, label=f'{ctl} ({int(over.sum())} above)')
            if over.any():
                ax.scatter(bound[over], err[over], s=40, facecolors='none', edgecolors='r')
    lo = min(err[ok].min(), bound[ok].min()) / 1.5
    hi = max(err[ok].max(), bound[ok].max()) * 1.5
    ax.plot([lo, hi], [lo, hi], 'k--', lw=0.8, label='max |e| = bound')
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.set_xlabel('eq (21) a-priori bound L1·(Phi + sup|mismatch|) [mm]')
    ax.set_ylabel('measured max |e| [mm]')
    ax.set_title(f'{meta["study"]}: the bound beside the measured error (cascades; red: above)',
                 fontsize=9)
    ax.grid(True, which='both', lw=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / 'bound_vs_error.png', dpi=110)
    plt.close(fig)
    return ['bound_vs_error.png']


def distribution_figure(meta, cols, out: Path) -> list[str]:
    err = _float(cols['max_error_mm'])
    ok = np.array([f is None for f in cols['failure']]) & np.isfinite(err)
    if not ok.any():
        return []
    plt = _pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.5))
    bins = np.linspace(err[ok].min(), err[ok].max(), 31) if err[ok].max() > err[ok].min() else 10
    for ctl in _controllers(meta, cols):
        e = np.sort(err[ok & (cols['controller'] == ctl)])
        if len(e):
            a1.step(e, np.arange(1, len(e) + 1) / len(e), where='post',
                    label=f'{ctl} ({len(e)} runs)')
            a2.hist(e, bins=bins, histtype='step', lw=1.2, label=ctl)
    a1.set_xlabel('max |e| [mm]')
    a1.set_ylabel('fraction of runs at or below [1]')
    a1.set_title('empirical distribution (ECDF)', fontsize=9)
    a2.set_xlabel('max |e| [mm]')
    a2.set_ylabel('runs per bin [count]')
    a2.set_title('histogram', fontsize=9)
    for a in (a1, a2):
        a.grid(True, lw=0.3)
        a.legend(fontsize=8)
    fig.suptitle(f'{meta["study"]}: max |e| over {meta["kind"]} points, runs that did not fail',
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(out / 'max_error_distribution.png', dpi=110)
    plt.close(fig)
    return ['max_error_distribution.png']


def write_report(path, out: Path) -> dict:
    """Every file of the report; returns the summary."""
    meta, cols = load_sweep(path)
    out.mkdir(parents=True, exist_ok=True)
    figures = (heatmaps(meta, cols, out) + one_parameter(meta, cols, out)
               + bound_figure(meta, cols, out) + distribution_figure(meta, cols, out))
    s = summarize(meta, cols)
    s['source'] = str(path)
    s['duplicates'] = meta['duplicates']
    s['figures'] = figures
    (out / 'summary.json').write_text(json.dumps(s, indent=2) + '\n')
    (out / 'summary.md').write_text(markdown(s, figures))
    return s


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='report --sweep', description=__doc__.splitlines()[0])
    ap.add_argument('--sweep', required=True, help="a sweep's results (the --out directory of "
                    'sweep, or one of its part files)')
    ap.add_argument('--out', default='report', help='output directory (default: report)')
    args = ap.parse_args(argv)
    try:
        s = write_report(args.sweep, Path(args.out))
    except SweepReadError as exc:
        print(f'report: {exc}', file=sys.stderr)
        return 1
    out = Path(args.out)
    if s['duplicates']:
        print(f'report: warning: {s["duplicates"]} rows repeat a run_id in {args.sweep}; each '
              'run is counted once', file=sys.stderr)
    print((out / 'summary.md').read_text(), end='')
    print(f'written: {out / "summary.json"}, {out / "summary.md"}, '
          + ', '.join(str(out / f) for f in s['figures']))
    return 0


if __name__ == '__main__':
    sys.exit(main())
