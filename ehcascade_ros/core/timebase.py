"""Sample times. Sample k of a run at control rate f is stamped t_k = round(k·1e9/f) ns, and every
component (runner, nodes, report) turns a stamp into seconds with :func:`stamp_seconds`, so the
separate-process graph and the in-process runner evaluate the reference at bit-identical times."""

from __future__ import annotations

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
