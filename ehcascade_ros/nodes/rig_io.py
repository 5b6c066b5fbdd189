"""The composed rig's publishing process (``python -m ehcascade_ros.nodes.rig_io RING_FILE --
ROS_ARGS``, started by ``rig``): reads the rows the control cycle writes into a ring in shared
memory, encodes each per-sample message once into CDR (:mod:`..recording.cdr`), publishes it
(node ``/rig_publisher``) and hands the same bytes to its recorder (``rig --record``). The row's
fields: :data:`FIELDS`; why a process, and the ring: doc/realtime.md.
"""

from __future__ import annotations

import signal

_EARLY_SIGINT = [False]


def _early_sigint(signum, frame):
    _EARLY_SIGINT[0] = True


if __name__ == '__main__':
    # the rig's Ctrl-C (to its process group) may come while this process still imports: no
    # KeyboardInterrupt traceback, the SIGINT counts once the node's handler is in place
    signal.signal(signal.SIGINT, _early_sigint)

import json
import mmap
import os
import sys
import time
from collections import namedtuple

import numpy as np

#: a row's fields (one row a sample, in this order), each with where the rig's cycle takes it: the readings (the cycle's read,
#: Measurement), the simulated truth at them, what the valve got (the write), the reference
#: (RefSample), the position loop's output (core.position_loop) and the force loop's
#: (core.force_loop; NaN in the PIDF graph). The cycle builds rows from these, rig_io reads
#: them by these names: written once
SENSOR_FIELDS = (('position', 'position'), ('velocity', 'velocity'), ('p_b_abs', 'p_b_abs'),
                 ('p_t_abs', 'p_t_abs'), ('p_s_abs', 'p_s_abs'))
TRUTH_FIELDS = ('true_position', 'true_velocity')
VALVE_FIELD = 'valve_command'
REFERENCE_FIELDS = (('x_d', 'x'), ('v_d', 'v'), ('a_d', 'a'), ('j_d', 'j'))
POSITION_FIELDS = (('F_pd', 'F_pd'), ('dF_pd', 'dF_pd'), ('accel', 'accel'),
                   ('position_error', 'error'), ('loop_velocity', 'velocity'), ('F_f', 'F_f'),
                   ('pidf_integral', 'pidf_integral'), ('pidf_dp_term', 'pidf_dp_term'),
                   ('x_pred', 'x_pred'), ('v_pred', 'v_pred'), ('pidf_current', 'current'),
                   ('friction_scale', 'friction_scale'), ('force_loop_accel', 'force_loop_accel'),
                   ('position_estimate', 'position'), ('accel_ahead', 'accel_ahead'))
#: (force_velocity: the position loop's velocity estimate the force loop used)
FORCE_FIELDS = (('current', 'current'), ('S', 'S'), ('e_F', 'e_F'),
                ('F_p_measured', 'F_p_measured'), ('i_eq', 'i_eq'), ('i_sw', 'i_sw'),
                ('f_F', 'f_F'), ('g_F', 'g_F'), ('force_velocity', None), ('F_p', 'F_p'),
                ('i_valve', 'i_valve'), ('valve_gain_scale', 'valve_gain_scale'))
FIELDS = (tuple(n for n, _ in SENSOR_FIELDS) + TRUTH_FIELDS + (VALVE_FIELD,)
          + tuple(n for n, _ in REFERENCE_FIELDS) + tuple(n for n, _ in POSITION_FIELDS)
          + tuple(n for n, _ in FORCE_FIELDS))
#: a field's place in a row
AT = {name: i for i, name in enumerate(FIELDS)}
#: a row by its fields' names (rig_io's side: what it publishes and records)
Row = namedtuple('Row', FIELDS)
N_FIELDS = len(FIELDS)
W, R, FINISHED, CAP, NF, _RESERVED, READY = range(7)


class Ring:
    """A single-writer, single-reader ring of sample rows in a file mapped by both processes."""

    def __init__(self, path: str, capacity: int | None = None):
        self.path = path
        if capacity is not None:             # the writer creates it
            size = 8 * (8 + 2 * capacity + capacity * N_FIELDS)
            with open(path, 'wb') as fh:
                fh.truncate(size)
        self._fh = open(path, 'r+b')
        self._mm = mmap.mmap(self._fh.fileno(), 0)
        self.header = np.frombuffer(self._mm, dtype='<i8', count=8)
        if capacity is not None:
            self.header[CAP], self.header[NF] = capacity, N_FIELDS
        cap = int(self.header[CAP])
        if int(self.header[NF]) != N_FIELDS:
            raise RuntimeError(f'{path}: ring rows have {self.header[NF]} fields, expected '
                               f'{N_FIELDS} (rig and rig_io from different versions?)')
        self.capacity = cap
        self.stamps = np.frombuffer(self._mm, dtype='<i8', count=cap, offset=64)
        self.ks = np.frombuffer(self._mm, dtype='<i8', count=cap, offset=64 + 8 * cap)
        self.rows = np.frombuffer(self._mm, dtype='<f8', count=cap * N_FIELDS,
                                  offset=64 + 16 * cap).reshape(cap, N_FIELDS)

    # --- the writer (the control cycle) -----------------------------------------------------------
    def backlog(self) -> int:
        return int(self.header[W] - self.header[R])

    def push(self, stamp: int, k: int, row) -> bool:
        """Append a row; False (and nothing written) if the ring is full."""
        h = self.header
        w = int(h[W])
        if w - int(h[R]) >= self.capacity:
            return False
        i = w % self.capacity
        self.stamps[i] = stamp
        self.ks[i] = k
        self.rows[i] = row
        h[W] = w + 1          # published after the row (x86 stores are ordered; numpy writes)
        return True

    def finish(self) -> None:
        self.header[FINISHED] = 1

    # --- the reader (this process) ------------------------------------------------------------------
    def take(self, limit: int):
        """Up to ``limit`` rows as (stamp, k, list of floats), oldest first."""
        h = self.header
        r, w = int(h[R]), int(h[W])
        n = min(w - r, limit)
        out = []
        for j in range(r, r + n):
            i = j % self.capacity
            out.append((int(self.stamps[i]), int(self.ks[i]), self.rows[i].tolist()))
        h[R] = r + n
        return out

    @property
    def reader_ready(self) -> bool:
        return bool(self.header[READY])

    @property
    def finished(self) -> bool:
        return bool(self.header[FINISHED])

    def close(self) -> None:
        for a in ('header', 'stamps', 'ks', 'rows'):
            setattr(self, a, None)
        try:
            self._mm.close()
        except BufferError:
            pass
        self._fh.close()


REFERENCE_BLOCK = 20       # samples per /reference message (10 ms at 2 kHz)


class RowPublisher:
    """Rows to messages: each encoded once into CDR, published as bytes when the topic has a
    subscriber on DDS (the topics are volatile: DDS drops what nobody takes), recorded as the same
    bytes."""

    def __init__(self, node, cfg: dict, recorder=None):
        from ..core import topics as T
        from ..recording import cdr
        from . import common as c
        from .force_loop import STATE_FIELDS as FS
        from .position_loop import STATE_FIELDS as PS
        self.node, self.cfg, self.recorder, self.cdr = node, cfg, recorder, cdr
        self.cascade = cfg['cascade']
        self.ideal_velocity = cfg['ideal_velocity']
        self.var = cfg['pressure_variance']
        self.supply = cfg['supply_sensor']
        self.clock_every = cfg['clock_every']
        def pub(topic):
            return c.publisher(node, topic)
        self.p_lvdt = pub(T.LVDT)
        self.p_pb = pub(T.PRESSURE_B)
        self.p_pt = pub(T.PRESSURE_T)
        self.p_ps = pub(T.PRESSURE_S) if self.supply else None
        self.p_truth = pub(T.TRUTH)
        self.p_valve = pub(T.VALVE_COMMAND)
        self.p_clock = pub(T.CLOCK) if self.clock_every else None
        self.p_ref = pub(T.REFERENCE)
        self.p_fd = pub(T.DESIRED_FORCE) if self.cascade else None
        self.p_cmd = pub(T.CURRENT)
        self.p_fs = pub(T.FORCE_STATE) if self.cascade else None
        self.p_pos = pub(T.POSITION_STATE)
        self.p_diag = pub(T.DIAGNOSTICS)
        self.writers = [w for w in (self.p_lvdt, self.p_pb, self.p_pt, self.p_ps, self.p_truth,
                                    self.p_valve,
                                    self.p_clock,
                                    self.p_ref, self.p_fd, self.p_cmd, self.p_fs, self.p_pos)
                        if w is not None]
        self.e_lvdt = cdr.joint_state('piston', ['piston'], 1, int(self.ideal_velocity), 0)
        self.e_pb = cdr.fluid_pressure('bottom_chamber')
        self.e_pt = cdr.fluid_pressure('top_chamber')
        self.e_ps = cdr.fluid_pressure('supply_port')
        self.e_truth = cdr.joint_state('piston', ['piston'], 1, 1, 0)
        self.e_cmd = cdr.joint_state('', ['servovalve'], 0, 0, 1)
        self.e_valve = cdr.joint_state('servovalve', ['servovalve'], 0, 0, 1)
        self.e_fd = cdr.vector3_stamped('piston')
        self.e_fs = cdr.joint_state('', [n for n, _ in FS], len(FS), 0, 0)
        self.e_pos = cdr.joint_state('', [n for n, _ in PS], len(PS), 0, 0)
        self.e_ref = cdr.joint_trajectory('', 'piston', REFERENCE_BLOCK)
        self.e_clock = cdr.clock()
        self.block: list = []
        self.block_stamp = 0
        self.published: dict[str, int] = {}
        self.topics = {}            # publisher -> [topic name, has a DDS subscriber]
        self._checked = 0.0
        self.errors = 0

    def _send(self, pub, data: bytes, stamp: int) -> None:
        t = self.topics.get(pub)
        if t is None:
            t = self.topics[pub] = [pub.topic_name, self.live and pub.get_subscription_count() > 0]
        if t[1] and self.live:
            try:
                pub.publish(data)
            except Exception as exc:  # noqa: BLE001 - rclpy raises RCLError subclasses
                from .common import worth_logging
                self.errors += 1
                if worth_logging(self.errors):
                    self.node.get_logger().error(f'publishing on {t[0]} failed '
                                                 f'({self.errors} so far): {exc}')
                return
        self.published[t[0]] = self.published.get(t[0], 0) + 1
        if self.recorder is not None:
            self.recorder.record(t[0], data, stamp)

    @property
    def live(self) -> bool:
        """DDS is up (after SIGINT the context is gone: the rows are still recorded)."""
        from .common import running
        return running()

    def refresh_subscribers(self) -> None:
        """Which topics have a subscriber on DDS (an echo, a viewer): asked every 0.1 s."""
        now = time.monotonic()
        if now - self._checked > 0.1 and self.live:
            self._checked = now
            for pub, t in self.topics.items():
                t[1] = pub.get_subscription_count() > 0

    def flush_reference(self) -> None:
        """The reference block so far (at the end of the run, a shorter one)."""
        if not self.block:
            return
        sec, nsec = divmod(self.block_stamp, 1_000_000_000)
        enc = self.e_ref if len(self.block) == REFERENCE_BLOCK else \
            self.cdr.joint_trajectory('', 'piston', len(self.block))
        self._send(self.p_ref, enc.encode(sec, nsec, *[v for pt in self.block for v in pt]),
                   self.block_stamp)
        self.block = []

    def row(self, stamp: int, k: int, r: list) -> None:
        f = Row._make(r)
        x, v, valve, err, cur = f.position, f.velocity, f.valve_command, f.position_error, f.current
        sec, nsec = divmod(stamp, 1_000_000_000)
        send = self._send
        if self.ideal_velocity:
            send(self.p_lvdt, self.e_lvdt.encode(sec, nsec, x, v), stamp)
        else:
            send(self.p_lvdt, self.e_lvdt.encode(sec, nsec, x), stamp)
        send(self.p_pb, self.e_pb.encode(sec, nsec, f.p_b_abs, self.var), stamp)
        send(self.p_pt, self.e_pt.encode(sec, nsec, f.p_t_abs, self.var), stamp)
        if self.p_ps is not None:
            send(self.p_ps, self.e_ps.encode(sec, nsec, f.p_s_abs, self.var), stamp)
        if f.true_position == f.true_position:   # (NaN: the hardware has no truth, a real rig)
            send(self.p_truth, self.e_truth.encode(sec, nsec, f.true_position, f.true_velocity),
                 stamp)
        send(self.p_valve, self.e_valve.encode(sec, nsec, valve), stamp)
        if self.clock_every and k % self.clock_every == 0:
            send(self.p_clock, self.e_clock.encode(sec, nsec), stamp)
        if not self.block:
            self.block_stamp = stamp
        osec, onsec = divmod(stamp - self.block_stamp, 1_000_000_000)
        self.block.append((f.x_d, f.v_d, f.a_d, f.j_d, osec, onsec))
        if len(self.block) >= REFERENCE_BLOCK:
            self.flush_reference()
        if err != err:
            return          # a tick the rig skipped (no controller computed it): sensors only
        if self.cascade:
            send(self.p_fd, self.e_fd.encode(sec, nsec, f.F_pd, f.dF_pd, f.force_loop_accel), stamp)
            send(self.p_cmd, self.e_cmd.encode(sec, nsec, cur), stamp)
            send(self.p_fs, self.e_fs.encode(sec, nsec, f.S, f.e_F, f.F_p_measured, f.i_eq,
                                             f.i_sw, f.f_F, f.g_F, cur, f.force_velocity, f.F_p,
                                             f.i_valve, f.valve_gain_scale), stamp)
        else:
            send(self.p_cmd, self.e_cmd.encode(sec, nsec, f.pidf_current), stamp)
        send(self.p_pos, self.e_pos.encode(sec, nsec, err, f.loop_velocity, f.accel, f.F_f,
                                           f.pidf_integral, f.pidf_dp_term, f.x_pred, f.v_pred,
                                           f.friction_scale, f.position_estimate, f.accel_ahead),
             stamp)


def main(argv=None) -> int:
    """rig_io RING_FILE CONFIG_JSON --ros-args ...: publish (and with ``record`` in the config,
    record) the ring's rows."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from ..core.spec import ParamError
    from .common import DIAGNOSTICS_PERIOD, _on_sigint, running, use_dds_profile
    argv = sys.argv if argv is None else argv
    ring_path, cfg = argv[1], json.loads(argv[2])
    record = cfg.get('record')
    signal.signal(signal.SIGINT, _on_sigint)
    if _EARLY_SIGINT[0]:
        _on_sigint(signal.SIGINT, None)
    use_dds_profile()
    rclpy.init(args=argv)
    ring = Ring(ring_path)
    executor = EventsExecutor()
    node = Node('rig_publisher')
    executor.add_node(node)
    recorder = None
    code = 0
    try:
        if record:
            from .recorder import RecorderNode
            recorder = RecorderNode(parameter_overrides=[Parameter('output', value=record)],
                                    composed=True)
            from ..core import topics
            recorder.expected_nodes = topics.NODES_CASCADE if cfg['cascade'] else \
                topics.NODES_PIDF
            executor.add_node(recorder)
        pub = RowPublisher(node, cfg, recorder)
        ring.header[READY] = 1         # the rig starts its cycle once this is set
        parent = os.getppid()
        next_report = 0.0
        while True:
            rows = ring.take(400)
            for stamp, k, r in rows:
                pub.row(stamp, k, r)
            if recorder is not None:
                while recorder.outbox:
                    p, msg = recorder.outbox.popleft()
                    recorder.publish_now(p, msg)
            pub.refresh_subscribers()
            if running() and time.monotonic() >= next_report:
                # once a second of wall time, as every separate node: what it published and the
                # subscriptions each writer has matched (an outside subscriber that must hear the
                # run waits for its writer's count before it calls ~/start: matching is pairwise)
                next_report = time.monotonic() + DIAGNOSTICS_PERIOD
                _publish_counts(node, pub, 'publishing')
            if not rows:
                if ring.finished or os.getppid() != parent:
                    break
                if running():
                    executor.spin_once(timeout_sec=0.002)
                else:
                    time.sleep(0.002)     # SIGINT: record what the rig still hands over
        pub.flush_reference()
        if running():
            _publish_counts(node, pub, 'run complete')
            node.get_logger().info(f'published {sum(pub.published.values())} messages'
                                   + (f', {pub.errors} failed' if pub.errors else ''))
            if recorder is not None:
                _final_words(executor, recorder)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParamError as exc:
        print(f'[FATAL] {exc}', file=sys.stderr)
        code = 1
    finally:
        if recorder is not None:
            recorder.close()
        executor.shutdown()
        ring.close()
        rclpy.try_shutdown()
    return code


def _publish_counts(node, pub: RowPublisher, message: str) -> None:
    """/diagnostics of this process: what it published per topic ('published <topic>', as every
    node of the graph reports it) and the subscriptions each of its writers has matched
    ('subscribers <topic>', its own view of discovery)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    st = DiagnosticStatus(level=DiagnosticStatus.ERROR if pub.errors else DiagnosticStatus.OK,
                          name=node.get_fully_qualified_name(), message=message,
                          hardware_id='ehcascade_ros')
    st.values = [KeyValue(key=f'published {k}', value=str(v)) for k, v in sorted(pub.published.items())]
    st.values.append(KeyValue(key='publish_errors', value=str(pub.errors)))
    st.values += [KeyValue(key=f'subscribers {w.topic_name}', value=str(w.get_subscription_count()))
                  for w in pub.writers]
    arr = DiagnosticArray(status=[st])
    arr.header.stamp = node.get_clock().now().to_msg()
    pub.p_diag.publish(arr)


def _final_words(executor, recorder) -> None:
    """The graph's final /diagnostics (answers to /scenario_complete) and parameters: spin until
    the recorder has read every node's final parameters and nothing has reached it for 0.2 s (at
    most 3 s)."""
    from .common import running
    last, quiet_since, t_end = -1, time.monotonic(), time.monotonic() + 3.0
    while running() and time.monotonic() < t_end:
        executor.spin_once(timeout_sec=0.01)
        while recorder.outbox:
            p, msg = recorder.outbox.popleft()
            recorder.publish_now(p, msg)
        total = sum(recorder.received.values())
        if total != last:
            last, quiet_since = total, time.monotonic()
        elif recorder.final_parameters_done() and time.monotonic() - quiet_since > 0.2:
            break


if __name__ == '__main__':
    raise SystemExit(main())
