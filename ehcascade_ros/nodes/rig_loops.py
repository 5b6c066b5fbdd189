"""The composed rig's cycle loops, a part of :class:`.rig.ControlCycle`: the timed loop
(lockstep back to back; real time at absolute deadlines on the monotonic clock, a tick far
behind read and skipped) and the loop paced by the hardware's clock (each tick when its sample
comes). The reasons and the measurements: the manual's real-time page (doc/realtime.md)."""

from __future__ import annotations

import gc
import math
import time

from ..core.hardware import HardwareError
from ..core.timebase import sample_stamp_ns
from ..realtime import grant_realtime
from .common import _SIGINT_COUNT, running

#: [s] how far behind its tick a real-time cycle still computes it (its answer acts if it is in
#: time, else as the newest that came); further behind, ticks are read and skipped so that the
#: cycle catches up (at ~0.1 ms a cycle, 20 ms of backlog take ~5 ms to work off at 2 kHz)
CATCH_UP = 0.02


def _grant_realtime(log) -> str:
    """SCHED_FIFO and the last CPU for the calling thread, where the OS allows; says what it got."""
    text = 'control cycle thread: ' + grant_realtime(80, 'last')
    log.info(text)
    return text


class CycleLoops:
    """The loops of :class:`.rig.ControlCycle` (its state and its per-tick steps are there)."""

    def run(self) -> None:
        try:
            self._run()
        except BaseException as exc:   # noqa: BLE001 - reported by the main thread
            self.error = exc
        finally:
            self.finished.set()

    def _run(self) -> None:
        from std_msgs.msg import Header

        from .common import to_time
        pl = self.plant
        if self.realtime:
            self.grant = _grant_realtime(pl.get_logger())
        while running() and not (pl.active and pl.recorder_ready and self.ring.reader_ready):
            time.sleep(0.01)
        if not running():
            return
        self.bind()
        self.running = True
        gc.collect()
        gc.freeze()        # start-up objects out of the collector's way: no long pass in a cycle
        pl.activate_hardware()
        if self.paced:
            self._run_paced()
            return
        T = self.period
        path = pl.path
        t0_mono = time.monotonic()
        t0_ns = pl.get_clock().now().nanoseconds if self.realtime else 0
        pl.started = True
        pl._wall0 = t0_mono
        pl.publish(pl.pub_start, Header(stamp=to_time(t0_ns), frame_id='sample 0'))
        pl.cycle_counters = self.counters
        origin = (t0_mono, 0)        # the pacing: tick k is due at origin[0] + (k - origin[1])·T
        for held in self._ticks():
            if held:                 # after a hold (deactivate, activate): the clock from now
                t0_mono += held
                origin = (origin[0] + held, origin[1])
                if self.realtime:
                    t0_ns += int(round(held * 1e9))
            k = pl.k
            paced = self.realtime or pl.interlock.tripped
            if paced and not self.realtime and origin[1] == 0:
                origin = (time.monotonic(), k)       # lockstep, tripped: the wall clock from now
            if paced:
                wait = origin[0] + (k - origin[1]) * T - time.monotonic()
                if wait > 0.0:
                    time.sleep(wait)
            began = time.monotonic()
            # the answer to sample k acts over the period from tick k + d, which the rig
            # simulates at tick k + d + 1: it is in time if it is there by then (the period
            # from tick k is simulated at tick k + 1: what has come by then acts)
            now = t0_mono + (k + 1) * T if self.realtime else math.inf
            stamp = t0_ns + sample_stamp_ns(k, self.rate)
            if self.realtime and began - (t0_mono + k * T) > CATCH_UP:
                # far behind (a stall): the tick is read, not computed, so that the cycle
                # catches up. Less far behind, the controllers take every sample, late or not:
                # their estimators and filters are designed for one a period (measured: after
                # one sample left out, the observer's velocity 2.8x the truth, and the run's
                # max error 1.5x its twin's from that one tick)
                row = self._skip(k, stamp, t0_ns)
                self.skipped += 1
                pl._step(now=now)
                self._hand_over(stamp, k, row)
                continue
            u, row = self._cycle(k, stamp, t0_ns)
            if self.realtime:
                ended = time.monotonic()
                self.start_lateness.add(began - (t0_mono + k * T))
                self.durations.add(ended - began)
                late = ended - (t0_mono + (k + 1) * T)    # after its deadline
                if late > 0.0:
                    self.overruns += 1
                    if late > self.max_lateness:
                        self.max_lateness = late
                path.offer(k, u.current, u.hold_rate, ended)
            else:
                path.offer(k, u.current, u.hold_rate)
            pl._step(now=now)
            self._hand_over(stamp, k, row)


    def _ticks(self):
        """One step a tick until SIGINT or the run's end: SIGINT is a counter read every tick,
        the context's state (rclpy.ok(), a lock and a call into rcl: 6 % of a lockstep cycle,
        profiled) every 100 ticks."""
        sigint, until_check, pl = _SIGINT_COUNT, 0, self.plant
        while not sigint[0] and not pl.completed:
            until_check -= 1
            if until_check < 0:
                until_check = 100
                if not running():
                    return
            if not pl.active:
                held = self._hold()
                if not pl.active:
                    return
                yield held
                continue
            yield 0.0

    def _run_paced(self) -> None:
        """The cycle paced by the hardware's clock: each tick begins when its sample comes (the
        hardware's read waits for it); the command written acts from the hardware's next tick
        (its lead), so whether it came in time is the hardware's count. A tick whose sample
        never came (or came while the cycle was behind) is counted, not computed; silence
        beyond the component's timeout trips the interlock, and the run ends once it lasts
        ``trip_end_after`` s of wall time after the trip."""
        from std_msgs.msg import Header

        from .common import to_time
        pl, T, hw = self.plant, self.period, self.hardware
        started_ns = None
        for _ in self._ticks():
            try:
                meas = hw.read()
            except HardwareError as exc:
                if not pl.interlock.tripped:
                    pl.hardware_failed(exc)
                self.hardware_silences += 1
                if self._silent_since is None:
                    self._silent_since = time.monotonic()
                end = pl.interlock.params.trip_end_after
                if end > 0 and time.monotonic() - self._silent_since >= end:
                    pl._complete(f'ended by the interlock: {pl.interlock.reason}')
                continue
            arrived = time.monotonic()
            self._silent_since = None
            if started_ns is None:       # sample 0: the run's time origin is its arrival
                started_ns = pl.get_clock().now().nanoseconds if self.realtime else 0
                pl.started = True
                pl._wall0 = arrived
                pl.publish(pl.pub_start, Header(stamp=to_time(started_ns), frame_id='sample 0'))
                pl.cycle_counters = self.counters
            k = pl.k
            if meas.tick is not None and meas.tick > k:    # ticks whose sample never came
                pl.hardware_ticks_missed += meas.tick - k
                pl.k = k = meas.tick
            stamp = started_ns + sample_stamp_ns(k, self.rate)
            u, row = self._cycle(k, stamp, started_ns, meas)
            ended = time.monotonic()
            if self.realtime:
                self.durations.add(ended - arrived)
                late = ended - (arrived + T)       # past the hardware's next tick, at the latest
                if late > 0.0:
                    self.overruns += 1
                    self.max_lateness = max(self.max_lateness, late)
            self.core.path.offer(k, u.current, u.hold_rate)
            pl._step()
            self._hand_over(stamp, k, row)
