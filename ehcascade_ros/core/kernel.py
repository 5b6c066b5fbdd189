"""The core's numeric kernels: pure functions of floats, tuples and arrays that the batch core
(:mod:`.batch`) compiles with numba from this same source.

A function marked ``@kernel`` is returned unchanged: the nodes and the scalar runner call it as the
plain Python it is (numba is not imported). :mod:`.batch` registers every marked function with
``numba.extending.register_jitable`` before it compiles the run loop, so compiled code calls the
compiled form of the very same function. A kernel may therefore use only what numba's nopython mode
compiles: floats, ints, bools, str comparisons, tuples and NamedTuples (a parameter dataclass is
passed to compiled code as a NamedTuple with the same fields, see :func:`.batch.as_struct`), numpy
arrays, ``math``; no f-strings, no dicts, no exceptions with computed messages (wrappers outside
the kernels validate and word the errors).
"""

from __future__ import annotations

KERNELS: list = []


def kernel(fn):
    """Mark ``fn`` as a kernel (see the module docstring); returns ``fn`` itself."""
    KERNELS.append(fn)
    return fn
