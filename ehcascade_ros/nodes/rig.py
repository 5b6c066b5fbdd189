"""``rig``: the whole control loop in one process, as ros2_control's controller_manager runs it:
the core's control cycle (:mod:`..core.cycle`: read the hardware, update the loops, write through
the delay line and the interlock) once a period, with no executor or DDS hop between the stages.

    rig [--record FILE.mcap] --ros-args --params-file ...

The four nodes (``plant``, ``reference``, ``position_loop``, ``force_loop``) are there with their
parameters, services and /diagnostics; parameter changes apply at the next cycle boundary. Each
sample goes as one row into a shared-memory ring that :mod:`.rig_io`, a second process, publishes
and records. ``plant.mode`` lockstep runs the cycles back to back in simulated time; realtime at
absolute deadlines on the monotonic clock, where a late answer gives way to the newest that came
(or the command carried on, eq H), and a tick whose answer could no longer come in time is skipped
(counted). The manual's real-time page (doc/realtime.md) has the reasons and the measurements.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import operator
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time

from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from ..core.cycle import Controllers
from ..core.hardware import HardwareError
from ..core.inputs import InputLimits, check_measurement
from ..core.spec import ParamError
from ..core.timebase import DurationHistogram, sample_stamp_ns
from ..realtime import grant_realtime
from .common import _SIGINT_COUNT, run_nodes, running
from .force_loop import ForceLoopNode
from .plant import PlantNode
from .position_loop import PositionLoopNode
from .reference import ReferenceNode
from .rig_io import (AT, FORCE_FIELDS, N_FIELDS, POSITION_FIELDS, REFERENCE_FIELDS,
                     SENSOR_FIELDS, VALVE_FIELD, Ring)

#: samples the publishing process may be behind before a real-time cycle stops handing over
#: (counted), or a lockstep cycle waits: 1 s at 2 kHz
RING_CAPACITY = 2000
SWITCH_INTERVAL = 2e-4     # s, Python's GIL switch interval in real time (see main)
#: [s] how far behind its tick a real-time cycle still computes it (its answer acts if it is in
#: time, else as the newest that came); further behind, ticks are read and skipped so that the
#: cycle catches up (at ~0.1 ms a cycle, 20 ms of backlog take ~5 ms to work off at 2 kHz)
CATCH_UP = 0.02


def build_nodes(record: bool = False):
    """The graph's control nodes composed for the cycle, plant last (the recorder is rig_io's:
    with ``record`` the plant takes sample 0 once it is active)."""
    nodes = [ReferenceNode(composed=True), PositionLoopNode(composed=True)]
    if nodes[-1].cascade:
        nodes.append(ForceLoopNode(composed=True))
    plant = PlantNode(parameter_overrides=[Parameter('wait_for_recorder', value=record)],
                      composed=True)
    nodes.append(plant)
    if not plant.lockstep and plant.delay == 0:
        raise ParamError(
            'plant.mode realtime with command_delay 0: a command cannot act at the instant its '
            'sample was taken (the cycle itself takes part of the period). Set command_delay: 1 '
            'under /** (every node; the rate-aware gains are designed for it), or run lockstep')
    return nodes


def _grant_realtime(log) -> str:
    """SCHED_FIFO and the last CPU for the calling thread, where the OS allows; says what it got."""
    text = 'control cycle thread: ' + grant_realtime(80, 'last')
    log.info(text)
    return text


class ControlCycle:
    """read, update, write for the composed nodes, at the plant's rate; see the module text."""

    def __init__(self, nodes, ring: Ring):
        self.nodes = nodes
        self.ring = ring
        self.plant = nodes[-1]
        self.ref_node = next(n for n in nodes if isinstance(n, ReferenceNode))
        self.pos_node = next(n for n in nodes if isinstance(n, PositionLoopNode))
        self.force_node = next((n for n in nodes if isinstance(n, ForceLoopNode)), None)
        pl = self.plant
        self.rate = pl.rate
        self.period = pl.period
        self.delay = pl.delay
        self.cascade = self.force_node is not None
        self.realtime = not pl.lockstep
        self.core = self.hardware = None        # (bind: once the plant is configured)
        self.paced = False
        # (the hold rate, eq H, only where a hold can happen: real time, with a ramp)
        self.with_hold_rate = self.realtime and pl.path.ramp_periods > 0
        self.holding = threading.Event()        # the cycle holds (the plant deactivated)
        self.running = False                    # sample 0 has been taken
        # counts (on the plant's /diagnostics, so in the recording too)
        self.cycles = 0
        self.overruns = 0              # cycles that finished after their deadline (next tick)
        self.skipped = 0               # real time: ticks whose answer could not come in time
        self.not_published = 0         # real time: samples the publisher was too far behind for
        self.max_lateness = 0.0        # [s] of a cycle's end after its deadline
        self.hardware_silences = 0     # paced hardware: reads that timed out
        self._silent_since = None      # [s, monotonic] the paced hardware fell silent
        self.grant = ''
        # real time, bounded whatever the run's length (10 µs bins up to 0.1 s, exact maximum)
        self.start_lateness = DurationHistogram()   # [s] each cycle began after its tick
        self.durations = DurationHistogram()        # [s] each cycle took (read to write)
        self.finished = threading.Event()
        self.error: BaseException | None = None

    def bind(self) -> None:
        """The core's cycle, whole: the configured plant node's hardware, delay line and
        interlock with the composed loops and reference."""
        pl = self.plant
        self.core = pl.cycle
        self.hardware = pl.hardware
        # the hardware's own clock paces the cycle (its read waits for its next sample)
        self.paced = bool(self.hardware.paced)
        self.core.controllers = Controllers(self.pos_node.core,
                                            self.force_node.core if self.cascade else None)
        self.core.reference = self.ref_node.core

    def pause(self) -> None:
        """The plant's deactivate (main thread): returns once the cycle holds between two
        ticks (1 s at most), so that its valve-to-null write is the last."""
        if self.running and not self.finished.is_set():
            self.holding.wait(1.0)

    def _hold(self) -> float:
        """The cycle thread, the plant inactive: wait until it is active again (or the run
        stops); returns how long it held [s]."""
        t, pl = time.monotonic(), self.plant
        self.holding.set()
        while not pl.active and not _SIGINT_COUNT[0] and not pl.completed and running():
            time.sleep(0.005)
        self.holding.clear()
        return time.monotonic() - t

    def counters(self) -> dict:
        """For the plant's /diagnostics (and so the recording): counts, and in real time the
        lateness of the cycles' starts after their ticks and their duration [ms]."""
        out = dict(cycles=self.cycles, cycle_overruns=self.overruns, cycles_skipped=self.skipped,
                   max_cycle_lateness_ms=round(self.max_lateness * 1e3, 3),
                   samples_not_published=self.not_published,
                   hardware_silences=self.hardware_silences)
        if self.realtime and self.finished.is_set():
            for name, values in (('cycle_start_lateness', self.start_lateness),
                                 ('cycle_time', self.durations)):
                for q, v in zip(('p50', 'p99', 'max'), _quantiles(values)):
                    out[f'{name}_{q}_ms'] = round(v * 1e3, 4)
        return out

    # --- one tick -------------------------------------------------------------------------------
    def _cycle(self, k: int, stamp: int, t0_ns: int, meas=None):
        """Sample k (``meas``: read already, paced hardware): read, update; returns the answer
        and the sample's row but for what the valve gets (the write's: :meth:`_hand_over`)."""
        pl = self.plant
        for n in self.nodes:
            n.refresh_params(stamp)
        # a simulation's piston at the readings (reports only; a rig has none)
        x_true, v_true = self._truth()
        s = self._read(k, stamp, t0_ns, meas)
        meas = s.meas
        reason = check_measurement(self.pos_node.groups[InputLimits], meas.position, meas.p_b_abs,
                                   meas.p_t_abs, meas.velocity)
        if reason:
            raise ValueError(f'refused sample {stamp} ns: {reason}')
        u = self.core.update(s, self.with_hold_rate)
        pos, force = u.position, u.force
        if pl.interlock.tripped:
            pl._answers_while_tripped += 1
        # the sample's row (rig_io.FIELDS but the valve's command, which the write gives)
        if force is None:
            forced = _NO_FORCE
        else:
            forced = _FORCE(force)
            forced = forced[:_FORCE_VELOCITY] + (pos.velocity,) + forced[_FORCE_VELOCITY:]
        row = _sensor_row(s, x_true, v_true) + _POSITION(pos) + forced
        self.pos_node.count_sample()
        if self.force_node is not None:
            self.force_node.count_sample()
        self.cycles += 1
        return u, row

    def _hand_over(self, stamp: int, k: int, row: tuple) -> None:
        """The sample's row (rig_io.FIELDS) with what the valve got over its period, to the
        publishing process: never waiting in real time (a sample it has no room for is counted),
        waiting for room in lockstep."""
        row = row[:_VALVE] + (self.core.valve_over(k),) + row[_VALVE:]
        if not self.ring.push(stamp, k, row):
            if self.realtime:
                self.not_published += 1
            else:                      # lockstep: wait for the publishing process
                while not self.ring.push(stamp, k, row) and running():
                    time.sleep(0.0005)

    def _truth(self) -> tuple[float, float]:
        truth = self.hardware.truth()
        return truth if truth is not None else (math.nan, math.nan)

    def _read(self, k: int, stamp: int, t0_ns: int, meas=None):
        """The cycle's read (the hardware's sensors, the reference), and what the plant node
        checks each sample (interlocks) set as the separate plant has it."""
        pl = self.plant
        s = self.core.read(k, stamp - t0_ns, meas)
        pl._stamp, pl._meas = stamp, s.meas
        pl._ref.clear()
        pl._ref[stamp] = s.ref
        return s

    def _skip(self, k: int, stamp: int, t0_ns: int) -> tuple:
        """Tick k without control (the cycle more than ``CATCH_UP`` behind): the hardware's
        sensors are read (the interlocks check them, and the sample is recorded with its
        reference, without controller topics); no answer goes into the delay line (a late
        command d ticks on), and the hardware moves on over the period."""
        x_true, v_true = self._truth()
        s = self._read(k, stamp, t0_ns)
        return _sensor_row(s, x_true, v_true) + _NOT_COMPUTED

    # --- the loop ---------------------------------------------------------------------------------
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


def _sensor_row(s, x_true: float, v_true: float) -> tuple:
    """A row's fields up to the controllers' (rig_io.FIELDS but the valve's command): the
    readings, the simulated truth at them, the reference."""
    return _SENSORS(s.meas) + (x_true, v_true) + _REFERENCE(s.ref)


# a row's parts taken from the cycle's objects, as rig_io's field list says (C-speed getters)
_SENSORS = operator.attrgetter(*(src for _, src in SENSOR_FIELDS))
_REFERENCE = operator.attrgetter(*(src for _, src in REFERENCE_FIELDS))
_POSITION = operator.attrgetter(*(src for _, src in POSITION_FIELDS))
_FORCE = operator.attrgetter(*(src for _, src in FORCE_FIELDS if src is not None))
_FORCE_VELOCITY = [src for _, src in FORCE_FIELDS].index(None)
#: the force loop's fields in the PIDF graph (no force loop)
_NO_FORCE = (math.nan,) * len(FORCE_FIELDS)
#: the controller fields of a skipped tick's row: not computed
_NOT_COMPUTED = (math.nan,) * (N_FIELDS - AT['F_pd'])
_VALVE = AT[VALVE_FIELD]      # (the write's, put in by _hand_over)


def main(args=None) -> int:
    argv = sys.argv if args is None else args
    ap = argparse.ArgumentParser(prog='rig', description=__doc__.splitlines()[0])
    ap.add_argument('--record', metavar='FILE.mcap', help='record the run to this MCAP file')
    opts = ap.parse_args(remove_ros_args(argv)[1:])
    ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    shm = '/dev/shm' if os.path.isdir('/dev/shm') else tempfile.gettempdir()
    ring_path = os.path.join(shm, f'ehcascade_rig_{os.getpid()}.ring')
    code = [0]

    def loop(nodes, executor):
        ring = Ring(ring_path, RING_CAPACITY)
        cycle = ControlCycle(nodes, ring)
        pl = cycle.plant
        cfg = dict(cascade=cycle.cascade, ideal_velocity=pl.sensor_params.ideal_velocity,
                   pressure_variance=pl.sensor_params.pressure_noise ** 2,
                   clock_every=pl.clock_decimation if pl.lockstep else 0,
                   record=os.path.abspath(opts.record) if opts.record else None)
        pl.cycle_pause = cycle.pause
        while running() and pl.hardware is None:
            # autostart false: the plant waits for its configure (ros2 lifecycle set /plant ...)
            executor.spin_once(timeout_sec=0.05)
        if not running():
            return
        cfg['supply_sensor'] = bool(pl.supply_sensor)
        env = dict(os.environ)
        child = subprocess.Popen([sys.executable, '-m', 'ehcascade_ros.nodes.rig_io', ring_path,
                                  json.dumps(cfg)] + ros_args, env=env)
        if cycle.realtime:
            # the cycle waits for the GIL at most this long when this thread holds it (default
            # 5 ms: a whole stall of the loop at 2 kHz)
            sys.setswitchinterval(SWITCH_INTERVAL)
        thread = threading.Thread(target=cycle.run, name='control_cycle', daemon=True)
        thread.start()
        watch = PeriodWatch(cycle)
        try:
            while running() and not cycle.finished.is_set():
                watch.check()
                # the executor does not give the GIL up while it waits for events (measured: the
                # cycle thread then started up to the wait's length late): poll it, and sleep
                executor.spin_once(timeout_sec=0.0)
                if pl.lockstep:
                    _set_clocks(nodes, sample_stamp_ns(pl.k, cycle.rate))
                _drain_outboxes(nodes)
                time.sleep(0.005)
                if child.poll() is not None:
                    if not pl.started:           # e.g. the recording refused: said on stderr
                        code[0] = child.returncode or 1
                        return
                    if opts.record and not pl.interlock.tripped:
                        pl._trip(f'the rig\'s publishing and recording process exited (code '
                                 f'{child.returncode})')
            if cycle.error is not None:
                raise cycle.error
            if pl.completed and pl.lifecycle_state == 'active':
                pl.trigger_deactivate()      # the run's end: the valve at null, holding
            if running():
                _report(cycle)
                _drain_outboxes(nodes)
                # the nodes' final /diagnostics and parameters go out while rig_io records them
                t_end = time.monotonic() + 3.0
                while running() and child.poll() is None and time.monotonic() < t_end:
                    ring.finish()
                    executor.spin_once(timeout_sec=0.01)
                    _drain_outboxes(nodes)
        finally:
            ring.finish()
            try:
                child.wait(timeout=15.0)
            except subprocess.TimeoutExpired:
                child.send_signal(signal.SIGINT)
                child.wait(timeout=5.0)
            if child.returncode and not code[0] and running():
                code[0] = child.returncode
            ring.close()
            os.unlink(ring_path)

    def build():
        nodes = build_nodes(bool(opts.record))
        _own_clocks(nodes, nodes[-1].lockstep)
        return nodes

    rc = run_nodes(build, argv, loop)
    return rc or code[0]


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


if __name__ == '__main__':
    raise SystemExit(main())
