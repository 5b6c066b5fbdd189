"""``reference``: the trajectory generator. For each LVDT sample it publishes x_d, ẋ_d, ẍ_d and x⃛_d
at that sample's time (t = stamp - stamp of sample 0, from the plant's latched scenario_start); in
lockstep, where samples are on the k·T grid, it also publishes the next sample's reference at once.

Message: trajectory_msgs/JointTrajectory, joint_names ['piston'], one point with positions [x_d]
(m), velocities [ẋ_d] (m/s), accelerations [ẍ_d] (m/s²) and effort [x⃛_d] (m/s³: JointTrajectoryPoint
has no jerk field, so effort carries it), time_from_start 0; header.stamp is the sample's stamp.
With ``command_delay`` d > 0 a second point follows, at time_from_start d·T: the reference at the
time the command answering this sample acts (what a predicting position loop tracks).
"""

from __future__ import annotations

from collections import deque

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ..core import topics
from ..core.config import CommonParams
from ..core.reference import Reference, ReferenceParams
from ..core.timebase import sample_index, sample_stamp_ns, stamp_seconds
from .common import ParamNode, publisher, run_node, stamp_ns, subscription, to_time


class ReferenceNode(ParamNode):

    def __init__(self, **kwargs):
        super().__init__('reference', **kwargs)
        self.core = Reference(self.groups[ReferenceParams])
        self.t0 = None
        self.pub = self.sample_publisher(topics.REFERENCE)
        subscription(self, topics.START, self._on_start)
        self.subscribe_samples(topics.LVDT, self._on_sample)
        self._early = []
        common = self.groups[CommonParams]
        self.rate = common.control_rate
        self.horizon_ns = sample_stamp_ns(common.command_delay, self.rate)
        # a re-sent sample is up to command_delay samples back
        self._sent = deque(maxlen=4 + common.command_delay)        # stamps answered lately
        self._lvdt_seen = deque(maxlen=4 + common.command_delay)   # LVDT stamps received lately
        self.pub_diag = publisher(self, topics.DIAGNOSTICS)
        subscription(self, topics.COMPLETE, lambda m: m.data and self._publish_diagnostics())
        self.diagnostics_heartbeat(self._publish_diagnostics)
        p = self.groups[ReferenceParams]
        self.get_logger().info(f'{p.kind}, amplitude {p.amplitude:g} m, frequency {p.frequency:g} Hz')

    def _on_start(self, msg: Header) -> None:
        self.t0 = stamp_ns(msg.stamp)
        early, self._early = self._early, []
        for m in early:
            self._on_sample(m)

    def _on_sample(self, msg: JointState) -> None:
        if self.t0 is None:          # the latched start has not arrived yet: answer once it has
            self._early.append(msg)
            return
        s = stamp_ns(msg.header.stamp)
        if s not in self._sent or s in self._lvdt_seen:
            self._publish(s)            # first time, or the plant re-sent the sample: answer again
        self._lvdt_seen.append(s)
        # lockstep: the next sample's stamp is known (k+1 on the grid), so its reference goes out
        # now and the position loop has it before the plant publishes that sample (one hop less on
        # the graph's critical path); off the grid (real time) each sample is answered as it comes
        k = sample_index(s - self.t0, self.rate)
        if sample_stamp_ns(k, self.rate) == s - self.t0:
            nxt = self.t0 + sample_stamp_ns(k + 1, self.rate)
            if nxt not in self._sent:
                self._publish(nxt)

    def _publish(self, s: int) -> None:
        out = JointTrajectory()
        out.header.stamp = to_time(s)
        out.joint_names = ['piston']
        out.points = [self._point(s - self.t0, 0)]
        if self.horizon_ns:
            out.points.append(self._point(s - self.t0 + self.horizon_ns, self.horizon_ns))
        self.publish(self.pub, out)
        self._sent.append(s)

    def _point(self, t_ns: int, from_start_ns: int) -> JointTrajectoryPoint:
        r = self.core(stamp_seconds(t_ns))
        sec, nanosec = divmod(from_start_ns, 1_000_000_000)
        return JointTrajectoryPoint(positions=[r.x], velocities=[r.v], accelerations=[r.a],
                                    effort=[r.j], time_from_start=Duration(sec=sec, nanosec=nanosec))

    def _publish_diagnostics(self) -> None:
        self.publish(self.pub_diag, self.diagnostic(DiagnosticStatus.OK[0], self.core.params.kind,
                                              self.published_counts()))


def main(args=None):
    return run_node(ReferenceNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
