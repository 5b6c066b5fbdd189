"""The plant node's messages, a part of :class:`.plant.PlantNode`: the samples out, the reference
and the commands in."""

from __future__ import annotations

import time

from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory

from ..core.hardware import HardwareError
from ..core.reference import RefSample
from ..core.timebase import sample_stamp_ns
from .common import CURRENT, REFERENCE, stamp_ns, to_time, worth_logging


class PlantIO:
    """The plant node's messages: the sample it publishes each tick (or sends again), and the
    reference and servovalve commands it takes."""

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
