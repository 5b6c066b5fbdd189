"""Outer position loop: feedback + feed-forward desired pressure force, eq (20), and its derivative.

    F_pd = m_p·ẍ_d - k_v·(ẋ_p - ẋ_d) - k_p·(x_p - x_d) + F̂_L + F̂_f + m_p·g             (20)

F̂_f is the controller's friction model (:mod:`.friction`) evaluated at the desired velocity (default)
or at the loop's velocity; F̂_L = F_L0 + k_L·x_p + c_L·ẋ_p is its load model (zero by default, as the
paper's inertia-only rig).

Ḟ_pd, which the force loop needs, is computed without differentiating any measured signal:

    Ḟ_pd = m_p·x⃛_d - k_v·(â_p - ẍ_d) - k_p·(ẋ_p - ẋ_d) + dF̂_L/dt + dF̂_f/dt

with the piston acceleration taken from the model and the measured pressures,
    â_p = (A_p·p_L - F̂_L - F̂_f(ẋ_p) - m_p·g) / m_p                                       (14)
dF̂_L/dt = k_L·ẋ_p + c_L·â_p, and dF̂_f/dt = F̂_f'(v)·(ẍ_d or â_p) from the friction model's
analytic slope. The reference supplies x⃛_d analytically.

Adaptive friction (``friction_adaptation``, the adaptive_robust controller; not in the paper): the
friction estimate of eqs (14) and (20) is scaled by an on-line estimate ϑ_f, adapted by a gradient
law on the filtered tracking error and projected onto [friction_scale_min, friction_scale_max]
(the adaptive robust control structure of Bin Yao and co-workers, with eq (20) as its robust part):

    z     = (ẋ_p - ẋ_d) + (k_p/k_v)·(x_p - x_d)                                             (A1)
    dϑ_f/dt = Proj(-Γ_f·F̂_f(v)·z)      (0 at a bound when it points outward)               (A2)
    F_pd  = eq (20) with ϑ_f·F̂_f;  Ḟ_pd gains F̂_f(v)·dϑ_f/dt                               (A3)

With ϑ_f at 1 and the adaptation off, (A3) is eq (20) bit for bit. Γ_f comes from
:func:`.gain_design.adaptation_gains` (a rate from the nominal model, not a fit).

With a command delay (``command_delay`` d > 0) and ``predict`` on, eq (20) and its derivative are
evaluated at the motion predicted for t + d·T and with the reference there (:mod:`.predictor`,
(P1)-(P2)); the model acceleration â of the measured state goes to the force loop with F_pd, so that
both loops predict the same motion.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import math

from .friction import friction_force, friction_slope
from .pidf import Pidf, PidfParams, pidf_step
from .predictor import predict_motion
from .projection import projected_step
from .reference import RefSample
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
    predict: bool = param(True, '', 'with command_delay > 0: evaluate eq (20) at the motion '
                          'predicted for t + command_delay*T, with the reference there; false: at '
                          'the measured state, as if the command acted at once (cascade only; '
                          'the PIDF always runs on the measured state)')
    friction_adaptation: bool = param(False, '', 'adapt the friction estimate on line (A1-A3, '
                                      'the adaptive_robust controller); false: eq (20) as it is')
    friction_adaptation_rate: float = param(
        1.075, '1/(N*m)', 'adaptation gain Gamma_f of the friction scale (A2): estimate from '
        'core.gain_design.adaptation_gains (the nominal model; simulation gain set)', lo=0.0,
        hi=1.0e3, source='estimate')
    friction_scale_min: float = param(0.4, '1', 'lower projection bound of the friction scale '
                                      '(estimate: true friction x0.5..2 of the estimate, with a '
                                      'margin)', lo=0.0, hi=1.0, source='estimate')
    friction_scale_max: float = param(2.2, '1', 'upper projection bound of the friction scale '
                                      '(estimate)', lo=1.0, hi=100.0, source='estimate')
    acceleration_output: str = param(
        'model', '', 'the acceleration /desired_force carries to the force loop (vector.z): model '
        '(eq 14 at the measured state) or desired (x_d ddot: the adaptive force loop\'s valve step '
        'leads with it); with a command delay and predict on always the model one, which the '
        'force loop predicts with', choices=('model', 'desired'))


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


class PositionOutput(NamedTuple):
    F_pd: float          # desired pressure force [N] (NaN in pidf mode)
    dF_pd: float         # its derivative [N/s] (NaN in pidf mode)
    F_f: float           # friction estimate [N] (NaN in pidf mode)
    accel: float         # model acceleration â at the measured state, eq (14) [m/s²]
    current: float       # valve current [A] in pidf mode, NaN in cascade mode
    error: float         # x_d - x_p [m]
    velocity: float      # the loop's velocity [m/s]
    pidf_integral: float  # [A] (NaN in cascade mode)
    pidf_dp_term: float  # [A] (NaN in cascade mode)
    limited: bool        # pidf command clipped
    x_pred: float        # position the law was evaluated at [m] (measured, or (P1))
    v_pred: float        # velocity the law was evaluated at [m/s] (the loop's, or (P2))
    friction_scale: float = 1.0   # ϑ_f the law used (A3) [1]; 1 without adaptation
    force_loop_accel: float = math.nan  # what /desired_force vector.z carries [m/s²]: accel, or
    #                                     ẍ_d where eq (20) was evaluated (acceleration_output)


class PositionController:
    """The outer loop as the node and the runner run it: velocity estimate, then eq (20) (cascade)
    or the PIDF baseline. ``set_params`` takes effect from the next :meth:`update`."""

    def __init__(self, params: PositionLoopParams, pidf: PidfParams, velocity: VelocityParams,
                 control_period: float, command_delay: int = 0):
        self.params, self.pidf_params = params, pidf
        self.velocity = VelocityEstimator(velocity, control_period)
        self.pidf = Pidf(pidf, control_period)
        self.horizon = command_delay * control_period      # H = d·T [s]
        self.period = control_period
        self.friction_scale = 1.0                          # ϑ_f of (A2), kept across changes
        self.friction_scale_bound_hits = 0                 # samples the projection held it

    def set_params(self, params: PositionLoopParams, pidf: PidfParams) -> None:
        self.params, self.pidf_params = params, pidf
        self.pidf.params = pidf

    @property
    def current_limit_hits(self) -> int:
        return self.pidf.current_limit_hits

    @property
    def predicting(self) -> bool:
        """Cascade only: the PIDF baseline holds no model to predict with, and runs on the measured
        state at any delay (every prediction tried on it, x + v·H with or without â·H²/2 or the
        reference ahead alone, gave a larger error than none: README, "Real time")."""
        return self.horizon > 0.0 and self.params.predict and self.params.mode == 'cascade'

    def update(self, ref: RefSample, x_p: float, p_b_abs: float, p_t_abs: float,
               velocity_measured: float, ref_ahead: RefSample | None = None) -> PositionOutput:
        """One sample: ``ref`` is the reference at the sample's time, ``ref_ahead`` the one at
        t + command_delay·T (needed when predicting)."""
        v = self.velocity.update(x_p, velocity_measured)
        if self.predicting and ref_ahead is None:
            raise ValueError('predict is on with command_delay > 0, but the sample has no '
                             'reference at t + command_delay*T')
        out, self.friction_scale, held, integral, hp = position_sample(
            self.params, self.pidf_params, self.period, self.horizon, self.predicting,
            self.friction_scale, *self.pidf.state(), ref,
            ref if ref_ahead is None else ref_ahead, x_p, p_b_abs, p_t_abs, v)
        self.friction_scale_bound_hits += held
        if self.params.mode != 'cascade':
            self.pidf.advance(integral, hp, p_b_abs - p_t_abs, out.limited)
        return out


@kernel
def position_sample(p: PositionLoopParams, pidf_p: PidfParams, T: float, horizon: float,
                    predicting: bool, friction_scale: float, integral: float, hp: float,
                    has_prev: bool, prev_pL: float, ref: RefSample, ref_ahead: RefSample,
                    x_p: float, p_b_abs: float, p_t_abs: float, v: float):
    """One sample of the outer loop at the loop's velocity v: eq (20) (cascade, with (A1)-(A3)
    when adapting) or the PIDF, at the predicted motion when ``predicting``. State in and out: the
    friction scale ϑ_f, the PIDF's integral and ΔP high-pass (its previous p_L: has_prev,
    prev_pL). Returns (output, ϑ_f, projection held ϑ_f, integral, hp)."""
    p_L = p_b_abs - p_t_abs
    nan = math.nan
    if predicting:
        accel = model_acceleration(p, x_p, v, p_L)                  # (14)
        x_hat, v_hat = predict_motion(x_p, v, accel, horizon)        # (P1), (P2)
        r = ref_ahead
    else:
        accel, x_hat, v_hat, r = nan, x_p, v, ref
    if p.mode == 'cascade':
        adapt = p.friction_adaptation
        scale = friction_scale if adapt else 1.0
        d = desired_force(p, r, x_hat, v_hat, p_L, scale)
        if not predicting:
            accel = d.accel
        F_pd, dF_pd = d.F_pd, d.dF_pd
        held = False
        if adapt:
            friction_scale, term, held = friction_adaptation(p, T, friction_scale, ref, r, x_p, v)
            dF_pd += term                                                           # (A3)
        # predicting, the force loop needs the model acceleration (its motion and p_L
        # prediction; measured: ẍ_d there took nominal from 0.16 to 2.4 mm at d = 2)
        to_force = r.a if p.acceleration_output == 'desired' and not predicting else accel
        return (PositionOutput(F_pd, dF_pd, d.F_f, accel, nan, ref.x - x_p, v, nan, nan,
                               False, x_hat, v_hat, scale, to_force),
                friction_scale, held, integral, hp)
    o, integral, hp = pidf_step(pidf_p, T, integral, hp, has_prev, prev_pL, r, x_hat, v_hat, p_L)
    return (PositionOutput(nan, nan, nan, accel, o.current, ref.x - x_p, v, o.integral,
                           o.dp_term, o.limited, x_hat, v_hat, 1.0, nan),
            friction_scale, False, integral, hp)


@kernel
def friction_adaptation(p: PositionLoopParams, T: float, theta: float, ref: RefSample,
                        r: RefSample, x_p: float, v: float):
    """One step of (A1)-(A2) on the measured state and the reference at the sample's time.
    Returns (ϑ_f, the term F̂_f·dϑ_f/dt of Ḟ_pd (A3) with F̂_f where eq (20) was evaluated,
    whether the projection held ϑ_f)."""
    lam = p.k_p / p.k_v if p.k_v > 0.0 else 0.0
    z = (v - ref.v) + lam * (x_p - ref.x)                                          # (A1)
    desired = p.friction_velocity == 'desired'
    v_f = ref.v if desired else v
    phi = friction_estimate(p, v_f)
    rate = -p.friction_adaptation_rate * phi * z                                  # (A2)
    theta, rate, held = projected_step(theta, rate, p.friction_scale_min,
                                       p.friction_scale_max, T)
    v_e = r.v if desired else v          # where eq (20) was evaluated (r: ahead, predicting)
    return theta, (phi if v_e == v_f else friction_estimate(p, v_e)) * rate, held
