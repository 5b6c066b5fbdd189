"""Topic names, QoS profiles and the publishers and subscriptions made from the registry
(core/topics.py), stamps, the diagnostics period, service requests sent again unanswered."""

from __future__ import annotations

import time
from typing import Callable

from builtin_interfaces.msg import Time
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..core import topics
from ..core.timebase import NS, split_ns

# --- topics: the registry's names (core/topics.py; relative ones move with a namespace or remap) --
LVDT = topics.LVDT.name
PRESSURE_B = topics.PRESSURE_B.name
PRESSURE_T = topics.PRESSURE_T.name
PRESSURE_S = topics.PRESSURE_S.name
REFERENCE = topics.REFERENCE.name
DESIRED_FORCE = topics.DESIRED_FORCE.name
CURRENT = topics.CURRENT.name
FORCE_STATE = topics.FORCE_STATE.name
POSITION_STATE = topics.POSITION_STATE.name
VALVE_COMMAND = topics.VALVE_COMMAND.name
TRUTH = topics.TRUTH.name
COMPLETE = topics.COMPLETE.name
START = topics.START.name
CLOCK = topics.CLOCK.name
DIAGNOSTICS = topics.DIAGNOSTICS.name

#: Per-sample topics: reliable, keep-last 1000 (0.5 s at 2 kHz), volatile (a sample belongs to its
#: instant). Not keep-all: a subscriber that dies without being noticed would fill a keep-all
#: writer's history and make the plant's publish fail. A subscriber more than 1000 samples behind
#: loses the oldest; the recorder's counts against the publishers' counts show any such loss.
SAMPLE_DEPTH = 1000
SAMPLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=SAMPLE_DEPTH,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
#: Latched state (scenario completion): a late subscriber still sees it.
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAG_QOS = QoSProfile(depth=10)
#: A reader of /diagnostics, /rosout or /parameter_events that must not miss one (the recorder,
#: a test's collector): its own history is deep, as a busy reader's depth-10 history would keep
#: only the last 10 of all the nodes' messages that came while it was taking samples.
MONITOR_QOS = QoSProfile(depth=1000)
#: rcl's /rosout profile (each node's log publisher), which a reader that must not miss a line
#: matches: its transient-local history holds what was logged before the reader came
LOG_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: the profile of each of the registry's QoS kinds (core/topics.py)
QOS = {'sample': SAMPLE_QOS, 'latched': LATCHED_QOS, 'status': DIAG_QOS, 'log': LOG_QOS}


def qos_of(topic: topics.Topic) -> QoSProfile:
    """The QoS profile of a registry topic's kind."""
    return QOS[topic.qos]


def topic_name(node, topic: topics.Topic) -> str:
    """The name ``node`` uses for a registry topic: ``~/name`` for its own private topic, the
    absolute path for another node's, else the (relative) name."""
    if topic.node:
        return topic.private_name if topic.node == node.get_name() else topic.path
    return topic.name


def publisher(node, topic: topics.Topic):
    """A publisher of a registry topic: its name, message type and QoS from the registry."""
    return node.create_publisher(topics.message_class(topic.type), topic_name(node, topic), qos_of(topic))


def subscription(node, topic: topics.Topic, callback: Callable, qos: QoSProfile | None = None):
    """A subscription to a registry topic (``qos``: a deeper reader than the writers' kind,
    e.g. a monitor of /diagnostics)."""
    return node.create_subscription(topics.message_class(topic.type), topic_name(node, topic), callback,
                                    qos or qos_of(topic))
#: Every node repeats its /diagnostics status this often [s, wall clock], as diagnostic_updater
#: does (its default period): a monitor started at any moment sees each node within a second, and
#: a node's final counters are repeated until it exits.
DIAGNOSTICS_PERIOD = 1.0


def worth_logging(n: int) -> bool:
    """Whether the n-th occurrence of a repeated error is logged: the 1st, 10th, 100th and every
    1000th (a flood of malformed input must not become a flood of log lines)."""
    return n in (1, 10, 100) or n % 1000 == 0


def to_time(ns: int) -> Time:
    sec, nanosec = split_ns(ns)
    return Time(sec=sec, nanosec=nanosec)


def stamp_ns(stamp: Time) -> int:
    return stamp.sec * NS + stamp.nanosec


#: [s] a service request unanswered this long is sent again (the nodes' requests are idempotent:
#: list and get parameters, get_state): Fast DDS drops a response whose client reader the server
#: has not matched yet (rmw_fastrtps #390, #467). An estimate: answers come in milliseconds.
RESEND_AFTER = 2.0


class Requests:
    """A node's service requests in flight, sent without blocking, each sent again while
    unanswered for RESEND_AFTER (``poll()``, from a timer); ``resent`` counts the re-sends."""

    def __init__(self):
        self._sent: dict = {}        # key -> [sent at, client, request, on_answer, future]
        self.resent = 0

    def __contains__(self, key) -> bool:
        return key in self._sent

    def send(self, key, client, request, on_answer: Callable) -> None:
        self._sent[key] = entry = [0.0, client, request, on_answer, None]
        self._call(key, entry)

    def _call(self, key, entry: list) -> None:
        entry[0], entry[4] = time.monotonic(), entry[1].call_async(entry[2])
        entry[4].add_done_callback(lambda future: self._answered(key, future))

    def _answered(self, key, future) -> None:
        entry = self._sent.get(key)
        if entry is not None and entry[4] is future:
            del self._sent[key]
            entry[3](future)

    def poll(self) -> None:
        now = time.monotonic()
        for key, entry in list(self._sent.items()):
            if now - entry[0] > RESEND_AFTER:
                entry[1].remove_pending_request(entry[4])   # (its late answer is not wanted)
                self.resent += 1
                self._call(key, entry)
