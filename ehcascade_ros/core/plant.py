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
from typing import TYPE_CHECKING

from .lti import second_order_transition
from .rig import PlantParams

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

    def as_tuple(self) -> tuple:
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


def linear_load(p: PlantParams):
    """F_L(x, v) [N] from the plant's load parameters (constant + spring + damper), tensile positive."""
    f0, k, c = p.load_force, p.load_stiffness, p.load_damping
    if f0 == 0.0 and k == 0.0 and c == 0.0:
        return None
    return lambda x, v: f0 + k * x + c * v


class Rhs:
    """Right-hand side of the piston and chamber equations for given parameters (no spool).

    Calling it is the pure function (x, v, p_b, p_t, spool) -> (dx, dv, dp_b, dp_t), used by the
    fixed-step integrator and by the ``solve_ivp`` reference in the tests. The constants are bound
    once into a closure (this function runs 4·integration_steps times per control period).
    """

    def __init__(self, p: PlantParams, load=None):
        self.p = p
        self.load = load if load is not None else linear_load(p)
        self.x_max = 0.5 * p.stroke
        self.p_min = p.cavitation_pressure - p.p_atm          # gauge floor
        self.p_knee = p.cavitation_knee_pressure - p.p_atm    # gauge knee
        self._f = _make_rhs(p, self.load, self.x_max, self.p_min, self.p_knee)

    def __call__(self, x, v, pb, pt, s, p_S=None, p_R=None):
        """(dx, dv, dp_b, dp_t) with the constant supply and return pressures (or those given)."""
        p = self.p
        return self._f(x, v, pb, pt, s, p.p_S if p_S is None else p_S,
                       p.p_R if p_R is None else p_R)[:4]


def _make_rhs(p: PlantParams, load, x_max, p_min, p_knee):
    C_v, dpt = p.C_v, p.orifice_transition_pressure
    C_L, A_b, A_t, V_b, V_t, beta = p.C_L, p.A_b, p.A_t, p.V_b, p.V_t, p.beta_e
    F_c, dF, inv_vs, inv_vsm, sig = p.F_c, p.F_s - p.F_c, 1.0 / p.v_s, 1.0 / p.friction_smoothing_velocity, p.sigma_v
    weight, inv_m = p.m_p * p.g, 1.0 / p.m_p
    inv_knee = 1.0 / (p_knee - p_min)
    sqrt, exp, tanh = math.sqrt, math.exp, math.tanh
    root_t = sqrt(dpt)

    def sroot(dp):  # hydraulics.signed_root, inlined for speed (same formula)
        if dp >= dpt:
            return sqrt(dp)
        if dp <= -dpt:
            return -sqrt(-dp)
        u = dp / dpt
        return root_t * (5.0 * u - u * u * u) * 0.25

    def cav(pg):  # smoothstep: 1 at the knee, 0 at the cavitation floor
        u = (pg - p_min) * inv_knee
        return 0.0 if u <= 0.0 else u * u * (3.0 - 2.0 * u)

    def rhs(x, v, pb, pt, s, p_S, p_R):
        """Returns (dx, dv, dp_b, dp_t, q_supply, q_return): the valve draws q_supply from its P
        port at p_S and returns q_return to its T port at p_R."""
        if s >= 0.0:
            qb = C_v * s * sroot(p_S - pb)
            qt = C_v * s * sroot(pt - p_R)
            q_sup, q_ret = qb, qt
        else:
            qb = C_v * s * sroot(pb - p_R)
            qt = C_v * s * sroot(p_S - pt)
            q_sup, q_ret = -qt, -qb
        ql = C_L * (pb - pt)
        flow_b = qb - A_b * v - ql
        flow_t = -qt + A_t * v + ql
        kb = beta / (V_b + A_b * x)
        kt = beta / (V_t - A_t * x)
        if flow_b < 0.0 and pb < p_knee:
            kb *= cav(pb)
        if flow_t < 0.0 and pt < p_knee:
            kt *= cav(pt)
        r = v * inv_vs
        f_net = (A_b * pb - A_t * pt - (F_c + dF * exp(-r * r)) * tanh(v * inv_vsm) - sig * v
                 - weight)
        if load is not None:
            f_net -= load(x, v)
        dv = f_net * inv_m
        if (x >= x_max and v >= 0.0 and dv > 0.0) or (x <= -x_max and v <= 0.0 and dv < 0.0):
            dv = 0.0  # the end stop takes up the force
        return v, dv, kb * flow_b, kt * flow_t, q_sup, q_ret

    return rhs


class Plant:
    """Fixed-step simulation of the rig, advanced one control period at a time.

    ``advance(i_cmd)`` holds the commanded current (clipped to ±rated current, counted) over one
    control period. Same inputs give the same outputs bit for bit.
    """

    def __init__(self, params: PlantParams, control_period: float, load=None,
                 state: PlantState | None = None, lines: 'LineParams | None' = None):
        self.period = control_period
        self._load = load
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
        self.rhs = Rhs(params, self._load)
        self.h = self.period / params.integration_steps
        self.ideal_valve = params.valve_dynamics == 'ideal'
        self._half = second_order_transition(params.valve_frequency, params.valve_damping, 0.5 * self.h)
        self._full = second_order_transition(params.valve_frequency, params.valve_damping, self.h)

    def advance(self, i_cmd: float) -> None:
        """Advance one control period with the current command i_cmd [A] held (ZOH)."""
        p = self.params
        ir = p.rated_current
        if i_cmd > ir:
            i_cmd = ir
            self.current_clips += 1
        elif i_cmd < -ir:
            i_cmd = -ir
            self.current_clips += 1
        elif i_cmd != i_cmd:
            raise ValueError('plant: current command is NaN')
        if self.lines is not None:
            return self._advance_with_lines(i_cmd)
        f = self.rhs._f
        rhs = self.rhs
        pS, pR = p.p_S, p.p_R
        h = self.h
        h2 = 0.5 * h
        h6 = h / 6.0
        x_max = rhs.x_max
        p_min = rhs.p_min
        st = self.state
        x, v, pb, pt, s, sd = st.x, st.v, st.p_b, st.p_t, st.spool, st.spool_rate
        a2, b2, c2, d2 = self._half
        a1, b1, c1, d1 = self._full
        ideal = self.ideal_valve
        for _ in range(p.integration_steps):
            if ideal:
                s0 = s1 = s2 = i_cmd
            else:
                e = s - i_cmd
                s0 = s
                s1 = i_cmd + a2 * e + b2 * sd
                s2 = i_cmd + a1 * e + b1 * sd
            k1x, k1v, k1b, k1t, _, _ = f(x, v, pb, pt, s0, pS, pR)
            k2x, k2v, k2b, k2t, _, _ = f(x + h2 * k1x, v + h2 * k1v, pb + h2 * k1b, pt + h2 * k1t,
                                         s1, pS, pR)
            k3x, k3v, k3b, k3t, _, _ = f(x + h2 * k2x, v + h2 * k2v, pb + h2 * k2b, pt + h2 * k2t,
                                         s1, pS, pR)
            k4x, k4v, k4b, k4t, _, _ = f(x + h * k3x, v + h * k3v, pb + h * k3b, pt + h * k3t, s2,
                                         pS, pR)
            x += h6 * (k1x + 2.0 * (k2x + k3x) + k4x)
            v += h6 * (k1v + 2.0 * (k2v + k3v) + k4v)
            pb += h6 * (k1b + 2.0 * (k2b + k3b) + k4b)
            pt += h6 * (k1t + 2.0 * (k2t + k3t) + k4t)
            if ideal:
                s, sd = i_cmd, 0.0
            else:
                s, sd = s2, c1 * e + d1 * sd
            if not (-x_max <= x <= x_max and pb >= p_min and pt >= p_min):
                x, v, pb, pt = self._constrain(x, v, pb, pt)
        st.x, st.v, st.p_b, st.p_t, st.spool, st.spool_rate = x, v, pb, pt, s, sd
        self.steps += 1
        self.time = self.steps * self.period

    def _advance_with_lines(self, i_cmd: float) -> None:
        """The same RK4 with the supply and return line states integrated alongside: the valve
        sees the line pressures at its ports, and its flows drive the lines."""
        p = self.params
        f = self.rhs._f
        lm = self.lines
        x_max, p_min = self.rhs.x_max, self.rhs.p_min
        h = self.h
        h2 = 0.5 * h
        st = self.state
        x, v, pb, pt, s, sd = st.x, st.v, st.p_b, st.p_t, st.spool, st.spool_rate
        y = self.line_state
        a2, b2, c2, d2 = self._half
        a1, b1, c1, d1 = self._full
        ideal = self.ideal_valve
        i_s, i_r = lm.sl[0].start + lm.i_port_s, lm.sl[2].start + lm.i_port_r

        def stage(x, v, pb, pt, y, sp):
            kx, kv, kb, kt, qs, qr = f(x, v, pb, pt, sp, y[i_s], y[i_r])
            return kx, kv, kb, kt, lm.rhs(y, qs, qr)

        for _ in range(p.integration_steps):
            if ideal:
                s0 = s1 = s2 = i_cmd
            else:
                e = s - i_cmd
                s0 = s
                s1 = i_cmd + a2 * e + b2 * sd
                s2 = i_cmd + a1 * e + b1 * sd
            k1 = stage(x, v, pb, pt, y, s0)
            k2 = stage(x + h2 * k1[0], v + h2 * k1[1], pb + h2 * k1[2], pt + h2 * k1[3],
                       y + h2 * k1[4], s1)
            k3 = stage(x + h2 * k2[0], v + h2 * k2[1], pb + h2 * k2[2], pt + h2 * k2[3],
                       y + h2 * k2[4], s1)
            k4 = stage(x + h * k3[0], v + h * k3[1], pb + h * k3[2], pt + h * k3[3],
                       y + h * k3[4], s2)
            w = h / 6.0
            x += w * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
            v += w * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
            pb += w * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2])
            pt += w * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3])
            y = y + w * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4])
            if ideal:
                s, sd = i_cmd, 0.0
            else:
                s, sd = s2, c1 * e + d1 * sd
            if not (-x_max <= x <= x_max and pb >= p_min and pt >= p_min):
                x, v, pb, pt = self._constrain(x, v, pb, pt)
        st.x, st.v, st.p_b, st.p_t, st.spool, st.spool_rate = x, v, pb, pt, s, sd
        self.line_state = y
        self.steps += 1
        self.time = self.steps * self.period

    def _constrain(self, x, v, pb, pt):
        """End stops (plastic impact: the velocity into the stop is zeroed, counted) and the
        cavitation floor of the chamber pressures, after an integration step that crossed them."""
        x_max, p_min = self.rhs.x_max, self.rhs.p_min
        if x > x_max:
            x = x_max
            if v > 0.0:
                v = 0.0
                self.end_stop_hits += 1
        elif x < -x_max:
            x = -x_max
            if v < 0.0:
                v = 0.0
                self.end_stop_hits += 1
        if pb < p_min:
            pb = p_min
            self.cavitation_floors += 1
        if pt < p_min:
            pt = p_min
            self.cavitation_floors += 1
        return x, v, pb, pt

    def supply_port_pressure(self) -> float:
        """Gauge pressure at the valve's P port [Pa]: the line's, or the constant p_S."""
        if self.lines is None:
            return self.params.p_S
        return self.lines.port_pressures(self.line_state)[0]

    def pressure_force(self) -> float:
        """True pressure force on the piston, A_b·p_b - A_t·p_t [N] (eq (5) for A_b = A_t)."""
        st = self.state
        return self.params.A_b * st.p_b - self.params.A_t * st.p_t
