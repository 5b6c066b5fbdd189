"""The composed rig's process around its cycle: the main thread's watch on the period, the
composed nodes' clocks and outboxes, the cycle's closing report (parts of :mod:`.rig`)."""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

from rclpy.parameter import Parameter

from ..core.timebase import DurationHistogram

if TYPE_CHECKING:
    from .rig import ControlCycle


class PeriodWatch:
    """The main thread's eye on the real-time cycle: once a second of wall time, the share of
    ticks that ended after their deadline or were skipped; above ``LIMIT`` it warns (at most every
    ``EVERY`` s, with the counts since the last warning), so that a user sees at once that the
    machine does not give the loop its period (the figures: the manual, doc/realtime.md)."""

    LIMIT = 0.05
    EVERY = 10.0

    def __init__(self, cycle: ControlCycle):
        self.cycle = cycle
        self.t_last, self.t_warned = time.monotonic(), -math.inf
        self.last = self.since_warned = (0, 0, 0)      # ticks, late or skipped, skipped

    def _counts(self) -> tuple[int, int, int]:
        c = self.cycle
        return c.cycles + c.skipped, c.overruns + c.skipped, c.skipped

    def check(self) -> None:
        now = time.monotonic()
        if not self.cycle.realtime or now - self.t_last < 1.0:
            return
        counts = self._counts()
        ticks, bad = (a - b for a, b in zip(counts[:2], self.last[:2]))
        self.t_last, self.last = now, counts
        if ticks <= 0 or bad <= self.LIMIT * ticks or now - self.t_warned < self.EVERY:
            return
        n, late, skipped = (a - b for a, b in zip(counts, self.since_warned))
        self.t_warned, self.since_warned = now, counts
        self.cycle.plant.get_logger().warn(
            f'control cycle does not keep its period: {late} of {n} ticks since the last '
            f'report ended after their deadline or were skipped ({skipped} skipped: their '
            f'answer could no longer come in time); is the machine loaded? (doc/realtime.md)')


def _own_clocks(nodes, lockstep: bool) -> None:
    """The composed nodes take no /clock: in lockstep their clocks are the cycle's simulated
    time, set by the main thread (:func:`_set_clocks`), in real time the system's. Subscribed,
    the /clock that rig_io publishes came as thousands of events a second (each node one
    each), taken one a main-loop turn: a service request (~/get_state, a parameter set) waited
    behind them to the run's end (measured: 6-10 s)."""
    for n in nodes:
        n.set_parameters([Parameter('use_sim_time', value=False)])
        if lockstep:
            n.get_clock()._set_ros_time_is_active(True)
    if lockstep:
        _set_clocks(nodes, 0)


def _set_clocks(nodes, ns: int) -> None:
    from rclpy.time import Time
    t = Time(nanoseconds=ns)
    for n in nodes:
        n.get_clock().set_ros_time_override(t)


def _drain_outboxes(nodes) -> None:
    """What the composed nodes published from the cycle (diagnostics, parameter events, the
    interlock, completion): out now, from the executor's thread."""
    for n in nodes:
        box = n.outbox
        while box:
            pub, msg = box.popleft()
            n.publish_now(pub, msg)


def _quantiles(h: DurationHistogram) -> tuple[float, float, float]:
    """p50, p99 and max (nearest rank, to the histogram's 10 µs); NaNs when there are none."""
    if not len(h):
        return (math.nan,) * 3
    return h.quantile(0.5), h.quantile(0.99), h.max


def _percentiles(values) -> str:
    return 'p50 {:.3f} / p99 {:.3f} / max {:.3f} ms'.format(*(x * 1e3 for x in _quantiles(values)))


def _report(cycle: ControlCycle) -> None:
    pl = cycle.plant

    if cycle.realtime and not cycle.paced:
        pl.get_logger().info(f'control cycle start after its tick: '
                             f'{_percentiles(cycle.start_lateness)}; cycle time (read to write): '
                             f'{_percentiles(cycle.durations)}')
    pl.get_logger().info(
        f'control cycle: {cycle.cycles} cycles, {cycle.overruns} finished after their deadline '
        f'(max {cycle.max_lateness * 1e3:.3f} ms late), {pl.late_commands} late commands, '
        f'{cycle.not_published} samples not published' + (f'; {cycle.grant}' if cycle.grant else ''))
    pl._publish_diagnostics('control cycle report')
