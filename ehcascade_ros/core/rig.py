"""Parameters of the simulated rig (the plant's truth) and of its sensors.

Defaults are the project's default rig, ``shared/rig-parameters.md``: values marked ``paper`` are
stated in the paper, ``estimate`` are engineering estimates from the rig's ratings (labelled as such
in every ROS parameter description and in the manual's tables, doc/parameters.md), ``derived`` are
computed from those.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .spec import ParamError, param

#: Valve rating used to derive C_v: rated flow 19 L/min (paper) at 6.9 MPa total drop (estimate,
#: the usual 1000 psi rating) and 50 mA rated current (estimate).
RATED_FLOW = 3.17e-4            # m³/s, paper (5 gpm)
RATED_PRESSURE_DROP = 6.9e6     # Pa, estimate
RATED_CURRENT = 0.050           # A, estimate
C_V_DEFAULT = RATED_FLOW / (RATED_CURRENT * math.sqrt(RATED_PRESSURE_DROP / 2.0))  # ≈ 3.41e-6


@dataclass(frozen=True)
class PlantParams:
    """Truth of the simulated electrohydraulic actuator; eqs (1)-(7) with two chamber pressures."""

    m_p: float = param(12.0, 'kg', 'moving mass m_p (piston, fixture, oil)', lo=0.0, lo_open=True,
                       hi=1.0e5, source='paper')
    A_b: float = param(4.8e-4, 'm^2', 'bottom-chamber piston area A_b', lo=0.0, lo_open=True, hi=1.0,
                       source='estimate')
    A_t: float = param(4.8e-4, 'm^2', 'top-chamber piston area A_t', lo=0.0, lo_open=True, hi=1.0,
                       source='estimate')
    stroke: float = param(0.102, 'm', 'total stroke, centred at x_p = 0; end stops at +-stroke/2',
                          lo=0.0, lo_open=True, hi=10.0, source='paper')
    V_b: float = param(4.5e-5, 'm^3', 'bottom-chamber oil volume at x_p = 0, incl. dead volume',
                       lo=0.0, lo_open=True, hi=1.0, source='estimate')
    V_t: float = param(4.5e-5, 'm^3', 'top-chamber oil volume at x_p = 0, incl. dead volume',
                       lo=0.0, lo_open=True, hi=1.0, source='estimate')
    beta_e: float = param(1.0e9, 'Pa', 'effective bulk modulus beta_e', lo=1.0e7, hi=1.0e10,
                          source='estimate')
    p_S: float = param(21.0e6, 'Pa', 'supply pressure at the valve (gauge)', lo=1.0e5, hi=1.0e8,
                       source='paper')
    p_R: float = param(0.0, 'Pa', 'return pressure at the valve (gauge)', lo=-1.0e5, hi=1.0e7,
                       source='estimate')
    p_atm: float = param(101325.0, 'Pa', 'atmospheric pressure; chamber pressures are gauge inside the '
                         'model, the transducers report absolute pressure', lo=0.0, hi=2.0e5,
                         source='setting')
    C_v: float = param(C_V_DEFAULT, 'm^3/(s*A*sqrt(Pa))',
                       'valve coefficient C_v, q = C_v*i_v*sqrt(dp); Q_r/(i_r*sqrt(dp_r/2))',
                       lo=0.0, lo_open=True, hi=1.0, source='derived')
    C_L: float = param(2.0e-13, 'm^3/(s*Pa)', 'cross-chamber laminar leakage coefficient C_L',
                       lo=0.0, hi=1.0e-9, source='estimate')
    rated_current: float = param(RATED_CURRENT, 'A', 'rated valve current i_r; the servo amplifier '
                                 'limits the coil current to +-i_r', lo=0.0, lo_open=True, hi=10.0,
                                 source='estimate')
    valve_dynamics: str = param('second_order', '', 'servovalve spool model: second_order or ideal '
                                '(spool follows the current instantly)',
                                choices=('second_order', 'ideal'), source='setting', read_only=True)
    valve_frequency: float = param(240.0, 'Hz', 'spool corner (natural) frequency f_v', lo=1.0,
                                   hi=5000.0, source='paper')
    valve_damping: float = param(1.1, '1', 'spool damping ratio zeta_v', lo=0.05, hi=10.0,
                                 source='paper')
    F_c: float = param(150.0, 'N', 'Coulomb friction F_c', lo=0.0, hi=1.0e6, source='estimate')
    F_s: float = param(200.0, 'N', 'static (breakaway) friction F_s', lo=0.0, hi=1.0e6,
                       source='estimate')
    v_s: float = param(5.0e-3, 'm/s', 'Stribeck velocity v_s', lo=0.0, lo_open=True, hi=10.0,
                       source='estimate')
    sigma_v: float = param(1000.0, 'N*s/m', 'viscous friction sigma_v', lo=0.0, hi=1.0e7,
                           source='estimate')
    friction_smoothing_velocity: float = param(
        2.0e-3, 'm/s', 'velocity scale of the tanh that makes friction smooth through v = 0',
        lo=0.0, lo_open=True, hi=1.0, source='estimate')
    stribeck_exponent: float = param(
        2.0, '1', 'shape of the Stribeck curve: F_c + (F_s - F_c)*exp(-|v/v_s|^exponent); the '
        'controllers assume 2, real seals often show 0.5-1', lo=0.2, hi=10.0, source='estimate')
    spool_overlap: float = param(
        0.0, '1', 'spool overlap (lap) as a fraction of the rated opening: no flow through the '
        'valve while |spool| < overlap*i_r (a dead band around null; servovalves 0-0.05)',
        lo=0.0, hi=0.5, source='estimate')
    flow_gain_asymmetry: float = param(
        0.0, '1', 'flow gain by direction: C_v*(1 + a) extending (spool > 0), C_v*(1 - a) '
        'retracting (port geometry, wear; real valves +-0.02-0.15)', lo=-0.5, hi=0.5,
        source='estimate')
    amplifier_frequency: float = param(
        0.0, 'Hz', 'corner of a first-order lag (servo amplifier, pilot stage) between the current '
        'command and the spool (0: none; real valves 300-1000 Hz)', lo=0.0, hi=1.0e5,
        source='estimate')
    air_fraction: float = param(
        0.0, '1', 'entrained air, volume fraction at atmospheric pressure: isothermal air softens '
        'each chamber, 1/beta = 1/beta_e + air_fraction*p_atm/p^2 (absolute p)', lo=0.0, hi=0.2,
        source='estimate')
    external_leakage: float = param(
        0.0, 'm^3/(s*Pa)', 'external (rod seal) leakage coefficient from each chamber to the drain '
        'at atmospheric pressure (worn seals)', lo=0.0, hi=1.0e-9, source='estimate')
    g: float = param(9.81, 'm/s^2', 'gravity; the actuator is vertical, x_p up', lo=0.0, hi=20.0,
                     source='paper')
    load_force: float = param(0.0, 'N', 'external load F_L, constant part (tensile positive)',
                              lo=-1.0e7, hi=1.0e7, source='paper')
    load_stiffness: float = param(0.0, 'N/m', 'external load F_L, specimen stiffness part',
                                  lo=0.0, hi=1.0e10, source='paper')
    load_damping: float = param(0.0, 'N*s/m', 'external load F_L, specimen damping part',
                                lo=0.0, hi=1.0e8, source='paper')
    orifice_transition_pressure: float = param(
        2.0e5, 'Pa', 'pressure drop below which the orifice law turns from turbulent (sqrt) to a '
        'C1 laminar-like cubic; keeps the ODE non-stiff at zero drop', lo=1.0, hi=1.0e7,
        source='estimate')
    cavitation_pressure: float = param(
        0.0, 'Pa', 'absolute pressure a chamber cannot fall below (vapour/air release)', lo=0.0,
        hi=1.0e5, source='estimate')
    cavitation_knee_pressure: float = param(
        3.0e5, 'Pa', 'absolute pressure below which a falling chamber pressure slows down '
        '(effective bulk modulus drops to 0 at cavitation_pressure)', lo=0.0, hi=1.0e7,
        source='estimate')
    initial_position: float = param(0.0, 'm', 'piston position x_p at t = 0 (pressures start at the '
                                    'static equilibrium there)', lo=-5.0, hi=5.0, source='setting',
                                    read_only=True)
    integration_steps: int = param(4, 'steps', 'fixed RK4 steps per control period', lo=1, hi=10000,
                                   source='setting', read_only=True)

    def validate(self) -> None:
        half = 0.5 * self.stroke
        if abs(self.initial_position) > half:
            raise ParamError(f'initial_position {self.initial_position} m is outside the stroke '
                             f'+-{half} m')
        if self.V_b - self.A_b * half <= 0.0 or self.V_t - self.A_t * half <= 0.0:
            raise ParamError('V_b/V_t must exceed the swept volume A*stroke/2 (dead volume > 0)')
        if self.p_S <= self.p_R:
            raise ParamError(f'p_S {self.p_S} Pa must exceed p_R {self.p_R} Pa')
        if self.cavitation_knee_pressure <= self.cavitation_pressure:
            raise ParamError('cavitation_knee_pressure must exceed cavitation_pressure')
        if self.p_R + self.p_atm < self.cavitation_pressure:
            raise ParamError('return pressure (absolute) is below cavitation_pressure')


#: The sensor chain of the rig as built (``shared/rig-parameters.md``, "Sensors"): ESTIMATES from
#: common industrial practice, not from the paper (which names "feedback signal filters" only).
LVDT_RANGE = 0.102                     # m, the stroke (paper)
LVDT_RESOLUTION = LVDT_RANGE / 2**16   # m, a 16-bit conversion over the range: 1.56 µm
LVDT_NOISE = 1.5e-6                    # m RMS, the sheet's 1-2 µm
PRESSURE_RANGE = 35.0e6                # Pa, a 5000 psi class transducer for the 21 MPa supply
PRESSURE_RESOLUTION = PRESSURE_RANGE / 2**16   # Pa, 16-bit: 534 Pa
PRESSURE_NOISE = 1.0e-3 * PRESSURE_RANGE       # Pa RMS, 0.1 % of full scale: 35 kPa
FILTER_FREQUENCY = 1000.0              # Hz, first-order anti-alias/feedback filters
MEASUREMENT_DELAY = 1                  # control periods, transport and conversion


@dataclass(frozen=True)
class SensorChainParams:
    """The LVDT and the chamber pressure transducers as a chain: noise, resolution, filter and
    delay. The plant's are the rig's (its truth); the loops declare the same parameters as what the
    controller knows of its sensors (the observer's noise model, the delay it predicts over). The
    defaults are the rig sheet's estimates. Read-only: a property of the rig's hardware."""

    lvdt_noise: float = param(LVDT_NOISE, 'm', 'LVDT white noise, standard deviation (rig sheet: '
                              '1-2 um)', lo=0.0, hi=0.01, source='estimate', read_only=True)
    lvdt_resolution: float = param(LVDT_RESOLUTION, 'm', 'LVDT quantization step: 16 bits over '
                                   'the 102 mm stroke (0: none)', lo=0.0, hi=0.01,
                                   source='estimate', read_only=True)
    lvdt_filter_frequency: float = param(FILTER_FREQUENCY, 'Hz', 'LVDT first-order filter corner '
                                         '(0: none)', lo=0.0, hi=1.0e5, source='estimate',
                                         read_only=True)
    pressure_noise: float = param(PRESSURE_NOISE, 'Pa', 'pressure transducer white noise, standard '
                                  'deviation: 0.1 % of a 35 MPa full scale', lo=0.0, hi=1.0e7,
                                  source='estimate', read_only=True)
    pressure_resolution: float = param(PRESSURE_RESOLUTION, 'Pa', 'pressure quantization step: 16 '
                                       'bits over 35 MPa (0: none)', lo=0.0, hi=1.0e7,
                                       source='estimate', read_only=True)
    pressure_filter_frequency: float = param(FILTER_FREQUENCY, 'Hz', 'pressure first-order filter '
                                             'corner (0: none)', lo=0.0, hi=1.0e5,
                                             source='estimate', read_only=True)
    measurement_delay: int = param(MEASUREMENT_DELAY, 'periods', 'every reading reaches the loops '
                                   'this many control periods after it was taken (transport and '
                                   'conversion)', lo=0, hi=1000, source='estimate', read_only=True)


@dataclass(frozen=True)
class SensorParams(SensorChainParams):
    """The plant's sensors: the chain (:class:`SensorChainParams`) and what only the simulated rig
    has (biases, the noise seed, an ideal velocity sensor for comparisons). Read-only while
    running: the sensors are a property of the rig, set when the plant starts."""

    ideal_velocity: bool = param(False, '', 'publish the true piston velocity as an ideal velocity '
                                 'sensor (JointState.velocity), for ideal-sensor comparisons only: '
                                 'the rig has no velocity sensor', read_only=True)
    lvdt_bias: float = param(0.0, 'm', 'LVDT bias', lo=-0.01, hi=0.01, read_only=True)
    pressure_b_bias: float = param(0.0, 'Pa', 'bottom-chamber transducer bias', lo=-1.0e7, hi=1.0e7, read_only=True)
    pressure_t_bias: float = param(0.0, 'Pa', 'top-chamber transducer bias', lo=-1.0e7, hi=1.0e7, read_only=True)
    sensor_seed: int = param(1, '1', 'seed of the sensor noise generator (runs are reproducible)',
                             lo=0, hi=2**31 - 1, read_only=True)
    supply_transducer: bool = param(False, '', 'a third transducer at the valve\'s P port, '
                                    'published on /pressure/supply (always on with supply_lines)',
                                    read_only=True)
    pressure_s_bias: float = param(0.0, 'Pa', 'supply-port transducer bias', lo=-1.0e7, hi=1.0e7, read_only=True)
