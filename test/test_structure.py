"""The simulated rig's structure beyond the paper's model: another Stribeck shape, spool overlap,
flow gain by direction, an amplifier lag ahead of the spool, entrained air, external leakage.

Each is checked against what it means physically (a dead band passes no flow, the flow gain scales
the no-load speed, the valve's step response is the third-order one, the air's compliance is the
mixture's), and the plant with all of them against an independent solve_ivp of the equations
written out here, not by the plant's right-hand side.
"""

import dataclasses
import math

import numpy as np
import pytest
from scipy import signal
from scipy.integrate import solve_ivp

from ehcascade_ros.core.plant import Plant, air_softening, equilibrium_state
from ehcascade_ros.core.rig import PlantParams

T = 1.0 / 2000.0
DEVIATIONS = dict(stribeck_exponent=0.7, spool_overlap=0.02, flow_gain_asymmetry=0.1,
                  amplifier_frequency=500.0, air_fraction=0.01, external_leakage=1e-13)


def _independent_rhs(p: PlantParams):
    """The chamber and piston equations with every deviation, from their definitions (rig.py's
    parameter texts): state (x, v, p_b, p_t, a, s, s'), the command u held."""
    wa = 2 * math.pi * p.amplifier_frequency
    w = 2 * math.pi * p.valve_frequency
    lap = p.spool_overlap * p.rated_current

    def root(dp):                       # the plant's C¹ orifice law (hydraulics.signed_root)
        d = p.orifice_transition_pressure
        if abs(dp) >= d:
            return math.copysign(math.sqrt(abs(dp)), dp)
        u = dp / d
        return math.sqrt(d) * (5 * u - u ** 3) / 4

    def beta(pg):
        pa = max(pg + p.p_atm, 1e4)
        return 1.0 / (1.0 / p.beta_e + p.air_fraction * p.p_atm / pa ** 2)

    def f(t, y, u):
        x, v, pb, pt, a, s, sd = y
        o = math.copysign(max(abs(s) - lap, 0.0), s)
        cv = p.C_v * (1 + p.flow_gain_asymmetry) if o >= 0 else p.C_v * (1 - p.flow_gain_asymmetry)
        if o >= 0:
            qb, qt = cv * o * root(p.p_S - pb), cv * o * root(pt - p.p_R)
        else:
            qb, qt = cv * o * root(pb - p.p_R), cv * o * root(p.p_S - pt)
        ql = p.C_L * (pb - pt)
        dpb = beta(pb) / (p.V_b + p.A_b * x) * (qb - p.A_b * v - ql - p.external_leakage * pb)
        dpt = beta(pt) / (p.V_t - p.A_t * x) * (-qt + p.A_t * v + ql - p.external_leakage * pt)
        hump = math.exp(-abs(v / p.v_s) ** p.stribeck_exponent)
        ff = ((p.F_c + (p.F_s - p.F_c) * hump) * math.tanh(v / p.friction_smoothing_velocity)
              + p.sigma_v * v)
        dv = (p.A_b * pb - p.A_t * pt - ff - p.m_p * p.g) / p.m_p
        return [v, dv, dpb, dpt, wa * (u - a), sd,
                w * w * (a - s) - 2 * p.valve_damping * w * sd]
    return f


def test_the_plant_with_every_deviation_matches_an_independent_solve_ivp():
    """A current sequence through both (steps of up to ±4 mA every 10 ms). Tolerances: 0.2 µm
    (an eighth of the LVDT's 1.6 µm quantum; measured 0.13 µm with 4 RK4 steps a period, as the
    exponent-0.7 Stribeck cusp and the overlap's kink cost RK4 its order), 1e-4 m/s, 1 kPa (the
    paper-model plant's, test_plant); the valve's three states propagate exactly (1e-9 A)."""
    p = dataclasses.replace(PlantParams(), **DEVIATIONS)
    rng = np.random.default_rng(5)
    currents = np.repeat(rng.uniform(-0.004, 0.004, 40), 20)     # 0.4 s, steps every 10 ms
    pl = Plant(p, T)
    st = equilibrium_state(p)
    y = [st.x, st.v, st.p_b, st.p_t, 0.0, 0.0, 0.0]
    f = _independent_rhs(p)
    worst = np.zeros(6)
    for u in currents:
        sol = solve_ivp(f, (0.0, T), y, args=(float(u),), method='DOP853', rtol=1e-11,
                        atol=[1e-12, 1e-10, 1e-3, 1e-3, 1e-12, 1e-12, 1e-9])
        assert sol.success
        y = sol.y[:, -1]
        pl.advance(float(u))
        s = pl.state
        got = np.array([s.x, s.v, s.p_b, s.p_t, s.amplifier, s.spool])
        worst = np.maximum(worst, np.abs(got - y[:6]))
    assert worst[0] < 2e-7, f'position error {worst[0]} m'
    assert worst[1] < 1e-4, f'velocity error {worst[1]} m/s'
    assert max(worst[2], worst[3]) < 1e3, f'pressure error {worst[2:4]} Pa'
    assert max(worst[4], worst[5]) < 1e-9, f'valve error {worst[4:6]} A (exact propagation)'
    assert np.ptp(currents) > 0 and abs(pl.state.x) > 1e-4     # it moved


def test_the_amplifier_lag_and_spool_step_like_the_third_order_valve():
    """The spool's step response is w_a·w²/((s + w_a)(s² + 2ζws + w²)) (scipy.signal), exact at
    the samples."""
    p = dataclasses.replace(PlantParams(), amplifier_frequency=400.0)
    pl = Plant(p, T)
    got = []
    for _ in range(40):
        pl.advance(0.01)
        got.append(pl.state.spool)
    wa, w, z = 2 * math.pi * 400.0, 2 * math.pi * p.valve_frequency, p.valve_damping
    sys = signal.lti([wa * w * w], np.polymul([1, wa], [1, 2 * z * w, w * w]))
    t = T * np.arange(1, 41)
    _, want = signal.step(sys, T=np.concatenate([[0.0], t]))
    assert np.abs(np.array(got) - 0.01 * want[1:]).max() < 1e-9
    # and slower than the spool alone: at 1 ms the lag costs opening
    alone = Plant(PlantParams(), T)
    alone.advance(0.01)
    alone.advance(0.01)
    assert got[1] < alone.state.spool


def _no_load_speed(p, current, n=200):
    """The mean speed [m/s] over n periods after n to settle (the hydraulic mode's ringing,
    lightly damped, averages out over its ~20 cycles)."""
    pl = Plant(p, T)
    for _ in range(n):
        pl.advance(current)
    x0 = pl.state.x
    for _ in range(n):
        pl.advance(current)
    return (pl.state.x - x0) / (n * T)


def test_overlap_passes_no_flow_inside_the_dead_band_and_the_excess_beyond_it():
    p = dataclasses.replace(PlantParams(), spool_overlap=0.04, C_L=0.0)       # 2 mA of 50
    lap = 0.04 * p.rated_current
    still, held = Plant(p, T), Plant(p, T)
    for _ in range(200):
        still.advance(0.0)
        held.advance(0.9 * lap)
    assert held.state.as_tuple()[:4] == still.state.as_tuple()[:4]      # no flow at all
    # beyond it the valve passes the excess: the no-load speed doubles with the excess
    # (gravity's and friction's pressure drop alike in both; 2 % for the friction's speed share)
    one, two = _no_load_speed(p, lap + 0.002, 100), _no_load_speed(p, lap + 0.004, 100)
    assert 1.96 < two / one < 2.04


def test_the_flow_gain_differs_by_direction_as_set():
    """With the viscous friction and the cross-chamber leakage off, the steady no-load speed is C_v·opening·sqrt(dp)/A at a
    pressure split set by the load alone, so it scales with the direction's flow gain: extending
    by 1 + a, retracting by 1 - a (RK4's error far below the 0.1 % asked)."""
    base = dataclasses.replace(PlantParams(), sigma_v=0.0, C_L=0.0)
    a = 0.12
    skew = dataclasses.replace(base, flow_gain_asymmetry=a)
    for i, factor in ((0.01, 1 + a), (-0.01, 1 - a)):
        ratio = _no_load_speed(skew, i) / _no_load_speed(base, i)
        assert ratio == pytest.approx(factor, rel=1e-3)


def test_entrained_air_softens_the_oil_as_the_mixture_does():
    """beta_eff of oil (of constant bulk modulus: V ∝ exp(-p/beta)) with a volume fraction eps
    of air at atmospheric pressure (isothermal gas, pV constant), from the mixture's volume V(p)
    by a central difference: -V/(dV/dp). The plant's closed form is first order in eps: the
    tolerance is 2·eps."""
    beta, eps, p_atm = 1.0e9, 0.02, 101325.0
    for p_abs in (0.5e6, 2e6, 10e6, 20e6):
        def volume(pa):
            return (1 - eps) * math.exp(-(pa - p_atm) / beta) + eps * p_atm / pa
        d = 1.0
        slope = (volume(p_abs + d) - volume(p_abs - d)) / (2 * d)
        want = -volume(p_abs) / slope / beta
        got = air_softening(p_abs - p_atm, beta * eps * p_atm, p_atm)
        assert got == pytest.approx(want, rel=2 * eps), p_abs
    # at the rig's mid pressure a per cent of air costs little; near the return it dominates
    assert air_softening(10e6, beta * 0.01 * p_atm, p_atm) > 0.98
    assert air_softening(0.4e6, beta * 0.01 * p_atm, p_atm) < 0.25


def test_external_leakage_drains_a_closed_actuator():
    """With the valve closed and no cross-chamber leakage, the chambers lose oil only to the
    drain: d(p_b·V_b)/dt ≈ -beta·C_e·p_b at rest. The plant at rest loses pressure at that rate
    (1 % over 20 ms: the piston's slow sag under gravity moves the volumes a little)."""
    ce = 1e-14
    p = dataclasses.replace(PlantParams(), C_L=0.0, external_leakage=ce)
    pl = Plant(p, T)
    pb0 = pl.state.p_b
    for _ in range(40):
        pl.advance(0.0)
    rate = (pl.state.p_b - pb0) / (40 * T)
    want = -p.beta_e * ce * pb0 / p.V_b
    assert rate == pytest.approx(want, rel=0.01)


def test_the_stribeck_exponent_changes_the_curve_not_its_ends():
    """exponent 1: exp(-|v|/v_s); the same breakaway F_s at rest and F_c + sigma_v·v far above v_s."""
    from ehcascade_ros.core.plant import Rhs
    p2 = PlantParams()
    p1 = dataclasses.replace(p2, stribeck_exponent=1.0)
    st = equilibrium_state(p2)

    def friction(p, v):     # from dv: m·dv = F_p - F_f - m·g
        dv = Rhs(p)(0.0, v, st.p_b, st.p_t, 0.0)[1]
        return p.A_b * st.p_b - p.A_t * st.p_t - p.m_p * p.g - p.m_p * dv
    v = 2 * p2.v_s
    want1 = ((p2.F_c + (p2.F_s - p2.F_c) * math.exp(-2.0)) * math.tanh(v / 2e-3)
             + p2.sigma_v * v)
    assert friction(p1, v) == pytest.approx(want1, rel=1e-9)
    assert friction(p1, v) > friction(p2, v)        # the slower decay keeps more of the hump
    assert friction(p1, 1.0) == pytest.approx(friction(p2, 1.0), rel=1e-9)


def test_the_structural_spread_is_each_deviation_then_all_together():
    """Seeded, rig i independent of n; the single-deviation rigs differ from the base only in
    their deviation's parameters; the combined draws inside their stated ranges, wider than the
    adaptive laws' friction projection bounds; every rig a valid plant."""
    from ehcascade_ros.core import montecarlo as mc
    base = PlantParams()
    rigs = mc.spread('structural', 60, 4)
    assert rigs[:30] == mc.spread('structural', 30, 4)
    assert rigs != mc.spread('structural', 60, 5)
    singles = list(mc.STRUCTURAL_DEVIATIONS.items())
    for (name, dev), rig in zip(singles, rigs):
        changed = {k for k in mc.STRUCTURAL_KEYS if rig[k] != getattr(base, k)}
        assert changed == set(dev), name
        assert mc.structural_label(singles.index((name, dev))) == name
    scales = []
    for rig in rigs[len(singles):]:
        assert set(rig) == set(mc.STRUCTURAL_KEYS)
        for k, (kind, lo, hi) in mc.STRUCTURAL_RANGES.items():
            if k == 'friction':
                f = rig['F_c'] / base.F_c
                assert rig['F_s'] / base.F_s == pytest.approx(f)
                assert lo <= f <= hi
                scales.append(f)
            elif kind in ('x', 'log'):
                assert lo <= rig[k] / getattr(base, k) <= hi, k
            else:
                assert lo <= rig[k] <= hi, k
        dataclasses.replace(base, **rig).validate()
    # wider than adaptive_robust's projection bounds of the friction scale (0.4..2.2)
    assert min(scales) < 0.4 and max(scales) > 2.2
