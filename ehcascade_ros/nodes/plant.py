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

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Bool, Header
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ..core import topics
from ..core.config import CommonParams, PlantRunParams
from ..core.interlock import Interlock, InterlockParams, following_reference
from ..core.lines import LineParams
from ..core.cycle import CommandPath, ControlCycle
from ..core.hardware import (HardwareError, HardwareInfo, make_hardware,
                             parse_hardware_parameters)
from ..core.reference import RefSample
from ..core.rig import PlantParams, SensorParams
from ..core.spec import ParamError
from ..core.timebase import sample_stamp_ns, stamp_seconds
from .common import (CURRENT, REFERENCE, ManagedNode, Refused, publisher, run_node, stamp_ns,
                     subscription, to_time, worth_logging)

ERROR = DiagnosticStatus.ERROR[0]
WARN = DiagnosticStatus.WARN[0]
OK = DiagnosticStatus.OK[0]


class PlantNode(ManagedNode):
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

    def destroy_node(self):
        self.active = False
        self._release_hardware()      # (SIGINT in any state: the valve at null)
        return super().destroy_node()

    # --- samples ----------------------------------------------------------------------------
    def _publish_sample(self, resend: bool = False) -> None:
        """Publish the new sample k, or (``resend``) again the sample whose answer is needed."""
        if not resend:
            try:
                meas = self.hardware.read()        # the cycle's read (its write: _step)
            except HardwareError as exc:
                self.hardware_failed(exc)          # (no sample: the valve is at null)
                return
            if meas.tick is not None and meas.tick > self.k:
                # the hardware's clock is ahead (its samples came faster than this node took
                # them): the sample is its tick's
                self.hardware_ticks_missed += meas.tick - self.k
                self.k = meas.tick
            self._meas = meas
            if self.lockstep:
                self._stamp = sample_stamp_ns(self.k, self.rate)
            else:
                self._stamp = self.get_clock().now().nanoseconds
            truth = self.hardware.truth()
            if truth is not None:                  # (a simulation's: a rig has none)
                msg = JointState(name=['piston'], position=[truth[0]], velocity=[truth[1]])
                msg.header.stamp = to_time(self._stamp)
                msg.header.frame_id = 'piston'
                self.publish(self.pub_truth, msg)
            self._recent.append(self._stamp)
            self._sample_of[self._stamp] = self.k
            if len(self._sample_of) > 1000:
                self._sample_of.popitem(last=False)
            self._sent_meas[self._stamp] = self._meas
            if len(self._sent_meas) > self.delay + 2:
                self._sent_meas.popitem(last=False)
            ns = self._stamp
        else:
            need = self._needed()
            ns = self._recent[need - self.k - 1] if need is not None and \
                self.k - need < len(self._recent) else self._stamp
            ns = ns if ns in self._sent_meas else self._stamp
        m, stamp = self._sent_meas[ns], to_time(ns)
        js = JointState()
        js.header.stamp = stamp
        js.header.frame_id = 'piston'
        js.name = ['piston']
        js.position = [m.position]
        if self.sensor_params.ideal_velocity:
            js.velocity = [m.velocity]
        self.publish(self.pub_lvdt, js)
        var = self.sensor_params.pressure_noise ** 2
        self.publish(self.pub_pb, FluidPressure(header=Header(stamp=stamp, frame_id='bottom_chamber'),
                                                fluid_pressure=m.p_b_abs, variance=var))
        self.publish(self.pub_pt, FluidPressure(header=Header(stamp=stamp, frame_id='top_chamber'),
                                                fluid_pressure=m.p_t_abs, variance=var))
        if self.pub_ps is not None:
            self.publish(self.pub_ps, FluidPressure(header=Header(stamp=stamp,
                                                                  frame_id='supply_port'),
                                                    fluid_pressure=m.p_s_abs, variance=var))
        if self.pub_clock is not None and (self.k % self.clock_decimation == 0 or resend) \
                and ns == self._stamp:    # (a re-sent older sample does not set the clock back)
            # after the sensors: the loops start on the sample while /clock goes out
            self.publish(self.pub_clock, ClockMsg(clock=stamp))
        now = time.monotonic()
        if not resend:
            self._sample_sent_at = now
        self._sent_at = now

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

    # --- interlock ---------------------------------------------------------------------------
    def _trip(self, reason: str) -> None:
        t = stamp_seconds(sample_stamp_ns(self.k, self.rate))
        if not self.interlock.trip(reason, t):
            return
        self.get_logger().error(f'INTERLOCK TRIPPED at t = {t:.4f} s (sample {self.k}): {reason}; '
                                f'valve command held at 0 A')
        self._answers_while_tripped = 0
        self.path.stop_holding()
        self._publish_interlock()
        self._publish_diagnostics('tripped')
        if self.lockstep and self.tripped_ticker is None and not self.composed:
            # the graph no longer paces the plant: the wall clock does, so the actuator comes to
            # rest in simulated time that the recording holds
            self.tripped_ticker = self.create_timer(self.period, self._tripped_tick,
                                                    clock=self._wall)

    def _tripped_tick(self) -> None:
        if self.completed or not self.active or not self.interlock.tripped:
            return
        self._step(count_late=False)     # the answers still come; the valve gets 0 A

    def _publish_interlock(self) -> None:
        il = self.interlock
        level = ERROR if il.tripped else OK
        msg = il.reason if il.tripped else 'armed' if il.params.interlocks else 'disabled'
        self.publish(self.pub_interlock, self.diagnostic(level, msg, dict(
            tripped=il.tripped, trips=il.trips,
            tripped_at_s=il.tripped_at if il.tripped_at is not None else '')))

    def _on_reset(self, request, response):
        il = self.interlock
        blocker = None
        if il.tripped:
            blocker = self._sample_check() if self._meas is not None else None
            if blocker is None and self._answers_while_tripped == 0 and self.started:
                blocker = f'no {self.sub_cmd.topic_name} answer since the trip (controller silent)'
        response.success, response.message = il.reset(blocker)
        if response.success:
            self.get_logger().warn(f'interlock {response.message}')
            self._publish_interlock()
            self._unanswered_run = 0
            if self.composed:
                pass              # the rig's cycle goes on with the commands again
            elif self.lockstep and self.tripped_ticker is not None:
                self.tripped_ticker.cancel()
                self.destroy_timer(self.tripped_ticker)
                self.tripped_ticker = None
                # back to lockstep from the current sample: the answer it needs came while tripped
                # (or the loops answer its re-send with that same, idempotent, answer)
                self.path.stop_holding()
                if self._answered():
                    self._advance_lockstep()
                else:
                    self._publish_sample(resend=True)
        return response

    def _on_estop(self, request, response):
        self._trip('emergency stop (service call)')
        response.success = self.interlock.tripped
        response.message = f'tripped: {self.interlock.reason}'
        return response

    # --- inputs ------------------------------------------------------------------------------
    def _seen(self, topic: str, msg) -> None:
        self._last_seen[topic] = max(self._last_seen[topic], stamp_ns(msg.header.stamp))

    def _on_reference(self, msg: JointTrajectory) -> None:
        self._seen(REFERENCE, msg)
        try:
            pt = msg.points[0]
            self._ref[stamp_ns(msg.header.stamp)] = RefSample(
                float(pt.positions[0]), float(pt.velocities[0]), float(pt.accelerations[0]),
                float(pt.effort[0]))
        except IndexError:
            return
        while len(self._ref) > 1000:
            self._ref.popitem(last=False)

    def _on_command(self, msg: JointState) -> None:
        if self.completed or not self.started:
            return
        s = stamp_ns(msg.header.stamp)
        k = self._sample_of.get(s)
        # an answer to a published sample newer than the one whose answer acts now, not had yet
        # (a stamp from the future, an old one, a repeat: counted, never applied)
        if k is None or k <= self.path.command_sample or self.path.has(k):
            self.stale_commands += 1
            return
        if list(msg.name) != ['servovalve'] or len(msg.effort) != 1:
            self.refused_commands += 1
            n = self.refused_commands
            if worth_logging(n):
                self.get_logger().error(
                    f'refused a {self.sub_cmd.topic_name} message ({n} so far): it must name '
                    f"['servovalve'] and hold one current [A] in effort, got name "
                    f'{list(msg.name)}, effort {list(msg.effort)}')
            return
        self._seen(CURRENT, msg)
        current = float(msg.effort[0])
        self.path.offer(k, current)
        self._last_command_stamp = max(self._last_command_stamp, s)
        self._fresh_since_tick = True
        if self.interlock.tripped:
            self._answers_while_tripped += 1
            return
        if self.lockstep:
            self._advance_lockstep()

    def recorder_stopped(self, why: str) -> None:
        """wait_for_recorder: the recorder left the active state or the graph mid-run."""
        if self.started and not self.completed and not self.interlock.tripped and \
                self.interlock.params.interlocks:
            self._trip(f'the recorder stopped recording ({why})')

    def _heartbeat(self) -> None:
        """Once a second of wall time: a recorder that died without a word (SIGKILL, a crash)
        is gone from the graph once its participant's lease runs out (5 s, config/dds): with
        wait_for_recorder the run trips, as when the recorder says it stopped. Then the
        /diagnostics."""
        if self.recorder is not None:
            self.recorder.check_alive()
        self._publish_diagnostics(self._status())

    # --- timers -----------------------------------------------------------------------------
    def _missing_peers(self) -> list[str]:
        if self.composed:
            return []      # the rig's cycle is its own peer (its publisher process waits apart)
        missing = [f'{p.topic_name} (no subscriber)' for p in (self.pub_lvdt, self.pub_pb,
                                                               self.pub_pt)
                   if p.get_subscription_count() == 0]
        if self.sub_cmd.get_publisher_count() == 0:
            missing.append(f'{self.sub_cmd.topic_name} (no publisher)')
        return missing

    def _silent_topic(self) -> str:
        """Which link of the chain stopped answering, and who publishes it: /reference if it has
        nothing for the current sample (lockstep) or for the sample of half the staleness limit
        ago (real time), else /servovalve_current (its publisher, or upstream of it the position
        loop's /desired_force). The plant does not subscribe /desired_force: one callback less a
        sample."""
        if self.lockstep or not self._recent:
            threshold = self._stamp
        else:
            back = min(len(self._recent), max(1, self.interlock.params.stale_command_periods // 2))
            threshold = self._recent[-back]
        for topic in (REFERENCE, CURRENT):
            if self._last_seen[topic] < threshold or topic == CURRENT:
                pubs = self.get_publishers_info_by_topic(self.resolve_topic_name(topic))
                who = ', '.join(sorted({p.node_name for p in pubs})) or 'no publisher left'
                return f'{self.resolve_topic_name(topic)} (publisher: {who})'
        return self.sub_cmd.topic_name

    def _lockstep_watchdog(self) -> None:
        now = time.monotonic()
        if self.completed or self.interlock.tripped or not self.active:
            return
        if not self.started:
            missing = self._missing_peers()
            if not self.recorder_ready:
                missing.append('the recorder active (wait_for_recorder is true)')
            if not missing:
                self._start()
            elif now - self._last_warn > self.groups[PlantRunParams].startup_timeout:
                self._last_warn = now
                self.get_logger().warn('waiting for peer nodes: ' + ', '.join(missing))
            return
        if self._answered():
            return
        waited = now - self._sample_sent_at
        # armed by the first answer: before it, a slow start (discovery, loading) is waited out
        # with re-sends and the startup warnings, not tripped on
        if waited > self.interlock.params.command_timeout and self.interlock.params.interlocks \
                and self._last_command_stamp >= 0:
            self._trip(f'no {self.sub_cmd.topic_name} answer to sample '
                       f'{self.k - self.delay if self.k >= self.delay else 0} for '
                       f'{waited:.2f} s; silent topic: {self._silent_topic()}')
            return
        if now - self._sent_at > self.groups[PlantRunParams].resend_timeout:
            self.resends += 1
            if worth_logging(self.resends):
                self.get_logger().warn(f'sample {self.k} unanswered for {waited:.2f} s; re-sending')
            self._publish_sample(resend=True)

    def _realtime_tick(self) -> None:
        if self.completed or not self.active:
            return
        if not self.started:
            if self.recorder_ready:
                self._start()
            return
        if self._fresh_since_tick or self._last_command_stamp < 0:
            # (the staleness watchdog arms with the first command: the chain's first answers,
            # type-support loading and discovery included, can take longer than the limit)
            self._unanswered_run = 0
        else:
            self._unanswered_run += 1
            n = self.interlock.params.stale_command_periods
            if self._unanswered_run >= n and not self.interlock.tripped and \
                    self.interlock.params.interlocks:
                self._trip(f'no fresh {self.sub_cmd.topic_name} for {self._unanswered_run} periods '
                           f'(stale_command_periods {n}); silent topic: {self._silent_topic()}')
        self._fresh_since_tick = False
        self._step()

    def _status(self) -> str:
        """What the plant is doing, for the once-a-second /diagnostics."""
        if self.completed:
            return self._final_message
        if self.interlock.tripped:
            return 'tripped'
        if self.started:
            return 'running' if self.active else f'holding ({self.lifecycle_state})'
        if not self.active:
            return self.lifecycle_state
        return 'waiting for peers' if self.recorder_ready else 'waiting for the recorder'

    def _publish_diagnostics(self, message: str) -> None:
        il = self.interlock
        values = dict(completed=self.completed, sample=self.k, simulated_time_s=stamp_seconds(sample_stamp_ns(self.k, self.rate)),
                      interlock=il.reason or 'armed', trips=il.trips,
                      **(self.hardware.counters() if self.hardware is not None else {}),
                      hardware_ticks_missed=self.hardware_ticks_missed,
                      stale_commands=self.stale_commands, late_commands=self.late_commands,
                      refused_commands=self.refused_commands, resends=self.resends,
                      late_references=self.late_references,
                      following_checks_skipped=self.following_checks_skipped,
                      **(self.cycle_counters() if self.cycle_counters else {}),
                      **self.published_counts())
        level = ERROR if il.tripped else (WARN if (self.late_commands or self.refused_commands)
                                          else OK)
        self.publish(self.pub_diag, self.diagnostic(level, message, values))


class RecorderWatch:
    """The recorder's lifecycle state, as a plant with ``wait_for_recorder`` sees it through the
    standard interface: ``/recorder/get_state`` asked (without blocking) until it says active,
    then ``/recorder/transition_event``: leaving active, or the recorder leaving the graph (its
    participant's lease, config/dds), stops the run (the plant trips)."""

    NODE = '/recorder'

    def __init__(self, plant: 'PlantNode'):
        from lifecycle_msgs.srv import GetState
        from rclpy.clock import Clock, ClockType
        self.plant = plant
        self.active = False
        self._was_active = False
        self._pending = None
        self._request = GetState.Request()
        self.client = plant.create_client(GetState, f'{self.NODE}/get_state')
        self.events = subscription(plant, topics.RECORDER_TRANSITIONS, self._on_event)
        self.timer = plant.create_timer(0.05, self._ask, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _ask(self) -> None:
        if self.active or self._was_active:
            self.timer.cancel()
            return
        if self._pending is None and self.client.service_is_ready():
            self._pending = self.client.call_async(self._request)
            self._pending.add_done_callback(self._answered)

    def _answered(self, future) -> None:
        self._pending = None
        try:
            label = future.result().current_state.label
        except Exception:              # noqa: BLE001 - asked again at the next tick
            return
        if label == 'active' and not self._was_active:
            self.active = self._was_active = True

    def _on_event(self, msg) -> None:
        goal = msg.goal_state.label
        if goal == 'active':
            self.active = self._was_active = True
        elif (self._was_active and msg.start_state.label == 'active') or goal == 'finalized':
            self.active = False
            self.plant.recorder_stopped(f'{self.NODE} went {goal}')

    def check_alive(self) -> None:
        if self._was_active and self.active and self.events.get_publisher_count() == 0:
            self.active = False
            self.plant.recorder_stopped(f'{self.NODE} is gone: it exited or its participant '
                                        f'lease ran out')


def main(args=None):
    return run_node(PlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
