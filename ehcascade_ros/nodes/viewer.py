"""``viewer``: serves the running graph's topics to Foxglove over the Foxglove WebSocket protocol
(``foxglove-sdk``), the role foxglove_bridge plays in a full Jazzy install, for users of the venv:

    viewer [--ros-args -p port:=8765 -p host:=127.0.0.1 -p "topics:=['/lvdt','/servovalve_current']"]

then in Foxglove *Open connection* > *Foxglove WebSocket* ``ws://localhost:8765`` (layout
``config/foxglove/ehcascade.json``). CDR passthrough with the recorder's schemas and time base;
topics found as they appear; a client that cannot keep up loses the oldest, never blocking this
node. The manual: doc/recording.md (Views).
"""

from __future__ import annotations


from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy

from ..core import topics
from ..core.config import RUN_CLOCK_TOPICS, ViewerParams
from ..core.spec import ParamError
from ..recording import msgdefs
from ..recording.mcapio import stamp_of
from .common import DIAG_QOS, LATCHED_QOS, SAMPLE_QOS, ParamNode, run_node


class ViewerNode(ParamNode):

    def __init__(self, **kwargs):
        super().__init__('viewer', **kwargs)
        import foxglove
        p = self.groups[ViewerParams]
        self._foxglove = foxglove
        try:
            self.server = foxglove.start_server(name='ehcascade_ros viewer', host=p.host,
                                                port=p.port)
        except Exception as exc:  # noqa: BLE001 - the sdk raises its own error types
            raise ParamError(f'viewer: cannot serve on {p.host}:{p.port}: {exc}') from None
        self.channels: dict[str, object] = {}
        self.subs: dict[str, object] = {}
        self.forwarded: dict[str, int] = {}
        self.unsent: dict[str, int] = {}      # received while no client subscribed
        self._discover()
        # on the wall clock: with use_sim_time (the default, lockstep) a node timer waits for
        # /clock, so a viewer started before the run, or beside a real-time graph (no /clock),
        # never found the topics that came up after it
        self.create_timer(p.discovery_period, self._discover,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f'serving the graph to Foxglove on '
                               f'ws://{p.host}:{self.server.port}')

    def _discover(self) -> None:
        wanted = self.groups[ViewerParams].topics
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subs or not types or (wanted != ['*'] and topic not in wanted):
                continue
            self._serve(topic, types[0])

    def _serve(self, topic: str, type_name: str) -> None:
        try:
            cls = topics.message_class(type_name)
            text = msgdefs.definition(type_name)
        except (ImportError, AttributeError, ValueError, msgdefs.DefinitionNotFound):
            self.get_logger().warn(f'cannot serve {topic}: type {type_name} is not installed')
            self.subs[topic] = None
            return
        fg = self._foxglove
        channel = fg.Channel(topic, message_encoding='cdr',
                             schema=fg.Schema(name=type_name, encoding='ros2msg',
                                              data=text.encode()))
        offered = self.get_publishers_info_by_topic(topic)
        if offered and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                           for i in offered):
            qos = LATCHED_QOS
        elif topics.qos_kind(topic) == 'status':
            qos = DIAG_QOS
        else:
            qos = SAMPLE_QOS
        at_stamp = topic in RUN_CLOCK_TOPICS and msgdefs.stamp_first(type_name)
        self.forwarded[topic] = 0

        def cb(data, topic=topic, channel=channel, at_stamp=at_stamp):
            if not channel.has_sinks():
                self.unsent[topic] = self.unsent.get(topic, 0) + 1
                return
            t = stamp_of(data) if at_stamp else self.get_clock().now().nanoseconds
            channel.log(data, log_time=t)
            if not self.forwarded[topic]:
                self.get_logger().info(f'a client subscribed to {topic}: forwarding')
            self.forwarded[topic] += 1
        self.channels[topic] = channel
        self.subs[topic] = self.create_subscription(cls, topic, cb, qos, raw=True)
        self.get_logger().info(f'serving {topic} ({type_name})')

    def destroy_node(self):
        sent = {t: n for t, n in self.forwarded.items() if n}
        self.get_logger().info('forwarded to clients: ' + (', '.join(
            f'{t} {n}' for t, n in sorted(sent.items())) or 'nothing') + '; received with no '
            'client subscribed: ' + (', '.join(f'{t} {n}' for t, n in sorted(self.unsent.items()))
                                     or 'nothing'))
        self.server.stop()
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(lambda: ViewerNode(), args)


if __name__ == '__main__':
    raise SystemExit(main())
