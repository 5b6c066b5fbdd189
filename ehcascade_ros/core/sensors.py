"""Sensor models: the LVDT and the two chamber pressure transducers.

Each reading is   filter(truth + bias + noise)   then quantized, in this order, where the filter is a
discrete first-order low-pass at the control rate (exact ZOH discretization of 1/(tau·s + 1)), and
it reaches the loops ``measurement_delay`` control periods late (a FIFO). All imperfections are off
by default (the reading is the truth). Noise comes from a generator seeded
with ``sensor_seed``, so a run with noise is reproducible bit for bit.

Pressure readings are absolute, as ``sensor_msgs/FluidPressure`` specifies: gauge model pressure plus
the plant's atmospheric pressure.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .kernel import kernel
from .plant import PlantState
from .rig import SensorParams


@dataclass
class Measurement:
    """One sample of the rig's sensors."""
    position: float      # LVDT [m]
    p_b_abs: float       # bottom-chamber transducer, absolute [Pa]
    p_t_abs: float       # top-chamber transducer, absolute [Pa]
    velocity: float      # ideal velocity sensor [m/s], NaN when there is none
    p_s_abs: float = math.nan   # supply-port transducer, absolute [Pa] (NaN: none)
    tick: int | None = None     # the hardware's sample index, where its clock paces the cycle
    stamp_ns: int | None = None   # the hardware's time of the sample [ns], where it gives one


def filter_coefficient(cutoff: float, period: float) -> float:
    """alpha of the ZOH-discretized first-order low-pass at ``cutoff`` [Hz] (1: no filter)."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff * period) if cutoff > 0.0 else 1.0


@kernel
def channel_read(bias: float, noisy: bool, noise: float, alpha: float, res: float, y: float,
                 has_y: bool, truth: float):
    """One reading: filter(truth + bias + noise) then quantized (noise: this sample's draw, used
    when ``noisy``). Returns (reading, filter state, filter started)."""
    val = truth + bias
    if noisy:
        val += noise
    if alpha < 1.0:
        y = val if not has_y else y + alpha * (val - y)
        has_y = True
        val = y
    if res > 0.0:
        val = res * quantum_count(val / res)
    return val, y, has_y


@kernel
def filtered(alpha: float, y: float, started: bool, value: float):
    """A first-order filter's next output as a channel's is (:func:`channel_read`: started at the
    first value): (output, started)."""
    if alpha >= 1.0 or not started:
        return value, True
    return y + alpha * (value - y), True


@kernel
def unfiltered(reading: float, previous: float, alpha: float, started: bool) -> float:
    """The reading before a first-order filter of coefficient ``alpha`` (the filter's exact
    inverse, (y_k - (1 - alpha)·y_k-1)/alpha, from this and the previous reading; the first as it
    is): what a controller that knows the transducers' filter takes instead of their lagging
    reading. It amplifies the noise by sqrt(1 + (1 - alpha)²)/alpha (1.3 at 1 kHz and 4 kHz)."""
    if alpha >= 1.0 or not started:
        return reading
    return (reading - (1.0 - alpha) * previous) / alpha


@kernel
def quantum_count(u: float) -> float:
    """round(u), halves to even (Python's round), as a float."""
    r = math.floor(u)
    d = u - r
    if d > 0.5 or (d == 0.5 and r % 2.0 != 0.0):
        r += 1.0
    return r


class _Channel:
    __slots__ = ('bias', 'noisy', 'res', 'alpha', 'y', 'has_y')

    def __init__(self, bias, noise, res, cutoff, period):
        self.bias, self.noisy, self.res = bias, noise > 0.0, res
        self.alpha = filter_coefficient(cutoff, period)
        self.y = 0.0
        self.has_y = False

    def read(self, truth: float, noise: float) -> float:
        val, self.y, self.has_y = channel_read(self.bias, self.noisy, noise, self.alpha, self.res,
                                               self.y, self.has_y, truth)
        return val


def noise_sigmas(params: SensorParams, supply: bool) -> tuple:
    """The noise standard deviations of the LVDT, bottom, top and supply channels (0: none)."""
    p = params.pressure_noise
    return params.lvdt_noise, p, p, p if supply else 0.0


class NoiseStream:
    """The sensors' noise: standard normal draws of a numpy Generator seeded with
    ``sensor_seed``, one per noisy channel a sample in the sensors' order (LVDT, bottom, top,
    supply; a channel without noise draws nothing), drawn :data:`BLOCK` at a time. The batch
    core's :func:`noise_table` draws the same sequence at once (a Generator's draws do not depend
    on how they are split into calls)."""

    BLOCK = 4096

    def __init__(self, seed: int, sigmas: tuple):
        self.rng = np.random.default_rng(seed)
        self.sigmas = sigmas
        self.noisy = [i for i, sd in enumerate(sigmas) if sd > 0.0]
        self._buf = np.empty(0)
        self._i = 0

    def sample(self) -> list:
        out = [0.0, 0.0, 0.0, 0.0]
        if self.noisy:
            if self._i + len(self.noisy) > len(self._buf):
                self._buf = np.concatenate([self._buf[self._i:],
                                            self.rng.standard_normal(self.BLOCK)])
                self._i = 0
            for i in self.noisy:
                out[i] = self.sigmas[i] * float(self._buf[self._i])
                self._i += 1
        return out


def noise_table(params: SensorParams, n: int, supply: bool) -> np.ndarray:
    """The noise of ``n`` samples as :class:`Sensors` draws it (:class:`NoiseStream`): an (n, 4)
    array."""
    out = np.zeros((n, 4))
    sig = noise_sigmas(params, supply)
    noisy = [i for i, sd in enumerate(sig) if sd > 0.0]
    if noisy:
        z = np.random.default_rng(params.sensor_seed).standard_normal(n * len(noisy))
        z = z.reshape(n, len(noisy))
        for j, i in enumerate(noisy):
            out[:, i] = sig[i] * z[:, j]
    return out


class Unfilter:
    """:func:`unfiltered` on the two chamber readings, with the previous ones kept."""

    def __init__(self, filter_frequency: float, period: float):
        self.alpha = filter_coefficient(filter_frequency, period)
        self.prev = (0.0, 0.0)
        self.started = False

    def __call__(self, p_b: float, p_t: float) -> tuple[float, float]:
        out = (unfiltered(p_b, self.prev[0], self.alpha, self.started),
               unfiltered(p_t, self.prev[1], self.alpha, self.started))
        self.prev, self.started = (p_b, p_t), True
        return out


class Sensors:
    """Reads a :class:`PlantState` once per control period."""

    def __init__(self, params: SensorParams, control_period: float, p_atm: float):
        self.params = params
        self.p_atm = p_atm
        self._noise = {}            # supply transducer or not -> its stream (one is used)
        sp = params
        self.lvdt = _Channel(sp.lvdt_bias, sp.lvdt_noise, sp.lvdt_resolution,
                             sp.lvdt_filter_frequency, control_period)
        self.pb = _Channel(sp.pressure_b_bias, sp.pressure_noise, sp.pressure_resolution,
                           sp.pressure_filter_frequency, control_period)
        self.pt = _Channel(sp.pressure_t_bias, sp.pressure_noise, sp.pressure_resolution,
                           sp.pressure_filter_frequency, control_period)
        self.ps = _Channel(sp.pressure_s_bias, sp.pressure_noise, sp.pressure_resolution,
                           sp.pressure_filter_frequency, control_period)
        self._delay = deque(maxlen=params.measurement_delay + 1)

    def read(self, st: PlantState, p_supply: float | None = None) -> Measurement:
        """The sensors' readings of a state (p_supply: the gauge pressure at the valve's P port,
        None when there is no supply transducer), ``measurement_delay`` periods late."""
        supply = p_supply is not None
        stream = self._noise.get(supply)
        if stream is None:
            stream = self._noise[supply] = NoiseStream(self.params.sensor_seed,
                                                       noise_sigmas(self.params, supply))
        n = stream.sample()
        m = Measurement(self.lvdt.read(st.x, n[0]), self.pb.read(st.p_b + self.p_atm, n[1]),
                        self.pt.read(st.p_t + self.p_atm, n[2]),
                        st.v if self.params.ideal_velocity else math.nan,
                        self.ps.read(p_supply + self.p_atm, n[3]) if p_supply is not None
                        else math.nan)
        self._delay.append(m)
        return self._delay[0]
