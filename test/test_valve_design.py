"""The force loop's bandwidth from its valve model (G4): the rate's k_o for the rig sheet's spool
or a faster one, a lower k_o where the model's spool lags more, and the cascade on a slow valve."""

import dataclasses
import math

import numpy as np
import pytest

from ehcascade_ros.core.config import layered_params
from ehcascade_ros.core.gain_design import REFERENCE_SPOOL, design_gains, valve_limited_k_o
from ehcascade_ros.core.runner import Scenario, run_scenario

from helpers import CONFIG, controller_files


def _lag(omega, frequency, damping):
    """The spool's phase lag [rad] from its transfer function w²/(s² + 2ζws + w²) (numpy)."""
    w = 2 * np.pi * frequency
    s = 1j * omega
    return -np.angle(w * w / (s * s + 2 * damping * w * s + w * w))


def _values(controller='adaptive_robust', **force):
    v = layered_params([CONFIG / 'scenarios' / 'nominal.yaml', *controller_files(controller)])
    v.setdefault('force_loop', {}).update(force)
    return v


def test_the_rig_sheets_spool_and_faster_ones_keep_the_rates_k_o():
    """Bit for bit: the paper's design is unchanged wherever the valve is no slower."""
    for f, z in (REFERENCE_SPOOL, (300.0, 1.1), (480.0, 1.3), (1000.0, 2.0)):
        assert valve_limited_k_o(800.0, f, z) == 800.0
        assert valve_limited_k_o(500.0, f, z) == 500.0
    sc = Scenario.from_values(_values(), 'x')
    assert sc.force.k_o == 800.0 and sc.force.K == 800.0 * sc.force.phi


def _margins(k_o, frequency, damping):
    """(phase lag of the spool at k_o [rad], gain margin of k_o/s through the spool), from
    numpy's frequency response on a fine grid (the -180° crossing by interpolation)."""
    w = np.logspace(1, 5, 200001)
    L = k_o / (1j * w) * np.exp(-1j * _lag(w, frequency, damping)) * np.abs(
        _response(w, frequency, damping))
    phase = np.unwrap(np.angle(L))
    j = np.argmax(phase < -np.pi)
    return _lag(k_o, frequency, damping), 1.0 / np.abs(L[j])


def _response(w, frequency, damping):
    wv = 2 * np.pi * frequency
    s = 1j * w
    return wv * wv / (s * s + 2 * damping * wv * s + wv * wv)


@pytest.mark.parametrize('frequency,damping', [(150.0, 0.8), (123.0, 1.0), (200.0, 1.1),
                                               (180.0, 0.9), (221.0, 0.63), (240.0, 0.5)])
def test_a_slower_spool_gets_a_k_o_with_the_sheets_margins(frequency, damping):
    """The designed k_o leaves the loop k_o/s through the spool at least the phase and gain
    margins it has through the sheet's spool at 800 1/s, and equals one of them (numpy's
    frequency response, not the design's formulas; 1e-6 rad, 1e-3 of the margin: the grid's)."""
    k = valve_limited_k_o(800.0, frequency, damping)
    assert k < 800.0
    lag, gm = _margins(k, frequency, damping)
    ref_lag, ref_gm = _margins(800.0, *REFERENCE_SPOOL)
    assert lag <= ref_lag + 1e-6 and gm >= ref_gm * (1 - 1e-3)
    assert abs(lag - ref_lag) < 1e-6 or abs(gm / ref_gm - 1) < 1e-3
    d = design_gains('force_loop', dict(
        _flat(_values(valve_frequency=frequency, valve_damping=damping)['force_loop'])))
    assert d['k_o'] == k and d['K'] == pytest.approx(k * _flat(_values()['force_loop'])['phi'])


def _flat(force_values):
    """Every force-loop parameter (defaults under the given), as the design reads them."""
    from ehcascade_ros.core.config import NODE_GROUPS
    from ehcascade_ros.core.spec import infos
    out = {}
    for cls in NODE_GROUPS['force_loop']:
        for i in infos(cls):
            out.setdefault(i.name, i.default)
    out.update(force_values)
    return out


def test_the_cascade_on_a_slow_valve_holds_with_the_valve_told():
    """The structural family's slow valve (150 Hz, damping 0.8, a 400 Hz amplifier lag), the
    force loop told the spool's second-order part: with (G4) the adaptive cascade (with the
    disturbance compensation) tracks within 0.25 mm (measured 0.215; the PIDF 0.148), with the
    rate's k_o kept it rings (measured 2.25 mm: over 5x)."""
    rig = dict(valve_frequency=150.0, valve_damping=0.8, amplifier_frequency=400.0)
    r = dataclasses.replace
    runs = {}
    for k_o in (None, 800.0):
        v = _values(valve_frequency=150.0, valve_damping=0.8)
        if k_o is not None:
            v['force_loop'].update(k_o=k_o, K=k_o * 3500.0)
        sc = Scenario.from_values(v, 'slow valve')
        sc = r(sc, plant=r(sc.plant, **rig), position=r(sc.position, disturbance_compensation=1.0))
        runs[k_o] = run_scenario(sc).metrics
    assert runs[None]['interlock'] is None and runs[None]['max_error_mm'] < 0.25
    assert runs[800.0]['max_error_mm'] > 5 * runs[None]['max_error_mm']


def test_the_valve_models_flow_gain_by_direction_scales_the_input_gain():
    """ĝ_F (eq 10) with C_v·(1 ± a) by the direction of the previous current: the same law at
    C_v·(1 + a) (or 1 - a) without the asymmetry, to the last bit's rounding."""
    from ehcascade_ros.core.force_loop import ForceLoopParams, force_law
    from ehcascade_ros.core.spec import build
    a = 0.12
    base = build(ForceLoopParams, {})
    skew = dataclasses.replace(base, flow_gain_asymmetry=a)
    for sgn, f in ((1.0, 1 + a), (-1.0, 1 - a)):
        args = (0.003, 0.05, 11.0e6, 10.0e6, 400.0, 1.0e5, sgn)
        want = force_law(dataclasses.replace(base, C_v=base.C_v * f), *args)
        got = force_law(skew, *args)
        assert got.g_F == pytest.approx(want.g_F, rel=1e-15)
        assert got.current == pytest.approx(want.current, rel=1e-12)


def test_the_overlap_inverse_opens_the_valve_as_the_law_asks_beyond_a_quarter_lap():
    """(O1): the command less the overlap, through the overlapped spool, is the law's current
    wherever it is beyond a quarter of the overlap (so the valve opens as asked); inside, less."""
    from ehcascade_ros.core.force_loop import ForceLoopParams, force_law
    from ehcascade_ros.core.spec import build
    from ehcascade_ros.core.valve import overlap_opening
    base = build(ForceLoopParams, {})
    lap = 0.03
    lapped = dataclasses.replace(base, spool_overlap=lap)
    u = lap * base.rated_current
    seen = 0
    for F_pd in np.linspace(-2000.0, 2000.0, 81):
        args = (0.0, 0.0, 10.6e6, 10.4e6, F_pd, 0.0, 1.0)
        want = force_law(base, *args).current
        got = force_law(lapped, *args).current
        if abs(want) >= u / 4 and abs(want) < base.rated_current - u:
            assert overlap_opening(got, u) == pytest.approx(want, abs=1e-15)
            seen += 1
        else:
            assert abs(overlap_opening(got, u)) <= abs(want) + 1e-15
    assert seen > 40


@pytest.mark.parametrize('deviation,told', [
    (dict(spool_overlap=0.03), dict(spool_overlap=0.03)),
    (dict(flow_gain_asymmetry=0.10), dict(flow_gain_asymmetry=0.10))])
def test_a_valve_model_that_fits_restores_the_cascade(deviation, told):
    """The structural family's overlap (3 %) and direction (±10 %) rigs: the adaptive cascade with
    the nominal valve model misses by 0.40-0.43 mm (the PIDF 0.21-0.42); told the valve's
    structure (its true values given: what an identification must find) it is back near the
    paper-model figure (measured 0.027 and 0.021 mm, 0.023 on the paper's model): at least 5x
    better asked."""
    r = dataclasses.replace
    err = {}
    for label, force in (('not told', {}), ('told', told)):
        sc = Scenario.from_values(_values(), 'valve')
        sc = r(sc, plant=r(sc.plant, **deviation), force=r(sc.force, **force))
        m = run_scenario(sc).metrics
        assert m['interlock'] is None
        err[label] = m['max_error_mm']
    assert err['told'] < err['not told'] / 5, err
