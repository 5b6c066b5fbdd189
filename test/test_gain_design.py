"""Eq (18) design helper."""


import pytest

from ehcascade_ros.core.force_loop import ForceLoopParams
from ehcascade_ros.core.gain_design import Envelope, Uncertainty, design_sliding_gain

M = ForceLoopParams()


def test_no_uncertainty_needs_only_the_reaching_rate():
    d = design_sliding_gain(M, Uncertainty(0, 0, 0, 0), Envelope(eta=5e3))
    assert d.delta_f == 0.0 and d.delta_g == 1.0
    assert d.K_min == pytest.approx(5e3)


def test_valve_coefficient_uncertainty_gives_the_analytic_delta_g():
    """Only C_v uncertain by ±10 %: ĝ/g = 1/(1 ± 0.1), so delta_g = 1/0.9; f_F does not involve C_v."""
    env = Envelope(max_dF_pd=2e5, eta=1e4)
    d = design_sliding_gain(M, Uncertainty(0, 0.1, 0, 0), env)
    assert d.delta_g == pytest.approx(1 / 0.9, rel=1e-12)
    assert d.delta_f == 0.0
    assert d.K_min == pytest.approx(d.delta_g * 1e4 + (d.delta_g - 1) * d.sup_dFpd_minus_f)


def test_bulk_modulus_uncertainty_enters_delta_f_linearly_in_velocity():
    """f_F is proportional to beta_e: delta_f = 0.3·sup|f̂_F| over the envelope, dominated by the
    velocity term beta_e·A_p·v·(A_p/V_b' + A_p/V_t') at the stroke end."""
    env = Envelope(max_velocity=0.3, max_load_pressure=0.0)
    d = design_sliding_gain(M, Uncertainty(0.3, 0, 0, 0), env)
    x = 0.051
    vb, vt = M.V_b + M.A_p * x, M.V_t - M.A_p * x
    expect = 0.3 * M.beta_e * M.A_p * 0.3 * (M.A_p / vb + M.A_p / vt)
    assert d.delta_f == pytest.approx(expect, rel=1e-12)


def test_more_uncertainty_needs_more_gain():
    small = design_sliding_gain(M, Uncertainty(0.1, 0.05, 0.1, 0.5))
    large = design_sliding_gain(M, Uncertainty(0.3, 0.1, 0.2, 1.0))
    assert large.K_min > small.K_min > 0
    text = large.report(3.0e6)
    assert 'N/s' in text and 'kg*cm/s^3' in text and 'does NOT satisfy' in text


def test_paper_gain_satisfies_eq18_for_its_simulated_perturbations():
    """The paper's K = 3.0e6 N/s against the two simulated cases (C_v 10 %, p_S 20 %), with the
    envelope of its reference (|v| <= 0.4 m/s, |p_L| <= 10 % of supply, |Ḟ_pd| <= 1.5e6 N/s)."""
    env = Envelope(max_velocity=0.4, max_load_pressure=0.1, max_dF_pd=1.5e6)
    for unc in (Uncertainty(0, 0.1, 0, 0), Uncertainty(0, 0, 0.2, 0)):
        assert design_sliding_gain(M, unc, env).K_min < 3.0e6
