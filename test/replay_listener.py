"""A subscriber in its own process for the replay tests: subscribes to the JointState topics given
on the command line (reliable, keep-last 1000, as the samples are published), prints a line
``count <n>`` on stdout when its total has changed (at most every 0.1 s; the last one always), and on SIGINT prints one
JSON line ``{"<topic>": [stamp_ns, ...], ...}`` with every stamp received, in arrival order, then
exits 0."""

import json
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ehcascade_ros.nodes.common import SAMPLE_QOS


def main() -> int:
    rclpy.init()
    node = Node('replay_listener')
    got = {t: [] for t in sys.argv[1:]}
    for t in got:
        node.create_subscription(JointState, t, lambda m, t=t: got[t].append(
            m.header.stamp.sec * 10**9 + m.header.stamp.nanosec), SAMPLE_QOS)
    ex = EventsExecutor()          # the fast one: a Python callback per message keeps up
    ex.add_node(node)
    print('ready', flush=True)
    shown, last = -1, 0.0
    try:
        while rclpy.ok():
            ex.spin_once(timeout_sec=0.1)
            n = sum(len(v) for v in got.values())
            if n != shown and time.monotonic() - last >= 0.1:    # at most ten lines a second
                print(f'count {n}', flush=True)
                shown, last = n, time.monotonic()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    print(json.dumps(got), flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
