"""What every node of the graph shares: parameters declared from the core's schema, topic names, QoS,
stamps, and sample synchronization. Nothing numerical happens here; that is the core's job.
"""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
import threading
import time
from collections import OrderedDict, deque
from typing import Any, Callable

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterEvent, ParameterType, SetParametersResult)
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..core import topics
from ..core.config import RCLPY_BUILTIN, build_groups, designed_values, node_infos
from ..core.gain_design import DESIGNED
from ..core.spec import ParamError, ParamInfo, check_value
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


_ROS_TYPE = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
             bool: ParameterType.PARAMETER_BOOL, str: ParameterType.PARAMETER_STRING,
             tuple: ParameterType.PARAMETER_DOUBLE_ARRAY, list: ParameterType.PARAMETER_STRING_ARRAY}


def descriptor(info: ParamInfo, designed: bool = False) -> ParameterDescriptor:
    """ROS descriptor of a schema parameter: type, text with unit and source, range, read-only;
    ``designed``: a gain the rate-aware design sets (said in the text)."""
    text = info.text() + (' [with gain_design rate_aware, designed at start-up unless given]'
                          if designed else '')
    d = ParameterDescriptor(name=info.name, type=_ROS_TYPE[info.type], description=text,
                            read_only=info.read_only)
    notes = []
    if info.type is float and info.lo is not None and info.hi is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(info.lo),
                                                     to_value=float(info.hi), step=0.0)]
    if info.type is int and info.lo is not None and info.hi is not None:
        d.integer_range = [IntegerRange(from_value=int(info.lo), to_value=int(info.hi), step=1)]
    if info.lo_open:
        notes.append(f'must be > {info.lo}')
    if info.choices:
        notes.append('one of: ' + ', '.join(info.choices))
    if info.type is tuple and info.lo is not None:
        notes.append(f'each element in [{info.lo}, {info.hi}]')
    d.additional_constraints = '; '.join(notes)
    return d


def _value(p: Parameter) -> Any:
    v = p.value
    if p.type_ == Parameter.Type.DOUBLE_ARRAY:
        return tuple(float(x) for x in v)
    if p.type_ == Parameter.Type.STRING_ARRAY:
        return list(v)
    return v


class ParamNode(Node):
    """A node whose parameters are the schema groups of ``schema`` (see core.config.NODE_GROUPS).

    - Declares every parameter with its descriptor, taking values from params files / -p overrides.
    - Refuses, at start, an override that names no parameter of this node, or has the wrong type or
      an inadmissible value, with a message naming the key (raised as ParamError from __init__).
    - Live changes (``ros2 param set``) are validated in the on-set callback; an accepted change is
      held pending and applied by :meth:`refresh_params` at the next control tick, so a computation
      never sees half-old, half-new values. A refused value keeps the old one.
    """

    def __init__(self, schema: str, composed: bool = False, **kwargs):
        super().__init__(schema, **kwargs)
        self.schema = schema
        # composed in the rig's control cycle: no per-sample subscriptions (the cycle calls the
        # core), and what the node publishes goes to ``outbox`` for the rig's publishing thread
        self.composed = composed
        self.outbox: deque | None = deque() if composed else None
        self._sample_pubs: list = []          # per-sample writers, for 'subscribers <topic>'
        self._param_lock = threading.Lock()   # the executor sets, the control cycle applies
        self._infos = node_infos(schema)
        overrides = dict(getattr(self, '_parameter_overrides', {}))
        unknown = sorted(k for k in overrides if k not in self._infos and k not in RCLPY_BUILTIN
                         and not k.startswith('qos_overrides.')
                         and k != 'start_type_description_service')
        if unknown:
            raise ParamError(f'{schema}: unknown parameter(s) {", ".join(unknown)} in the params '
                             f'file or -p overrides; this node has: {", ".join(self._infos)}')
        given = {}
        for name, ov in overrides.items():
            info = self._infos.get(name)
            if info is None:
                continue
            try:
                given[name] = check_value(info, _value(ov), schema)
            except ParamError as exc:
                raise ParamError(f'{exc} (from the params file or -p override)') from None
        # the rate-aware gain design (gain_design, core.gain_design): the designed gains become
        # these parameters' values unless given; the log says what was designed and what kept
        try:
            start, self.design_report = designed_values(schema, given)
        except (ParamError, ValueError) as exc:
            raise ParamError(f'{schema}: {exc}') from None
        values = {}
        for name, info in self._infos.items():
            default = start[name]
            default = list(default) if info.type in (tuple, list) else default
            try:
                p = self.declare_parameter(name, default,
                                           descriptor(info, name in DESIGNED.get(schema, ())))
            except Exception as exc:  # rclpy's own type/range refusals
                raise ParamError(f'{schema}.{name}: {exc}') from None
            values[name] = _value(p)
        if self.design_report is not None:
            r = self.design_report
            self.get_logger().info(
                f'gain design rate_aware at {values["control_rate"]:g} Hz, latency '
                f'{values["measurement_delay"]} + {values["command_delay"]} periods: '
                + ', '.join(r.lines()))
        if 'use_sim_time' not in overrides:
            # lockstep is the default: simulated time from the plant's /clock
            self.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, True)])
        self._values = values
        self.groups = build_groups(schema, values)
        self._pending: dict | None = None
        self.published: dict[str, int] = {}
        self.pub_applied = publisher(self, topics.applied_parameters(schema))
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        with self._param_lock:
            return self._check_parameters(params)

    def _check_parameters(self, params: list[Parameter]) -> SetParametersResult:
        base = dict(self._pending if self._pending is not None else self._values)
        for p in params:
            info = self._infos.get(p.name)
            if info is None:
                continue                      # rclpy's own (use_sim_time, ...)
            if info.read_only:
                return SetParametersResult(successful=False,
                                           reason=f'{p.name} is read-only while running')
            try:
                base[p.name] = check_value(info, _value(p))
            except ParamError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        try:
            build_groups(self.schema, base)   # cross-parameter rules (e.g. p_S > p_R)
        except (ParamError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending = base
        return SetParametersResult(successful=True)

    def refresh_params(self, stamp: int | None = None) -> bool:
        """Apply accepted parameter changes; call at a control-tick boundary, with the stamp [ns] of
        the sample about to be computed. True if any. The change is published on
        ``~/applied_parameters`` stamped with that sample, so a recording says exactly from which
        sample on the new values acted (the regression replays it so)."""
        if self._pending is None:
            return False
        with self._param_lock:
            old, self._values, self._pending = self._values, self._pending, None
        self.groups = build_groups(self.schema, self._values)
        self.on_params_changed()
        changed = [k for k in self._values if self._values[k] != old[k]]
        if changed:
            ev = ParameterEvent(node=self.get_fully_qualified_name())
            ev.stamp = to_time(stamp) if stamp is not None else self.get_clock().now().to_msg()
            ev.changed_parameters = [Parameter(k, value=list(v) if isinstance(v, tuple) else v)
                                     .to_parameter_msg() for k in changed for v in [self._values[k]]]
            self.publish(self.pub_applied, ev)
        return True

    def sample_publisher(self, topic: topics.Topic):
        """A per-sample publisher of a registry topic; none when composed (the rig's publishing
        process publishes those topics)."""
        if self.composed:
            return None
        pub = publisher(self, topic)
        self._sample_pubs.append(pub)
        return pub

    def subscribe_samples(self, topic: topics.Topic, callback: Callable):
        """A per-sample subscription to a registry topic on DDS; none when composed (the rig's
        cycle calls the core instead)."""
        if self.composed:
            return None
        return subscription(self, topic, callback)

    def diagnostics_heartbeat(self, publish: Callable[[], None]) -> None:
        """Call ``publish`` (the node's /diagnostics) every :data:`DIAGNOSTICS_PERIOD` s of wall
        time, whatever the run's state (waiting, running, complete, tripped). Not composed: in
        the rig the main thread's work takes the GIL from the control cycle, and its plant and
        loops report each simulated second, which in real time is each second."""
        if self.composed:
            return
        from rclpy.clock import Clock, ClockType
        self.final_status = publish       # once more when the node stops (run_nodes)
        self.create_timer(DIAGNOSTICS_PERIOD, publish,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def publish(self, publisher, msg) -> None:
        """Publish and count per topic (the counts go into /diagnostics as 'published <topic>').
        A failed publish (the middleware refusing) is logged and counted, never raised into the
        control loop. Composed, the message goes to the outbox, which the rig's publishing thread
        empties (``msg`` may be serialized bytes: rclpy publishes those as they are)."""
        if self.outbox is not None:
            self.outbox.append((publisher, msg))
            return
        self.publish_now(publisher, msg)

    def publish_now(self, publisher, msg) -> None:
        name = publisher.topic_name
        try:
            publisher.publish(msg)
        except Exception as exc:  # noqa: BLE001 - rclpy raises RCLError subclasses here
            if not self.context.ok():
                return      # shutting down (SIGINT): the callbacks still running have no one to tell
            self.publish_errors = getattr(self, 'publish_errors', 0) + 1
            if worth_logging(self.publish_errors):
                self.get_logger().error(f'publishing on {name} failed ({self.publish_errors} so '
                                        f'far): {exc}')
            return
        self.published[name] = self.published.get(name, 0) + 1

    def published_counts(self) -> dict[str, int]:
        """Messages published per topic, and the subscriptions each per-sample writer has matched
        (its own view of discovery: what a subscriber that must not miss sample 0 waits for)."""
        out = {f'published {k}': v for k, v in sorted(self.published.items())}
        for pub in self._sample_pubs:
            try:
                out[f'subscribers {pub.topic_name}'] = pub.get_subscription_count()
            except RuntimeError:
                # rcl's RCLError once SIGINT has shut the context down under a callback (seen:
                # a node exited 1 with 'publisher's context is invalid'): no count to give
                break
        return out

    def on_params_changed(self) -> None:
        """Hook: push self.groups into the core objects."""

    def param_values(self) -> dict:
        return dict(self._values)

    def diagnostic(self, level: int, message: str, values: dict[str, Any]) -> DiagnosticArray:
        st = DiagnosticStatus(level=bytes([level]), name=self.get_fully_qualified_name(),
                              message=message, hardware_id='ehcascade_ros')
        st.values = [KeyValue(key=k, value=_fmt(v)) for k, v in values.items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        return arr


class Refused(Exception):
    """A lifecycle transition refused, with the reason (logged; the node stays where it was)."""


class ManagedNode(LifecycleNodeMixin, ParamNode):
    """A :class:`ParamNode` that is a managed (lifecycle) node: the standard services
    ``~/change_state``, ``~/get_state``, ``~/get_available_states``,
    ``~/get_available_transitions`` and ``~/transition_event`` (``ros2 lifecycle``), with the
    node's work in :meth:`configure`, :meth:`activate`, :meth:`deactivate`, :meth:`cleanup`,
    :meth:`shutdown`. A hook raises :class:`Refused` to refuse (the transition fails, the node
    stays in its state, the reason goes to the log); any other exception is an error (logged
    with its type; rclpy then runs :meth:`on_error`, which releases what the node holds)."""

    def __init__(self, schema: str, **kwargs):
        ParamNode.__init__(self, schema, **kwargs)
        LifecycleNodeMixin.__init__(self, enable_communication_interface=True)
        self.refusal = ''             # the last refused transition's reason
        # rclpy (Jazzy) raises out of the executor on a transition the state has not (activate
        # while unconfigured, through the service): answered here as refused, with the reason
        service = self._service_change_state
        service.callback = self._guarded_change_state(service.callback)

    def _guarded_change_state(self, change_state):
        def guarded(request, response):
            try:
                return change_state(request, response)
            except RuntimeError:         # rclpy's RCLError: 'Transition is not registered'
                t = request.transition
                self.refusal = (f'transition {t.label or t.id!r} is not available in state '
                                f'{self.lifecycle_state!r} (available: '
                                + ', '.join(label for _, label, *_ in
                                            self._state_machine.available_transitions) + ')')
                self.get_logger().error(f'refused: {self.refusal}')
                response.success = False
                return response
        return guarded

    @property
    def lifecycle_state(self) -> str:
        """'unconfigured', 'inactive', 'active', 'finalized' (or a transition's label)."""
        return self._state_machine.current_state[1]

    def _transition(self, name: str, hook) -> TransitionCallbackReturn:
        try:
            hook()
        except Refused as exc:
            self.refusal = str(exc)
            self.get_logger().error(f'{name} refused: {exc}')
            return TransitionCallbackReturn.FAILURE
        except Exception as exc:       # noqa: BLE001 - rclpy would drop it without a word
            self.refusal = f'{type(exc).__name__}: {exc}'
            self.get_logger().error(f'{name} failed: {self.refusal}')
            return TransitionCallbackReturn.ERROR
        self.get_logger().info(dict(configure='configured', activate='activated',
                                    deactivate='deactivated', cleanup='cleaned up',
                                    shutdown='shut down')[name])
        return TransitionCallbackReturn.SUCCESS

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition('configure', self.configure)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition('activate', self.activate)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition('deactivate', self.deactivate)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition('cleanup', self.cleanup)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition('shutdown', self.shutdown)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.shutdown()
        except Exception as exc:       # noqa: BLE001
            self.get_logger().error(f'error processing failed: {exc}')
            return TransitionCallbackReturn.ERROR
        return TransitionCallbackReturn.SUCCESS

    def autostart(self, activate: bool = True) -> None:
        """The one-command path: configure (and activate) now; a refusal stops the node with its
        reason, as a bad parameter does (ParamError)."""
        steps = [(self.trigger_configure, 'configure')]
        if activate:
            steps.append((self.trigger_activate, 'activate'))
        for trigger, name in steps:
            if trigger() != TransitionCallbackReturn.SUCCESS:
                raise ParamError(f'{self.get_name()}: {name} failed: {self.refusal}')

    # the node's work in each transition (default: nothing to do)
    def configure(self) -> None:
        """unconfigured -> inactive."""

    def activate(self) -> None:
        """inactive -> active."""

    def deactivate(self) -> None:
        """active -> inactive."""

    def cleanup(self) -> None:
        """inactive -> unconfigured."""

    def shutdown(self) -> None:
        """any -> finalized; also after an error and when the process stops."""


def _fmt(v) -> str:
    if isinstance(v, float):
        return f'{v:.6g}'
    return str(v)


class SampleSync:
    """Collects, per sample stamp, one message from each of ``keys``; calls ``on_complete(stamp_ns,
    {key: msg})`` once all have arrived. Samples are processed once: a repeated complete set for an
    already processed stamp is handed to ``on_repeat`` once, on its first key (the plant re-sends a
    sample when its answer is late, and the answer is then re-sent unchanged; with a command delay
    the sample re-sent is the one whose answer the plant waits for, up to d samples back).
    Bounded: at most ``max_pending`` incomplete samples are kept, the oldest dropped and counted.

    A complete sample is skipped (and counted) when the first key (the LVDT) has already delivered
    a sample more than ``max_lag_ns`` newer: a loop that fell behind (real time, resumed after a
    stall) acts on recent measurements instead of working through a backlog of stale ones. In
    lockstep this never happens: the next sample only exists once this one is answered.

    A message whose stamp cannot belong to the plant's run is refused and counted
    (``refused_stamps``; ``on_bad_stamp(key, stamp, why)`` is told) before it can touch the
    synchronization: one more than ``max_ahead_ns`` newer than the newest LVDT stamp (from the
    future: taken as the newest sample, it would make every real one after it look old), or more
    than ``max_back_ns`` older than the last sample done (out of order: the plant re-sends only
    the sample whose answer it waits for, at most the command delay back). Repeats within that
    window are re-sends (``repeats``, counted once per sample, on its first key)."""

    def __init__(self, keys: tuple[str, ...], on_complete: Callable, on_repeat: Callable,
                 max_pending: int = 200, max_lag_ns: int = 10_000_000,
                 max_ahead_ns: int = 1_000_000_000, max_back_ns: int = 10_000_000,
                 on_bad_stamp: Callable | None = None):
        self.keys = keys
        self.on_complete = on_complete
        self.on_repeat = on_repeat
        self.on_bad_stamp = on_bad_stamp
        self.max_pending = max_pending
        self.max_lag_ns = max_lag_ns
        self.max_ahead_ns = max_ahead_ns
        self.max_back_ns = max_back_ns
        self.pending: dict[int, dict[str, Any]] = {}
        self.last_done = -1
        self.newest = -1
        self.dropped = 0
        self.skipped = 0
        self.refused_stamps = 0
        self.repeats = 0

    def add(self, key: str, stamp: int, msg) -> None:
        why = None
        if self.newest >= 0 and stamp > self.newest + self.max_ahead_ns:
            why = f'{(stamp - self.newest) / 1e9:.9g} s newer than the newest sample (future)'
        elif self.last_done >= 0 and stamp < self.last_done - self.max_back_ns:
            why = f'{(self.last_done - stamp) / 1e9:.9g} s older than the last sample (out of order)'
        if why:
            self.refused_stamps += 1
            if self.on_bad_stamp is not None:
                self.on_bad_stamp(key, stamp, why)
            return
        if key == self.keys[0]:
            self.newest = max(self.newest, stamp)
        if stamp <= self.last_done:
            if key == self.keys[0]:     # once per re-sent sample (its LVDT), not once per topic
                self.repeats += 1
                self.on_repeat(stamp)
            return
        slot = self.pending.setdefault(stamp, {})
        slot[key] = msg
        if len(slot) == len(self.keys):
            del self.pending[stamp]
            for old in [s for s in self.pending if s < stamp]:
                del self.pending[old]
                self.dropped += 1
            self.last_done = stamp
            if self.newest - stamp > self.max_lag_ns:
                self.skipped += 1
                return
            self.on_complete(stamp, slot)
        elif len(self.pending) > self.max_pending:
            del self.pending[min(self.pending)]
            self.dropped += 1


class LoopNode(ParamNode):
    """What the two loops share: per-sample inputs (the LVDT and both transducers, plus their own)
    synchronised by stamp, refusal of bad samples, re-sending the last answer for a re-sent sample,
    and their /diagnostics (each simulated-second's worth of samples, at a refusal, at completion).

    Subclasses implement ``extra_inputs()`` ((key, registry topic), ... from their parameters),
    ``_on_sample(stamp, msgs)`` (which answers through :meth:`answered` or :meth:`_refuse`) and
    ``counters()`` (their /diagnostics level and values)."""

    def __init__(self, schema: str, **kwargs):
        super().__init__(schema, **kwargs)
        common = self.groups[_common_params()]
        rate = common.control_rate
        self.period = 1.0 / rate
        self.command_delay = common.command_delay
        self.refused = 0
        self._samples = 0
        # the answers of the last samples, by stamp, for re-sends: the plant re-sends the sample
        # whose answer it waits for, which with a command delay d is up to d samples back
        self._answers: OrderedDict = OrderedDict()
        self._keep_answers = self.command_delay + 4
        inputs = list(self.base_inputs()) + list(self.extra_inputs())
        # a stamp more than two writers' histories ahead of the newest sample is from no run of
        # this plant; one more than the kept answers' span behind the last is not a re-send
        self.sync = SampleSync(tuple(k for k, _ in inputs), self._on_sample, self._on_repeat,
                               max_lag_ns=int((10 + self.command_delay) * NS / rate),
                               max_ahead_ns=int(2 * SAMPLE_DEPTH * NS / rate),
                               max_back_ns=int(self._keep_answers * NS / rate),
                               on_bad_stamp=self._refuse_stamp)
        self.pub_diag = publisher(self, topics.DIAGNOSTICS)
        for key, topic in inputs:
            self.subscribe_samples(topic, lambda m, key=key: self.sync.add(
                key, stamp_ns(m.header.stamp), m))
        # final counters when the plant reports the scenario complete, and every second
        subscription(self, topics.COMPLETE, lambda m: m.data and self._publish_diagnostics())
        self.diagnostics_heartbeat(self._publish_diagnostics)

    def base_inputs(self) -> list:
        """The per-sample inputs every loop takes, the first the one whose stamps say which
        sample is the newest: the LVDT and both transducers."""
        return [('lvdt', topics.LVDT), ('p_b', topics.PRESSURE_B), ('p_t', topics.PRESSURE_T)]

    def extra_inputs(self) -> list:
        raise NotImplementedError

    def _on_sample(self, stamp: int, msgs: dict) -> None:
        raise NotImplementedError

    def counters(self) -> tuple[int, dict]:
        """(diagnostic level of the counters, {name: value})."""
        raise NotImplementedError

    def answered(self, stamp: int, outputs) -> None:
        """Publish a sample's answer ((publisher, msg), ... the first is what a re-send repeats)."""
        for pub, msg in outputs:
            self.publish(pub, msg)
        self._answers[stamp] = outputs[:1]
        if len(self._answers) > self._keep_answers:
            self._answers.popitem(last=False)
        self.count_sample()

    def count_sample(self) -> None:
        """One more sample answered; /diagnostics every simulated second's worth."""
        self._samples += 1
        if self._samples % int(round(1.0 / self.period)) == 0:
            self._publish_diagnostics()

    def _refuse(self, stamp: int, reason: str) -> None:
        """A sample the control law must not see: counted, logged, reported, not answered (the
        plant's watchdog then trips on the missing answer)."""
        self.refused += 1
        if worth_logging(self.refused):
            self.get_logger().error(f'refused sample {stamp} ns ({self.refused} so far): {reason}')
            self._publish_diagnostics(f'refused input: {reason}')

    def _refuse_stamp(self, key: str, stamp: int, why: str) -> None:
        n = self.sync.refused_stamps
        if worth_logging(n):
            self.get_logger().error(f'refused a {key} message stamped {stamp} ns ({n} so far): '
                                    f'{why}')
            self._publish_diagnostics(f'refused stamp: {why}')

    def check_lvdt(self, lvdt) -> str | None:
        """Why an /lvdt message is malformed (its joint, one position, at most one velocity)."""
        if list(lvdt.name) != ['piston']:
            return f"/lvdt names {list(lvdt.name)}, expected ['piston']"
        if len(lvdt.position) != 1:
            return f'/lvdt has {len(lvdt.position)} positions, expected 1'
        if len(lvdt.velocity) > 1:
            return f'/lvdt has {len(lvdt.velocity)} velocities, expected 0 or 1'
        return None

    def _on_repeat(self, stamp: int) -> None:
        for pub, msg in self._answers.get(stamp, ()):
            self.publish(pub, msg)

    def _publish_diagnostics(self, message: str = '') -> None:
        from diagnostic_msgs.msg import DiagnosticStatus
        level, values = self.counters()
        if self.refused:
            level = DiagnosticStatus.ERROR[0]
        self.publish(self.pub_diag, self.diagnostic(level, message or values.pop('_message', ''), dict(
            samples=self._samples, refused_samples=self.refused,
            dropped_incomplete_samples=self.sync.dropped, skipped_stale_samples=self.sync.skipped,
            refused_stamps=self.sync.refused_stamps, repeated_samples=self.sync.repeats,
            **{k: v for k, v in values.items() if k != '_message'}, **self.published_counts())))


def _common_params():
    from ..core.config import CommonParams
    return CommonParams


_SIGINT_COUNT = [0]          # SIGINTs received (a draining node stops at the second)


def _on_sigint(signum, frame):
    """SIGINT or SIGTERM: remember it, and raise nothing; the node's loop ends on
    :func:`running`, and its publishers wait for their subscribers before the context goes. Python's default KeyboardInterrupt would land inside whatever callback is
    running (in the rig, nearly always one): the executor logged it as a FATAL callback exception
    with a traceback, and raised during a message conversion it made spin_once fail with
    "RuntimeError: Unable to convert call argument", exit code 1."""
    _SIGINT_COUNT[0] += 1


def running() -> bool:
    """The condition of every node loop here: no SIGINT, context not shut down."""
    return not _SIGINT_COUNT[0] and rclpy.ok()


#: After SIGINT a draining node (the recorder) takes what its readers hold and what is still
#: coming: until it says it is settled (for the recorder: the writers it reads have left the
#: graph, or the plant's final counts are all received) and nothing new has come for
#: DRAIN_QUIET s; DRAIN_MAX s at most, or a second SIGINT.
DRAIN_QUIET = 0.25
DRAIN_MAX = 5.0


def _drain(executor, progress: Callable[[], tuple[int, bool]]) -> None:
    t0 = since = time.monotonic()
    last, _ = progress()
    while _SIGINT_COUNT[0] < 2 and rclpy.ok():
        executor.spin_once(timeout_sec=0.02)
        now, (count, settled) = time.monotonic(), progress()
        if count != last:
            last, since = count, now
        elif (settled and now - since > DRAIN_QUIET) or now - t0 > DRAIN_MAX:
            return


def use_dds_profile(env=None) -> None:
    """Point Fast DDS at the package's participant profile (config/dds/fastdds.xml: a 5 s lease,
    so a reader that died is dropped within 5 s instead of slowing its writers for 20 s) unless
    the user has chosen a profile file. Must run before the first participant is created."""
    env = os.environ if env is None else env
    if env.get('FASTRTPS_DEFAULT_PROFILES_FILE'):
        return
    from ..core.config import config_dir
    try:
        profile = config_dir() / 'dds' / 'fastdds.xml'
    except FileNotFoundError:
        return
    if profile.is_file():
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)


def run_nodes(build: Callable[[], list], args=None, loop: Callable | None = None,
              drain: Callable[[list], tuple[int, bool]] | None = None) -> int:
    """demo_nodes_py-style main for one or more nodes on one executor: init, build the nodes,
    run ``loop(nodes, executor)`` (default: spin until SIGINT or shutdown), clean up; exit 0 on
    SIGINT. A ParamError at construction (bad params file, unknown key, an output that cannot be
    written) or a malformed params file is reported on stderr with exit code 1, no traceback.

    With ``drain`` (the nodes' progress count, e.g. messages received, and whether they may stop)
    the executor goes on after SIGINT or SIGTERM taking what the subscriptions hold and what is
    still coming, until the nodes are settled and the count stops moving (see
    :data:`DRAIN_QUIET`); then the nodes are destroyed. A second SIGINT stops at once.

    The EventsExecutor has ~5x less overhead per callback than the default SingleThreadedExecutor,
    which is what bounds the lockstep rate. It is driven by spin_once: its spin() in Jazzy ignores
    SIGINT and starves timers.
    """
    signal.signal(signal.SIGINT, _on_sigint)
    signal.signal(signal.SIGTERM, _on_sigint)
    faulthandler.register(signal.SIGUSR1, all_threads=True)   # where a stop hangs (graph.py)
    use_dds_profile()
    try:
        # rclpy's handlers not installed: they would shut the context down at once, and with it
        # the publishers whose last messages are still unacknowledged (see wait_acknowledged)
        from rclpy.signals import SignalHandlerOptions
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RuntimeError as exc:     # rcl refuses a malformed params file or bad --ros-args
        print(f'[FATAL] {exc}', file=sys.stderr)
        return 1
    nodes: list = []
    executor = None
    try:
        executor = EventsExecutor()
        nodes = build()
        for n in nodes:
            executor.add_node(n)
        if loop is not None:
            loop(nodes, executor)
        else:
            while running():
                executor.spin_once(timeout_sec=0.1)
        if drain is not None:
            _drain(executor, lambda: drain(nodes))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParamError as exc:
        print(f'[FATAL] {exc}', file=sys.stderr)
        return 1
    except RuntimeError:
        # rcl's RCLError from a callback that met the context SIGINT was shutting down (rclpy's
        # handler does that under a running callback): the stop asked for, not a failure
        if running():
            raise
    finally:
        for n in nodes:          # the final counts, after the last sample (the loop has ended)
            final = getattr(n, 'final_status', None)
            if final is not None and rclpy.ok():
                try:
                    final()
                except Exception:      # noqa: BLE001 - a report, never a reason to fail the stop
                    pass
        wait_acknowledged(nodes)
        if executor is not None:
            executor.shutdown()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()
    return 0


#: [s] how long a stopping node waits, in all, for its subscribers to acknowledge what its
#: reliable publishers sent (a lagging recorder's backlog: 1000 samples at 2 kHz are 0.5 s)
ACK_WAIT = 2.0


def wait_acknowledged(nodes) -> None:
    """Before the nodes go: each reliable publisher waits (``ACK_WAIT`` s in all, a second
    SIGINT stops at once) until every subscriber has acknowledged its messages, so that a
    subscriber behind (the recorder) still gets what was published before the stop."""
    from rclpy.duration import Duration
    end = time.monotonic() + ACK_WAIT
    for n in nodes:
        for pub in list(getattr(n, 'publishers', ())):
            left = end - time.monotonic()
            if left <= 0.0 or _SIGINT_COUNT[0] >= 2 or not rclpy.ok():
                return
            if pub.qos_profile.reliability != ReliabilityPolicy.RELIABLE:
                continue
            try:
                pub.wait_for_all_acked(Duration(seconds=left))
            except Exception:      # noqa: BLE001 - a publisher already gone: nothing to wait for
                continue


def run_node(factory: Callable[[], Node], args=None) -> int:
    """:func:`run_nodes` for a single node."""
    return run_nodes(lambda: [factory()], args)
