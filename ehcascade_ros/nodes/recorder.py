"""``recorder``: writes every topic of the graph to one MCAP file per run, in the ROS 2 profile that
rosbag2's MCAP storage writes (:mod:`ehcascade_ros.recording.mcapio`), so ``ros2 bag info/play``,
Foxglove and PlotJuggler open it as it is.

Subscribes raw (the CDR bytes as received) to the graph's topics (every topic with
``record_all``), stores the run's parameters in metadata records, counts what it received per
topic, and flushes chunks every ``flush_period``. A managed node: configured at start (the file
open), active by itself once ready, paused when deactivated. After SIGINT it takes what its readers
hold and what the stopping writers still send, then closes the file. The manual: doc/recording.md
(time base, metadata, counts, the stop).
"""

from __future__ import annotations

import datetime
import sys
import time
from collections import OrderedDict

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool

from .. import __version__
from ..core import topics
from ..core.config import (CommonParams, GRAPH_TOPICS, RUN_CLOCK_TOPICS, RecorderParams,
                           ReportParams)
from ..core.spec import ParamError
from ..recording.mcapio import RecordingError, RunWriter, stamp_of
from .common import (DIAG_QOS, DIAGNOSTICS, LATCHED_QOS, LOG_QOS, MONITOR_QOS, SAMPLE_QOS,
                     ManagedNode, Refused, publisher, run_nodes, subscription)
from .recorder_params import ParameterFetch
from .wiring import Requests

GRAPH_NODES = topics.CONTROL_NODES
#: the per-sample topics the composed rig hands its recorder directly
DIRECT_TOPICS = (topics.CLOCK.path,) + tuple(t.path for t in topics.SAMPLE_TOPICS)
DIRECT = object()          # marks a topic recorded directly, not subscribed
_POLICY = {
    'history': {HistoryPolicy.KEEP_LAST: 'keep_last', HistoryPolicy.KEEP_ALL: 'keep_all'},
    'reliability': {ReliabilityPolicy.RELIABLE: 'reliable',
                    ReliabilityPolicy.BEST_EFFORT: 'best_effort'},
    'durability': {DurabilityPolicy.VOLATILE: 'volatile',
                   DurabilityPolicy.TRANSIENT_LOCAL: 'transient_local'},
}


class RecorderNode(ParameterFetch, ManagedNode):

    def __init__(self, **kwargs):
        super().__init__('recorder', **kwargs)
        p = self.groups[RecorderParams]
        out = p.output or datetime.datetime.now(datetime.timezone.utc).strftime(
            'ehcascade_%Y%m%d_%H%M%S.mcap')
        try:
            self.writer = RunWriter(out, chunk_size=p.chunk_size, compression=p.compression,
                                    overwrite=p.overwrite,
                                    library=f'ehcascade_ros {__version__} recorder')
        except RecordingError as exc:
            raise ParamError(str(exc)) from None
        self.received: dict[str, int] = {}
        self.subs = {}
        self.ready = False
        self.paused = False           # deactivated: messages counted, not written
        self.closed = False
        self.failed: str | None = None
        self.dropped = 0
        self._ready_since = None
        self._answer_wait: OrderedDict[int, None] = OrderedDict()
        self.unanswered = 0
        # the plant's final counters as recorded ('published <topic>' of the per-sample topics,
        # from its /diagnostics with completed True): None until the file holds them
        self.plant_final: dict[str, int] | None = None
        self.writer.add_metadata('ehcascade_ros/run', dict(
            package='ehcascade_ros', version=__version__, scenario=p.scenario,
            controller=p.controller, metrics_start=self.groups[ReportParams].metrics_start,
            control_rate=self.groups[CommonParams].control_rate, output=str(self.writer.path),
            started_utc=datetime.datetime.now(datetime.timezone.utc).isoformat()))
        self.pub_diag = publisher(self, topics.DIAGNOSTICS)
        self._fetching: set = set()           # (kind, node) whose parameters are being read
        self._to_ask: set = set()             # ... of those, not asked yet (service not ready)
        self._param_clients: dict = {}        # node -> its list_parameters client
        self._to_get: dict = {}               # (kind, node) -> parameter names to read
        self._value_clients: dict = {}        # node -> its get_parameters client
        self.requests = Requests()            # (kind, node) -> its request in flight
        # nodes whose parameters the file must hold before ready (the composed rig's, which
        # this recorder hears of by discovery only: seen starting before their discovery had
        # come, and the file then held none of their parameters)
        self.expected_nodes: tuple[str, ...] = ()
        self._waiting_since = None
        self._started_fetch = False
        self._final_asked = False
        for topic in p.topics:
            if topic in GRAPH_TOPICS:
                if self.composed and topic in DIRECT_TOPICS:
                    # composed in the rig: its publisher hands this recorder the bytes it
                    # publishes (record()), nothing goes through a subscription
                    self.writer.add_channel(topic, GRAPH_TOPICS[topic],
                                            self._offered_qos(topic, SAMPLE_QOS),
                                            run_clock_stamps=topic in RUN_CLOCK_TOPICS)
                    self.received[topic] = 0
                    self.subs[topic] = DIRECT
                else:
                    self._subscribe(topic, GRAPH_TOPICS[topic])
        subscription(self, topics.COMPLETE, self._on_complete)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.2, self._housekeeping, clock=wall)
        self.diagnostics_heartbeat(lambda: self._publish_diagnostics(self._status()))
        self._last_flush = time.monotonic()
        self.get_logger().info(f'recording to {self.writer.path}')
        self.autostart(activate=False)      # (active once ready: _housekeeping)

    # --- lifecycle -------------------------------------------------------------------------------
    def activate(self) -> None:
        if self.failed:
            raise Refused(f'recording failed: {self.failed}')
        if self.closed:
            raise Refused(f'{self.writer.path} is closed')
        if not self.ready:
            raise Refused('not ready: the awaited topics have no publisher yet, or the graph\'s '
                          'parameters are not in the file yet (it activates itself once they are)')
        self.paused = False

    def deactivate(self) -> None:
        self.paused = True

    def shutdown(self) -> None:
        self.close()

    # --- subscriptions --------------------------------------------------------------------------
    def _subscribe(self, topic: str, type_name: str) -> None:
        if topic in self.subs:
            return
        try:
            cls = topics.message_class(type_name)
        except (ImportError, AttributeError, ValueError):
            self.get_logger().warn(f'cannot record {topic}: type {type_name} is not installed')
            self.subs[topic] = None
            return
        offered = self.get_publishers_info_by_topic(topic)
        kind = topics.qos_kind(topic)
        latched = kind == 'latched' or (
            offered and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                            for i in offered))
        # a latched topic (the plant's interlock state, any transient-local publisher found by
        # record_all) is read transient-local, as rosbag2 adapts to the offered QoS: a volatile
        # reader that matched after the one message was sent recorded none; /rosout as rcl
        # offers it (transient local, 1000 deep: a depth-1 reader would keep the last line only)
        qos = LOG_QOS if kind == 'log' else LATCHED_QOS if latched else (
            DIAG_QOS if kind == 'status' else SAMPLE_QOS)
        self.writer.add_channel(topic, type_name, self._offered_qos(topic, qos),
                                run_clock_stamps=topic in RUN_CLOCK_TOPICS)
        if qos is DIAG_QOS:
            qos = MONITOR_QOS     # what the file says the publishers offer; our reader is deeper
        self.received[topic] = 0

        def cb(data, topic=topic):   # one argument: Jazzy's EventsExecutor cannot pass message info
            self._on_message(topic, data)
        self.subs[topic] = self.create_subscription(cls, topic, cb, qos, raw=True)

    def _offered_qos(self, topic: str, fallback: QoSProfile) -> list[dict]:
        """The publishers' QoS as the graph reports them (rosbag2 records these); else ours."""
        infos = self.get_publishers_info_by_topic(topic)
        profiles = [i.qos_profile for i in infos] or [fallback]
        return [dict(history=_POLICY['history'].get(q.history, 'unknown'), depth=q.depth,
                     reliability=_POLICY['reliability'].get(q.reliability, 'unknown'),
                     durability=_POLICY['durability'].get(q.durability, 'unknown'))
                for q in profiles]

    def record(self, topic: str, data: bytes, stamp_ns: int) -> None:
        """Composed in the rig: a message its publisher published (the same CDR bytes), with its
        stamp. (Every sample is answered in the same cycle: no answer bookkeeping.)"""
        if self.closed or self.subs.get(topic) is not DIRECT:
            return
        self.received[topic] += 1
        if self.failed or self.paused:
            self.dropped += 1
            return
        try:
            self.writer.write_stamped(topic, data, stamp_ns)
        except RecordingError as exc:
            self._fail(str(exc))

    def final_parameters_done(self) -> bool:
        return self._final_asked and not self._fetching

    def _on_message(self, topic: str, data: bytes) -> None:
        if self.closed:
            return
        self.received[topic] += 1
        if self.failed or self.paused:
            self.dropped += 1
            return
        try:   # the recorder's clock only for messages not stamped by the run's (10 µs a read)
            at_stamp = self.writer.channels[topic].at_stamp
            self.writer.write(topic, data, 0 if at_stamp else self.get_clock().now().nanoseconds)
        except RecordingError as exc:
            self._fail(str(exc))
        if topic == DIAGNOSTICS and self.plant_final is None:
            self._look_for_final_counters(data)
        elif topic == topics.LVDT.path:
            self._answer_wait[stamp_of(data)] = None
            while len(self._answer_wait) > 200:      # 100 ms at 2 kHz without an answer: a gap
                self._answer_wait.popitem(last=False)
                self.unanswered += 1
        elif topic == topics.CURRENT.path:
            self._answer_wait.pop(stamp_of(data), None)

    def _look_for_final_counters(self, data: bytes) -> None:
        """Is this the plant's /diagnostics with its run ended (completed True)? Then the file holds
        the plant's final counters, and what it published per topic says what the file must hold
        (a few /diagnostics a second: deserialized, unlike the samples)."""
        from rclpy.serialization import deserialize_message
        try:
            msg = deserialize_message(data, DiagnosticArray)
        except Exception:  # noqa: BLE001 - a foreign or malformed message: not the plant's end
            return
        for st in msg.status:
            values = {kv.key: kv.value for kv in st.values}
            if st.name.lstrip('/') == 'plant' and values.get('completed') == 'True':
                n = len('published ')
                self.plant_final = {k[n:]: int(v) for k, v in values.items()
                                    if k.startswith('published ') and k[n:] in DIRECT_TOPICS}

    def plant_messages_not_received(self) -> int | None:
        """Per-sample messages the plant's final counters say it published that this recorder has
        not received (None before those counters are recorded; topics not recorded left out)."""
        if self.plant_final is None:
            return None
        return sum(max(0, n - self.received[t]) for t, n in self.plant_final.items()
                   if self.subs.get(t) not in (None, DIRECT))

    # --- readiness, parameters, flushing ---------------------------------------------------------
    def _housekeeping(self) -> None:
        self.refresh_params()        # flush_period, the one parameter changeable while recording
        self.requests.poll()
        if self._to_ask or self._to_get:
            self._ask_parameters()
        p = self.groups[RecorderParams]
        if p.record_all:
            for topic, types in self.get_topic_names_and_types():
                if topic not in self.subs and types:
                    self._subscribe(topic, types[0])
        if not self.ready:
            missing = [f'a publisher of {t}' for t in p.wait_for_topics
                       if self.subs.get(t) is not DIRECT and (
                           self.subs.get(t) is None or self.subs[t].get_publisher_count() == 0)]
            if not missing and not self._started_fetch:
                known = {n for n, ns in self.get_node_names_and_namespaces() if ns == '/'}
                missing = [f'node /{n}' for n in self.expected_nodes if n not in known]
            # (said every 5 s: a plant that waits for this recorder waits as long)
            waiting = missing or [f'the parameters of /{n}' for k, n in sorted(self._fetching)
                                  if k == 'parameters']
            if not waiting:
                self._waiting_since = None
            elif self._waiting_since is None:
                self._waiting_since = time.monotonic()
            elif time.monotonic() - self._waiting_since > 5.0:
                self._waiting_since = time.monotonic()
                self.get_logger().warn(f'not ready: waiting for {", ".join(waiting)}')
            if not missing:
                # matching is pairwise: give the publishers' side a moment to match us as well
                self._ready_since = self._ready_since or time.monotonic()
                if time.monotonic() - self._ready_since > 0.5 and not self._started_fetch:
                    # the parameters first, then ready: the file holds the full parameter set
                    # before sample 0, and the nodes serve these requests before their run starts
                    self._started_fetch = True
                    self._fetch_parameters('parameters')
                if self._started_fetch and not any(k == 'parameters' for k, _ in self._fetching):
                    self.ready = True
                    self.get_logger().info('ready: every awaited topic has a publisher, the '
                                           'parameters are recorded')
                    if self.lifecycle_state == 'inactive':
                        self.trigger_activate()
        if time.monotonic() - self._last_flush > p.flush_period and not self.failed:
            self._last_flush = time.monotonic()
            try:
                self.writer.flush()
            except RecordingError as exc:
                self._fail(str(exc))

    def _fail(self, reason: str) -> None:
        """The file cannot be written any more (disk full, ...): say so everywhere, and tell a
        plant that waits for the recorder (it trips its interlock: no unrecorded testing)."""
        self.failed = reason
        self.get_logger().error(f'RECORDING FAILED: {reason}; what was written up to the last '
                                f'complete chunk stays readable')
        self._publish_diagnostics(f'recording failed: {reason}')
        if self.lifecycle_state == 'active':
            self.trigger_deactivate()        # (a plant that waits for the recorder trips)

    def _metadata(self, name: str, values: dict) -> None:
        if self.failed or self.closed:
            return
        try:
            self.writer.add_metadata(name, values)
        except RecordingError as exc:
            self._fail(str(exc))

    def _on_complete(self, msg: Bool) -> None:
        if msg.data and not self.closed:
            self._final_asked = True
            self._fetch_parameters('parameters_final')
            self._publish_diagnostics('scenario complete')

    def _status(self) -> str:
        """What the recorder is doing, for the once-a-second /diagnostics."""
        if self.failed:
            return f'recording failed: {self.failed}'
        if self._final_asked:
            return 'scenario complete'
        if self.paused:
            return 'not recording (deactivated)'
        return 'recording' if self.ready else 'waiting for the awaited topics\' publishers'

    def _publish_diagnostics(self, message: str) -> None:
        level = DiagnosticStatus.ERROR[0] if self.failed else (
            DiagnosticStatus.WARN[0] if self.unanswered else DiagnosticStatus.OK[0])
        values = {f'received {k}': v for k, v in sorted(self.received.items())}
        values['unanswered_samples'] = self.unanswered
        values['not_written'] = self.dropped
        values['parameter_requests_resent'] = self.requests.resent
        # the run's end in the file: the plant's final counters, and every per-sample message
        # they count (what a test, or a user about to stop the graph, waits for)
        missing = self.plant_messages_not_received()
        values['plant_final_counters_recorded'] = missing is not None
        values['plant_messages_not_received'] = '' if missing is None else missing
        self.pub_diag.publish(self.diagnostic(level, message, values))

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self.writer.add_metadata('ehcascade_ros/counts', dict(self.received))
            self.writer.add_metadata('ehcascade_ros/gaps', dict(
                unanswered_samples=self.unanswered + len(self._answer_wait)))
            self.writer.close()
            text = f'closed {self.writer.path}: {sum(self.received.values())} messages'
        except (RecordingError, OSError) as exc:
            text = (f'{self.writer.path} left as it is after a failure ({exc}); '
                    f'{sum(self.received.values()) - self.dropped} messages written before it')
        if self.context.ok():
            self.get_logger().info(text)
        else:                      # after SIGINT the context is gone, and with it /rosout
            print(f'[INFO] [recorder]: {text}', file=sys.stderr)

    # --- the stop -------------------------------------------------------------------------------
    def drain_state(self) -> tuple[int, bool]:
        """After SIGINT: what has come in all, and whether the recorder may close once nothing
        more comes: every per-sample writer it reads has left the graph (a stopping node leaves
        once its subscribers have acknowledged what it sent), or the plant's final counts are
        all received."""
        writers = any(sub.get_publisher_count() for t, sub in self.subs.items()
                      if t in DIRECT_TOPICS and sub not in (None, DIRECT))
        return sum(self.received.values()), (not writers
                                             or self.plant_messages_not_received() == 0)

    def take_what_is_left(self) -> dict[str, int]:
        """Take, from every reader, what it still holds (the executor's events are not what
        says a reader is empty): the messages are recorded like any other; how many per topic
        is returned."""
        taken: dict[str, int] = {}
        for topic, sub in self.subs.items():
            if sub in (None, DIRECT):
                continue
            while True:
                try:
                    with sub.handle:
                        got = sub.handle.take_message(sub.msg_type, sub.raw)
                except Exception:      # noqa: BLE001 - a reader already gone: nothing to take
                    break
                if got is None:
                    break
                self._on_message(topic, got[0])
                taken[topic] = taken.get(topic, 0) + 1
        return taken

    def finish(self) -> None:
        """The end of the process (after the drain): what the readers still hold, then the file
        closed (not bounded in time, unlike the node's destroy)."""
        if not self.closed:
            # (its own final /diagnostics, published after the drain, is among them every time)
            left = {t: n for t, n in self.take_what_is_left().items() if t in DIRECT_TOPICS}
            if left:
                print(f'[WARN] [recorder]: per-sample messages taken at the stop that the '
                      f'executor had not delivered: {left}', file=sys.stderr)
        self.close()

    def destroy_node(self):
        self.finish()
        return super().destroy_node()


def main(args=None):
    # after SIGINT it records what its readers hold and what the stopping writers still send
    return run_nodes(lambda: [RecorderNode()], args, drain=lambda nodes: nodes[0].drain_state())


if __name__ == '__main__':
    raise SystemExit(main())
