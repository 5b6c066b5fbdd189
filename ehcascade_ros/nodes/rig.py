"""``rig``: the whole graph (plant, reference, position loop, force loop, and the recorder with
``--record``) composed in one process on one executor, as in ros2/examples ``composed.py``. Runs the
scenario its params files describe and exits 0 when the plant reports completion (or on SIGINT).
``--ros-args`` apply to every node, and params-file sections address each node by its name.

    rig [--record FILE.mcap] --ros-args --params-file ...
"""

from __future__ import annotations

import argparse
import sys

import rclpy
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from .common import run_nodes
from .force_loop import ForceLoopNode
from .plant import PlantNode
from .position_loop import PositionLoopNode
from .reference import ReferenceNode


def build_nodes(record: str | None = None):
    """The graph's nodes, recorder first (the file is opened, or refused, before anything runs),
    plant last (it starts publishing once the others are matched)."""
    nodes = []
    if record:
        from .recorder import RecorderNode     # needs the mcap package; only when recording
        nodes.append(RecorderNode(parameter_overrides=[Parameter('output', value=record)]))
    nodes += [ReferenceNode(), PositionLoopNode()]
    if nodes[-1].cascade:
        nodes.append(ForceLoopNode())
    nodes.append(PlantNode(parameter_overrides=[Parameter('wait_for_recorder', value=bool(record))]))
    return nodes


def main(args=None) -> int:
    argv = sys.argv if args is None else args
    ap = argparse.ArgumentParser(prog='rig', description=__doc__.splitlines()[0])
    ap.add_argument('--record', metavar='FILE.mcap', help='record the run to this MCAP file')
    opts = ap.parse_args(remove_ros_args(argv)[1:])

    def until_complete(nodes, executor):
        plant = nodes[-1]
        while rclpy.ok() and not plant.completed:
            executor.spin_once(timeout_sec=0.1)
        for _ in range(5):      # let the last answers and diagnostics go out
            executor.spin_once(timeout_sec=0.01)

    return run_nodes(lambda: build_nodes(opts.record), argv, until_complete)


if __name__ == '__main__':
    raise SystemExit(main())
