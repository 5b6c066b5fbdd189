"""The control loops' node base: sample synchronization by stamp, the answer per sample, the
counters."""

from __future__ import annotations

from collections import OrderedDict
from typing import Any, Callable

from ..core import topics
from ..core.timebase import NS
from .params import ParamNode
from .wiring import SAMPLE_DEPTH, publisher, stamp_ns, subscription, worth_logging


class SampleSync:
    """Collects, per sample stamp, one message from each of ``keys``; calls ``on_complete(stamp_ns,
    {key: msg})`` once all have arrived. Samples are processed once: a repeated complete set for an
    already processed stamp is handed to ``on_repeat`` once, on its first key (the plant re-sends a
    sample when its answer is late, and the answer is then re-sent unchanged; with a command delay
    the sample re-sent is the one whose answer the plant waits for, up to d samples back).
    Bounded: at most ``max_pending`` incomplete samples are kept, the oldest dropped and counted.

    A complete sample is skipped (and counted) when the first key (the LVDT) has already delivered
    a sample more than ``max_lag_ns`` newer: a loop that fell behind (real time, resumed after a
    stall) acts on recent measurements instead of working through a backlog of stale ones. In
    lockstep this never happens: the next sample only exists once this one is answered.

    A message whose stamp cannot belong to the plant's run is refused and counted
    (``refused_stamps``; ``on_bad_stamp(key, stamp, why)`` is told) before it can touch the
    synchronization: one more than ``max_ahead_ns`` newer than the newest LVDT stamp (from the
    future: taken as the newest sample, it would make every real one after it look old), or more
    than ``max_back_ns`` older than the last sample done (out of order: the plant re-sends only
    the sample whose answer it waits for, at most the command delay back). Repeats within that
    window are re-sends (``repeats``, counted once per sample, on its first key)."""

    def __init__(self, keys: tuple[str, ...], on_complete: Callable, on_repeat: Callable,
                 max_pending: int = 200, max_lag_ns: int = 10_000_000,
                 max_ahead_ns: int = 1_000_000_000, max_back_ns: int = 10_000_000,
                 on_bad_stamp: Callable | None = None):
        self.keys = keys
        self.on_complete = on_complete
        self.on_repeat = on_repeat
        self.on_bad_stamp = on_bad_stamp
        self.max_pending = max_pending
        self.max_lag_ns = max_lag_ns
        self.max_ahead_ns = max_ahead_ns
        self.max_back_ns = max_back_ns
        self.pending: dict[int, dict[str, Any]] = {}
        self.last_done = -1
        self.newest = -1
        self.dropped = 0
        self.skipped = 0
        self.refused_stamps = 0
        self.repeats = 0

    def add(self, key: str, stamp: int, msg) -> None:
        why = None
        if self.newest >= 0 and stamp > self.newest + self.max_ahead_ns:
            why = f'{(stamp - self.newest) / 1e9:.9g} s newer than the newest sample (future)'
        elif self.last_done >= 0 and stamp < self.last_done - self.max_back_ns:
            why = f'{(self.last_done - stamp) / 1e9:.9g} s older than the last sample (out of order)'
        if why:
            self.refused_stamps += 1
            if self.on_bad_stamp is not None:
                self.on_bad_stamp(key, stamp, why)
            return
        if key == self.keys[0]:
            self.newest = max(self.newest, stamp)
        if stamp <= self.last_done:
            if key == self.keys[0]:     # once per re-sent sample (its LVDT), not once per topic
                self.repeats += 1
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


class LoopNode(ParamNode):
    """What the two loops share: per-sample inputs (the LVDT and both transducers, plus their own)
    synchronised by stamp, refusal of bad samples, re-sending the last answer for a re-sent sample,
    and their /diagnostics (each simulated-second's worth of samples, at a refusal, at completion).

    Subclasses implement ``extra_inputs()`` ((key, registry topic), ... from their parameters),
    ``_on_sample(stamp, msgs)`` (which answers through :meth:`answered` or :meth:`_refuse`) and
    ``counters()`` (their /diagnostics level and values)."""

    def __init__(self, schema: str, **kwargs):
        super().__init__(schema, **kwargs)
        common = self.groups[_common_params()]
        rate = common.control_rate
        self.period = 1.0 / rate
        self.command_delay = common.command_delay
        self.refused = 0
        self._samples = 0
        # the answers of the last samples, by stamp, for re-sends: the plant re-sends the sample
        # whose answer it waits for, which with a command delay d is up to d samples back
        self._answers: OrderedDict = OrderedDict()
        self._keep_answers = self.command_delay + 4
        inputs = list(self.base_inputs()) + list(self.extra_inputs())
        # a stamp more than two writers' histories ahead of the newest sample is from no run of
        # this plant; one more than the kept answers' span behind the last is not a re-send
        self.sync = SampleSync(tuple(k for k, _ in inputs), self._on_sample, self._on_repeat,
                               max_lag_ns=int((10 + self.command_delay) * NS / rate),
                               max_ahead_ns=int(2 * SAMPLE_DEPTH * NS / rate),
                               max_back_ns=int(self._keep_answers * NS / rate),
                               on_bad_stamp=self._refuse_stamp)
        self.pub_diag = publisher(self, topics.DIAGNOSTICS)
        for key, topic in inputs:
            self.subscribe_samples(topic, lambda m, key=key: self.sync.add(
                key, stamp_ns(m.header.stamp), m))
        # final counters when the plant reports the scenario complete, and every second
        subscription(self, topics.COMPLETE, lambda m: m.data and self._publish_diagnostics())
        self.diagnostics_heartbeat(self._publish_diagnostics)

    def base_inputs(self) -> list:
        """The per-sample inputs every loop takes, the first the one whose stamps say which
        sample is the newest: the LVDT and both transducers."""
        return [('lvdt', topics.LVDT), ('p_b', topics.PRESSURE_B), ('p_t', topics.PRESSURE_T)]

    def extra_inputs(self) -> list:
        raise NotImplementedError

    def _on_sample(self, stamp: int, msgs: dict) -> None:
        raise NotImplementedError

    def counters(self) -> tuple[int, dict]:
        """(diagnostic level of the counters, {name: value})."""
        raise NotImplementedError

    def answered(self, stamp: int, outputs) -> None:
        """Publish a sample's answer ((publisher, msg), ... the first is what a re-send repeats)."""
        for pub, msg in outputs:
            self.publish(pub, msg)
        self._answers[stamp] = outputs[:1]
        if len(self._answers) > self._keep_answers:
            self._answers.popitem(last=False)
        self.count_sample()

    def count_sample(self) -> None:
        """One more sample answered; /diagnostics every simulated second's worth."""
        self._samples += 1
        if self._samples % int(round(1.0 / self.period)) == 0:
            self._publish_diagnostics()

    def _refuse(self, stamp: int, reason: str) -> None:
        """A sample the control law must not see: counted, logged, reported, not answered (the
        plant's watchdog then trips on the missing answer)."""
        self.refused += 1
        if worth_logging(self.refused):
            self.get_logger().error(f'refused sample {stamp} ns ({self.refused} so far): {reason}')
            self._publish_diagnostics(f'refused input: {reason}')

    def _refuse_stamp(self, key: str, stamp: int, why: str) -> None:
        n = self.sync.refused_stamps
        if worth_logging(n):
            self.get_logger().error(f'refused a {key} message stamped {stamp} ns ({n} so far): '
                                    f'{why}')
            self._publish_diagnostics(f'refused stamp: {why}')

    def check_lvdt(self, lvdt) -> str | None:
        """Why an /lvdt message is malformed (its joint, one position, at most one velocity)."""
        if list(lvdt.name) != ['piston']:
            return f"/lvdt names {list(lvdt.name)}, expected ['piston']"
        if len(lvdt.position) != 1:
            return f'/lvdt has {len(lvdt.position)} positions, expected 1'
        if len(lvdt.velocity) > 1:
            return f'/lvdt has {len(lvdt.velocity)} velocities, expected 0 or 1'
        return None

    def _on_repeat(self, stamp: int) -> None:
        for pub, msg in self._answers.get(stamp, ()):
            self.publish(pub, msg)

    def _publish_diagnostics(self, message: str = '') -> None:
        from diagnostic_msgs.msg import DiagnosticStatus
        level, values = self.counters()
        if self.refused:
            level = DiagnosticStatus.ERROR[0]
        self.publish(self.pub_diag, self.diagnostic(level, message or values.pop('_message', ''), dict(
            samples=self._samples, refused_samples=self.refused,
            dropped_incomplete_samples=self.sync.dropped, skipped_stale_samples=self.sync.skipped,
            refused_stamps=self.sync.refused_stamps, repeated_samples=self.sync.repeats,
            **{k: v for k, v in values.items() if k != '_message'}, **self.published_counts())))


def _common_params():
    from ..core.config import CommonParams
    return CommonParams
