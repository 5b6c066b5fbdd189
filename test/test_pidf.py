"""The PIDF baseline follows its stated tuning rule and works."""

import math

import numpy as np
import pytest

from ehcascade_ros.core.pidf import Pidf, PidfParams, tune_pidf
from ehcascade_ros.core.reference import RefSample
from ehcascade_ros.core.rig import PlantParams
from ehcascade_ros.core.runner import run_scenario
from ehcascade_ros.core.sensors import filter_coefficient
from ehcascade_ros.core.spec import infos

from helpers import scenario


def _sampled_loop_radius(m: PlantParams, P: float, k_dp: float, T: float, md: int, d: int,
                         f_filter: float, dp_highpass: float = 1.0) -> float:
    """Spectral radius of the sampled PIDF loop u_k = -P·x̃_k - k_dp·HP(p̃_L)_k (r = 0; the
    integral left out as the rule's gain margin does), x̃, p̃_L the readings: the truth through a
    first-order filter at the samples then ``md`` periods of FIFO, as core.sensors has them; the
    command acting ``d`` periods later through a zero-order hold. The rig linearized at mid-stroke
    [spool, spool', x, v, p_L] (valve 2nd order, chamber compressibility, viscous friction,
    leakage), discretized exactly (matrix exponential of the augmented system); the whole loop
    one state matrix, eigenvalues: no frequency sweep and nothing of the tuning rule's code."""
    from scipy.linalg import expm
    wv = 2 * math.pi * m.valve_frequency
    Kq = m.C_v * math.sqrt((m.p_S - m.p_R) / 2)          # flow gain at mid-stroke [m³/(s·A)]
    Ap = (m.A_b + m.A_t) / 2
    Ch = m.beta_e * (1 / m.V_b + 1 / m.V_t)              # pressure stiffness [Pa/m³]
    A = np.array([[0, 1, 0, 0, 0],
                  [-wv**2, -2 * m.valve_damping * wv, 0, 0, 0],
                  [0, 0, 0, 1, 0],
                  [0, 0, 0, -m.sigma_v / m.m_p, Ap / m.m_p],
                  [Ch * Kq, 0, 0, -Ch * Ap, -Ch * m.C_L]])
    B = np.array([0, wv**2, 0, 0, 0])
    aug = np.zeros((6, 6))
    aug[:5, :5], aug[:5, 5] = A * T, B * T
    E = expm(aug)
    Phi, Gam = E[:5, :5], E[:5, 5]
    al = filter_coefficient(f_filter, T)
    a = math.exp(-2 * math.pi * dp_highpass * T)
    # state: plant 5 | filtered x, p_L at k | FIFO of md older (x, p) pairs | hp, previous p̃_L |
    # the d commands in flight, oldest first
    nx = 5 + 2 + 2 * md + 2 + d
    M = np.zeros((nx, nx))
    iyx, iyp = 5, 6
    fifo = [(7 + 2 * j, 8 + 2 * j) for j in range(md)]       # j = 0: the newest
    ihp, iprev = 7 + 2 * md, 8 + 2 * md
    ifl = [9 + 2 * md + j for j in range(d)]
    # the readings the controller sees at sample k: the oldest of the FIFO (the filter if md = 0)
    rx, rp = (fifo[-1] if md else (iyx, iyp))
    # this sample's command as a row vector over the state at sample k (before the update):
    # hp_k = a·(hp_{k-1} + p̃_k - p̃_{k-1})
    hp_row = np.zeros(nx)
    hp_row[ihp], hp_row[rp], hp_row[iprev] = a, a, -a
    u_row = -P * np.eye(nx)[rx] - k_dp * hp_row
    applied = np.eye(nx)[ifl[0]] if d else u_row       # what acts over the period
    M[:5] = np.hstack([Phi, np.zeros((5, nx - 5))]) + np.outer(Gam, applied)
    # the filters at k+1 read the plant at k+1
    M[iyx] = (1 - al) * np.eye(nx)[iyx] + al * M[2]
    M[iyp] = (1 - al) * np.eye(nx)[iyp] + al * M[4]
    for j, (jx, jp) in enumerate(fifo):           # shift: the newest takes the filter's value
        src = (iyx, iyp) if j == 0 else fifo[j - 1]
        M[jx, src[0]] = 1.0
        M[jp, src[1]] = 1.0
    M[ihp] = hp_row
    M[iprev, rp] = 1.0
    for j, i in enumerate(ifl):
        if j + 1 < d:
            M[i, ifl[j + 1]] = 1.0
        else:
            M[i] = u_row
    if P == 0.0:
        # the ΔP loop alone: the position (an integrator nothing feeds back) and its readings
        # leave the loop, their eigenvalue 1 with them
        keep = [i for i in range(nx) if i not in [2, iyx] + [jx for jx, _ in fifo]]
        M = M[np.ix_(keep, keep)]
    return max(abs(np.linalg.eigvals(M)))


def _margin(m, tu, T, md, d, f_filter, scale_dp=False) -> float:
    """The factor on P (or on k_dp) at which the sampled loop loses stability (bisection)."""
    def radius(c):
        return _sampled_loop_radius(m, 0.0 if scale_dp else c * tu.P,
                                    c * tu.k_dp if scale_dp else tu.k_dp, T, md, d, f_filter)
    lo, hi = 1.0, 6.0
    assert radius(1.0) < 1.0
    if radius(hi) < 1.0:
        return hi
    for _ in range(40):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if radius(mid) < 1 else (lo, mid)
    return lo


@pytest.mark.parametrize('rate,md,d', [(2000.0, 0, 0), (2000.0, 1, 0), (1000.0, 1, 2),
                                       (500.0, 1, 1), (125.0, 0, 0), (125.0, 1, 0)])
def test_the_gain_margin_holds_in_the_sampled_closed_loop_with_its_latency(rate, md, d):
    """The rule's P, at the rate, with md + d periods of latency and 1 kHz transducer filters, is
    stable in the sampled loop and turns unstable at 2·P, the gain margin it aims at; and the ΔP
    loop it chose is stable on its own with the same margin on k_dp. Tolerance 2 %: the rule sweeps
    4000 log-spaced frequencies (its crossover lands within 0.2 % of the true one) and the
    integral term, which the margin leaves out, is not in this loop either. (At 125 Hz with
    little latency the phase reaches -180 deg only at the Nyquist frequency, where the margin is
    then taken.)"""
    m = PlantParams()
    T = 1 / rate
    tu = tune_pidf(m, rate, latency=md + d, lvdt_filter_frequency=1000.0,
                   pressure_filter_frequency=1000.0)
    assert _margin(m, tu, T, md, d, 1000.0) == pytest.approx(2.0, rel=0.02)
    if tu.k_dp > 0.0:
        assert _margin(m, tu, T, md, d, 1000.0, scale_dp=True) >= 2.0 * 0.98
    assert tu.phase_margin_deg > 30.0
    assert tu.F == pytest.approx(m.A_b / (m.C_v * math.sqrt((m.p_S - m.p_R) / 2)))
    assert tu.I == pytest.approx(tu.P * tu.crossover / 10)


def test_latency_lowers_the_gain_and_the_delta_p_gain_stays_below_its_damping_target():
    """More latency, less loop gain (the rule's P falls with the delay at every rate); the ΔP gain
    is never above the one that damps the undelayed hydraulic mode to 0.5 (the rule's cap)."""
    m = PlantParams()
    for rate in (500.0, 1000.0, 2000.0, 4000.0):
        Ps = [tune_pidf(m, rate, latency=L, lvdt_filter_frequency=1000.0,
                        pressure_filter_frequency=1000.0) for L in (1, 2, 3)]
        assert Ps[0].P > Ps[1].P > Ps[2].P
        assert all(0.0 <= t.k_dp and t.zeta_h <= 0.5 + 1e-9 for t in Ps)


def test_defaults_are_the_tuning_rule_for_the_default_rig():
    """The parameters' defaults: the rule at 2 kHz with the default chain's one period of
    acquisition delay and its 1 kHz filters."""
    tu = tune_pidf(PlantParams(), 2000.0, latency=1, lvdt_filter_frequency=1000.0,
                   pressure_filter_frequency=1000.0)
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
