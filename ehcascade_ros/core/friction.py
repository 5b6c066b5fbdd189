"""Piston friction: Coulomb + static (Stribeck) + viscous, smooth through zero velocity.

F_f(v) = [F_c + (F_s - F_c)·exp(-(v/v_s)²)]·tanh(v/v_smooth) + sigma_v·v        [N]

The tanh replaces sgn(v) so that the force is continuous (and the ODE integrable with a fixed step);
``v_smooth`` is the velocity below which the model is a steep viscous law instead of sticking. The
plant uses it with the rig's true values, the position loop with its own estimates (F̂_f in eq (20)).
"""

from __future__ import annotations

import math

from .kernel import kernel


@kernel
def friction_force(v: float, F_c: float, F_s: float, v_s: float, sigma_v: float,
                   v_smooth: float) -> float:
    """Friction force [N] opposing a piston velocity v [m/s], positive for v > 0."""
    r = v / v_s
    return (F_c + (F_s - F_c) * math.exp(-r * r)) * math.tanh(v / v_smooth) + sigma_v * v


@kernel
def friction_slope(v: float, F_c: float, F_s: float, v_s: float, sigma_v: float,
                   v_smooth: float) -> float:
    """dF_f/dv [N·s/m], analytic, for the time derivative of the friction estimate in eq (20)."""
    r = v / v_s
    e = math.exp(-r * r)
    th = math.tanh(v / v_smooth)
    level = F_c + (F_s - F_c) * e
    d_level = (F_s - F_c) * e * (-2.0 * r / v_s)
    return d_level * th + level * (1.0 - th * th) / v_smooth + sigma_v
