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
