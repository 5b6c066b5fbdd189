"""Piston velocity for the control loops: the motion observer (:mod:`.observer`, the default), the
LVDT differentiated, or the plant's ideal velocity sensor (ideal-sensor comparisons only).

The differentiator is a critically damped (zeta = 1, unless changed) second-order tracking filter
    x̂'' = w²·(x_lvdt - x̂) - 2·zeta·w·x̂',      v̂ = x̂'
advanced exactly once per control period with the LVDT sample held (ZOH), and read as its velocity's
exact average over that period, (x̂_end - x̂_start)/T (the end-of-period velocity of a filter this
fast against the period, w·T = 1.26 at 400 Hz and 2 kHz, reads 12 % low at every low frequency). It
passes the velocity below its corner frequency and rolls noise off at 40 dB/decade above it, instead
of amplifying it as a raw backward difference does; its price is a phase lag that grows towards the
corner frequency.
"""

from __future__ import annotations

from dataclasses import dataclass

from .kernel import kernel
from .lti import second_order_transition
from .spec import param


@dataclass(frozen=True)
class VelocityParams:
    velocity_source: str = param(
        'observer', '', 'piston velocity the cascade uses (the force loop takes the position '
        'loop\'s, /position_loop/state): observer (the motion observer on the LVDT and the chamber '
        'pressures), lvdt (filtered LVDT differentiator) or ideal (the plant\'s ideal velocity '
        'sensor: ideal-sensor comparisons only, the rig has none)',
        choices=('observer', 'lvdt', 'ideal'), read_only=True)
    velocity_filter_frequency: float = param(400.0, 'Hz', 'corner frequency of the LVDT '
                                             'differentiator', lo=1.0, hi=1.0e5, source='estimate')
    velocity_filter_damping: float = param(1.0, '1', 'damping ratio of the LVDT differentiator',
                                           lo=0.1, hi=10.0)


class VelocityEstimator:
    """Returns the loop's velocity [m/s] for each sample (position [m], ideal velocity [m/s] or NaN)."""

    def __init__(self, params: VelocityParams, control_period: float):
        self.params = params
        # (the observer is the position loop's own, :mod:`.observer`; this is the other two)
        self.ideal = params.velocity_source == 'ideal'
        self._phi = second_order_transition(params.velocity_filter_frequency,
                                            params.velocity_filter_damping, control_period)
        self._period = control_period
        self._x = None
        self._v = 0.0

    def set_params(self, params: VelocityParams, control_period: float) -> None:
        """New filter settings from the next sample on; the filter state carries over."""
        x, v = self._x, self._v
        self.__init__(params, control_period)
        self._x, self._v = x, v

    def update(self, position: float, ideal_velocity: float) -> float:
        if self.ideal:
            if ideal_velocity != ideal_velocity:
                raise ValueError('velocity_source is ideal but the sample carries no velocity '
                                 '(plant sensor ideal_velocity is false)')
            return ideal_velocity
        v, _, x, self._v = lvdt_velocity(self._phi, self._period, self._x is not None,
                                         0.0 if self._x is None else self._x, self._v, position)
        self._x = x
        return v


@kernel
def lvdt_velocity(phi, period: float, started: bool, x_f: float, v_f: float, position: float):
    """One sample of the LVDT differentiator (phi: its transition over the control period [s], see
    :func:`.lti.second_order_transition`). Returns (velocity, started, filter position, filter
    velocity): the velocity is the filter's average over the period; the first sample starts it
    at rest."""
    if not started:
        return 0.0, True, position, v_f
    # the newest sample drives the filter over the period that ended at it (a backward hold, so
    # the estimate at sample k already uses x_k); the average of x̂' over the period is exactly the
    # change of x̂ over it divided by the period
    a, b, c, d = phi
    e = x_f - position
    x_end = position + a * e + b * v_f
    return (x_end - x_f) / period, True, x_end, c * e + d * v_f
