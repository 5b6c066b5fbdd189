"""Sample times. Sample k of a run at control rate f is stamped t_k = round(k·1e9/f) ns, and every
component (runner, nodes, report) turns a stamp into seconds with :func:`stamp_seconds`, so the
separate-process graph and the in-process runner evaluate the reference at bit-identical times."""

from __future__ import annotations

import math

NS = 1_000_000_000


def sample_stamp_ns(k: int, rate: float) -> int:
    """Stamp of sample k [ns] at control rate ``rate`` [Hz]."""
    return int(round(k * NS / rate))


def stamp_seconds(ns: int) -> float:
    """Seconds of a stamp given in ns (correctly rounded)."""
    return ns / NS


def sample_index(ns: int, rate: float) -> int:
    """The sample index a stamp belongs to."""
    return int(round(ns * rate / NS))


def split_ns(ns: int) -> tuple[int, int]:
    """(sec, nanosec) of builtin_interfaces/Time for a non-negative stamp in ns."""
    return ns // NS, ns % NS


class DurationHistogram:
    """Quantiles of a stream of durations [s] in bounded memory: counts in bins of ``resolution``
    up to ``span`` (values beyond land in the last bin; the maximum is kept exactly). A real-time
    loop adds one value a cycle for as long as it runs: a list of them grew 16 bytes a cycle per
    figure (115 MiB an hour at 2 kHz for two figures). Quantiles are nearest-rank, reported as the
    upper edge of their bin, so within ``resolution`` above the exact value (below the span)."""

    def __init__(self, resolution: float = 1e-5, span: float = 0.1):
        from array import array
        self.resolution = resolution
        self.bins = int(round(span / resolution))
        self.counts = array('q', bytes(8 * (self.bins + 1)))
        self.n = 0
        self.max = -math.inf

    def add(self, value: float) -> None:
        i = int(value / self.resolution) if value > 0.0 else 0
        self.counts[i if i < self.bins else self.bins] += 1
        self.n += 1
        if value > self.max:
            self.max = value

    def __len__(self) -> int:
        return self.n

    def quantile(self, q: float) -> float:
        """The nearest-rank q-quantile (0 < q < 1) [s], NaN when empty."""
        if not self.n:
            return math.nan
        rank = min(self.n - 1, int(q * self.n))      # as sorted(values)[int(q * n)]
        seen = 0
        for i, c in enumerate(self.counts):
            seen += c
            if seen > rank:
                return min((i + 1) * self.resolution, self.max) if i < self.bins else self.max
        return self.max
