"""What every node of the graph shares: parameters declared from the core's schema, topic names, QoS,
stamps, and sample synchronization. Nothing numerical happens here; that is the core's job.
"""

from __future__ import annotations

import math
import sys
from typing import Any, Callable

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterEvent, ParameterType, SetParametersResult)
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..core.config import RCLPY_BUILTIN, build_groups, node_infos
from ..core.spec import ParamError, ParamInfo, check_value
from ..core.timebase import NS

# --- topics (relative names, so a namespace or a remap moves them) -----------------------------
LVDT = 'lvdt'                          # sensor_msgs/JointState, name 'piston', position [m]
PRESSURE_B = 'pressure/bottom'         # sensor_msgs/FluidPressure, absolute [Pa]
PRESSURE_T = 'pressure/top'            # sensor_msgs/FluidPressure, absolute [Pa]
PRESSURE_S = 'pressure/supply'         # sensor_msgs/FluidPressure, absolute [Pa], valve P port
REFERENCE = 'reference'                # trajectory_msgs/JointTrajectory, one point
DESIRED_FORCE = 'desired_force'        # geometry_msgs/Vector3Stamped: x F_pd [N], y dF_pd/dt [N/s]
CURRENT = 'servovalve_current'         # sensor_msgs/JointState, name 'servovalve', effort [A]
FORCE_STATE = 'force_loop/state'       # sensor_msgs/JointState, named values in position
POSITION_STATE = 'position_loop/state'  # sensor_msgs/JointState, named values in position
COMPLETE = 'scenario_complete'         # std_msgs/Bool, transient local
START = 'scenario_start'               # std_msgs/Header, transient local: stamp of sample 0
RECORDER_READY = '/recorder/ready'     # std_msgs/Bool, transient local
CLOCK = '/clock'                       # rosgraph_msgs/Clock
DIAGNOSTICS = '/diagnostics'           # diagnostic_msgs/DiagnosticArray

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


def to_time(ns: int) -> Time:
    return Time(sec=ns // NS, nanosec=ns % NS)


def stamp_ns(stamp: Time) -> int:
    return stamp.sec * NS + stamp.nanosec


_ROS_TYPE = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
             bool: ParameterType.PARAMETER_BOOL, str: ParameterType.PARAMETER_STRING,
             tuple: ParameterType.PARAMETER_DOUBLE_ARRAY, list: ParameterType.PARAMETER_STRING_ARRAY}


def descriptor(info: ParamInfo) -> ParameterDescriptor:
    """ROS descriptor of a schema parameter: type, text with unit and source, range, read-only."""
    d = ParameterDescriptor(name=info.name, type=_ROS_TYPE[info.type], description=info.text(),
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

    def __init__(self, schema: str, **kwargs):
        super().__init__(schema, **kwargs)
        self.schema = schema
        self._infos = node_infos(schema)
        overrides = dict(getattr(self, '_parameter_overrides', {}))
        unknown = sorted(k for k in overrides if k not in self._infos and k not in RCLPY_BUILTIN
                         and not k.startswith('qos_overrides.')
                         and k != 'start_type_description_service')
        if unknown:
            raise ParamError(f'{schema}: unknown parameter(s) {", ".join(unknown)} in the params '
                             f'file or -p overrides; this node has: {", ".join(self._infos)}')
        values = {}
        for name, info in self._infos.items():
            if name in overrides:
                ov = overrides[name]
                try:
                    check_value(info, _value(ov), schema)
                except ParamError as exc:
                    raise ParamError(f'{exc} (from the params file or -p override)') from None
            default = list(info.default) if info.type in (tuple, list) else info.default
            try:
                p = self.declare_parameter(name, default, descriptor(info))
            except Exception as exc:  # rclpy's own type/range refusals
                raise ParamError(f'{schema}.{name}: {exc}') from None
            values[name] = _value(p)
        if 'use_sim_time' not in overrides:
            # lockstep is the default: simulated time from the plant's /clock
            self.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, True)])
        self._values = values
        self.groups = build_groups(schema, values)
        self._pending: dict | None = None
        self.published: dict[str, int] = {}
        self.pub_applied = self.create_publisher(ParameterEvent, '~/applied_parameters', SAMPLE_QOS)
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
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

    def publish(self, publisher, msg) -> None:
        """Publish and count per topic (the counts go into /diagnostics as 'published <topic>').
        A failed publish (the middleware refusing) is logged and counted, never raised into the
        control loop."""
        name = publisher.topic_name
        try:
            publisher.publish(msg)
        except Exception as exc:  # noqa: BLE001 - rclpy raises RCLError subclasses here
            self.publish_errors = getattr(self, 'publish_errors', 0) + 1
            if self.publish_errors in (1, 10, 100) or self.publish_errors % 1000 == 0:
                self.get_logger().error(f'publishing on {name} failed ({self.publish_errors} so '
                                        f'far): {exc}')
            return
        self.published[name] = self.published.get(name, 0) + 1

    def published_counts(self) -> dict[str, int]:
        return {f'published {k}': v for k, v in sorted(self.published.items())}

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


class SampleSync:
    """Collects, per sample stamp, one message from each of ``keys``; calls ``on_complete(stamp_ns,
    {key: msg})`` once all have arrived. Samples are processed once: a repeated complete set for an
    already processed stamp is handed to ``on_repeat`` (the plant re-sends a sample when its answer is
    late, and the answer is then re-sent unchanged). Bounded: at most ``max_pending`` incomplete
    samples are kept, the oldest dropped and counted.

    A complete sample is skipped (and counted) when the first key (the LVDT) has already delivered
    a sample more than ``max_lag_ns`` newer: a loop that fell behind (real time, resumed after a
    stall) acts on recent measurements instead of working through a backlog of stale ones. In
    lockstep this never happens: the next sample only exists once this one is answered."""

    def __init__(self, keys: tuple[str, ...], on_complete: Callable, on_repeat: Callable,
                 max_pending: int = 200, max_lag_ns: int = 10_000_000):
        self.keys = keys
        self.on_complete = on_complete
        self.on_repeat = on_repeat
        self.max_pending = max_pending
        self.max_lag_ns = max_lag_ns
        self.pending: dict[int, dict[str, Any]] = {}
        self.last_done = -1
        self.newest = -1
        self.dropped = 0
        self.skipped = 0

    def add(self, key: str, stamp: int, msg) -> None:
        if key == self.keys[0]:
            self.newest = max(self.newest, stamp)
        if stamp <= self.last_done:
            if stamp == self.last_done:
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


def finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


def run_node(factory: Callable[[], Node], args=None) -> int:
    """demo_nodes_py-style main: init, spin until SIGINT or shutdown, clean up; exit 0 on SIGINT.

    A ParamError at construction (bad params file, unknown key) is reported on stderr, exit 1.
    """
    try:
        rclpy.init(args=args)
    except RuntimeError as exc:     # rcl refuses a malformed params file or bad --ros-args
        print(f'[FATAL] {exc}', file=sys.stderr)
        return 1
    node = None
    # EventsExecutor: ~5x less overhead per callback than the default SingleThreadedExecutor,
    # which is what bounds the lockstep rate. It is driven by spin_once: its spin() in Jazzy
    # ignores SIGINT and starves timers.
    executor = EventsExecutor()
    try:
        node = factory()
        executor.add_node(node)
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParamError as exc:
        print(f'[FATAL] {exc}', file=sys.stderr)
        return 1
    finally:
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
