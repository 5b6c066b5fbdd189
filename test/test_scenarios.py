"""The paper's robustness claim on its perturbation scenarios, and the scenario table itself."""


import numpy as np
import pytest
from scipy import signal

from ehcascade_ros.core.bounds import eq21_bound, friction_mismatch, l1_gain
from ehcascade_ros.core.runner import run_scenario

from helpers import scenario


@pytest.mark.parametrize('m,k_v,k_p', [(12.0, 7000.0, 1.1e6),      # the simulation gains: ζ 0.96
                                       (12.0, 2000.0, 1.1e6),      # ζ 0.27: far from the DC gain
                                       (12.0, 14000.0, 1.1e6)])    # ζ 1.93: the DC gain
def test_l1_gain_is_the_integral_of_the_impulse_response(m, k_v, k_p):
    """core.bounds.l1_gain's closed form against the integral of |h| of 1/(m s² + k_v s + k_p)
    taken numerically over 0.2 s (>= 16 times the slowest decay time of these gains, 12 ms, so the
    tail left out is below e^-16 = 1e-7) at 1 µs steps. Tolerance 1e-6 relative: that tail, and
    the rectangle rule's error, of order (step/time constant)² = (1e-6 s/3.4e-3 s)² since h(0) = 0
    (measured: 6e-8 at most)."""
    t = np.linspace(0.0, 0.2, 200001)
    _, h = signal.impulse(([1.0], [m, k_v, k_p]), T=t)
    numeric = float(np.sum(np.abs(h)) * (t[1] - t[0]))
    assert l1_gain(m, k_v, k_p) == pytest.approx(numeric, rel=1e-6)
    assert l1_gain(m, k_v, k_p) >= 1.0 / k_p        # never below the DC gain


@pytest.mark.parametrize('name', ['cv_friction', 'supply_valve'])
def test_robust_cascade_keeps_position_error_bounded(name, figures):
    """Eq (21): m·ë + k_v·ė + k_p·e = e_F + (F̂_f - F_f) + (F̂_L - F_L). With the sliding loop keeping
    |e_F| <= Phi (boundary layer) and the friction uncertainty bounded, |e| is bounded by the L1 gain
    of that second-order system times the sup of the right-hand side.

    Checked three ways: (1) the surface never leaves the boundary layer, |S| < Phi; (2) the measured
    error is below the a-posteriori bound L1·sup|e_F + F̂_f - F_f| computed from the run's own
    signals (10 % allowance: the sup is taken over 2 kHz samples, peaks between samples are missed);
    (3) below the a-priori bound L1·(Phi + sup|F̂_f - F_f|), which is what the paper means by "the
    boundary layer thickness helps tune this bound"."""
    sc = scenario(name, 'robust')
    res = run_scenario(sc)
    s = res.series
    pos = sc.position
    # true pressure force, not the controller's A_p·p_L (equal here: symmetric, ideal transducers)
    d = (s['F_p'] - s['F_pd']) + friction_mismatch(res)     # F̂_f - F_f, core.bounds
    L1 = l1_gain(pos.m_p, pos.k_v, pos.k_p)
    e = np.abs(s['x'] - s['x_d'])
    assert np.max(np.abs(s['S'])) < sc.force.phi
    posterior = L1 * np.max(np.abs(d))
    prior = eq21_bound(res)      # L1·(Phi + sup|F̂_f - F_f|): the controller knows mass and load
    assert prior == L1 * (sc.force.phi + np.max(np.abs(friction_mismatch(res))))
    assert np.max(e) <= 1.1 * posterior, (np.max(e), posterior)
    assert np.max(e) <= prior
    assert posterior < prior
    figures(f'{name}: max |e| {np.max(e) * 1e3:.3f} mm, a-posteriori bound '
            f'{posterior * 1e3:.3f} mm, a-priori bound {prior * 1e3:.3f} mm', scenario=name,
            max_error_mm=float(np.max(e)) * 1e3, posterior_bound_mm=float(posterior) * 1e3,
            prior_bound_mm=float(prior) * 1e3)


def test_perturbations_cost_accuracy_but_nominal_is_best():
    """Sanity of the scenario table: the perturbed runs of the robust cascade track worse than the
    unperturbed one (Figs 6, 7 compare exactly this), and the supply-pressure loss raises the current
    peak (the paper: 'the current peak and the tracking error are both higher in the perturbed
    case')."""
    nom = run_scenario(scenario('nominal', 'robust')).metrics
    cvf = run_scenario(scenario('cv_friction', 'robust')).metrics
    sup = run_scenario(scenario('supply_valve', 'robust')).metrics
    assert cvf['max_error_mm'] > nom['max_error_mm']
    assert sup['max_error_mm'] > nom['max_error_mm']
    assert sup['peak_current_a'] > nom['peak_current_a']


def test_metrics_row_has_the_promised_keys_and_units():
    m = run_scenario(scenario('nominal', 'pidf'), steps=800).metrics
    for key in ('scenario', 'controller', 'max_error_mm', 'rms_error_mm', 'max_error_pct',
                'rms_force_error_n', 'peak_current_a', 'current_roughness_a',
                'current_limit_hits'):
        assert key in m
    assert m['rms_force_error_n'] is None        # the PIDF has no desired force
    assert m['max_error_mm'] == pytest.approx(m['max_error_pct'] / 100 * 10.0, rel=1e-12)


def test_current_roughness_is_the_rms_second_difference_over_the_window():
    """The roughness metric on a made-up run: a sine current i = A sin(w k T) has the
    second difference -4 sin^2(w T / 2) i exactly, so over whole periods its RMS is
    4 sin^2(w T / 2) A / sqrt(2); one 1 mA step at a sample inside the window adds its own
    second differences (+1, -1 mA) to the sum; samples before the window and a NaN (a skipped
    tick) are left out."""
    from ehcascade_ros.core.runner import compute_metrics
    T, A, w = 5e-4, 0.01, 2 * np.pi * 5.0
    n = 4000
    k = np.arange(n)
    t = k * T
    i = A * np.sin(w * t)
    series = dict(t=t, x_meas=np.zeros(n), x_d=np.zeros(n), F_pd=np.zeros(n), F_p=np.zeros(n),
                  current=i.copy())
    series['current'][:1000] = 1.0        # before the window (t < 0.5 s): not counted
    m = compute_metrics(series, dict(current_limit_hits=0), 0.5, 0.01, 'made-up', 'robust')
    want = 4 * np.sin(w * T / 2) ** 2 * A / np.sqrt(2)
    # the window holds 3000 samples, 15 whole periods of sin^2 (of the 5 Hz sine), less two
    assert m['current_roughness_a'] == pytest.approx(want, rel=2e-3)
    stepped = dict(series, current=series['current'].copy())
    stepped['current'][2000:] += 1e-3          # a 1 mA step: second differences +1e-3, -1e-3
    m2 = compute_metrics(stepped, dict(current_limit_hits=0), 0.5, 0.01, 'made-up', 'robust')
    d2 = np.diff(stepped['current'][1000:], 2)
    assert m2['current_roughness_a'] == pytest.approx(np.sqrt(np.mean(d2 ** 2)), rel=1e-12)
    assert m2['current_roughness_a'] > 10 * m['current_roughness_a']
    gap = dict(series, current=series['current'].copy())
    gap['current'][2500] = np.nan              # a skipped tick: its three second differences out
    m3 = compute_metrics(gap, dict(current_limit_hits=0), 0.5, 0.01, 'made-up', 'robust')
    assert np.isfinite(m3['current_roughness_a'])
    assert m3['current_roughness_a'] == pytest.approx(want, rel=2e-3)
