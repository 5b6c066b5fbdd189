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
