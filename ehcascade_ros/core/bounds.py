"""The a-priori position-error bound of eq (21), from a run's own signals (pure, SI units).

Subtracting eq (20) from the piston's equation of motion (7) gives the error dynamics of the
cascade, e = x_p - x_d:

    m·ë + k_v·ė + k_p·e = e_F + (F̂_f - F_f) + (F̂_L - F_L) + (m̂ - m)·ẍ_d + (m̂·ĝ - m·g)      (21)

m, g, F_f, F_L the plant's truth, m̂, ĝ, F̂_f, F̂_L the position loop's estimates, e_F = F_p - F_pd
the force loop's error. The paper's form has the last two terms zero (the controller knows the
mass); they are kept here so that the bound stays one when a Monte Carlo plant's mass differs from
the controller's, and vanish (exactly: 0.0 is added) when it does not. From rest, |e(t)| is at
most the L1 norm of the impulse response of 1/(m s² + k_v s + k_p) times the sup of the right-hand
side; with the sliding loop holding |e_F| <= Phi (the boundary layer) that gives

    |e| <= L1·(Phi + sup|F̂_f - F_f| + sup|F̂_L - F_L| + sup|(m̂ - m)·ẍ_d + m̂·ĝ - m·g|)

the bound of test_scenarios.py (which has the last two sups 0), "the boundary layer thickness
helps tune this bound". The sups are over the run's control samples (peaks between samples are
missed), the friction of the plant at its true velocity, the estimate where eq (20) evaluates it
(ẋ_d by default, else the velocity: the true one, the loop's when the velocity sensor is ideal),
scaled by the adaptive friction scale the law used. The premise |e_F| <= Phi is what the sliding
law keeps while |S| stays in the layer; :func:`surface_ratio` reports max|S|/Phi so a reader can
tell a run whose premise failed (ratio >= 1) from a bound that fails.

Not defined (NaN): the PIDF baseline (no eq 20), and a command delay > 0 (eq 20 is then evaluated
at t + d·T, and (21) does not hold as written).
"""

from __future__ import annotations

import math

import numpy as np


def l1_gain(m: float, k_v: float, k_p: float) -> float:
    """L1 norm of the impulse response of 1/(m s² + k_v s + k_p) [m/N]: the largest |e(t)| that a
    force bounded by 1 N can cause, from rest.

    Closed form: for a damping ratio ζ = k_v/(2·sqrt(m·k_p)) >= 1 the response does not change
    sign, so the norm is the DC gain 1/k_p; below, h(t) = e^{-ζω t}·sin(ω_d t)/(m ω_d) and the
    integral of |h| over its half periods sums to (1/k_p)·coth(π ζ / (2 sqrt(1 - ζ²))). Infinite for
    k_p = 0 or k_v = 0 (no restoring force, no damping)."""
    if not (m > 0.0 and k_v >= 0.0 and k_p >= 0.0):
        raise ValueError(f'l1_gain needs m > 0, k_v >= 0, k_p >= 0 (got {m}, {k_v}, {k_p})')
    if k_p == 0.0 or k_v == 0.0:
        return math.inf
    zeta = k_v / (2.0 * math.sqrt(m * k_p))
    if zeta >= 1.0:
        return 1.0 / k_p
    return 1.0 / (k_p * math.tanh(math.pi * zeta / (2.0 * math.sqrt(1.0 - zeta * zeta))))


def friction(v: np.ndarray, F_c: float, F_s: float, v_s: float, sigma_v: float,
             v_smooth: float) -> np.ndarray:
    """core.friction.friction_force over an array of velocities [m/s] -> [N] (the kernel itself,
    compiled: no second copy of the friction law)."""
    from .batch import friction_array
    return friction_array(np.ascontiguousarray(v, dtype=float), F_c, F_s, v_s, sigma_v, v_smooth)


def _params(p):
    return p.F_c, p.F_s, p.v_s, p.sigma_v, p.friction_smoothing_velocity


def friction_mismatch(result) -> np.ndarray:
    """F̂_f - F_f [N] per sample of a cascade run (:class:`runner.RunResult`)."""
    sc, s = result.scenario, result.series
    pos = sc.position
    v_hat = s['v_d'] if pos.friction_velocity == 'desired' else s['v']
    F_hat = friction(v_hat, *_params(pos))
    if pos.friction_adaptation:
        F_hat = F_hat * s['friction_scale']
    return F_hat - friction(s['v'], *_params(sc.plant))


def _load_mismatch(result) -> float:
    """sup|F̂_L - F_L| [N] (0.0 when the controller's load model is the plant's)."""
    pl, pos, s = result.scenario.plant, result.scenario.position, result.series
    a = (pos.load_force, pos.load_stiffness, pos.load_damping)
    b = (pl.load_force, pl.load_stiffness, pl.load_damping)
    if a == b:
        return 0.0
    d = (a[0] - b[0]) + (a[1] - b[1]) * s['x'] + (a[2] - b[2]) * s['v']
    return float(np.max(np.abs(d)))


def _mass_mismatch(result) -> float:
    """sup|(m̂ - m)·ẍ_d + m̂·ĝ - m·g| [N] (0.0 when the controller's mass and gravity are the
    plant's). ẍ_d from the sampled ẋ_d by central differences: its relative error, (ωT)²/6, is
    4e-5 for the 5 Hz sine at 2 kHz, on a term of a few % of the bound."""
    pl, pos, s = result.scenario.plant, result.scenario.position, result.series
    if pos.m_p == pl.m_p and pos.g == pl.g:
        return 0.0
    a_d = np.gradient(s['v_d'], s['t']) if len(s['t']) > 1 else np.zeros(1)
    return float(np.max(np.abs((pos.m_p - pl.m_p) * a_d + (pos.m_p * pos.g - pl.m_p * pl.g))))


def defined(result) -> bool:
    """Whether eq (21) applies to the run: a cascade without a command delay."""
    sc = result.scenario
    return sc.position.mode == 'cascade' and sc.common.command_delay == 0


def eq21_bound(result) -> float:
    """The a-priori bound on |x_p - x_d| [m] of a run (module docstring); NaN where undefined."""
    if not defined(result) or len(result.series['t']) == 0:
        return math.nan
    sc = result.scenario
    L1 = l1_gain(sc.plant.m_p, sc.position.k_v, sc.position.k_p)
    rhs = (sc.force.phi + float(np.max(np.abs(friction_mismatch(result))))
           + _load_mismatch(result) + _mass_mismatch(result))
    return L1 * rhs


def surface_ratio(result) -> float:
    """max|S|/Phi over the run [1]: below 1 the premise |e_F| <= Phi of the bound held; NaN where
    the bound is undefined or Phi = 0."""
    if not defined(result) or not result.scenario.force.phi > 0.0:
        return math.nan
    S = result.series['S']
    S = S[np.isfinite(S)]
    return float(np.max(np.abs(S))) / result.scenario.force.phi if len(S) else math.nan
