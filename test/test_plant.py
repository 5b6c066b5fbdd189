"""The plant core: integrator accuracy, determinism, end stops, physical pressures, limits."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ehcascade_ros.core.friction import friction_force, friction_slope
from ehcascade_ros.core.plant import Plant, Rhs, equilibrium_state
from ehcascade_ros.core.rig import PlantParams
from ehcascade_ros.core.runner import run_scenario

from helpers import scenario

T = 1.0 / 2000.0


def _reference_trajectory(p: PlantParams, currents, T):
    """Tight-tolerance solve_ivp (DOP853, rtol 1e-11) of the same equations, spool included as two
    ODE states (the fixed-step plant propagates the spool exactly instead), period by period with the
    same held currents."""
    rhs = Rhs(p)
    w = 2 * math.pi * p.valve_frequency
    z = p.valve_damping

    def f(t, y, u):
        x, v, pb, pt, s, sd = y
        dx, dv, dpb, dpt = rhs(x, v, pb, pt, s)
        return [dx, dv, dpb, dpt, sd, w * w * (u - s) - 2 * z * w * sd]

    y = list(equilibrium_state(p).as_tuple())
    out = [y]
    for u in currents:
        sol = solve_ivp(f, (0.0, T), y, args=(u,), method='DOP853', rtol=1e-11,
                        atol=[1e-12, 1e-10, 1e-3, 1e-3, 1e-12, 1e-9])
        assert sol.success
        y = sol.y[:, -1]
        out.append(y)
    return np.array(out)


def _fixed_step(p: PlantParams, currents, T):
    pl = Plant(p, T)
    out = [pl.state.as_tuple()]
    for u in currents:
        pl.advance(float(u))
        out.append(pl.state.as_tuple())
    return np.array(out)


@pytest.mark.parametrize('name,controller', [('nominal', 'robust'), ('cv_friction', 'pidf')])
def test_fixed_step_matches_solve_ivp(name, controller):
    """Closed-loop currents of 0.4 s of a scenario, replayed open loop through the default fixed-step
    integrator (4 RK4 steps per 0.5 ms period) and through solve_ivp.

    Tolerances: 0.1 µm in position, 1 kPa in chamber pressure, 1e-4 m/s in velocity. They are two
    orders below what the rig can measure (a 10 µm LVDT resolution class, a 0.1 %-of-21-MPa = 21 kPa
    transducer class), so integration error never shows in a metric; measured errors are ~2 nm and
    ~20 Pa (see the benchmark)."""
    sc = scenario(name, controller)
    res = run_scenario(sc, steps=800)
    currents = res.series['current']
    ref = _reference_trajectory(sc.plant, currents, T)
    fix = _fixed_step(sc.plant, currents, T)
    err = np.abs(fix - ref).max(axis=0)
    assert err[0] < 1e-7, f'position error {err[0]} m'
    assert err[1] < 1e-4, f'velocity error {err[1]} m/s'
    assert max(err[2], err[3]) < 1e3, f'pressure error {err[2:4]} Pa'
    assert err[4] < 1e-9, f'spool error {err[4]} A (exact propagation)'
    # and the error shrinks with the step, as a 4th-order method's should
    coarse = _fixed_step(dataclasses.replace(sc.plant, integration_steps=2), currents, T)
    assert np.abs(coarse[:, 0] - ref[:, 0]).max() > 4 * err[0]


def test_same_inputs_same_outputs_bit_for_bit():
    a = run_scenario(scenario('cv_friction', 'robust'), steps=600).series
    b = run_scenario(scenario('cv_friction', 'robust'), steps=600).series
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=True), k


def test_end_stops_stop_the_piston():
    p = PlantParams()
    pl = Plant(p, T)
    xs, vs = [], []
    for _ in range(800):                     # full current up for 0.4 s: would travel ~0.4 m
        pl.advance(p.rated_current)
        xs.append(pl.state.x)
        vs.append(pl.state.v)
    half = 0.5 * p.stroke
    assert max(xs) <= half
    assert xs[-1] == half and vs[-1] == 0.0
    assert pl.end_stop_hits >= 1
    for _ in range(800):                     # and back down into the lower stop
        pl.advance(-p.rated_current)
    assert pl.state.x == -half and pl.state.v == 0.0


def test_pressures_stay_physical_at_the_stops_and_in_fast_motion():
    """Held at a stop against the supply, a chamber tends to p_S and not beyond (no compression then);
    an abrupt valve closure at speed cavitates a chamber, which is floored at 0 Pa absolute."""
    p = PlantParams()
    pl = Plant(p, T)
    for _ in range(1200):
        pl.advance(p.rated_current)
    assert pl.state.x == 0.5 * p.stroke
    assert pl.state.p_b <= p.p_S * (1 + 1e-9)
    assert pl.state.p_b == pytest.approx(p.p_S, rel=1e-3)
    assert pl.state.p_t >= p.p_R - 1.0
    # piston moving up at 2 m/s (faster than the valve could drive it), valve shut: the bottom
    # chamber expands with no inflow (at 1 m/s the oil spring alone stops it at ~0.2 MPa)
    st = equilibrium_state(p)
    st.v = 2.0
    pl = Plant(p, T, state=st)
    lows = []
    for _ in range(200):
        pl.advance(0.0)
        lows.append(min(pl.state.p_b, pl.state.p_t))
    floor = p.cavitation_pressure - p.p_atm
    assert min(lows) >= floor
    assert min(lows) < p.cavitation_knee_pressure - p.p_atm      # the case did reach the region
    assert max(pl.state.p_b, pl.state.p_t) < 3 * p.p_S            # compression stays finite


def test_current_is_limited_to_rated_and_counted():
    p = PlantParams(valve_dynamics='ideal')
    pl = Plant(p, T)
    pl.advance(10 * p.rated_current)
    assert pl.state.spool == p.rated_current
    assert pl.current_clips == 1
    with pytest.raises(ValueError, match='NaN'):
        pl.advance(math.nan)


def test_load_parameters_are_applied():
    """F_L = F_L0 + k_L·x + c_L·v acts in eq (7): a 1 kN tensile load pulls the piston down, and
    the load's acceleration is -F_L/m_p exactly at the rest state (the plant's right-hand side)."""
    p = PlantParams()
    loaded_p = dataclasses.replace(p, load_force=1000.0)
    free = Plant(p, T)
    loaded = Plant(loaded_p, T)
    for _ in range(40):
        free.advance(0.0)
        loaded.advance(0.0)
    assert loaded.state.x < free.state.x
    st = free.state
    dv_free = Rhs(p)(st.x, st.v, st.p_b, st.p_t, st.spool)[1]
    dv_loaded = Rhs(loaded_p)(st.x, st.v, st.p_b, st.p_t, st.spool)[1]
    assert dv_loaded - dv_free == pytest.approx(-1000.0 / p.m_p, rel=1e-9)   # rounding only


def test_friction_is_smooth_odd_and_its_slope_is_analytic():
    args = (150.0, 200.0, 5e-3, 1000.0, 2e-3)
    vs = np.linspace(-0.05, 0.05, 2001)
    f = np.array([friction_force(v, *args) for v in vs])
    assert np.allclose(f, -f[::-1], atol=1e-12)
    # no jump through v = 0: the steepest slope is F_s/v_smooth = 1e5 N s/m, times the 5e-5 m/s grid
    assert np.max(np.abs(np.diff(f))) <= 1e5 * 5e-5 * 1.02
    for v in (-0.02, -1e-3, 0.0, 4e-4, 7e-3, 0.3):
        h = 1e-7
        num = (friction_force(v + h, *args) - friction_force(v - h, *args)) / (2 * h)
        assert friction_slope(v, *args) == pytest.approx(num, rel=1e-6)
    # Stribeck: breakaway above Coulomb at low speed, Coulomb + viscous at high speed
    assert friction_force(0.01, *args) > 150.0 + 1000 * 0.01
    assert friction_force(0.2, *args) == pytest.approx(150.0 + 200.0, rel=1e-6)


def test_equilibrium_holds_gravity_and_leakage_lets_it_creep():
    """Valve shut at the static equilibrium: without leakage the piston stays put; with the
    cross-chamber leakage it sinks at the rate the leakage flow allows, v = -C_L·p_L/A_p, and
    friction takes part of the weight, so it sinks slower than the weight alone would make it:
    at the steady creep A_p·p_L = m_p·g + F_f(v), solved here for v without the plant."""
    p0 = PlantParams(C_L=0.0)
    pl = Plant(p0, T)
    for _ in range(200):
        pl.advance(0.0)
    assert abs(pl.state.x) < 1e-9
    assert pl.pressure_force() == pytest.approx(p0.m_p * p0.g, rel=1e-6)
    p = PlantParams()
    pl = Plant(p, T)
    for _ in range(400):
        pl.advance(0.0)
    p_L = pl.state.p_b - pl.state.p_t
    # the pressures settle with a time constant of ~9 ms (relative error 4e-3 after 100 periods,
    # x1/270 each 100 more): after 400 periods (0.2 s) the creep is steady to ~1e-9
    assert p.A_b == p.A_t and p.load_force == p.load_stiffness == p.load_damping == 0.0
    A = p.A_b
    assert pl.state.v == pytest.approx(-p.C_L * p_L / A, rel=1e-8)          # leakage = flow
    from scipy.optimize import brentq

    def creep_balance(v):          # v = -C_L·p_L/A with A·p_L = m_p·g + F_f(v)
        return v + p.C_L * (p.m_p * p.g + friction_force(
            v, p.F_c, p.F_s, p.v_s, p.sigma_v, p.friction_smoothing_velocity)) / A**2
    weight_only = -p.C_L * p.m_p * p.g / A**2
    creep = brentq(creep_balance, weight_only, 0.0, xtol=1e-18)
    assert pl.state.v == pytest.approx(creep, rel=1e-8)
    assert pl.pressure_force() == pytest.approx(p.m_p * p.g + friction_force(
        creep, p.F_c, p.F_s, p.v_s, p.sigma_v, p.friction_smoothing_velocity), rel=1e-8)
    assert abs(creep) < 0.95 * abs(weight_only)     # friction's share: 8 % of the weight here
