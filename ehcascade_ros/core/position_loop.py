"""Outer position loop: feedback + feed-forward desired pressure force, eq (20), and its derivative.

    F_pd = m_p·ẍ_d - k_v·(ẋ_p - ẋ_d) - k_p·(x_p - x_d) + F̂_L + F̂_f + m_p·g             (20)

F̂_f is the controller's friction model (:mod:`.friction`) evaluated at the desired velocity (default)
or at the loop's velocity; F̂_L = F_L0 + k_L·x_p + c_L·ẋ_p is its load model (zero by default, as the
paper's inertia-only rig). x_p, ẋ_p are the loop's motion estimate at the instant the readings were
taken (the observer's, :mod:`.observer`, by default).

Ḟ_pd, which the force loop needs, is computed without differentiating any measured signal:

    Ḟ_pd = m_p·x⃛_d - k_v·(â_p - ẍ_d) - k_p·(ẋ_p - ẋ_d) + dF̂_L/dt + dF̂_f/dt

with the piston acceleration taken from the model and the measured pressures,
    â_p = (A_p·p_L - F̂_L - F̂_f - m_p·g) / m_p                                            (14)
dF̂_L/dt = k_L·ẋ_p + c_L·â_p, and dF̂_f/dt = F̂_f'(v)·(ẍ_d or â_p) from the friction model's
analytic slope. The reference supplies x⃛_d analytically.

Latency: the readings reach the loop ``measurement_delay`` md periods after they were taken and the
command acts ``command_delay`` d periods after it was computed. With ``predict`` on and md + d > 0,
eq (20) is written for the instant the command acts, t + d·T: its feed-forward terms (m_p·ẍ_d, F̂_f,
the reference's derivatives in Ḟ_pd) at the reference there, its feedback terms on the tracking
error at the readings' instant t - md·T (the reference there by its Taylor series, (R1)):

    F_pd = m_p·ẍ_d(t+dT) - k_v·(ẋ_p - ẋ_d(t-mdT)) - k_p·(x_p - x_d(t-mdT)) + F̂_L
           + F̂_f(ẋ_d(t+dT)) + m_p·g                                                      (20')

with â_p of the readings' instant (eq (14) with F̂_f at ẋ_d(t-mdT), plus the observer's disturbance
force). The force loop carries the motion over the latency with its commands in flight (:mod:`.predictor`),
from â_p and â_p at the horizon's end, the friction there (``accel_ahead``). Evaluating the
feedback at a predicted motion instead made the two loops predict different motions: at 500 Hz
that tripped every run (manual, "Control on the rig as built").

Adaptive friction (``friction_adaptation``, the adaptive_robust controller; not in the paper): the
friction estimate of eqs (14) and (20) is scaled by an on-line estimate ϑ_f, adapted by a gradient
law on the filtered tracking error and projected onto [friction_scale_min, friction_scale_max]
(the adaptive robust control structure of Bin Yao and co-workers, with eq (20) as its robust part):

    z     = (ẋ_p - ẋ_d) + (k_p/k_v)·(x_p - x_d)            (at the readings' instant)       (A1)
    dϑ_f/dt = Proj(-Γ_f·F̂_f(v)·z)      (0 at a bound when it points outward)               (A2)
    F_pd  = eq (20) with ϑ_f·F̂_f;  Ḟ_pd gains F̂_f(v)·dϑ_f/dt                               (A3)

With ϑ_f at 1 and the adaptation off, (A3) is eq (20) bit for bit. Γ_f comes from the rate-aware
design, :func:`.gain_design.design_gains` (a rate from the nominal model, not a fit).

Disturbance compensation (``disturbance_compensation`` c, not in the paper; 0 by default): the
motion observer's disturbance force f̂ (:mod:`.observer`: friction, load and mass the model does
not know, (F̂_L - F_L) + (F̂_f - F_f) of eq (21)) is cancelled in the desired force,

    F_pd = eq (20) - c·f̂                                                                  (D1)

so the error of eq (21) is driven by what f̂ misses (its lag), not by the mismatch's size. It
needs the observer (velocity_source observer); with c = 0 it is eq (20) bit for bit.

The PIDF baseline with latency compares the LVDT with the reference at the readings' instant and
feeds the velocity forward at the instant the command acts.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import math

from .friction import friction_force, friction_slope
from .pidf import Pidf, PidfParams, pidf_step
from .projection import projected_step
from .reference import RefSample, shift_reference
from .sensors import filtered
from .kernel import kernel
from .spec import param
from .velocity import VelocityEstimator, VelocityParams


@dataclass(frozen=True)
class PositionLoopParams:
    mode: str = param('cascade', '', 'cascade (eq 20, drives the force loop) or pidf (industrial '
                      'baseline, drives the valve directly)', choices=('cascade', 'pidf'),
                      read_only=True)
    k_p: float = param(1.1e6, 'N/m', 'position gain k_p (paper simulation set)', lo=0.0, hi=1.0e10,
                       source='paper')
    k_v: float = param(7000.0, 'N*s/m', 'velocity gain k_v (paper simulation set)', lo=0.0,
                       hi=1.0e8, source='paper')
    m_p: float = param(12.0, 'kg', 'moving mass the controller assumes', lo=0.0, lo_open=True,
                       hi=1.0e5, source='paper')
    A_p: float = param(4.8e-4, 'm^2', 'piston area, for the model-based acceleration', lo=0.0,
                       lo_open=True, hi=1.0, source='estimate')
    g: float = param(9.81, 'm/s^2', 'gravity (actuator vertical, x_p up)', lo=0.0, hi=20.0,
                     source='paper')
    F_c: float = param(150.0, 'N', 'Coulomb friction estimate', lo=0.0, hi=1.0e6, source='estimate')
    F_s: float = param(200.0, 'N', 'static friction estimate', lo=0.0, hi=1.0e6, source='estimate')
    v_s: float = param(5.0e-3, 'm/s', 'Stribeck velocity estimate', lo=0.0, lo_open=True, hi=10.0,
                       source='estimate')
    sigma_v: float = param(1000.0, 'N*s/m', 'viscous friction estimate', lo=0.0, hi=1.0e7,
                           source='estimate')
    friction_smoothing_velocity: float = param(2.0e-3, 'm/s', 'tanh velocity scale of the friction '
                                               'estimate', lo=0.0, lo_open=True, hi=1.0,
                                               source='estimate')
    friction_velocity: str = param('desired', '', 'velocity at which the friction estimate is '
                                   'evaluated: desired (x_d dot) or measured',
                                   choices=('desired', 'measured'))
    load_force: float = param(0.0, 'N', 'load estimate F_L, constant part', lo=-1.0e7, hi=1.0e7,
                              source='paper')
    load_stiffness: float = param(0.0, 'N/m', 'load estimate F_L, stiffness part', lo=0.0,
                                  hi=1.0e10, source='paper')
    load_damping: float = param(0.0, 'N*s/m', 'load estimate F_L, damping part', lo=0.0, hi=1.0e8,
                                source='paper')
    predict: bool = param(True, '', 'with latency (measurement_delay + command_delay > 0): write '
                          'eq (20) for the instant the command acts, feedback on the error at the '
                          'readings\' instant (the PIDF: its error there, its velocity '
                          'feed-forward at the command\'s instant); false: the readings as if '
                          'current and the command acting at once')
    friction_adaptation: bool = param(False, '', 'adapt the friction estimate on line (A1-A3, '
                                      'the adaptive_robust controller); false: eq (20) as it is')
    friction_adaptation_rate: float = param(
        1.075, '1/(N*m)', 'adaptation gain Gamma_f of the friction scale (A2): the '
        'rate-aware design sets it (lambda_a*k_v/<F_f^2>, core.gain_design.design_gains); this '
        'default is that rule at the paper\'s simulation gains, for gain_design fixed', lo=0.0,
        hi=1.0e3, source='estimate')
    friction_scale_min: float = param(0.4, '1', 'lower projection bound of the friction scale '
                                      '(estimate: true friction x0.5..2 of the estimate, with a '
                                      'margin)', lo=0.0, hi=1.0, source='estimate')
    friction_scale_max: float = param(2.2, '1', 'upper projection bound of the friction scale '
                                      '(estimate)', lo=1.0, hi=100.0, source='estimate')
    disturbance_compensation: float = param(
        0.0, '1', 'share of the motion observer\'s disturbance force (friction, load and mass '
        'the model does not know) that eq (20) cancels: F_pd - c*f_hat (not in the paper; 0: '
        'eq (20) as the paper writes it)', lo=0.0, hi=1.0)
    acceleration_output: str = param(
        'model', '', 'the acceleration /desired_force carries to the force loop (vector.z), which '
        'its valve step leads with: model (eq 14 at the readings) or desired (x_d ddot at the '
        'instant the command acts)', choices=('model', 'desired'))



class DesiredForce(NamedTuple):
    F_pd: float       # desired pressure force [N]
    dF_pd: float      # its time derivative [N/s]
    F_f: float        # friction estimate used [N]
    accel: float      # model-based piston acceleration [m/s²]


@kernel
def friction_estimate(p: PositionLoopParams, v: float) -> float:
    """F̂_f(v) [N], the controller's friction model with its estimates."""
    return friction_force(v, p.F_c, p.F_s, p.v_s, p.sigma_v, p.friction_smoothing_velocity)


@kernel
def friction_estimate_slope(p: PositionLoopParams, v: float) -> float:
    """dF̂_f/dv [N·s/m] at v."""
    return friction_slope(v, p.F_c, p.F_s, p.v_s, p.sigma_v, p.friction_smoothing_velocity)


@kernel
def model_acceleration(p: PositionLoopParams, x_p: float, v_p: float, p_L: float,
                       friction_scale: float = 1.0) -> float:
    """Eq (14) with the controller's estimates: (A_p·p_L - F̂_L - F̂_f(ẋ_p) - m_p·g)/m_p [m/s²]
    (F̂_f times ``friction_scale``, ϑ_f of (A3))."""
    F_L = p.load_force + p.load_stiffness * x_p + p.load_damping * v_p
    F_f = friction_estimate(p, v_p)
    if friction_scale != 1.0:
        F_f *= friction_scale
    return (p.A_p * p_L - F_L - F_f - p.m_p * p.g) / p.m_p                            # (14)


@kernel
def observer_input(p: PositionLoopParams, x_p: float, v_p: float, p_L: float,
                   friction_scale: float, v_friction: float) -> float:
    """(O1) without the disturbance: eq (14) with the friction estimate at ``v_friction``
    [m/s²]."""
    F_L = p.load_force + p.load_stiffness * x_p + p.load_damping * v_p
    return (p.A_p * p_L - F_L - friction_scale * friction_estimate(p, v_friction)
            - p.m_p * p.g) / p.m_p


@kernel
def desired_force(p: PositionLoopParams, ref: RefSample, x_p: float, v_p: float,
                  p_L: float, friction_scale: float = 1.0) -> DesiredForce:
    """Eq (20) and its derivative; positions [m], velocities [m/s], load pressure p_L [Pa];
    ``friction_scale`` ϑ_f of (A3) (1: eq (20) as the paper writes it)."""
    F_L = p.load_force + p.load_stiffness * x_p + p.load_damping * v_p
    accel = model_acceleration(p, x_p, v_p, p_L, friction_scale)                      # (14)
    if p.friction_velocity == 'desired':
        F_f = friction_estimate(p, ref.v)
        dF_f = friction_estimate_slope(p, ref.v) * ref.a
    else:
        F_f = friction_estimate(p, v_p)
        dF_f = friction_estimate_slope(p, v_p) * accel
    if friction_scale != 1.0:
        F_f *= friction_scale
        dF_f *= friction_scale
    dF_L = p.load_stiffness * v_p + p.load_damping * accel
    F_pd = (p.m_p * ref.a - p.k_v * (v_p - ref.v) - p.k_p * (x_p - ref.x) + F_L + F_f
            + p.m_p * p.g)                                                            # (20)
    dF_pd = p.m_p * ref.j - p.k_v * (accel - ref.a) - p.k_p * (v_p - ref.v) + dF_L + dF_f
    return DesiredForce(F_pd, dF_pd, F_f, accel)


@kernel
def desired_force_ahead(p: PositionLoopParams, ref: RefSample, ref_then: RefSample, x_p: float,
                        v_p: float, accel: float, friction_scale: float) -> DesiredForce:
    """Eq (20') and its derivative: the feed-forward at ``ref`` (the instant the command acts),
    the feedback on the error at the readings' instant (``ref_then``, the state x_p, v_p and the
    acceleration estimate ``accel`` [m/s²] there)."""
    F_L = p.load_force + p.load_stiffness * x_p + p.load_damping * v_p
    F_f = friction_scale * friction_estimate(p, ref.v)
    dF_f = friction_scale * friction_estimate_slope(p, ref.v) * ref.a
    dF_L = p.load_stiffness * v_p + p.load_damping * accel
    F_pd = (p.m_p * ref.a - p.k_v * (v_p - ref_then.v) - p.k_p * (x_p - ref_then.x) + F_L + F_f
            + p.m_p * p.g)                                                            # (20')
    dF_pd = (p.m_p * ref.j - p.k_v * (accel - ref_then.a) - p.k_p * (v_p - ref_then.v) + dF_L
             + dF_f)
    return DesiredForce(F_pd, dF_pd, F_f, accel)


class PositionOutput(NamedTuple):
    F_pd: float          # desired pressure force [N] (NaN in pidf mode)
    dF_pd: float         # its derivative [N/s] (NaN in pidf mode)
    F_f: float           # friction estimate [N] (NaN in pidf mode)
    accel: float         # acceleration estimate â at the readings' instant, eq (14) [m/s²]
    current: float       # valve current [A] in pidf mode, NaN in cascade mode
    error: float         # x_d - x_p at the readings' instant [m]
    velocity: float      # the loop's velocity at the readings' instant [m/s]
    pidf_integral: float  # [A] (NaN in cascade mode)
    pidf_dp_term: float  # [A] (NaN in cascade mode)
    limited: bool        # pidf command clipped
    x_pred: float        # position eq (20) was evaluated at [m]: the estimate's, plus the
    #                      reference's advance over the latency with (20')
    v_pred: float        # velocity eq (20) was evaluated at [m/s], likewise
    friction_scale: float = 1.0   # ϑ_f the law used (A3) [1]; 1 without adaptation
    force_loop_accel: float = math.nan  # what /desired_force vector.z carries [m/s²]: accel, or
    #                                     ẍ_d where eq (20) was evaluated (acceleration_output)
    position: float = math.nan   # the loop's position estimate at the readings' instant [m]
    accel_ahead: float = math.nan  # â at the end of the latency with the friction there [m/s²]
    #                                (the force loop's prediction); accel without latency


class PositionController:
    """The outer loop as the node and the runner run it: the motion estimate (the observer, the
    LVDT differentiator or the ideal sensor), then eq (20) (cascade) or the PIDF baseline.
    ``set_params`` takes effect from the next :meth:`update`.

    ``sensors`` is the sensor chain the controller knows (:class:`.rig.SensorChainParams`): the
    observer's noise model and the measurement delay md; with the command delay d the loop's
    latency is md + d periods (module docstring)."""

    def __init__(self, params: PositionLoopParams, pidf: PidfParams, velocity: VelocityParams,
                 control_period: float, command_delay: int = 0, sensors=None, observer=None):
        from .observer import MotionObserver, ObserverParams
        from .rig import SensorChainParams
        self.params, self.pidf_params = params, pidf
        self.sensors = sensors if sensors is not None else SensorChainParams()
        self.observer_params = observer if observer is not None else ObserverParams()
        self.velocity = VelocityEstimator(velocity, control_period)
        self.observer = (MotionObserver(self.observer_params, self.sensors, params.m_p, params.A_p,
                                        control_period)
                         if velocity.velocity_source == 'observer' else None)
        self.pidf = Pidf(pidf, control_period)
        self.command_delay = command_delay
        self.latency = command_delay + self.sensors.measurement_delay      # periods
        self.age = self.sensors.measurement_delay * control_period        # the readings' [s]
        self.period = control_period
        self.friction_scale = 1.0                          # ϑ_f of (A2), kept across changes
        self.friction_scale_bound_hits = 0                 # samples the projection held it
        # the cascade takes the transducers' readings before their filter (the PIDF's rule has
        # the filter in its loop)
        from .sensors import Unfilter, filter_coefficient
        self.unfilter = (Unfilter(self.sensors.pressure_filter_frequency, control_period)
                         if params.mode == 'cascade' else None)
        # the PIDF compares the LVDT with the reference as the LVDT would read it (its filter)
        self.lvdt_alpha = filter_coefficient(self.sensors.lvdt_filter_frequency, control_period)
        self.seen = (0.0, False)

    def set_params(self, params: PositionLoopParams, pidf: PidfParams,
                   velocity: VelocityParams | None = None, observer=None) -> None:
        self.params, self.pidf_params = params, pidf
        self.pidf.params = pidf
        if velocity is not None:
            self.velocity.set_params(velocity, self.period)
        if observer is not None:
            self.observer_params = observer
        if self.observer is not None:
            self.observer.set_params(self.observer_params, self.sensors, params.m_p, params.A_p,
                                     self.period)

    @property
    def current_limit_hits(self) -> int:
        return self.pidf.current_limit_hits

    @property
    def predicting(self) -> bool:
        """Whether the law is written for the instant the command acts (module docstring)."""
        return self.latency > 0 and self.params.predict

    def update(self, ref: RefSample, x_p: float, p_b_abs: float, p_t_abs: float,
               velocity_measured: float, ref_ahead: RefSample | None = None) -> PositionOutput:
        """One sample: ``ref`` is the reference at the sample's time, ``ref_ahead`` the one at
        t + command_delay·T (needed when predicting with a command delay)."""
        if self.predicting and self.command_delay and ref_ahead is None:
            raise ValueError('predict is on with command_delay > 0, but the sample has no '
                             'reference at t + command_delay*T')
        if self.unfilter is not None:
            p_b_abs, p_t_abs = self.unfilter(p_b_abs, p_t_abs)
        if self.observer is not None:
            ob = self.observer
            u = observer_input_at(self.params, ob.state, self.friction_scale, ref, self.age, x_p,
                                  p_b_abs - p_t_abs)
            est = ob.update(x_p, u)
            x, v, bias = est.x, est.v, est.f / self.params.m_p
        else:
            x, v, bias = x_p, self.velocity.update(x_p, velocity_measured), 0.0
        out, self.friction_scale, held, integral, hp, self.seen = position_sample(
            self.params, self.pidf_params, self.period, self.predicting, self.friction_scale,
            *self.pidf.state(), ref, ref if ref_ahead is None else ref_ahead, self.age, x,
            p_b_abs, p_t_abs, v, bias, self.lvdt_alpha, *self.seen)
        self.friction_scale_bound_hits += held
        if self.params.mode != 'cascade':
            self.pidf.advance(integral, hp, p_b_abs - p_t_abs, out.limited)
        return out


@kernel
def observer_input_at(p: PositionLoopParams, est, friction_scale: float, ref: RefSample,
                      age: float, x_p: float, p_L: float) -> float:
    """The observer's acceleration input of this sample [m/s²]: (O1) without the disturbance, at
    the previous estimate (the reading x_p, at rest, before the first), with the friction at the
    reference velocity of the readings' instant, ``age`` [s] before the sample (so the estimate
    does not feed back through the friction law's steep slope at v = 0: explicit in the
    prediction, that diverged at 500 Hz; what it misses goes to the disturbance state)."""
    r_then = shift_reference(ref, -age) if age > 0.0 else ref
    scale = friction_scale if p.mode == 'cascade' and p.friction_adaptation else 1.0
    if est.started:
        return observer_input(p, est.x, est.v, p_L, scale, r_then.v)
    return observer_input(p, x_p, 0.0, p_L, scale, r_then.v)


@kernel
def position_sample(p: PositionLoopParams, pidf_p: PidfParams, T: float, predicting: bool,
                    friction_scale: float, integral: float, hp: float, has_prev: bool,
                    prev_pL: float, ref: RefSample, ref_ahead: RefSample, age: float,
                    x_p: float, p_b_abs: float, p_t_abs: float, v: float, accel_bias: float,
                    lvdt_alpha: float, seen: float, seen_started: bool):
    """One sample of the outer loop at the loop's motion estimate (x_p, v, and ``accel_bias``
    [m/s²] the observer's disturbance acceleration) at the readings' instant, ``age`` [s] before
    the sample's time: eq (20) (cascade, with (A1)-(A3) when adapting) or the PIDF; written for
    the instant the command acts (``ref_ahead``: the reference there) when ``predicting`` (module
    docstring). State in and out: the friction scale ϑ_f, the PIDF's integral and ΔP high-pass
    (its previous p_L: has_prev, prev_pL), the PIDF's reference as the LVDT would read it (its
    filter, coefficient ``lvdt_alpha``: seen, seen_started). Returns (output, ϑ_f, projection held
    ϑ_f, integral, hp, (seen, seen_started))."""
    p_L = p_b_abs - p_t_abs
    nan = math.nan
    adapt = p.mode == 'cascade' and p.friction_adaptation
    scale = friction_scale if adapt else 1.0
    if predicting:
        r_then = shift_reference(ref, -age) if age > 0.0 else ref               # (R1)
        r = ref_ahead
        # â at the readings' instant: eq (14) with F̂_f at ẋ_d there, plus the disturbance
        accel = observer_input(p, x_p, v, p_L, scale, r_then.v) + accel_bias      # (14)
    else:
        r_then = ref
        r = ref
        accel = model_acceleration(p, x_p, v, p_L, scale) + accel_bias           # (14)
    if p.mode == 'cascade':
        held = False
        if predicting:
            d = desired_force_ahead(p, r, r_then, x_p, v, accel, scale)               # (20')
            # the friction's change over the latency, at the reference
            accel_ahead = accel + scale * (friction_estimate(p, r_then.v)
                                           - friction_estimate(p, r.v)) / p.m_p
            x_law = r.x + (x_p - r_then.x)
            v_law = r.v + (v - r_then.v)
        else:
            d = desired_force(p, r, x_p, v, p_L, scale)                            # (20)
            accel_ahead = accel
            x_law = x_p
            v_law = v
        F_pd = d.F_pd
        dF_pd = d.dF_pd
        if p.disturbance_compensation > 0.0:
            F_pd -= p.disturbance_compensation * p.m_p * accel_bias       # (D1)
        if adapt:
            friction_scale, term, held = friction_adaptation(p, T, friction_scale, r_then, r,
                                                             x_p, v)
            dF_pd += term                                                           # (A3)
        to_force = r.a if p.acceleration_output == 'desired' else accel
        return (PositionOutput(F_pd, dF_pd, d.F_f, accel, nan, r_then.x - x_p, v, nan, nan,
                               False, x_law, v_law, scale, to_force, x_p, accel_ahead),
                friction_scale, held, integral, hp, (seen, seen_started))
    # the PIDF: its error against the reference of the readings' instant as the LVDT would read
    # it (its filter), its velocity feed-forward at the command's instant
    if predicting:
        seen, seen_started = filtered(lvdt_alpha, seen, seen_started, r_then.x)
        rp = RefSample(seen, r.v, r.a, r.j)
    else:
        rp = r
    o, integral, hp = pidf_step(pidf_p, T, integral, hp, has_prev, prev_pL, rp, x_p, v, p_L)
    return (PositionOutput(nan, nan, nan, accel, o.current, rp.x - x_p, v, o.integral,
                           o.dp_term, o.limited, x_p, v, 1.0, nan, x_p, accel),
            friction_scale, False, integral, hp, (seen, seen_started))


@kernel
def friction_adaptation(p: PositionLoopParams, T: float, theta: float, ref: RefSample,
                        r: RefSample, x_p: float, v: float):
    """One step of (A1)-(A2) on the estimate and the reference ``ref`` of the readings' instant.
    Returns (ϑ_f, the term F̂_f·dϑ_f/dt of Ḟ_pd (A3) with F̂_f where eq (20) evaluated it (the
    reference ``r``), whether the projection held ϑ_f)."""
    lam = p.k_p / p.k_v if p.k_v > 0.0 else 0.0
    z = (v - ref.v) + lam * (x_p - ref.x)                                          # (A1)
    desired = p.friction_velocity == 'desired'
    v_f = ref.v if desired else v
    phi = friction_estimate(p, v_f)
    rate = -p.friction_adaptation_rate * phi * z                                  # (A2)
    theta, rate, held = projected_step(theta, rate, p.friction_scale_min,
                                       p.friction_scale_max, T)
    v_e = r.v if desired else v          # where eq (20) evaluated F̂_f
    return theta, (phi if v_e == v_f else friction_estimate(p, v_e)) * rate, held
