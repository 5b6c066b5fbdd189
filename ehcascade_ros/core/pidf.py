"""Industrial baseline: PIDF position control with ΔP (differential pressure) stabilization and
command feed-forward, the structure of commercial servo-hydraulic test controllers.

    i_v = P·e + I·∫e dt + D·ė + F·ẋ_d - k_dp·HP(p_L),      e = x_d - x_p

clipped to ±rated current, with the integrator frozen while the output is clipped in the direction
the integrator would push (anti-windup). HP is a first-order high-pass (``pidf_dp_highpass`` Hz; 0 =
none) so the static load pressure (gravity) does not bias the ΔP term; the integrator takes the
static load instead.

Tuning rule (:func:`tune_pidf`), stated so nobody hand-picks the baseline to lose. From the
controller's nominal rig model, linearized at mid-stroke and p_L = 0, sampled exactly at the control
rate (zero-order hold) with the loop's latency (measurement + command delay, whole periods) and the
transducers' first-order filters:
 1. Flow gain K_q = C_v·sqrt((p_S - p_R)/2), hydraulic natural frequency
    w_h = sqrt(4·beta_e·A_p²/(V_tot·m_p)), V_tot = V_b + V_t (Merritt); the ΔP gain k_dp_max that
    would give the hydraulic mode the damping ``target_damping`` (0.5) without delay.
 2. Among k_dp = k_dp_max·{1, 0.95, ..., 0}, those whose delayed ΔP loop is stable with a gain
    margin of ``gain_margin`` (with latency, delayed ΔP feedback damps the mode less, and past a
    quarter of its period it excites it).
 3. For each, the loop gain P for a gain margin of ``gain_margin`` (2, i.e. 6 dB) on the sampled
    position loop (at the Nyquist frequency if its phase reaches -180 deg only there), and at most
    the P of a ``phase_margin`` (30 deg) phase margin; the k_dp with the largest P is taken. This
    is Merritt's K_v < 2·zeta_h·w_h criterion made exact for the spool, the sampling, the latency
    and the filters.
 4. I = P·w_c/10 (integral corner a decade under the gain-crossover frequency w_c); D = 0 (the ΔP
    term supplies the damping, and a derivative of the LVDT would amplify its noise);
    F = A_p/K_q, the current whose no-load flow moves the piston at ẋ_d (velocity feed-forward).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .kernel import kernel
from .reference import RefSample
from .rig import PlantParams
from .spec import param


class PidfTuning(NamedTuple):
    P: float            # A/m
    I: float            # A/(m·s)
    D: float            # A·s/m
    F: float            # A·s/m
    k_dp: float         # A/Pa
    w_h: float          # rad/s
    zeta_h: float
    gain_margin: float
    phase_margin_deg: float
    crossover: float    # rad/s


def plant_model(model: PlantParams) -> tuple[np.ndarray, np.ndarray]:
    """The rig linearized at mid-stroke and p_L = 0, as (A, B) of x' = A·x + B·u over the state
    [spool, spool', x, v, p_L] with the valve current u [A]: the spool's second-order lag, the
    flow K_q·spool into the chambers' compliance, the motion with viscous friction, leakage."""
    m = model
    wv = 2.0 * math.pi * m.valve_frequency
    Kq = m.C_v * math.sqrt((m.p_S - m.p_R) / 2.0)
    Ap = 0.5 * (m.A_b + m.A_t)
    Ch = m.beta_e * (1.0 / m.V_b + 1.0 / m.V_t)
    A = np.zeros((5, 5))
    B = np.zeros(5)
    A[0, 1] = 1.0
    A[1, 0] = -wv * wv
    A[1, 1] = -2.0 * m.valve_damping * wv
    B[1] = wv * wv
    A[2, 3] = 1.0
    A[3, 3] = -m.sigma_v / m.m_p
    A[3, 4] = Ap / m.m_p
    A[4, 0] = Ch * Kq
    A[4, 3] = -Ch * Ap
    A[4, 4] = -Ch * m.C_L
    return A, B


def sampled_responses(model: PlantParams, period: float, w: np.ndarray):
    """x and p_L at the samples per unit of a command held over each period (exact zero-order
    hold: the matrix exponential of the augmented system), at the frequencies w [rad/s]:
    (z = e^(jwT), G_x [m/A], G_p [Pa/A])."""
    import scipy.linalg
    A, B = plant_model(model)
    aug = np.zeros((6, 6))
    aug[:5, :5], aug[:5, 5] = A * period, B * period
    E = scipy.linalg.expm(aug)
    Phi, Gam = E[:5, :5], E[:5, 5]
    z = np.exp(1j * w * period)
    M = z[:, None, None] * np.eye(5)[None] - Phi[None]
    X = np.linalg.solve(M, np.broadcast_to(Gam.astype(complex), (len(z), 5))[..., None])[..., 0]
    return z, X[:, 2], X[:, 4]


def _winding(f: np.ndarray) -> int:
    """Encirclements of the origin by f along the upper half of the unit circle and its mirror."""
    ang = np.unwrap(np.angle(np.concatenate([np.conj(f[::-1]), f])))
    return int(round((ang[-1] - ang[0]) / (2.0 * math.pi)))


def _first_crossing(L: np.ndarray) -> int | None:
    """Index of the first frequency where the loop's phase reaches -180 deg."""
    idx = np.nonzero(np.unwrap(np.angle(L)) <= -math.pi)[0]
    return int(idx[0]) if len(idx) else None


def pidf_loops(model: PlantParams, period: float, k_dp: float, w: np.ndarray, latency: int = 0,
               lvdt_alpha: float = 1.0, pressure_alpha: float = 1.0, dp_highpass: float = 1.0):
    """The PIDF's loops on the sampled rig, broken at the valve command, with ``latency`` periods
    of measurement and command delay and the transducers' first-order filters (coefficients
    ``lvdt_alpha``, ``pressure_alpha``; 1: none): (L_dp, L_x) with L_dp = k_dp·HP·z^-L·G_p the ΔP
    loop and L_x = z^-L·H_x·G_x/(1 + L_dp) the position path per unit of P [m/A]."""
    z, Gx, Gp = sampled_responses(model, period, w)
    zi = 1.0 / z
    delay = zi ** latency
    Hx = lvdt_alpha / (1.0 - (1.0 - lvdt_alpha) * zi)
    Hp = pressure_alpha / (1.0 - (1.0 - pressure_alpha) * zi)
    if dp_highpass > 0.0:
        a = math.exp(-2.0 * math.pi * dp_highpass * period)
        HP = a * (1.0 - zi) / (1.0 - a * zi)
    else:
        HP = np.ones_like(z)
    L_dp = k_dp * HP * Hp * delay * Gp
    return L_dp, delay * Hx * Gx / (1.0 + L_dp)


@functools.lru_cache(maxsize=256)
def tune_pidf(model: PlantParams, control_rate: float, target_damping: float = 0.5,
              gain_margin: float = 2.0, latency: int = 0, lvdt_filter_frequency: float = 0.0,
              pressure_filter_frequency: float = 0.0, dp_highpass: float = 1.0,
              phase_margin: float = 30.0) -> PidfTuning:
    """The documented tuning rule (module docstring) applied to a nominal rig model, at the
    control rate [Hz], with ``latency`` periods of measurement and command delay and the
    transducer filters' corners [Hz] (0: none) in the loop. Cached (a study builds a scenario a
    run, and the rule is deterministic in its arguments)."""
    from .sensors import filter_coefficient
    m = model
    T = 1.0 / control_rate
    Ap = 0.5 * (m.A_b + m.A_t)
    V = m.V_b + m.V_t
    Kq = m.C_v * math.sqrt((m.p_S - m.p_R) / 2.0)
    w_h = math.sqrt(4.0 * m.beta_e * Ap * Ap / (V * m.m_p))
    root = math.sqrt(m.beta_e * m.m_p / V)
    zeta_visc = m.sigma_v / (4.0 * Ap) / root
    k_dp_damping = max(0.0, ((target_damping - zeta_visc) * Ap / root - m.C_L) / Kq)
    w = np.logspace(0, math.log10(math.pi / T), 4000)[:-1]   # up to the Nyquist frequency
    alphas = (filter_coefficient(lvdt_filter_frequency, T),
              filter_coefficient(pressure_filter_frequency, T))
    best = None
    # the ΔP gain: the one, up to the damping target's, that allows the most loop gain P with
    # the ΔP loop itself stable with the same gain margin (with latency, delayed ΔP feedback
    # damps the hydraulic mode less, and past a quarter of its period it excites it)
    for frac in np.linspace(1.0, 0.0, 21):
        k_dp = k_dp_damping * frac
        L_dp, Gx = pidf_loops(m, T, k_dp, w, latency, *alphas, dp_highpass)
        if k_dp > 0.0:
            if _winding(1.0 + L_dp) != 0:
                continue
            j = _first_crossing(L_dp)
            if j is not None and abs(L_dp[j]) * gain_margin >= 1.0:
                continue
        i = _first_crossing(Gx)
        if i is None:
            # the phase reaches -180 deg only at the Nyquist frequency (a slow rate, little
            # latency): the margin is taken there, where a sampled loop's response is real
            i = len(Gx) - 1
        P = float(1.0 / (gain_margin * abs(Gx[i])))
        # no more than the phase margin's: P·|G| = 1 where the phase is -(180 - margin) deg
        k = np.nonzero(np.unwrap(np.angle(Gx)) <= -math.pi + math.radians(phase_margin))[0]
        if len(k):
            P = min(P, float(1.0 / abs(Gx[k[0]])))
        if best is None or P > best[0]:
            best = (P, k_dp, Gx)
    if best is None:
        raise ValueError('tune_pidf: no delta-P gain leaves its loop stable')
    P, k_dp, G = best
    zeta_h = (Kq * k_dp + m.C_L) / Ap * root + zeta_visc
    phase = np.unwrap(np.angle(G))
    mag = P * np.abs(G)
    c = np.nonzero(mag <= 1.0)[0][0]
    pm = 180.0 + math.degrees(float(phase[c]))
    wc = float(w[c])
    return PidfTuning(P=P, I=P * wc / 10.0, D=0.0, F=Ap / Kq, k_dp=k_dp, w_h=w_h, zeta_h=zeta_h,
                      gain_margin=gain_margin, phase_margin_deg=pm, crossover=wc)


def _default_tuning() -> PidfTuning:
    """The rule on the default rig at its default rate, latency and transducer filters (the
    parameters' defaults; the rate-aware design retunes it for the node's own)."""
    from .rig import FILTER_FREQUENCY, MEASUREMENT_DELAY
    return tune_pidf(PlantParams(), 2000.0, latency=MEASUREMENT_DELAY,
                     lvdt_filter_frequency=FILTER_FREQUENCY,
                     pressure_filter_frequency=FILTER_FREQUENCY)


_DEFAULT = _default_tuning()


@dataclass(frozen=True)
class PidfParams:
    pidf_P: float = param(round(_DEFAULT.P, 4), 'A/m', 'proportional gain (tuning rule, see docs)',
                          lo=0.0, hi=1.0e6, source='derived')
    pidf_I: float = param(round(_DEFAULT.I, 2), 'A/(m*s)', 'integral gain (tuning rule)', lo=0.0,
                          hi=1.0e9, source='derived')
    pidf_D: float = param(0.0, 'A*s/m', 'derivative gain (0: the dP term damps)', lo=0.0, hi=1.0e3,
                          source='derived')
    pidf_F: float = param(round(_DEFAULT.F, 6), 'A*s/m', 'velocity feed-forward gain A_p/K_q',
                          lo=0.0, hi=1.0e3, source='derived')
    pidf_k_dp: float = param(float(f'{_DEFAULT.k_dp:.4g}'), 'A/Pa', 'delta-P stabilization gain',
                             lo=0.0, hi=1.0e-3, source='derived')
    pidf_dp_highpass: float = param(1.0, 'Hz', 'corner of the high-pass on delta-P (0: none)',
                                    lo=0.0, hi=1000.0, source='estimate')
    pidf_integral_limit: float = param(0.05, 'A', 'limit of the integral term', lo=0.0, hi=10.0)
    rated_current: float = param(0.05, 'A', 'command limit (rated valve current)', lo=0.0,
                                 lo_open=True, hi=10.0, source='estimate')


class PidfOutput(NamedTuple):
    current: float
    error: float
    integral: float     # integral term [A]
    dp_term: float      # -k_dp·HP(p_L) [A]
    limited: bool


class Pidf:
    """Discrete PIDF at the control period; params may be replaced between samples."""

    def __init__(self, params: PidfParams, control_period: float):
        self.params = params
        self.T = control_period
        self.integral = 0.0
        self._hp = 0.0
        self._prev_pL = None
        self.current_limit_hits = 0

    def state(self) -> tuple:
        """(integral, ΔP high-pass, has a previous p_L, that p_L): :func:`pidf_step`'s state."""
        return (self.integral, self._hp, self._prev_pL is not None,
                0.0 if self._prev_pL is None else self._prev_pL)

    def advance(self, integral: float, hp: float, p_L: float, limited: bool) -> None:
        """Keep the state :func:`pidf_step` returned for the sample of load pressure p_L."""
        self.integral, self._hp, self._prev_pL = integral, hp, p_L
        self.current_limit_hits += limited

    def update(self, ref: RefSample, x_p: float, v_p: float, p_L: float) -> PidfOutput:
        out, integral, hp = pidf_step(self.params, self.T, *self.state(), ref, x_p, v_p, p_L)
        self.advance(integral, hp, p_L, out.limited)
        return out


@kernel
def pidf_step(p: PidfParams, T: float, integral: float, hp: float, has_prev: bool,
              prev_pL: float, ref: RefSample, x_p: float, v_p: float, p_L: float):
    """One sample of the PIDF (module docstring); hp is the ΔP high-pass state, prev_pL the
    previous sample's p_L. Returns (output, integral, hp)."""
    e = ref.x - x_p
    de = ref.v - v_p
    if p.pidf_dp_highpass > 0.0:
        a = math.exp(-2.0 * math.pi * p.pidf_dp_highpass * T)
        hp = 0.0 if not has_prev else a * (hp + p_L - prev_pL)
    else:
        hp = p_L
    dp_term = -p.pidf_k_dp * hp
    lim = p.pidf_integral_limit
    trial = min(lim, max(-lim, integral + p.pidf_I * e * T))
    u = p.pidf_P * e + trial + p.pidf_D * de + p.pidf_F * ref.v + dp_term
    ir = p.rated_current
    limited = not -ir <= u <= ir
    if limited:
        u = ir if u > 0.0 else -ir
        # anti-windup: keep the integrator unless the step moves it back from the limit
        if abs(trial) < abs(integral):
            integral = trial
    else:
        integral = trial
    return PidfOutput(u, e, integral, dp_term, limited), integral, hp
