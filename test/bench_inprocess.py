"""Benchmark of the core (not a test): plant cost per control period, in-process real-time factor, and
the fixed-step integrator's error against a tight solve_ivp reference, for 1..8 RK4 steps a period.

    python test/bench_inprocess.py [--repeat 5]

Times are the best of --repeat runs (the machines are shared; the minimum is the least disturbed).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(__file__), '..'))

from ehcascade_ros.core.plant import Plant  # noqa: E402
from ehcascade_ros.core.runner import run_scenario  # noqa: E402
from helpers import scenario  # noqa: E402
from test_plant import _fixed_step, _reference_trajectory  # noqa: E402


def best(fn, repeat):
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('--repeat', type=int, default=5)
    args = ap.parse_args()
    sc = scenario('nominal', 'robust')
    T = 1.0 / sc.common.control_rate
    n = 2000
    res = run_scenario(sc, steps=n)
    currents = [float(c) for c in res.series['current']]
    print(f'machine: {platform.machine()} {platform.processor() or ""} Python '
          f'{platform.python_version()}, {os.cpu_count()} CPUs')
    print('\nplant cost per control period (2 kHz) and integrator error vs solve_ivp (DOP853, '
          'rtol 1e-11) over 1 s of the nominal scenario')
    print(f'{"RK4 steps":>10} {"cost [us/period]":>17} {"max |x err| [m]":>16} '
          f'{"max |p err| [Pa]":>17} {"max |v err| [m/s]":>18}')
    ref = _reference_trajectory(sc.plant, currents, T)
    rows = {}
    for steps in (1, 2, 4, 8):
        p = dataclasses.replace(sc.plant, integration_steps=steps)

        def plant_only():
            pl = Plant(p, T)
            for c in currents:
                pl.advance(c)
        cost = best(plant_only, args.repeat) / n * 1e6
        fix = _fixed_step(p, currents, T)
        err = np.abs(fix - ref).max(axis=0)
        rows[steps] = dict(cost_us=cost, x_err_m=float(err[0]), p_err_pa=float(max(err[2], err[3])),
                           v_err=float(err[1]))
        mark = '  <- default' if steps == sc.plant.integration_steps else ''
        print(f'{steps:>10} {cost:>17.2f} {err[0]:>16.3g} {max(err[2], err[3]):>17.3g} '
              f'{err[1]:>18.3g}{mark}')
    figures = {}
    print('\nin-process runner, whole loop (sensors, reference, both loops, plant, recording)')
    for name, ctl in (('nominal', 'robust'), ('nominal', 'pidf'), ('cv_friction', 'robust')):
        s = scenario(name, ctl)
        wall = best(lambda: run_scenario(s), max(1, args.repeat // 2))
        rtf = s.run.duration / wall
        figures[f'inprocess_rtf_2khz_{name}_{ctl}'] = rtf
        print(f'  {name:12s} {ctl:7s}: {s.run.duration:.2f} s simulated in {wall:.3f} s wall, '
              f'real-time factor {rtf:.1f} (target >= 10)')
    figures['plant_cost_us_per_period'] = rows[sc.plant.integration_steps]['cost_us']
    figures['integrator_x_err_m'] = rows[sc.plant.integration_steps]['x_err_m']
    figures['integrator_p_err_pa'] = rows[sc.plant.integration_steps]['p_err_pa']
    print(json.dumps(figures))
    return 0


if __name__ == '__main__':
    sys.exit(main())
