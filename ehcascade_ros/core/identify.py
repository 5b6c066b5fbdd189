"""Identification of the rig's model from what the rig measures: the LVDT, the two chamber
pressures and the current that reached the valve (optionally the supply-port transducer).

Equation error, in the paper's model (core/plant.py), integrated over each control period:

    A_b·Δx = C_v·∫s dt·√(p_S - p_b) - C_L·∫(p_b - p_t) dt - (V_b + A_b·x)/β_e·Δp_b   (b chamber)
    A_t·Δx = C_v·∫s dt·√(p_t - p_R) - C_L·∫(p_b - p_t) dt + (V_t - A_t·x)/β_e·Δp_t   (t chamber)
    s'' = w_v²·(i - s) - 2·ζ_v·w_v·s'                                               (spool)
    m_p·ẍ = A_b·p_b - A_t·p_t - m_p·g - F_L - F_f(v)                               (7)

(the orifice roots with reversed ports for s < 0). Given the spool (w_v, ζ_v) the chamber rows
are linear in (C_v, C_L, 1/β_e): the spool is found by an outer search over the least-squares
residual corrected for the transducers' noise in the pressure differences (its variance
estimated from the recording); at the spool found, a periodic excitation's rows are solved by
instrumental variables (each row's regressors one period back: the closed loop's answer to the
noise is not in them), others by the corrected least squares. The motion equation gives the
mass, the specimen's stiffness, the static load and the friction law (core/identify_motion.py).
Intervals: cluster-robust (blocks of samples) sandwich covariances. What is checked before an
estimate is reported (its schema's range, the structure): core/identify_checks.py. The method,
its tolerances and measurements are in the manual (doc/identification.md).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from scipy import linalg, optimize, signal


Z95 = 1.959963984540054          # two-sided 95 % quantile of the normal distribution


@dataclass(frozen=True)
class KnownRig:
    """What identification takes as known: the acquisition (rate, delay, filters: the rig's
    configuration) and the actuator's geometry (its drawing), as the controllers hold them; the
    mass and the load are the controllers' too, estimated unless held (Settings.hold). SI
    units."""
    rate: float = 2000.0                        # Hz
    measurement_delay: int = 1                  # periods
    lvdt_filter_frequency: float = 1000.0       # Hz (0: none)
    pressure_filter_frequency: float = 1000.0   # Hz (0: none)
    p_atm: float = 101325.0                     # Pa
    A_b: float = 4.8e-4                         # m²
    A_t: float = 4.8e-4                         # m²
    V_b: float = 4.5e-5                         # m³
    V_t: float = 4.5e-5                         # m³
    m_p: float = 12.0                           # kg
    g: float = 9.81                             # m/s²
    load_force: float = 0.0                     # N
    load_stiffness: float = 0.0                 # N/m
    load_damping: float = 0.0                   # N·s/m
    p_S: float = 21.0e6                         # Pa gauge (without a supply transducer)
    p_R: float = 0.0                            # Pa gauge
    rated_current: float = 0.05                 # A: the valve's input clip
    friction_smoothing_velocity: float = 2.0e-3  # m/s, the tanh of the friction law (fixed)
    valve_frequency: float = 240.0              # Hz, the search's start
    valve_damping: float = 1.1                  # 1, the search's start


@dataclass(frozen=True)
class Settings:
    """The method's own choices (see the manual for why these values)."""
    band: float = 300.0             # Hz: zero-phase low-pass of the chamber rows
    friction_band: float = 100.0    # Hz: zero-phase low-pass of the motion rows
    block: float = 0.1              # s: the blocks of the cluster-robust covariance
    skip: float = 0.1               # s: left out at each end of a recording (filters settling)
    min_motion: float = 1.0e-3      # m: a recording whose position spans less is refused
    pressure_margin: float = 0.5e6  # Pa: rows with a chamber this near 0 or p_S are left out
    max_relative_interval: float = 0.25   # 95 % half-width over the value above which a
    #                                 parameter is refused (C_L: reported, never refused)
    friction_min_speed: float = 3.0     # × the smoothing velocity: slower rows are left out
    model_error: bool = True        # widen the intervals by the estimates' change with the band
    hold: tuple = ()                # motion parameters (identify_motion.MOTION) held at the
    #                                 controllers' values instead of estimated (a known mass)


class NotExcited(ValueError):
    """The recording does not excite what identification needs (says what and why)."""


@dataclass
class Signals:
    """One recording's signals at the sample instants, the sensor chain undone: x [m], gauge
    p_b, p_t [Pa], the valve's current [A] over each period, p_S(t) [Pa gauge] or None."""
    x: np.ndarray
    p_b: np.ndarray
    p_t: np.ndarray
    valve: np.ndarray
    p_s: np.ndarray | None
    name: str = ''
    noise: dict = field(default_factory=dict)     # per channel, estimated [m] / [Pa]
    period: float | None = None     # s: the excitation's period (the reference repeats), or None


@dataclass
class Estimate:
    name: str
    value: float
    low: float            # 95 % interval
    high: float
    unit: str
    node: str             # the controller node whose parameter it is
    identified: bool = True
    reason: str = ''      # why not identified

    def widen(self, sd: float) -> None:
        """Add a standard deviation ``sd`` of its own to each side of the interval."""
        d = Z95 * sd
        self.low = self.value - math.hypot(self.value - self.low, d)
        self.high = self.value + math.hypot(self.high - self.value, d)

    def relative_half_width(self) -> float:
        return 0.5 * (self.high - self.low) / abs(self.value) if self.value else math.inf


@dataclass
class Identification:
    estimates: dict[str, Estimate]
    residuals: dict[str, float]      # RMS of each equation's residual, with units in the key
    rows: dict[str, int]
    noise: dict[str, float]
    notes: list[str] = field(default_factory=list)
    #: per equation, its residual's square sum over the transducers' noise floor [1]
    residual_ratios: dict[str, float] = field(default_factory=dict)
    #: the structure check's findings (core/identify_checks.py), each a dict: equation, figure,
    #: level, text
    structure_warnings: list[dict] = field(default_factory=list)

    def identified(self) -> dict[str, Estimate]:
        return {k: e for k, e in self.estimates.items() if e.identified}


# --- the sensor chain undone -------------------------------------------------------------------

def unfilter(y: np.ndarray, cutoff: float, period: float) -> np.ndarray:
    """The inverse of the transducers' discrete first-order filter (core/sensors.py): the
    samples before the filter (their noise included)."""
    if cutoff <= 0.0:
        return y.copy()
    a = math.exp(-2.0 * math.pi * cutoff * period)
    u = y.copy()
    u[1:] = (y[1:] - a * y[:-1]) / (1.0 - a)
    return u


def white_noise_sigma(y: np.ndarray, period: float) -> float:
    """The white noise's standard deviation of a sampled signal, from its spectral floor in the
    top fifth of the band (where the rig's dynamics leave little but the transducer's noise):
    the median of Welch's one-sided PSD there, which is 2·σ²·T for white noise."""
    n = min(1024, len(y) // 4)
    f, p = signal.welch(y, fs=1.0 / period, nperseg=n)
    top = f > 0.8 * f[-1]
    return math.sqrt(float(np.median(p[top & (f < f[-1])])) / (2.0 * period))


def condition(x_meas, p_b_abs, p_t_abs, valve, known: KnownRig, p_s_abs=None,
              name: str = '', period: float | None = None) -> Signals:
    """A recording's readings at the instants they were taken: shifted by the measurement delay
    (the reading of sample k is the state of sample k - d), unfiltered, gauge; the valve's
    current clipped as the valve clips it. ``period``: the reference's (its excitation_period)."""
    T, d = 1.0 / known.rate, known.measurement_delay
    arrays = [np.asarray(a, dtype=float) for a in (x_meas, p_b_abs, p_t_abs, valve)]
    n = min(len(a) for a in arrays)
    if p_s_abs is not None:
        p_s_abs = np.asarray(p_s_abs, dtype=float)
        n = min(n, len(p_s_abs))
    for label, a in zip(('x_meas', 'p_b_abs', 'p_t_abs', 'valve_command'), arrays):
        if not np.all(np.isfinite(a[:n])):
            bad = int(np.argmax(~np.isfinite(a[:n])))
            raise NotExcited(f'{name or "recording"}: {label} is not finite at sample {bad}: '
                             f'identification needs every sample')
    x, pb, pt, u = (a[:n] for a in arrays)
    x = unfilter(x, known.lvdt_filter_frequency, T)[d:]
    pb = unfilter(pb, known.pressure_filter_frequency, T)[d:] - known.p_atm
    pt = unfilter(pt, known.pressure_filter_frequency, T)[d:] - known.p_atm
    ps = None
    if p_s_abs is not None:
        ps = unfilter(p_s_abs[:n], known.pressure_filter_frequency, T)[d:] - known.p_atm
    u = np.clip(u[:n - d], -known.rated_current, known.rated_current)
    noise = {'lvdt [m]': white_noise_sigma(x, T), 'p_b [Pa]': white_noise_sigma(pb, T),
             'p_t [Pa]': white_noise_sigma(pt, T)}
    return Signals(x, pb, pt, u, ps, name, noise, period)


def run_signals(result, known: KnownRig, name: str = '') -> Signals:
    """:func:`condition` of an in-process run (runner.RunResult): its measured LVDT and chamber
    pressures (gauge), the valve's current, its reference's period."""
    from .reference import excitation_period
    s = result.series
    return condition(s['x_meas'], s['p_b'] + known.p_atm, s['p_t'] + known.p_atm, s['valve'],
                     known, name=name, period=excitation_period(result.scenario.reference))


# --- the spool and the chamber rows ------------------------------------------------------------

def spool_integral(valve: np.ndarray, frequency: float, damping: float,
                   period: float) -> np.ndarray:
    """∫s dt over each period [A·s] of the spool's exact response to the held current (the
    plant propagates the spool exactly too): the spool state augmented by its integral."""
    w = 2.0 * math.pi * frequency
    m = np.zeros((4, 4))
    m[:3, :3] = [[0.0, 1.0, 0.0], [-w * w, -2.0 * damping * w, 0.0], [1.0, 0.0, 0.0]]
    m[1, 3] = w * w
    e = linalg.expm(m * period)
    ad, bd = e[:2, :2], e[:2, 3]
    # (s, s') by their own recursion; the integral's increment is linear in them and the input
    out = []
    for row in ((1.0, 0.0), (0.0, 1.0)):
        num, den = signal.ss2tf(ad, bd[:, None], np.array([row]), np.zeros((1, 1)))
        out.append(signal.lfilter(num[0], den, valve))
    c = e[2, :2]
    return c[0] * out[0] + c[1] * out[1] + e[2, 3] * valve


def _root(dp: np.ndarray) -> np.ndarray:
    return np.sign(dp) * np.sqrt(np.abs(dp))


def _lowpass(band: float, period: float):
    return signal.butter(4, band, fs=1.0 / period, output='sos')


def _difference_noise_gain(sos) -> float:
    """Σ g² of the forward difference followed by the zero-phase low-pass: the variance of the
    filtered difference of unit white noise."""
    n = 4001
    d = np.zeros(n)
    d[n // 2], d[n // 2 + 1] = -1.0, 1.0
    return float(np.sum(signal.sosfiltfilt(sos, d) ** 2))


class ChamberRows:
    """The chamber rows of one recording: what does not depend on the spool computed once; the
    flow column per spool."""

    def __init__(self, s: Signals, known: KnownRig, st: Settings):
        self.s, self.known = s, known
        T = 1.0 / known.rate
        self.T = T
        self.sos = _lowpass(st.band, T)
        mid = lambda a: 0.5 * (a[1:] + a[:-1])     # noqa: E731
        self.pbm, self.ptm = mid(s.p_b), mid(s.p_t)
        xm = mid(s.x)
        self.psm = mid(s.p_s) if s.p_s is not None else np.full_like(xm, known.p_S)
        vb, vt = known.V_b + known.A_b * xm, known.V_t - known.A_t * xm
        dpl = T * mid(s.p_b - s.p_t)
        f = lambda a: signal.sosfiltfilt(self.sos, a)     # noqa: E731
        self.leak = np.concatenate([f(-dpl), f(-dpl)])
        self.compress = np.concatenate([f(-vb * np.diff(s.p_b)), f(vt * np.diff(s.p_t))])
        self.y = np.concatenate([f(known.A_b * np.diff(s.x)), f(known.A_t * np.diff(s.x))])
        n = len(xm)
        skip = int(round(st.skip * known.rate))
        keep = np.zeros(n, bool)
        keep[skip:n - skip] = True
        margin = st.pressure_margin
        for p in (self.pbm, self.ptm):
            keep &= (p > margin) & (p < self.psm - margin)
        self.keep = np.concatenate([keep, keep])
        # the instruments: each row's regressors one excitation period earlier, where the
        # recording holds two (the periodic response repeats; the noise, and the closed loop's
        # answer to it, do not)
        self.lag = None
        if s.period is not None and 0 < round(s.period * known.rate) <= (n - 2 * skip) // 2:
            self.lag = int(round(s.period * known.rate))
            k = np.concatenate([np.arange(self.lag, n), n + np.arange(self.lag, n)])
            self.iv_rows = k[self.keep[k] & self.keep[k - self.lag]]
        # the variance the transducers' noise adds to the compressibility column's square sum
        gain = _difference_noise_gain(self.sos)
        nb, nt = s.noise['p_b [Pa]'] ** 2, s.noise['p_t [Pa]'] ** 2
        self.noise_ss = gain * (nb * np.sum(vb[keep] ** 2) + nt * np.sum(vt[keep] ** 2))
        # and the LVDT's to the left side's (the structure check's noise floor)
        self.lvdt_ss = gain * s.noise['lvdt [m]'] ** 2 * (known.A_b ** 2 + known.A_t ** 2) \
            * int(np.sum(keep))
        self.n_rows = int(np.sum(self.keep))

    def flow(self, frequency: float, damping: float, split: bool = False,
             lap: float = 0.0) -> list[np.ndarray]:
        """The flow column (C_v's), or with ``split`` two: the opening's positive part and its
        negative part (C_v by direction); ``lap`` [A]: a spool overlap, taken out of the
        period's mean opening (exact where the opening does not cross the band in a period)."""
        k = self.known
        i = spool_integral(self.s.valve[:-1], frequency, damping, self.T)
        if lap > 0.0:
            band = lap * self.T
            i = np.where(np.abs(i) > band, i - np.sign(i) * band, 0.0)
        rb = np.where(i >= 0.0, _root(self.psm - self.pbm), _root(self.pbm - k.p_R))
        rt = np.where(i >= 0.0, _root(self.ptm - k.p_R), _root(self.psm - self.ptm))
        f = lambda a: signal.sosfiltfilt(self.sos, a)     # noqa: E731
        if not split:
            return [np.concatenate([f(i * rb), f(i * rt)])]
        pos = i >= 0.0
        return [np.concatenate([f(np.where(m, i * rb, 0.0)), f(np.where(m, i * rt, 0.0))])
                for m in (pos, ~pos)]

    def matrix(self, frequency: float, damping: float, split: bool = False, lap: float = 0.0):
        X = np.column_stack([*self.flow(frequency, damping, split, lap), self.leak,
                             self.compress])
        return X[self.keep], self.y[self.keep]

    def instrumented(self, frequency: float, damping: float, split: bool = False,
                     lap: float = 0.0):
        """(X, y, Z) of the rows that have an instrument, Z their regressors one period back."""
        X = np.column_stack([*self.flow(frequency, damping, split, lap), self.leak,
                             self.compress])
        k = self.iv_rows
        return X[k], self.y[k], X[k - self.lag]


def residual_ratio(r: np.ndarray, theta: np.ndarray, noise_ss: float, rows) -> float:
    """The chamber residual's square sum over the floor the transducers' noise alone puts
    under it (the pressures' through the compressibility column θ[-1], the LVDT's on the left
    side): ~1 where the model explains the recording (core/identify_checks.py)."""
    floor = theta[-1] ** 2 * noise_ss + sum(rw.lvdt_ss for rw in rows)
    return float(r @ r) / floor if floor > 0.0 else math.inf


def corrected_ls(X: np.ndarray, y: np.ndarray, noise_ss: float):
    """Least squares with the noise's share of the compressibility column's square sum taken
    out (bias-compensated: the noise is in a regressor); returns θ and the corrected cost."""
    sc = np.abs(X).max(axis=0)
    sc[sc == 0.0] = 1.0
    Xs = X / sc
    G = Xs.T @ Xs
    G[-1, -1] -= noise_ss / sc[-1] ** 2       # the compressibility column is the last
    b = Xs.T @ y
    ths = np.linalg.solve(G, b)
    return ths / sc, float(y @ y - b @ ths)


def _blocks(n: int, size: int) -> list[slice]:
    size = max(1, size)
    return [slice(i, min(n, i + size)) for i in range(0, n, size)]


def _sandwich(J: np.ndarray, r: np.ndarray, H: np.ndarray, block: int,
              offset: np.ndarray | None = None) -> np.ndarray:
    """Cluster-robust covariance H⁻¹·(Σ_b g_b g_bᵀ)·H⁻ᵀ of an estimator whose score over the
    rows of block b is g_b = J_bᵀ r_b (minus its block's share of ``offset``): an M-estimator's
    (J its residual's Jacobian, H = JᵀJ) or instrumental variables' (J the instruments, H = JᵀX)."""
    n = len(r)
    blocks = _blocks(n, block)
    d = np.sqrt(np.abs(np.diag(H)))
    if not np.all(d > 0.0) or np.linalg.cond(H / np.outer(d, d)) > 1e12:
        # a direction the rows do not determine: no finite interval (the caller refuses it)
        return np.full(H.shape, np.inf)
    Hinv = np.linalg.inv(H)
    B = np.zeros_like(H)
    for b in blocks:
        g = J[b].T @ r[b]
        if offset is not None:
            g = g - offset * (b.stop - b.start) / n
        B += np.outer(g, g)
    return Hinv @ B @ Hinv.T


# --- the hydraulics ----------------------------------------------------------------------------

#: where the spool's search may look, as (log frequency [Hz], log damping [1]) ranges: 5 Hz to
#: 5 kHz, damping 0.05 to 20 (the schema's valve_damping range and beyond)
SPOOL_SEARCH = ((math.log(5.0), math.log(5000.0)), (math.log(0.05), math.log(20.0)))


def identify_hydraulics(signals: list[Signals], known: KnownRig, st: Settings = Settings(),
                        start: tuple[float, float] | None = None, split: bool = False,
                        lap: float = 0.0):
    """(estimates, residual RMS [m³/s], rows, the residual's square sum over its noise floor [1])
    of C_v, C_L, β_e and the spool's w_v, ζ_v; the search from ``start`` (frequency [Hz],
    damping) with a simplex of ±2 % where given, else from the controllers' values. ``split``:
    C_v by direction, C_v·(1 ± a), so also ``flow_gain_asymmetry`` a (C_v the directions' mean);
    ``lap`` [A]: the spool's overlap, taken as known."""
    rows = [ChamberRows(s, known, st) for s in signals]
    noise_ss = sum(r.noise_ss for r in rows)
    p = 4 if split else 3                 # the linear parameters; the compressibility's last

    def stacked(q):
        f, z = math.exp(q[0]), math.exp(q[1])
        parts = [r.matrix(f, z, split, lap) for r in rows]
        return np.vstack([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    lo, hi = np.array(SPOOL_SEARCH).T

    def cost(q):
        # outside the search's box (a search on a noisy recording may wander off), the cost at
        # its edge, raised with the distance to it
        qc = np.clip(q, lo, hi)
        X, y = stacked(qc)
        c = corrected_ls(X, y, noise_ss)[1]
        return c + abs(c) * 100.0 * float(np.sum((q - qc) ** 2))

    q0 = np.log(start if start is not None else [known.valve_frequency, known.valve_damping])
    scale = cost(q0)
    options = dict(xatol=1e-4, fatol=1e-10, maxfev=600)
    if start is not None:
        options['initial_simplex'] = q0 + np.array([[0.0, 0.0], [0.02, 0.0], [0.0, 0.02]])
    res = optimize.minimize(lambda q: cost(q) / scale, q0, method='Nelder-Mead',
                            options=options)
    q = np.clip(res.x, lo, hi)
    at_edge = bool(np.any(np.isclose(q, lo, rtol=0, atol=1e-3) | np.isclose(q, hi, rtol=0,
                                                                               atol=1e-3)))
    X, y = stacked(q)
    theta, _ = corrected_ls(X, y, noise_ss)
    r = y - X @ theta
    # the residual's square sum over what the transducers' noise alone puts in it (the
    # structure check, core/identify_checks.py): ~1 where the model explains the recording
    ratio = residual_ratio(r, theta, noise_ss, rows)
    # the residual's Jacobian in (C_v, C_L, 1/β_e, ln w_v, ln ζ_v), the spool's by differences
    J = np.empty((len(y), p + 2))
    J[:, :p] = -X
    h = 1e-4
    for j in range(2):
        dq = np.zeros(2)
        dq[j] = h
        Xp, _ = stacked(q + dq)
        Xm, _ = stacked(q - dq)
        J[:, p + j] = -((Xp - Xm) @ theta) / (2.0 * h)
    scale_p = np.abs(np.concatenate([theta, [1.0, 1.0]]))
    scale_p[scale_p == 0.0] = 1.0
    # in parameters scaled to their values (θ = scale·p): the corrected cost's Hessian and its
    # score's noise share
    Js = J * scale_p
    H = Js.T @ Js
    c = p - 1
    H[c, c] -= noise_ss * scale_p[c] ** 2
    offset = np.zeros(p + 2)
    offset[c] = noise_ss * theta[c] * scale_p[c]
    block = int(round(st.block * known.rate))
    cov = _sandwich(Js, r, H, block, offset) * np.outer(scale_p, scale_p)
    sd = np.sqrt(np.diag(cov))
    cov_lin = cov[:p, :p]
    if all(rw.lag is not None for rw in rows):
        theta, cov_lin = _instrumented(rows, q, cov[p:, p:], block, split, lap)
        sd[:p] = np.sqrt(np.diag(cov_lin))
    f, z = math.exp(q[0]), math.exp(q[1])
    est = {}
    if split:                 # the directions' C_v: their mean and a, by the delta method
        cp, cn = theta[0], theta[1]
        C_v, a = 0.5 * (cp + cn), (cp - cn) / (cp + cn)
        g_a = np.array([2.0 * cn, -2.0 * cp]) / (cp + cn) ** 2
        sd_c = math.sqrt(0.25 * float(np.sum(cov_lin[:2, :2])))
        sd_a = math.sqrt(max(float(g_a @ cov_lin[:2, :2] @ g_a), 0.0))
        est['flow_gain_asymmetry'] = Estimate('flow_gain_asymmetry', a, a - Z95 * sd_a,
                                              a + Z95 * sd_a, '1', 'force_loop')
    else:
        C_v, sd_c = theta[0], sd[0]
    C_L, inv_beta = theta[p - 2], theta[p - 1]
    est = {
        'C_v': Estimate('C_v', C_v, C_v - Z95 * sd_c, C_v + Z95 * sd_c, 'm^3/(s*A*sqrt(Pa))',
                        'force_loop'),
        'C_L': Estimate('C_L', C_L, C_L - Z95 * sd[p - 2], C_L + Z95 * sd[p - 2], 'm^3/(s*Pa)',
                        'force_loop'),
        'beta_e': _reciprocal('beta_e', inv_beta, sd[p - 1], 'Pa', 'force_loop'),
        'valve_frequency': Estimate('valve_frequency', f, f * math.exp(-Z95 * sd[p]),
                                    f * math.exp(Z95 * sd[p]), 'Hz', 'force_loop'),
        'valve_damping': Estimate('valve_damping', z, z * math.exp(-Z95 * sd[p + 1]),
                                  z * math.exp(Z95 * sd[p + 1]), '1', 'force_loop'),
        **est,
    }
    if at_edge:
        for e in est.values():
            e.identified = False
            e.reason = (f'the spool\'s search ended at its bound ({f:.4g} Hz, damping {z:.3g}): '
                        f'the recording does not determine the spool (too noisy, or too little '
                        f'content near its frequency), nor what depends on it')
    return est, float(np.sqrt(np.mean(r ** 2))), sum(r.n_rows for r in rows), ratio


def _iv(rows, q, split=False, lap=0.0):
    """θ = (ZᵀX)⁻¹Zᵀy over the instrumented rows at the spool q (log frequency, log damping),
    and (X, y, Z, the columns' scale)."""
    f, z = math.exp(q[0]), math.exp(q[1])
    parts = [rw.instrumented(f, z, split, lap) for rw in rows]
    X, y, Z = (np.concatenate([p[i] for p in parts]) for i in range(3))
    sc = np.abs(X).max(axis=0)
    sc[sc == 0.0] = 1.0
    return np.linalg.solve((Z / sc).T @ (X / sc), (Z / sc).T @ y) / sc, X, y, Z, sc


def _instrumented(rows, q, cov_spool: np.ndarray, block: int, split: bool = False,
                  lap: float = 0.0):
    """(C_v, C_L, 1/β_e) (``split``: C_v by direction, two) by instrumental variables at the
    searched spool, and their covariance: the cluster-robust IV covariance, plus the spool's (its
    covariance carried through the estimate's slope in q, by central differences)."""
    theta, X, y, Z, sc = _iv(rows, q, split, lap)
    Zs = Z / sc
    cov = _sandwich(Zs, y - X @ theta, Zs.T @ (X / sc), block) / np.outer(sc, sc)
    h = 1e-4
    slope = np.column_stack([(_iv(rows, q + dq, split, lap)[0]
                              - _iv(rows, q - dq, split, lap)[0])
                             / (2.0 * h) for dq in (np.array([h, 0.0]), np.array([0.0, h]))])
    return theta, cov + slope @ cov_spool @ slope.T


def _reciprocal(name, inv, sd, unit, node) -> Estimate:
    """An estimate of 1/θ with its interval mapped through the reciprocal (unbounded where the
    interval of θ reaches 0)."""
    lo, hi = inv - Z95 * sd, inv + Z95 * sd
    value = 1.0 / inv if inv > 0.0 else math.inf
    return Estimate(name, value, 1.0 / hi if hi > 0.0 else math.inf,
                    1.0 / lo if lo > 0.0 else math.inf, unit, node)


#: the parameters identified, the hydraulics' (the motion equation's: core/identify_motion.py)
HYDRAULICS = ('C_v', 'beta_e', 'C_L', 'valve_frequency', 'valve_damping')


def __getattr__(name):
    # the motion equation's names, from their module (imported late: it imports this one)
    from . import identify_motion
    if name in ('FRICTION', 'MOTION', 'FRICTION_SPEEDS', 'friction_model', 'friction_error',
                'identify_motion'):
        return getattr(identify_motion, name)
    raise AttributeError(name)


# --- the whole ---------------------------------------------------------------------------------

def check_excitation(s: Signals, st: Settings) -> None:
    """Refuse a recording in which the piston hardly moved (a constant reference): nothing in
    it separates the parameters."""
    span = float(np.percentile(s.x, 99.5) - np.percentile(s.x, 0.5))
    if span < st.min_motion:
        raise NotExcited(
            f'{s.name or "recording"}: the position spans {span * 1e3:.3f} mm (99 % of its '
            f'samples), below {st.min_motion * 1e3:g} mm: no excitation (a constant reference?); '
            f'record an excitation run (config/scenarios/identification.yaml)')


#: what a stage's numerics may raise on a recording its model does not fit (a singular system,
#: a search run off to infinities, too few rows): the stage's parameters are then left
#: unidentified, said why, and the other stage goes on
NUMERICAL = (np.linalg.LinAlgError, ValueError, FloatingPointError, ZeroDivisionError,
             OverflowError)
#: the parameters whose value may be 0 on a rig (no leakage, no specimen, no static load): a
#: relative interval means nothing there; they are left out where their interval holds 0
ABSOLUTE = ('C_L', 'load_force', 'load_stiffness', 'flow_gain_asymmetry', 'spool_overlap')

def identify(signals: list[Signals], known: KnownRig, st: Settings = Settings(),
             prior: tuple = (150.0, 200.0, 5.0e-3, 1000.0)) -> Identification:
    """The model's estimates from one or more conditioned recordings (:func:`condition`);
    ``prior``: the controllers' (F_c, F_s, v_s, sigma_v), for a Stribeck hump not resolved.
    Raises NotExcited for a recording without motion; any other failure leaves the stage's
    parameters unidentified, with the reason."""
    from . import identify_checks as checks
    from .identify_motion import FRICTION, MOTION, identify_motion
    from .identify_valve import by_direction, overlap
    for s in signals:
        check_excitation(s, st)
    # the model's error, which no noise statistic holds: what the estimates move by when the
    # equations are filtered to 2/3 of the band (a right model does not care), added to the
    # interval as a standard deviation of its own
    narrow = dataclasses.replace(st, band=st.band * 2 / 3, friction_band=st.friction_band * 2 / 3)
    residuals, rows, ratios, notes = {}, {}, {}, []
    try:
        hyd, r_h, n_h, ratios['chambers'] = identify_hydraulics(signals, known, st)
        if st.model_error:
            spool = (hyd['valve_frequency'].value, hyd['valve_damping'].value)
            widen(hyd, identify_hydraulics(signals, known, narrow, spool)[0])
        residuals['chambers [m^3/s]'], rows['chambers'] = r_h, n_h
        for stage in (by_direction, overlap):      # the valve's structure, where it shows
            if ratios['chambers'] > checks.STRUCTURE_LEVEL:
                hyd, note = stage(signals, known, st, narrow, hyd, ratios)
                notes.append(note)
    except NUMERICAL as exc:
        hyd = checks.unsolved(HYDRAULICS, 'force_loop', 'the chamber equations', exc)
    hold = tuple(st.hold)

    def motion_stage(hold):
        """The motion equation's estimates and (residual, rows, ratio, notes), or its failure."""
        def motion(hump, widened):
            out = identify_motion(signals, known, st, prior, hump, hold)
            if widened:
                widen(out[0], identify_motion(signals, known, narrow, prior, hump, hold)[0])
            return out
        try:
            mot, r_f, n_f, speeds, ratio_f = motion('fit', False)
            if st.model_error:
                mot, r_f, n_f, speeds, ratio_f = motion(
                    'fit' if mot['v_s'].identified else 'prior', True)
                if mot['v_s'].identified and not max(mot['F_s'].relative_half_width(),
                                                     mot['v_s'].relative_half_width()) \
                        <= st.max_relative_interval:
                    mot, r_f, n_f, speeds, ratio_f = motion('prior', True)  # hump unresolved
        except NUMERICAL as exc:
            return checks.unsolved(FRICTION + MOTION, 'position_loop', 'the motion equation',
                                   exc), None
        _screen(mot, st)
        return mot, (r_f, n_f, ratio_f, [
            f'friction fitted over {speeds[0] * 1e3:.1f} to {speeds[1] * 1e3:.0f} mm/s',
            f'sigma_v holds any specimen damping beyond the controllers\' load_damping '
            f'({known.load_damping:g} N*s/m): both are ∝ velocity, one column of the motion '
            f'equation, so their split is not identified'])
    mot, fit = motion_stage(hold)
    if fit is not None and 'm_p' not in hold and not mot['m_p'].identified:
        # the recording does not determine the mass: the controllers' as the prior, the rest
        # fitted again with it
        why = mot['m_p'].reason
        hold = hold + ('m_p',)
        mot, fit = motion_stage(hold)
        mot['m_p'].reason = (why + f'; held at the controllers\' {known.m_p:g} kg, the rest of '
                             f'the motion equation fitted with it')
    if fit is not None:
        residuals['motion [N]'], rows['motion'], ratios['motion'] = fit[:3]
        notes += fit[3]
    est = {**hyd, **mot}
    if all(s.p_s is not None for s in signals):
        # the supply transducer measures p_S: its mean, the interval from the blocks' means
        ps = np.concatenate([s.p_s for s in signals])
        block = max(1, int(round(st.block * known.rate)))
        means = np.array([ps[b].mean() for b in _blocks(len(ps), block)])
        half = Z95 * means.std(ddof=1) / math.sqrt(len(means)) if len(means) > 1 else math.inf
        m = float(ps.mean())
        est['p_S'] = Estimate('p_S', m, m - half, m + half, 'Pa', 'force_loop')
    _screen(est, st)
    noise = {}
    for s in signals:
        for k, v in s.noise.items():
            noise[k] = max(noise.get(k, 0.0), v)
    warnings = checks.structure_warnings(ratios, hold)
    return Identification(est, residuals, rows, noise, notes, ratios, warnings)


def _screen(est: dict[str, Estimate], st: Settings) -> None:
    """Leave unidentified, with the reason, what the nodes' schema refuses (first: said so
    whatever else), what the recording does not determine to ±max_relative_interval, and the
    parameters that may be 0 whose interval holds 0."""
    from . import identify_checks as checks
    checks.check_ranges(est)
    for name, e in est.items():
        width = e.relative_half_width()
        if name in ABSOLUTE or not e.identified:
            continue        # leakage is a few % of the flows: reported, kept or not by the user
        if not (width <= st.max_relative_interval):
            e.identified = False
            e.reason = (f'its 95 % interval is ±{width * 100:.0f} % of the value (limit '
                        f'±{st.max_relative_interval * 100:.0f} %): ' + _why(name))
    for name in ABSOLUTE:
        e = est.get(name)
        if e is not None and e.identified and e.low <= 0.0 <= e.high:
            e.identified = False
            e.reason = ('its 95 % interval contains 0: ' + {
                'C_L': 'the leakage is below what the recording resolves',
                'load_force': 'no static force beyond the weight that the recording resolves',
                'load_stiffness': 'no specimen stiffness that the recording resolves'}[name]
                + '; the controller keeps its own')


def widen(est: dict, other: dict) -> None:
    for name, e in est.items():
        if e.identified and other[name].identified:
            e.widen(abs(other[name].value - e.value))


def _why(name: str) -> str:
    return {
        'C_v': 'the valve hardly opened',
        'beta_e': 'the pressures hardly changed faster than the piston moved: excite higher '
                  'frequencies',
        'valve_frequency': 'the current has too little content near the spool\'s frequency: '
                           'excite up to ~150 Hz (the identification scenario\'s multisine)',
        'valve_damping': 'the current has too little content near the spool\'s frequency',
        'm_p': 'too little acceleration in the recording: excite faster components (or give '
               'the mass as known)',
        'F_c': 'too little motion at low speed', 'F_s': 'too little motion near the Stribeck '
        'velocity (a slow sine)', 'v_s': 'too little motion near the Stribeck velocity',
        'sigma_v': 'too little spread of speeds',
    }.get(name, 'the recording does not excite it')
