"""The structural benchmark (``make bench-structural``; not a test): the controllers on rigs that
differ from their model in structure, figures printed beside their targets, exit 1 on a miss.

    python test/bench_structural.py [--combined 200] [--workflow 20] [--seed 37]
                                    [--json out/structural.json]

The rigs are the ``structural`` spread (core/montecarlo.py): each deviation alone at a realistic
size, then rigs drawing every deviation together with the parameter spreads wider than the
adaptive laws' projection bounds. Each runs the nominal scenario (5 Hz, 10 mm sine, 2 kHz
lockstep, the rig's measured sensors) on the batch core.

1. Every rig with the controllers' nominal model (gains designed for the rate and the delay), the
   four controllers, the two robust cascades with the disturbance compensation (D1), and the
   adaptive one told the rig's truth where its model has a parameter for it (an identification's
   upper bound): printed, not gated.
2. The README's workflow on the singles and the first ``--workflow`` combined rigs: the
   identification run with the PIDF, ``identify`` (in-process, as the command does), then every
   controller run with the identified params file (so the PIDF is identified and designed the
   same way). Gated (keys of the JSON): ``structural_trips`` = 0,
   ``structural_worst_ratio_to_pidf`` <= 1.0 and ``structural_median_ratio_to_pidf`` <= 0.5 (the
   best cascade's max error over the PIDF's, per rig), ``structural_robust_vs_nominal_worst``
   <= 1.0 (the robust cascade's over the nominal's, at its worst rig), ``identify_failures`` = 0
   (a traceback, or a run that tripped before identify had a recording).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from ehcascade_ros.core import batch                                    # noqa: E402
from ehcascade_ros.core.montecarlo import spread, structural_label      # noqa: E402
from ehcascade_ros.core.config import layered_params                     # noqa: E402
from ehcascade_ros.core.runner import Scenario                           # noqa: E402
from helpers import CONFIG, controller_files                             # noqa: E402

#: (label, controller file, disturbance_compensation, told): the four shipped controllers as they
#: are, the two robust cascades with the observer's disturbance force cancelled, (D1), and the
#: adaptive one told the rig's truth where its model has a parameter for it (``told``: the upper
#: bound of what an identification can give it; not gated)
CONTROLLERS = (('robust', 'robust', 0.0, False), ('nominal', 'nominal', 0.0, False),
               ('adaptive_robust', 'adaptive_robust', 0.0, False), ('pidf', 'pidf', 0.0, False),
               ('robust+D1', 'robust', 1.0, False), ('adaptive+D1', 'adaptive_robust', 1.0, False),
               ('adaptive+D1 told', 'adaptive_robust', 1.0, True))
LABELS = tuple(c[0] for c in CONTROLLERS)
GATED = tuple(c[0] for c in CONTROLLERS if not c[3])
CASCADES = tuple(c[0] for c in CONTROLLERS if c[1] != 'pidf' and not c[3])

#: what the controllers' model has of the rig: {node: {its parameter: the plant's}}
TOLD = {'force_loop': dict(C_v='C_v', beta_e='beta_e', C_L='C_L', m_p='m_p',
                           valve_frequency='valve_frequency', valve_damping='valve_damping',
                           flow_gain_asymmetry='flow_gain_asymmetry',
                           spool_overlap='spool_overlap'),
        'position_loop': dict(m_p='m_p', F_c='F_c', F_s='F_s', v_s='v_s', sigma_v='sigma_v',
                              load_stiffness='load_stiffness', load_damping='load_damping')}
TARGETS = dict(structural_trips=('==', 0), structural_worst_ratio_to_pidf=('<=', 1.0),
               structural_median_ratio_to_pidf=('<=', 0.5),
               structural_robust_vs_nominal_worst=('<=', 1.0))


def identified_file(rig: dict, tmp: Path, i: int):
    """The README's workflow up to the params file: the identification run with the PIDF on the
    rig (the band multisine, the rig's measured sensors; batch core), ``identify`` on it as the
    command does (in-process). Returns (the identified params file or None, the reason it is
    None, identify's warnings)."""
    from ehcascade_ros.core import identify as ident
    from ehcascade_ros.tools.identify import params_yaml
    v = layered_params([CONFIG / 'scenarios' / 'nominal.yaml', *controller_files('pidf'),
                        CONFIG / 'scenarios' / 'identification.yaml'])
    v.setdefault('plant', {}).update(rig)
    run = batch.run_scenario_fast(Scenario.from_values(v, 'identification', 'pidf'))
    if run.metrics['interlock']:
        return None, f'the identification run tripped: {run.metrics["interlock"]}', []
    known = ident.KnownRig()
    try:
        res = ident.identify([ident.run_signals(run, known)], known)
        text = params_yaml(res, ['bench_structural'], False)
    except Exception as exc:                      # counted: identify must not end so
        return None, f'identify raised {type(exc).__name__}: {exc}', []
    f = tmp / f'identified_{i}.yaml'
    f.write_text(text)
    try:                                           # the nodes would refuse the file
        Scenario.from_files([CONFIG / 'scenarios' / 'nominal.yaml',
                             *controller_files('adaptive_robust'), f])
    except ValueError as exc:
        return None, f'identify wrote a value the nodes refuse: {exc}', []
    return f, '', list(getattr(res, 'structure_warnings', []) or [])


def run_rig(rig: dict, identified: Path | None = None) -> dict:
    """Each controller's max error [mm] and interlock outcome on one rig (``identified``: the
    params file every controller is run with, the README's workflow)."""
    out = {}
    extra = [identified] if identified is not None else []
    for label, ctl, comp, told in CONTROLLERS:
        if told and identified is not None:
            continue
        v = layered_params([CONFIG / 'scenarios' / 'nominal.yaml', *controller_files(ctl),
                            *extra])
        v.setdefault('plant', {}).update(rig)
        v.setdefault('position_loop', {})['disturbance_compensation'] = comp
        if told:
            for node, names in TOLD.items():
                v.setdefault(node, {}).update({k: rig[p] for k, p in names.items() if p in rig})
        sc = Scenario.from_values(v, 'structural', ctl)       # the rate-aware design sees it
        m = batch.run_scenario_fast(sc).metrics
        out[label] = dict(max_error_mm=m['max_error_mm'], interlock=m['interlock'])
    return out


def _summary(rows: list, labels) -> dict:
    """The gated figures over ``rows`` (each a rig's {label: {max_error_mm, interlock}})."""
    cascades = [c for c in CASCADES if c in labels]
    trips = sum(1 for row in rows for c in labels if row[c]['interlock'])
    ratio = [min(row[c]['max_error_mm'] for c in cascades) / row['pidf']['max_error_mm']
             for row in rows]
    rvn = [row['robust']['max_error_mm'] / row['nominal']['max_error_mm'] for row in rows]
    return dict(structural_trips=trips, structural_worst_ratio_to_pidf=float(max(ratio)),
                structural_median_ratio_to_pidf=float(np.median(ratio)),
                structural_robust_vs_nominal_worst=float(max(rvn)))


def _print_row(label, r, labels):
    print(f'{label:<12}' + ''.join(
        f'{r[c]["max_error_mm"]:>12.3f}' + (' TRIP' if r[c]['interlock'] else '     ')
        for c in labels), flush=True)


def main(argv=None) -> int:
    import tempfile
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--combined', type=int, default=200, help='rigs drawing every deviation')
    ap.add_argument('--seed', type=int, default=37)
    ap.add_argument('--json', type=Path, default=Path('out/structural.json'))
    ap.add_argument('--workflow', type=int, default=20,
                    help='combined rigs (after the singles) run through the README workflow')
    a = ap.parse_args(argv)
    batch.compile_batch_core()
    t0 = time.perf_counter()
    rigs = spread('structural', 7 + a.combined, a.seed)
    print('1. The controllers with the nominal model (not identified), every rig; max error, mm')
    print(f'{"rig":<12}' + ''.join(f'{c:>17}' for c in LABELS))
    paper = run_rig({})
    _print_row('paper', paper, LABELS)
    rows = []
    for i, rig in enumerate(rigs):
        r = run_rig(rig)
        rows.append(dict(rig=structural_label(i), plant=rig, **r))
        if rows[-1]['rig'] != 'combined':
            _print_row(rows[-1]['rig'], r, LABELS)
    comb = [row for row in rows if row['rig'] == 'combined']
    for c in LABELS:
        e = np.array([row[c]['max_error_mm'] for row in comb]) if comb else np.zeros(1)
        print(f'combined ({len(comb)} rigs) {c}: median {np.median(e):.3f} mm, worst '
              f'{e.max():.3f} mm, trips {sum(1 for row in comb if row[c]["interlock"])}')
    nominal = _summary(rows, GATED)
    told = [row['adaptive+D1 told']['max_error_mm'] / row['pidf']['max_error_mm'] for row in rows]
    print(f'nominal model: ' + ', '.join(f'{k} {v:.3g}' for k, v in nominal.items()))
    print(f'adaptive+D1 told the truth: median {np.median(told):.3g}x, worst {max(told):.3g}x the '
          f'PIDF, {sum(1 for row in rows if row["adaptive+D1 told"]["interlock"])} trips')

    n_wf = 7 + min(a.workflow, a.combined)
    print(f'\n2. The README workflow on {n_wf} rigs (the singles and {n_wf - 7} combined): the '
          f'identification run with the PIDF, identify, every controller with the identified file')
    wf_labels = GATED
    print(f'{"rig":<12}' + ''.join(f'{c:>17}' for c in wf_labels))
    tmp = Path(tempfile.mkdtemp(prefix='bench_structural_'))
    wf, failures = [], []
    for i, rig in enumerate(rigs[:n_wf]):
        f, why, warnings = identified_file(rig, tmp, i)
        label = structural_label(i)
        if f is None:
            failures.append(dict(rig=label, index=i, reason=why))
            print(f'{label:<12} identification failed: {why}')
            continue
        r = run_rig(rig, f)
        wf.append(dict(rig=label, index=i, plant=rig, structure_warnings=warnings, **r))
        _print_row(label, r, wf_labels)
    figures = dict(_summary(wf, wf_labels) if wf else dict.fromkeys(TARGETS, math.inf),
                   identify_failures=len(failures), workflow_rigs=n_wf,
                   nominal_model=nominal, told_median_ratio_to_pidf=float(np.median(told)),
                   told_worst_ratio_to_pidf=float(max(told)), rigs=len(rows),
                   wall_s=time.perf_counter() - t0)
    missed = []
    for key, (op, target) in dict(TARGETS, identify_failures=('==', 0)).items():
        v = figures[key]
        ok = v == target if op == '==' else v <= target
        print(f'{key} = {v:.3g} (target {op} {target}){"" if ok else "  MISSED"}')
        if not ok:
            missed.append(key)
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps(dict(figures=figures, missed=missed, paper=paper, rows=rows,
                                      workflow=wf, identify_failures=failures), indent=1))
    print(f'{len(rows)} rigs, {n_wf} through the workflow, in {figures["wall_s"]:.1f} s; '
          f'{len(missed)} of {len(TARGETS) + 1} targets missed -> {a.json}')
    return 1 if missed else 0


if __name__ == '__main__':
    sys.exit(main())
