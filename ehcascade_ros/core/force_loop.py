"""Inner pressure-force loop: nominal near input-output linearizing, eq (11), or robust sliding mode,
eqs (16)-(17). The controller works with its own model estimates (beta_e, C_v, C_L, p_S, ...), which
may differ from the plant's truth.

    F_p   = A_p·p_L                                        (5)
    e_F   = S = F_p - F_pd                                 (17)
    f̂_F  = A_p·f_pL(x_p, v_p, p_L)                        (9), (3)
    ĝ_F  = A_p·g_pL(x_p, p_L, sgn(i_v))                   (10), (4)
    nominal:  i_v = (Ḟ_pd - k_o·e_F - f̂_F) / ĝ_F         (11)
    sliding:  i_v = (Ḟ_pd - K·sat(S/Phi) - f̂_F) / ĝ_F    (16)

The adaptive_robust controller (not in the paper; each part switched on by its own parameter):

    valve step:  i_v = i_sd + (2·ζ_v/ω_v + T/2)·ds_d/dt,   ds_d/dt = A_p·β_e·(A_p/V_b' + A_p/V_t')·a/ĝ_F
                                                                                            (V1)

one backstepping step through the spool s'' = ω_v²(i_v - s) - 2ζ_vω_v·s' and the command's hold:
eq (16) gives the spool opening s_d = i_sd it wants, and (V1) the current that drives a spool with
the assumed ω_v, ζ_v there, to first order in the spool's inverse (1 + 2ζ_v·d/dt/ω_v +
d²/dt²/ω_v²) and in the zero-order hold's half-period delay e^(-sT/2). The derivative of
s_d is that of its velocity-coupling part -f̂_F/ĝ_F, from the model (eq 3) with the acceleration a
that /desired_force carries (ẍ_d with the position loop's ``acceleration_output: desired``), never
from a measured signal; the second-order term (the reference's jerk, ~0.3 % of the error
measured) and the sliding term's derivative (it needs Ṡ, whose model carries the valve-gain error in
full: measured 2x worse with p_S -20 %) are left out;

    valve gain:  ĝ_F -> ϑ_g·ĝ_F,   dϑ_g/dt = Proj(γ_g·S·ĝ_F·ŝ)                                  (V2)

a gradient estimate of the valve gain's scale (C_v·sqrt(p_S - p_R)), projected onto
[valve_gain_scale_min, valve_gain_scale_max], driven by the sliding surface and the modelled spool
opening ŝ (the spool model run on the commands that act). With both off, the law is eq (16) bit
for bit.

The valve model beyond the paper's (each 0 by default: eq (16) bit for bit), for a rig whose
valve is not matched and critically lapped (identified, or from its data sheet):

    flow gain by direction:  C_v -> C_v·(1 + a·sgn(i_v)) in ĝ_F and the prediction
    overlap (lap u [A]):     i_v -> i_v + u·sat(i_v / (u/4))      (a dead-band inverse)     (O1)

sgn(i_v) is taken from the previous sample's command, as the paper implements it (+1 before the
first non-zero command). Two guards, both counted:
 - ĝ_F -> 0 when p_L approaches p_S - p_R in the direction of the current: ĝ_F is floored at
   ``min_valve_factor`` times its value at p_L = 0 (``gain_guard_hits``);
 - the command is clipped to ±``rated_current`` (``current_limit_hits``).

The loop takes its motion (position, velocity, acceleration at the readings' instant) from the
position loop's estimate, one estimate for the cascade (``/position_loop/state``). With latency (the
readings ``measurement_delay`` md periods old, the command acting ``command_delay`` d periods on) and
``predict`` on, the law is evaluated at the state predicted for the instant the command acts
(:mod:`.predictor`): the motion, p_L and the spool integrated together over the md + d commands
still in flight; (V2) then adapts on the force error measured at the readings' instant, the
desired force that was computed for it against the measured pressure force.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

from .hydraulics import f_pL, g_pL, g_pL_chambers
from .lti import second_order_transition
from .predictor import predict_coupled
from .projection import projected_step
from .kernel import kernel
from .rig import C_V_DEFAULT, RATED_CURRENT
from .spec import param


@dataclass(frozen=True)
class ForceLoopParams:
    mode: str = param('sliding', '', 'inner loop law: sliding (robust, eq 16) or nominal (near IO '
                      'linearizing, eq 11)', choices=('sliding', 'nominal'))
    K: float = param(3.0e6, 'N/s', 'sliding gain K (paper: 3.0e8 kg*cm/s^3 = 3.0e6 N/s)', lo=0.0,
                     hi=1.0e12, source='paper')
    phi: float = param(3000.0, 'N', 'boundary layer thickness Phi (paper simulation set)', lo=0.0,
                       lo_open=True, hi=1.0e7, source='paper')
    k_o: float = param(1000.0, '1/s', 'force error decay rate k_o of the nominal law (paper: K/Phi '
                       'in simulation)', lo=0.0, hi=1.0e6, source='paper')
    A_p: float = param(4.8e-4, 'm^2', 'piston area A_p (symmetric actuator), estimate', lo=0.0,
                       lo_open=True, hi=1.0, source='estimate')
    m_p: float = param(12.0, 'kg', 'moving mass the controller assumes (the prediction\'s '
                       'motion over the latency: the pressure force\'s change over it accelerates '
                       'it)', lo=0.0, lo_open=True, hi=1.0e5, source='paper')
    V_b: float = param(4.5e-5, 'm^3', 'bottom-chamber volume at x_p = 0, estimate', lo=0.0,
                       lo_open=True, hi=1.0, source='estimate')
    V_t: float = param(4.5e-5, 'm^3', 'top-chamber volume at x_p = 0, estimate', lo=0.0,
                       lo_open=True, hi=1.0, source='estimate')
    beta_e: float = param(1.0e9, 'Pa', 'bulk modulus estimate', lo=1.0e7, hi=1.0e10,
                          source='estimate')
    C_v: float = param(C_V_DEFAULT, 'm^3/(s*A*sqrt(Pa))', 'valve coefficient estimate', lo=0.0,
                       lo_open=True, hi=1.0, source='derived')
    C_L: float = param(2.0e-13, 'm^3/(s*Pa)', 'leakage coefficient estimate', lo=0.0, hi=1.0e-9,
                       source='estimate')
    p_S: float = param(21.0e6, 'Pa', 'supply pressure the controller assumes (gauge)', lo=1.0e5,
                       hi=1.0e8, source='paper')
    p_R: float = param(0.0, 'Pa', 'return pressure the controller assumes (gauge)', lo=-1.0e5,
                       hi=1.0e7, source='estimate')
    p_atm: float = param(101325.0, 'Pa', 'atmospheric pressure subtracted from the absolute '
                         'transducer readings', lo=0.0, hi=2.0e5)
    rated_current: float = param(RATED_CURRENT, 'A', 'command limit (rated valve current)', lo=0.0,
                                 lo_open=True, hi=10.0, source='estimate')
    force_model: str = param('load_pressure', '', 'f_F, g_F from the load pressure only (paper eqs '
                             '3-4) or g_F from both chamber pressures (exact for the two-chamber '
                             'model)', choices=('load_pressure', 'chamber_pressures'))
    supply_pressure: str = param('nominal', '', 'p_S in f_F, g_F: nominal (the p_S parameter, as the '
                                 'paper) or measured (the supply-port transducer, /pressure/supply)',
                                 choices=('nominal', 'measured'), read_only=True)
    min_valve_factor: float = param(0.1, '1', 'floor of g_F relative to its value at p_L = 0 (guard '
                                    'against g_F -> 0 near p_L = p_S)', lo=1.0e-4, hi=1.0)
    predict: bool = param(True, '', 'with latency (measurement_delay + command_delay > 0): '
                          'evaluate the law at the state predicted for the instant the command '
                          'acts (motion, p_L by eq (1) and the spool model, with the commands in '
                          'flight); false: at the readings, as if current')
    prediction_steps: int = param(1, 'steps', 'RK4 steps per control period of the prediction, '
                                  'at least: the loop takes more where a step would be longer '
                                  'than 0.5 ms (RK4 on the oil column is unstable past ~3 ms at '
                                  'the rig\'s ~150 Hz, and inaccurate well before)', lo=1, hi=100)
    valve_step: bool = param(False, '', 'adaptive_robust: the valve step (V1), a lead through '
                             'the spool model; false: eq (16) drives the current directly')
    valve_frequency: float = param(240.0, 'Hz', 'spool natural frequency the valve step and the '
                                   'spool model assume (rig sheet; an estimate for a real valve)',
                                   lo=1.0, hi=1.0e4, source='paper')
    valve_damping: float = param(1.1, '1', 'spool damping ratio the valve step and the spool model '
                                 'assume (rig sheet)', lo=0.05, hi=10.0, source='paper')
    flow_gain_asymmetry: float = param(
        0.0, '1', 'the valve model\'s flow gain by direction: C_v*(1 + a) for a positive current, '
        'C_v*(1 - a) for a negative one (identified, or 0: the paper\'s matched valve)', lo=-0.5,
        hi=0.5)
    spool_overlap: float = param(
        0.0, '1', 'the valve model\'s overlap as a fraction of rated_current: the law adds it to '
        'its command in the command\'s direction, (O1) (0: the paper\'s critically lapped valve)',
        lo=0.0, hi=0.5)
    valve_gain_adaptation: bool = param(False, '', 'adaptive_robust: adapt the valve gain scale '
                                        '(V2); false: the fixed estimates C_v, p_S')
    valve_gain_adaptation_rate: float = param(
        3.343e-9, '1/N^2', 'adaptation gain gamma_g of the valve gain scale (V2): the '
        'rate-aware design sets it (lambda_a*k_o/<w^2>, core.gain_design.design_gains); this '
        'default is that rule at the paper\'s simulation gains, for gain_design fixed', lo=0.0,
        hi=1.0, source='estimate')
    valve_gain_scale_min: float = param(0.7, '1', 'lower projection bound of the valve gain scale '
                                        '(estimate: C_v +-15 %, p_S -25..+5 %)', lo=0.01, hi=1.0,
                                        source='estimate')
    valve_gain_scale_max: float = param(1.3, '1', 'upper projection bound of the valve gain scale '
                                        '(estimate)', lo=1.0, hi=100.0, source='estimate')

    def validate(self) -> None:
        from .spec import ParamError
        if self.p_S <= self.p_R:
            raise ParamError(f'p_S {self.p_S} Pa must exceed p_R {self.p_R} Pa')


class ForceLoopOutput(NamedTuple):
    current: float          # commanded valve current after the limit [A]
    S: float                # sliding surface S = e_F [N]
    e_F: float              # pressure force error F_p - F_pd [N]
    F_p: float              # pressure force A_p·p_L the law used [N] (measured, or predicted)
    i_eq: float             # equivalent part (Ḟ_pd - f̂_F)/ĝ_F [A]
    i_sw: float             # switching (sliding) or feedback (nominal) part [A]
    f_F: float              # f̂_F [N/s]
    g_F: float              # ĝ_F after the guard [N/(s·A)]
    gain_guarded: bool      # ĝ_F was floored
    limited: bool           # the command was clipped to ±rated_current
    F_p_measured: float     # measured pressure force A_p·p_L of the sample [N]
    i_valve: float = 0.0    # the valve step's lead (V1) [A]; 0 without it
    valve_gain_scale: float = 1.0   # ϑ_g the law used (V2) [1]; 1 without adaptation


@kernel
def sat(z: float) -> float:
    """The boundary-layer saturation of eq (16): z inside [-1, 1], ±1 outside."""
    return 1.0 if z > 1.0 else (-1.0 if z < -1.0 else z)


def force_law(p: ForceLoopParams, x_p: float, v_p: float, p_b: float, p_t: float, F_pd: float,
              dF_pd: float, sgn_i: float, p_S: float | None = None, valve_gain_scale: float = 1.0,
              accel: float = 0.0) -> ForceLoopOutput:
    """One evaluation of eq (11) or eq (16). Pressures gauge [Pa], sgn_i = ±1 (previous current);
    p_S: a measured supply pressure (gauge) to use instead of the nominal one; valve_gain_scale
    ϑ_g of (V2) (1: the estimates as they are); accel [m/s²]: the valve step's (V1), with
    ``valve_step``."""
    return force_law_at(p, x_p, v_p, p_b, p_t, F_pd, dF_pd, sgn_i, p.p_S if p_S is None else p_S,
                        valve_gain_scale, accel, 0.0)


@kernel
def force_law_at(p: ForceLoopParams, x_p: float, v_p: float, p_b: float, p_t: float,
                 F_pd: float, dF_pd: float, sgn_i: float, p_S: float, valve_gain_scale: float,
                 accel: float, period: float) -> ForceLoopOutput:
    """:func:`force_law` with the supply pressure p_S [Pa] (gauge) the law uses given, and the
    control period [s] whose hold the valve step leads over too (0: none)."""
    A = p.A_p
    p_L = p_b - p_t
    F_p = A * p_L                                                                 # (5)
    e_F = F_p - F_pd                                                              # (17)
    f_F = A * f_pL(x_p, v_p, p_L, p.beta_e, A, A, p.V_b, p.V_t, p.C_L)            # (9)
    C_v = p.C_v
    if p.flow_gain_asymmetry != 0.0:
        C_v *= 1.0 + p.flow_gain_asymmetry * sgn_i
    if p.force_model == 'load_pressure':
        g_F = A * g_pL(x_p, p_L, sgn_i, p.beta_e, C_v, p_S, p.p_R, A, A, p.V_b, p.V_t)  # (10)
    else:
        g_F = A * g_pL_chambers(x_p, p_b, p_t, sgn_i, p.beta_e, C_v, p_S, p.p_R, A, A,
                                p.V_b, p.V_t)
    g_floor = p.min_valve_factor * A * g_pL(x_p, 0.0, 1.0, p.beta_e, C_v, p_S, p.p_R, A, A,
                                            p.V_b, p.V_t)
    if valve_gain_scale != 1.0:
        g_F *= valve_gain_scale                                                   # (V2)
        g_floor *= valve_gain_scale
    guarded = not g_F >= g_floor
    if guarded:
        g_F = g_floor
    if p.mode == 'sliding':
        feedback = -p.K * sat(e_F / p.phi)                                        # (16)
    else:
        feedback = -p.k_o * e_F                                                   # (11)
    i_eq = (dF_pd - f_F) / g_F
    i_sw = feedback / g_F
    i = i_eq + i_sw
    i_valve = 0.0
    if p.valve_step:
        tau = 2.0 * p.valve_damping / (2.0 * math.pi * p.valve_frequency) + 0.5 * period
        i_valve = tau * hold_rate(p, x_p, accel, g_F)                            # (V1)
        i += i_valve
    if p.spool_overlap > 0.0:
        lap = p.spool_overlap * p.rated_current
        i += lap * sat(i / (OVERLAP_INVERSE_WIDTH * lap))                       # (O1)
    ir = p.rated_current
    limited = not -ir <= i <= ir
    if limited:
        i = ir if i > 0.0 else -ir    # NaN cannot reach here from finite inputs; see ForceLoop
    return ForceLoopOutput(i, e_F, e_F, F_p, i_eq, i_sw, f_F, g_F, guarded, limited, F_p,
                           i_valve, valve_gain_scale)


@kernel
def hold_rate(p: ForceLoopParams, x_p: float, a_d: float, g_F: float) -> float:
    """The rate [A/s] at which a command that must be held (its successor did not come in time)
    is carried on so that the pressure force keeps its rate while the actuator accelerates as the
    reference does. From Ḟ_p = f̂_F(v_p) + ĝ_F·i_v (eqs 9-10), with the velocity coupling of eq (3)
    ∂f̂_F/∂v_p = -A_p·β_e·(A_p/V_b' + A_p/V_t'), V_b' = V_b + A_p·x_p, V_t' = V_t - A_p·x_p:
        di_v/dt = -(∂f̂_F/∂v_p)·ẍ_d / ĝ_F = A_p·β_e·(A_p/V_b' + A_p/V_t')·ẍ_d / ĝ_F        (H)
    (ĝ_F as the law used it, after the guard). Not a law of the paper: the hold of the composed
    rig's output when a cycle comes too late (a zero-order hold lets the velocity stay while the
    reference accelerates, and the error grows with the square of the hold)."""
    A = p.A_p
    coupling = A * p.beta_e * (A / (p.V_b + A * x_p) + A / (p.V_t - A * x_p))
    return coupling * a_d / g_F


#: (O1)'s dead-band inverse reaches the whole overlap at this share of it: a command beyond a
#: quarter of the overlap opens the valve as the law asks, one inside is left in a dead band of a
#: quarter of the overlap (a sharper step chatters on the transducers' noise at every reversal)
OVERLAP_INVERSE_WIDTH = 0.25

#: s: the prediction's RK4 step at most (prediction_steps is raised to keep it)
PREDICTION_STEP = 0.5e-3


@kernel
def prediction_substeps(p: ForceLoopParams, period: float) -> int:
    """RK4 steps of the prediction per control period: prediction_steps, or more so that none
    is longer than :data:`PREDICTION_STEP`."""
    return max(p.prediction_steps, int(math.ceil(period / PREDICTION_STEP - 1e-9)))


def spool_model_transition(p: ForceLoopParams, period: float):
    """The assumed spool's transitions over a step of the p_L prediction (period /
    :func:`prediction_substeps`), as the predictor reads them (:class:`.valve.SpoolTransition`)."""
    from .valve import SpoolTransition
    h = period / prediction_substeps(p, period)
    a2, b2, _, _ = second_order_transition(p.valve_frequency, p.valve_damping, 0.5 * h)
    a1, b1, c1, d1 = second_order_transition(p.valve_frequency, p.valve_damping, h)
    return SpoolTransition(False, a2, b2, a1, b1, c1, d1)


class ForceLoop:
    """Stateful wrapper: remembers sgn(i_v) of the previous sample, the commands still in flight
    and the desired forces they answered, the adaptive states; counts the guard events.

    ``params`` may be replaced between samples (live tuning); a new value applies from the next call.
    """

    def __init__(self, params: ForceLoopParams, control_period: float | None = None,
                 command_delay: int = 0, measurement_delay: int = 0,
                 pressure_filter_frequency: float = 0.0):
        from .sensors import Unfilter
        self.params = params
        # the transducers' readings before their filter (the sensor chain the controller knows)
        self.unfilter = Unfilter(pressure_filter_frequency, control_period or 1.0)
        self.period = control_period
        # the readings are measurement_delay periods old and the command acts command_delay
        # periods on: the law predicts over both, with the commands that act in between
        self.delay = command_delay + measurement_delay
        L = self.delay
        # the commands in flight, oldest first (the plant holds 0 A before the first acts), and
        # the desired forces they answered (each for the instant its command acts)
        self.in_flight = deque([0.0] * L, maxlen=L)
        self.desired_history = deque([math.nan] * L, maxlen=L)
        self.prev_current = 0.0
        self.gain_guard_hits = 0
        self.current_limit_hits = 0
        self.valve_gain_scale = 1.0        # ϑ_g of (V2), kept across parameter changes
        self.valve_gain_scale_bound_hits = 0
        self.spool_model = (0.0, 0.0)      # ŝ [A], dŝ/dt [A/s]: the spool run on the commands
        self._spool_key = None             # (frequency, damping, steps) of the transitions below
        self._spool_transition = (0.0, 0.0, 0.0, 0.0)
        self._spool_steps = None

    @property
    def predicting(self) -> bool:
        return self.delay > 0 and self.params.predict

    def step(self, x_p: float, v_p: float, accel: float, accel_ahead: float, p_b_abs: float,
             p_t_abs: float, F_pd: float, dF_pd: float, p_s_abs: float = math.nan,
             valve_accel: float = math.nan) -> ForceLoopOutput:
        """One sample as the node and the runner run it: (x_p, v_p, accel) the position loop's
        motion estimate at the readings' instant [m, m/s, m/s²] and ``accel_ahead`` its
        acceleration at the end of the latency, the transducers (absolute [Pa]), the desired
        force and its rate, the supply transducer (with ``supply_pressure: measured``) and the
        acceleration the valve step leads with (/desired_force vector.z)."""
        p = self.params
        for name, val in (('x_p', x_p), ('v_p', v_p), ('p_b', p_b_abs), ('p_t', p_t_abs),
                          ('F_pd', F_pd), ('dF_pd', dF_pd)):
            if not math.isfinite(val):
                raise ValueError(f'force loop input {name} is {val!r}')
        if self.predicting:
            for name, val in (('accel', accel), ('accel_ahead', accel_ahead)):
                if not math.isfinite(val):
                    raise ValueError(f'force loop input {name} is {val!r} (predict needs the '
                                     f'position loop\'s acceleration estimate, '
                                     f'/position_loop/state)')
        if p.valve_step and not math.isfinite(valve_accel):
            raise ValueError(f'force loop input accel is {valve_accel!r} (valve_step needs the '
                             f'acceleration of /desired_force vector.z)')
        p_S = self._supply(p_s_abs)
        p_b_abs, p_t_abs = self.unfilter(p_b_abs, p_t_abs)
        key = (p.valve_frequency, p.valve_damping, p.prediction_steps)
        if key != self._spool_key:
            self._spool_key = key
            self._spool_transition = second_order_transition(p.valve_frequency, p.valve_damping,
                                                             self.period)
            self._spool_steps = spool_model_transition(p, self.period)
        L = self.delay
        out, scale, s, ds, held = force_sample(
            p, self.period, L, self.predicting, self._spool_transition, self._spool_steps,
            self.prev_current, self.valve_gain_scale, self.spool_model[0], self.spool_model[1],
            x_p, v_p, accel, accel_ahead, p_b_abs, p_t_abs, F_pd, dF_pd,
            p.p_S if p_S is None else p_S, valve_accel, self.in_flight,
            self.in_flight[0] if L else 0.0, self.desired_history[0] if L else math.nan)
        if not math.isfinite(out.F_p):
            raise ValueError(f'force loop input p_b is {out.F_p!r} (the predicted load pressure)')
        self.valve_gain_scale, self.spool_model = scale, (s, ds)
        self.valve_gain_scale_bound_hits += held
        self.prev_current = out.current
        if L:
            self.in_flight.append(out.current)
            self.desired_history.append(F_pd)
        self.gain_guard_hits += out.gain_guarded
        self.current_limit_hits += out.limited
        return out

    def _supply(self, p_s_abs: float) -> float | None:
        """The measured supply pressure (gauge) with ``supply_pressure: measured``, else None."""
        p = self.params
        if p.supply_pressure != 'measured':
            return None
        if not math.isfinite(p_s_abs):
            raise ValueError('supply_pressure is measured but the sample has no supply '
                             'pressure (plant supply_transducer false?)')
        return p_s_abs - p.p_atm


@kernel
def force_sample(p: ForceLoopParams, T: float, delay: int, predicting: bool, spool_transition,
                 spool_steps, prev_current: float, valve_gain_scale: float, spool_s: float,
                 spool_ds: float, x_p: float, v: float, accel: float, accel_ahead: float,
                 p_b_abs: float, p_t_abs: float, F_pd: float, dF_pd: float, p_S: float,
                 valve_accel: float, in_flight, acting: float, F_pd_then: float):
    """One sample of the inner loop at the position loop's motion estimate (x_p, v, accel at the
    readings' instant; ``accel_ahead`` at the end of the latency): eq (16) or (11) (with (V1),
    (V2) when on), at the state predicted over the ``delay`` commands ``in_flight`` (oldest first)
    when ``predicting`` (:func:`.predictor.predict_coupled`, the valve gain scaled by ϑ_g). p_S:
    the supply pressure the law uses [Pa] (gauge); ``valve_accel``: the valve step's acceleration;
    ``acting``: the command that acts over the period from the readings' instant (the spool
    model's input); ``F_pd_then``: the desired force computed for the readings' instant ((V2)'s
    error; NaN before there is one). State in and out: the valve gain scale ϑ_g, the spool model
    ŝ, dŝ/dt at the readings' instant (``spool_transition``: the assumed spool's over a period,
    ``spool_steps`` over a prediction step). Returns (output, ϑ_g, ŝ, dŝ/dt, projection held
    ϑ_g)."""
    sgn_i = -1.0 if prev_current < 0.0 else 1.0
    scale = valve_gain_scale if p.valve_gain_adaptation else 1.0
    a_v = valve_accel if p.valve_step else 0.0
    measured = p.A_p * ((p_b_abs - p.p_atm) - (p_t_abs - p.p_atm))                   # (5)
    p_L = p_b_abs - p_t_abs
    used = False          # the law at the predicted state
    if predicting:
        st = predict_coupled(p_L, x_p, v, accel, accel_ahead, p.A_p / p.m_p, in_flight,
                             spool_steps, spool_s, spool_ds, T, prediction_substeps(p, T), p.beta_e,
                             p.C_v * scale, p.C_L, p_S, p.p_R, p.A_p, p.V_b, p.V_t,
                             p.flow_gain_asymmetry, p.spool_overlap * p.rated_current)
        # (a prediction that left the model's domain, a chamber volume gone or a non-finite
        # state: the law at the readings instead)
        if (math.isfinite(st.x) and math.isfinite(st.v) and math.isfinite(st.p_L)
                and p.V_b + p.A_p * st.x > 0.0 and p.V_t - p.A_p * st.x > 0.0):
            used = True
            half = 0.5 * (st.p_L - p_L)
            law = force_law_at(p, st.x, st.v, (p_b_abs + half) - p.p_atm,
                               (p_t_abs - half) - p.p_atm, F_pd, dF_pd, sgn_i, p_S, scale, a_v, T)
            out = ForceLoopOutput(law.current, law.S, law.e_F, law.F_p, law.i_eq, law.i_sw,
                                  law.f_F, law.g_F, law.gain_guarded, law.limited, measured,
                                  law.i_valve, law.valve_gain_scale)
            # (V2)'s error: the force measured at the readings' instant against the one desired
            # for it
            S_then = 0.0 if F_pd_then != F_pd_then else measured - F_pd_then
    if not used:
        out = force_law_at(p, x_p, v, p_b_abs - p.p_atm, p_t_abs - p.p_atm, F_pd, dF_pd, sgn_i,
                           p_S, scale, a_v, T)
        S_then = out.S
    if not delay:
        acting = out.current
    held = False
    if p.valve_gain_adaptation:
        # (V2) with the modelled spool opening at the readings' instant
        th = valve_gain_scale
        rate = p.valve_gain_adaptation_rate * S_then * (out.g_F / th) * spool_s        # (V2)
        valve_gain_scale, _, held = projected_step(
            th, rate, p.valve_gain_scale_min, p.valve_gain_scale_max, T)
    if p.valve_gain_adaptation or predicting:
        # the spool model advanced one period with the command that acts over it (exact for a
        # held command): at the next sample's readings' instant
        a, b, c, d = spool_transition
        e = spool_s - acting
        spool_s, spool_ds = acting + a * e + b * spool_ds, c * e + d * spool_ds
    return out, valve_gain_scale, spool_s, spool_ds, held
