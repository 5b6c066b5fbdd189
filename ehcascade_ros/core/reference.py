"""Reference trajectories x_d(t) with analytic first three derivatives.

Kinds: ``constant``, ``step`` (C³ smooth step, 7th-order polynomial over ``rise_time``), ``sine``,
``multisine`` and ``sweep`` (linear or exponential chirp), the periodic ones with a raised-cosine
ramp-in of the amplitude over ``ramp_time``, and ``csv`` (a position profile from a file, through a
quintic interpolating spline, so x_d is C⁴ between its knots and the three derivatives exist).

The derivatives are exact (Leibniz rule on envelope × carrier); where the envelope's second or third
derivative jumps (the end of the ramp) the value returned is the one-sided limit from the right.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from typing import NamedTuple

from .kernel import kernel
from .spec import ParamError, param

TWO_PI = 2.0 * math.pi


class RefSample(NamedTuple):
    x: float   # x_d [m]
    v: float   # dx_d/dt [m/s]
    a: float   # d²x_d/dt² [m/s²]
    j: float   # d³x_d/dt³ [m/s³]


@kernel
def shift_reference(r: RefSample, h: float) -> RefSample:
    """The reference h [s] from the sample r, by its Taylor series to the third derivative (R1):
    the remainder is at most max|x⁗_d|·h⁴/24, below 1e-10 m for a few periods at 2 kHz on the
    default 10 mm, 5 Hz sine, 4 µm at 10 ms."""
    return RefSample(r.x + h * (r.v + 0.5 * h * (r.a + h * r.j / 3.0)),
                     r.v + h * (r.a + 0.5 * h * r.j), r.a + h * r.j, r.j)


@dataclass(frozen=True)
class ReferenceParams:
    """Read-only while running: changing a trajectory mid-run would step the command."""

    kind: str = param('sine', '', 'trajectory kind',
                      choices=('constant', 'step', 'sine', 'multisine', 'sweep', 'csv'), read_only=True)
    offset: float = param(0.0, 'm', 'position offset (constant level; start of a step)', lo=-1.0,
                          hi=1.0, read_only=True)
    amplitude: float = param(0.010, 'm', 'amplitude (sine, sweep); step height', lo=-1.0, hi=1.0,
                             source='paper', read_only=True)
    frequency: float = param(5.0, 'Hz', 'sine frequency', lo=0.0, hi=1000.0, source='estimate', read_only=True)
    phase: float = param(0.0, 'rad', 'sine phase at t = 0', lo=-10.0, hi=10.0, read_only=True)
    ramp_time: float = param(0.2, 's', 'raised-cosine ramp-in of the amplitude (0: none)', lo=0.0,
                             hi=1.0e4, source='estimate', read_only=True)
    step_time: float = param(0.1, 's', 'step start', lo=0.0, hi=1.0e6, read_only=True)
    rise_time: float = param(0.05, 's', 'step rise time (C3 polynomial)', lo=0.0, lo_open=True,
                             hi=1.0e4, read_only=True)
    multisine_frequencies: tuple = param((2.0, 5.0, 11.0), 'Hz', 'multisine component frequencies',
                                         lo=0.0, hi=1000.0, read_only=True)
    multisine_amplitudes: tuple = param((0.004, 0.004, 0.002), 'm', 'multisine component amplitudes',
                                        lo=-1.0, hi=1.0, read_only=True)
    multisine_phases: tuple = param((0.0, 0.0, 0.0), 'rad', 'multisine component phases at t = 0 '
                                    '(phase law given; components without one have 0)', lo=-100.0,
                                    hi=100.0, read_only=True)
    multisine_phase_law: str = param('given', '', 'multisine phases: given (multisine_phases) or '
                                     'schroeder (a low crest factor from the amplitudes, '
                                     'phi_k = -2 pi sum_{l<k} (k - l) A_l^2 / sum A^2)',
                                     choices=('given', 'schroeder'), read_only=True)
    multisine_form: str = param('components', '', 'multisine by components (the frequency, '
                                'amplitude and phase lists) or by band (multisine_count '
                                'components log-spaced over multisine_band on multiples of '
                                '1/multisine_period, amplitudes by multisine_spectrum, Schroeder '
                                'phases, the peak of x_d - offset scaled to amplitude)',
                                choices=('components', 'band'), read_only=True)
    multisine_band: tuple = param((1.0, 150.0), 'Hz', 'band multisine: its lowest and highest '
                                  'component', lo=0.0, lo_open=True, hi=1000.0, read_only=True)
    multisine_count: int = param(24, '1', 'band multisine: number of components (fewer where the '
                                 'band holds fewer multiples of 1/multisine_period)', lo=1, hi=500,
                                 read_only=True)
    multisine_period: float = param(1.0, 's', 'band multisine: its period (components on '
                                    'multiples of 1/period)', lo=0.0, lo_open=True, hi=1.0e4,
                                    read_only=True)
    multisine_spectrum: str = param('acceleration', '', 'band multisine: the amplitude law above '
                                    'multisine_corner_frequency: equal displacement, velocity '
                                    '(1/f) or acceleration (1/f^2) per component; equal '
                                    'displacement below', choices=('displacement', 'velocity',
                                                                   'acceleration'),
                                    read_only=True)
    multisine_corner_frequency: float = param(5.0, 'Hz', 'band multisine: where the amplitude '
                                              'law starts (an estimate: slow components carry '
                                              'the stroke, fast ones the dynamics)', lo=0.0,
                                              lo_open=True, hi=1000.0, source='estimate',
                                              read_only=True)
    sweep_start_frequency: float = param(1.0, 'Hz', 'chirp start frequency', lo=0.0, lo_open=True,
                                         hi=1000.0, read_only=True)
    sweep_end_frequency: float = param(20.0, 'Hz', 'chirp end frequency (held after sweep_time)',
                                       lo=0.0, lo_open=True, hi=1000.0, read_only=True)
    sweep_time: float = param(1.0, 's', 'chirp duration', lo=0.0, lo_open=True, hi=1.0e6, read_only=True)
    sweep_law: str = param('linear', '', 'chirp frequency law', choices=('linear', 'exponential'), read_only=True)
    csv_file: str = param('', '', 'CSV profile with header "time,position" (s, m); used by kind csv', read_only=True)

    def validate(self) -> None:
        if len(self.multisine_frequencies) != len(self.multisine_amplitudes):
            raise ParamError('multisine_frequencies and multisine_amplitudes differ in length')
        if len(self.multisine_phases) > len(self.multisine_frequencies):
            raise ParamError('multisine_phases has more entries than multisine_frequencies')
        lo, hi = (tuple(self.multisine_band) + (0.0, 0.0))[:2]
        if len(self.multisine_band) != 2 or not lo < hi:
            raise ParamError(f'multisine_band must be [lowest, highest] Hz with lowest < '
                             f'highest, got {list(self.multisine_band)}')
        if self.kind == 'csv' and not self.csv_file:
            raise ParamError('kind csv needs csv_file')


@kernel
def _ramp(t: float, T: float) -> tuple[float, float, float, float]:
    """Raised-cosine envelope w = (1 - cos(pi·t/T))/2 on [0, T], 1 after, and its 3 derivatives."""
    if T <= 0.0 or t >= T:
        return 1.0, 0.0, 0.0, 0.0
    if t <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    c = math.pi / T
    s, co = math.sin(c * t), math.cos(c * t)
    return 0.5 * (1.0 - co), 0.5 * c * s, 0.5 * c * c * co, -0.5 * c * c * c * s


@kernel
def _leibniz(w, y) -> tuple[float, float, float, float]:
    """Derivatives 0..3 of the product w·y from those of w and y."""
    return (w[0] * y[0], w[1] * y[0] + w[0] * y[1], w[2] * y[0] + 2.0 * w[1] * y[1] + w[0] * y[2],
            w[3] * y[0] + 3.0 * w[2] * y[1] + 3.0 * w[1] * y[2] + w[0] * y[3])


@kernel
def _sine(t, A, f, ph):
    w = TWO_PI * f
    s, c = math.sin(w * t + ph), math.cos(w * t + ph)
    return A * s, A * w * c, -A * w * w * s, -A * w * w * w * c


@kernel
def _chirp_phase(t, f0, f1, T, linear):
    if linear:
        k = (f1 - f0) / T
        if t <= T:
            return TWO_PI * (f0 * t + 0.5 * k * t * t), TWO_PI * (f0 + k * t), TWO_PI * k, 0.0
        phT = TWO_PI * (f0 * T + 0.5 * k * T * T)
        return phT + TWO_PI * f1 * (t - T), TWO_PI * f1, 0.0, 0.0
    lr = math.log(f1 / f0) / T
    if t <= T:
        f = f0 * math.exp(lr * t)
        return TWO_PI * (f - f0) / lr, TWO_PI * f, TWO_PI * f * lr, TWO_PI * f * lr * lr
    phT = TWO_PI * (f1 - f0) / lr
    return phT + TWO_PI * f1 * (t - T), TWO_PI * f1, 0.0, 0.0


@kernel
def _smooth_step(t, t0, T, h):
    if t <= t0:
        return 0.0, 0.0, 0.0, 0.0
    if t >= t0 + T:
        return h, 0.0, 0.0, 0.0
    u = (t - t0) / T
    u2, u3 = u * u, u * u * u
    # s(u) = 35u⁴ - 84u⁵ + 70u⁶ - 20u⁷: zero 1st-3rd derivatives at both ends
    s = u3 * u * (35.0 - 84.0 * u + 70.0 * u2 - 20.0 * u3)
    ds = u3 * (140.0 - 420.0 * u + 420.0 * u2 - 140.0 * u3)
    d2 = u2 * (420.0 - 1680.0 * u + 2100.0 * u2 - 840.0 * u3)
    d3 = u * (840.0 - 5040.0 * u + 8400.0 * u2 - 4200.0 * u3)
    return h * s, h * ds / T, h * d2 / (T * T), h * d3 / (T * T * T)


class Reference:
    """Evaluates a :class:`ReferenceParams` trajectory at any time t [s]."""

    def __init__(self, params: ReferenceParams):
        self.source = params
        self.params = resolved(params) if params.kind == 'multisine' else params
        self._spline = None
        if params.kind == 'csv':
            self._spline, self._t_start, self._t_end = load_csv_profile(params.csv_file)

    def amplitude(self) -> float:
        """The amplitude errors are expressed against [m] (for % of amplitude)."""
        p = self.params
        if p.kind == 'multisine' and self.source.multisine_form == 'band':
            return abs(self.source.amplitude)
        if p.kind == 'multisine':
            return sum(abs(a) for a in p.multisine_amplitudes)
        if p.kind == 'csv':
            import numpy as np
            ts = np.linspace(self._t_start, self._t_end, 2001)
            xs = self._spline(ts)
            return float(np.max(np.abs(xs - p.offset)))
        if p.kind == 'constant':
            return abs(p.offset)
        return abs(p.amplitude)

    def __call__(self, t: float) -> RefSample:
        p = self.params
        if p.kind == 'csv':
            tt = min(max(t, self._t_start), self._t_end)
            if t != tt:
                return RefSample(float(self._spline(tt)), 0.0, 0.0, 0.0)
            return RefSample(*(float(self._spline(tt, nu)) for nu in range(4)))
        return reference_sample(p, t)


@kernel
def reference_sample(p: ReferenceParams, t: float) -> RefSample:
    """x_d and its three derivatives at t [s] for every kind but csv (a spline, evaluated by
    :class:`Reference`)."""
    k = p.kind
    if k == 'constant':
        return RefSample(p.offset, 0.0, 0.0, 0.0)
    if k == 'step':
        y = _smooth_step(t, p.step_time, p.rise_time, p.amplitude)
        return RefSample(p.offset + y[0], y[1], y[2], y[3])
    w = _ramp(t, p.ramp_time)
    if k == 'sine':
        y = _sine(t, p.amplitude, p.frequency, p.phase)
    elif k == 'multisine':
        y0 = y1 = y2 = y3 = 0.0
        for A, f, ph in zip(p.multisine_amplitudes, p.multisine_frequencies,
                            p.multisine_phases):
            c0, c1, c2, c3 = _sine(t, A, f, ph)
            y0 += c0
            y1 += c1
            y2 += c2
            y3 += c3
        y = (y0, y1, y2, y3)
    else:  # sweep
        ph, d1, d2, d3 = _chirp_phase(t, p.sweep_start_frequency, p.sweep_end_frequency,
                                      p.sweep_time, p.sweep_law == 'linear')
        s, c = math.sin(ph), math.cos(ph)
        A = p.amplitude
        y = (A * s, A * c * d1, A * (-s * d1 * d1 + c * d2),
             A * (-c * d1 * d1 * d1 - 3.0 * s * d1 * d2 + c * d3))
    x = _leibniz(w, y)
    return RefSample(p.offset + x[0], x[1], x[2], x[3])


def band_components(p: ReferenceParams) -> tuple[list[float], list[float]]:
    """A band multisine's frequencies [Hz] (log-spaced over the band, on multiples of
    1/period, each once) and relative amplitudes (by the spectrum law above the corner)."""
    import numpy as np
    f0 = 1.0 / p.multisine_period
    lo, hi = p.multisine_band
    k_lo, k_hi = max(1, math.ceil(lo / f0 - 1e-9)), math.floor(hi / f0 + 1e-9)
    if k_hi < k_lo:
        raise ParamError(f'multisine_band {list(p.multisine_band)} Hz holds no multiple of '
                         f'1/multisine_period = {f0:g} Hz')
    ks = np.unique(np.round(np.geomspace(k_lo, k_hi, p.multisine_count)).astype(int))
    freqs = [float(k * f0) for k in ks]
    power = {'displacement': 0, 'velocity': 1, 'acceleration': 2}[p.multisine_spectrum]
    fc = p.multisine_corner_frequency
    amps = [(fc / max(f, fc)) ** power for f in freqs]
    return freqs, amps


def schroeder_phases(amplitudes) -> list[float]:
    """Schroeder's phases for a multisine of these amplitudes (M. R. Schroeder, IEEE Trans.
    Inf. Theory 16, 1970): phi_k = -2 pi sum_{l<k} (k - l) p_l, p_l the components' power
    shares: a crest factor near that of a sine sweep."""
    total = sum(a * a for a in amplitudes)
    shares = [a * a / total for a in amplitudes]
    return [-TWO_PI * sum((k - l) * shares[l] for l in range(k)) for k in range(len(shares))]


def excitation_period(p: ReferenceParams) -> float | None:
    """The period [s] a trajectory repeats with once ramped in (a sine's, a band multisine's, a
    component multisine's whose frequencies are multiples of a common one to 1 µHz), or None."""
    if p.kind == 'sine' and p.frequency > 0.0:
        return 1.0 / p.frequency
    if p.kind != 'multisine':
        return None
    if p.multisine_form == 'band':
        return p.multisine_period
    micro = [round(f * 1e6) for f in p.multisine_frequencies if f > 0.0]
    if not micro or any(abs(m - f * 1e6) > 1e-3 for m, f in zip(micro, [
            f for f in p.multisine_frequencies if f > 0.0])):
        return None
    return 1e6 / math.gcd(*micro)


def resolved(p: ReferenceParams) -> ReferenceParams:
    """A multisine as the kernels evaluate it: its components listed, each with its phase (a
    band's components built and its peak scaled to ``amplitude``; Schroeder's phases put in)."""
    import dataclasses

    import numpy as np
    if p.multisine_form == 'band':
        freqs, amps = band_components(p)
    else:
        freqs, amps = list(p.multisine_frequencies), list(p.multisine_amplitudes)
    if p.multisine_form == 'band' or p.multisine_phase_law == 'schroeder':
        phases = schroeder_phases(amps) if any(amps) else [0.0] * len(amps)
    else:
        phases = list(p.multisine_phases) + [0.0] * (len(freqs) - len(p.multisine_phases))
    if p.multisine_form == 'band':
        # the peak of the sum over one period, on a grid 20 points per period of the fastest
        # component (the sum's peak between grid points is within 1.3 % of it: cos(pi/20))
        T = p.multisine_period
        t = np.linspace(0.0, T, int(20 * max(freqs) * T) + 1)
        y = sum(a * np.sin(TWO_PI * f * t + ph) for a, f, ph in zip(amps, freqs, phases))
        peak = float(np.max(np.abs(y)))
        amps = [p.amplitude * a / peak for a in amps]
    return dataclasses.replace(p, multisine_form='components', multisine_phase_law='given',
                               multisine_frequencies=tuple(freqs),
                               multisine_amplitudes=tuple(amps),
                               multisine_phases=tuple(float(x) for x in phases))


def load_csv_profile(path: str):
    """Read a ``time,position`` CSV (s, m) into a quintic spline; refuses bad files with a reason."""
    import numpy as np
    from scipy.interpolate import make_interp_spline
    try:
        with open(path, newline='') as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise ParamError(f'csv_file {path!r}: {exc.strerror}') from None
    if not rows or [c.strip() for c in rows[0][:2]] != ['time', 'position']:
        raise ParamError(f'csv_file {path!r}: first line must be the header "time,position"')
    ts, xs = [], []
    for n, row in enumerate(rows[1:], start=2):
        try:
            t, x = float(row[0]), float(row[1])
        except (ValueError, IndexError):
            raise ParamError(f'csv_file {path!r} line {n}: expected two numbers, got {row!r}') from None
        if not (math.isfinite(t) and math.isfinite(x)):
            raise ParamError(f'csv_file {path!r} line {n}: non-finite value')
        ts.append(t)
        xs.append(x)
    if len(ts) < 6:
        raise ParamError(f'csv_file {path!r}: needs at least 6 points for a quintic spline')
    if any(b <= a for a, b in zip(ts, ts[1:])):
        raise ParamError(f'csv_file {path!r}: time must increase strictly')
    return make_interp_spline(np.array(ts), np.array(xs), k=5), ts[0], ts[-1]
