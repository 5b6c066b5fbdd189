"""Interlocks of the rig's hydraulic controller, as the plant applies them (pure Python).

Each control period the plant checks its own measurements and the command it got; the first failed
check trips the interlock: the valve command is forced to zero (spool to null, the actuator holds),
the reason is latched until a reset succeeds. The checks:

- position (LVDT) outside ±``position_limit``, a band inside the end stops;
- a chamber pressure (transducer) above ``pressure_max`` or below ``pressure_min``;
- following error |x_LVDT - x_d| above ``position_error_limit``, x_d being the reference sample of
  the same instant; one that has not reached the plant in time (a late delivery) is replaced by the
  newest earlier one carried forward along its own derivatives (:func:`following_reference`), and
  the check is skipped for a sample whose newest reference is more than ``stale_command_periods``
  periods old;
- the command: not finite (NaN/inf);
- command staleness: in real time, no fresh command for ``stale_command_periods`` periods; in
  lockstep, no answer to the current sample for ``command_timeout`` seconds of wall time;
- an emergency stop (service call), and a recorder that stopped recording (when the plant waits for
  one).

A reset is accepted only when every check passes again on the latest sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .kernel import kernel
from .reference import RefSample, shift_reference
from .spec import param


@dataclass(frozen=True)
class InterlockParams:
    interlocks: bool = param(True, '', 'interlocks active (false: only the NaN-command interlock '
                             'acts, so a NaN never reaches the valve; no limit, staleness, timeout '
                             'or recorder trips)')
    position_limit: float = param(0.049, 'm', 'trip when |x_LVDT| exceeds this (end stops at '
                                  '±stroke/2 = ±0.051 m)', lo=0.0, lo_open=True, hi=5.0,
                                  source='estimate')
    pressure_max: float = param(23.0e6, 'Pa', 'trip when a chamber pressure (gauge) exceeds this '
                                '(about 110 % of the supply)', lo=0.0, lo_open=True, hi=1.0e8,
                                source='estimate')
    pressure_min: float = param(1.0e4, 'Pa', 'trip when a chamber pressure (absolute) falls below '
                                'this (cavitation)', lo=0.0, hi=1.0e7, source='estimate')
    position_error_limit: float = param(0.005, 'm', 'trip when |x_LVDT - x_d| exceeds this '
                                        '(following error)', lo=0.0, lo_open=True, hi=5.0,
                                        source='estimate')
    stale_command_periods: int = param(20, 'periods', 'real time: trip after this many periods '
                                       'without a fresh command', lo=1, hi=1000000)
    command_timeout: float = param(2.0, 's', 'lockstep: trip when the current sample is unanswered '
                                   'this long (wall time), naming the silent topic', lo=0.05,
                                   hi=3600.0)
    trip_end_after: float = param(0.5, 's', 'after a trip the plant runs on, valve at null, on the '
                                  'wall clock; the scenario ends after this much simulated time '
                                  '(0: runs until reset or stopped)', lo=0.0, hi=1.0e6)


class Interlock:
    """Latched trip state and the sample checks."""

    def __init__(self, params: InterlockParams):
        self.params = params
        self.reason: str | None = None
        self.trips = 0
        self.tripped_at: float | None = None       # simulated time of the trip [s]

    @property
    def tripped(self) -> bool:
        return self.reason is not None

    def check_sample(self, x: float, p_b_gauge: float, p_t_gauge: float, p_atm: float,
                     x_d: float | None) -> str | None:
        """The first limit a sample violates (None if all pass). x_d None: no reference yet."""
        code, value = sample_violation(self.params, x, p_b_gauge, p_t_gauge, p_atm,
                                       x_d is not None, 0.0 if x_d is None else x_d)
        return violation_reason(self.params, code, value, p_atm)

    @staticmethod
    def check_command(current: float) -> str | None:
        return violation_reason(None, COMMAND_NOT_FINITE if not math.isfinite(current) else 0,
                                current)

    def trip(self, reason: str, t: float) -> bool:
        """Latch a trip; False if one is latched already (the first reason is kept)."""
        if self.reason is not None:
            return False
        self.reason = reason
        self.trips += 1
        self.tripped_at = t
        return True

    def reset(self, blocker: str | None) -> tuple[bool, str]:
        """Clear the trip if ``blocker`` (the latest sample's check) is None."""
        if self.reason is None:
            return False, 'no interlock is tripped'
        if blocker is not None:
            return False, f'cause still present: {blocker}'
        old, self.reason, self.tripped_at = self.reason, None, None
        return True, f'reset (was: {old})'


#: codes of :func:`sample_violation` (0: none)
POSITION, BOTTOM_HIGH, BOTTOM_LOW, TOP_HIGH, TOP_LOW, FOLLOWING, COMMAND_NOT_FINITE = range(1, 8)


@kernel
def sample_violation(p: InterlockParams, x: float, p_b_gauge: float, p_t_gauge: float,
                     p_atm: float, has_x_d: bool, x_d: float):
    """The first limit a sample violates, as (code, value): 0 if all pass; the value is the one
    at fault (position [m], gauge pressure [Pa], following error [m])."""
    if not p.interlocks:
        return 0, 0.0
    if not math.isfinite(x) or abs(x) > p.position_limit:
        return POSITION, x
    if not math.isfinite(p_b_gauge) or p_b_gauge > p.pressure_max:
        return BOTTOM_HIGH, p_b_gauge
    if p_b_gauge + p_atm < p.pressure_min:
        return BOTTOM_LOW, p_b_gauge
    if not math.isfinite(p_t_gauge) or p_t_gauge > p.pressure_max:
        return TOP_HIGH, p_t_gauge
    if p_t_gauge + p_atm < p.pressure_min:
        return TOP_LOW, p_t_gauge
    if has_x_d and abs(x - x_d) > p.position_error_limit:
        return FOLLOWING, abs(x - x_d)
    return 0, 0.0


def violation_reason(p: InterlockParams | None, code: int, value: float,
                     p_atm: float = 0.0) -> str | None:
    """The trip reason for a :func:`sample_violation` code (None for 0)."""
    if code == 0:
        return None
    if code == COMMAND_NOT_FINITE:
        return f'non-finite servovalve current command ({value!r})'
    if code == POSITION:
        return f'position {value:.6g} m outside ±{p.position_limit:g} m (position_limit)'
    name = 'bottom' if code in (BOTTOM_HIGH, BOTTOM_LOW) else 'top'
    if code in (BOTTOM_HIGH, TOP_HIGH):
        return (f'{name}-chamber pressure {value / 1e6:.6g} MPa above '
                f'{p.pressure_max / 1e6:g} MPa (pressure_max)')
    if code in (BOTTOM_LOW, TOP_LOW):
        return (f'{name}-chamber pressure {(value + p_atm) / 1e6:.6g} MPa absolute below '
                f'{p.pressure_min / 1e6:g} MPa (pressure_min)')
    return (f'following error {value * 1e3:.4g} mm above '
            f'{p.position_error_limit * 1e3:g} mm (position_error_limit)')


def following_reference(t: float, t_ref: float, ref: RefSample, max_age: float,
                        age: float = 0.0) -> float | None:
    """x_d [m] at the readings' instant, ``age`` [s] before the sample's time ``t`` [s], for the
    following-error check, from the reference
    sample ``ref`` of time ``t_ref`` [s]: its own x_d when the times agree, else x_d carried to ``t``
    along the sample's derivatives (third-order Taylor; the remainder is at most
    max|x⁗_d|·Δt⁴/24: 4 µm for the nominal 10 mm, 5 Hz sine 10 ms late), or None (no check) when
    |t - t_ref| exceeds ``max_age`` [s]. Comparing with a stale x_d instead would report the
    reference's own motion as following error and trip a healthy run."""
    dt = t - t_ref
    if abs(dt) > max_age:
        return None
    dt -= age
    if dt == 0.0:
        return ref.x
    return shift_reference(ref, dt).x
