"""The servovalve as the simulated rig has it: the amplifier's saturation, an optional first-order
lag (servo amplifier, pilot stage) and the spool's second order, propagated exactly over an
integration step with the current held (the valve is linear between its saturation and its
flows; the flows are the plant's, :func:`.plant.plant_rhs`).

The spool's opening is expressed as the equivalent current [A]:
    a' = w_a·(i - a)                        (the lag; without it a = i)
    s'' = w_v²·(a - s) - 2·zeta_v·w_v·s'    (second-order spool; 'ideal': s = a)
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import scipy.linalg

from .kernel import kernel
from .lti import second_order_transition

if TYPE_CHECKING:
    from .rig import PlantParams


@kernel
def overlap_opening(s: float, lap: float) -> float:
    """The opening [A] a spool at s passes with an overlap lap [A]: the part beyond the dead band
    (0 inside it)."""
    if s > lap:
        return s - lap
    if s < -lap:
        return s + lap
    return 0.0


@kernel
def clip_command(i_cmd: float, rated: float):
    """The servo amplifier's saturation: (i clipped to ±rated [A], clipped?)."""
    if i_cmd > rated:
        return rated, True
    if i_cmd < -rated:
        return -rated, True
    return i_cmd, False


class SpoolTransition(NamedTuple):
    """The spool's exact transitions over half and a whole integration step (ideal: s = i)."""
    ideal: bool
    a2: float
    b2: float
    a1: float
    b1: float
    c1: float
    d1: float


def spool_transition(p: PlantParams, h: float) -> SpoolTransition:
    a2, b2, _, _ = second_order_transition(p.valve_frequency, p.valve_damping, 0.5 * h)
    a1, b1, c1, d1 = second_order_transition(p.valve_frequency, p.valve_damping, h)
    return SpoolTransition(p.valve_dynamics == 'ideal', a2, b2, a1, b1, c1, d1)


@kernel
def spool_stages(sp: SpoolTransition, i_cmd: float, s: float, sd: float):
    """The spool opening at the start, middle and end of an integration step with i_cmd held
    (exact: the spool is linear): (s - i_cmd, s0, s_half, s_end)."""
    if sp.ideal:
        return 0.0, i_cmd, i_cmd, i_cmd
    e = s - i_cmd
    return e, s, i_cmd + sp.a2 * e + sp.b2 * sd, i_cmd + sp.a1 * e + sp.b1 * sd


@kernel
def spool_after(sp: SpoolTransition, i_cmd: float, s_end: float, e: float, sd: float):
    """The spool's (opening, rate) after the step."""
    if sp.ideal:
        return i_cmd, 0.0
    return s_end, sp.c1 * e + sp.d1 * sd


class AmplifierTransition(NamedTuple):
    """A first-order lag (amplifier, pilot) a' = w_a·(i - a) ahead of the spool, with the spool
    driven by a: the third-order valve's exact transition over half and a whole step, in the error
    coordinates (a - i, s - i, s'). ``on`` False: no lag (the paper's valve)."""
    on: bool
    decay: float          # exp(-w_a·h)
    h0: float             # s at the half step: i + h0·(a - i) + h1·(s - i) + h2·s'
    h1: float
    h2: float
    f0: float             # s at the end
    f1: float
    f2: float
    r0: float             # s' at the end
    r1: float
    r2: float


def amplifier_transition(p: PlantParams, h: float) -> AmplifierTransition:
    if p.amplifier_frequency <= 0.0:
        return AmplifierTransition(False, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    wa = 2.0 * math.pi * p.amplifier_frequency
    if p.valve_dynamics == 'ideal':    # the spool follows the lag's output: s = a
        return AmplifierTransition(True, math.exp(-wa * h), math.exp(-0.5 * wa * h), 0.0, 0.0,
                                   math.exp(-wa * h), 0.0, 0.0, 0.0, 0.0, 0.0)
    w = 2.0 * math.pi * p.valve_frequency
    m = np.array([[-wa, 0.0, 0.0], [0.0, 0.0, 1.0], [w * w, -w * w, -2.0 * p.valve_damping * w]])
    half, full = scipy.linalg.expm(m * 0.5 * h), scipy.linalg.expm(m * h)
    return AmplifierTransition(True, float(full[0, 0]), *map(float, half[1]),
                               *map(float, full[1]), *map(float, full[2]))


@kernel
def valve_stages(sp: SpoolTransition, am: AmplifierTransition, i_cmd: float, s: float, sd: float,
                 sa: float):
    """The spool opening at the start, middle and end of an integration step, with or without the
    amplifier lag (state sa [A]): (spool error s - i, lag error sa - i, s0, s_half, s_end)."""
    if not am.on:
        e, s0, s1, s2 = spool_stages(sp, i_cmd, s, sd)
        return e, 0.0, s0, s1, s2
    e = s - i_cmd
    ea = sa - i_cmd
    return (e, ea, s, i_cmd + am.h0 * ea + am.h1 * e + am.h2 * sd,
            i_cmd + am.f0 * ea + am.f1 * e + am.f2 * sd)


@kernel
def valve_after(sp: SpoolTransition, am: AmplifierTransition, i_cmd: float, s_end: float,
                e: float, ea: float, sd: float):
    """The valve's (opening, rate, lag output) after the step."""
    if not am.on:
        s, sd = spool_after(sp, i_cmd, s_end, e, sd)
        return s, sd, i_cmd
    return s_end, am.r0 * ea + am.r1 * e + am.r2 * sd, i_cmd + am.decay * ea
