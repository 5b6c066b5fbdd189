"""The fixed command delay and the latency-aware cascade (core, no ROS): core/predictor.py, the
runner's delay line, and the closed-loop figures the predictor is for."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import dataclasses

from ehcascade_ros.core.force_loop import ForceLoop, spool_model_transition
from ehcascade_ros.core.plant import Plant, PlantState
from ehcascade_ros.core.predictor import predict_coupled
from ehcascade_ros.core.runner import run_scenario

from helpers import delay_file, scenario


def test_the_runner_applies_the_answer_to_sample_k_at_tick_k_plus_d(tmp_path):
    """The delay line: the plant holds 0 A for the first d periods, then the answers in order. The
    plant is re-simulated here from the runner's recorded answers, shifted by d: the trajectory is
    the runner's bit for bit (and differs from the unshifted one)."""
    d = 3
    sc = scenario('nominal', 'robust', extra=[delay_file(tmp_path, d)])
    r = run_scenario(sc, steps=600)
    T = 1.0 / sc.common.control_rate
    answers = r.series['current']

    def replay(shift):
        plant, xs = Plant(sc.plant, T), []
        for k in range(len(answers)):
            xs.append(plant.state.x)
            plant.advance(answers[k - shift] if k >= shift else 0.0)
        return np.array(xs)
    assert np.array_equal(replay(d), r.series['x'])
    assert not np.array_equal(replay(0), r.series['x'])


def test_the_force_loop_knows_the_commands_in_flight():
    """At every sample the force loop's in-flight commands are its last md + d answers, oldest
    first, 0 A before it has answered that many: what acts from the readings' instant (md periods
    back) to the one its next command acts at (d periods on)."""
    sc = scenario('nominal', 'robust')
    fl = ForceLoop(sc.force, 5e-4, command_delay=2, measurement_delay=1)
    sent = []
    for k in range(10):
        expect = ([0.0] * 3 + sent)[-3:]
        assert list(fl.in_flight) == expect
        out = fl.step(0.0, 0.0, 0.0, 0.0, 11e6, 10.5e6, 1000.0 * k, 0.0)
        sent.append(out.current)


def _coupled_reference(f, m_p, x, v, a0, a1, pL, s, sd, cmds, T):
    """(1), (P1)-(P3) by scipy's solve_ivp at rtol 1e-11, written here from eqs (3)-(4) and the
    spool's second-order lag: the state [x, v, p_L, spool, spool'] after the commands."""
    wv = 2 * math.pi * f.valve_frequency
    H = T * len(cmds)
    y = [x, v, pL, s, sd]
    for j, i in enumerate(cmds):
        sgn = -1.0 if i < 0 else 1.0

        def rhs(t, y, i=i, sgn=sgn):
            xx, vv, p, sp, spd = y
            A, Vb, Vt = f.A_p, f.V_b + f.A_p * xx, f.V_t - f.A_p * xx
            dp = (-f.beta_e * vv * (A / Vb + A / Vt) - f.beta_e * f.C_L * p * (1 / Vb + 1 / Vt)
                  + f.beta_e * f.C_v * math.sqrt((f.p_S - f.p_R) / 2)
                  * math.sqrt(max(0.0, 1 - p * sgn / (f.p_S - f.p_R))) * (1 / Vb + 1 / Vt) * sp)
            acc = a0 + (a1 - a0) * t / H + A / m_p * (p - pL)
            return [vv, acc, dp, spd, wv * wv * (i - sp) - 2 * f.valve_damping * wv * spd]
        y = solve_ivp(rhs, (j * T, (j + 1) * T), y, rtol=1e-11, atol=1e-12).y[:, -1]
    return y


def test_the_coupled_prediction_integrates_its_equations():
    """predict_coupled is (1), (P1)-(P3) with each command held a period: against solve_ivp on
    the same equations (rtol 1e-11), for random states and 1-5 commands. It is RK4 (the spool
    exact): its error falls with the fourth power of the step, so from 1 to 4 steps a period
    by 4^4 = 256 (more than 64 asked: order 3 at least), and at 16 steps a period it is below
    1 Pa. At one step of 0.5 ms (the default at 2 kHz) it is below 10 kPa (5 N of pressure
    force), measured up to 8 kPa: the oil column's mode at ~920 rad/s, ω·h = 0.46."""
    sc = scenario('nominal', 'robust')
    f = sc.force
    rng = np.random.default_rng(7)
    T = 5e-4
    kw = dict(beta_e=f.beta_e, C_v=f.C_v, C_L=f.C_L, p_S=f.p_S, p_R=f.p_R, A_p=f.A_p, V_b=f.V_b,
              V_t=f.V_t)
    for trial in range(20):
        n = int(rng.integers(1, 6))
        cmds = list(rng.uniform(-0.02, 0.02, n))
        x, v = rng.uniform(-0.02, 0.02), rng.uniform(-0.4, 0.4)
        a0, a1 = rng.uniform(-50, 50), rng.uniform(-50, 50)
        pL, s, sd = rng.uniform(-5e6, 5e6), rng.uniform(-0.02, 0.02), rng.uniform(-5, 5)
        ref = _coupled_reference(f, f.m_p, x, v, a0, a1, pL, s, sd, cmds, T)
        err = {}
        for steps in (1, 4, 16):
            sp = spool_model_transition(dataclasses.replace(f, prediction_steps=steps), T)
            got = predict_coupled(pL, x, v, a0, a1, f.A_p / f.m_p, cmds, sp, s, sd, T, steps,
                                  **kw)
            err[steps] = (abs(got.p_L - ref[2]), abs(got.v - ref[1]), abs(got.x - ref[0]))
        assert err[1][0] < 1e4 and err[16][0] < 1.0, (trial, err)
        assert err[1][0] > 64 * err[4][0], (trial, err)
        assert err[16][1] < 1e-7 and err[16][2] < 1e-10, (trial, err)
    sp = spool_model_transition(f, T)
    assert predict_coupled(pL, x, v, a0, a1, f.A_p / f.m_p, [], sp, s, sd, T, 1, **kw) == \
        (x, v, pL)                                                   # no latency: nothing


def test_the_prediction_is_the_plant_over_the_latency_when_the_model_is(tmp_path):
    """From states of a closed-loop run with 3 periods of latency (2 of command delay, 1 of
    acquisition), the plant without friction (so the motion model (P1)-(P2) is exact) is
    integrated finely over them (50 sub-periods each) with the same commands and its spool, and
    compared with the prediction. What is left is the load-pressure model (eq 1: a symmetric
    valve on the manifold p_b + p_t = p_S + p_R) against the plant's two chambers, measured by
    the equations solved exactly (solve_ivp), and RK4 at one step a period (< 1e4 Pa, above):
    that model error must be a small part of the pressure's change, and the prediction at least
    ten times closer to the truth than holding the reading."""
    d, M = 2, 50
    no_friction = ('plant:\n  ros__parameters:\n    F_c: 0.0\n    F_s: 0.0\n    sigma_v: 0.0\n'
                   'position_loop:\n  ros__parameters:\n    F_c: 0.0\n    F_s: 0.0\n'
                   '    sigma_v: 0.0\n')
    sc = scenario('nominal', 'robust', extra=[delay_file(tmp_path, d, extra=no_friction)])
    s = run_scenario(sc).series
    T = 1.0 / sc.common.control_rate
    L = d + sc.sensors.measurement_delay
    f, pl = sc.force, sc.plant
    kw = dict(beta_e=f.beta_e, C_v=f.C_v, C_L=f.C_L, p_S=f.p_S, p_R=f.p_R, A_p=f.A_p, V_b=f.V_b,
              V_t=f.V_t)
    sp = spool_model_transition(f, T)
    ratios, model_errors = [], []
    for k in range(400, len(s['t']) - L, 23):
        x0, v0, pb, pt, s0 = s['x'][k], s['v'][k], s['p_b'][k], s['p_t'][k], s['spool'][k]
        cmds = list(s['current'][k - d:k - d + L]) if k >= d else []
        # the spool's rate at sample k, from the fine plant one step back (the series has none)
        fine = Plant(pl, T / M, state=PlantState(x0, v0, pb, pt, s0, 0.0))
        a0 = (pl.A_b * pb - pl.A_t * pt - pl.m_p * pl.g) / pl.m_p
        traj = []
        for i in cmds:
            for _ in range(M):
                fine.advance(i)
                traj.append((fine.state.x, fine.state.v, fine.state.p_b - fine.state.p_t))
        got = predict_coupled(pb - pt, x0, v0, a0, a0, f.A_p / f.m_p, cmds, sp, s0, 0.0, T, 1,
                              **kw)
        x_end, v_end, p_end = traj[-1]
        # eq (1) along the plant's own motion and spool: the load-pressure model's part
        model = _coupled_reference(f, pl.m_p, x0, v0, a0, a0, pb - pt, s0, 0.0, cmds, T)
        mismatch = abs(model[2] - p_end)
        assert abs(got.p_L - model[2]) < 1e4, k
        model_errors.append(mismatch / abs(p_end - (pb - pt)))
        ratios.append(abs(got.p_L - p_end) / abs((pb - pt) - p_end))
    assert np.median(model_errors) < 0.05 and np.median(ratios) < 0.1


@pytest.mark.parametrize('name', ['nominal', 'cv_friction', 'supply_valve'])
def test_predictor_keeps_the_robust_cascade_near_its_undelayed_error(tmp_path, name):
    """On the measured sensors (one period of acquisition delay) with gains designed for the
    latency: max error at a command delay d = 1, 2, 3 within 2.0x, 2.5x, 3.0x of d = 0; without
    the prediction the one period of acquisition delay alone multiplies it by more than 1.2
    (measured: 4.6x nominal, 3.7x cv_friction, 1.3x supply_valve, where the valve error the
    robust law does not adapt dominates)."""
    base = run_scenario(scenario(name, 'robust')).metrics['max_error_mm']
    for d, bound in ((1, 2.0), (2, 2.5), (3, 3.0)):
        m = run_scenario(scenario(name, 'robust', extra=[delay_file(tmp_path, d)])).metrics
        assert m['interlock'] is None and m['max_error_mm'] <= bound * base, (d, m, base)
    m = run_scenario(scenario(name, 'robust', extra=[delay_file(tmp_path, 0, False)])).metrics
    assert m["max_error_mm"] > 1.2 * base


def test_at_zero_latency_predict_changes_nothing(tmp_path):
    """No latency (no command delay, readings without delay: the ideal sensors): the laws are the
    paper's whether predict is on or off, bit for bit."""
    on = run_scenario(scenario('cv_friction', 'robust', extra=[delay_file(tmp_path, 0)],
                               ideal=True))
    off = run_scenario(scenario('cv_friction', 'robust', extra=[delay_file(tmp_path, 0, False)],
                                ideal=True))
    for key in ('x', 'current', 'F_pd', 'S'):
        assert np.array_equal(on.series[key], off.series[key])
