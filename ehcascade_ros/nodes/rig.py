"""``rig``: the whole control loop in one process, as ros2_control's controller_manager runs it: one
control cycle per period, at an absolute deadline — read the sensors, position loop, force loop,
write the command — calling the core directly, with no executor or DDS hop between the stages.

    rig [--record FILE.mcap] --ros-args --params-file ...

The four nodes (``plant``, ``reference``, ``position_loop``, ``force_loop``) are there with their
parameters, services and /diagnostics, so ``ros2 param set /force_loop K ...`` applies at the next
cycle boundary and ``ros2 service call /plant/reset_interlock ...`` works as with the separate
nodes. Only the per-sample data path differs: the cycle hands each sample as one row of floats to a
ring in shared memory and moves on (the realtime_tools RealtimePublisher pattern), and a second
process, :mod:`.rig_io`, started by the rig, publishes the per-sample topics (node
``/rig_publisher``, the same topics and types as the separate graph; /reference in blocks) and
records them (``--record``; its recorder node is ``/recorder``). In real time the hand-over never
waits: a sample the ring has no room for is counted (``samples_not_published``); in lockstep the
cycle waits for room instead, so the recording holds every sample.

Time: ``plant.mode`` lockstep runs the cycles back to back in simulated time; realtime runs cycle k
at t0 + k·T on the monotonic clock, samples stamped t0_wall + k·T (their nominal instants). The
simulated rig is the hardware: at each tick it moves on one period with the command the delay line
puts out, the answer to sample k - command_delay. A cycle that ends after its deadline (the next
tick) is an overrun, counted with its lateness; its answer still acts if it came before the period
it acts in was simulated (within command_delay periods of its deadline), else a late command is
counted and the newest earlier answer that had come by then acts (else the one acting before,
carried on along the rate its force loop gave with it for up to ``command_ramp_time``: eq (H) in
:func:`..core.force_loop.hold_rate`, the rate that keeps the pressure force's rate while the
actuator follows the reference's acceleration; a zero-order hold lets the velocity stay while the
reference accelerates), as the separate plant does (which holds). A cycle that wakes so late that
its answer could not come in time any more (after a stall of the machine) is not computed: that tick is **skipped** (counted,
``cycles_skipped``), the hardware moves on over its period with the command it has (its sensors
read, its interlocks checked, the sample recorded without controller topics), and the controllers
take up the newest sample, as ros2_control's controller_manager reads the hardware's present state
after a late wake-up instead of working through the ones it missed, and as the separate loops skip
stale samples. Replaying the missed cycles instead held the valve command about 1.5 times as long
as the stall (each cycle ~0.2 ms of the 0.5 ms period) and made the following error grow with the
square of it. So a real-time run without overruns beyond the delay equals its lockstep twin (and
the in-process runner) bit for bit, and differs from it only where commands came late.

Where the OS grants it, the cycle thread runs SCHED_FIFO (priority 80) on the last CPU; the log
says what was granted, and without it the rig runs all the same. The garbage collector is frozen
after start-up (gc.freeze), so its passes do not walk the start-up objects inside a cycle.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque

from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from ..core.config import PlantRunParams
from ..core.force_loop import hold_rate
from ..core.inputs import InputLimits, check_measurement
from ..core.timebase import DurationHistogram, sample_stamp_ns, stamp_seconds
from .common import _SIGINT_COUNT, run_nodes, running
from .force_loop import ForceLoopNode
from .plant import PlantNode
from .position_loop import PositionLoopNode
from .reference import ReferenceNode
from .rig_io import N_FIELDS, Ring

#: samples the publishing process may be behind before a real-time cycle stops handing over
#: (counted), or a lockstep cycle waits: 1 s at 2 kHz
RING_CAPACITY = 2000
SWITCH_INTERVAL = 2e-4     # s, Python's GIL switch interval in real time (see main)


def build_nodes(record: bool = False):
    """The graph's control nodes composed for the cycle, plant last (the recorder is rig_io's:
    with ``record`` the plant starts once it says /recorder/ready)."""
    nodes = [ReferenceNode(composed=True), PositionLoopNode(composed=True)]
    if nodes[-1].cascade:
        nodes.append(ForceLoopNode(composed=True))
    nodes.append(PlantNode(parameter_overrides=[Parameter('wait_for_recorder', value=record)],
                           composed=True))
    return nodes


def _grant_realtime(log) -> str:
    """SCHED_FIFO and the last CPU for the calling thread, where the OS allows; says what it got."""
    got = []
    tid = threading.get_native_id()

    try:
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(80))
        got.append('SCHED_FIFO priority 80')
    except (OSError, AttributeError) as exc:
        got.append(f'no SCHED_FIFO ({exc.__class__.__name__}: {exc}); normal scheduling')
    try:
        cpus = sorted(os.sched_getaffinity(0))
        if len(cpus) > 1:
            os.sched_setaffinity(tid, {cpus[-1]})
            got.append(f'CPU {cpus[-1]} of {len(cpus)}')
    except (OSError, AttributeError) as exc:
        got.append(f'no CPU affinity ({exc})')
    text = 'control cycle thread: ' + ', '.join(got)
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
        self.horizon_ns = sample_stamp_ns(self.delay, self.rate)
        self.cascade = self.force_node is not None
        self.realtime = not pl.lockstep
        # the delay line for the next d ticks, oldest first: (command that acts [A], came in
        # time, its rate [A/s] (eq H), periods it may still be carried on along that rate)
        self.in_flight: deque = deque()
        self.held = (0.0, True, 0.0, 0)
        self.ramp_periods = int(round(pl.groups[PlantRunParams].command_ramp_time * self.rate))
        # real time: answers that came after the tick they were for, newer than the command in
        # the delay line, oldest first ((answer, time it was there [s], its rate)): the valve
        # gets the newest that has come by its tick, as the separate plant does
        self._late_answers: deque = deque()
        # counts (on the plant's /diagnostics, so in the recording too)
        self.cycles = 0
        self.overruns = 0              # cycles that finished after their deadline (next tick)
        self.skipped = 0               # real time: ticks whose answer could not come in time
        self._cost = 0.0               # [s] a cycle's duration, running mean (skip decision)
        self.not_published = 0         # real time: samples the publisher was too far behind for
        self.max_lateness = 0.0        # [s] of a cycle's end after its deadline
        self.grant = ''
        # real time, bounded whatever the run's length (10 µs bins up to 0.1 s, exact maximum)
        self.start_lateness = DurationHistogram()   # [s] each cycle began after its tick
        self.durations = DurationHistogram()        # [s] each cycle took (read to write)
        self.finished = threading.Event()
        self.error: BaseException | None = None

    def counters(self) -> dict:
        """For the plant's /diagnostics (and so the recording): counts, and in real time the
        lateness of the cycles' starts after their ticks and their duration [ms]."""
        out = dict(cycles=self.cycles, cycle_overruns=self.overruns, cycles_skipped=self.skipped,
                   max_cycle_lateness_ms=round(self.max_lateness * 1e3, 3),
                   samples_not_published=self.not_published)
        if self.realtime and self.finished.is_set():
            for name, values in (('cycle_start_lateness', self.start_lateness),
                                 ('cycle_time', self.durations)):
                for q, v in zip(('p50', 'p99', 'max'), _quantiles(values)):
                    out[f'{name}_{q}_ms'] = round(v * 1e3, 4)
        return out

    # --- one tick -------------------------------------------------------------------------------
    def _cycle(self, k: int, stamp: int, t0_ns: int) -> tuple[float, float]:
        """Sample k: read, update; returns the answer and its hold rate (eq H) [A/s] (the write
        is the delay line's)."""
        pl = self.plant
        for n in self.nodes:
            n.refresh_params(stamp)
        meas, ref = self._read(stamp, t0_ns)
        # the simulated piston at the readings (a rig has none; the state is updated in place)
        x_true, v_true = pl.plant.state.x, pl.plant.state.v
        ahead = self.ref_node.core(stamp_seconds(stamp - t0_ns + self.horizon_ns)) \
            if self.delay else None
        reason = check_measurement(self.pos_node.groups[InputLimits], meas.position, meas.p_b_abs,
                                   meas.p_t_abs, meas.velocity)
        if reason:
            raise ValueError(f'refused sample {stamp} ns: {reason}')
        pos = self.pos_node.core.update(ref, meas.position, meas.p_b_abs, meas.p_t_abs,
                                        meas.velocity, ahead)
        force = None
        if self.cascade:
            force = self.force_node.core.step(pos.position, pos.velocity, pos.accel,
                                              pos.accel_ahead, meas.p_b_abs, meas.p_t_abs,
                                              pos.F_pd, pos.dF_pd, meas.p_s_abs,
                                              pos.force_loop_accel)
            answer = force.current
            # (only where a hold can happen: real time, with a ramp)
            rate = hold_rate(self.force_node.core.params, meas.position,
                             (ahead if ahead is not None else ref).a, force.g_F) \
                if self.realtime and self.ramp_periods else 0.0
        else:
            answer, rate = pos.current, 0.0
        if pl.interlock.tripped:
            pl._answers_while_tripped += 1
        # hand the sample over (rig_io.FIELDS); never wait in real time
        f = force if force is not None else _NO_FORCE
        row = (meas.position, meas.velocity, meas.p_b_abs, meas.p_t_abs, meas.p_s_abs,
               x_true, v_true, ref.x, ref.v, ref.a, ref.j,
               pos.F_pd, pos.dF_pd, pos.accel, pos.error, pos.velocity, pos.F_f, pos.pidf_integral,
               pos.pidf_dp_term, pos.x_pred, pos.v_pred, pos.current, pos.friction_scale,
               pos.force_loop_accel, pos.position, pos.accel_ahead,
               f.current, f.S, f.e_F, f.F_p_measured, f.i_eq, f.i_sw, f.f_F, f.g_F,
               math.nan if force is None else pos.velocity, f.F_p, f.i_valve,
               f.valve_gain_scale)
        if not self.ring.push(stamp, k, row):
            if self.realtime:
                self.not_published += 1
            else:                      # lockstep: wait for the publishing process
                while not self.ring.push(stamp, k, row) and running():
                    time.sleep(0.0005)
        self.pos_node.count_sample()
        if self.force_node is not None:
            self.force_node.count_sample()
        self.cycles += 1
        return answer, rate

    def _read(self, stamp: int, t0_ns: int):
        """The hardware's sensors and the reference at the sample, and what the plant node
        checks each sample (interlocks) set as the separate plant has it."""
        pl = self.plant
        meas = pl.sensors.read(pl.plant.state, pl.plant.supply_port_pressure()
                               if pl.supply_sensor else None)
        ref = self.ref_node.core(stamp_seconds(stamp - t0_ns))
        pl._stamp, pl._meas = stamp, meas
        pl._ref.clear()
        pl._ref[stamp] = ref
        return meas, ref

    def _skip(self, k: int, stamp: int, t0_ns: int, deadline: float) -> None:
        """Tick k without control (its answer could not come by ``deadline`` any more): the
        hardware's sensors are read (the interlocks check them, and the sample is recorded with
        its reference, without controller topics), the delay line gets the command acting now
        (a late command), and the hardware moves on over the period."""
        meas, ref = self._read(stamp, t0_ns)
        truth = self.plant.plant.state
        row = (meas.position, meas.velocity, meas.p_b_abs, meas.p_t_abs, meas.p_s_abs,
               truth.x, truth.v, ref.x, ref.v, ref.a, ref.j) + _NOT_COMPUTED
        if not self.ring.push(stamp, k, row):
            self.not_published += 1
        self.skipped += 1
        self._write(None, math.inf, deadline)

    def _write(self, answer: float | None, ended: float, deadline: float,
               rate: float = 0.0) -> None:
        """Into the delay line, for the tick ``d`` periods on: the answer if it was there by
        ``deadline`` [s, monotonic], else (a late command) the newest earlier answer that was,
        else the command acting the tick before, carried on one period along its rate (eq H) for
        at most ``command_ramp_time``, then held. (The force loop's commands in flight stay its
        answers, as in the separate graph, whose force loop cannot know: the recording then
        replays exactly, ``regress``.)"""
        if ended <= deadline:
            self._late_answers.clear()           # older than this one: superseded
            self.in_flight.append((answer, True, rate, self.ramp_periods))
            return
        if answer is not None:               # None: a skipped tick, no answer will come
            self._late_answers.append((answer, ended, rate))
        command, _, r, left = self.in_flight[-1] if self.in_flight else self.held
        if left > 0:
            command, left = command + r * self.period, left - 1                    # (H)
        while self._late_answers and self._late_answers[0][1] <= deadline:
            command, _, r = self._late_answers.popleft()
            left = self.ramp_periods
        self.in_flight.append((command, False, r, left))

    def _hardware(self) -> None:
        """The simulated rig over period k with the delay line's command (the answer to sample
        k - d if it came in time; a late one counted); the plant node's checks (0 A once
        tripped), completion and diagnostics (through its outbox)."""
        self.held = entry = self.in_flight.popleft()
        if not entry[1]:
            self.plant.late_commands += 1
        self.plant._step(entry[0])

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
        while running() and not (pl.start_requested and pl.recorder_ready
                                 and self.ring.reader_ready):
            time.sleep(0.01)
        if not running():
            return
        gc.collect()
        gc.freeze()        # start-up objects out of the collector's way: no long pass in a cycle
        T, d = self.period, self.delay
        self.in_flight = deque([(0.0, True, 0.0, 0)] * d)     # 0 A until the first answer acts
        t0_mono = time.monotonic()
        t0_ns = pl.get_clock().now().nanoseconds if self.realtime else 0
        pl.started = True
        pl._wall0 = t0_mono
        pl.publish(pl.pub_start, Header(stamp=to_time(t0_ns), frame_id='sample 0'))
        pl.cycle_counters = self.counters
        origin = (t0_mono, 0)        # the pacing: tick k is due at origin[0] + (k - origin[1])·T
        # SIGINT is a counter read every tick; the context's state (rclpy.ok(), a lock and a call
        # into rcl: 6 % of a lockstep cycle, profiled) every 100 ticks
        sigint, until_check = _SIGINT_COUNT, 0
        while not sigint[0] and not pl.completed:
            until_check -= 1
            if until_check < 0:
                until_check = 100
                if not running():
                    break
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
            # simulates at tick k + d + 1: it is in time if it is there by then
            deadline = t0_mono + (k + 1 + d) * T
            if self.realtime and began + self._cost > deadline:
                self._skip(k, t0_ns + sample_stamp_ns(k, self.rate), t0_ns, deadline)
                self._hardware()
                continue
            answer, rate = self._cycle(k, t0_ns + sample_stamp_ns(k, self.rate), t0_ns)
            if self.realtime:
                ended = time.monotonic()
                self.start_lateness.add(began - (t0_mono + k * T))
                self.durations.add(ended - began)
                self._cost += 0.01 * (ended - began - self._cost)
                late = ended - (t0_mono + (k + 1) * T)    # after its deadline
                if late > 0.0:
                    self.overruns += 1
                    if late > self.max_lateness:
                        self.max_lateness = late
                self._write(answer, ended, deadline, rate)
            else:
                self.in_flight.append((answer, True, rate, self.ramp_periods))
            self._hardware()


#: the controller fields of a skipped tick's row (rig_io.FIELDS after the reference): not computed
_NOT_COMPUTED = (math.nan,) * (N_FIELDS - 11)

_NO_FORCE = type('NoForce', (), {k: math.nan for k in (
    'current', 'S', 'e_F', 'F_p_measured', 'i_eq', 'i_sw', 'f_F', 'g_F', 'F_p', 'i_valve',
    'valve_gain_scale')})()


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
        cfg = dict(cascade=cycle.cascade, ideal_velocity=pl.sensors.params.ideal_velocity,
                   pressure_variance=pl.sensors.params.pressure_noise ** 2,
                   supply_sensor=bool(pl.supply_sensor),
                   clock_every=pl.clock_decimation if pl.lockstep else 0,
                   record=os.path.abspath(opts.record) if opts.record else None)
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

    rc = run_nodes(lambda: build_nodes(bool(opts.record)), argv, loop)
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

    if cycle.realtime:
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
