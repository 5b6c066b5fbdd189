"""``plant``: the simulated rig. Publishes the LVDT and both chamber transducers each sample (and
``/clock`` in lockstep), takes the servovalve current command, advances the core plant.

Lockstep (default): publish sample k, wait for the command stamped with sample k, advance one control
period, publish sample k+1. Simulated time only moves when the graph has answered, so results do not
depend on the machine's speed. Real time: a wall-clock timer advances each period with the latest
command held (zero-order hold), counting samples whose command came late or not at all.
"""

from __future__ import annotations

import time

from rclpy.clock import Clock, ClockType
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Bool, Header
from std_srvs.srv import Trigger

from ..core.config import CommonParams, PlantRunParams
from ..core.plant import Plant
from ..core.rig import PlantParams, SensorParams
from ..core.sensors import Sensors
from ..core.timebase import sample_stamp_ns, stamp_seconds
from .common import (CLOCK, COMPLETE, CURRENT, DIAG_QOS, DIAGNOSTICS, LATCHED_QOS, LVDT,
                     PRESSURE_B, PRESSURE_T, RECORDER_READY, SAMPLE_QOS, START, ParamNode, finite, run_node,
                     stamp_ns, to_time)
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus


class PlantNode(ParamNode):

    def __init__(self, **kwargs):
        super().__init__('plant', **kwargs)
        g = self.groups
        run = g[PlantRunParams]
        self.rate = g[CommonParams].control_rate
        self.period = 1.0 / self.rate
        self.lockstep = run.mode == 'lockstep'
        self.total = int(round(run.duration * self.rate))       # 0: until stopped
        self.plant = Plant(g[PlantParams], self.period)
        self.sensors = Sensors(g[SensorParams], self.period, g[PlantParams].p_atm)
        self.k = 0
        self.completed = False
        self.started = False
        self.stale_commands = 0       # commands for another sample than the current one
        self.late_commands = 0        # real time: samples whose answer had not come by the next tick
        self.bad_commands = 0
        self.resends = 0
        self._stamp = 0               # stamp [ns] of the current sample
        self._meas = None             # its measurement (read once: noise is drawn once a sample)
        self._held = 0.0              # real time: the command held
        self._answered = True
        self.pub_clock = self.create_publisher(ClockMsg, CLOCK, SAMPLE_QOS) if self.lockstep else None
        self.pub_lvdt = self.create_publisher(JointState, LVDT, SAMPLE_QOS)
        self.pub_pb = self.create_publisher(FluidPressure, PRESSURE_B, SAMPLE_QOS)
        self.pub_pt = self.create_publisher(FluidPressure, PRESSURE_T, SAMPLE_QOS)
        self.pub_done = self.create_publisher(Bool, COMPLETE, LATCHED_QOS)
        self.pub_start = self.create_publisher(Header, START, LATCHED_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS, DIAG_QOS)
        self.sub_cmd = self.create_subscription(JointState, CURRENT, self._on_command, SAMPLE_QOS)
        self.pub_done.publish(Bool(data=False))
        self.start_requested = run.autostart
        self.recorder_ready = not run.wait_for_recorder
        if run.wait_for_recorder:
            self.create_subscription(Bool, RECORDER_READY, self._on_recorder_ready, LATCHED_QOS)
        self.create_service(Trigger, '~/start', self._on_start_service)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._wall0 = time.monotonic()
        self._sent_at = 0.0
        self._last_warn = time.monotonic()
        if self.lockstep:
            self.watchdog = self.create_timer(0.02, self._lockstep_watchdog, clock=wall)
        else:
            self.ticker = self.create_timer(self.period, self._realtime_tick, clock=wall)
        self.get_logger().info(
            f'{run.mode} at {self.rate:g} Hz, '
            + (f'{run.duration:g} s ({self.total} samples)' if self.total else 'until stopped'))

    # --- samples ----------------------------------------------------------------------------
    def _publish_sample(self, resend: bool = False) -> None:
        if not resend:
            if self.lockstep:
                self._stamp = sample_stamp_ns(self.k, self.rate)
            else:
                self._stamp = self.get_clock().now().nanoseconds
            self._meas = self.sensors.read(self.plant.state)
        m, stamp = self._meas, to_time(self._stamp)
        if self.pub_clock is not None:
            self.publish(self.pub_clock, ClockMsg(clock=stamp))
        js = JointState()
        js.header.stamp = stamp
        js.header.frame_id = 'piston'
        js.name = ['piston']
        js.position = [m.position]
        if self.sensors.params.ideal_velocity:
            js.velocity = [m.velocity]
        self.publish(self.pub_lvdt, js)
        self.publish(self.pub_pb, FluidPressure(header=Header(stamp=stamp, frame_id='bottom_chamber'),
                                          fluid_pressure=m.p_b_abs,
                                          variance=self.sensors.params.pressure_noise ** 2))
        self.publish(self.pub_pt, FluidPressure(header=Header(stamp=stamp, frame_id='top_chamber'),
                                          fluid_pressure=m.p_t_abs,
                                          variance=self.sensors.params.pressure_noise ** 2))
        self._sent_at = time.monotonic()
        self._answered = False

    def _start(self) -> None:
        self.started = True
        t0 = sample_stamp_ns(0, self.rate) if self.lockstep else self.get_clock().now().nanoseconds
        self.pub_start.publish(Header(stamp=to_time(t0), frame_id='sample 0'))
        self._publish_sample()

    def _advance(self, current: float) -> None:
        if self.refresh_params(self._stamp):
            self.plant.set_params(self.groups[PlantParams])
        self.plant.advance(current)
        self.k += 1
        if self.k % int(round(self.rate)) == 0:
            self._publish_diagnostics('running')
        if self.total and self.k >= self.total:
            self._complete()
        else:
            self._publish_sample()

    def _complete(self) -> None:
        self.completed = True
        self.pub_done.publish(Bool(data=True))
        self._publish_diagnostics('scenario complete')
        self.get_logger().info(f'scenario complete: {self.k} samples, '
                               f'{stamp_seconds(sample_stamp_ns(self.k, self.rate)):.4f} s simulated '
                               f'in {time.monotonic() - self._wall0:.2f} s wall')
        if not self.lockstep:
            self.ticker.cancel()

    # --- commands ---------------------------------------------------------------------------
    def _on_command(self, msg: JointState) -> None:
        if self.completed or not self.started:
            return
        if len(msg.effort) != 1 or not finite(msg.effort[0]):
            self.bad_commands += 1
            self.get_logger().error(f'refused a servovalve_current message: effort must hold one '
                                    f'finite current [A], got {list(msg.effort)}')
            return
        s = stamp_ns(msg.header.stamp)
        if s != self._stamp or self._answered:
            self.stale_commands += 1
            return
        self._answered = True
        if self.lockstep:
            self._advance(float(msg.effort[0]))
        else:
            self._held = float(msg.effort[0])

    def _on_recorder_ready(self, msg: Bool) -> None:
        self.recorder_ready = self.recorder_ready or msg.data

    def _on_start_service(self, request, response):
        if self.started:
            response.success, response.message = False, f'already running (sample {self.k})'
        else:
            self.start_requested = True
            missing = self._missing_peers()
            response.success = True
            response.message = ('starting' if not missing else
                                'will start once these have peers: ' + ', '.join(missing))
        return response

    # --- timers -----------------------------------------------------------------------------
    def _missing_peers(self) -> list[str]:
        missing = [f'{p.topic_name} (no subscriber)' for p in (self.pub_lvdt, self.pub_pb,
                                                               self.pub_pt)
                   if p.get_subscription_count() == 0]
        if self.sub_cmd.get_publisher_count() == 0:
            missing.append(f'{self.sub_cmd.topic_name} (no publisher)')
        return missing

    def _lockstep_watchdog(self) -> None:
        now = time.monotonic()
        if self.completed:
            return
        if not self.started:
            missing = self._missing_peers()
            if not self.start_requested:
                missing.append('~/start service (autostart is false)')
            if not self.recorder_ready:
                missing.append(f'{RECORDER_READY} (wait_for_recorder is true)')
            if not missing:
                self._start()
            elif now - self._last_warn > self.groups[PlantRunParams].startup_timeout:
                self._last_warn = now
                self.get_logger().warn('waiting for peer nodes: ' + ', '.join(missing))
            return
        if not self._answered and now - self._sent_at > self.groups[PlantRunParams].resend_timeout:
            self.resends += 1
            if self.resends in (1, 10, 100) or self.resends % 1000 == 0:
                missing = self._missing_peers()
                self.get_logger().warn(
                    f'sample {self.k} unanswered for {now - self._sent_at:.2f} s; re-sending'
                    + (f' (no peer on: {", ".join(missing)})' if missing else ''))
            self._publish_sample(resend=True)

    def _realtime_tick(self) -> None:
        if self.completed:
            return
        if not self.started:
            if self.start_requested:
                self._start()
            return
        if not self._answered:
            self.late_commands += 1
        self._advance(self._held)

    def _publish_diagnostics(self, message: str) -> None:
        values = dict(sample=self.k, simulated_time_s=stamp_seconds(sample_stamp_ns(self.k, self.rate)),
                      end_stop_hits=self.plant.end_stop_hits, current_clips=self.plant.current_clips,
                      cavitation_floors=self.plant.cavitation_floors,
                      stale_commands=self.stale_commands, late_commands=self.late_commands,
                      refused_commands=self.bad_commands, resends=self.resends,
                      **self.published_counts())
        level = DiagnosticStatus.OK[0] if not (self.late_commands or self.bad_commands) \
            else DiagnosticStatus.WARN[0]
        self.pub_diag.publish(self.diagnostic(level, message, values))


def main(args=None):
    return run_node(PlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
