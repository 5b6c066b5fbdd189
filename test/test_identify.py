"""Identification from what the rig measures (core/identify.py): the sensor chain undone, the
noise floor, the estimates of a perturbed plant against its truth with their intervals, the
refusal of a recording without excitation; and the ``identify`` command on a recording of the
composed rig, whose params file layers onto a scenario."""

import math
import subprocess

import numpy as np
import pytest
import yaml

from ehcascade_ros.core import identify as ident
from ehcascade_ros.core.plant import PlantState
from ehcascade_ros.core.rig import SensorParams
from ehcascade_ros.core.runner import Scenario, run_scenario
from ehcascade_ros.core.sensors import Sensors

from helpers import CONFIG, controller_files

#: a plant away from the controllers' model in every identified parameter
TRUTH = dict(C_v=3.4133e-6 * 1.12, beta_e=1.25e9, C_L=2.0e-13, valve_frequency=200.0,
             valve_damping=1.1, F_c=300.0, F_s=400.0, v_s=5.0e-3, sigma_v=1500.0)


def _perturbed(tmp_path, *scenario, name='plant', controller='pidf', **plant):
    f = tmp_path / f'{name}.yaml'
    f.write_text(yaml.safe_dump({'plant': {'ros__parameters': dict(TRUTH, **plant)}}))
    files = [CONFIG / 'scenarios' / 'nominal.yaml', CONFIG / 'gains' / 'rate_aware.yaml'] + \
        controller_files(controller) + [CONFIG / 'scenarios' / s for s in scenario] + [f]
    return Scenario.from_files(files)


def _signals(result, known=ident.KnownRig()):
    return ident.run_signals(result, known)


def test_the_sensor_chain_is_undone_to_the_state_at_the_readings_instant():
    """The rig's sensor chain (first-order filters at 1 kHz, a delay of 2 periods, no noise, no
    quantization) on a known trajectory: condition() returns the state of each sample, to
    rounding (1e-12 of the signal: the inverse filter divides by 1 - a = 0.96)."""
    T = 1 / 2000.0
    sp = SensorParams(lvdt_noise=0.0, lvdt_resolution=0.0, pressure_noise=0.0,
                      pressure_resolution=0.0, measurement_delay=2)
    sensors = Sensors(sp, T, 101325.0)
    t = np.arange(400) * T
    x = 0.01 * np.sin(2 * math.pi * 7 * t)
    pb, pt = 10e6 + 2e6 * np.sin(2 * math.pi * 31 * t), 11e6 - 1e6 * np.cos(2 * math.pi * 13 * t)
    reads = [sensors.read(PlantState(a, 0.0, b, c, 0.0, 0.0)) for a, b, c in zip(x, pb, pt)]
    known = ident.KnownRig(measurement_delay=2)
    s = ident.condition([m.position for m in reads], [m.p_b_abs for m in reads],
                        [m.p_t_abs for m in reads], np.zeros(400), known)
    n = len(s.x)
    assert n == 398
    # the first reading starts the filters (and the FIFO's fill is the first reading again)
    k = slice(4, n)
    assert np.allclose(s.x[k], x[k], rtol=0, atol=1e-12 * 0.01)
    assert np.allclose(s.p_b[k], pb[k], rtol=0, atol=1e-12 * 12e6)
    assert np.allclose(s.p_t[k], pt[k], rtol=0, atol=1e-12 * 12e6)


def test_the_noise_floor_is_the_white_noise_of_the_transducer():
    """A slow signal plus white noise of sigma = 35 kPa: the estimate from the top of the band is
    within 5 % (the median of ~1000 Welch bins has a relative spread of about 1/sqrt(1000 / 8):
    3 % at one standard deviation, a 5 % bound then ~1.7 sigma; the seed is fixed)."""
    rng = np.random.default_rng(5)
    t = np.arange(40000) / 2000.0
    y = 5e6 * np.sin(2 * math.pi * 3 * t) + rng.normal(0.0, 35e3, t.size)
    assert ident.white_noise_sigma(y, 1 / 2000.0) == pytest.approx(35e3, rel=0.05)


@pytest.fixture(scope='module')
def identified(tmp_path_factory):
    """The identification run (config/scenarios/identification.yaml, the PIDF in the loop) and
    the slow sine on the perturbed plant, measured sensors; identified from both."""
    tmp = tmp_path_factory.mktemp('identify')
    runs = [run_scenario(_perturbed(tmp, 'identification.yaml')),
            run_scenario(_perturbed(tmp, 'identification.yaml', 'identification_friction.yaml',
                                    name='slow', sensor_seed=7))]
    known = ident.KnownRig()
    return ident.identify([_signals(r) for r in runs], known), runs


def test_a_perturbed_plant_is_identified_within_the_targets(identified, figures):
    """C_v within 2 %, beta_e within 10 %, the spool's frequency within 5 % (the targets), the
    friction force within 10 % over the speeds the runs cover, and every identified truth
    inside its 95 % interval (one plant: a single miss can happen 1 time in 20 per parameter;
    the seeds are fixed, and the study in make bench counts the coverage over 20 plants)."""
    result, _ = identified
    e = result.estimates
    assert e['C_v'].value == pytest.approx(TRUTH['C_v'], rel=0.02)
    assert e['beta_e'].value == pytest.approx(TRUTH['beta_e'], rel=0.10)
    assert e['valve_frequency'].value == pytest.approx(TRUTH['valve_frequency'], rel=0.05)
    v = np.linspace(0.005, 0.2, 60)
    truth = ident.friction_model(v, TRUTH['F_c'], TRUTH['F_s'], TRUTH['v_s'], TRUTH['sigma_v'],
                                 2e-3)
    est = ident.friction_model(v, e['F_c'].value, e['F_s'].value, e['v_s'].value,
                               e['sigma_v'].value, 2e-3)
    worst = float(np.max(np.abs(est / truth - 1)))
    assert worst <= 0.10, worst
    outside = [n for n, x in e.items() if x.identified and n in TRUTH
               and not x.low <= TRUTH[n] <= x.high]
    assert not outside, {n: (e[n].low, TRUTH[n], e[n].high) for n in outside}
    # the plant is in the model: its two recordings together leave each equation at its noise
    # floor (the structure check quiet), and the mass, estimated, within 3 %
    assert not result.structure_warnings, (result.residual_ratios, result.structure_warnings)
    assert e['m_p'].value == pytest.approx(12.0, rel=0.03)
    figures('identified: ' + ', '.join(f'{n} {x.value / TRUTH[n] - 1:+.2%}'
                                         for n, x in e.items() if n in TRUTH)
            + f'; friction curve within {worst:.1%}',
            **{f'{n}_relative_error': x.value / TRUTH[n] - 1 for n, x in e.items()
               if n in TRUTH}, friction_worst_relative_error=worst)


def test_without_the_slow_sine_the_stribeck_hump_is_left_at_the_prior(identified, tmp_path):
    """The multisine alone reaches the Stribeck speeds only in passing: F_s and v_s are not
    identified, said why, F_s scaled with the identified F_c by the controllers' F_s/F_c, v_s
    kept; F_c and sigma_v are still identified within 10 %."""
    _, runs = identified
    result = ident.identify([_signals(runs[0])], ident.KnownRig())
    e = result.estimates
    assert not e['F_s'].identified and 'Stribeck' in e['F_s'].reason
    assert not e['v_s'].identified and e['v_s'].value == 5.0e-3
    assert e['F_s'].value == pytest.approx(e['F_c'].value * 200.0 / 150.0, rel=1e-12)
    assert e['F_c'].identified and e['F_c'].value == pytest.approx(TRUTH['F_c'], rel=0.1)
    assert e['sigma_v'].value == pytest.approx(TRUTH['sigma_v'], rel=0.1)


def test_a_run_without_excitation_is_refused_with_a_reason(tmp_path):
    """A constant reference: the piston holds still, nothing separates the parameters; refused,
    naming the span and what to record instead."""
    sc = _perturbed(tmp_path, 'identification.yaml')
    f = tmp_path / 'constant.yaml'
    f.write_text('reference:\n  ros__parameters:\n    kind: constant\nplant:\n'
                 '  ros__parameters:\n    duration: 2.0\n')
    sc = Scenario.from_files(sc.files + [f])
    with pytest.raises(ident.NotExcited, match='no excitation.*identification.yaml'):
        ident.identify([_signals(run_scenario(sc))], ident.KnownRig())


def test_identify_on_a_recording_writes_a_params_file_that_layers(tmp_path, ws_env, figures):
    """The composed rig (lockstep) records the identification run on the perturbed plant; the
    ``identify`` executable reads the MCAP (the plant's own parameters never used), writes the
    params file, validates by re-running the scenario on the identified model; the file layers
    onto the scenario and sets the controllers' model; a recording of a constant reference is
    refused with exit 2 and a reason."""
    from ehcascade_ros.tools.graph import find_executable
    sc = _perturbed(tmp_path, 'identification.yaml')
    short = tmp_path / 'short.yaml'
    short.write_text('plant:\n  ros__parameters:\n    duration: 4.0\n')
    out = tmp_path / 'run.mcap'
    args = [find_executable(ws_env, 'rig'), '--record', str(out), '--ros-args'] + sum(
        (['--params-file', str(f)] for f in sc.files + [short]), [])
    p = subprocess.run(args, env=ws_env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    ident_yaml, report = tmp_path / 'identified.yaml', tmp_path / 'identified.json'
    p = subprocess.run([find_executable(ws_env, 'identify'), str(out), '--out', str(ident_yaml),
                        '--json', str(report), '--figure', str(tmp_path / 'fit.png')],
                       env=ws_env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    layered = Scenario.from_files(sc.files + [ident_yaml])
    assert layered.force.C_v == pytest.approx(TRUTH['C_v'], rel=0.02)
    assert layered.force.beta_e == pytest.approx(TRUTH['beta_e'], rel=0.10)
    assert layered.position.F_c == pytest.approx(TRUTH['F_c'], rel=0.10)
    import json
    back = json.loads(report.read_text())
    fit = back['validation_nrmse_percent']
    # an in-model plant: the structure check is quiet (each equation's residual at its noise
    # floor, the validation within its level)
    assert back['structure_warnings'] == [], back['structure_warnings']
    assert layered.position.m_p == pytest.approx(12.0, rel=0.03)
    # the re-run differs from the recording by the estimates' error, the controllers' response
    # to it and the noise (drawn apart); below 100 Hz the noise is mostly out: a model within
    # the targets reproduces position and pressures there to a few % (measured 0.06 % and 1-2 %)
    assert fit['x [m] below 100 Hz'] < 2.0 and fit['p_b [Pa] below 100 Hz'] < 5.0, fit
    assert fit['p_t [Pa] below 100 Hz'] < 5.0, fit
    assert (tmp_path / 'fit.png').stat().st_size > 10_000
    figures(f'identify on a 4 s rig recording: validation NRMSE {fit}', **{
        f'validation_nrmse_percent {k}': v for k, v in fit.items()})
    const = tmp_path / 'constant.yaml'
    const.write_text('reference:\n  ros__parameters:\n    kind: constant\nplant:\n'
                     '  ros__parameters:\n    duration: 1.0\n')
    out2 = tmp_path / 'constant.mcap'
    args = [find_executable(ws_env, 'rig'), '--record', str(out2), '--ros-args'] + sum(
        (['--params-file', str(f)] for f in sc.files + [const]), [])
    assert subprocess.run(args, env=ws_env, capture_output=True, timeout=300).returncode == 0
    p = subprocess.run([find_executable(ws_env, 'identify'), str(out2), '--out',
                        str(tmp_path / 'no.yaml')], env=ws_env, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 2 and 'no excitation' in p.stderr, p.stdout + p.stderr
    assert not (tmp_path / 'no.yaml').exists()


def test_design_gain_takes_its_bounds_from_the_identified_intervals(identified, tmp_path,
                                                                   capsys):
    """``design_gain --bounds-from`` (identify's --json): the ± % of eq (18) on beta_e, C_v, C_L
    are the identified 95 % intervals' wider sides, recomputed here from the file; p_S, not
    identified without a supply transducer, keeps its default; an option given wins."""
    import json
    from ehcascade_ros.tools import design_gain
    from ehcascade_ros.tools.identify import params_yaml, report_dict
    result, _ = identified
    report = tmp_path / 'identified.json'
    report.write_text(json.dumps(report_dict(result)))
    model = tmp_path / 'identified.yaml'
    model.write_text(params_yaml(result, ['test'], False))
    files = [str(CONFIG / 'scenarios' / 'nominal.yaml'), str(CONFIG / 'gains' / 'rate_aware.yaml')]
    files += [str(f) for f in controller_files('robust')] + [str(model)]
    est = json.loads(report.read_text())['estimates']

    def pct(name):
        e = est[name]
        return 100.0 * max(e['high'] - e['value'], e['value'] - e['low']) / abs(e['value'])
    args = sum((['--params-file', f] for f in files), []) + ['--bounds-from', str(report)]
    assert design_gain.main(args) == 0
    line = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith('uncertainty')][0]
    assert (f'beta_e ±{pct("beta_e"):.3g} %' in line and f'C_v ±{pct("C_v"):.3g} %' in line
            and f'C_L ±{pct("C_L"):.3g} %' in line and 'p_S ±20 %' in line), line
    assert design_gain.main(args + ['--cv', '10']) == 0
    line = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith('uncertainty')][0]
    assert 'C_v ±10 %' in line, line


def test_a_spool_the_recording_does_not_determine_is_refused_with_what_depends_on_it(tmp_path):
    """A recording too noisy to find the spool in (a plant of the identification spread, seed 11
    plant 3, with three times the transducers' noise, 105 kPa): the spool's search runs to the
    edge of where it may look (SPOOL_SEARCH) instead of failing inside expm, and the spool and
    everything fitted with it (C_v, C_L, beta_e) are left unidentified, saying why."""
    from ehcascade_ros.core.batch import run_scenario_fast
    from ehcascade_ros.core.config import build_groups, layered_params
    from ehcascade_ros.core.montecarlo import spread
    from ehcascade_ros.core.rig import PlantParams
    base = build_groups('plant', layered_params([CONFIG / 'scenarios' / 'nominal.yaml'])
                        ['plant'])[PlantParams]
    plant = dict(spread('identification', 4, 11, base)[3], pressure_noise=105e3)
    f = tmp_path / 'noisy.yaml'
    f.write_text(yaml.safe_dump({'plant': {'ros__parameters': plant}}))
    sc = Scenario.from_files([CONFIG / 'scenarios' / 'nominal.yaml',
                              CONFIG / 'gains' / 'rate_aware.yaml'] + controller_files('pidf')
                             + [CONFIG / 'scenarios' / 'identification.yaml', f])
    known = ident.KnownRig()
    est, *_ = ident.identify_hydraulics([_signals(run_scenario_fast(sc), known)], known)
    for name in ('C_v', 'C_L', 'beta_e', 'valve_frequency', 'valve_damping'):
        assert not est[name].identified and 'search ended at its bound' in est[name].reason, \
            (name, est[name])
    q = (math.log(est['valve_frequency'].value), math.log(est['valve_damping'].value))
    assert any(math.isclose(x, b, abs_tol=1e-3) for x, side in zip(q, ident.SPOOL_SEARCH)
               for b in side), q
