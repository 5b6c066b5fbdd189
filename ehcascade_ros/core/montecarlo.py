"""A seeded spread of plants around the default rig, for robustness checks of the controllers.

Each plant draws, uniformly and independently (the ``plant`` spread): C_v ×0.85..1.15, friction
(F_c, F_s, sigma_v together) ×0.5..2, p_S ×0.75..1.05, spool frequency 180..260 Hz, beta_e
×0.7..1.3, moving mass ×0.8..1.2 — the plant's truth only; the controllers keep their estimates.
The ``plant_and_sensors`` spread draws the rig's sensors too (:data:`SENSOR_SPREAD`): the LVDT's
and the transducers' noise ×0.5..2 of the sheet's, a bias of each reading (LVDT ±10 µm, each
chamber transducer ±35 kPa: 0.1 % of its full scale) and the noise's seed; the controllers keep
the sheet's noise model. The ``identification`` spread draws the plants an identification is
checked on (:data:`IDENTIFICATION_SPREAD`: C_v, friction log-uniform, beta_e, the spool, the noise's
seed; the geometry, mass and supply as the controllers know them).
"""

from __future__ import annotations

import numpy as np

from .rig import PlantParams

#: factor (or, for the spool, frequency [Hz]) ranges of the spread
SPREAD = dict(C_v=(0.85, 1.15), friction=(0.5, 2.0), p_S=(0.75, 1.05),
              valve_frequency=(180.0, 260.0), beta_e=(0.7, 1.3), m_p=(0.8, 1.2))


#: the sensor spread's ranges: noise factors of the sheet's, biases [m, Pa] (ESTIMATES)
SENSOR_SPREAD = dict(lvdt_noise=(0.5, 2.0), pressure_noise=(0.5, 2.0), lvdt_bias=(-1e-5, 1e-5),
                     pressure_b_bias=(-35e3, 35e3), pressure_t_bias=(-35e3, 35e3))


def sensor_spread(n: int, seed: int, base=None) -> list[dict]:
    """``n`` sensor chains as plant-node overrides (``base``: the SensorParams whose noise the
    factors scale; default the sheet's), reproducible from ``seed`` (its own stream: a plant
    spread of the same seed is unchanged by it)."""
    from .rig import SensorParams
    base = base if base is not None else SensorParams()
    rng = np.random.default_rng([seed, 1])
    out = []
    for i in range(n):
        u = {k: float(rng.uniform(*r)) for k, r in SENSOR_SPREAD.items()}
        out.append(dict(lvdt_noise=base.lvdt_noise * u['lvdt_noise'],
                        pressure_noise=base.pressure_noise * u['pressure_noise'],
                        lvdt_bias=u['lvdt_bias'], pressure_b_bias=u['pressure_b_bias'],
                        pressure_t_bias=u['pressure_t_bias'], sensor_seed=int(seed * 1000 + i)))
    return out


def spread(kind: str, n: int, seed: int, base: PlantParams = PlantParams(), sensors=None):
    """The named spread's ``n`` plant-node overrides: 'plant', 'plant_and_sensors' or
    'identification'."""
    if kind == 'identification':
        return identification_spread(n, seed, base)
    plants = plant_spread(n, seed, base)
    if kind == 'plant':
        return plants
    if kind == 'plant_and_sensors':
        return [dict(p, **s) for p, s in zip(plants, sensor_spread(n, seed, sensors))]
    raise ValueError(f'no spread {kind!r} ({", ".join(SPREADS)})')


SPREADS = ('plant', 'plant_and_sensors', 'identification')

#: the identification spread's ranges: factors of the base (friction: F_c, F_s, sigma_v together,
#: log-uniform), the spool's frequency [Hz]
IDENTIFICATION_SPREAD = dict(C_v=(0.85, 1.15), friction=(0.5, 2.0), beta_e=(0.7, 1.3),
                             valve_frequency=(180.0, 260.0))


def identification_spread(n: int, seed: int, base: PlantParams = PlantParams()) -> list[dict]:
    """``n`` plants perturbed from ``base`` as an identification must find them, reproducible from
    ``seed`` (plant i does not depend on n), each with its own sensor noise draw."""
    r = IDENTIFICATION_SPREAD
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        cv = float(rng.uniform(*r['C_v']))
        fr = float(np.exp(rng.uniform(*np.log(r['friction']))))
        be = float(rng.uniform(*r['beta_e']))
        fv = float(rng.uniform(*r['valve_frequency']))
        out.append(dict(C_v=base.C_v * cv, F_c=base.F_c * fr, F_s=base.F_s * fr,
                        sigma_v=base.sigma_v * fr, beta_e=base.beta_e * be, valve_frequency=fv,
                        sensor_seed=int(seed * 1000 + i)))
    return out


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
