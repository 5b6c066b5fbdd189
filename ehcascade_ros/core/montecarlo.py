"""A seeded spread of plants around the default rig, for robustness checks of the controllers.

Each plant draws, uniformly and independently (issue 14's spread): C_v ×0.85..1.15, friction
(F_c, F_s, sigma_v together) ×0.5..2, p_S ×0.75..1.05, spool frequency 180..260 Hz, beta_e
×0.7..1.3, moving mass ×0.8..1.2 — the plant's truth only; the controllers keep their estimates.
"""

from __future__ import annotations

import numpy as np

from .rig import PlantParams

#: factor (or, for the spool, frequency [Hz]) ranges of the spread
SPREAD = dict(C_v=(0.85, 1.15), friction=(0.5, 2.0), p_S=(0.75, 1.05),
              valve_frequency=(180.0, 260.0), beta_e=(0.7, 1.3), m_p=(0.8, 1.2))


def plant_spread(n: int, seed: int, base: PlantParams = PlantParams()) -> list[dict[str, float]]:
    """``n`` plants as plant-node parameter overrides (floats, SI units), reproducible from
    ``seed``."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        u = {k: float(rng.uniform(*r)) for k, r in SPREAD.items()}
        out.append(dict(C_v=base.C_v * u['C_v'], F_c=base.F_c * u['friction'],
                        F_s=base.F_s * u['friction'], sigma_v=base.sigma_v * u['friction'],
                        p_S=base.p_S * u['p_S'], valve_frequency=u['valve_frequency'],
                        beta_e=base.beta_e * u['beta_e'], m_p=base.m_p * u['m_p']))
    return out
