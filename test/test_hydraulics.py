"""The two-chamber plant against the paper's load-pressure model, eqs (1)-(4)."""

import math
import random

import pytest

from ehcascade_ros.core.hydraulics import f_pL, g_pL, g_pL_chambers, signed_root, valve_flows
from ehcascade_ros.core.plant import Rhs
from ehcascade_ros.core.rig import PlantParams

P = PlantParams()


def _states(n, seed=3):
    """Random states on the manifold p_b + p_t = p_S + p_R, away from the orifice transition."""
    rng = random.Random(seed)
    half = 0.5 * P.stroke
    span = P.p_S - P.p_R
    out = []
    while len(out) < n:
        x = rng.uniform(-0.95 * half, 0.95 * half)
        v = rng.uniform(-1.0, 1.0)
        p_L = rng.uniform(-0.9, 0.9) * span
        s = rng.uniform(-1.0, 1.0) * P.rated_current
        p_b = 0.5 * (P.p_S + P.p_R + p_L)
        p_t = P.p_S + P.p_R - p_b
        out.append((x, v, p_b, p_t, s))
    return out


@pytest.mark.parametrize('state', _states(200))
def test_load_pressure_of_two_chambers_follows_eq1(state):
    """dp_b/dt - dp_t/dt of the plant equals f_pL + g_pL·i_v (eqs 1, 3, 4) on the manifold.

    Tolerance: both sides are sums of a few terms of size up to ~1e11 Pa/s computed in a different
    order, so they agree to a few ulps of the largest term: 1e-13 relative to it.
    """
    x, v, p_b, p_t, s = state
    _, _, dpb, dpt = Rhs(P)(x, v, p_b, p_t, s)
    p_L = p_b - p_t
    sgn = 1.0 if s >= 0 else -1.0
    f = f_pL(x, v, p_L, P.beta_e, P.A_b, P.A_t, P.V_b, P.V_t, P.C_L)
    g = g_pL(x, p_L, sgn, P.beta_e, P.C_v, P.p_S, P.p_R, P.A_b, P.A_t, P.V_b, P.V_t)
    scale = max(abs(dpb), abs(dpt), abs(f), abs(g * s))
    assert dpb - dpt == pytest.approx(f + g * s, rel=0, abs=1e-13 * scale)


@pytest.mark.parametrize('state', _states(50, seed=5))
def test_chamber_gain_is_exact_off_the_manifold(state):
    """g_pL_chambers is the exact input gain of the two-chamber model for any p_b, p_t."""
    x, v, p_b, p_t, s = state
    rng = random.Random(hash(state))
    while True:   # leave the manifold, but stay where every orifice drop is turbulent (> transition)
        p_b2 = p_b + rng.uniform(-2e6, 2e6)
        drops = (P.p_S - p_b2, p_b2 - P.p_R, P.p_S - p_t, p_t - P.p_R)
        if min(drops) > 2 * P.orifice_transition_pressure:
            break
    p_b = p_b2
    s = abs(s) * (1 if rng.random() < 0.5 else -1)
    rhs = Rhs(P)
    _, _, b1, t1 = rhs(x, v, p_b, p_t, s)
    _, _, b0, t0 = rhs(x, v, p_b, p_t, 0.0)
    gain = g_pL_chambers(x, p_b, p_t, math.copysign(1.0, s), P.beta_e, P.C_v, P.p_S, P.p_R,
                         P.A_b, P.A_t, P.V_b, P.V_t)
    measured = ((b1 - t1) - (b0 - t0)) / s
    assert measured == pytest.approx(gain, rel=1e-9)   # cancellation of two ~1e11 terms


def test_on_the_manifold_chamber_gain_equals_eq4():
    for x, v, p_b, p_t, s in _states(20):
        sgn = 1.0 if s >= 0 else -1.0
        a = g_pL_chambers(x, p_b, p_t, sgn, P.beta_e, P.C_v, P.p_S, P.p_R, P.A_b, P.A_t, P.V_b, P.V_t)
        b = g_pL(x, p_b - p_t, sgn, P.beta_e, P.C_v, P.p_S, P.p_R, P.A_b, P.A_t, P.V_b, P.V_t)
        assert a == pytest.approx(b, rel=1e-14)


def test_signed_root_is_sqrt_outside_and_c1_at_the_transition():
    dt = 2e5
    for dp in (dt, 3e5, 1e6, 2.1e7):
        assert signed_root(dp, dt) == math.sqrt(dp)
        assert signed_root(-dp, dt) == -math.sqrt(dp)
    eps = 1e-3
    inside, outside = signed_root(dt - eps, dt), signed_root(dt + eps, dt)
    assert inside == pytest.approx(outside, rel=1e-8)
    slope_in = (signed_root(dt - eps, dt) - signed_root(dt - 2 * eps, dt)) / eps
    slope_out = (signed_root(dt + 2 * eps, dt) - signed_root(dt + eps, dt)) / eps
    assert slope_in == pytest.approx(1 / (2 * math.sqrt(dt)), rel=1e-6)
    assert slope_out == pytest.approx(1 / (2 * math.sqrt(dt)), rel=1e-6)
    assert signed_root(0.0, dt) == 0.0
    # monotonic through zero
    xs = [(-1 + i / 500) * dt for i in range(1001)]
    ys = [signed_root(x, dt) for x in xs]
    assert all(b > a for a, b in zip(ys, ys[1:]))


def test_valve_flows_sign_conventions():
    qb, qt = valve_flows(0.01, 10e6, 10e6, P.C_v, P.p_S, P.p_R, 2e5)
    assert qb > 0 and qt > 0          # positive current: supply -> bottom, top -> return
    qb, qt = valve_flows(-0.01, 10e6, 10e6, P.C_v, P.p_S, P.p_R, 2e5)
    assert qb < 0 and qt < 0
    qb, _ = valve_flows(0.01, P.p_S + 1e6, 10e6, P.C_v, P.p_S, P.p_R, 2e5)
    assert qb < 0                     # chamber above supply: backflow into the supply
    assert valve_flows(0.0, 5e6, 7e6, P.C_v, P.p_S, P.p_R, 2e5) == (0.0, 0.0)
