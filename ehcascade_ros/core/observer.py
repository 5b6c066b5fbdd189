"""Motion observer: the piston's position, velocity and a disturbance force from the LVDT and the
two chamber pressures, the sensors the rig has (it has no velocity sensor).

A stationary Kalman filter at the control rate on the motion equation, with the measured pressure
force as a known input and what the model does not know (friction and load mismatch, a bias) as a
disturbance force f:

    u_k   = (A_p·p_L,k - F̂_L - ϑ_f·F̂_f(ẋ_d) - m_p·g) / m_p        (eq 14, F̂_f at the reference)   (O1)
    â     = ½·(u_k-1 + u_k) + f_k-1/m_p      (the pressure force at both ends of the period)
    x_k   = x_k-1 + T·v_k-1 + ½T²·â,   v_k = v_k-1 + T·â,   f_k = f_k-1 + w                     (O2)
    y_k   = (1 - α)·y_k-1 + α·x_k                       (the LVDT's first-order filter, α)      (O3)
    z_k   = y_k + n_k                                   (the LVDT reading)                      (O4)

predicted from the previous estimate and corrected with the reading z_k by the stationary gain of
the Riccati equation for the stated noise model (:func:`noise_model`): the LVDT's noise through its
filter and its quantization in n, the transducers' in the input u (through A_p/m_p), and the
disturbance's random walk w (``observer_disturbance_rate``). The friction is taken at the
reference velocity, not at the estimate, so the estimate does not feed back through the friction
law's steep slope at v = 0. The estimate is of the instant the readings were taken; the loops carry
it over the measurement and command delays (:mod:`.position_loop`, :mod:`.predictor`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .kernel import kernel
from .spec import param

#: floors of the noise model (a filter designed for noiseless sensors turns deadbeat: it then
#: differentiates the reading, and with a delay to predict over the loop rings; seen): a tenth of
#: a 16-bit LVDT step, and an acceleration error of a model that is never exact. ESTIMATES.
POSITION_NOISE_FLOOR = 0.1 * 0.102 / 2**16      # m
ACCELERATION_NOISE_FLOOR = 0.5                  # m/s²


@dataclass(frozen=True)
class ObserverParams:
    observer_disturbance_rate: float = param(
        1.0e3, 'N/sqrt(s)', 'random-walk intensity of the motion observer\'s disturbance force '
        '(friction and load the model does not know): its standard deviation grows by this times '
        'sqrt(t); 0: no disturbance state', lo=0.0, hi=1.0e9, source='estimate', read_only=True)


class ObserverGain(NamedTuple):
    """The observer's constants for one control period and noise model."""
    T: float
    alpha: float          # LVDT filter coefficient (1: no filter)
    k_x: float            # stationary Kalman gains on the innovation, per state
    k_v: float
    k_f: float
    k_y: float


class ObserverState(NamedTuple):
    x: float      # position at the readings' instant [m]
    v: float      # velocity [m/s]
    f: float      # disturbance force [N]
    y: float      # the LVDT filter's output [m]
    started: bool


OBSERVER_START = ObserverState(0.0, 0.0, 0.0, 0.0, False)


def transition(period: float, mass: float, alpha: float):
    """(F, B) of (O2)-(O3) over the state [x, v, f, y] and the acceleration input."""
    T, m, a = period, mass, alpha
    F = np.array([[1.0, T, 0.5 * T * T / m, 0.0],
                  [0.0, 1.0, T / m, 0.0],
                  [0.0, 0.0, 1.0, 0.0],
                  [a, a * T, a * 0.5 * T * T / m, 1.0 - a]])
    B = np.array([0.5 * T * T, T, 0.0, a * 0.5 * T * T])
    return F, B


@functools.lru_cache(maxsize=64)
def riccati(period: float, mass: float, alpha: float, position_noise: float,
            acceleration_noise: float, disturbance_rate: float):
    """The stationary Kalman filter of (O1)-(O4): (gain K, prior covariance P, posterior
    covariance) over [x, v, f, y]. ``position_noise`` [m] the reading's standard deviation,
    ``acceleration_noise`` [m/s²] the input's each sample, ``disturbance_rate`` [N/sqrt(s)] (0: no
    disturbance state: f is left out and stays 0)."""
    import scipy.linalg
    F, B = transition(period, mass, alpha)
    Q = acceleration_noise ** 2 * np.outer(B, B)
    Q[2, 2] += disturbance_rate ** 2 * period
    H = np.array([[0.0, 0.0, 0.0, 1.0]])
    R = np.array([[position_noise ** 2]])
    keep = [0, 1, 2, 3] if disturbance_rate > 0.0 else [0, 1, 3]
    Fk, Qk, Hk = F[np.ix_(keep, keep)], Q[np.ix_(keep, keep)], H[:, keep]
    # the y row is a filter of x, not noisy itself: a small floor keeps the equation regular
    Pk = scipy.linalg.solve_discrete_are(Fk.T, Hk.T, Qk + 1e-30 * np.eye(len(keep)), R)
    Kk = (Pk @ Hk.T / (Hk @ Pk @ Hk.T + R)).ravel()
    K = np.zeros(4)
    P = np.zeros((4, 4))
    K[keep] = Kk
    P[np.ix_(keep, keep)] = Pk
    post = P - np.outer(K, H @ P)
    return K, P, post


def observer_gain(period: float, mass: float, alpha: float, position_noise: float,
                  acceleration_noise: float, disturbance_rate: float) -> ObserverGain:
    """The observer's constants (:func:`riccati`'s gain)."""
    K = riccati(period, mass, alpha, position_noise, acceleration_noise, disturbance_rate)[0]
    return ObserverGain(period, alpha, float(K[0]), float(K[1]), float(K[2]), float(K[3]))


def noise_model(sensors, period: float, mass: float, area: float) -> tuple[float, float]:
    """The observer's noise model from the sensor chain the controller knows
    (:class:`.rig.SensorChainParams`): the LVDT reading's standard deviation [m] (white noise
    through the filter, plus quantization) and the acceleration input's [m/s²] (both transducers'
    noise through their filter and their quantization, times A_p/m_p), each floored."""
    from .sensors import filter_coefficient
    a_x = filter_coefficient(sensors.lvdt_filter_frequency, period)
    a_p = filter_coefficient(sensors.pressure_filter_frequency, period)
    var_x = sensors.lvdt_noise ** 2 * a_x / (2.0 - a_x) + sensors.lvdt_resolution ** 2 / 12.0
    var_p = sensors.pressure_noise ** 2 * a_p / (2.0 - a_p) + sensors.pressure_resolution ** 2 / 12.0
    return (max(math.sqrt(var_x), POSITION_NOISE_FLOOR),
            max(area * math.sqrt(2.0 * var_p) / mass, ACCELERATION_NOISE_FLOOR))


def design(params: ObserverParams, sensors, mass: float, area: float,
           period: float) -> ObserverGain:
    """The observer's gain for a sensor chain, the controller's mass and area, the period."""
    from .sensors import filter_coefficient
    noise_x, noise_a = noise_model(sensors, period, mass, area)
    return observer_gain(period, mass, filter_coefficient(sensors.lvdt_filter_frequency, period),
                         noise_x, noise_a, params.observer_disturbance_rate)


@kernel
def observer_step(g: ObserverGain, st: ObserverState, mass: float, accel_then: float,
                  accel_now: float, reading: float) -> ObserverState:
    """One sample: predict (O2)-(O3) over the period with the mean of the acceleration inputs
    (O1) at its two ends [m/s²], then correct with the LVDT ``reading`` [m]. The first sample
    starts the filter at the reading, at rest."""
    if not st.started:
        return ObserverState(reading, 0.0, 0.0, reading, True)
    T = g.T
    a = 0.5 * (accel_then + accel_now) + st.f / mass                                    # (O1)
    x = st.x + T * st.v + 0.5 * T * T * a                                                # (O2)
    v = st.v + T * a
    y = (1.0 - g.alpha) * st.y + g.alpha * x                                             # (O3)
    e = reading - y                                                                      # (O4)
    return ObserverState(x + g.k_x * e, v + g.k_v * e, st.f + g.k_f * e, y + g.k_y * e, True)


class MotionObserver:
    """The observer as a loop runs it: :meth:`update` with each reading and its sample's
    acceleration input gives the estimate at the reading's instant. ``set_params`` keeps the
    state."""

    def __init__(self, params: ObserverParams, sensors, mass: float, area: float, period: float):
        self.params, self.mass = params, mass
        self.gain = design(params, sensors, mass, area, period)
        self.state = OBSERVER_START
        self.accel_in = 0.0         # the previous sample's input (O1) [m/s²]

    def set_params(self, params: ObserverParams, sensors, mass: float, area: float,
                   period: float) -> None:
        state, accel = self.state, self.accel_in
        self.__init__(params, sensors, mass, area, period)
        self.state, self.accel_in = state, accel

    def update(self, reading: float, accel_now: float) -> ObserverState:
        """The estimate at this sample's reading [m]; ``accel_now`` [m/s²] the input (O1) of this
        sample's pressures."""
        self.state = observer_step(self.gain, self.state, self.mass, self.accel_in, accel_now,
                                   reading)
        self.accel_in = accel_now
        return self.state
