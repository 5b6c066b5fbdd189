"""The discontinuous projection of the adaptive laws (A2), (V2): an estimate kept in [lo, hi]."""

from __future__ import annotations

from .kernel import kernel


@kernel
def projected_step(theta: float, rate: float, lo: float, hi: float,
                   dt: float) -> tuple[float, float, bool]:
    """One Euler step dt [s] of dθ/dt = Proj(rate): the rate is 0 at a bound when it points out
    of [lo, hi]. Returns (new θ, the rate applied, whether the bound held it)."""
    held = (theta >= hi and rate > 0.0) or (theta <= lo and rate < 0.0)
    if held:
        rate = 0.0
    return min(max(theta + dt * rate, lo), hi), rate, held
