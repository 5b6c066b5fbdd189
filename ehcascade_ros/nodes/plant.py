"""``plant``: the rig, through its hardware component (``hardware``: the simulated rig ``sim`` by
default, :mod:`..core.hardware`). Publishes the LVDT and both chamber transducers each sample (and
``/clock`` in lockstep), takes the servovalve current, writes it to the hardware through the
command path (:class:`..core.cycle.CommandPath`: the answer to sample k acts from tick k +
``command_delay``) and runs the rig's interlocks (:mod:`..core.interlock`). A managed node.

Lockstep (default) advances when the graph has answered; real time on a wall-clock timer, holding
the command and counting a late one when an answer has not come. A trip puts the valve at null and
runs on at the control rate until ``trip_end_after``. The manual: doc/nodes.md (time modes,
command delay, lifecycle) and doc/safety.md (interlocks).
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict, deque

from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Header
from std_srvs.srv import Trigger

from ..core import topics
from ..core.config import CommonParams, PlantRunParams
from ..core.interlock import Interlock, InterlockParams, following_reference
from ..core.lines import LineParams
from ..core.cycle import CommandPath, ControlCycle
from ..core.hardware import HardwareInfo, make_hardware, parse_hardware_parameters
from ..core.rig import PlantParams, SensorParams
from ..core.spec import ParamError
from ..core.timebase import sample_stamp_ns, stamp_seconds
from .common import CURRENT, REFERENCE, ManagedNode, Refused, publisher, run_node, to_time
from .plant_interlock import PlantInterlock
from .plant_io import PlantIO
from .plant_watch import PlantWatch, RecorderWatch


class PlantNode(PlantIO, PlantInterlock, PlantWatch, ManagedNode):
    """A managed node: configure opens the hardware, activate runs the cycle (sample 0 once the
    peers are there), deactivate puts the valve to null and holds, cleanup releases the hardware
    (the manual: doc/nodes.md, Lifecycle)."""

    def __init__(self, **kwargs):
        super().__init__('plant', **kwargs)
        g = self.groups
        run = g[PlantRunParams]
        self.rate = g[CommonParams].control_rate
        self.period = 1.0 / self.rate
        self.lockstep = run.mode == 'lockstep'
        self.clock_decimation = run.clock_decimation
        self.total = int(round(run.duration * self.rate))       # 0: until stopped
        # the hardware component, by name (ros2_control's hardware interface): made and
        # configured by configure, activated at sample 0 (and on each later activate), its valve
        # to null on deactivate, released by cleanup
        self.hardware = None
        self.hardware_active = False
        self.supply_sensor = False
        self.sensor_params = g[SensorParams]
        self.lead = 0
        self.interlock = Interlock(g[InterlockParams])
        self.delay = g[CommonParams].command_delay
        # the write half of the control cycle: the delay line and the interlock to the valve (the
        # composed rig adds the controllers and the reference: its whole cycle)
        self.path = CommandPath(self.delay, self.period,
                                int(round(run.command_ramp_time * self.rate)))
        self.cycle = None
        self.active = False           # the lifecycle state is active
        self.cycle_pause = None       # composed: waits until the rig's cycle holds (deactivate)
        self.k = 0
        self.completed = False
        self.started = False
        self.stale_commands = 0       # commands for another sample than the current one
        self.refused_commands = 0     # non-finite or malformed commands
        self.resends = 0
        self.hardware_ticks_missed = 0   # hardware samples never taken (paced hardware ahead)
        self._stamp = 0               # stamp [ns] of the current sample
        self._meas = None             # its measurement (read once: noise is drawn once a sample)
        self._sent_meas = OrderedDict()   # stamp -> measurement of the last d + 2 samples (re-sends)
        self._sample_of: OrderedDict = OrderedDict()   # stamp -> k of the last 1000 samples
        self._unanswered_run = 0      # real time: consecutive periods without a fresh command
        self._fresh_since_tick = False
        self._last_command_stamp = -1   # newest answer received
        self._answers_while_tripped = 0
        self._ref = OrderedDict()     # stamp -> RefSample, the last 1000 samples
        self.late_references = 0      # samples checked against a reference carried forward
        self.following_checks_skipped = 0   # ... or not checked: the newest reference too old
        self._recent = deque(maxlen=1000)   # stamps of the last samples published
        self._last_seen = {REFERENCE: -1, CURRENT: -1}
        self.pub_clock = self.sample_publisher(topics.CLOCK) if self.lockstep else None
        self.pub_lvdt = self.sample_publisher(topics.LVDT)
        self.pub_pb = self.sample_publisher(topics.PRESSURE_B)
        self.pub_pt = self.sample_publisher(topics.PRESSURE_T)
        self.pub_ps = None            # (configure: if the hardware has a supply transducer)
        self.pub_truth = self.sample_publisher(topics.TRUTH)
        self.pub_valve = self.sample_publisher(topics.VALVE_COMMAND)
        self.pub_done = publisher(self, topics.COMPLETE)
        self.pub_start = publisher(self, topics.START)
        self.pub_diag = publisher(self, topics.DIAGNOSTICS)
        self.pub_interlock = publisher(self, topics.INTERLOCK)
        self.sub_cmd = self.subscribe_samples(topics.CURRENT, self._on_command)
        self.subscribe_samples(topics.REFERENCE, self._on_reference)
        self.publish(self.pub_done, Bool(data=False))
        self._publish_interlock()
        # wait_for_recorder: sample 0 once the recorder is active (recording), and a trip if it
        # leaves that state or the graph while the run goes on
        self.recorder = RecorderWatch(self) if run.wait_for_recorder else None
        self.create_service(Trigger, '~/reset_interlock', self._on_reset)
        self.create_service(Trigger, '~/emergency_stop', self._on_estop)
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._wall0 = time.monotonic()
        self._sent_at = self._sample_sent_at = 0.0
        self._last_warn = time.monotonic()
        self.tripped_ticker = None
        self._final_message = ''
        self.diagnostics_heartbeat(self._heartbeat)
        self.cycle_counters = None    # composed: the rig's cycle counts (overruns, ...)
        if self.composed:
            pass                  # the rig's control cycle drives the plant
        elif self.lockstep:
            self.watchdog = self.create_timer(0.02, self._lockstep_watchdog, clock=self._wall)
        else:
            self.ticker = self.create_timer(self.period, self._realtime_tick, clock=self._wall)
        self.get_logger().info(
            f'{run.mode} at {self.rate:g} Hz, '
            + (f'{run.duration:g} s ({self.total} samples)' if self.total else 'until stopped'))
        if run.autostart:
            self.autostart()

    @property
    def recorder_ready(self) -> bool:
        return self.recorder is None or self.recorder.active

    # --- lifecycle -------------------------------------------------------------------------------
    def configure(self) -> None:
        if self.started:
            raise Refused(f'the run has started (sample {self.k}): its samples count from '
                          f'sample 0 once per process; start the plant again for a new run')
        run = self.groups[PlantRunParams]
        try:
            hardware = make_hardware(self._hardware_info())
        except ParamError as exc:
            raise Refused(str(exc)) from None
        if self.delay < hardware.lead:
            hardware.cleanup()
            raise Refused(f'hardware {run.hardware!r} acts on a command from the tick after its '
                          f'write: command_delay must be >= {hardware.lead} (set it under /**)')
        self.hardware = hardware
        self.supply_sensor = hardware.supply_sensor
        # ticks from a write to the period it acts over (0: the simulation; 1: a rig's output)
        self.lead = hardware.lead
        self.cycle = ControlCycle(hardware, None, None, self.path, self.interlock, self.rate,
                                  self.groups[SensorParams].measurement_delay,
                                  self.groups[PlantParams].p_atm,
                                  on_trip=lambda reason, t: self._trip(reason))
        if self.supply_sensor and self.pub_ps is None:
            self.pub_ps = self.sample_publisher(topics.PRESSURE_S)

    def activate(self) -> None:
        if self.completed:
            raise Refused(f'the run has ended ({self._final_message}, {self.k} samples); start '
                          f'the plant again for a new run')
        self.active = True
        self._last_warn = time.monotonic()     # (the startup warnings count from here)
        if self.started:              # a resume: the hardware again, then the cycle goes on
            self.activate_hardware()
            self._unanswered_run = 0
            self._sample_sent_at = self._sent_at = time.monotonic()   # (the hold is no silence)
            if self.lockstep and not self.composed:
                self.path.stop_holding()
                if self._answered():
                    self._advance_lockstep()
                else:
                    self._publish_sample(resend=True)

    def deactivate(self) -> None:
        """The valve to null (through the hardware), and the cycle holds where it is."""
        self.active = False
        if self.cycle_pause is not None:
            self.cycle_pause()
        self.deactivate_hardware()
        # (no wait for acknowledgements here: the publishers stay, and what is in flight
        # arrives; a wait blocked this node's services, and the recorder's request for the final
        # parameters at the run's end went unanswered past the graph's stop. The wait is at the
        # node's stop: run_nodes)

    def cleanup(self) -> None:
        self._release_hardware()
        self.hardware = self.cycle = None

    def shutdown(self) -> None:
        self.deactivate()             # (from any state: a no-op where nothing is active)
        self._release_hardware()

    def _release_hardware(self) -> None:
        self.deactivate_hardware()
        if self.hardware is not None:
            try:
                self.hardware.cleanup()
            except Exception as exc:     # noqa: BLE001 - reported, the release goes on
                self.get_logger().error(f'hardware cleanup failed: {exc}')

    def _hardware_info(self) -> HardwareInfo:
        g = self.groups
        run = g[PlantRunParams]
        return HardwareInfo(run.hardware, self.rate, run.mode == 'lockstep',
                            parse_hardware_parameters(run.hardware_parameters), g[PlantParams],
                            g[SensorParams], g[LineParams])

    def on_params_changed(self) -> None:
        if self.hardware is not None:
            self.hardware.reconfigure(self._hardware_info())
        self.interlock.params = self.groups[InterlockParams]

    def activate_hardware(self) -> None:
        if not self.hardware_active:
            self.hardware.activate()
            self.hardware_active = True

    def deactivate_hardware(self) -> None:
        """Valve to null and the component's link closed (once; at completion and shutdown)."""
        if self.hardware_active:
            self.hardware_active = False
            try:
                self.hardware.deactivate()
            except Exception as exc:     # noqa: BLE001 - reported, the shutdown goes on
                self.get_logger().error(f'hardware deactivate failed: {exc}')

    def hardware_failed(self, exc: BaseException) -> None:
        """A component's error: the valve to null through it, and the interlock tripped."""
        reason = f'hardware {self.groups[PlantRunParams].hardware!r}: {exc}'
        self.hardware.error = str(exc)
        self.hardware.on_error(reason)
        self._trip(reason)

    def finish(self) -> None:
        """The process's end, before rclpy's teardown: the valve at null (SIGINT in any state)."""
        self.active = False
        self._release_hardware()

    def destroy_node(self):
        self.finish()
        return super().destroy_node()

    # --- the command delay ---------------------------------------------------------------------
    @property
    def late_commands(self) -> int:
        """Real time: samples whose answer had not come by the tick it acts from."""
        return self.path.late_commands

    def _needed(self) -> int | None:
        """Lockstep: the sample whose answer to wait for before advancing (the one acting from
        this tick; at sample 0 sample 0's, so a start-up loss is caught before samples are
        pipelined)."""
        want = self.path.awaited(self.k + self.lead)
        return 0 if want is None and self.k == 0 and self._recent else want

    def _answered(self) -> bool:
        need = self._needed()
        return need is None or self.path.has(need)

    def _advance_lockstep(self) -> None:
        """Advance as long as the answers each next period needs are in (d > 0: pipelined)."""
        while self.started and self.active and not self.completed and \
                not self.interlock.tripped and self._answered():
            self._step(count_late=False)

    def _start(self) -> None:
        self.activate_hardware()
        self.started = True
        self._wall0 = time.monotonic()      # the wall time reported at completion counts from here
        t0 = sample_stamp_ns(0, self.rate) if self.lockstep else self.get_clock().now().nanoseconds
        self.publish(self.pub_start, Header(stamp=to_time(t0), frame_id='sample 0'))
        self._publish_sample()
        if self.lockstep:
            self._advance_lockstep()

    def _sample_check(self) -> str | None:
        """The interlock check of the current sample's measurement and the reference of the
        instant it measured (``measurement_delay`` periods before the sample)."""
        m, p_atm = self._meas, self.groups[PlantParams].p_atm
        x_d, ref, s_ref = None, self._ref.get(self._stamp), self._stamp
        if ref is None and self._ref:
            s_ref, ref = next(reversed(self._ref.items()))   # the newest reference seen
            self.late_references += 1
        if ref is not None:
            max_age = self.interlock.params.stale_command_periods * self.period
            age = self.groups[SensorParams].measurement_delay * self.period
            x_d = following_reference(stamp_seconds(self._stamp), stamp_seconds(s_ref), ref,
                                      max_age, age)
            if x_d is None:
                self.following_checks_skipped += 1
        return self.interlock.check_sample(m.position, m.p_b_abs - p_atm, m.p_t_abs - p_atm,
                                           p_atm, x_d)

    def _step(self, count_late: bool = True, now: float = math.inf) -> None:
        """The write half of the cycle at tick k: the delay line's command (the answer to sample
        k - d, if it has come by ``now``), the interlock's checks (0 A once tripped), the hardware
        over one control period; then completion and the diagnostics."""
        self.refresh_params(self._stamp)
        # (the command for the period from tick k + lead: the hardware's output acts from then)
        self.cycle.write(self.k + self.lead, self._sample_check,
                         stamp_seconds(sample_stamp_ns(self.k, self.rate)), now, count_late)
        if not self.composed:        # (composed, the rig's row carries it)
            msg = JointState(name=['servovalve'], effort=[self.cycle.valve_over(self.k)])
            msg.header.stamp = to_time(self._stamp)
            msg.header.frame_id = 'servovalve'
            self.publish(self.pub_valve, msg)
        self.k += 1
        if self.k % int(round(self.rate)) == 0:
            self._publish_diagnostics(self._status())
        t = stamp_seconds(sample_stamp_ns(self.k, self.rate))
        ip = self.interlock.params
        if self.interlock.tripped and ip.trip_end_after > 0 and \
                t - self.interlock.tripped_at >= ip.trip_end_after:
            self._complete(f'ended by the interlock: {self.interlock.reason}')
        elif self.total and self.k >= self.total:
            self._complete('scenario complete')
        elif not self.composed:        # composed, the rig's cycle reads the next sample
            self._publish_sample()

    def _complete(self, message: str) -> None:
        self.completed = True
        self.deactivate_hardware()
        self._final_message = message
        for timer in (self.tripped_ticker, getattr(self, 'ticker', None)):
            if timer is not None:
                timer.cancel()
        self.publish(self.pub_done, Bool(data=True))
        self._publish_diagnostics(message)
        self.get_logger().info(f'{message}: {self.k} samples, '
                               f'{stamp_seconds(sample_stamp_ns(self.k, self.rate)):.4f} s simulated '
                               f'in {time.monotonic() - self._wall0:.2f} s wall from sample 0')
        if not self.composed and self.lifecycle_state == 'active':
            self.trigger_deactivate()   # (composed: the rig's main thread, once its cycle ends)


def main(args=None):
    return run_node(PlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
