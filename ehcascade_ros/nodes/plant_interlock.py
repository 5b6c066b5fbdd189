"""The plant node's interlock, a part of :class:`.plant.PlantNode`: trip, reset, emergency stop."""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticStatus

from ..core.timebase import sample_stamp_ns, stamp_seconds


ERROR = DiagnosticStatus.ERROR[0]
WARN = DiagnosticStatus.WARN[0]
OK = DiagnosticStatus.OK[0]


class PlantInterlock:
    """The plant node's interlock: the trip, the run on after it, its latched topic, the reset and
    emergency-stop services (the checks: core/interlock.py)."""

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
