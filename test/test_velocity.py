"""The LVDT differentiator (core.velocity) against its own frequency response. No ROS."""

import math

import numpy as np
import pytest

from ehcascade_ros.core.velocity import VelocityEstimator, VelocityParams

RATE = 2000.0       # Hz
FREQUENCY = 5.0     # Hz, the shipped test signal's


def measured_response(params: VelocityParams, f: float, rate: float) -> complex:
    """The estimator's velocity over the true derivative at ``f`` [Hz], sampled at ``rate`` [Hz]:
    a 1 mm sine, the least-squares fit over whole periods after the start-up transient (the
    filter's decay, e^(-w·t) with w = 2π·400 1/s, is below 1e-40 after 0.1 s)."""
    T, W = 1.0 / rate, 2.0 * math.pi * f
    est = VelocityEstimator(params, T)
    t = np.arange(int(round(1.0 * rate))) * T
    v = np.array([est.update(1e-3 * math.sin(W * tk), math.nan) for tk in t])
    k = t >= 0.2
    basis = np.column_stack([np.cos(W * t[k]), np.sin(W * t[k])])
    c_cos, c_sin = np.linalg.lstsq(basis, v[k], rcond=None)[0]
    # v = Re(G·e^(jWt))·1e-3·W against the true derivative 1e-3·W·cos(W·t)
    return complex(c_cos, -c_sin) / (1e-3 * W)


def continuous_response(params: VelocityParams, f: float, rate: float, image: int = 0) -> complex:
    """The continuous-time path at W_k = 2π(f + image·rate), over jW_k·X: the backward hold (x_k
    over the period that ends at t_k: a zero-order hold advanced by T), the filter
    w²·s/(s² + 2ζws + w²), the average over the period (reported at its end: half a sample's delay).
    The sampled loop's response is exactly the sum of these over every image, so image 0 is the
    prediction and the others' magnitudes bound how far the samples may differ from it."""
    T = 1.0 / rate
    w, z = 2.0 * math.pi * params.velocity_filter_frequency, params.velocity_filter_damping
    W = 2.0 * math.pi * (f + image * rate)
    s = 1j * W
    hold = (1.0 - np.exp(-s * T)) / (s * T) * np.exp(s * T)
    average = (1.0 - np.exp(-s * T)) / (s * T)
    return complex(hold * (w * w * s / (s * s + 2.0 * z * w * s + w * w)) * average
                   / (2j * math.pi * f))


def test_the_differentiator_passes_5_hz_at_its_frequency_responses_gain():
    """At 5 Hz and 2 kHz the velocity's gain is the continuous-time path's (1 - 1.8e-4: the
    filter's w²/(w² + W²) and the hold's and the average's sinc), within the aliases' bound
    (2.3e-4, the images' terms summed); the end-of-period velocity read 0.878."""
    p = VelocityParams(velocity_source='lvdt')
    measured = measured_response(p, FREQUENCY, RATE)
    predicted = continuous_response(p, FREQUENCY, RATE)
    aliases = sum(abs(continuous_response(p, FREQUENCY, RATE, k))
                  for k in range(-2000, 2001) if k)
    assert aliases < 1e-3               # the bound is small against the 12 % it must tell apart
    assert abs(abs(measured) - abs(predicted)) <= aliases, (abs(measured), abs(predicted), aliases)
    assert abs(measured) == pytest.approx(1.0, abs=abs(1.0 - abs(predicted)) + aliases)


@pytest.mark.parametrize('f', (1.0, 20.0, 100.0))
def test_the_differentiator_follows_its_frequency_response_across_the_band(f):
    """Gain and phase at 1, 20, 100 Hz within the aliases' bound of the continuous-time path."""
    p = VelocityParams(velocity_source='lvdt')
    measured = measured_response(p, f, RATE)
    predicted = continuous_response(p, f, RATE)
    aliases = sum(abs(continuous_response(p, f, RATE, k)) for k in range(-2000, 2001) if k)
    assert abs(measured - predicted) <= aliases, (measured, predicted, aliases)
