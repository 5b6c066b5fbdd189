"""``replay``: republishes a recorded run's topics with their recorded timing, like ``ros2 bag play``.

    replay --ros-args -p input:=run.mcap [-p rate:=0.5] [-p start_offset:=0.2] [-p loop:=true]
           [-p loops:=3] [-p topics:="['/lvdt','/servovalve_current']"]
           [-p remap:="['/lvdt:=/lvdt_replayed']"] [-p max_gap:=1.0]

The recorded CDR bytes go out in file order at their log times (scaled by ``rate``), with the
recorded QoS, and ``/clock`` from the log times; a jump of the log time above ``max_gap`` is skipped
with a warning. Exits 0 after the last record (or the last of ``loops``), or on SIGINT. The
manual: doc/recording.md (Replay).
"""

from __future__ import annotations

import time
import warnings

import yaml
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from ..core import topics
from ..core.config import ReplayParams
from ..core.spec import ParamError
from ..recording.mcapio import RecordingError, TruncatedRecording, read_info, read_messages
from .common import SAMPLE_DEPTH, ParamNode, run_nodes, running, to_time


def _qos(text: str) -> QoSProfile:
    """The first offered QoS profile of a channel (rosbag2 form), or reliable keep-last 1000."""
    try:
        prof = (yaml.safe_load(text) or [{}])[0]
    except yaml.YAMLError:
        prof = {}
    rel = ReliabilityPolicy.BEST_EFFORT if prof.get('reliability') in ('best_effort', 2) \
        else ReliabilityPolicy.RELIABLE
    dur = DurabilityPolicy.TRANSIENT_LOCAL if prof.get('durability') in ('transient_local', 1) \
        else DurabilityPolicy.VOLATILE
    if dur == DurabilityPolicy.TRANSIENT_LOCAL:
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=rel, durability=dur)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=SAMPLE_DEPTH, reliability=rel,
                      durability=dur)


class ReplayNode(ParamNode):
    """Parameters from the schema like every node; the playback loop is :meth:`play`."""

    def __init__(self, **kwargs):
        super().__init__('replay', **kwargs)
        p = self.groups[ReplayParams]
        if not p.input:
            raise ParamError('replay: set the input parameter to a recorded .mcap file')
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter('always', TruncatedRecording)   # ours only: not a third party's
            try:
                self.info = read_info(p.input)
            except RecordingError as exc:
                raise ParamError(f'replay: {exc}') from None
        for w in caught:
            self.get_logger().warn(str(w.message))
        self.remap = {}
        for item in p.remap:
            if item == 'none':
                continue
            src, sep, dst = item.partition(':=')
            if not sep or not src or not dst:
                raise ParamError(f'replay: remap entry {item!r} is not "from:=to"')
            self.remap[src] = dst
        wanted = set(self.info.topics) if p.topics == ['*'] else set(p.topics)
        unknown = wanted - set(self.info.topics)
        if unknown:
            raise ParamError(f'replay: {p.input} has no topic(s) {", ".join(sorted(unknown))}; it '
                             f'has {", ".join(sorted(self.info.topics))}')
        if p.clock:
            wanted.discard(topics.CLOCK.path)
        self.wanted = wanted
        self.pubs = {}
        for topic in sorted(wanted):
            type_name = self.info.topics[topic]
            try:
                cls = topics.message_class(type_name)
                self.pubs[topic] = self.create_publisher(cls, self.remap.get(topic, topic),
                                                         _qos(self.info.qos.get(topic, '')))
            except Exception as exc:  # noqa: BLE001 - a damaged or foreign channel: said, left out
                self.get_logger().warn(f'{p.input}: topic {topic!r} of type {type_name!r} cannot '
                                       f'be replayed ({type(exc).__name__}: {exc}); left out')
        if not self.pubs:
            raise ParamError(f'replay: {p.input}: none of its topics can be replayed')
        self.pub_clock = self.create_publisher(ClockMsg, topics.CLOCK.path, QoSProfile(depth=10)) \
            if p.clock else None
        self.sent = {t: 0 for t in self.pubs}
        self.get_logger().info(f'replaying {p.input}: {len(self.pubs)} topics at rate {p.rate:g}')

    def play(self, executor) -> None:
        p = self.groups[ReplayParams]
        t0 = time.monotonic()
        lonely = list(self.pubs)
        while lonely and time.monotonic() - t0 < p.wait_for_subscribers and running():
            executor.spin_once(timeout_sec=0.05)
            lonely = [t for t, pub in self.pubs.items() if pub.get_subscription_count() == 0]
        if lonely:
            self.get_logger().warn(f'no subscriber on {", ".join(lonely)} after '
                                   f'{p.wait_for_subscribers:g} s; playing anyway')
        else:   # matching is pairwise: let the subscribers' side catch up
            grace = time.monotonic()
            while time.monotonic() - grace < 0.3:
                executor.spin_once(timeout_sec=0.05)
        passes = 0
        while True:
            passes += 1
            self._play_once(executor, p, passes)
            if not p.loop or not running() or (p.loops and passes >= p.loops):
                break
        # reliable subscribers have every message before this process ends (a writer that exits
        # with unacknowledged messages loses them for a slow reader)
        from rclpy.duration import Duration
        unacked = [t for t, pub in self.pubs.items()
                   if not pub.wait_for_all_acked(Duration(seconds=p.wait_for_subscribers))]
        if unacked:
            self.get_logger().warn(f'not acknowledged by every subscriber within '
                                   f'{p.wait_for_subscribers:g} s: {", ".join(unacked)}')
        self.get_logger().info(f'replay done: {sum(self.sent.values())} messages in {passes} '
                               f'pass{"es" if passes > 1 else ""}')

    def _play_once(self, executor, p: ReplayParams, pass_no: int) -> None:
        t_first = None
        # the record at log time anchor_log is due at anchor_wall (monotonic s); moved on a jump
        anchor_log = anchor_wall = None
        prev_log = prev_due = None
        next_clock = 0.0
        clock_period = 1.0 / p.clock_frequency
        max_gap_ns = int(p.max_gap * 1e9)
        # log time played in this pass, jumps left out [ns]: the span played before the last
        # jump plus the newest log time since it (records of different topics interleave a little
        # out of log-time order; summing each step forward would count those twice)
        played_before_ns = 0
        newest_log = None
        next_progress_ns = 1_000_000_000
        n_pass = 0
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter('always', TruncatedRecording)   # ours only: not a third party's
            for rec in read_messages(p.input, topics=self.wanted | ({topics.CLOCK.path} if p.clock else set())):
                if not running():
                    return
                if t_first is None:
                    t_first = rec.log_time + int(p.start_offset * 1e9)
                if rec.log_time < t_first or rec.topic not in self.pubs:
                    continue
                if anchor_log is None:
                    anchor_log, anchor_wall = rec.log_time, time.monotonic()
                elif abs(rec.log_time - prev_log) > max_gap_ns:
                    jump = (rec.log_time - prev_log) / 1e9
                    self.get_logger().warn(
                        f'{p.input}: the log time jumps {"forward" if jump > 0 else "back"} '
                        f'{abs(jump):.6g} s before a {rec.topic} record (more than max_gap '
                        f'{p.max_gap:g} s): skipped, the record goes out at once')
                    played_before_ns += newest_log - anchor_log
                    anchor_log, anchor_wall = rec.log_time, prev_due
                    newest_log = rec.log_time
                newest_log = rec.log_time if newest_log is None else max(newest_log, rec.log_time)
                played_ns = played_before_ns + newest_log - anchor_log
                due = anchor_wall + (rec.log_time - anchor_log) / 1e9 / p.rate
                while True:
                    now = time.monotonic()
                    if self.pub_clock is not None and now >= next_clock:
                        log_now = anchor_log + int((now - anchor_wall) * p.rate * 1e9)
                        self.pub_clock.publish(ClockMsg(clock=to_time(min(log_now, rec.log_time))))
                        next_clock = now + clock_period
                    if now >= due:
                        break
                    executor.spin_once(timeout_sec=min(due - now, clock_period))
                self.pubs[rec.topic].publish(rec.data)
                self.sent[rec.topic] += 1
                n_pass += 1
                prev_log, prev_due = rec.log_time, max(due, prev_due or due)
                if played_ns >= next_progress_ns:
                    self.get_logger().info(
                        f'pass {pass_no}: {played_ns / 1e9:.1f} s of log time played, '
                        f'{n_pass} messages')
                    next_progress_ns += 1_000_000_000
        for w in caught:
            if issubclass(w.category, TruncatedRecording):
                self.get_logger().warn(str(w.message))


def main(args=None) -> int:
    return run_nodes(lambda: [ReplayNode()], args, lambda nodes, ex: nodes[0].play(ex))


if __name__ == '__main__':
    raise SystemExit(main())
