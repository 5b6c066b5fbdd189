"""Gain design: the rate-aware design every loop runs at start-up (``gain_design: rate_aware``), and
the design helper for the sliding gain, eq (18).

Rate-aware design (:func:`cascade_design`, :func:`design_gains`): from the control rate 1/T, the
loop's latency L = measurement_delay + command_delay periods and the controller's model,

    τ_L = (L + ½)·T                           the latency with the hold's half period
    k_o = min(800 1/s, 1/T)                     the force loop's rate (K/Φ)                    (G1)
    ω_n = k_o/3.2,  ζ = 1:  k_p = m_p·ω_n²,  k_v = 2·ζ·m_p·ω_n    the position loop          (G2)
    K = k_o·Φ;   λ_a = min(ω_n/4, 1/(15·τ_L))   the adaptation rate, (V2) off if τ_L > 2.5 ms (G3)
    k_o <- lower where the force loop's spool model leaves the loop k_o/s less phase or gain   (G4)
           margin than the rig sheet's spool at (G1)'s k_o (a slower or less damped valve;
           the position loop keeps (G2))

(G1): the ceiling is the spool's and the oil column's, 1/T keeps the sampled sliding loop's decay
per period 1 - k_o·T non-negative; latency does not lower k_o (the force loop predicts over it, and
a slower inner loop measured worse, tripping at 500 Hz: manual, "Gains for the rate and the
delay"). At 2 kHz with one period of latency k_o = 800 1/s and the position loop is 40 Hz, near
the paper's simulation set (1000 1/s, 50 Hz, chosen for no latency). The PIDF has its rule
(:func:`.pidf.tune_pidf`) with the same latency and transducer filters.

The sliding gain's bound, eq (18):

    K >= delta_g·(eta + delta_f) + |1 - delta_g|·sup|Ḟ_pd - f̂_F|                            (18)
    |f̂_F - f_F| <= delta_f,     1/delta_g <= ĝ_F/g_F <= delta_g                              (19)

From relative bounds on the true beta_e, C_v, p_S, C_L around the controller's estimates, and an
operating envelope (stroke, |v_p|, |p_L|, |Ḟ_pd|, a velocity measurement error), the bounds delta_f
and delta_g are found by evaluating f_F and g_F (eqs (9), (10)) over the corners of the parameter box
and a grid of the envelope (f_F is linear in v_p and p_L, and g_F's ratio is monotonic in each
parameter, so the extremes lie on the corners in those directions; x_p is gridded).
"""

from __future__ import annotations

import functools
import math
import itertools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .force_loop import ForceLoopParams
from .hydraulics import f_pL, g_pL
from .spec import param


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


#: the adaptation's rate as a fraction of the position loop's natural frequency sqrt(k_p/m_p):
#: time-scale separation (the estimates move several times slower than the error dynamics that
#: drive them); 1/15 left a 0.2 s transient in the metrics window, 2/5 diverged with one period of
#: command delay (manual). A design choice checked on the nominal model, the paper's perturbations
#: and the Monte Carlo's rigs
ADAPTATION_BANDWIDTH_FRACTION = 1.0 / 4.0


#: the inner loop's gain uncertainty that no estimate adapts: the bulk modulus (it scales f_F and
#: g_F alike, eqs 3-4), as bounded by :class:`Uncertainty` for the eq (18) design
INNER_GAIN_UNCERTAINTY = 1.0 + Uncertainty().beta_e


def limit_cycles(current, rate: float, settle: int) -> bool:
    """The command rings: its spectrum above 100 Hz (the valve and the oil column) holds more than
    half the peak of its spectrum below 20 Hz (the 5 Hz test signal and its harmonics), after
    ``settle`` samples. Measured on the nominal model: 0.03-0.10 while the loop is stable, 1.7 and
    more once it limit-cycles (at 215-230 Hz); the threshold sits between."""
    i = np.asarray(current[settle:], dtype=float)
    spec = np.abs(np.fft.rfft(i - i.mean()))
    f = np.fft.rfftfreq(len(i), 1.0 / rate)
    return bool(spec[f > 100.0].max() > 0.5 * spec[f < 20.0].max())


def inner_loop_gain_margin(values: dict, step: float = 0.02, largest: float = 3.0) -> float:
    """The largest factor on K (Φ kept, so K/Φ too), scanned in ``step`` from 1, at which the
    scenario ``values`` (layered params, as :func:`.config.layered_params` gives; the nominal
    model) does not limit-cycle yet; ``largest`` if it never does up to there, 1 - ``step`` if it
    already does at 1. K is the one given, or the rate-aware design's. Runs the in-process
    runner."""
    from .runner import Scenario, run_scenario
    K = values['force_loop'].get('K')
    if K is None:
        K = Scenario.from_values(values, 'gain_margin').force.K
    kappa = 1.0
    while kappa <= largest + 1e-9:
        v = {node: dict(vals) for node, vals in values.items()}
        v['force_loop']['K'] = K * kappa
        sc = Scenario.from_values(v, 'gain_margin')
        r = run_scenario(sc)
        rate = sc.common.control_rate
        if r.metrics.get('interlock') or limit_cycles(r.series['current'], rate,
                                                     int(round(2.0 * sc.report.metrics_start
                                                               * rate))):
            return round(kappa - step, 10)
        kappa = round(kappa + step, 10)
    return largest


# --- the rate-aware design -----------------------------------------------------------------------

K_O_MAX = 800.0            # 1/s: (G1)'s ceiling, the spool's and the oil column's: at 900 1/s a
#                            rig with a bulk modulus 25 % above the estimate and a mass 20 %
#                            below limit-cycled (its oil column 25 % faster); the inner loop's
#                            gain margins at this design: the manual, control.md
K_O_PER_RATE = 1.0         # k_o·T at most: the sampled sliding loop's decay per period 1 - k_o·T
#                            stays >= 0 (deadbeat at the limit, no sign-alternating overshoot)
INNER_OUTER_RATIO = 3.2    # k_o/ω_n, the paper's (1000 1/s against 50 Hz)
POSITION_DAMPING = 1.0     # ζ of the position loop, the paper's simulation set
ADAPTATION_LATENCY_FACTOR = 15.0   # λ_a ≤ 1/(15·τ_L)
VALVE_GAIN_LATENCY = 2.5e-3        # s: (V2) adapts only below this τ_L (above, measured: its
#                                    estimate drifts to a bound on the nominal model)


@dataclass(frozen=True)
class GainDesignParams:
    gain_design: str = param(
        'rate_aware', '', 'how the loop\'s gains are set: rate_aware (designed at start-up from '
        'the control rate, the measurement and command delays, the sensor chain and the model; '
        'a gain given in a params file or with -p is kept, and the log says what the design '
        'gives) or fixed (the values given, e.g. the paper\'s sets)',
        choices=('rate_aware', 'fixed'), read_only=True)


#: the spool K_O_MAX was set for (the rig sheet's: 240 Hz, damping 1.1): a slower valve model gets
#: the k_o at which its phase lag is this spool's at the rate's k_o (G4)
REFERENCE_SPOOL = (240.0, 1.1)


def spool_phase_lag(omega: float, frequency: float, damping: float) -> float:
    """The phase lag [rad] of the spool s'' = w²(i - s) - 2ζw·s' at omega [rad/s] (0..pi,
    increasing with omega)."""
    r = omega / (2.0 * math.pi * frequency)
    return math.atan2(2.0 * damping * r, 1.0 - r * r)


def valve_limited_k_o(k_o: float, frequency: float, damping: float) -> float:
    """(G4): the force loop's k_o [1/s] for the valve model (frequency [Hz], damping), at most the
    rate's k_o, such that the loop k_o/s through the spool keeps the margins it has through
    :data:`REFERENCE_SPOOL` at the rate's k_o: its phase (the spool lags no more at k_o; by
    bisection, to 1e-9 relative) and its gain (-180° where the spool lags 90°, at its natural
    frequency, where |G| = 1/(2ζ): the margin 2ζ·ω_v/k_o). An underdamped spool is bound by the
    gain, a slow well-damped one by the phase. A valve no slower keeps the rate's k_o."""
    fr, zr = REFERENCE_SPOOL
    by_gain = k_o * (frequency * damping) / (fr * zr)
    target = spool_phase_lag(k_o, fr, zr)
    if spool_phase_lag(k_o, frequency, damping) <= target:
        by_phase = k_o
    else:
        lo, hi = 0.0, k_o
        while hi - lo > 1e-9 * k_o:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if spool_phase_lag(mid, frequency, damping) <= target else (lo, mid)
        by_phase = lo
    return min(k_o, by_phase, by_gain)


class CascadeDesign(NamedTuple):
    k_o: float            # 1/s
    omega_n: float        # rad/s
    k_p: float            # N/m
    k_v: float            # N·s/m
    adaptation_rate: float  # λ_a [1/s]
    valve_gain_adaptation: bool


def latency_time(rate: float, latency: int) -> float:
    """τ_L [s] of (G1): the latency in periods with the hold's half period."""
    return (latency + 0.5) / rate


def cascade_design(rate: float, latency: int, mass: float) -> CascadeDesign:
    """(G1)-(G3) at the control rate [Hz], the latency [periods] and the moving mass [kg]."""
    tau = latency_time(rate, latency)
    k_o = min(K_O_MAX, K_O_PER_RATE * rate)                                        # (G1)
    w = k_o / INNER_OUTER_RATIO                                                    # (G2)
    lam = min(ADAPTATION_BANDWIDTH_FRACTION * w, 1.0 / (ADAPTATION_LATENCY_FACTOR * tau))
    return CascadeDesign(k_o, w, mass * w * w, 2.0 * POSITION_DAMPING * mass * w, lam,
                         tau <= VALVE_GAIN_LATENCY)


#: the parameters the rate-aware design sets, per node
DESIGNED = {
    'position_loop': ('k_p', 'k_v', 'friction_adaptation_rate', 'pidf_P', 'pidf_I', 'pidf_F',
                      'pidf_k_dp'),
    'force_loop': ('K', 'k_o', 'valve_gain_adaptation_rate'),
}


@functools.lru_cache(maxsize=8)
def _design_velocity(duration: float = 1.2) -> np.ndarray:
    """ẋ_d [m/s] of the shipped test signal (the reference's defaults) after its ramp-in: the
    signal level the adaptation rates are scaled to."""
    from .reference import Reference, ReferenceParams
    ref = Reference(ReferenceParams())
    ts = np.arange(ReferenceParams().ramp_time, duration, 1e-3)
    return np.array([ref(float(t)).v for t in ts])


#: designs already made, by node and parameter values (a study's points mostly vary the plant,
#: not the loops' parameters the design reads): at most this many are kept
_DESIGNS: dict = {}
_DESIGNS_KEPT = 256


def design_gains(node: str, values: dict) -> dict:
    """The rate-aware design's values for ``node`` ('position_loop' or 'force_loop') from its
    parameter values (every parameter of the node, as :func:`.config.build_groups` takes them):
    {parameter: designed value} for the names of :data:`DESIGNED`. A pure function of its
    arguments, so its results are kept (a Monte Carlo's 10,000 points design once)."""
    key = (node, tuple(sorted((k, tuple(v) if isinstance(v, list) else v)
                              for k, v in values.items())))
    try:
        hit = _DESIGNS.get(key)
    except TypeError:               # a value that cannot be hashed: design anew
        hit, key = None, None
    if hit is None:
        hit = _design_gains(node, values)
        if key is not None:
            if len(_DESIGNS) >= _DESIGNS_KEPT:
                _DESIGNS.pop(next(iter(_DESIGNS)))
            _DESIGNS[key] = hit
    return dict(hit)


def _design_gains(node: str, values: dict) -> dict:
    from .friction import friction_force
    rate = float(values['control_rate'])
    latency = int(values['command_delay']) + int(values['measurement_delay'])
    mass = float(values['m_p'])
    cd = cascade_design(rate, latency, mass)
    vd = _design_velocity()
    out: dict = {}
    if node == 'position_loop':
        out['k_p'], out['k_v'] = cd.k_p, cd.k_v
        fr = [friction_force(float(v), values['F_c'], values['F_s'], values['v_s'],
                             values['sigma_v'], values['friction_smoothing_velocity'])
              for v in vd]
        ms = float(np.mean(np.square(fr)))
        out['friction_adaptation_rate'] = cd.adaptation_rate * cd.k_v / ms if ms > 0.0 else 0.0
        from .pidf import tune_pidf
        from .rig import PlantParams
        A = float(values['A_p'])
        model = PlantParams(m_p=mass, A_b=A, A_t=A, sigma_v=float(values['sigma_v']))
        tu = tune_pidf(model, rate, latency=latency,
                       lvdt_filter_frequency=float(values['lvdt_filter_frequency']),
                       pressure_filter_frequency=float(values['pressure_filter_frequency']),
                       dp_highpass=float(values['pidf_dp_highpass']))
        out.update(pidf_P=tu.P, pidf_I=tu.I, pidf_F=tu.F, pidf_k_dp=float(tu.k_dp))
    elif node == 'force_loop':
        k_o = valve_limited_k_o(cd.k_o, float(values['valve_frequency']),
                                float(values['valve_damping']))                     # (G4)
        out['k_o'] = k_o
        out['K'] = k_o * float(values['phi'])
        A = float(values['A_p'])
        coupling = A * float(values['beta_e']) * (A / float(values['V_b'])
                                                  + A / float(values['V_t']))
        ms = float(np.mean(np.square(coupling * vd)))
        out['valve_gain_adaptation_rate'] = (cd.adaptation_rate * k_o / ms
                                             if cd.valve_gain_adaptation and ms > 0.0 else 0.0)
    else:
        raise ValueError(f'no gain design for {node}')
    return out


class DesignReport(NamedTuple):
    node: str
    designed: dict         # {parameter: the design's value}
    kept: dict             # {parameter: the value given by hand, kept}

    def lines(self) -> list[str]:
        out = []
        for k, v in self.designed.items():
            if k in self.kept:
                out.append(f'{k} set by hand: {self.kept[k]:.6g} kept (the design gives {v:.6g})')
            else:
                out.append(f'{k} = {v:.6g}')
        return out


def apply_design(node: str, values: dict, given) -> tuple[dict, DesignReport | None]:
    """``values`` (every parameter of the node) with the rate-aware design's values in place of
    the designed parameters not in ``given`` (the names set by hand: a params file, -p), when
    the node's ``gain_design`` is rate_aware; else as they are. Returns (values, report or None)."""
    if node not in DESIGNED or values.get('gain_design', 'rate_aware') != 'rate_aware':
        return values, None
    designed = design_gains(node, values)
    out = dict(values)
    kept = {}
    for k, v in designed.items():
        if k in given:
            kept[k] = values[k]
        else:
            out[k] = v
    return out, DesignReport(node, designed, kept)
