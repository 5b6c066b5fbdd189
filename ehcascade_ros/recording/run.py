"""A recorded run as per-sample arrays, for the report and the regression.

Messages are decoded with rclpy's deserializer (the report and regression are ROS tools; the tests
check the files with an independent decoder). The file is streamed: memory grows with the number of
samples (a few floats each), not with the number of messages.
"""

from __future__ import annotations

import importlib
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.timebase import stamp_seconds
from .mcapio import RecordingError, RunInfo, metadata_json, read_messages

SAMPLE_TOPICS = ('/lvdt', '/pressure/bottom', '/pressure/top', '/reference', '/desired_force',
                 '/servovalve_current', '/force_loop/state', '/position_loop/state')
EVENT_TOPICS = ('/diagnostics', '/plant/applied_parameters', '/reference/applied_parameters',
                '/position_loop/applied_parameters', '/force_loop/applied_parameters')


def _cls(type_name: str):
    pkg, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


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

    @property
    def label(self) -> str:
        r = self.run
        if r.get('scenario') or r.get('controller'):
            return f'{r.get("scenario", "")} {r.get("controller", "")}'.strip()
        return self.path.stem


def load_run(path, stop_ns: int | None = None) -> RecordedRun:
    """Read a recording into per-sample arrays keyed by sample stamp (the /lvdt stamps)."""
    from rclpy.parameter import parameter_value_to_python
    from rclpy.serialization import deserialize_message

    path = Path(path)
    info = RunInfo(path)
    rows: dict[str, dict[int, tuple]] = {t: {} for t in SAMPLE_TOPICS}
    diagnostics: dict[str, dict[str, str]] = {}
    applied = []
    classes = {}
    names = {'/force_loop/state': [], '/position_loop/state': []}
    with warnings.catch_warnings():
        warnings.simplefilter('always')
        for rec in read_messages(path, info, set(SAMPLE_TOPICS) | set(EVENT_TOPICS)):
            if stop_ns is not None and rec.log_time > stop_ns:
                continue
            cls = classes.get(rec.type)
            if cls is None:
                cls = classes[rec.type] = _cls(rec.type)
            m = deserialize_message(rec.data, cls)
            t = rec.topic
            if t == '/diagnostics':
                for st in m.status:
                    diagnostics[st.name.lstrip('/')] = {kv.key: kv.value for kv in st.values}
                continue
            if t.endswith('/applied_parameters'):
                s = m.stamp.sec * 1_000_000_000 + m.stamp.nanosec
                applied.append((s, t.split('/')[1], {p.name: parameter_value_to_python(p.value)
                                                     for p in m.changed_parameters}))
                continue
            s = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            if t == '/lvdt':
                v = m.velocity[0] if len(m.velocity) else math.nan
                rows[t][s] = (m.position[0], v)
            elif t.startswith('/pressure/'):
                rows[t][s] = (m.fluid_pressure,)
            elif t == '/reference':
                p = m.points[0]
                rows[t][s] = (p.positions[0], p.velocities[0], p.accelerations[0], p.effort[0])
            elif t == '/desired_force':
                rows[t][s] = (m.vector.x, m.vector.y, m.vector.z)
            elif t == '/servovalve_current':
                rows[t][s] = (m.effort[0],)
            else:
                if not names[t]:
                    names[t] = list(m.name)
                rows[t][s] = tuple(m.position)
    if not rows['/lvdt']:
        raise RecordingError(f'{path}: no /lvdt samples recorded (not a run of this graph?)')
    stamps = sorted(rows['/lvdt'])
    nan = math.nan

    def col(topic, i, width=1):
        d = rows[topic]
        return np.array([d[s][i] if s in d else nan for s in stamps], dtype=float)

    fs, ps = names['/force_loop/state'], names['/position_loop/state']
    series = dict(stamp_ns=np.array(stamps, dtype=np.int64),
                  t=np.array([stamp_seconds(s - stamps[0]) for s in stamps]),
                  x_meas=col('/lvdt', 0), v_meas=col('/lvdt', 1),
                  p_b_abs=col('/pressure/bottom', 0), p_t_abs=col('/pressure/top', 0),
                  x_d=col('/reference', 0), v_d=col('/reference', 1), a_d=col('/reference', 2),
                  j_d=col('/reference', 3), F_pd=col('/desired_force', 0),
                  dF_pd=col('/desired_force', 1), F_f=col('/desired_force', 2),
                  current=col('/servovalve_current', 0))
    for i, n in enumerate(fs):
        series[f'force.{n}'] = col('/force_loop/state', i)
    for i, n in enumerate(ps):
        series[f'position.{n}'] = col('/position_loop/state', i)
    series['F_p'] = series.get('force.pressure_force', np.full(len(stamps), nan))
    series['S'] = series.get('force.sliding_surface', np.full(len(stamps), nan))
    md = info.metadata
    params = {k.split('/', 2)[2]: metadata_json(v) for k, v in md.items()
              if k.startswith('ehcascade_ros/parameters/')}
    final = {k.split('/', 2)[2]: metadata_json(v) for k, v in md.items()
             if k.startswith('ehcascade_ros/parameters_final/')}
    run = metadata_json(md.get('ehcascade_ros/run', {}))
    return RecordedRun(path, info, series, params, final, run, diagnostics, sorted(applied),
                       fs, ps)
