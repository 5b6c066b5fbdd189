"""A recorded run as per-sample arrays, for the report and the regression.

Messages are decoded with rclpy's deserializer (the report and regression are ROS tools; the tests
check the files with an independent decoder). The file is streamed: memory grows with the number of
samples (a few floats each), not with the number of messages.
"""

from __future__ import annotations

import math
import warnings
from array import array
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core import topics
from ..core.timebase import sample_stamp_ns
from .mcapio import RecordingError, RunInfo, TruncatedRecording, metadata_json, read_messages

SAMPLE_TOPICS = tuple(t.path for t in topics.SAMPLE_TOPICS)
EVENT_TOPICS = (topics.DIAGNOSTICS.path,) + tuple(t.path for t in topics.APPLIED_PARAMETERS)
LVDT, CURRENT, VALVE, TRUTH = (t.path for t in (topics.LVDT, topics.CURRENT,
                                                topics.VALVE_COMMAND, topics.TRUTH))
FORCE_STATE, POSITION_STATE = topics.FORCE_STATE.path, topics.POSITION_STATE.path
REFERENCE, DESIRED_FORCE = topics.REFERENCE.path, topics.DESIRED_FORCE.path
PRESSURES = tuple(t.path for t in (topics.PRESSURE_B, topics.PRESSURE_T, topics.PRESSURE_S))


@dataclass
class RecordedRun:
    path: Path
    info: RunInfo
    series: dict[str, np.ndarray]
    parameters: dict[str, dict]           # node -> {name: value} when the run started
    parameters_final: dict[str, dict]
    run: dict                              # ehcascade_ros/run metadata
    diagnostics: dict[str, dict[str, str]]  # node -> last status values
    applied: list = field(default_factory=list)   # (stamp_ns, node, {name: value}) live changes
    force_state_names: list = field(default_factory=list)
    position_state_names: list = field(default_factory=list)

    def values(self, node: str) -> dict | None:
        """/node's parameters at the start that the package's schema declares (tuples for
        arrays), for the core's builders; None if the file has none of /node."""
        from ..core.config import node_infos
        if node not in self.parameters:
            return None
        names = node_infos(node)
        return {k: (tuple(v) if names[k].type is tuple else v)
                for k, v in self.parameters[node].items() if k in names}

    @property
    def label(self) -> str:
        r = self.run
        if r.get('scenario') or r.get('controller'):
            return f'{r.get("scenario", "")} {r.get("controller", "")}'.strip()
        return self.path.stem


#: Columns each per-sample topic fills, in message order.
COLUMNS = {
    LVDT: ('x_meas', 'v_meas'),
    PRESSURES[0]: ('p_b_abs',),
    PRESSURES[1]: ('p_t_abs',),
    PRESSURES[2]: ('p_supply',),
    DESIRED_FORCE: ('F_pd', 'dF_pd', 'accel_model'),
    CURRENT: ('current',),
    TRUTH: ('x_true', 'v_true'),       # a simulation's only
    VALVE: ('valve_command',),         # what reached the valve
}


class _Table:
    """Per-sample columns in compact arrays (8 bytes a value), rows by stamp in arrival order."""

    def __init__(self):
        self.row: dict[int, int] = {}
        self.cols: dict[str, array] = {}
        self.n = 0

    def set(self, stamp: int, names, values) -> None:
        i = self.row.get(stamp)
        if i is None:
            i = self.row[stamp] = self.n
            self.n += 1
            for c in self.cols.values():
                c.append(math.nan)
        for name, v in zip(names, values):
            c = self.cols.get(name)
            if c is None:
                c = self.cols[name] = array('d', [math.nan]) * self.n
            c[i] = v


def _decodable(topic: str, m, names: dict) -> None:
    """Raise IndexError or ValueError where a decoded message lacks what load_run reads of it."""
    if topic == LVDT:
        m.position[0]
    elif topic in (CURRENT, VALVE):
        m.effort[0]
    elif topic == TRUTH:
        m.position[0], m.velocity[0]
    elif topic == REFERENCE:
        for p in m.points:
            p.positions[0], p.velocities[0], p.accelerations[0], p.effort[0]
    elif topic in names and names[topic] and len(m.position) != len(names[topic]):
        raise ValueError(f'{len(m.position)} values for the {len(names[topic])} names '
                         f'of the first message')


def load_run(path, stop_ns: int | None = None, topics_only=None) -> RecordedRun:
    """Read a recording into per-sample arrays keyed by sample stamp (the /lvdt stamps). Streams
    the file; memory is a few dozen doubles a sample, never the messages. ``topics_only``: the
    per-sample topics to read (the others' columns absent; decoding is most of the time)."""
    from rclpy.parameter import parameter_value_to_python
    from rclpy.serialization import deserialize_message

    path = Path(path)
    info = RunInfo(path)
    table = _Table()
    lvdt_seen: set[int] = set()
    refs: dict[int, tuple] = {}
    diagnostics: dict[str, dict[str, str]] = {}
    applied = []
    classes = {}
    names = {FORCE_STATE: [], POSITION_STATE: []}
    undecodable: dict[str, list] = {}
    with warnings.catch_warnings():
        warnings.simplefilter('always', TruncatedRecording)   # ours only: not a third party's
        wanted = set(SAMPLE_TOPICS if topics_only is None else topics_only) | {LVDT}
        for rec in read_messages(path, info, wanted | set(EVENT_TOPICS)):
            if stop_ns is not None and rec.log_time > stop_ns:
                continue
            cls = classes.get(rec.type)
            if cls is None:
                cls = classes[rec.type] = topics.message_class(rec.type)
            try:
                m = deserialize_message(rec.data, cls)
                _decodable(rec.topic, m, names)
            except (RuntimeError, IndexError, ValueError) as exc:
                # a message that is not what its channel says (a damaged file, another tool's):
                # left out, counted, and said once per topic
                bad = undecodable.setdefault(rec.topic, [0, f'{type(exc).__name__}: {exc}'])
                bad[0] += 1
                continue
            t = rec.topic
            if t == EVENT_TOPICS[0]:
                for st in m.status:
                    diagnostics[st.name.lstrip('/')] = {kv.key: kv.value for kv in st.values}
                continue
            if t in EVENT_TOPICS[1:]:
                s = m.stamp.sec * 1_000_000_000 + m.stamp.nanosec
                applied.append((s, t.split('/')[1], {p.name: parameter_value_to_python(p.value)
                                                     for p in m.changed_parameters}))
                continue
            s = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            if t == LVDT:
                lvdt_seen.add(s)
                values = (m.position[0], m.velocity[0] if len(m.velocity) else math.nan)
            elif t in PRESSURES:
                values = (m.fluid_pressure,)
            elif t == REFERENCE:
                # every point is the reference at stamp + time_from_start: the separate graph
                # sends the sample's point and (command_delay > 0) the one d periods ahead, the
                # composed rig blocks of one point a sample
                for p in m.points:
                    d = p.time_from_start
                    refs[s + d.sec * 1_000_000_000 + d.nanosec] = (
                        p.positions[0], p.velocities[0], p.accelerations[0], p.effort[0])
                continue
            elif t == DESIRED_FORCE:
                values = (m.vector.x, m.vector.y, m.vector.z)
            elif t in (CURRENT, VALVE):
                values = (m.effort[0],)
            elif t == TRUTH:
                values = (m.position[0], m.velocity[0])
            else:
                if not names[t]:
                    names[t] = list(m.name)
                prefix = 'force.' if t == FORCE_STATE else 'position.'
                table.set(s, [prefix + n for n in names[t]], m.position)
                continue
            table.set(s, COLUMNS[t], values)
        for topic, (count, first) in sorted(undecodable.items()):
            info.truncated = True
            warnings.warn(TruncatedRecording(
                f'{path}: {count} {topic} message{"s" if count > 1 else ""} could not be decoded '
                f'({first[:160]}); left out'), stacklevel=2)
    if not lvdt_seen:
        raise RecordingError(f'{path}: no /lvdt samples recorded (not a run of this graph?)')
    # rows of the samples the plant published, in time order
    stamps = np.array(sorted(lvdt_seen), dtype=np.int64)
    rows = np.array([table.row[int(x)] for x in stamps], dtype=np.int64)
    nan = np.full(len(stamps), math.nan)
    series = dict(stamp_ns=stamps, t=(stamps - stamps[0]) / 1e9)
    for cols in COLUMNS.values():
        for c in cols:
            series[c] = np.frombuffer(table.cols[c], dtype=float)[rows] if c in table.cols else nan
    for c in table.cols:
        if c.startswith(('force.', 'position.')):
            series[c] = np.frombuffer(table.cols[c], dtype=float)[rows]
    md = info.metadata
    common = metadata_json(md.get('ehcascade_ros/parameters/position_loop', {}))
    try:    # metadata records carry no CRC: a damaged file can hold anything there
        horizon = sample_stamp_ns(int(common.get('command_delay', 0)),
                                  float(common.get('control_rate', 2000.0)))
    except (ValueError, TypeError, OverflowError, ZeroDivisionError) as exc:
        raise RecordingError(f'{path}: its recorded position_loop parameters are not valid '
                             f'(command_delay, control_rate: {exc})') from None
    none = (math.nan,) * 4
    for suffix, shift in (('', 0), ('_ahead', horizon)):
        cols = np.array([refs.get(int(x) + shift, none) for x in stamps], dtype=float).reshape(-1, 4)
        for i, c in enumerate(('x_d', 'v_d', 'a_d', 'j_d')):
            series[c + suffix] = cols[:, i]
    if PRESSURES[2] not in info.topics or 'p_supply' not in table.cols:
        del series['p_supply']                      # no supply transducer: the ideal supply
    series['F_p'] = series.get('force.pressure_force', nan)
    series['S'] = series.get('force.sliding_surface', nan)
    fs, ps = names[FORCE_STATE], names[POSITION_STATE]
    params = {k.split('/', 2)[2]: metadata_json(v) for k, v in md.items()
              if k.startswith('ehcascade_ros/parameters/')}
    final = {k.split('/', 2)[2]: metadata_json(v) for k, v in md.items()
             if k.startswith('ehcascade_ros/parameters_final/')}
    run = metadata_json(md.get('ehcascade_ros/run', {}))
    return RecordedRun(path, info, series, params, final, run, diagnostics, sorted(applied),
                       fs, ps)
