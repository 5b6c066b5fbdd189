"""The plant node's timers, status and its watch on the recorder, a part of
:class:`.plant.PlantNode`."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from ..core import topics
from ..core.config import PlantRunParams
from ..core.timebase import sample_stamp_ns, stamp_seconds
from .common import CURRENT, REFERENCE, subscription, worth_logging
from .plant_interlock import ERROR, OK, WARN
from .wiring import Requests


if TYPE_CHECKING:
    from .plant import PlantNode


class PlantWatch:
    """The plant node's timers and status: the peers it waits for, the lockstep watchdog and
    re-sends, the real-time tick, its /diagnostics."""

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
            now = time.monotonic()
            if self.recorder_ready:
                self._start()
            elif now - self._last_warn > self.groups[PlantRunParams].startup_timeout:
                self._last_warn = now
                self.get_logger().warn('waiting for the recorder active (wait_for_recorder is '
                                       'true): its own log says what it waits for')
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
        self.requests = Requests()            # (asked again while unanswered)
        self._request = GetState.Request()
        self.client = plant.create_client(GetState, f'{self.NODE}/get_state')
        self.events = subscription(plant, topics.RECORDER_TRANSITIONS, self._on_event)
        self.timer = plant.create_timer(0.05, self._ask, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _ask(self) -> None:
        if self.active or self._was_active:
            self.timer.cancel()
            return
        self.requests.poll()
        if 'get_state' not in self.requests and self.client.service_is_ready():
            self.requests.send('get_state', self.client, self._request, self._answered)

    def _answered(self, future) -> None:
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
