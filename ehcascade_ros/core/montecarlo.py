"""A seeded spread of plants around the default rig, for robustness checks of the controllers.

Each plant draws, uniformly and independently (the ``plant`` spread): C_v ×0.85..1.15, friction
(F_c, F_s, sigma_v together) ×0.5..2, p_S ×0.75..1.05, spool frequency 180..260 Hz, beta_e
×0.7..1.3, moving mass ×0.8..1.2 — the plant's truth only; the controllers keep their estimates.
The ``plant_and_sensors`` spread draws the rig's sensors too (:data:`SENSOR_SPREAD`): the LVDT's
and the transducers' noise ×0.5..2 of the sheet's, a bias of each reading (LVDT ±10 µm, each
chamber transducer ±35 kPa: 0.1 % of its full scale) and the noise's seed; the controllers keep
the sheet's noise model. The ``identification`` spread draws the plants an identification is
checked on (:data:`IDENTIFICATION_SPREAD`: C_v, friction log-uniform, beta_e, the spool, the noise's
seed; the geometry, mass and supply as the controllers know them). The ``structural`` spread
(:func:`structural_spread`) draws rigs that differ from the controllers' model in structure.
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
    """The named spread's ``n`` plant-node overrides: 'plant', 'plant_and_sensors',
    'identification' or 'structural'."""
    if kind == 'identification':
        return identification_spread(n, seed, base)
    if kind == 'structural':
        return structural_spread(n, seed, base)
    plants = plant_spread(n, seed, base)
    if kind == 'plant':
        return plants
    if kind == 'plant_and_sensors':
        return [dict(p, **s) for p, s in zip(plants, sensor_spread(n, seed, sensors))]
    raise ValueError(f'no spread {kind!r} ({", ".join(SPREADS)})')


SPREADS = ('plant', 'plant_and_sensors', 'identification', 'structural')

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


#: The structural family's deviations one at a time, each at a realistic size (ESTIMATES from the
#: rig sheet's "How real rigs differ" table): the plant parameters it sets, as factors of the base
#: (``x``) or as values. A specimen's stiffness is bounded by the actuator: the 10 mm reference
#: into 2e5 N/m asks 2 kN of the A_p·p_S = 10 kN the actuator has.
STRUCTURAL_DEVIATIONS = {
    'friction': dict(stribeck_exponent=1.0, v_s=('x', 3.0), F_c=('x', 2.0), F_s=('x', 2.0)),
    'overlap': dict(spool_overlap=0.03),
    'asymmetry': dict(flow_gain_asymmetry=0.10),
    'slow_valve': dict(amplifier_frequency=400.0, valve_frequency=150.0, valve_damping=0.8),
    'specimen': dict(load_stiffness=2.0e5, load_damping=1000.0),
    'payload': dict(m_p=('x', 2.0)),
    'oil': dict(beta_e=('x', 0.6), air_fraction=0.005, C_L=('x', 10.0), external_leakage=5e-14),
}

#: The combined draws' ranges (ESTIMATES, the rig sheet's typical ranges, the parameter spreads
#: wider than the adaptive laws' projection bounds): factors of the base (``x``, uniform; ``log``,
#: log-uniform) or values (uniform, or log-uniform where marked)
STRUCTURAL_RANGES = {
    'C_v': ('x', 0.6, 1.4), 'friction': ('log', 0.3, 3.0), 'beta_e': ('x', 0.6, 1.3),
    'm_p': ('x', 0.7, 1.5), 'stribeck_exponent': ('value', 0.5, 2.0),
    'v_s': ('value_log', 2.0e-3, 30.0e-3), 'spool_overlap': ('value', 0.0, 0.03),
    'flow_gain_asymmetry': ('value', -0.10, 0.10),
    'amplifier_frequency': ('value', 300.0, 1000.0), 'valve_frequency': ('value', 120.0, 260.0),
    'valve_damping': ('value', 0.6, 1.2), 'load_stiffness': ('value_log', 1.0e4, 3.0e5),
    'load_damping': ('value_log', 100.0, 3000.0), 'air_fraction': ('value', 0.0, 0.01),
    'C_L': ('log', 1.0, 20.0), 'external_leakage': ('value', 0.0, 1.0e-13),
}

#: every parameter the structural family sets (each rig sets all of them)
STRUCTURAL_KEYS = ('C_v', 'F_c', 'F_s', 'sigma_v', 'v_s', 'stribeck_exponent', 'beta_e', 'm_p',
                   'spool_overlap', 'flow_gain_asymmetry', 'amplifier_frequency',
                   'valve_frequency', 'valve_damping', 'load_stiffness', 'load_damping',
                   'air_fraction', 'C_L', 'external_leakage')


def structural_spread(n: int, seed: int, base: PlantParams = PlantParams()) -> list[dict]:
    """``n`` rigs outside the controllers' model: first each of :data:`STRUCTURAL_DEVIATIONS`
    alone (in its order, as many as n holds), then rigs drawing all of
    :data:`STRUCTURAL_RANGES` together, reproducible from ``seed`` (rig i does not depend on
    n). Every rig sets every key of :data:`STRUCTURAL_KEYS`."""
    neutral = {k: getattr(base, k) for k in STRUCTURAL_KEYS}
    out = []
    for dev in list(STRUCTURAL_DEVIATIONS.values())[:n]:
        rig = dict(neutral)
        for k, v in dev.items():
            rig[k] = getattr(base, k) * v[1] if isinstance(v, tuple) else float(v)
        out.append(rig)
    rng = np.random.default_rng([seed, 2])
    for _ in range(n - len(out)):
        u = {}
        for k, (kind, lo, hi) in STRUCTURAL_RANGES.items():
            log = kind in ('log', 'value_log')
            r = float(np.exp(rng.uniform(np.log(lo), np.log(hi)))) if log else float(
                rng.uniform(lo, hi))
            u[k] = r
        rig = dict(neutral)
        for k, (kind, _, _) in STRUCTURAL_RANGES.items():
            if k == 'friction':
                for f in ('F_c', 'F_s', 'sigma_v'):
                    rig[f] = getattr(base, f) * u[k]
            elif kind in ('x', 'log'):
                rig[k] = getattr(base, k) * u[k]
            else:
                rig[k] = u[k]
        out.append(rig)
    return out


def structural_label(i: int) -> str:
    """The name of the structural family's rig i: its single deviation, or 'combined'."""
    names = list(STRUCTURAL_DEVIATIONS)
    return names[i] if i < len(names) else 'combined'
