"""Identification on rigs outside the model it was written for: the moving mass and a
specimen's stiffness estimated from the motion equation (core/identify_motion.py), the
structure check that says when an equation does not explain the recording, and the guards
(core/identify_checks.py) that keep a failed stage or a value the nodes refuse out of the
params file."""

import math

import numpy as np
import pytest
import yaml

from ehcascade_ros.core import identify as ident
from ehcascade_ros.core import identify_checks as checks
from ehcascade_ros.core.batch import run_scenario_fast
from ehcascade_ros.core.identify_motion import identify_motion
from ehcascade_ros.core.runner import Scenario

from helpers import CONFIG, controller_files

KNOWN = ident.KnownRig()


def _run(tmp_path, name, **plant):
    """The identification run (the PIDF in the loop) on the nominal plant with ``plant``
    overrides, measured sensors; its conditioned signals and the plant."""
    f = tmp_path / f'{name}.yaml'
    f.write_text(yaml.safe_dump({'plant': {'ros__parameters': plant}}))
    sc = Scenario.from_files([CONFIG / 'scenarios' / 'nominal.yaml',
                              CONFIG / 'gains' / 'rate_aware.yaml'] + controller_files('pidf')
                             + [CONFIG / 'scenarios' / 'identification.yaml', f])
    r = run_scenario_fast(sc)
    return ident.run_signals(r, KNOWN), r.scenario.plant


def _spread(n):
    from ehcascade_ros.core.config import build_groups, layered_params
    from ehcascade_ros.core.montecarlo import spread
    from ehcascade_ros.core.rig import PlantParams
    base = build_groups('plant', layered_params([CONFIG / 'scenarios' / 'nominal.yaml'])
                        ['plant'])[PlantParams]
    return spread('identification', n, 11, base)


#: the rigs off the controllers' model in the motion equation (the known mass is 12 kg)
OFF_MODEL = dict(payload_15x=dict(m_p=18.0), payload_3x=dict(m_p=36.0),
                 specimen_1e5=dict(load_stiffness=1.0e5, load_damping=1000.0),
                 specimen_1e6=dict(load_stiffness=1.0e6, load_damping=1000.0))


@pytest.mark.parametrize('name', sorted(OFF_MODEL))
def test_the_moving_mass_and_the_specimen_are_estimated(tmp_path, name, figures):
    """A payload (1.5x, 3x the known 12 kg) or a specimen (1e5, 1e6 N/m, 1000 N s/m): the mass
    within 3 % (the target; measured 0.02-0.4 %), the specimen's stiffness within 3 % where there
    is one, and the motion equation's residual at its noise floor (the structure check quiet:
    the model now holds them). The specimen's damping is in sigma_v (one column with it)."""
    sig, plant = _run(tmp_path, name, **OFF_MODEL[name])
    est, _, _, _, ratio = identify_motion([sig], KNOWN)
    m = est['m_p'].value
    assert m == pytest.approx(plant.m_p, rel=0.03), m
    if plant.load_stiffness:
        assert est['load_stiffness'].value == pytest.approx(plant.load_stiffness, rel=0.03)
        assert est['sigma_v'].value == pytest.approx(plant.sigma_v + plant.load_damping,
                                                     rel=0.05)
    assert ratio <= checks.STRUCTURE_LEVEL, ratio
    figures(f'{name}: mass {m / plant.m_p - 1:+.2%}, residual {ratio:.2f} x its noise floor',
            **{f'{name}_mass_relative_error': m / plant.m_p - 1})


def test_a_force_the_model_lacks_is_a_structure_warning(tmp_path):
    """The payload of 3x with the mass held at the known 12 kg, and the 1e5 N/m specimen with
    the stiffness held at 0: the motion equation's residual is far above its noise floor
    (measured 3150 and 1080 x; the in-model plants 0.9-1.2 x), and the warning names the
    equation, the figure, the level and what was held; a mass held right (12 kg on the 12 kg
    plant) warns of nothing."""
    for name, hold in (('payload_3x', ('m_p',)), ('specimen_1e5', ('load_stiffness',))):
        sig, _ = _run(tmp_path, name, **OFF_MODEL[name])
        ratio = identify_motion([sig], KNOWN, hold=hold)[4]
        w = checks.structure_warnings({'motion': ratio}, hold)
        assert len(w) == 1 and w[0]['equation'] == 'motion' and w[0]['figure'] == ratio, w
        assert w[0]['level'] == checks.STRUCTURE_LEVEL and hold[0] in w[0]['text'], w
    sig, _ = _run(tmp_path, 'nominal')
    ratio = identify_motion([sig], KNOWN, hold=('m_p',))[4]
    assert not checks.structure_warnings({'motion': ratio}, ('m_p',)), ratio


@pytest.fixture(scope='module')
def spread_runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('spread')
    return [_run(tmp, f'spread{i}', **p) for i, p in enumerate(_spread(2))]


def test_in_model_plants_warn_of_nothing_and_their_mass_is_within_3_percent(spread_runs):
    """Two plants of the identification spread (seed 11), identified as the command does: no
    structure warning, the mass estimated (not given) within 3 %, every identified value inside
    its schema's range."""
    for sig, plant in spread_runs:
        res = ident.identify([sig], KNOWN)
        assert not res.structure_warnings, res.structure_warnings
        assert res.estimates['m_p'].identified
        assert res.estimates['m_p'].value == pytest.approx(plant.m_p, rel=0.03)
        assert set(res.residual_ratios) == {'chambers', 'motion'}
        for n, e in res.identified().items():
            assert checks.refused(n, e.node, e.value) is None, (n, e.value)


def _overlapped(sig, lap=0.002):
    """The recording of a rig whose spool overlaps by ``lap`` [A]: the recorded current shifted
    away from 0 by it, so that the valve opened by the current beyond the band."""
    out = ident.Signals(**{**sig.__dict__})
    out.valve = sig.valve + np.sign(sig.valve) * lap
    return out


def _drifting(sig, depth=0.3, frequency=0.5):
    """The recording of a rig whose flow gain drifts (x(1 + depth·sin 2πft): a valve warming,
    a supply that sags) while the model has one C_v: the recorded current scaled by it."""
    t = np.arange(len(sig.valve)) / KNOWN.rate
    out = ident.Signals(**{**sig.__dict__})
    out.valve = sig.valve * (1.0 + depth * np.sin(2.0 * np.pi * frequency * t))
    return out


@pytest.mark.parametrize('a', [0.10, -0.05])
def test_a_flow_gain_by_direction_is_identified_where_one_c_v_does_not_fit(tmp_path, a):
    """A plant whose flow gain differs by direction (C_v(1 + a) extending, C_v(1 - a)
    retracting). One C_v leaves the chamber equations' residual far above the structure level
    (measured 20.7 x its floor at a = 0.10, 6.9 x at 0.05) and makes up with a negative leakage
    (-1.9e-11 m^3/(s Pa) on such a rig, refused by its range); identify then fits C_v by
    direction: a within 0.005 (its interval, measured +-0.0003, holds the truth), C_v within
    1 % and beta_e within 2 % of the plant's (measured 0.09 %, 0.2 %), the residual back at
    its floor, no warning, and a in the params file."""
    from ehcascade_ros.tools.identify import params_yaml
    sig, plant = _run(tmp_path, f'asym_{a}', flow_gain_asymmetry=a)
    one = ident.identify_hydraulics([sig], KNOWN)[3]
    assert one > checks.STRUCTURE_LEVEL, one
    res = ident.identify([sig], KNOWN)
    e = res.estimates
    fa = e['flow_gain_asymmetry']
    assert fa.identified and fa.value == pytest.approx(a, abs=0.005), fa
    assert fa.low <= a <= fa.high, fa
    assert e['C_v'].value == pytest.approx(plant.C_v, rel=0.01)
    assert e['beta_e'].value == pytest.approx(plant.beta_e, rel=0.02)
    assert res.structure_warnings == [] and res.residual_ratios['chambers'] < \
        checks.STRUCTURE_LEVEL, (res.residual_ratios, res.structure_warnings)
    assert any('flow gain by direction identified' in n for n in res.notes), res.notes
    values = yaml.safe_load(params_yaml(res, ['test'], False))
    assert values['force_loop']['ros__parameters']['flow_gain_asymmetry'] == \
        pytest.approx(a, abs=0.005)


def test_in_model_plants_get_no_flow_gain_by_direction_nor_overlap(spread_runs):
    """Where one C_v explains the chambers (the in-model plants), neither is tried and nothing
    of the kind is written."""
    for sig, _ in spread_runs[:3]:
        res = ident.identify([sig], KNOWN)
        assert 'flow_gain_asymmetry' not in res.estimates
        assert 'spool_overlap' not in res.estimates
        assert not any('direction' in n or 'overlap' in n for n in res.notes), res.notes


def test_a_spool_overlap_is_identified_where_the_chambers_do_not_fit(tmp_path):
    """A plant whose spool overlaps by 3 % of the rated current (1.5 mA): one C_v leaves the
    chambers' residual at 51 x its floor; the overlap's search finds 1.2 mA (the period's mean
    opening stands for the spool's path through the band, which reads it low: measured -19 %,
    25 % allowed) and the residual falls at least tenfold (measured 51 -> 3.05), written as
    force_loop.spool_overlap. What is left above the level still warns."""
    from ehcascade_ros.tools.identify import params_yaml
    sig, plant = _run(tmp_path, 'overlap', spool_overlap=0.03)
    one = ident.identify_hydraulics([sig], KNOWN)[3]
    res = ident.identify([sig], KNOWN)
    u = res.estimates['spool_overlap']
    assert u.identified and u.value == pytest.approx(0.03, rel=0.25), u
    assert res.residual_ratios['chambers'] < one / 10, (one, res.residual_ratios)
    assert any('spool overlap identified' in n for n in res.notes), res.notes
    values = yaml.safe_load(params_yaml(res, ['test'], False))
    assert values['force_loop']['ros__parameters']['spool_overlap'] == pytest.approx(u.value)


def test_a_recording_that_breaks_the_fit_leaves_its_stage_unidentified(spread_runs):
    """A corrupted recording (the valve's current lost, all zeros, while the piston moves):
    the chamber equations cannot be solved; identify does not raise, leaves C_v, C_L, beta_e and
    the spool unidentified with the failure said, and the motion equation is still identified.
    A short one (0.25 s from the middle of the run: 97 motion rows once the 0.1 s ends are
    skipped, below the 100 the stage needs) fails the motion stage the same way."""
    sig, plant = spread_runs[1]
    broken = ident.Signals(**{**sig.__dict__})
    broken.valve = np.zeros_like(sig.valve)
    res = ident.identify([broken], KNOWN)
    for n in ident.HYDRAULICS:
        e = res.estimates[n]
        assert not e.identified and e.reason, (n, e)
    assert res.estimates['m_p'].identified
    assert res.estimates['m_p'].value == pytest.approx(plant.m_p, rel=0.03)
    k = slice(4000, 4000 + int(0.25 * KNOWN.rate))
    short = ident.Signals(sig.x[k], sig.p_b[k], sig.p_t[k], sig.valve[k], None, 'short',
                          sig.noise, sig.period)
    res = ident.identify([short], KNOWN)
    assert not res.estimates['m_p'].identified and 'could not be solved' in \
        res.estimates['m_p'].reason, res.estimates['m_p']


def test_a_value_the_nodes_refuse_is_not_identified_and_never_written():
    """A negative leakage (C_L = -1.1e-11 m^3/(s Pa), the one a colleague found written) with a
    tight interval, and a negative mass: the schema's ranges (C_L [0, 1e-9], m_p (0, 1e5]) refuse
    them; check_ranges says which parameter, its value and the range; the params file holds
    neither, even handed an estimate still marked identified (the writer's own guard)."""
    from ehcascade_ros.tools.identify import params_yaml
    E = ident.Estimate
    est = {'C_L': E('C_L', -1.1e-11, -1.2e-11, -1.0e-11, 'm^3/(s*Pa)', 'force_loop'),
           'C_v': E('C_v', 3.4e-6, 3.3e-6, 3.5e-6, 'm^3/(s*A*sqrt(Pa))', 'force_loop'),
           'm_p': E('m_p', -3.0, -3.5, -2.5, 'kg', 'position_loop')}
    forged = ident.Identification({k: ident.Estimate(**e.__dict__) for k, e in est.items()},
                                  {}, {}, {})
    checks.check_ranges(est)
    assert not est['C_L'].identified and 'C_L = -1.1e-11' in est['C_L'].reason \
        and '[0, 1e-09]' in est['C_L'].reason, est['C_L'].reason
    assert not est['m_p'].identified and '(0, 100000]' in est['m_p'].reason
    assert est['C_v'].identified
    text = params_yaml(forged, ['test'], False)
    values = yaml.safe_load(text)
    assert values['force_loop']['ros__parameters'] == {'C_v': 3.4e-6}, text
    assert 'position_loop' not in values, text
    assert 'C_L left out' in text and 'm_p left out' in text, text


def test_the_report_carries_the_warnings_and_no_nan(spread_runs):
    """The --json report: structure_warnings and residual_ratios are there; a stage that failed
    (its values NaN) writes null, which JSON holds (NaN it does not)."""
    import json
    from ehcascade_ros.tools.identify import report_dict
    sig, _ = spread_runs[1]
    broken = ident.Signals(**{**sig.__dict__})
    broken.valve = np.zeros_like(sig.valve)
    res = ident.identify([_drifting(sig)], KNOWN)
    res.estimates.update(ident.identify([broken], KNOWN).estimates)
    text = json.dumps(report_dict(res), allow_nan=False)
    back = json.loads(text)
    assert back['structure_warnings'] and back['structure_warnings'][0]['equation'] == 'chambers'
    assert back['estimates']['C_v']['value'] is None
    assert math.isfinite(back['residual_ratios']['motion'])


def _recorded(tmp_path, name, **plant):
    """An in-process run as the recording identify reads (recording.run.RecordedRun): the
    nodes' parameters at the start, the measured series under the recorded names."""
    from pathlib import Path
    from ehcascade_ros.core.config import layered_params, node_infos
    from ehcascade_ros.recording.run import RecordedRun
    f = tmp_path / f'{name}.yaml'
    f.write_text(yaml.safe_dump({'plant': {'ros__parameters': plant}}))
    sc = Scenario.from_files([CONFIG / 'scenarios' / 'nominal.yaml',
                              CONFIG / 'gains' / 'rate_aware.yaml'] + controller_files('pidf')
                             + [CONFIG / 'scenarios' / 'identification.yaml', f])
    s = run_scenario_fast(sc).series
    values = layered_params(sc.files)
    params = {n: {k: v for k, v in values.get(n, {}).items() if k in node_infos(n)}
              for n in ('reference', 'position_loop', 'force_loop', 'recorder')}
    series = dict(x_meas=s['x_meas'], p_b_abs=s['p_b'] + KNOWN.p_atm,
                  p_t_abs=s['p_t'] + KNOWN.p_atm, valve_command=s['valve'], current=s['current'])
    return RecordedRun(Path(f'{name}.mcap'), None, series, params, {}, {}, {})


def test_the_command_warns_of_a_wrong_model_and_still_writes_its_file(tmp_path, monkeypatch,
                                                                      capsys):
    """``identify`` (its main, the recording read in-process) on a rig with 3x the known mass:
    with the mass held (--hold m_p) it ends with exit 0, prints the structure warning (the
    motion equation, and the validation's pressures, measured 89 % NRMSE against the 20 % level)
    and writes it into the JSON, and the params file written layers onto the scenario; with the
    mass estimated (the default) it warns of nothing and writes the mass within 3 %."""
    import json
    from ehcascade_ros.tools import identify as tool
    run = _recorded(tmp_path, 'payload', m_p=36.0)
    monkeypatch.setattr(tool, 'load_run', lambda path, topics_only=None: run)
    out, report = tmp_path / 'identified.yaml', tmp_path / 'identified.json'
    assert tool.main(['payload.mcap', '--out', str(out), '--json', str(report),
                      '--hold', 'm_p']) == 0
    text = capsys.readouterr()
    assert 'WARNING' in text.out and 'motion equation' in text.err, text
    eqs = {w['equation'] for w in json.loads(report.read_text())['structure_warnings']}
    assert eqs == {'motion', 'validation'}, eqs
    layered = Scenario.from_files([CONFIG / 'scenarios' / 'nominal.yaml', out])
    assert layered.position.m_p == 12.0          # held: not written, the controller's own
    assert tool.main(['payload.mcap', '--out', str(out), '--json', str(report)]) == 0
    assert 'WARNING' not in capsys.readouterr().out
    back = json.loads(report.read_text())
    assert back['structure_warnings'] == [], back['structure_warnings']
    layered = Scenario.from_files([CONFIG / 'scenarios' / 'nominal.yaml', out])
    assert layered.position.m_p == pytest.approx(36.0, rel=0.03)


def test_a_recording_without_acceleration_keeps_the_known_mass_as_its_prior(tmp_path):
    """The slow sine alone (0.25 Hz, 10 mm: 0.025 m/s^2 at most, a mass force of 0.3 N against
    the pressure force's noise, 7.5 N RMS in the 100 Hz band of the motion rows): the mass is
    not determined (its interval beyond ±25 %), so it is held at the controllers' 12 kg, said
    why, and the friction is fitted with it (F_c within 10 %, as the multisine's test)."""
    f = tmp_path / 'slow.yaml'
    f.write_text(yaml.safe_dump({'plant': {'ros__parameters': {'m_p': 12.0}}}))
    sc = Scenario.from_files([CONFIG / 'scenarios' / 'nominal.yaml',
                              CONFIG / 'gains' / 'rate_aware.yaml'] + controller_files('pidf')
                             + [CONFIG / 'scenarios' / 'identification.yaml',
                                CONFIG / 'scenarios' / 'identification_friction.yaml', f])
    res = ident.identify([ident.run_signals(run_scenario_fast(sc), KNOWN)], KNOWN)
    m = res.estimates['m_p']
    assert not m.identified and m.value == 12.0 and '95 % interval' in m.reason \
        and 'held at the controllers' in m.reason, m
    assert res.estimates['F_c'].identified
    assert res.estimates['F_c'].value == pytest.approx(sc.plant.F_c, rel=0.1)


def test_the_command_ends_without_a_traceback_whatever_fails(tmp_path, monkeypatch, capsys):
    """A params file that cannot be written (its folder missing) and a failure inside the
    identification that no stage expects (a RuntimeError raised by the motion equation): a
    one-line message on stderr naming it, exit 3, no traceback."""
    from ehcascade_ros.tools import identify as tool
    run = _recorded(tmp_path, 'nominal')
    monkeypatch.setattr(tool, 'load_run', lambda path, topics_only=None: run)
    args = ['nominal.mcap', '--out', str(tmp_path / 'no' / 'such' / 'dir.yaml'), '--no-validate']
    assert tool.main(args) == 3
    err = capsys.readouterr().err
    assert 'could not write' in err and 'Traceback' not in err, err

    def boom(*a, **k):
        raise RuntimeError('a failure nothing expects')
    monkeypatch.setattr('ehcascade_ros.core.identify_motion.identify_motion', boom)
    assert tool.main(['nominal.mcap', '--out', str(tmp_path / 'x.yaml'), '--no-validate']) == 3
    err = capsys.readouterr().err
    assert 'internal error, RuntimeError: a failure nothing expects' in err, err
    assert 'Traceback' not in err


def test_a_spool_overlap_is_a_structure_warning_on_the_chamber_equations(spread_runs):
    """A spool overlap (the opening's dead band) of 2 mA, 4 % of the rated current: the recorded
    current shifted away from 0 by it, so that the valve opens by the current beyond the band
    (the plant saw the current less the overlap). No spool and C_v explain it: the chamber
    equations' residual is far above the level (measured 45 x its floor; 0.5 mA: 5.9 x)."""
    sig, _ = spread_runs[0]
    ratio = ident.identify_hydraulics([_overlapped(sig)], KNOWN)[3]
    w = checks.structure_warnings({'chambers': ratio})
    assert [x['equation'] for x in w] == ['chambers'], ratio
    assert 'overlap' in w[0]['text']
