"""The structural benchmark (``make bench-structural``; not a test): the controllers on rigs that
differ from their model in structure, figures printed beside their targets, exit 1 on a miss.

    python test/bench_structural.py [--combined 40] [--seed 37] [--json out/structural.json]

The rigs are the ``structural`` spread (core/montecarlo.py): each deviation alone at a realistic
size, then rigs drawing every deviation together with the parameter spreads wider than the
adaptive laws' projection bounds. Each rig runs the nominal scenario (5 Hz, 10 mm sine, 2 kHz
lockstep, the rig's measured sensors) on the batch core with the four controllers designed for
the rate and the delay on the controllers' nominal model (not identified: the identify -> design
-> run workflow on each rig is not part of this benchmark yet, and the figures say so), and the
two robust cascades again with the disturbance compensation (D1) on.

Targets (keys of the JSON): ``structural_trips`` = 0, ``structural_worst_ratio_to_pidf`` <= 1.0
and ``structural_median_ratio_to_pidf`` <= 0.5 (the best cascade's max error over the PIDF's, per
rig), ``structural_robust_vs_nominal_worst`` <= 1.0 (the robust cascade's max error over the
nominal's at the rig where that ratio is worst).
"""

from __future__ import annotations

import argparse
import json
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


def run_rig(rig: dict) -> dict:
    """Each controller's max error [mm] and interlock outcome on one rig."""
    out = {}
    for label, ctl, comp, told in CONTROLLERS:
        v = layered_params([CONFIG / 'scenarios' / 'nominal.yaml', *controller_files(ctl)])
        v.setdefault('plant', {}).update(rig)
        v.setdefault('position_loop', {})['disturbance_compensation'] = comp
        if told:
            for node, names in TOLD.items():
                v.setdefault(node, {}).update({k: rig[p] for k, p in names.items() if p in rig})
        sc = Scenario.from_values(v, 'structural', ctl)       # the rate-aware design sees it
        m = batch.run_scenario_fast(sc).metrics
        out[label] = dict(max_error_mm=m['max_error_mm'], interlock=m['interlock'])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--combined', type=int, default=40, help='rigs drawing every deviation')
    ap.add_argument('--seed', type=int, default=37)
    ap.add_argument('--json', type=Path, default=Path('out/structural.json'))
    a = ap.parse_args(argv)
    batch.compile_batch_core()
    t0 = time.perf_counter()
    rigs = spread('structural', 7 + a.combined, a.seed)
    rows = []
    print(f'{"rig":<12}' + ''.join(f'{c:>17}' for c in LABELS) + '   (max error, mm)')
    rigs = [{}] + rigs                        # the paper's model first, for scale
    for i, rig in enumerate(rigs):
        r = run_rig(rig)
        label = 'paper' if i == 0 else structural_label(i - 1)
        rows.append(dict(rig=label, plant=rig, **r))
        if label != 'combined':
            print(f'{label:<12}' + ''.join(
                f'{r[c]["max_error_mm"]:>12.3f}' + (' TRIP' if r[c]['interlock'] else '     ')
                for c in LABELS))
    paper, rows = rows[0], rows[1:]            # the targets are the family's
    trips = sum(1 for row in rows for c in GATED if row[c]['interlock'])
    ratio = np.array([min(row[c]['max_error_mm'] for c in CASCADES) / row['pidf']['max_error_mm']
                      for row in rows])
    rvn = np.array([row['robust']['max_error_mm'] / row['nominal']['max_error_mm']
                    for row in rows])
    comb = [row for row in rows if row['rig'] == 'combined']
    if comb:
        for c in LABELS:
            e = np.array([row[c]['max_error_mm'] for row in comb])
            print(f'combined ({len(comb)} rigs) {c}: median {np.median(e):.3f} mm, worst '
                  f'{e.max():.3f} mm, trips {sum(1 for row in comb if row[c]["interlock"])}')
    figures = dict(structural_trips=trips,
                   structural_worst_ratio_to_pidf=float(ratio.max()),
                   structural_median_ratio_to_pidf=float(np.median(ratio)),
                   structural_robust_vs_nominal_worst=float(rvn.max()),
                   rigs=len(rows), design='nominal model, rate-aware gains (not identified)',
                   told_trips=sum(1 for row in rows if row['adaptive+D1 told']['interlock']),
                   told_median_ratio_to_pidf=float(np.median(
                       [row['adaptive+D1 told']['max_error_mm'] / row['pidf']['max_error_mm']
                        for row in rows])),
                   told_worst_ratio_to_pidf=float(max(
                       row['adaptive+D1 told']['max_error_mm'] / row['pidf']['max_error_mm']
                       for row in rows)),
                   wall_s=time.perf_counter() - t0)
    print(f'adaptive+D1 told the truth (not gated): median {figures["told_median_ratio_to_pidf"]:.3g}'
          f'x, worst {figures["told_worst_ratio_to_pidf"]:.3g}x the PIDF, '
          f'{figures["told_trips"]} trips')
    missed = []
    for key, (op, target) in TARGETS.items():
        v = figures[key]
        ok = v == target if op == '==' else v <= target
        print(f'{key} = {v:.3g} (target {op} {target}){"" if ok else "  MISSED"}')
        if not ok:
            missed.append(key)
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps(dict(figures=figures, missed=missed, paper=paper, rows=rows),
                                 indent=1))
    print(f'{len(rows)} rigs x {len(LABELS)} controllers in {figures["wall_s"]:.1f} s; '
          f'{len(missed)} of {len(TARGETS)} targets missed -> {a.json}')
    return 1 if missed else 0


if __name__ == '__main__':
    sys.exit(main())
