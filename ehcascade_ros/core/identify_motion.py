"""The motion equation (7) identified (core/identify.py's second stage): the moving mass, the
specimen's stiffness, the static load and the friction law, from the measured pressure force
and the LVDT,

    A_b·p_b - A_t·p_t = m_p·(ẍ + g) + k·x + c·ẋ + F_0 + F_f(ẋ).

Linear in (m_p, k, F_0 + m_p·g, F_c, F_s - F_c, sigma_v + c) given the Stribeck velocity: a search
over v_s's profile. The specimen's damping c and the viscous friction sigma_v are one column
(both ∝ ẋ): the sum is identified, split by the damping the controllers hold.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import optimize, signal

from .identify import (Z95, Estimate, KnownRig, NotExcited, Settings, Signals, _lowpass,
                       _sandwich)

#: the motion equation's parameters besides the friction law (position_loop's m_p and load model)
MOTION = ('m_p', 'load_stiffness', 'load_force')
FRICTION = ('F_c', 'F_s', 'v_s', 'sigma_v')
UNITS = dict(m_p='kg', load_stiffness='N/m', load_force='N')
#: the speeds [m/s] over which an identified friction law is compared with another: those of the
#: identification run, 10-200 mm/s
FRICTION_SPEEDS = np.linspace(0.010, 0.2, 60)


def friction_model(v: np.ndarray, F_c: float, F_s: float, v_s: float, sigma_v: float,
                   v_smooth: float) -> np.ndarray:
    """:func:`.friction.friction_force` over an array of velocities [m/s] (the same law)."""
    r = v / v_s
    return (F_c + (F_s - F_c) * np.exp(-r * r)) * np.tanh(v / v_smooth) + sigma_v * v


def friction_error(estimated: dict, true: dict, v_smooth: float) -> float:
    """The largest relative error [1] of the friction force of ``estimated`` against ``true``
    (each with F_c, F_s, v_s, sigma_v) over :data:`FRICTION_SPEEDS`."""
    f_true = friction_model(FRICTION_SPEEDS, *(true[k] for k in FRICTION), v_smooth)
    f_est = friction_model(FRICTION_SPEEDS, *(estimated[k] for k in FRICTION), v_smooth)
    return float(np.max(np.abs(f_est / f_true - 1.0)))


def _stribeck_columns(v, v_s, v_smooth):
    th = np.tanh(v / v_smooth)
    return np.column_stack([th, np.exp(-(v / v_s) ** 2) * th, v])


def _noise_gain(kernel: np.ndarray, sos) -> float:
    """Σ h² of ``kernel`` followed by the zero-phase low-pass: the variance that filtered unit
    white noise has."""
    n = 4001
    d = np.zeros(n)
    d[n // 2:n // 2 + len(kernel)] = kernel
    return float(np.sum(signal.sosfiltfilt(sos, d) ** 2))


class MotionRows:
    """The motion equation's rows of one recording, each side low-passed by one zero-phase
    filter (the friction band). Why the acceleration by the second difference, low-passed: the
    filter is linear, so the filtered equation holds as the raw one does (m_p times the filtered
    second difference is the filtered m_p·ẍ); what the double difference does to the LVDT's
    noise, a gain of (ωT)⁴ at ω, is cut where the filter cuts, at 100 Hz, where the excitation's
    acceleration is large (0.077 m/s² RMS of noise left against 6-17 m/s² on the identification
    run: 0.002-0.014 % of the column's square sum), and that share is taken out like the chamber
    rows' (bias-compensated). Integrating the
    equation over windows instead is the same thing with a box filter, whose side lobes let more
    of that noise through. The forces are the triangle-weighted means over the two periods of the
    second difference (the kernel that makes Δ²x = ∫∫ẍ exact); the friction law's columns are
    evaluated at the velocity of the chamber band (the law is not linear through a reversal)
    and low-passed the same way."""

    def __init__(self, s: Signals, known: KnownRig, st: Settings):
        T = 1.0 / known.rate
        self.sos = _lowpass(st.friction_band, T)
        lp = lambda a: signal.sosfiltfilt(self.sos, a)      # noqa: E731
        tri = lambda a: (a[:-2] + 4.0 * a[1:-1] + a[2:]) / 6.0      # noqa: E731
        x = s.x
        v = (x[2:] - x[:-2]) / (2.0 * T)
        self.v = signal.sosfiltfilt(_lowpass(st.band, T), v)
        self.force = lp(tri(known.A_b * s.p_b - known.A_t * s.p_t))
        self.acc = lp((x[2:] - 2.0 * x[1:-1] + x[:-2]) / (T * T))
        self.pos = lp(tri(x))
        self.damp = lp(self.v)
        vf = lp(v)
        skip = int(round(st.skip * known.rate))
        keep = np.zeros(len(vf), bool)
        keep[skip:len(vf) - skip] = True
        # away from the reversals (the tanh's noise there): |v| above a floor, and a margin
        floor = st.friction_min_speed * known.friction_smoothing_velocity
        slow = np.abs(vf) <= floor
        slow[1:] |= np.signbit(vf[1:]) != np.signbit(vf[:-1])     # a reversal between samples
        width = int(round(2.0 / st.friction_band * known.rate))
        keep &= np.convolve(slow.astype(float), np.ones(2 * width + 1), 'same') == 0
        self.keep = keep
        self.vf = vf[keep]
        # the transducers' noise through the filters: the force's variance [N²], and the
        # acceleration's per unit LVDT variance [1/s⁴]
        gp = _noise_gain(np.array([1.0, 4.0, 1.0]) / 6.0, self.sos)
        self.force_noise = gp * (known.A_b ** 2 * s.noise['p_b [Pa]'] ** 2
                                 + known.A_t ** 2 * s.noise['p_t [Pa]'] ** 2)
        self.acc_noise = _noise_gain(np.array([1.0, -2.0, 1.0]) / T ** 2, self.sos) \
            * s.noise['lvdt [m]'] ** 2

    def friction(self, v_s: float, v_smooth: float) -> np.ndarray:
        X = _stribeck_columns(self.v, v_s, v_smooth)
        return signal.sosfiltfilt(self.sos, X, axis=0)[self.keep]


def _motion_design(rows: list[MotionRows], known: KnownRig, hold: tuple[str, ...]):
    """The target and the free motion columns (stacked over the recordings' kept rows): the
    held parameters' terms moved to the target at the known values."""
    free = [n for n in MOTION if n not in hold]
    f, cols = [], []
    for r in rows:
        k = r.keep
        t = r.force - known.load_damping * r.damp
        acc = r.acc + (0.0 if 'load_force' in free else known.g)
        if 'm_p' in hold:
            t = t - known.m_p * (r.acc + known.g)
        if 'load_stiffness' in hold:
            t = t - known.load_stiffness * r.pos
        if 'load_force' in hold:
            t = t - known.load_force
        c = {'m_p': acc, 'load_stiffness': r.pos, 'load_force': np.ones_like(r.pos)}
        f.append(t[k])
        cols.append(np.column_stack([c[n] for n in free])[k] if free else np.zeros((k.sum(), 0)))
    return np.concatenate(f), np.vstack(cols), free


def _solve(X: np.ndarray, f: np.ndarray, acc_col: int | None, acc_noise_ss: float):
    """Least squares in scaled columns, the LVDT noise's share of the acceleration column's
    square sum taken out (a regressor with noise biases the mass towards 0)."""
    sc = np.abs(X).max(axis=0)
    sc[sc == 0.0] = 1.0
    Xs = X / sc
    G = Xs.T @ Xs
    if acc_col is not None:
        G[acc_col, acc_col] -= acc_noise_ss / sc[acc_col] ** 2
    return np.linalg.solve(G, Xs.T @ f) / sc


def identify_motion(signals: list[Signals], known: KnownRig, st: Settings = Settings(),
                    prior: tuple[float, float, float, float] = (150.0, 200.0, 5.0e-3, 1000.0),
                    hump: str = 'fit', hold: tuple[str, ...] = ()):
    """(estimates, residual RMS [N], rows, the rows' speed range [m/s], the residual's mean
    square over its noise floor [1]) of m_p, load_stiffness, load_force (those not in ``hold``:
    held at ``known``'s) and F_c, F_s, v_s, sigma_v (the tanh's velocity fixed at
    ``known.friction_smoothing_velocity``). Where the rows do not resolve the Stribeck hump
    (F_s, v_s beyond the interval limit) they are left at the ``prior`` (the controllers'
    F_c, F_s, v_s, sigma_v): v_s as it is, F_s scaled with the identified F_c, and the rest
    fitted with them (``hump='prior'``: so at once)."""
    rows = [MotionRows(s, known, st) for s in signals]
    f, M, free = _motion_design(rows, known, hold)
    v = np.concatenate([r.vf for r in rows])
    if len(v) < 100:
        raise NotExcited(f'motion: {len(v)} samples move faster than '
                         f'{st.friction_min_speed * known.friction_smoothing_velocity * 1e3:.0f} '
                         f'mm/s away from a reversal: the motion equation needs motion')
    vsm = known.friction_smoothing_velocity
    block = int(round(st.block * known.rate))
    nf = 3                                         # the friction law's linear columns
    acc_col = nf + free.index('m_p') if 'm_p' in free else None
    acc_noise_ss = sum(r.acc_noise * int(r.keep.sum()) for r in rows)

    def columns(v_s):
        return np.hstack([np.vstack([r.friction(v_s, vsm) for r in rows]), M])

    def linear(v_s):
        X = columns(v_s)
        c = _solve(X, f, acc_col, acc_noise_ss)
        return c, float(np.sum((f - X @ c) ** 2))

    grid = np.geomspace(2.0e-4, 0.1, 61)
    best = int(np.argmin([linear(g)[1] for g in grid]))
    lo, hi = np.log(grid[max(best - 1, 0)]), np.log(grid[min(best + 1, len(grid) - 1)])
    r = optimize.minimize_scalar(lambda q: linear(math.exp(q))[1], bounds=(lo, hi),
                                 method='bounded', options=dict(xatol=1e-4))
    v_s = math.exp(r.x)
    c, _ = linear(v_s)
    F_c, dF, sigma_v = c[:3]
    X = columns(v_s)
    res = f - X @ c
    # the residual's Jacobian in (F_c, dF, ln v_s, sigma_v, the motion's) and its sandwich
    h = 1e-4
    d_vs = dF * (columns(v_s * math.exp(h))[:, 1] - columns(v_s * math.exp(-h))[:, 1]) / (2 * h)
    J = np.column_stack([X[:, 0], X[:, 1], d_vs, X[:, 2:]])
    H = J.T @ J
    offset = None
    if acc_col is not None:
        # the noise correction in the Hessian and the score (as the chamber rows' is)
        j = acc_col + 1
        H[j, j] -= acc_noise_ss
        offset = np.zeros(len(H))
        offset[j] = acc_noise_ss * c[acc_col]
    cov = _sandwich(J, res, H, block, offset)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    F_s = F_c + dF
    sd_Fs = math.sqrt(max(cov[0, 0] + cov[1, 1] + 2.0 * cov[0, 1], 0.0))
    pl = 'position_loop'
    est = {
        'F_c': Estimate('F_c', F_c, F_c - Z95 * sd[0], F_c + Z95 * sd[0], 'N', pl),
        'F_s': Estimate('F_s', F_s, F_s - Z95 * sd_Fs, F_s + Z95 * sd_Fs, 'N', pl),
        'v_s': Estimate('v_s', v_s, v_s * math.exp(-Z95 * sd[2]), v_s * math.exp(Z95 * sd[2]),
                        'm/s', pl),
        'sigma_v': Estimate('sigma_v', sigma_v, sigma_v - Z95 * sd[3], sigma_v + Z95 * sd[3],
                            'N*s/m', pl),
    }
    width = max(est['F_s'].relative_half_width(), est['v_s'].relative_half_width(),
                abs(Z95 * math.sqrt(cov[1, 1]) / dF) if dF else math.inf)
    # and the hump must reach the rows: at v_s·sqrt(ln 10) its share is down to a tenth
    reach = float(np.max(np.exp(-(v / v_s) ** 2))) if len(v) else 0.0
    if reach < 0.1:
        width = math.inf
    motion_cov = cov[4:, 4:]
    if hump == 'prior' or not width <= st.max_relative_interval:
        # the hump unresolved: its shape from the prior, its height with the identified level
        pF_c, pF_s, pv_s, _ = prior
        ratio = pF_s / pF_c if pF_c > 0.0 else 1.0
        Xp = columns(pv_s)
        Xf = np.column_stack([Xp[:, 0] + (ratio - 1.0) * Xp[:, 1], Xp[:, 2:]])
        ac = acc_col - 1 if acc_col is not None else None
        c = _solve(Xf, f, ac, acc_noise_ss)
        res = f - Xf @ c
        H = Xf.T @ Xf
        offset = None
        if ac is not None:
            H[ac, ac] -= acc_noise_ss
            offset = np.zeros(len(H))
            offset[ac] = acc_noise_ss * c[ac]
        cov = _sandwich(Xf, res, H, block, offset)
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
        F_c, sigma_v = c[0], c[1]
        c = np.concatenate([[F_c, 0.0, sigma_v], c[2:]])
        motion_cov = cov[2:, 2:]
        detail = ('the fitted hump lies below the slowest rows' if reach < 0.1 else
                  f'its 95 % interval ±{width * 100:.0f} % of its value' if width >
                  st.max_relative_interval else 'its interval beyond '
                  f'±{st.max_relative_interval * 100:.0f} % with the model\'s error')
        why = ('the Stribeck hump is not resolved (' + detail + '): too little motion near the '
               'Stribeck velocity (add the slow sine, scenarios/identification_friction.yaml)')
        est['F_c'] = Estimate('F_c', F_c, F_c - Z95 * sd[0], F_c + Z95 * sd[0], 'N', pl)
        est['sigma_v'] = Estimate('sigma_v', sigma_v, sigma_v - Z95 * sd[1],
                                  sigma_v + Z95 * sd[1], 'N*s/m', pl)
        est['F_s'] = Estimate('F_s', ratio * F_c, ratio * est['F_c'].low,
                              ratio * est['F_c'].high, 'N', pl, False,
                              why + f'; scaled with F_c as the controller\'s F_s/F_c = '
                              f'{ratio:.3g}')
        est['v_s'] = Estimate('v_s', pv_s, pv_s, pv_s, 'm/s', pl, False,
                              why + '; the controller\'s value kept')
    est.update(_motion_estimates(c[3:], motion_cov, free, hold, known))
    floor = sum(int(r.keep.sum()) * (r.force_noise + (c[acc_col] if acc_col is not None
                                                      else known.m_p) ** 2 * r.acc_noise)
                for r in rows) / len(res)
    speeds = np.abs(v)
    return (est, float(np.sqrt(np.mean(res ** 2))), len(v),
            (float(speeds.min()), float(speeds.max())), float(np.mean(res ** 2)) / floor)


def _motion_estimates(c, cov, free, hold, known: KnownRig) -> dict[str, Estimate]:
    """m_p, load_stiffness, load_force from the fitted motion coefficients (the constant column
    is F_0 + m_p·g where both are free: F_0 its difference) and the held ones as not
    identified, said why."""
    out = {}
    val = dict(zip(free, c))
    var = {n: cov[i, i] for i, n in enumerate(free)}
    if 'm_p' in val and 'load_force' in val:
        i, j = free.index('m_p'), free.index('load_force')
        g = known.g
        val['load_force'] -= g * val['m_p']
        var['load_force'] = cov[j, j] + g * g * cov[i, i] - 2.0 * g * cov[i, j]
    for n in MOTION:
        if n in hold:
            v = getattr(known, n)
            out[n] = Estimate(n, v, v, v, UNITS[n], 'position_loop', False,
                              'held at the controllers\' value (given as known)')
            continue
        half = Z95 * math.sqrt(max(var[n], 0.0))
        out[n] = Estimate(n, float(val[n]), val[n] - half, val[n] + half, UNITS[n],
                          'position_loop')
    return out
