"""Exact ZOH discretization of the second-order lag used for the spool and the velocity filter."""

from __future__ import annotations

import functools
import math

import numpy as np
import scipy.linalg


@functools.lru_cache(maxsize=256)
def second_order_transition(frequency: float, damping: float, h: float) -> tuple[float, float, float, float]:
    """State-transition matrix over h [s] of e'' = -w²·e - 2·zeta·w·e' (w = 2·pi·frequency [Hz]).

    With e = y - u for a lag y'' = w²(u - y) - 2·zeta·w·y' and u held constant, the state advances as
    y+ = u + a·e + b·y',  y'+ = c·e + d·y'. Returned flattened as (a, b, c, d). Cached: a run
    asks for the same few (spool, velocity filters) each time it is set up.
    """
    w = 2.0 * math.pi * frequency
    m = scipy.linalg.expm(np.array([[0.0, 1.0], [-w * w, -2.0 * damping * w]]) * h)
    return float(m[0, 0]), float(m[0, 1]), float(m[1, 0]), float(m[1, 1])
