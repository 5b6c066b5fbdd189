"""The simulated rig: servovalve spool, two chamber pressures, piston with friction, gravity, load and
end stops. Pure Python floats, deterministic, SI units.

State: piston position x [m] and velocity v [m/s], gauge chamber pressures p_b, p_t [Pa], spool
opening s expressed as equivalent current [A] and its rate [A/s].

Equations (paper eqs (1)-(7) with the chambers kept apart):

    dx/dt   = v                                                         (6)
    dv/dt   = (A_b·p_b - A_t·p_t - F_L(x, v) - F_f(v) - m_p·g) / m_p     (7)
    dp_b/dt = beta_e/(V_b + A_b·x) · (q_b - A_b·v - C_L·(p_b - p_t))
    dp_t/dt = beta_e/(V_t - A_t·x) · (-q_t + A_t·v + C_L·(p_b - p_t))
    s'' = w_v²·(i - s) - 2·zeta_v·w_v·s'    (second-order spool; i clipped to ±rated current)

with the orifice flows q_b, q_t of :func:`.hydraulics.valve_flows`. Their difference is eq (1) on the
manifold p_b + p_t = p_S + p_R (see the tests).

A real rig is not that model: each of these (off by default) makes the plant differ from it in
structure: ``stribeck_exponent`` (another friction curve), ``spool_overlap`` (a dead band of the
flow), ``flow_gain_asymmetry`` (C_v by direction), ``amplifier_frequency`` (a lag ahead of the
spool, :mod:`.valve`), ``air_fraction`` (a pressure-dependent bulk modulus), ``external_leakage``
(to the drain); a payload is the plant's own m_p, a specimen its load stiffness and damping.

Keeping pressures physical:
 - Backflow through the valve follows the orifice law with reversed sign, so a chamber never rises
   above the supply pressure except by compression (piston driven into a closed chamber, as at an end
   stop impact), which is real.
 - A falling chamber pressure below ``cavitation_knee_pressure`` (absolute) slows down: the effective
   bulk modulus is scaled by a smoothstep that is 1 at the knee and 0 at ``cavitation_pressure``
   (vapour / air release). After each step the pressure is also floored there, so no absolute
   pressure below ``cavitation_pressure`` (0 Pa by default) is ever reported.
End stops at ±stroke/2 are plastic: the piston stops there (its velocity into the stop is set to 0,
the stop takes up the force pushing into it) and each impact is counted.

Integration: the control input is held over each control period (ZOH). The period is split into
``integration_steps`` classic RK4 steps for (x, v, p_b, p_t); the spool, being linear with a constant
input over the period, is propagated exactly with its state-transition matrix, and RK4's stages read
the spool opening at their own instants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

from .kernel import kernel
from .lines import lines_rhs
from .rig import PlantParams
from .valve import (AmplifierTransition, SpoolTransition, amplifier_transition, clip_command,
                    overlap_opening, spool_transition, valve_after, valve_stages)

if TYPE_CHECKING:
    from .lines import LineParams


@dataclass
class PlantState:
    x: float          # piston position [m]
    v: float          # piston velocity [m/s]
    p_b: float        # bottom-chamber gauge pressure [Pa]
    p_t: float        # top-chamber gauge pressure [Pa]
    spool: float      # spool opening, equivalent current [A]
    spool_rate: float  # [A/s]
    amplifier: float = 0.0  # the amplifier lag's output [A] (= the command without the lag)

    def as_tuple(self) -> tuple:
        """(x, v, p_b, p_t, spool, spool_rate): the state of the paper's valve order."""
        return (self.x, self.v, self.p_b, self.p_t, self.spool, self.spool_rate)


def equilibrium_state(p: PlantParams, x0: float | None = None,
                      ports: tuple[float, float] | None = None) -> PlantState:
    """Piston at rest at x0, pressures on p_b + p_t = p_S + p_R holding gravity and the static load
    (``ports``: the valve's port pressures when the supply lines are modelled)."""
    x0 = p.initial_position if x0 is None else x0
    p_S, p_R = ports if ports is not None else (p.p_S, p.p_R)
    force = p.m_p * p.g + p.load_force + p.load_stiffness * x0
    p_b = (force + p.A_t * (p_S + p_R)) / (p.A_b + p.A_t)
    p_t = p_S + p_R - p_b
    return PlantState(x0, 0.0, p_b, p_t, 0.0, 0.0)


class RhsConstants(NamedTuple):
    """The plant's constants as the right-hand side uses them (bound once per parameter set)."""
    C_v: float
    dpt: float            # orifice transition pressure [Pa]
    root_t: float         # sqrt(dpt)
    C_L: float
    A_b: float
    A_t: float
    V_b: float
    V_t: float
    beta: float
    F_c: float
    dF: float             # F_s - F_c
    inv_vs: float
    inv_vsm: float
    sig: float
    weight: float         # m_p·g
    inv_m: float
    load_force: float
    load_stiffness: float
    load_damping: float
    has_load: bool
    x_max: float          # end stops at ±stroke/2
    p_min: float          # gauge cavitation floor
    p_knee: float         # gauge cavitation knee
    inv_knee: float
    C_v_retract: float    # C_v for a negative opening (flow gain asymmetry)
    overlap: float        # spool dead band [A]
    stribeck_exponent: float
    air: float            # beta_e*air_fraction*p_atm [Pa]: the air's share of the compliance
    p_atm: float
    C_e: float            # external leakage [m³/(s·Pa)]


def rhs_constants(p: PlantParams) -> RhsConstants:
    x_max = 0.5 * p.stroke
    p_min = p.cavitation_pressure - p.p_atm
    p_knee = p.cavitation_knee_pressure - p.p_atm
    f0, k, c = p.load_force, p.load_stiffness, p.load_damping
    return RhsConstants(
        p.C_v * (1.0 + p.flow_gain_asymmetry), p.orifice_transition_pressure,
        math.sqrt(p.orifice_transition_pressure), p.C_L,
        p.A_b, p.A_t, p.V_b, p.V_t, p.beta_e, p.F_c, p.F_s - p.F_c, 1.0 / p.v_s,
        1.0 / p.friction_smoothing_velocity, p.sigma_v, p.m_p * p.g, 1.0 / p.m_p, f0, k, c,
        not (f0 == 0.0 and k == 0.0 and c == 0.0), x_max, p_min, p_knee, 1.0 / (p_knee - p_min),
        p.C_v * (1.0 - p.flow_gain_asymmetry), p.spool_overlap * p.rated_current,
        p.stribeck_exponent, p.beta_e * p.air_fraction * p.p_atm, p.p_atm, p.external_leakage)


@kernel
def orifice_root(dp: float, dpt: float, root_t: float) -> float:
    """:func:`.hydraulics.signed_root` with sqrt(dp_transition) given (the same formula)."""
    if dp >= dpt:
        return math.sqrt(dp)
    if dp <= -dpt:
        return -math.sqrt(-dp)
    u = dp / dpt
    return root_t * (5.0 * u - u * u * u) * 0.25


@kernel
def cavitation_factor(pg: float, p_min: float, inv_knee: float) -> float:
    """Smoothstep of the bulk modulus: 1 at the knee, 0 at the cavitation floor."""
    u = (pg - p_min) * inv_knee
    return 0.0 if u <= 0.0 else u * u * (3.0 - 2.0 * u)


@kernel
def air_softening(pg: float, air: float, p_atm: float) -> float:
    """beta_eff/beta_e of a chamber at gauge pressure pg with entrained air (isothermal):
    1/(1 + beta_e*air_fraction*p_atm/p_abs²), p_abs floored at 10 kPa (below it the cavitation
    knee governs)."""
    pa = pg + p_atm
    if pa < 1.0e4:
        pa = 1.0e4
    return 1.0 / (1.0 + air / (pa * pa))


@kernel
def plant_rhs(c: RhsConstants, x: float, v: float, pb: float, pt: float, s: float, p_S: float,
              p_R: float):
    """(dx, dv, dp_b, dp_t, q_supply, q_return): the piston and chamber equations at spool opening
    s, supply p_S and return p_R; the valve draws q_supply from its P port and returns q_return to
    its T port."""
    (C_v, dpt, root_t, C_L, A_b, A_t, V_b, V_t, beta, F_c, dF, inv_vs, inv_vsm, sig, weight,
     inv_m, f0, k_L, c_L, has_load, x_max, p_min, p_knee, inv_knee, C_vr, lap, expo, air, p_atm,
     C_e) = c
    if lap > 0.0:                      # overlap: the opening beyond the dead band
        s = overlap_opening(s, lap)
    if s >= 0.0:
        qb = C_v * s * orifice_root(p_S - pb, dpt, root_t)
        qt = C_v * s * orifice_root(pt - p_R, dpt, root_t)
        q_sup, q_ret = qb, qt
    else:
        qb = C_vr * s * orifice_root(pb - p_R, dpt, root_t)
        qt = C_vr * s * orifice_root(p_S - pt, dpt, root_t)
        q_sup, q_ret = -qt, -qb
    ql = C_L * (pb - pt)
    flow_b = qb - A_b * v - ql
    flow_t = -qt + A_t * v + ql
    if C_e > 0.0:                      # external leakage to the drain (atmospheric)
        flow_b -= C_e * pb
        flow_t -= C_e * pt
    kb = beta / (V_b + A_b * x)
    kt = beta / (V_t - A_t * x)
    if air > 0.0:
        kb *= air_softening(pb, air, p_atm)
        kt *= air_softening(pt, air, p_atm)
    if flow_b < 0.0 and pb < p_knee:
        kb *= cavitation_factor(pb, p_min, inv_knee)
    if flow_t < 0.0 and pt < p_knee:
        kt *= cavitation_factor(pt, p_min, inv_knee)
    r = v * inv_vs
    hump = math.exp(-r * r) if expo == 2.0 else math.exp(-abs(r) ** expo)
    f_net = (A_b * pb - A_t * pt - (F_c + dF * hump) * math.tanh(v * inv_vsm)
             - sig * v - weight)
    if has_load:
        f_net -= f0 + k_L * x + c_L * v          # F_L(x, v), tensile positive
    dv = f_net * inv_m
    if (x >= x_max and v >= 0.0 and dv > 0.0) or (x <= -x_max and v <= 0.0 and dv < 0.0):
        dv = 0.0  # the end stop takes up the force
    return v, dv, kb * flow_b, kt * flow_t, q_sup, q_ret


class Rhs:
    """Right-hand side of the piston and chamber equations for given parameters (no spool).

    Calling it is the pure function (x, v, p_b, p_t, spool) -> (dx, dv, dp_b, dp_t), used by the
    fixed-step integrator and by the ``solve_ivp`` reference in the tests.
    """

    def __init__(self, p: PlantParams):
        self.p = p
        self.c = rhs_constants(p)
        self.x_max, self.p_min, self.p_knee = self.c.x_max, self.c.p_min, self.c.p_knee

    def __call__(self, x, v, pb, pt, s, p_S=None, p_R=None):
        """(dx, dv, dp_b, dp_t) with the constant supply and return pressures (or those given)."""
        p = self.p
        return plant_rhs(self.c, x, v, pb, pt, s, p.p_S if p_S is None else p_S,
                         p.p_R if p_R is None else p_R)[:4]


@kernel
def constrain(c: RhsConstants, x: float, v: float, pb: float, pt: float):
    """End stops (plastic impact: the velocity into the stop is zeroed) and the cavitation floor of
    the chamber pressures, after an integration step that crossed them. Returns (x, v, p_b, p_t,
    end-stop impacts, pressures floored)."""
    x_max, p_min = c.x_max, c.p_min
    hits = 0
    floors = 0
    if x > x_max:
        x = x_max
        if v > 0.0:
            v = 0.0
            hits += 1
    elif x < -x_max:
        x = -x_max
        if v < 0.0:
            v = 0.0
            hits += 1
    if pb < p_min:
        pb = p_min
        floors += 1
    if pt < p_min:
        pt = p_min
        floors += 1
    return x, v, pb, pt, hits, floors


@kernel
def advance_period(c: RhsConstants, sp: SpoolTransition, am: AmplifierTransition, steps: int,
                   h: float, i_cmd: float, x: float, v: float, pb: float, pt: float, s: float,
                   sd: float, sa: float, pS: float, pR: float):
    """One control period of ``steps`` RK4 steps of h [s] with i_cmd [A] held (already clipped) and
    constant supply and return pressures. Returns (x, v, p_b, p_t, s, s', the amplifier lag's
    output, end-stop impacts, pressures floored)."""
    h2 = 0.5 * h
    h6 = h / 6.0
    x_max = c.x_max
    p_min = c.p_min
    hits = 0
    floors = 0
    for _ in range(steps):
        e, ea, s0, s1, s2 = valve_stages(sp, am, i_cmd, s, sd, sa)
        k1x, k1v, k1b, k1t, _, _ = plant_rhs(c, x, v, pb, pt, s0, pS, pR)
        k2x, k2v, k2b, k2t, _, _ = plant_rhs(c, x + h2 * k1x, v + h2 * k1v, pb + h2 * k1b,
                                             pt + h2 * k1t, s1, pS, pR)
        k3x, k3v, k3b, k3t, _, _ = plant_rhs(c, x + h2 * k2x, v + h2 * k2v, pb + h2 * k2b,
                                             pt + h2 * k2t, s1, pS, pR)
        k4x, k4v, k4b, k4t, _, _ = plant_rhs(c, x + h * k3x, v + h * k3v, pb + h * k3b,
                                             pt + h * k3t, s2, pS, pR)
        x += h6 * (k1x + 2.0 * (k2x + k3x) + k4x)
        v += h6 * (k1v + 2.0 * (k2v + k3v) + k4v)
        pb += h6 * (k1b + 2.0 * (k2b + k3b) + k4b)
        pt += h6 * (k1t + 2.0 * (k2t + k3t) + k4t)
        s, sd, sa = valve_after(sp, am, i_cmd, s2, e, ea, sd)
        if not (-x_max <= x <= x_max and pb >= p_min and pt >= p_min):
            x, v, pb, pt, dh, df = constrain(c, x, v, pb, pt)
            hits += dh
            floors += df
    return x, v, pb, pt, s, sd, sa, hits, floors


@kernel
def _stage_with_lines(c, L, x, v, pb, pt, y, sp):
    kx, kv, kb, kt, qs, qr = plant_rhs(c, x, v, pb, pt, sp, y[L.i_supply_port],
                                       y[L.i_return_port])
    return kx, kv, kb, kt, lines_rhs(L, y, qs, qr)


@kernel
def advance_period_with_lines(c: RhsConstants, L, sp: SpoolTransition, am: AmplifierTransition,
                              steps: int, h: float, i_cmd: float, x: float, v: float, pb: float,
                              pt: float, s: float, sd: float, sa: float, y):
    """:func:`advance_period` with the supply and return line states ``y`` integrated alongside
    (:mod:`.lines`): the valve sees the line pressures at its ports, and its flows drive the lines.
    Returns (x, v, p_b, p_t, s, s', the lag's output, y, end-stop impacts, pressures floored)."""
    h2 = 0.5 * h
    x_max, p_min = c.x_max, c.p_min
    hits = 0
    floors = 0
    for _ in range(steps):
        e, ea, s0, s1, s2 = valve_stages(sp, am, i_cmd, s, sd, sa)
        k1 = _stage_with_lines(c, L, x, v, pb, pt, y, s0)
        k2 = _stage_with_lines(c, L, x + h2 * k1[0], v + h2 * k1[1], pb + h2 * k1[2],
                               pt + h2 * k1[3], y + h2 * k1[4], s1)
        k3 = _stage_with_lines(c, L, x + h2 * k2[0], v + h2 * k2[1], pb + h2 * k2[2],
                               pt + h2 * k2[3], y + h2 * k2[4], s1)
        k4 = _stage_with_lines(c, L, x + h * k3[0], v + h * k3[1], pb + h * k3[2],
                               pt + h * k3[3], y + h * k3[4], s2)
        w = h / 6.0
        x += w * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
        v += w * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
        pb += w * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2])
        pt += w * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3])
        y = y + w * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4])
        s, sd, sa = valve_after(sp, am, i_cmd, s2, e, ea, sd)
        if not (-x_max <= x <= x_max and pb >= p_min and pt >= p_min):
            x, v, pb, pt, dh, df = constrain(c, x, v, pb, pt)
            hits += dh
            floors += df
    return x, v, pb, pt, s, sd, sa, y, hits, floors


class Plant:
    """Fixed-step simulation of the rig, advanced one control period at a time.

    ``advance(i_cmd)`` holds the commanded current (clipped to ±rated current, counted) over one
    control period. Same inputs give the same outputs bit for bit.
    """

    def __init__(self, params: PlantParams, control_period: float,
                 state: PlantState | None = None, lines: 'LineParams | None' = None):
        self.period = control_period
        self.lines = None
        if lines is not None and lines.supply_lines:
            from .lines import LineModel
            self.lines = LineModel(lines, params.p_atm)
            self.line_state = self.lines.initial_state()
        self.set_params(params)
        if state is None:
            ports = self.lines.port_pressures(self.line_state) if self.lines else None
            state = equilibrium_state(params, ports=ports)
        self.state = state
        self.time = 0.0
        self.steps = 0
        self.current_clips = 0     # commands beyond ±rated current (amplifier saturation)
        self.end_stop_hits = 0     # impacts on an end stop
        self.cavitation_floors = 0  # steps where a chamber pressure was floored

    def set_params(self, params: PlantParams) -> None:
        """Change the plant's truth between periods (live perturbation); the state carries over."""
        self.params = params
        self.rhs = Rhs(params)
        self.h = self.period / params.integration_steps
        self.spool = spool_transition(params, self.h)
        self.amplifier = amplifier_transition(params, self.h)

    def advance(self, i_cmd: float) -> None:
        """Advance one control period with the current command i_cmd [A] held (ZOH)."""
        p = self.params
        if i_cmd != i_cmd:
            raise ValueError('plant: current command is NaN')
        i_cmd, clipped = clip_command(i_cmd, p.rated_current)
        self.current_clips += clipped
        st = self.state
        if self.lines is not None:
            (st.x, st.v, st.p_b, st.p_t, st.spool, st.spool_rate, st.amplifier, self.line_state,
             hits, floors) = advance_period_with_lines(
                self.rhs.c, self.lines.constants, self.spool, self.amplifier, p.integration_steps,
                self.h, i_cmd, st.x, st.v, st.p_b, st.p_t, st.spool, st.spool_rate, st.amplifier,
                self.line_state)
        else:
            (st.x, st.v, st.p_b, st.p_t, st.spool, st.spool_rate, st.amplifier, hits,
             floors) = advance_period(
                self.rhs.c, self.spool, self.amplifier, p.integration_steps, self.h, i_cmd, st.x,
                st.v, st.p_b, st.p_t, st.spool, st.spool_rate, st.amplifier, p.p_S, p.p_R)
        self.end_stop_hits += hits
        self.cavitation_floors += floors
        self.steps += 1
        self.time = self.steps * self.period

    def supply_port_pressure(self) -> float:
        """Gauge pressure at the valve's P port [Pa]: the line's, or the constant p_S."""
        if self.lines is None:
            return self.params.p_S
        return self.lines.port_pressures(self.line_state)[0]

    def pressure_force(self) -> float:
        """True pressure force on the piston, A_b·p_b - A_t·p_t [N] (eq (5) for A_b = A_t)."""
        st = self.state
        return self.params.A_b * st.p_b - self.params.A_t * st.p_t
