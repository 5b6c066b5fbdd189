"""The controllers on the rig as built: measured sensors (no velocity sensor), the gains designed
for each rate and latency, the grid of rates x command delays x scenarios x controllers of the
latency studies run through the sweep (the batch core); the observer against the ideal velocity
and the LVDT differentiator; the Monte Carlo's worst rig. No ROS."""

import dataclasses
import math

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from ehcascade_ros.tools import sweep
from ehcascade_ros.core.batch import run_scenario_fast
from ehcascade_ros.core.rig import SensorChainParams
from ehcascade_ros.tools.study import load_study

from helpers import CONFIG, scenario

SCENARIOS = ('nominal', 'cv_friction', 'supply_valve', 'experiment', 'experiment_close_coupled')
CONTROLLERS = ('robust', 'nominal', 'pidf', 'adaptive_robust')
CASCADES = ('robust', 'nominal', 'adaptive_robust')
RATES = (500.0, 1000.0, 2000.0, 4000.0)       # Hz, the latency studies' axis
DELAYS = (0, 1, 2)                            # periods of command delay


def run(study, out):
    sweep.run_study(sweep.make_plan(study), out, progress=False, log=lambda msg: None)
    return pq.read_table(out).to_pylist()


@pytest.fixture(scope='module')
def grid(tmp_path_factory):
    """{(scenario, controller, rate, d): metrics row} of the five latency studies."""
    rows = {}
    tmp = tmp_path_factory.mktemp('latency')
    for s in SCENARIOS:
        for r in run(load_study(CONFIG / 'studies' / f'latency_{s}.yaml'), tmp / f'{s}.parquet'):
            assert r['failure'] is None, r
            rows[(s, r['controller'], r['/**.control_rate'], r['/**.command_delay'])] = r
    assert len(rows) == len(SCENARIOS) * len(CONTROLLERS) * len(RATES) * len(DELAYS)
    return rows


def err(grid, s, c, rate, d):
    return grid[(s, c, rate, d)]['max_error_mm']


def test_no_interlock_trip_anywhere_on_the_grid(grid):
    tripped = {k: r['interlock'] for k, r in grid.items() if r['interlock']}
    assert not tripped


@pytest.mark.parametrize('rate', (2000.0, 4000.0))
def test_the_adaptive_cascade_halves_the_baselines_error_at_2_and_4_khz(grid, rate):
    """adaptive_robust's max error at most half the PIDF's (and, in the experiment scenarios,
    half the robust cascade's too), with no command delay and with one period of it."""
    for s in SCENARIOS:
        for d in (0, 1):
            a = err(grid, s, 'adaptive_robust', rate, d)
            assert a <= 0.5 * err(grid, s, 'pidf', rate, d), (s, d)
            if s.startswith('experiment'):
                assert a <= 0.5 * err(grid, s, 'robust', rate, d), (s, d)


def test_the_adaptive_cascade_is_no_worse_than_the_pidf_at_1_khz(grid):
    for s in SCENARIOS:
        for d in (0, 1):
            assert err(grid, s, 'adaptive_robust', 1000.0, d) <= err(grid, s, 'pidf', 1000.0, d), \
                (s, d)


#: cells where the error is not monotonic in the delay or the rate, each explained by a
#: measurement (manual, "Gains for the rate and the delay"): (scenario, controllers, a predicate
#: on the pair's cells (rate [Hz], d), the reason)
EXCEPTIONS = (
    (('cv_friction', 'supply_valve'), CASCADES,
     lambda cells: any(rate == 500.0 for rate, _ in cells),
     'at 500 Hz the period (2 ms) is longer than the spool\'s time constant and the force loop is '
     'no longer fast against the mechanics; the error varies erratically with the latency'),
    (('supply_valve',), ('robust', 'nominal'), lambda cells: True,
     'the paper\'s laws do not adapt the 20 % supply mismatch: the start-up transient, whose '
     'decay depends on the latency\'s phase, sets the max error'),
    (('cv_friction',), ('pidf',), lambda cells: (4000.0, 0) in cells,
     'the PIDF rule takes a larger delta-P gain at 4 kHz with one period of latency, which costs '
     'stiffness against the doubled friction'),
    (('supply_valve',), ('adaptive_robust',), lambda cells: (1000.0, 1) in cells,
     'the slower valve\'s force-error ripple partly cancels at 1 kHz with two periods of latency '
     '(0.05 mm steady against 0.10 mm in the cells around it)'),
)


def exempt(s, c, cells) -> bool:
    return any(s in ss and c in cs and pred(cells) for ss, cs, pred, _ in EXCEPTIONS)


def test_error_grows_with_the_delay_and_shrinks_with_the_rate(grid):
    """Within 10 % plus the LVDT's own noise: the error is measured by the LVDT, whose peak noise
    over a run of n samples is about sigma·sqrt(2 ln n) plus a quantization step, and two runs'
    peaks can differ by twice that."""
    chain = SensorChainParams()
    checked = 0
    for (s, c, rate, d), row in grid.items():
        floor = 2.0e3 * (chain.lvdt_noise * math.sqrt(2.0 * math.log(row['samples']))
                         + chain.lvdt_resolution)                      # mm
        e = row['max_error_mm']
        if d + 1 in DELAYS and not exempt(s, c, {(rate, d), (rate, d + 1)}):
            assert err(grid, s, c, rate, d + 1) >= 0.9 * e - floor, (s, c, rate, d)
            checked += 1
        if 2 * rate in RATES and not exempt(s, c, {(rate, d), (2 * rate, d)}):
            assert err(grid, s, c, 2 * rate, d) <= 1.1 * e + floor, (s, c, rate, d)
            checked += 1
    # the exceptions leave most pairs checked (5 scenarios x 4 controllers x 17 pairs in all)
    assert checked >= 0.75 * len(SCENARIOS) * len(CONTROLLERS) * 17


def sensors_file(tmp_path, source):
    f = tmp_path / f'velocity_{source}.yaml'
    text = f'position_loop:\n  ros__parameters:\n    velocity_source: {source}\n'
    if source == 'ideal':
        text += 'plant:\n  ros__parameters:\n    ideal_velocity: true\n'
    f.write_text(text)
    return f


@pytest.mark.parametrize('name', SCENARIOS)
def test_the_observer_costs_little_against_an_ideal_velocity_and_beats_the_differentiator(
        tmp_path, name):
    """At 2 kHz with no command delay, each cascade on the observer's velocity: max error at
    most 1.2 x the same run on the plant's true velocity (measured with the same delay as the
    other sensors), and a velocity error at most half the 400 Hz LVDT differentiator's (measured
    0.08-0.45 x, the most in supply_valve: the manual's table, control.md)."""
    for c in CASCADES:
        m = {src: run_scenario_fast(scenario(name, c, extra=[sensors_file(tmp_path, src)])).metrics
             for src in ('observer', 'ideal', 'lvdt')}
        assert m['observer']['max_error_mm'] <= 1.2 * m['ideal']['max_error_mm'], c
        assert m['observer']['velocity_estimate_rms_error_m_s'] \
            <= 0.5 * m['lvdt']['velocity_estimate_rms_error_m_s'], c
        assert m['ideal']['velocity_estimate_rms_error_m_s'] == 0.0     # the same instant


def test_the_monte_carlos_worst_rig_is_no_worse_with_the_adaptive_cascade(tmp_path):
    """The demo's Monte Carlo (200 rigs, plant and sensor spread): adaptive_robust's worst max
    error at most the PIDF's worst, and no rig trips."""
    study = load_study(CONFIG / 'studies' / 'demo_montecarlo.yaml')
    assert study.n == 200 and study.spread == 'plant_and_sensors'
    rows = run(dataclasses.replace(study, controllers=('adaptive_robust', 'pidf')),
               tmp_path / 'mc.parquet')
    worst = {c: max(r['max_error_mm'] for r in rows if r['controller'] == c)
             for c in ('adaptive_robust', 'pidf')}
    assert not [r for r in rows if r['interlock'] or r['failure']]
    assert worst['adaptive_robust'] <= worst['pidf'], worst


def test_the_pidf_is_in_every_scenario_of_the_demo_with_designed_gains():
    """Each scenario the demo runs on the measured sensors has a PIDF run whose gains are
    designed for its rate and latency (the *_ideal and *_paper_gains runs are the paper's own
    comparisons)."""
    runs = yaml.safe_load((CONFIG / 'demo.yaml').read_text())['runs']
    measured = [r for r in runs if not r['name'].endswith(('_ideal', '_paper_gains'))]
    assert {tuple(r['scenario'])[-1] for r in measured} == set(SCENARIOS)
    for r in measured:
        assert 'pidf' in r['controllers'] and r['gains'] == 'rate_aware', r['name']
    rate_aware = yaml.safe_load((CONFIG / 'gains' / 'rate_aware.yaml').read_text())
    assert rate_aware['position_loop']['ros__parameters']['gain_design'] == 'rate_aware'
    assert np.all([r['gains'] != 'rate_aware' for r in runs if r['name'].endswith('_ideal')])
