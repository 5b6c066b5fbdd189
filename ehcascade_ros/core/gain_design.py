"""Design helper for the sliding gain, eq (18):

    K >= delta_g·(eta + delta_f) + |1 - delta_g|·sup|Ḟ_pd - f̂_F|                            (18)
    |f̂_F - f_F| <= delta_f,     1/delta_g <= ĝ_F/g_F <= delta_g                              (19)

From relative bounds on the true beta_e, C_v, p_S, C_L around the controller's estimates, and an
operating envelope (stroke, |v_p|, |p_L|, |Ḟ_pd|, a velocity measurement error), the bounds delta_f
and delta_g are found by evaluating f_F and g_F (eqs (9), (10)) over the corners of the parameter box
and a grid of the envelope (f_F is linear in v_p and p_L, and g_F's ratio is monotonic in each
parameter, so the extremes lie on the corners in those directions; x_p is gridded).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from .force_loop import ForceLoopParams
from .hydraulics import f_pL, g_pL


@dataclass(frozen=True)
class Uncertainty:
    beta_e: float = 0.3      # ± fraction of the estimate
    C_v: float = 0.1
    p_S: float = 0.2
    C_L: float = 1.0


@dataclass(frozen=True)
class Envelope:
    stroke: float = 0.102          # m, total
    max_velocity: float = 0.35     # m/s
    max_load_pressure: float = 0.6  # fraction of p_S - p_R
    max_dF_pd: float = 1.0e5       # N/s, bound on |Ḟ_pd|
    velocity_error: float = 0.0    # m/s, bound on the measured-velocity error
    eta: float = 1.0e4             # N/s, reaching rate of (A7)


@dataclass(frozen=True)
class GainDesign:
    K_min: float          # N/s
    delta_f: float        # N/s
    delta_g: float        # –
    sup_dFpd_minus_f: float  # N/s
    eta: float            # N/s

    def report(self, K: float | None = None) -> str:
        lines = [
            'Sliding gain design, eq (18):',
            f'  delta_f (bound on |f̂_F - f_F|)       = {self.delta_f:.4g} N/s',
            f'  delta_g (bound on ĝ_F/g_F and inverse) = {self.delta_g:.4g}',
            f'  sup |Ḟ_pd - f̂_F|                     = {self.sup_dFpd_minus_f:.4g} N/s',
            f'  eta (reaching rate)                  = {self.eta:.4g} N/s',
            f'  smallest admissible K                = {self.K_min:.4g} N/s'
            f' (= {self.K_min * 100.0:.4g} kg*cm/s^3, the paper\'s unit)',
        ]
        if K is not None:
            verdict = 'satisfies' if K >= self.K_min else 'does NOT satisfy'
            lines.append(f'  configured K = {K:.4g} N/s {verdict} eq (18) '
                         f'(K/K_min = {K / self.K_min:.3g})')
        return '\n'.join(lines)


def design_sliding_gain(model: ForceLoopParams, unc: Uncertainty = Uncertainty(),
                        env: Envelope = Envelope(), n_x: int = 11) -> GainDesign:
    """Smallest K satisfying eq (18) for the given uncertainty box and operating envelope."""
    m = model
    A = m.A_p
    span = m.p_S - m.p_R
    xs = np.linspace(-0.5 * env.stroke, 0.5 * env.stroke, n_x)
    vs = (-env.max_velocity, env.max_velocity)
    pLs = (-env.max_load_pressure * span, 0.0, env.max_load_pressure * span)
    dvs = (-env.velocity_error, env.velocity_error) if env.velocity_error > 0 else (0.0,)
    box = list(itertools.product((1 - unc.beta_e, 1 + unc.beta_e), (1 - unc.C_v, 1 + unc.C_v),
                                 (1 - unc.p_S, 1 + unc.p_S), (1 - unc.C_L, 1 + unc.C_L)))
    delta_f = 0.0
    ratio_hi, ratio_lo = 0.0, np.inf
    sup_f_hat = 0.0
    for x in xs:
        for v in vs:
            for pL in pLs:
                f_hat = A * f_pL(x, v, pL, m.beta_e, A, A, m.V_b, m.V_t, m.C_L)
                sup_f_hat = max(sup_f_hat, abs(f_hat))
                for sgn in (-1.0, 1.0):
                    g_hat = A * g_pL(x, pL, sgn, m.beta_e, m.C_v, m.p_S, m.p_R, A, A, m.V_b, m.V_t)
                    for kb, kc, ks, kl in box:
                        p_S = m.p_S * ks
                        if p_S - m.p_R <= sgn * pL:
                            continue   # outside what this supply can hold: no flow, no gain
                        g = A * g_pL(x, pL, sgn, m.beta_e * kb, m.C_v * kc, p_S, m.p_R, A, A,
                                     m.V_b, m.V_t)
                        if g > 0.0 and g_hat > 0.0:
                            r = g_hat / g
                            ratio_hi, ratio_lo = max(ratio_hi, r), min(ratio_lo, r)
                for kb, kc, ks, kl in box:
                    for dv in dvs:
                        f = A * f_pL(x, v + dv, pL, m.beta_e * kb, A, A, m.V_b, m.V_t, m.C_L * kl)
                        delta_f = max(delta_f, abs(f_hat - f))
    delta_g = max(ratio_hi, 1.0 / ratio_lo, 1.0)
    sup = env.max_dF_pd + sup_f_hat
    K_min = delta_g * (env.eta + delta_f) + abs(1.0 - delta_g) * sup
    return GainDesign(float(K_min), float(delta_f), float(delta_g), float(sup), env.eta)
