"""The PIDF baseline follows its stated tuning rule and works."""

import math

import numpy as np
import pytest

from ehcascade_ros.core.pidf import Pidf, PidfParams, _loop_response, tune_pidf
from ehcascade_ros.core.reference import RefSample
from ehcascade_ros.core.rig import PlantParams
from ehcascade_ros.core.runner import run_scenario
from ehcascade_ros.core.spec import infos

from helpers import scenario


def test_tuning_rule_meets_its_targets():
    m = PlantParams()
    tu = tune_pidf(m, 2000.0)
    # gain margin: |L| = 1/GM where the loop phase crosses -180 deg
    w = np.logspace(1, math.log10(math.pi * 2000.0), 20000)
    L = tu.P * _loop_response(m, tu.k_dp, 1 / 2000.0, w)
    ph = np.unwrap(np.angle(L))
    i = np.nonzero(ph <= -math.pi)[0][0]
    assert 1 / abs(L[i]) == pytest.approx(2.0, rel=0.01)
    assert tu.phase_margin_deg > 30.0
    # the delta-P gain damps the hydraulic mode to about the target (Merritt's formula is a
    # first-order estimate: the exact eigenvalues of the ideal-valve model give 0.48 for 0.5)
    Kq = m.C_v * math.sqrt((m.p_S - m.p_R) / 2)
    Ch = m.beta_e * (1 / m.V_b + 1 / m.V_t)
    M = np.array([[0, 1, 0], [0, -m.sigma_v / m.m_p, m.A_b / m.m_p],
                  [0, -Ch * m.A_b, -Ch * (m.C_L + Kq * tu.k_dp)]])
    pair = [e for e in np.linalg.eigvals(M) if e.imag > 0][0]
    assert -pair.real / abs(pair) == pytest.approx(0.5, rel=0.05)
    assert tu.F == pytest.approx(m.A_b / Kq)
    assert tu.I == pytest.approx(tu.P * tu.crossover / 10)


def _sampled_loop_spectral_radius(m: PlantParams, P: float, k_dp: float, T: float) -> float:
    """Spectral radius of the sampled position loop u_k = P (r - x_k) through a zero-order hold,
    the rig linearized at mid-stroke [spool, spool', x, v, p_L] (valve 2nd order, ΔP feedback on
    the spool input, chamber compressibility, viscous friction, leakage), discretized exactly
    (matrix exponential of the augmented system): no frequency sweep, no half-sample
    approximation of the hold, nothing of the tuning rule's code."""
    from scipy.linalg import expm
    wv = 2 * math.pi * m.valve_frequency
    Kq = m.C_v * math.sqrt((m.p_S - m.p_R) / 2)          # flow gain at mid-stroke [m³/(s·A)]
    Ap = (m.A_b + m.A_t) / 2
    Ch = m.beta_e * (1 / m.V_b + 1 / m.V_t)              # pressure stiffness [Pa/m³]
    A = np.array([[0, 1, 0, 0, 0],
                  [-wv**2, -2 * m.valve_damping * wv, 0, 0, -wv**2 * k_dp],
                  [0, 0, 0, 1, 0],
                  [0, 0, 0, -m.sigma_v / m.m_p, Ap / m.m_p],
                  [Ch * Kq, 0, 0, -Ch * Ap, -Ch * m.C_L]])
    B = np.array([0, wv**2, 0, 0, 0])
    aug = np.zeros((6, 6))
    aug[:5, :5], aug[:5, 5] = A * T, B * T
    E = expm(aug)
    Phi, Gam = E[:5, :5], E[:5, 5]
    closed = Phi - np.outer(Gam, P * np.eye(5)[2])
    return max(abs(np.linalg.eigvals(closed)))


def test_the_gain_margin_holds_in_a_sampled_closed_loop():
    """Independent of the rule's frequency response: the sampled loop with the rule's P is stable,
    and it turns unstable at 2·P, the gain margin the rule aims at. Tolerance 2 %: the rule models
    the hold as a half-sample delay, e^(-jωT/2), whose missing sinc(ωT/2) magnitude is ~2 % at the
    phase crossover (a few hundred Hz at T = 0.5 ms; 0.6 % measured)."""
    m = PlantParams()
    T = 1 / 2000.0
    tu = tune_pidf(m, 2000.0)
    assert _sampled_loop_spectral_radius(m, tu.P, tu.k_dp, T) < 1.0
    lo, hi = 1.0, 4.0                 # bisect the gain factor at which the loop loses stability
    assert _sampled_loop_spectral_radius(m, hi * tu.P, tu.k_dp, T) > 1.0
    for _ in range(40):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if _sampled_loop_spectral_radius(m, mid * tu.P, tu.k_dp, T) < 1 \
            else (lo, mid)
    assert lo == pytest.approx(2.0, rel=0.02)


def test_defaults_are_the_tuning_rule_for_the_default_rig():
    tu = tune_pidf(PlantParams(), 2000.0)
    d = {i.name: i.default for i in infos(PidfParams)}
    assert d['pidf_P'] == pytest.approx(tu.P, rel=1e-4)
    assert d['pidf_I'] == pytest.approx(tu.I, rel=1e-4)
    assert d['pidf_k_dp'] == pytest.approx(tu.k_dp, rel=1e-3)
    assert all(isinstance(v, float) for v in d.values())


def test_pidf_tracks_the_nominal_scenario_and_the_integrator_does_not_wind_up():
    r = run_scenario(scenario('nominal', 'pidf'))
    assert r.metrics['max_error_pct'] < 5.0
    assert r.metrics['current_limit_hits'] == 0
    pid = Pidf(PidfParams(), 1 / 2000.0)
    for _ in range(2000):                          # 1 s of a 10 cm error: saturated throughout
        out = pid.update(RefSample(0.1, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
    assert out.limited and out.current == PidfParams().rated_current
    assert pid.integral == 0.0                       # frozen while the output is clipped
    out = pid.update(RefSample(0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0)    # error gone
    assert not out.limited and out.current == 0.0    # leaves the limit at once: no windup
