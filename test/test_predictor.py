"""The fixed command delay and the latency-aware cascade (core, no ROS): core/predictor.py, the
runner's delay line, and the closed-loop figures the predictor is for."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ehcascade_ros.core.force_loop import ForceLoop
from ehcascade_ros.core.friction import friction_force
from ehcascade_ros.core.hydraulics import f_pL, g_pL
from ehcascade_ros.core.plant import Plant, PlantState
from ehcascade_ros.core.position_loop import model_acceleration
from ehcascade_ros.core.predictor import predict_load_pressure, predict_motion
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
    """At every sample the force loop's in-flight commands are its last d answers, oldest first,
    0 A before it has answered d samples: what the plant will apply over the next d periods."""
    sc = scenario('nominal', 'robust')
    fl = ForceLoop(sc.force, sc.force_velocity, 5e-4, command_delay=3)
    sent = []
    for k in range(10):
        expect = ([0.0] * 3 + sent)[-3:]
        assert list(fl.in_flight) == expect
        out, _ = fl.step(0.0, 0.0, 11e6, 10.5e6, 1000.0 * k, 0.0, accel=0.0)
        sent.append(out.current)


def test_load_pressure_prediction_integrates_eq1_along_the_predicted_motion():
    """predict_load_pressure is eq (1) along (P1)-(P2) with each command held a period: against
    scipy's solve_ivp at rtol 1e-11 on the same equation, written here from eqs (3)-(4). RK4 with
    one step of 0.5 ms has a local error ~ (h·lambda)^5/120 of the pressure change; the largest
    rate here (lambda ~ ĝ_pL·|i|/p_S ~ 1e3 1/s) makes that < 1e-6 of the change, so 1e-4 of the
    change is a bound with room; 16 steps a period must agree to 1e-8 of it."""
    sc = scenario('nominal', 'robust')
    p = sc.force
    rng = np.random.default_rng(7)
    T = 5e-4
    for trial in range(20):
        d = int(rng.integers(1, 6))
        cmds = list(rng.uniform(-0.02, 0.02, d))
        x, v, a = rng.uniform(-0.02, 0.02), rng.uniform(-0.4, 0.4), rng.uniform(-50, 50)
        pL = rng.uniform(-5e6, 5e6)
        kw = dict(beta_e=p.beta_e, C_v=p.C_v, C_L=p.C_L, p_S=p.p_S, p_R=p.p_R, A_p=p.A_p,
                  V_b=p.V_b, V_t=p.V_t)
        ref = pL
        for j, i in enumerate(cmds):
            sgn = -1.0 if i < 0 else 1.0

            def rhs(t, y, i=i, sgn=sgn):
                xx, vv = x + v * t + 0.5 * a * t * t, v + a * t
                A, Vb, Vt = p.A_p, p.V_b + p.A_p * xx, p.V_t - p.A_p * xx
                dp = (-p.beta_e * vv * (A / Vb + A / Vt) - p.beta_e * p.C_L * y[0] * (1 / Vb + 1 / Vt)
                      + p.beta_e * p.C_v * math.sqrt((p.p_S - p.p_R) / 2)
                      * math.sqrt(max(0.0, 1 - y[0] * sgn / (p.p_S - p.p_R))) * (1 / Vb + 1 / Vt) * i)
                return [dp]
            ref = solve_ivp(rhs, (j * T, (j + 1) * T), [ref], rtol=1e-11, atol=1e-6).y[0, -1]
        change = abs(ref - pL)
        one = predict_load_pressure(pL, x, v, a, cmds, T, 1, **kw)
        many = predict_load_pressure(pL, x, v, a, cmds, T, 16, **kw)
        assert abs(one - ref) <= 1e-4 * change, (trial, one, ref, change)
        assert abs(many - ref) <= 1e-8 * change + 1e-3, (trial, many, ref, change)
        assert predict_load_pressure(pL, x, v, a, [], T, 1, **kw) == pL       # d = 0: nothing


def test_prediction_against_the_plant_over_the_delay(tmp_path):
    """From states of a closed-loop run at d = 3, the plant is integrated over the 3 periods with
    the same 3 commands (finely, 50 sub-periods each) and compared with the prediction. The model
    is the plant's truth here (ideal valve), so what is left is
    - the motion: (P1)-(P2) neglect the jerk; Taylor's remainder bounds their error by
      max|jerk|·H³/6 and max|jerk|·H²/2, the jerk taken from the plant's own fine trajectory;
    - p_L: eq (1) along the predicted motion instead of the true one. Its velocity term
      beta_e·A_p·(1/V_b' + 1/V_t') times the velocity error, integrated, bounds that part; what
      remains is the load-pressure model against the plant's two chambers (the model mismatch),
      measured here by integrating eq (1) along the plant's true motion. The prediction's error
      must be within the sum, and the prediction must be far closer to the truth than the
      measured state that a loop without prediction would use."""
    d, M = 3, 50
    sc = scenario('nominal', 'robust', extra=[delay_file(
        tmp_path, d, extra='plant:\n  ros__parameters:\n    valve_dynamics: ideal\n')])
    s = run_scenario(sc).series
    T = 1.0 / sc.common.control_rate
    H = d * T
    f, pl = sc.force, sc.plant
    fr = (pl.F_c, pl.F_s, pl.v_s, pl.sigma_v, pl.friction_smoothing_velocity)
    kw = dict(beta_e=f.beta_e, C_v=f.C_v, C_L=f.C_L, p_S=f.p_S, p_R=f.p_R, A_p=f.A_p, V_b=f.V_b,
              V_t=f.V_t)
    ratios_p, ratios_x = [], []
    for k in range(400, len(s['t']) - d, 23):
        x0, v0, pb, pt = s['x'][k], s['v'][k], s['p_b'][k], s['p_t'][k]
        pL0 = pb - pt
        cmds = list(s['current'][k - d:k])
        fine = Plant(pl, T / M, state=PlantState(x0, v0, pb, pt, cmds[0], 0.0))
        traj = [(x0, v0, pL0)]
        for i in cmds:
            for _ in range(M):
                fine.advance(i)
                st = fine.state
                traj.append((st.x, st.v, st.p_b - st.p_t))
        traj = np.array(traj)
        xs, vs, ps = traj[:, 0], traj[:, 1], traj[:, 2]
        acc = (pl.A_b * ps - np.array([friction_force(v, *fr) for v in vs]) - pl.m_p * pl.g) / pl.m_p
        jerk = np.max(np.abs(np.diff(acc))) / (T / M)
        a0 = model_acceleration(sc.position, x0, v0, pL0)
        assert a0 == pytest.approx(acc[0], rel=1e-9, abs=1e-6)      # the model is the truth here
        x_hat, v_hat = predict_motion(x0, v0, a0, H)
        # 1.1: the jerk is sampled every T/50, and is largest where the friction turns over
        assert abs(x_hat - xs[-1]) <= 1.1 * jerk * H ** 3 / 6 + 1e-12
        assert abs(v_hat - vs[-1]) <= 1.1 * jerk * H ** 2 / 2 + 1e-9
        p_hat = predict_load_pressure(pL0, x0, v0, a0, cmds, T, 1, **kw)
        # eq (1) along the true motion (the same RK4 of eq (1), fine, on the plant's samples)
        p_true_motion = pL0
        h = T / M
        for j, i in enumerate(cmds):
            sgn = -1.0 if i < 0 else 1.0
            for m in range(M):
                n = j * M + m
                xx, vv = 0.5 * (xs[n] + xs[n + 1]), 0.5 * (vs[n] + vs[n + 1])
                p_true_motion += h * (f_pL(xx, vv, p_true_motion, f.beta_e, f.A_p, f.A_p, f.V_b,
                                           f.V_t, f.C_L)
                                      + g_pL(xx, p_true_motion, sgn, f.beta_e, f.C_v, f.p_S, f.p_R,
                                             f.A_p, f.A_p, f.V_b, f.V_t) * i)
        mismatch = abs(p_true_motion - ps[-1])
        t_fine = np.arange(len(vs)) * h
        dv = np.abs(v0 + a0 * t_fine - vs)
        vmin = min(f.V_b - f.A_p * abs(x) for x in xs), min(f.V_t - f.A_p * abs(x) for x in xs)
        coupling = f.beta_e * f.A_p * (1 / vmin[0] + 1 / vmin[1]) * float(np.sum(dv) * h)
        # 1.1 and 2e4 Pa: the midpoint Euler of eq (1) on the fine samples (h = 10 µs) against
        # the plant's RK4, and the leakage and volume terms the velocity bound leaves out
        assert abs(p_hat - ps[-1]) <= 1.1 * (coupling + mismatch) + 2e4, (k, p_hat - ps[-1],
                                                                          coupling, mismatch)
        ratios_p.append(abs(p_hat - ps[-1]) / abs(pL0 - ps[-1]))
        ratios_x.append(abs(x_hat - xs[-1]) / abs(x0 - xs[-1]))
    # against using the measured state: the position error of the prediction is a small part
    # of the distance moved; p_L is predicted several times better than holding it
    assert np.median(ratios_x) < 0.01 and np.median(ratios_p) < 0.5


@pytest.mark.parametrize('name', ['nominal', 'cv_friction', 'supply_valve'])
def test_predictor_keeps_the_robust_cascade_near_its_undelayed_error(tmp_path, name):
    """Issue 11's targets: max error at d = 1, 2, 3 within 2.0x, 2.5x, 3.0x of d = 0; without the
    predictor the same delays multiply it by 4 or more (d = 1) or trip the following-error
    interlock (measured: 0.17 -> 2.0 mm at d = 1 in nominal)."""
    base = run_scenario(scenario(name, 'robust')).metrics['max_error_mm']
    for d, bound in ((1, 2.0), (2, 2.5), (3, 3.0)):
        m = run_scenario(scenario(name, 'robust', extra=[delay_file(tmp_path, d)])).metrics
        assert m['interlock'] is None and m['max_error_mm'] <= bound * base, (d, m, base)
    m = run_scenario(scenario(name, 'robust', extra=[delay_file(tmp_path, 1, False)])).metrics
    assert m['max_error_mm'] > 3.0 * base


def test_at_zero_delay_predict_changes_nothing(tmp_path):
    """d = 0: the laws are the paper's whether predict is on or off, bit for bit."""
    on = run_scenario(scenario('cv_friction', 'robust', extra=[delay_file(tmp_path, 0)]))
    off = run_scenario(scenario('cv_friction', 'robust', extra=[delay_file(tmp_path, 0, False)]))
    for key in ('x', 'current', 'F_pd', 'S'):
        assert np.array_equal(on.series[key], off.series[key])
