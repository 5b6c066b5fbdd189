"""Latency-aware cascade: the state the laws are evaluated at when commands act late.

With a command delay of d control periods (``command_delay``), the command computed from sample k
(taken at t_k) acts over [t_k + d·T, t_k + (d+1)·T). The paper's laws assume it acts at once; with
d > 0 evaluated at the measured state they answer a state d periods old, and the high-gain force
loop (k_o = K/Phi = 1000 1/s) has no phase to spare for that. With ``predict`` on, each loop
evaluates its law at the state predicted for t_k + H, H = d·T, and takes the reference there:

Motion, from the position loop's model (mass, friction and load estimates), at constant acceleration
over the horizon (the pressure force held at its measured value):

    â  = (A_p·p_L - F̂_L(x_p, ẋ_p) - F̂_f(ẋ_p) - m_p·g) / m_p                (14), measured state
    x̂  = x_p + ẋ_p·H + ½·â·H²                                               (P1)
    v̂  = ẋ_p + â·H                                                         (P2)

The position loop evaluates eq (20) at (x̂, v̂) with x_d(t_k + H), and sends â to the force loop
with the desired force (``/desired_force`` vector.z), so both loops use the same motion.

Load pressure, from the force loop's model (f̂_pL, ĝ_pL, eqs 3-4) and the commands still in flight,
i_{k-d} ... i_{k-1} (the force loop knows what it sent; each acts one period):

    p̂_L(t_k) = p_L,   dp̂_L/dt = f̂_pL(x̂(t), v̂(t), p̂_L) + ĝ_pL(x̂(t), p̂_L, sgn i_j)·i_j    (1)

along the motion (P1)-(P2), with RK4, ``steps`` steps a period. The force loop evaluates eq (16) or
(11) at (x̂(H), v̂(H), p̂_L(H)). Both chamber pressures move by ±(p̂_L - p_L)/2 (a matched symmetric
valve keeps p_b + p_t; used only by ``force_model: chamber_pressures``).

Why the motion is not integrated with the commands too: the position loop does not know them
(they are computed after its answer, in another node), and a position loop that waited for them
would make the graph serial. Measured in-process, the constant-acceleration motion does as well as
the exact coupled prediction (README, "Real time"). At d = 0 nothing is predicted: the laws are
exactly the paper's.
"""

from __future__ import annotations

from typing import Iterable, NamedTuple

from .hydraulics import f_pL, g_pL
from .kernel import kernel


class Motion(NamedTuple):
    x: float        # predicted position [m]
    v: float        # predicted velocity [m/s]


@kernel
def predict_motion(x_p: float, v_p: float, accel: float, horizon: float) -> Motion:
    """(P1), (P2): the piston at t + horizon [s] at constant acceleration accel [m/s²]."""
    return Motion(x_p + v_p * horizon + 0.5 * accel * horizon * horizon, v_p + accel * horizon)


@kernel
def predict_load_pressure(p_L: float, x_p: float, v_p: float, accel: float,
                          commands: Iterable[float], period: float, steps: int, beta_e: float,
                          C_v: float, C_L: float, p_S: float, p_R: float, A_p: float, V_b: float,
                          V_t: float) -> float:
    """Eq (1) integrated over one period per command [A] from p_L [Pa] (gauge), the piston moving
    along (P1)-(P2) from (x_p, v_p) at accel; RK4 with ``steps`` steps a period. The load-pressure
    model of the paper (symmetric actuator, A_b = A_t = A_p). Returns p̂_L at the end [Pa]."""
    h = period / steps
    tau = 0.0

    m = (x_p, v_p, accel, beta_e, C_v, C_L, p_S, p_R, A_p, V_b, V_t)
    p = p_L
    for i in commands:
        sgn = -1.0 if i < 0.0 else 1.0
        for _ in range(steps):
            k1 = _load_pressure_rate(m, tau, p, i, sgn)
            k2 = _load_pressure_rate(m, tau + 0.5 * h, p + 0.5 * h * k1, i, sgn)
            k3 = _load_pressure_rate(m, tau + 0.5 * h, p + 0.5 * h * k2, i, sgn)
            k4 = _load_pressure_rate(m, tau + h, p + h * k3, i, sgn)
            p += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            tau += h
    return p


@kernel
def _load_pressure_rate(m, t: float, p: float, i: float, sgn: float) -> float:
    """dp_L/dt by eq (1) at time t along the motion of ``m`` (x_p, v_p, accel, then the model)."""
    x_p, v_p, accel, beta_e, C_v, C_L, p_S, p_R, A_p, V_b, V_t = m
    x = x_p + v_p * t + 0.5 * accel * t * t
    v = v_p + accel * t
    return (f_pL(x, v, p, beta_e, A_p, A_p, V_b, V_t, C_L)
            + g_pL(x, p, sgn, beta_e, C_v, p_S, p_R, A_p, A_p, V_b, V_t) * i)
