"""The inner force loop against the paper's claims, eqs (11)-(12) and (16)-(17)."""

import dataclasses
import math
import random

import numpy as np
import pytest

from ehcascade_ros.core.force_loop import (ForceLoop, ForceLoopParams, force_law,
                                           prediction_substeps, sat)
from ehcascade_ros.core.plant import Plant
from ehcascade_ros.core.rig import PlantParams
from ehcascade_ros.core.runner import run_scenario

from helpers import scenario


def _decay_rate(rate, k_o):
    """Perfect model (controller = plant truth, exact two-chamber g_F, ideal valve, true velocity),
    constant F_pd 300 N above the weight, free piston: fitted decay rate of |e_F| over its first
    decade, and the discrete-time rate -ln(1 - k_o·T)/T that eq (12) gives under a zero-order hold."""
    T = 1.0 / rate
    p = PlantParams(valve_dynamics='ideal')
    fl = ForceLoop(ForceLoopParams(mode='nominal', k_o=k_o, force_model='chamber_pressures',
                                   rated_current=1.0), T)
    pl = Plant(p, T)
    F_pd = p.m_p * p.g + 300.0
    ts, es = [], []
    for k in range(int(0.008 * rate)):
        s = pl.state
        out = fl.step(s.x, s.v, 0.0, 0.0, s.p_b + p.p_atm, s.p_t + p.p_atm, F_pd, 0.0)
        ts.append(k * T)
        es.append(out.e_F)
        pl.advance(out.current)
    ts, es = np.array(ts), np.abs(np.array(es))
    m = es >= 0.1 * es[0]
    fitted = -np.polyfit(ts[m], np.log(es[m]), 1)[0]
    assert pl.state.v > 0.03      # the piston did move: the velocity coupling f_F was cancelled
    return fitted, -math.log(1.0 - k_o * T) / T


@pytest.mark.parametrize('k_o', [502.0, 1000.0])
def test_near_io_force_error_decays_as_exp_minus_k_o_t(k_o):
    """Eq (12): e_F' + k_o·e_F = 0. Sampled at 200 kHz the fitted rate is within 1 % of the ZOH rate
    (which is k_o to 0.25 %); the remaining deviation is the O(T) drift of f_F within a held period
    (the piston accelerates), so it shrinks tenfold from 20 kHz to 200 kHz. A 10 % error in the
    model's g_F would shift the rate by 10 %."""
    fitted, expected = _decay_rate(200_000.0, k_o)
    assert fitted == pytest.approx(expected, rel=0.01)
    assert expected == pytest.approx(k_o, rel=0.003)
    coarse, expected_c = _decay_rate(20_000.0, k_o)
    dev_fine = abs(fitted - expected) / expected
    dev_coarse = abs(coarse - expected_c) / expected_c
    assert dev_coarse > 5 * dev_fine


def test_sliding_equals_near_io_inside_the_boundary_layer():
    """With k_o = K/Phi, eqs (16) and (11) give the same current whenever |S| < Phi (to rounding:
    K·(S/Phi) against (K/Phi)·S), and differ outside it."""
    rng = random.Random(11)
    sl = ForceLoopParams(mode='sliding', K=3.0e6, phi=3000.0, rated_current=10.0)
    no = dataclasses.replace(sl, mode='nominal', k_o=3.0e6 / 3000.0)
    inside = outside = 0
    for _ in range(2000):
        x = rng.uniform(-0.04, 0.04)
        v = rng.uniform(-0.5, 0.5)
        p_b = rng.uniform(8e6, 13e6)
        p_t = 21e6 - p_b + rng.uniform(-1e5, 1e5)
        F_p = sl.A_p * (p_b - p_t)
        F_pd = F_p - rng.uniform(-6000.0, 6000.0)
        dF = rng.uniform(-1e6, 1e6)
        sgn = rng.choice((-1.0, 1.0))
        a = force_law(sl, x, v, p_b, p_t, F_pd, dF, sgn)
        b = force_law(no, x, v, p_b, p_t, F_pd, dF, sgn)
        if abs(a.S) < sl.phi:
            inside += 1
            assert a.current == pytest.approx(b.current, rel=1e-12, abs=1e-18)
        else:
            outside += 1
            assert a.current != pytest.approx(b.current, rel=1e-6)
    assert inside > 500 and outside > 500


def test_robust_and_nominal_cascades_coincide_when_the_surface_stays_in_the_layer():
    r = run_scenario(scenario('nominal', 'robust', 'rate_aware'), steps=1200).series
    n = run_scenario(scenario('nominal', 'nominal', 'rate_aware'), steps=1200).series
    assert np.max(np.abs(r['S'])) < 3000.0          # never left the boundary layer
    assert np.allclose(r['x'], n['x'], rtol=0, atol=1e-12)
    assert np.allclose(r['current'], n['current'], rtol=1e-9, atol=1e-15)


def test_sign_of_current_comes_from_the_previous_sample():
    p = ForceLoopParams()
    fl = ForceLoop(p, 5e-4)
    args = (0.0, 0.0, 0.0, 0.0, 12e6 + p.p_atm, 9e6 + p.p_atm, 0.0, 0.0)
    first = fl.step(*args)
    assert first.g_F == force_law(p, 0.0, 0.0, 12e6, 9e6, 0.0, 0.0, 1.0).g_F   # +1 before any command
    fl.prev_current = -1e-3
    second = fl.step(*args)
    assert second.g_F == force_law(p, 0.0, 0.0, 12e6, 9e6, 0.0, 0.0, -1.0).g_F
    assert second.g_F != first.g_F     # p_L = 3 MPa: sqrt(1 -+ p_L/p_S) differ


def test_gain_guard_and_current_limit_are_counted():
    p = ForceLoopParams()
    fl = ForceLoop(p, 5e-4)
    # p_L at 99 % of the supply in the direction of a positive current: g_F -> 0, guarded
    p_b, p_t = 20.9e6, 0.1e6
    out = fl.step(0.0, 0.0, 0.0, 0.0, p_b + p.p_atm, p_t + p.p_atm, p.A_p * (p_b - p_t) + 10.0,
                  0.0)
    assert out.gain_guarded and fl.gain_guard_hits == 1
    assert math.isfinite(out.current)
    # a huge demanded force rate saturates the command
    out = fl.step(0.0, 0.0, 0.0, 0.0, 11e6 + p.p_atm, 10e6 + p.p_atm, 480.0, 1e9)
    assert out.limited and out.current == p.rated_current and fl.current_limit_hits == 1
    with pytest.raises(ValueError, match='F_pd'):
        fl.step(0.0, 0.0, 0.0, 0.0, 11e6, 10e6, math.nan, 0.0)


def test_sat():
    assert [sat(z) for z in (-3.0, -1.0, -0.5, 0.0, 0.5, 1.0, 3.0)] == [-1, -1, -0.5, 0, 0.5, 1, 1]


def test_hold_rate_keeps_the_pressure_force_rate_along_the_reference_acceleration():
    """Eq (H) against a central difference of the law's own f̂_F (eq 9) in v_p: holding
    Ḟ_p = f̂_F(v_p) + ĝ_F·i_v fixed while v_p grows at ẍ_d takes di_v/dt = -(∂f̂_F/∂v_p)·ẍ_d/ĝ_F.
    f̂_F is affine in v_p, so the difference is exact to rounding (rel 1e-9); and the rate's
    sign follows ẍ_d (more flow for an actuator to be accelerated upwards)."""
    import pytest

    from ehcascade_ros.core.force_loop import ForceLoopParams, force_law, hold_rate
    p = ForceLoopParams()
    x, pb, pt, a_d, h = 0.012, 12.0e6, 8.0e6, 7.5, 1e-3
    f = lambda v: force_law(p, x, v, pb, pt, 0.0, 0.0, 1.0)      # noqa: E731
    g_F = f(0.1).g_F
    dfdv = (f(0.1 + h).f_F - f(0.1 - h).f_F) / (2 * h)
    assert hold_rate(p, x, a_d, g_F) == pytest.approx(-dfdv * a_d / g_F, rel=1e-9)
    assert hold_rate(p, x, a_d, g_F) > 0.0 > hold_rate(p, x, -a_d, g_F)


def test_the_prediction_never_steps_more_than_half_a_millisecond():
    """RK4 on the oil column (~150 Hz on the default rig, |λ·h| < 2.8 for stability) needs short
    steps: at 125 Hz one step of a period (8 ms) diverges; the loop takes 16 of 0.5 ms, and keeps
    a larger prediction_steps as given."""
    p = ForceLoopParams()
    assert prediction_substeps(p, 1 / 125.0) == 16
    assert prediction_substeps(p, 1 / 2000.0) == 1
    assert prediction_substeps(p, 1 / 4000.0) == 1
    assert prediction_substeps(dataclasses.replace(p, prediction_steps=20), 1 / 125.0) == 20


def test_at_125_hz_with_the_papers_fixed_gains_the_force_loop_stays_finite(tmp_path):
    """A slow rate with the paper's fixed gains on the measured sensors (the case that killed the
    node on a diverged prediction): every current is finite."""
    f = tmp_path / 'slow.yaml'
    f.write_text('/**:\n  ros__parameters:\n    control_rate: 125.0\n'
                 'plant:\n  ros__parameters:\n    duration: 0.4\n    position_error_limit: 0.05\n')
    r = run_scenario(scenario('nominal', 'robust', gains='simulation', extra=[f]))
    assert np.all(np.isfinite(r.series['current']))
