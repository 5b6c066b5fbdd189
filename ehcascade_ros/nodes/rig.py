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
from ..core.inputs import InputLimits, check_measurement
from ..core.spec import ParamError
from ..core.timebase import DurationHistogram, sample_stamp_ns
from .common import _SIGINT_COUNT, run_nodes, running
from .force_loop import ForceLoopNode
from .plant import PlantNode
from .position_loop import PositionLoopNode
from .reference import ReferenceNode
from .rig_loops import CycleLoops
from .rig_process import (PeriodWatch, _drain_outboxes, _own_clocks, _quantiles, _report,
                          _set_clocks)
from .rig_io import (AT, FORCE_FIELDS, N_FIELDS, POSITION_FIELDS, REFERENCE_FIELDS,
                     SENSOR_FIELDS, VALVE_FIELD, Ring)

#: samples the publishing process may be behind before a real-time cycle stops handing over
#: (counted), or a lockstep cycle waits: 1 s at 2 kHz
RING_CAPACITY = 2000
SWITCH_INTERVAL = 2e-4     # s, Python's GIL switch interval in real time (see main)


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


class ControlCycle(CycleLoops):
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


def ring_path_of(pid: int) -> str:
    """The shared-memory ring of the rig process ``pid`` (the cycle's rows for rig_io)."""
    shm = '/dev/shm' if os.path.isdir('/dev/shm') else tempfile.gettempdir()
    return os.path.join(shm, f'ehcascade_rig_{pid}.ring')


def main(args=None) -> int:
    argv = sys.argv if args is None else args
    ap = argparse.ArgumentParser(prog='rig', description=__doc__.splitlines()[0])
    ap.add_argument('--record', metavar='FILE.mcap', help='record the run to this MCAP file')
    opts = ap.parse_args(remove_ros_args(argv)[1:])
    ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    ring_path = ring_path_of(os.getpid())
    code = [0]

    def loop(nodes, executor):
        ring = Ring(ring_path, RING_CAPACITY)
        try:
            run(nodes, executor, ring)
        finally:
            ring.close()         # (in every state: SIGINT before configure too)
            os.unlink(ring_path)

    def run(nodes, executor, ring):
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

    def build():
        nodes = build_nodes(bool(opts.record))
        _own_clocks(nodes, nodes[-1].lockstep)
        return nodes

    rc = run_nodes(build, argv, loop, status=lambda: code[0])
    return rc or code[0]


if __name__ == '__main__':
    raise SystemExit(main())
