"""The paper's load-pressure model, eqs (1)-(5), and the orifice law the plant integrates.

Pure functions of floats in SI units. The controller evaluates eqs (3), (4), (9), (10) with its own
estimates; the plant integrates the two chamber pressures separately (see :mod:`.plant`), and a test
shows that the difference of its chamber equations equals eq (1) on the manifold
p_b + p_t = p_S + p_R, where a matched, symmetric, critically lapped valve keeps a symmetric actuator.
"""

from __future__ import annotations

import math

from .kernel import kernel


@kernel
def f_pL(x_p: float, v_p: float, p_L: float, beta_e: float, A_b: float, A_t: float,
         V_b: float, V_t: float, C_L: float) -> float:
    """Eq (3): the current-free part of dp_L/dt [Pa/s]: velocity coupling and cross-chamber leakage."""
    vb = V_b + A_b * x_p
    vt = V_t - A_t * x_p
    return -beta_e * v_p * (A_b / vb + A_t / vt) - beta_e * C_L * p_L * (1.0 / vb + 1.0 / vt)


@kernel
def valve_pressure_factor(p_L: float, sgn_i: float, p_S: float, p_R: float) -> float:
    """The factor sqrt(1 - p_L·sgn(i_v)/(p_S - p_R)) of eq (4); it is 0 where the valve can drive no
    flow (p_L at the supply pressure in the direction of the current). The argument is floored at 0.
    """
    arg = 1.0 - p_L * sgn_i / (p_S - p_R)
    return math.sqrt(arg) if arg > 0.0 else 0.0


@kernel
def g_pL(x_p: float, p_L: float, sgn_i: float, beta_e: float, C_v: float, p_S: float, p_R: float,
         A_b: float, A_t: float, V_b: float, V_t: float) -> float:
    """Eq (4): the input gain of dp_L/dt [Pa/(s·A)] for a matched, symmetric, critically lapped valve."""
    vb = V_b + A_b * x_p
    vt = V_t - A_t * x_p
    return (beta_e * C_v * math.sqrt((p_S - p_R) / 2.0) * valve_pressure_factor(p_L, sgn_i, p_S, p_R)
            * (1.0 / vb + 1.0 / vt))


@kernel
def g_pL_chambers(x_p: float, p_b: float, p_t: float, sgn_i: float, beta_e: float, C_v: float,
                  p_S: float, p_R: float, A_b: float, A_t: float, V_b: float, V_t: float) -> float:
    """Input gain of dp_L/dt [Pa/(s·A)] from both chamber pressures, without assuming
    p_b + p_t = p_S + p_R: beta_e·C_v·(sqrt(p_S - p_b)/V_b' + sqrt(p_t - p_R)/V_t') for i_v > 0 and
    beta_e·C_v·(sqrt(p_b - p_R)/V_b' + sqrt(p_S - p_t)/V_t') for i_v < 0. On the manifold it equals
    eq (4); off it, it is the exact gain of the two-chamber model with an ideal valve.
    """
    vb = V_b + A_b * x_p
    vt = V_t - A_t * x_p
    if sgn_i >= 0.0:
        db, dt = p_S - p_b, p_t - p_R
    else:
        db, dt = p_b - p_R, p_S - p_t
    return beta_e * C_v * (math.sqrt(max(db, 0.0)) / vb + math.sqrt(max(dt, 0.0)) / vt)


@kernel
def signed_root(dp: float, dp_transition: float) -> float:
    """sgn(dp)·sqrt(|dp|) [√Pa] of the turbulent orifice law, made C¹ through dp = 0.

    For |dp| >= dp_transition it is exactly sgn(dp)·sqrt(|dp|). Inside, it is the odd cubic
    sqrt(dp_t)·(5u - u³)/4 with u = dp/dp_t, which matches value and slope at |dp| = dp_t and has a
    finite slope 5/(4·sqrt(dp_t)) at 0 (the laminar region of a real orifice), so the integrator does
    not meet the infinite stiffness of sqrt at zero pressure drop.
    """
    if dp >= dp_transition:
        return math.sqrt(dp)
    if dp <= -dp_transition:
        return -math.sqrt(-dp)
    u = dp / dp_transition
    return math.sqrt(dp_transition) * (5.0 * u - u * u * u) * 0.25


@kernel
def valve_flows(spool: float, p_b: float, p_t: float, C_v: float, p_S: float, p_R: float,
                dp_transition: float) -> tuple[float, float]:
    """Flows [m³/s] of a matched, symmetric, critically lapped 4-way valve: q_b into the bottom
    chamber and q_t out of the top chamber, for a spool opening expressed as equivalent current [A].
    Backflow (chamber above supply, or below return) follows the same law with reversed sign.
    """
    if spool >= 0.0:
        return (C_v * spool * signed_root(p_S - p_b, dp_transition),
                C_v * spool * signed_root(p_t - p_R, dp_transition))
    return (C_v * spool * signed_root(p_b - p_R, dp_transition),
            C_v * spool * signed_root(p_S - p_t, dp_transition))
