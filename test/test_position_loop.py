"""The outer loop, eq (20), and the model-based derivative of the desired force."""


import pytest

from ehcascade_ros.core.friction import friction_force
from ehcascade_ros.core.position_loop import PositionLoopParams, desired_force
from ehcascade_ros.core.reference import Reference, ReferenceParams
from ehcascade_ros.core.spec import build


def test_eq20_terms():
    p = build(PositionLoopParams, dict(k_p=1.0e6, k_v=5000.0, load_force=50.0, load_stiffness=1e4))
    ref = Reference(ReferenceParams())(0.3)
    x, v = ref.x + 1e-4, ref.v - 0.01
    d = desired_force(p, ref, x, v, 0.3e6)
    F_f = friction_force(ref.v, p.F_c, p.F_s, p.v_s, p.sigma_v, p.friction_smoothing_velocity)
    expected = (p.m_p * ref.a - p.k_v * (v - ref.v) - p.k_p * (x - ref.x) + 50.0 + 1e4 * x + F_f
                + p.m_p * p.g)
    assert d.F_pd == pytest.approx(expected, rel=1e-14)
    assert d.F_f == F_f


@pytest.mark.parametrize('friction_velocity', ['desired', 'measured'])
def test_dF_pd_is_the_time_derivative_of_F_pd_along_a_model_trajectory(friction_velocity):
    """Along a trajectory that obeys the controller's model (p_L = (m·a + F_f(v) + F_L + m·g)/A_p),
    the model-based Ḟ_pd equals the derivative of F_pd(t). Checked by central differences with
    h = 1e-6 s (truncation h²·|F⃛_pd|/6 and rounding eps·|F_pd|/h, both < 1e-4 of |Ḟ_pd|'s scale).
    The piston trajectory lags and offsets the reference so that every feedback term is active."""
    p = build(PositionLoopParams, dict(friction_velocity=friction_velocity, load_force=30.0,
                                       load_stiffness=2e4, load_damping=300.0,
                                       friction_smoothing_velocity=0.02))
    ref = Reference(ReferenceParams())
    fr = (p.F_c, p.F_s, p.v_s, p.sigma_v, p.friction_smoothing_velocity)

    def piston(t):      # x = 0.9·x_d(t - 2 ms) + 0.2 mm, with its own analytic derivatives
        r = ref(t - 2e-3)
        return 0.9 * r.x + 2e-4, 0.9 * r.v, 0.9 * r.a

    def F_pd(t):
        x, v, a = piston(t)
        F_L = 30.0 + 2e4 * x + 300.0 * v
        p_L = (p.m_p * a + friction_force(v, *fr) + F_L + p.m_p * p.g) / p.A_p
        return desired_force(p, ref(t), x, v, p_L)

    h = 1e-6
    scale = max(abs(F_pd(t).dF_pd) for t in [0.21 + 0.01 * k for k in range(100)])
    for k in range(60):
        t = 0.25 + 0.0137 * k
        num = (F_pd(t + h).F_pd - F_pd(t - h).F_pd) / (2 * h)
        assert F_pd(t).dF_pd == pytest.approx(num, abs=1e-4 * scale), t


def _max_error(controller, load, compensation, rig=None):
    import dataclasses
    from ehcascade_ros.core.runner import run_scenario
    from helpers import scenario
    sc = scenario('nominal', controller)
    r = dataclasses.replace
    sc = r(sc, plant=r(sc.plant, load_force=load, **(rig or {})),
           position=r(sc.position, disturbance_compensation=compensation))
    return run_scenario(sc).metrics['max_error_mm']


@pytest.mark.parametrize('controller', ['robust', 'adaptive_robust'])
def test_disturbance_compensation_makes_the_error_independent_of_the_mismatch(controller):
    """An unknown constant load F_L0 on the rig (the controller's load estimate stays 0): eq (20)
    leaves a position error of about F_L0/k_p (k_p = 7.5e5 N/m by the rate-aware design: 1.3 mm
    per kN), the observer's disturbance force cancelled by (D1) removes it. Closed loop on the
    rig's measured sensors (noise, filters, delay). Bounds: without (D1) the error grows by at
    least 0.5 mm from 0 to 1 kN (the half of F_L0/k_p the friction and feed-forward errors cannot
    mask); with it, it stays within 20 % of the no-load error (the observer's lag at the start of
    the metrics window)."""
    paper = [_max_error(controller, f, 0.0) for f in (0.0, 1000.0)]
    comp = [_max_error(controller, f, 1.0) for f in (0.0, 500.0, 1000.0)]
    assert paper[1] - paper[0] > 0.5, paper
    assert max(comp) < 1.2 * comp[0], comp


def test_disturbance_compensation_cancels_a_payload_the_model_lacks():
    """A payload of the moving mass again (24 kg where the model has 12): the disturbance force
    holds the missing m·a, so the adaptive cascade's error falls at least threefold (measured
    0.41 -> 0.07 mm)."""
    rig = dict(m_p=24.0)
    assert _max_error('adaptive_robust', 0.0, 1.0, rig) < _max_error(
        'adaptive_robust', 0.0, 0.0, rig) / 3.0
