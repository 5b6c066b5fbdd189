"""Plausibility of the measurements and commands a loop receives, checked before the control law
sees them. A message that fails is refused (counted and reported by the node), never used."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .spec import param


@dataclass(frozen=True)
class InputLimits:
    max_position: float = param(0.055, 'm', 'refuse an LVDT reading |x| above this (outside the '
                                '±0.051 m stroke plus a margin for bias)', lo=0.0, lo_open=True,
                                hi=10.0, source='estimate')
    max_pressure: float = param(5.0e7, 'Pa', 'refuse a transducer reading (absolute) above this',
                                lo=0.0, lo_open=True, hi=1.0e9, source='estimate')
    max_velocity: float = param(10.0, 'm/s', 'refuse a velocity reading |v| above this', lo=0.0,
                                lo_open=True, hi=1.0e3, source='estimate')


def check_measurement(lim: InputLimits, position: float, p_b_abs: float, p_t_abs: float,
                      velocity: float | None) -> str | None:
    """Why a sensor sample is implausible, or None. velocity None/NaN: no velocity in the sample."""
    if not math.isfinite(position):
        return f'LVDT position is {position!r}'
    if abs(position) > lim.max_position:
        return f'LVDT position {position:.6g} m outside ±{lim.max_position:g} m (max_position)'
    reason = (check_pressure(lim, 'bottom-chamber pressure', p_b_abs)
              or check_pressure(lim, 'top-chamber pressure', p_t_abs))
    if reason:
        return reason
    if velocity is not None and not math.isnan(velocity):
        if not math.isfinite(velocity) or abs(velocity) > lim.max_velocity:
            return f'velocity {velocity!r} m/s outside ±{lim.max_velocity:g} m/s (max_velocity)'
    return None


def check_pressure(lim: InputLimits, name: str, p_abs: float) -> str | None:
    """Why a transducer reading (absolute [Pa]) is implausible, or None."""
    if not math.isfinite(p_abs):
        return f'{name} is {p_abs!r}'
    if p_abs < 0.0:
        return f'{name} {p_abs:.6g} Pa: a negative absolute pressure'
    if p_abs > lim.max_pressure:
        return f'{name} {p_abs:.6g} Pa above {lim.max_pressure:g} Pa (max_pressure)'
    return None


def check_values(**values: float) -> str | None:
    """Why one of the named values is not finite, or None."""
    for name, v in values.items():
        if not math.isfinite(v):
            return f'{name} is {v!r}'
    return None
