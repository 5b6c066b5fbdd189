"""One control cycle, as ros2_control's controller manager runs it: read the hardware, update the
controllers, write the command through the delay line and the interlock (pure Python).

- :class:`Controllers`: the position loop and, in the cascade, the force loop; ``update`` turns one
  measurement and the reference into the answer (the valve current) and the loops' outputs.
- :class:`CommandPath`: the answers on their way to the valve: the command delay d (the answer to
  sample k acts over the period from tick k + d) and what acts when an answer is late.
- :func:`interlocked`: the interlock between the command and the valve.
- :class:`ControlCycle`: these around a hardware component (:mod:`.hardware`), a tick at a time.
  The in-process runner and the composed rig run it whole, ``regress`` its update; the separate
  graph's plant node runs its write half and the loop nodes the two halves of its update.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Callable

from .force_loop import ForceLoop, ForceLoopOutput, hold_rate
from .interlock import Interlock, following_reference
from .position_loop import PositionController
from .reference import RefSample
from .sensors import Measurement
from .timebase import sample_stamp_ns, stamp_seconds


@dataclass
class Update:
    """The controllers' answer to one sample."""
    position: object                    # .position_loop.PositionOutput
    force: ForceLoopOutput | None       # None: the PIDF (or the force loop did not run)
    current: float                      # the answer [A]
    hold_rate: float = 0.0              # [A/s] along which a late successor carries it (eq H)


class Controllers:
    """The position loop and (cascade) the force loop, updated together on one sample."""

    def __init__(self, position: PositionController, force: ForceLoop | None):
        self.position = position
        self.force = force

    def update(self, ref: RefSample, meas: Measurement, ahead: RefSample | None = None,
               with_hold_rate: bool = False, run_force: bool = True) -> Update:
        """The position loop on the readings and the reference (``ahead``: the reference where the
        command acts, with a command delay), then the force loop on the position loop's motion
        estimate and desired force. ``with_hold_rate``: also the rate a late successor carries
        the answer on along (eq H). ``run_force`` False: the position loop only (a sample the
        force loop did not compute, in a recording)."""
        pos = self.position.update(ref, meas.position, meas.p_b_abs, meas.p_t_abs, meas.velocity,
                                   ahead)
        if self.force is None:
            return Update(pos, None, pos.current)
        if not run_force:
            return Update(pos, None, math.nan)
        out = self.force.step(pos.position, pos.velocity, pos.accel, pos.accel_ahead,
                              meas.p_b_abs, meas.p_t_abs, pos.F_pd, pos.dF_pd, meas.p_s_abs,
                              pos.force_loop_accel)
        rate = hold_rate(self.force.params, meas.position,
                         (ahead if ahead is not None else ref).a, out.g_F) \
            if with_hold_rate else 0.0
        return Update(pos, out, out.current, rate)

    def counters(self) -> dict[str, int]:
        f = self.force
        return dict(current_limit_hits=(f.current_limit_hits if f is not None
                                        else self.position.current_limit_hits),
                    gain_guard_hits=f.gain_guard_hits if f is not None else 0)


class CommandPath:
    """The answers between the controllers and the valve, keyed by the sample they answer.

    The command acting over the period from tick k is the answer to sample k - ``delay`` (0 A
    before the first). An answer that has not come by then (``now``: what has arrived by the
    instant the period is simulated or output) is a late command, counted: the newest earlier
    answer that has come acts instead, else the one acting carried on for up to ``ramp_periods``
    along the rate its controller gave with it (eq H, :func:`.force_loop.hold_rate`), then held.
    Answers up to the one used are dropped; an answer to a sample already passed, or a second
    answer to one sample, is refused (never applied twice, never out of order)."""

    def __init__(self, delay: int, period: float, ramp_periods: int = 0):
        self.delay = delay
        self.period = period
        self.ramp_periods = ramp_periods
        self._answers: dict[int, tuple[float, float, float]] = {}   # k -> (current, rate, came)
        self.command = 0.0          # the command acting [A]
        self.command_sample = -1    # the sample it answers (-1: none yet)
        self._rate = 0.0
        self._left = 0
        self.late_commands = 0

    def offer(self, k: int, current: float, rate: float = 0.0, came: float = -math.inf) -> bool:
        """The answer to sample ``k``, there from time ``came`` [s]; False (not kept) for a sample
        whose successor already acts, or one answered already."""
        if k <= self.command_sample or k in self._answers:
            return False
        self._answers[k] = (current, rate, came)
        return True

    def has(self, k: int) -> bool:
        return k in self._answers

    def awaited(self, tick: int) -> int | None:
        """The sample whose answer acts from ``tick`` (None: before the first, 0 A)."""
        return tick - self.delay if tick >= self.delay else None

    def take(self, tick: int, now: float = math.inf, count_late: bool = True) -> tuple[float, bool]:
        """The command for the period from ``tick``, and whether it is the answer due (in time)."""
        want = self.awaited(tick)
        if want is None:
            return self.command, True
        due = self._answers.get(want)
        in_time = due is not None and due[2] <= now
        if in_time:
            used = want
        else:
            if count_late:
                self.late_commands += 1
            earlier = [k for k, a in self._answers.items() if k < want and a[2] <= now]
            used = max(earlier) if earlier else None
        if used is not None:
            self.command, self._rate, _ = self._answers[used]
            self.command_sample, self._left = used, self.ramp_periods
            for k in [k for k in self._answers if k <= used]:
                del self._answers[k]
        elif self._left > 0:
            self.command += self._rate * self.period                               # (H)
            self._left -= 1
        return self.command, in_time

    def stop_holding(self) -> None:
        """After a trip: nothing is carried on; 0 A until a new answer acts."""
        self.command, self._rate, self._left = 0.0, 0.0, 0


def interlocked(interlock: Interlock, command: float,
                sample_check: Callable[[], str | None]) -> tuple[float, str | None]:
    """What reaches the valve: ``command``, or 0 A once the interlock is tripped; with the reason
    of a check that fails now (the command's, then ``sample_check()``'s), for the caller to latch
    (the valve is at 0 A from this period)."""
    if interlock.tripped:
        return 0.0, None
    reason = interlock.check_command(command) or sample_check()
    return (command, None) if reason is None else (0.0, reason)


@dataclass
class Sample:
    """What the cycle read at tick k."""
    k: int
    offset_ns: int              # the sample's instant from the run's sample 0 [ns]
    t: float                    # the same [s]
    meas: Measurement
    ref: RefSample
    ahead: RefSample | None     # the reference where the command acts (command delay > 0)


class ControlCycle:
    """read -> update -> write at tick k, around a hardware component (``read()`` a
    :class:`.sensors.Measurement`, ``write(current)`` over one period). ``on_trip(reason, t)``
    latches a failed check (default: the interlock's own ``trip``). The reference's samples are
    taken at t = k·T; the interlock compares the LVDT with the reference of the instant it
    measured (``measurement_delay`` periods before the sample)."""

    def __init__(self, hardware, controllers: Controllers | None, reference, path: CommandPath,
                 interlock: Interlock, rate: float, measurement_delay: int = 0,
                 p_atm: float = 101325.0, on_trip=None):
        self.hardware = hardware
        self.controllers = controllers
        self.reference = reference
        self.path = path
        self.interlock = interlock
        self.rate = rate
        self.period = 1.0 / rate
        self.age = measurement_delay * self.period
        self.horizon_ns = sample_stamp_ns(path.delay, rate)
        self.p_atm = p_atm
        self.on_trip = on_trip or interlock.trip
        self.valve = 0.0            # the command the hardware was given last [A]
        self._given: deque = deque(maxlen=4)     # (tick it acts from, command) of the last writes

    def read(self, k: int, offset_ns: int, meas: Measurement | None = None) -> Sample:
        """The hardware's sensors at tick k (``meas``: read already, where the hardware's clock
        paces the cycle) and the reference at its instant ``offset_ns`` from sample 0 (and, with
        a command delay, d periods on)."""
        t = stamp_seconds(offset_ns)
        ahead = self.reference(stamp_seconds(offset_ns + self.horizon_ns)) if self.path.delay \
            else None
        return Sample(k, offset_ns, t, meas if meas is not None else self.hardware.read(),
                      self.reference(t), ahead)

    def update(self, s: Sample, with_hold_rate: bool = False) -> Update:
        return self.controllers.update(s.ref, s.meas, s.ahead, with_hold_rate)

    def sample_check(self, s: Sample) -> str | None:
        """The interlock's check of a sample (its readings against the reference they follow)."""
        m = s.meas
        x_d = following_reference(s.t, s.t, s.ref, math.inf, self.age)
        return self.interlock.check_sample(m.position, m.p_b_abs - self.p_atm,
                                           m.p_t_abs - self.p_atm, self.p_atm, x_d)

    def write(self, tick: int, check: Callable[[], str | None], t: float, now: float = math.inf,
              count_late: bool = True) -> tuple[float, bool]:
        """Tick ``tick``'s command (the delay line's), through the interlock (``check``: the
        sample's checks, run unless tripped), to the hardware over one period; returns what the
        valve got and whether the answer due was in time."""
        command, in_time = self.path.take(tick, now, count_late)
        self.valve, reason = interlocked(self.interlock, command, check)
        if reason is not None:
            self.on_trip(reason, t)
            self.path.stop_holding()
        self.hardware.write(self.valve)
        self._given.append((tick, self.valve))
        return self.valve, in_time

    def valve_over(self, k: int) -> float:
        """The command the hardware was given for the period from tick k [A] (a hardware with a
        lead was given it at the write before; 0 A before the first)."""
        for tick, command in reversed(self._given):
            if tick <= k:
                return command
        return 0.0

    def tick(self, k: int) -> tuple[Sample, Update]:
        """The whole cycle in lockstep: read, update, the answer into the delay line, write (the
        command for the period from tick k + the hardware's lead)."""
        s = self.read(k, sample_stamp_ns(k, self.rate))
        u = self.update(s)
        self.path.offer(k, u.current, u.hold_rate)
        self.write(k + getattr(self.hardware, 'lead', 0), lambda: self.sample_check(s), s.t)
        return s, u
