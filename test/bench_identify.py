"""The identification benchmark (part of `make bench`, or `make bench-identify`; not a test):
prints measured figures next to their targets and exits 1 on a missed one.

    python test/bench_identify.py [--plants 20] [--seed 11] [--no-rig]   (defaults: the plants of
                                                      config/studies/identification.yaml)

1. Speed: the composed rig (lockstep) records the identification run (10.5 s at 2 kHz) and the
   ``identify`` command reads it, identifies and validates: its wall time, target <= 30 s.
2. Accuracy: seeded plants perturbed from nominal (C_v +-15 %, friction x0.5-2, beta_e +-30 %,
   spool 180-260 Hz), the measured sensors with their noise, the PIDF in the loop on
   scenarios/identification.yaml, identified in-process: the worst error of C_v (<= 2 %), beta_e
   (<= 10 %), the spool frequency (<= 5 %), the friction force over 10-200 mm/s (<= 10 %), and
   the share of plants whose truth lies in the 95 % interval (>= 90 % for each parameter).
   The moving mass, estimated, on those plants and on four off the controllers' model (a
   payload of 1.5x and 3x the known 12 kg, a specimen of 1e5 and 1e6 N/m with 1000 N s/m):
   its worst error (<= 3 %, identify_mass_error_worst); the structure check's warnings on the
   spread's plants, all in the model (0, identify_false_structure_warnings). The last line is
   these figures as JSON.
3. Use: the adaptive_robust cascade on the nominal scenario, its model from the identified
   params file, against the same controller given the plant's true parameters: max error ratio
   per plant, target <= 1.2 (and, for scale, the ratio with the controllers' nominal model).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(REPO))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))

from ehcascade_ros.core import identify as ident          # noqa: E402
from ehcascade_ros.core.runner import Scenario, run_scenario   # noqa: E402
from ehcascade_ros.tools.identify import params_yaml      # noqa: E402
from helpers import CONFIG, controller_files              # noqa: E402

MODEL, FRICTION = ident.HYDRAULICS, ident.FRICTION


def plant_truths(n: int, seed: int) -> list[dict]:
    """The identification spread's plants (core/montecarlo.py, as config/studies/
    identification.yaml draws them) around the nominal scenario's plant, every identified
    parameter given."""
    from ehcascade_ros.core.config import build_groups, layered_params
    from ehcascade_ros.core.montecarlo import spread
    from ehcascade_ros.core.rig import PlantParams
    base = build_groups('plant', layered_params([CONFIG / 'scenarios' / 'nominal.yaml'])['plant'])
    base = base[PlantParams]
    return [dict({k: getattr(base, k) for k in MODEL + FRICTION + ('m_p',)}, **p)
            for p in spread('identification', n, seed, base)]


#: the plants off the controllers' model in the motion equation (plant overrides): the mass
#: must still come out within 3 %
OFF_MODEL = dict(payload_15x=dict(m_p=18.0), payload_3x=dict(m_p=36.0),
                 specimen_1e5=dict(load_stiffness=1.0e5, load_damping=1000.0),
                 specimen_1e6=dict(load_stiffness=1.0e6, load_damping=1000.0))


def write(path: Path, doc: dict) -> Path:
    path.write_text(yaml.safe_dump(doc))
    return path


def scenario(tmp: Path, truth: dict, *files) -> Scenario:
    plant = write(tmp / 'plant.yaml', {'plant': {'ros__parameters': truth}})
    return Scenario.from_files([CONFIG / 'scenarios' / 'nominal.yaml',
                                CONFIG / 'gains' / 'rate_aware.yaml'] + list(files) + [plant])


def rig_speed(tmp: Path) -> float:
    """Wall time [s] of `identify` on a rig recording of the identification run."""
    from ehcascade_ros.tools.graph import find_executable, private_dds_env, workspace_env
    env = private_dds_env(workspace_env(REPO / 'install'), int(os.environ['ROS_DOMAIN_ID']))
    files = [CONFIG / 'scenarios' / 'nominal.yaml', CONFIG / 'gains' / 'rate_aware.yaml'] + \
        controller_files('pidf') + [CONFIG / 'scenarios' / 'identification.yaml']
    rec = tmp / 'ident.mcap'
    args = [find_executable(env, 'rig'), '--record', str(rec), '--ros-args'] + sum(
        (['--params-file', str(f)] for f in files), [])
    p = subprocess.run(args, env=env, capture_output=True, text=True, timeout=600)
    if p.returncode != 0:
        raise SystemExit(f'the rig failed: {p.stdout[-2000:]}{p.stderr[-2000:]}')
    import resource
    from ehcascade_ros.core.batch import compile_batch_core
    print(f'the batch core (the validation\'s runner) compiled or loaded: '
          f'{compile_batch_core():.1f} s (once; cached after)')
    t0, c0 = time.monotonic(), resource.getrusage(resource.RUSAGE_CHILDREN)
    p = subprocess.run([find_executable(env, 'identify'), str(rec), '--out',
                        str(tmp / 'identified.yaml')], env=env, capture_output=True, text=True,
                       timeout=600)
    wall = time.monotonic() - t0
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    print(f'identify: {wall:.1f} s wall, {c1.ru_utime - c0.ru_utime + c1.ru_stime - c0.ru_stime:.1f}'
          f' s CPU (on a loaded machine the CPU time is the steadier figure)')
    if p.returncode != 0:
        raise SystemExit(f'identify failed: {p.stdout[-2000:]}{p.stderr[-2000:]}')
    print(p.stdout)
    return wall


def main() -> int:
    from ehcascade_ros.tools.study import load_study
    study = load_study(CONFIG / 'studies' / 'identification.yaml')   # its plants, by default
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--plants', type=int, default=study.n)
    ap.add_argument('--seed', type=int, default=study.seed)
    ap.add_argument('--no-rig', action='store_true', help='skip the rig recording (speed)')
    opts = ap.parse_args()
    missed = []
    tmp = Path(tempfile.mkdtemp(prefix='bench_identify_'))
    if not opts.no_rig:
        wall = rig_speed(tmp)
        print(f'identify on a 10.5 s, 2 kHz rig recording (read, identify, validate): '
              f'{wall:.1f} s (target <= 30 s)')
        if wall > 30.0:
            missed.append(f'identify took {wall:.1f} s > 30 s')
    known = ident.KnownRig()
    worst = {k: 0.0 for k in ('C_v', 'beta_e', 'valve_frequency', 'friction')}
    inside = {k: [] for k in MODEL + FRICTION}
    ratios, id_times, unidentified = [], [], []
    mass_errors, false_warnings = [], 0
    for i, truth in enumerate(plant_truths(opts.plants, opts.seed)):
        result = run_scenario(scenario(tmp, truth, *controller_files('pidf'),
                                       CONFIG / 'scenarios' / 'identification.yaml'))
        sig = ident.run_signals(result, known)
        t0 = time.monotonic()
        res = ident.identify([sig], known)
        id_times.append(time.monotonic() - t0)
        e = res.estimates
        for k in ('C_v', 'beta_e', 'valve_frequency'):
            worst[k] = max(worst[k], abs(e[k].value / truth[k] - 1.0))
        mass_errors.append(e['m_p'].value / truth['m_p'] - 1.0)
        if res.structure_warnings:
            false_warnings += 1
            print(f'plant {i}: a structure warning on an in-model plant: '
                  f'{[w["text"] for w in res.structure_warnings]}')
        worst['friction'] = max(worst['friction'], ident.friction_error(
            {k: e[k].value for k in FRICTION}, truth, 2e-3))
        for k in inside:
            if e[k].identified:
                inside[k].append(e[k].low <= truth[k] <= e[k].high)
        # the cascade with the identified model, and with the true one
        identified = tmp / f'identified_{i}.yaml'
        identified.write_text(params_yaml(res, ['bench'], False))
        exact = write(tmp / f'true_{i}.yaml', {
            'force_loop': {'ros__parameters': {k: truth[k] for k in MODEL}},
            'position_loop': {'ros__parameters': {k: truth[k] for k in FRICTION}}})
        errs = [run_scenario(scenario(tmp, truth, *controller_files('adaptive_robust'), *model))
                .metrics['max_error_mm'] for model in ((identified,), (exact,), ())]
        ratios.append(errs[0] / errs[1])
        unidentified.append(errs[2] / errs[1])
        print(f'plant {i}: C_v {e["C_v"].value / truth["C_v"] - 1:+.2%}, beta_e '
              f'{e["beta_e"].value / truth["beta_e"] - 1:+.2%}, spool '
              f'{e["valve_frequency"].value / truth["valve_frequency"] - 1:+.2%}, F_c '
              f'{e["F_c"].value / truth["F_c"] - 1:+.2%}; cascade max error {errs[0]:.3f} mm '
              f'identified, {errs[1]:.3f} mm true ({ratios[-1]:.3f}x), {errs[2]:.3f} mm with the '
              f'nominal model; identify '
              f'{id_times[-1]:.1f} s', flush=True)
    for name, plant in OFF_MODEL.items():
        truth = dict(plant_truths(1, opts.seed)[0], **plant)
        result = run_scenario(scenario(tmp, truth, *controller_files('pidf'),
                                       CONFIG / 'scenarios' / 'identification.yaml'))
        res = ident.identify([ident.run_signals(result, known)], known)
        mass_errors.append(res.estimates['m_p'].value / truth['m_p'] - 1.0)
        print(f'{name}: mass {mass_errors[-1]:+.2%}, residual over its noise floor '
              + ', '.join(f'{k} {v:.3g}' for k, v in res.residual_ratios.items())
              + (f'; WARNED: {[w["equation"] for w in res.structure_warnings]}'
                 if res.structure_warnings else ''), flush=True)
    print()
    mass_worst = max(abs(m) for m in mass_errors)
    print(f'm_p: worst error {mass_worst:.2%} over {opts.plants} plants and {len(OFF_MODEL)} off '
          f'the model (target <= 3 %) {"ok" if mass_worst <= 0.03 else "MISSED"}')
    if mass_worst > 0.03:
        missed.append(f'm_p worst error {mass_worst:.2%} > 3 %')
    print(f'structure warnings on the {opts.plants} in-model plants: {false_warnings} (target 0) '
          f'{"ok" if false_warnings == 0 else "MISSED"}')
    if false_warnings:
        missed.append(f'{false_warnings} structure warnings on in-model plants')
    for k, limit in (('C_v', 0.02), ('beta_e', 0.10), ('valve_frequency', 0.05),
                     ('friction', 0.10)):
        ok = worst[k] <= limit
        print(f'{k}: worst error {worst[k]:.2%} over {opts.plants} plants (target <= '
              f'{limit:.0%}) {"ok" if ok else "MISSED"}')
        if not ok:
            missed.append(f'{k} worst error {worst[k]:.2%} > {limit:.0%}')
    for k, hits in inside.items():
        if not hits:
            print(f'{k}: never identified (left at the prior)')
            continue
        share = sum(hits) / len(hits)
        ok = share >= 0.9
        print(f'{k}: truth inside the 95 % interval {sum(hits)} of {len(hits)} ({share:.0%}, '
              f'target >= 90 %) {"ok" if ok else "MISSED"}')
        if not ok:
            missed.append(f'{k} coverage {share:.0%} < 90 %')
    worst_ratio = max(ratios)
    print(f'cascade (adaptive_robust) with the identified model over the true one: max error '
          f'ratio {min(ratios):.3f}-{worst_ratio:.3f} (target <= 1.2) '
          f'{"ok" if worst_ratio <= 1.2 else "MISSED"}')
    print(f'  (the same with the controllers\' nominal model instead: {min(unidentified):.3f}-'
          f'{max(unidentified):.3f}x: what identifying bought)')
    if worst_ratio > 1.2:
        missed.append(f'cascade max error ratio {worst_ratio:.3f} > 1.2')
    print(f'identify in-process on 10.5 s: {np.median(id_times):.1f} s median, '
          f'{max(id_times):.1f} s worst')
    for m in missed:
        print(f'MISSED: {m}')
    print(json.dumps(dict(identify_mass_error_worst=round(mass_worst, 6),
                          identify_false_structure_warnings=false_warnings)))
    return 1 if missed else 0


if __name__ == '__main__':
    sys.exit(main())
