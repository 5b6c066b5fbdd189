"""The gain design: eq (18)'s helper, the rate-aware design (G1)-(G3) and `design_gain`."""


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


# --- the rate-aware design ---------------------------------------------------------------------

from ehcascade_ros.core.config import designed_values  # noqa: E402
from ehcascade_ros.core.gain_design import (DESIGNED, K_O_MAX, cascade_design,  # noqa: E402
                                            latency_time)
from ehcascade_ros.core.pidf import tune_pidf  # noqa: E402
from ehcascade_ros.core.rig import PlantParams  # noqa: E402

from helpers import CONFIG, scenario  # noqa: E402


def test_the_design_is_written_into_the_gains_not_given(tmp_path):
    """With gain_design rate_aware (the default) every designed gain the files do not give takes
    the design's value, for the node's own rate, latency and estimates; the PIDF's are its rule's
    at that latency; a gain a file gives is kept, and the report says what the design gives."""
    f = tmp_path / 'k.yaml'
    f.write_text('force_loop:\n  ros__parameters:\n    K: 2.5e+6\n'
                 '/**:\n  ros__parameters:\n    control_rate: 1000.0\n    command_delay: 1\n')
    sc = scenario('nominal', 'robust', extra=[f])
    cd = cascade_design(1000.0, 2, sc.position.m_p)
    assert sc.force.k_o == cd.k_o and sc.position.k_p == cd.k_p and sc.position.k_v == cd.k_v
    assert sc.force.K == 2.5e6                                 # given: kept
    assert sc.design['force_loop'].kept == {'K': 2.5e6}
    assert sc.design['force_loop'].designed['K'] == cd.k_o * sc.force.phi
    assert any('K set by hand' in line for line in sc.design['force_loop'].lines())
    tu = tune_pidf(PlantParams(), 1000.0, latency=2, lvdt_filter_frequency=1000.0,
                   pressure_filter_frequency=1000.0)
    assert sc.pidf.pidf_P == tu.P and sc.pidf.pidf_k_dp == tu.k_dp
    assert set(sc.design['position_loop'].designed) == set(DESIGNED['position_loop'])


def test_fixed_takes_every_gain_as_given():
    """The paper's gain files (gain_design fixed): their numbers, nothing designed."""
    sc = scenario('nominal', 'robust', 'simulation')
    assert (sc.position.k_p, sc.position.k_v, sc.force.K, sc.force.k_o) == (1.1e6, 7000.0,
                                                                           3.0e6, 1000.0)
    assert sc.design == {}


def test_the_design_is_slower_with_more_latency_and_never_faster_than_its_ceiling():
    """(G1)-(G3)'s properties: k_o never above its ceiling nor 1 per period (the sampled
    sliding loop's decay 1 - k_o·T stays >= 0); more latency (at the same rate) and a lower rate
    (at the same latency) never give a faster loop; the position loop is a fixed fraction of the
    force loop (the paper's ratio); K/Φ is k_o, so the sliding law is the nominal one inside the
    boundary layer; the valve-gain estimate is off past 2.5 ms of latency."""
    for rate in (250.0, 500.0, 1000.0, 2000.0, 4000.0, 8000.0):
        prev = None
        for L in range(0, 5):
            cd = cascade_design(rate, L, 12.0)
            assert cd.k_o <= K_O_MAX and cd.k_o / rate <= 1.0 + 1e-12
            assert cd.k_p == pytest.approx(12.0 * (cd.k_o / 3.2) ** 2)
            assert cd.k_v == pytest.approx(2.0 * 12.0 * cd.k_o / 3.2)
            assert cd.valve_gain_adaptation == (latency_time(rate, L) <= 2.5e-3)
            if prev is not None:
                assert cd.k_o <= prev.k_o and cd.adaptation_rate <= prev.adaptation_rate
            if rate > 250.0:
                assert cd.k_o >= cascade_design(rate / 2, L, 12.0).k_o
            prev = cd
    v, _ = designed_values('force_loop', dict(control_rate=2000.0))
    assert v['K'] / v['phi'] == v['k_o']


def test_a_node_that_is_not_a_loop_is_not_designed():
    v, report = designed_values('plant', dict(control_rate=1000.0))
    assert report is None and v['control_rate'] == 1000.0


def test_design_gain_prints_the_design_for_the_files_rate_and_delay(tmp_path, capsys):
    """`design_gain` on the shipped files plus a 1 kHz, one-period command delay: the design it
    prints is (G1)-(G3) at that rate and latency (one period of acquisition delay besides), a
    gain set by hand is reported as kept, and eq (18)'s check follows with the verdict the force
    loop logs (core.robust_check): on the default box, not met."""
    from ehcascade_ros.tools.design_gain import main
    f = tmp_path / 'slow.yaml'
    f.write_text('/**:\n  ros__parameters:\n    control_rate: 1000.0\n    command_delay: 1\n'
                 'plant:\n  ros__parameters:\n    duration: 0.4\n'
                 'position_loop:\n  ros__parameters:\n    k_v: 5000.0\n')
    nominal = CONFIG / 'scenarios' / 'nominal.yaml'
    rate_aware = CONFIG / 'gains' / 'rate_aware.yaml'
    assert main(['--params-file', str(nominal), '--params-file', str(rate_aware),
                 '--params-file', str(f)]) == 0
    out = capsys.readouterr().out
    cd = cascade_design(1000.0, 2, 12.0)
    assert 'at 1000 Hz, latency 2 periods' in out and f'k_o {cd.k_o:.4g} 1/s' in out
    assert f'force_loop: K = {cd.k_o * 3000.0:.6g}' in out
    assert f'position_loop: k_p = {cd.k_p:.6g}' in out
    assert f'position_loop: k_v set by hand: 5000 kept (the design gives {cd.k_v:.6g})' in out
    assert 'smallest admissible K' in out
    verdict = [ln for ln in out.splitlines() if ln.startswith('eq (18)')]
    assert len(verdict) == 1 and verdict[0].startswith('eq (18) NOT met: K 2.4e+06 N/s'), out
    assert 'beta_e ±30 % (default estimate)' in verdict[0] and 'needs Φ' in verdict[0]
