"""The batch core (core/batch.py) against the scalar runner: the same numbers on every demo
scenario and controller, and on the features the demo does not use.

The criterion: the largest position difference at most 1e-12 m (the other series
and the metrics within 1e-9 of their scale, the counters and the interlock reason equal). On this
machine the compiled loop is bit-identical (the kernels are the same source; numba compiles them
without fast-math, so every operation is the IEEE one CPython does); the tests print whether it
was, and would still pass if a compiler fused a multiply-add somewhere (1e-12 m is ~1e5 ulps of a
10 mm position)."""

import dataclasses
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from ehcascade_ros.core import batch
from ehcascade_ros.core.config import config_dir
from ehcascade_ros.core.runner import SERIES, Scenario, run_scenario
from ehcascade_ros.core.timebase import sample_stamp_ns, stamp_seconds
from ehcascade_ros.tools.demo import demo_runs

from helpers import delay_file, scenario

POSITION_TOL = 1e-12      # m, the criterion above


def assert_same(a, b):
    """Two RunResults agree (module docstring); returns whether bit for bit."""
    assert len(a.series['t']) == len(b.series['t'])
    for name in SERIES:
        x, y = a.series[name], b.series[name]
        assert np.array_equal(np.isnan(x), np.isnan(y)), name
        ok = ~np.isnan(x)
        if not ok.any():
            continue
        tol = POSITION_TOL if name in ('x', 'x_meas', 'x_d') else 1e-9 * (
            1.0 + float(np.max(np.abs(x[ok]))))
        assert float(np.max(np.abs(x[ok] - y[ok]))) <= tol, name
    assert a.counters == b.counters
    for k, va in a.metrics.items():
        vb = b.metrics[k]
        if isinstance(va, float):
            assert vb == pytest.approx(va, rel=1e-9, abs=1e-15), k
        else:
            assert va == vb, k
    return all(np.array_equal(a.series[n], b.series[n], equal_nan=True) for n in SERIES)


@pytest.mark.parametrize('run', demo_runs(config_dir()), ids=lambda r: f"{r['name']}/{r['controller']}")
def test_the_compiled_batch_core_equals_the_scalar_runner_on_every_demo_run(run, figures):
    sc = Scenario.from_files(run['files'], run['name'], run['controller'])
    same = assert_same(run_scenario(sc), batch.run_scenario_fast(sc))
    figures(f"{run['name']}/{run['controller']}: {'bit-identical' if same else 'within tolerance'}",
            bit_identical=bool(same))


def _variants(tmp_path):
    """Scenarios with the features no demo run has (each a (label, Scenario))."""
    r = dataclasses.replace
    out = []
    sc = scenario('cv_friction', 'robust')
    chain = dict(lvdt_noise=2e-6, pressure_noise=2e4, lvdt_resolution=1e-6,
                 pressure_resolution=1e3, lvdt_filter_frequency=800.0, measurement_delay=2)
    out.append(('lvdt velocity, another sensor chain, measurement delay 2', r(
        sc, sensors=r(sc.sensors, sensor_seed=7, **chain),
        position_sensors=r(sc.position_sensors, **chain), force_sensors=r(sc.force_sensors, **chain),
        position_velocity=r(sc.position_velocity, velocity_source='lvdt'))))
    out.append(('observer without a disturbance state, a chain the controller misjudges', r(
        sc, observer=r(sc.observer, observer_disturbance_rate=0.0),
        sensors=r(sc.sensors, sensor_seed=3, **chain))))
    sc = scenario('supply_valve', 'adaptive_robust', extra=[delay_file(
        tmp_path, 1, extra='/**:\n  ros__parameters:\n    control_rate: 500.0\n')])
    out.append(('500 Hz, adaptive_robust designed for it (its valve gain estimate off, 4 '
                'prediction steps)', sc))
    sc = scenario('supply_valve', 'robust')
    out.append(('measured supply pressure', r(
        sc, sensors=r(sc.sensors, supply_transducer=True, pressure_noise=1e4),
        force=r(sc.force, supply_pressure='measured'))))
    for ctl in ('robust', 'adaptive_robust', 'pidf'):
        sc = scenario('nominal', ctl, extra=[delay_file(tmp_path, 2)])
        out.append((f'command delay 2, predicting, {ctl}', sc))
    sc = scenario('nominal', 'nominal', extra=[delay_file(tmp_path, 1, predict=False)])
    out.append(('command delay 1, not predicting', sc))
    sc = scenario('nominal', 'robust')
    for kind in ('step', 'multisine', 'sweep', 'constant'):
        out.append((f'reference {kind}', r(sc, reference=r(sc.reference, kind=kind,
                                                            sweep_law='exponential'))))
    csv = tmp_path / 'profile.csv'
    ts = np.linspace(0.0, 1.0, 41)
    csv.write_text('time,position\n' + ''.join(f'{t},{0.005 * math.sin(6.0 * t)}\n' for t in ts))
    out.append(('reference csv', r(sc, reference=r(sc.reference, kind='csv',
                                                    csv_file=str(csv)))))
    out.append(('ideal valve, 2 integration steps, chamber-pressure model', r(
        sc, plant=r(sc.plant, valve_dynamics='ideal', integration_steps=2),
        force=r(sc.force, force_model='chamber_pressures'))))
    out.append(('an interlock trip (following error), run on 0.5 s after it', r(
        sc, interlock=r(sc.interlock, position_error_limit=5e-5))))
    rig = dict(stribeck_exponent=0.7, spool_overlap=0.02, flow_gain_asymmetry=0.1,
               amplifier_frequency=500.0, air_fraction=0.01, external_leakage=1e-12)
    out.append(('a plant outside the controllers\' model (every structural deviation)', r(
        sc, plant=r(sc.plant, **rig))))
    ex = scenario('experiment', 'adaptive_robust')
    out.append(('the amplifier lag ahead of an ideal spool, with the supply lines', r(
        ex, plant=r(ex.plant, valve_dynamics='ideal', amplifier_frequency=300.0))))
    out.append(('a load, and end stops hit', r(
        sc, plant=r(sc.plant, load_force=800.0, load_stiffness=2e4, load_damping=50.0),
        reference=r(sc.reference, amplitude=0.06),
        interlock=r(sc.interlock, interlocks=False))))
    return out


def test_the_batch_core_equals_the_scalar_runner_beyond_the_demo(tmp_path, figures):
    """Compiled, and the same loop run as plain Python (so a difference is the loop's, not the
    compiler's)."""
    tripped = stops = 0
    for label, sc in _variants(tmp_path):
        ref = run_scenario(sc)
        tripped += ref.counters['interlock_trips']
        stops += ref.counters['end_stop_hits']
        assert_same(ref, batch.run_scenario_fast(sc, compiled=False))
        same = assert_same(ref, batch.run_scenario_fast(sc))
        figures(f'{label}: {"bit-identical" if same else "within tolerance"}; '
                f'{ref.metrics["max_error_mm"]:.4f} mm, interlock {ref.metrics["interlock"]}',
                variant=label, bit_identical=bool(same),
                max_error_mm=ref.metrics['max_error_mm'], interlock=ref.metrics['interlock'])
    assert tripped >= 1        # the trip case did trip (and the batch core ended it the same)
    assert stops >= 1          # the end-stop case hit them
    low = next(sc for label, sc in _variants(tmp_path) if label.startswith('500 Hz'))
    assert low.force.valve_gain_adaptation_rate == 0.0


def test_the_batch_core_refuses_what_the_scalar_runner_refuses():
    sc = scenario('nominal', 'robust', ideal=True)
    bad = dataclasses.replace(sc, sensors=dataclasses.replace(sc.sensors, ideal_velocity=False))
    with pytest.raises(ValueError, match='velocity_source is ideal'):
        run_scenario(bad)
    with pytest.raises(ValueError, match='velocity_source is ideal'):
        batch.run_scenario_fast(bad)


def test_sample_times_are_the_timebase_stamps():
    """The batch core's vectorized sample times equal stamp_seconds(sample_stamp_ns(k)) for
    rates with and without exact periods, with a command-delay horizon added."""
    for rate in (2000.0, 1000.0, 2222.0, 333.3):
        for d in (0, 3):
            h = sample_stamp_ns(d, rate)
            t = batch.sample_times(5000, rate, h)
            assert [stamp_seconds(sample_stamp_ns(k, rate) + h) for k in range(5000)] == list(t)


def test_the_compiled_cache_key_changes_with_any_core_source(tmp_path):
    """A changed kernel must never be served from a stale cache: the key hashes every core
    source file (numba's own cache key looks only at the compiled function's file)."""
    core = tmp_path / 'core'
    shutil.copytree(Path(batch.__file__).parent, core)
    before = batch.source_hash(core)
    text = (core / 'force_loop.py').read_text()
    (core / 'force_loop.py').write_text(text.replace('K·sat(S/Phi)', 'K*sat(S/Phi)', 1))
    assert batch.source_hash(core) != before
    assert batch.source_hash() == batch.source_hash(
        Path(batch.__file__).parent)
