"""Latency-aware cascade: the state the force law is evaluated at when commands act late.

The readings of sample k were taken md = ``measurement_delay`` periods before it, at t_k - md·T, and
the command computed from them acts d = ``command_delay`` periods after it, over
[t_k + d·T, t_k + (d+1)·T). The paper's laws assume both at once; with md + d > 0 evaluated at the
readings they answer a state md + d periods old, and the high-gain force loop has no phase to
spare for that. With ``predict`` on, the force loop evaluates its law at the state predicted for
the instant its command acts, H = (md + d)·T after the readings, from:

 - the position loop's motion estimate at the readings' instant (x_p, ẋ_p, â_p: :mod:`.observer`)
   and its acceleration at the horizon's end with the friction there (â_H, the reference's
   friction: (20') of :mod:`.position_loop`);
 - the measured load pressure p_L and the force loop's spool model (ŝ, dŝ/dt at the readings'
   instant: the assumed spool, ``valve_frequency``, ``valve_damping``, run on the commands that
   acted);
 - the md + d commands still in flight, i_{k-md-d} ... i_{k-1} (the force loop knows what it sent;
   each acts one period).

The motion, the load pressure and the spool are integrated together (RK4, ``steps`` a period; the
spool exactly, as the plant does):

    dp̂_L/dt = f̂_pL(x̂, v̂, p̂_L) + ĝ_pL(x̂, p̂_L, sgn i)·ŝ                              (1)
    dv̂/dt   = â(τ) + (A_p/m_p)·(p̂_L - p_L),   â(τ) = â_p + (â_H - â_p)·τ/H                (P1)
    dx̂/dt   = v̂                                                                         (P2)
    ŝ'' = ω_v²·(i - ŝ) - 2·ζ_v·ω_v·ŝ'                                                     (P3)

so the pressure force's change over the horizon accelerates the piston as eq (7) says, and the
friction changes as the reference does (a reversal within the horizon). Both chamber pressures move
by ±(p̂_L - p_L)/2 (a matched symmetric valve keeps p_b + p_t; used only by ``force_model:
chamber_pressures``). At md + d = 0 nothing is predicted: the laws are exactly the paper's.

Why the force loop and not both: the position loop does not know the commands (they are computed
after its answer, in another node), and a position loop that waited for them would make the graph
serial; it writes eq (20) for the instant the command acts with its feedback on the error at the
readings' instant instead (:mod:`.position_loop`). Measured, the constant-acceleration prediction
of the motion in both loops (no pressure, no spool) tripped every run at 500 Hz and cost the
adaptive cascade a factor 2 at 2 kHz (manual, "Control on the rig as built").
"""

from __future__ import annotations

from typing import NamedTuple

from .hydraulics import f_pL, g_pL
from .kernel import kernel
from .valve import overlap_opening, spool_after, spool_stages


class PredictedState(NamedTuple):
    x: float        # position [m]
    v: float        # velocity [m/s]
    p_L: float      # load pressure [Pa] (gauge)


@kernel
def predict_coupled(p_L: float, x_p: float, v_p: float, accel: float, accel_end: float,
                    force_per_mass: float, commands, spool, s: float, sd: float, period: float,
                    steps: int, beta_e: float, C_v: float, C_L: float, p_S: float, p_R: float,
                    A_p: float, V_b: float, V_t: float, flow_gain_asymmetry: float = 0.0,
                    overlap: float = 0.0) -> PredictedState:
    """(1), (P1)-(P3) over one period per command [A] from the readings' instant: p_L [Pa]
    (gauge), the motion (x_p, v_p) with the acceleration ``accel`` there and ``accel_end`` at the
    end [m/s²], ``force_per_mass`` A_p/m_p [m²/kg], the spool model ``spool`` (a
    :class:`.valve.SpoolTransition` over a step of period/steps) from its opening s [A] and rate
    sd [A/s]. The load-pressure model of the paper (symmetric actuator, A_b = A_t = A_p), with the
    valve model's flow gain by direction (C_v·(1 ± a)) and overlap [A] where the force loop has
    them. Returns the state at the end."""
    h = period / steps
    x, v, p = x_p, v_p, p_L
    n = len(commands)
    slope = (accel_end - accel) / (period * n) if n > 0 else 0.0
    tau = 0.0
    for i in commands:
        sgn = -1.0 if i < 0.0 else 1.0
        cv = C_v * (1.0 + flow_gain_asymmetry * sgn) if flow_gain_asymmetry != 0.0 else C_v
        for _ in range(steps):
            e, s0, s1, s2 = spool_stages(spool, i, s, sd)
            if overlap > 0.0:
                s0 = overlap_opening(s0, overlap)
                s1 = overlap_opening(s1, overlap)
                s2 = overlap_opening(s2, overlap)
            a0 = accel + slope * tau
            a1 = accel + slope * (tau + 0.5 * h)
            a2 = accel + slope * (tau + h)
            k1x, k1v, k1p = _rates(x, v, p, s0, sgn, p_L, a0, force_per_mass, beta_e, cv, C_L,
                                   p_S, p_R, A_p, V_b, V_t)
            k2x, k2v, k2p = _rates(x + 0.5 * h * k1x, v + 0.5 * h * k1v, p + 0.5 * h * k1p, s1,
                                   sgn, p_L, a1, force_per_mass, beta_e, cv, C_L, p_S, p_R, A_p,
                                   V_b, V_t)
            k3x, k3v, k3p = _rates(x + 0.5 * h * k2x, v + 0.5 * h * k2v, p + 0.5 * h * k2p, s1,
                                   sgn, p_L, a1, force_per_mass, beta_e, cv, C_L, p_S, p_R, A_p,
                                   V_b, V_t)
            k4x, k4v, k4p = _rates(x + h * k3x, v + h * k3v, p + h * k3p, s2, sgn, p_L, a2,
                                   force_per_mass, beta_e, cv, C_L, p_S, p_R, A_p, V_b, V_t)
            x += h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
            v += h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
            p += h / 6.0 * (k1p + 2.0 * k2p + 2.0 * k3p + k4p)
            s, sd = spool_after(spool, i, s2, e, sd)
            tau += h
    return PredictedState(x, v, p)


@kernel
def _rates(x, v, p, opening, sgn, p_L0, accel, force_per_mass, beta_e, C_v, C_L, p_S, p_R, A_p,
           V_b, V_t):
    """(dx/dt, dv/dt, dp_L/dt) of (1), (P1), (P2) with the valve open as ``opening`` [A]."""
    return (v, accel + force_per_mass * (p - p_L0),
            f_pL(x, v, p, beta_e, A_p, A_p, V_b, V_t, C_L)
            + g_pL(x, p, sgn, beta_e, C_v, p_S, p_R, A_p, A_p, V_b, V_t) * opening)
