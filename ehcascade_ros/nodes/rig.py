"""``rig``: the whole graph (plant, reference, position loop, force loop, and the recorder with
``--record``) composed in one process on one executor, as in ros2/examples ``composed.py``. Runs the
scenario its params files describe and exits 0 when the plant reports completion (or on SIGINT).
``--ros-args`` apply to every node, and params-file sections address each node by its name.

The nodes hand each other the per-sample messages in-process (a LocalBus, like rclcpp's
intra-process communication) and publish them on DDS as well, for anything outside the process
that subscribes; ``--no-intra-process`` sends everything through DDS instead, as the separate
nodes do (slower; for comparison, or to let an outside node publish into the rig's topics).

    rig [--record FILE.mcap] [--no-intra-process] --ros-args --params-file ...
"""

from __future__ import annotations

import argparse
import sys
import time

from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from .common import LocalBus, run_nodes, running
from .force_loop import ForceLoopNode
from .plant import PlantNode
from .position_loop import PositionLoopNode
from .reference import ReferenceNode


def build_nodes(record: str | None = None, bus: LocalBus | None = None):
    """The graph's nodes, recorder first (the file is opened, or refused, before anything runs),
    plant last (it starts publishing once the others are matched); all on ``bus`` if given."""
    nodes = []
    if record:
        from .recorder import RecorderNode     # needs the mcap package; only when recording
        nodes.append(RecorderNode(parameter_overrides=[Parameter('output', value=record)],
                                  local_bus=bus))
    nodes += [ReferenceNode(local_bus=bus), PositionLoopNode(local_bus=bus)]
    if nodes[-1].cascade:
        nodes.append(ForceLoopNode(local_bus=bus))
    nodes.append(PlantNode(parameter_overrides=[Parameter('wait_for_recorder', value=bool(record))],
                           local_bus=bus))
    if bus is not None:
        bus.attach(nodes[-1])
        if record:
            bus.hold = RecorderBacklog(bus, nodes[0])
    return nodes


class RecorderBacklog:
    """True while the recorder is more than ``limit`` messages behind what the composed nodes
    published on DDS on its topics, so the in-process chain waits and the executor serves the
    recorder's DDS subscriptions: the chain alone outruns an executor that takes one event at a
    time, and the recorder's keep-last histories would overflow (before this hold and the final
    flush below: 121 of 400 samples recorded). A backlog that stops shrinking for ``patience`` s (messages DDS never delivered) is
    written off, and the recorder's counts show the loss."""

    def __init__(self, bus: LocalBus, recorder, limit: int = 64, patience: float = 0.2):
        self.bus, self.recorder, self.limit, self.patience = bus, recorder, limit, patience
        self.written_off = 0
        self._best = None
        self._since = 0.0

    def backlog(self) -> int:
        sent, got = self.bus.sent_on_dds, self.recorder.received
        return sum(sent[t] - n for t, n in got.items() if t in sent) - self.written_off

    def __call__(self) -> bool:
        backlog = self.backlog()
        if backlog < self.limit:
            self._best = None
            return False
        now = time.monotonic()
        if self._best is None or backlog < self._best:
            self._best, self._since = backlog, now
        elif now - self._since > self.patience:
            self.written_off += backlog
            self._best = None
            return False
        return True


def main(args=None) -> int:
    argv = sys.argv if args is None else args
    ap = argparse.ArgumentParser(prog='rig', description=__doc__.splitlines()[0])
    ap.add_argument('--record', metavar='FILE.mcap', help='record the run to this MCAP file')
    ap.add_argument('--intra-process', action=argparse.BooleanOptionalAction, default=True,
                    help='pass per-sample messages between the nodes in-process (default), or '
                         'only through DDS')
    opts = ap.parse_args(remove_ros_args(argv)[1:])
    bus = LocalBus() if opts.intra_process else None

    def until_complete(nodes, executor):
        plant = nodes[-1]
        while running() and not plant.completed:
            executor.spin_once(timeout_sec=0.1)
        if not plant.completed:
            return              # SIGINT: the context is shut down, nothing more can go out
        if bus is not None:     # the last answers, to the nodes and to the recorder
            while bus.queue:
                bus.run_pending(len(bus.queue))
            deadline = time.monotonic() + 2.0
            while bus.hold is not None and bus.hold.backlog() > 0 and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.01)
        # the nodes' final /diagnostics answer the latched /scenario_complete, a few events each:
        # spin until nothing has reached the recorder for 0.1 s (at most 1 s; 0.1 s without one)
        recorder = nodes[0] if opts.record else None
        last, quiet_since, t_end = -1, time.monotonic(), time.monotonic() + 1.0
        while time.monotonic() - quiet_since < 0.1 and time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.01)
            total = sum(recorder.received.values()) if recorder is not None else 0
            if total != last:
                last, quiet_since = total, time.monotonic()
        if bus is not None:
            if bus.dropped:
                plant.get_logger().warn(f'in-process queue overflowed: {bus.dropped} '
                                        f'deliveries lost')

    return run_nodes(lambda: build_nodes(opts.record, bus), argv, until_complete)


if __name__ == '__main__':
    raise SystemExit(main())
