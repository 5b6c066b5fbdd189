"""Parameters declared from the core's schema (descriptors with ranges and units), validated in
the on-set callback and applied at the next control tick: the base of every node."""

from __future__ import annotations

import threading
from collections import deque
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterEvent, ParameterType, SetParametersResult)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core import topics
from ..core.config import RCLPY_BUILTIN, build_groups, designed_values, node_infos
from ..core.gain_design import DESIGNED
from ..core.spec import ParamError, ParamInfo, check_value
from .wiring import DIAGNOSTICS_PERIOD, publisher, subscription, to_time, worth_logging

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


def _fmt(v) -> str:
    if isinstance(v, float):
        return f'{v:.6g}'
    return str(v)
