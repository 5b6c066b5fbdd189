"""Reference trajectories: the analytic derivatives agree with the trajectory itself."""

import math

import numpy as np
import pytest

from ehcascade_ros.core.reference import Reference, ReferenceParams
from ehcascade_ros.core.spec import ParamError, build

KINDS = [
    dict(kind='sine'),
    dict(kind='sine', ramp_time=0.13, phase=0.4),
    dict(kind='step', step_time=0.1, rise_time=0.05, amplitude=0.02),
    dict(kind='multisine'),
    dict(kind='multisine', multisine_phases=(0.3, -1.0)),
    dict(kind='multisine', multisine_form='band', multisine_band=(1.0, 40.0), amplitude=0.005),
    dict(kind='sweep', sweep_law='linear'),
    dict(kind='sweep', sweep_law='exponential', sweep_start_frequency=2.0, sweep_end_frequency=30.0),
    dict(kind='constant', offset=0.003),
]


def _times(p):
    # avoid the instants where a derivative of the envelope jumps (one-sided limits there)
    ts = np.linspace(0.01, 1.19, 97)
    bad = [p.ramp_time, p.step_time, p.step_time + p.rise_time, p.sweep_time]
    return [t for t in ts if all(abs(t - b) > 2e-3 for b in bad)]


@pytest.mark.parametrize('values', KINDS, ids=lambda v: '-'.join(str(x) for x in v.values()))
def test_derivatives_match_central_differences(values):
    """Each analytic derivative equals the central difference of the one below it.

    Tolerance: the central difference has error h²/6·|next derivative| with h = 1e-6 s, ~1e-9 of
    the jerk's scale for a 30 Hz sine; rounding adds eps·|y|/h ~ 2e-10·|y|/µs. 1e-5 relative to the
    derivative's peak covers both with margin."""
    p = build(ReferenceParams, values)
    ref = Reference(p)
    h = 1e-6
    ts = _times(p)
    samples = np.array([ref(t) for t in ts])
    peaks = np.max(np.abs(samples), axis=0) + 1e-30
    for t, s in zip(ts, samples):
        lo, hi = ref(t - h), ref(t + h)
        for n in range(3):
            num = (hi[n] - lo[n]) / (2 * h)
            assert num == pytest.approx(s[n + 1], abs=1e-5 * peaks[n + 1]), (t, n)


def test_sine_ramps_in_and_then_is_the_sine():
    ref = Reference(ReferenceParams())
    assert ref(0.0) == (0.0, 0.0, 0.0, 0.0)
    for t in (0.25, 0.5, 1.0):
        w = 2 * math.pi * 5.0
        x, v, a, j = ref(t)
        assert x == pytest.approx(0.01 * math.sin(w * t), abs=1e-15)
        assert v == pytest.approx(0.01 * w * math.cos(w * t), abs=1e-13)
        assert a == pytest.approx(-0.01 * w * w * math.sin(w * t), abs=1e-11)
        assert j == pytest.approx(-0.01 * w ** 3 * math.cos(w * t), abs=1e-9)
    assert ref.amplitude() == 0.01


def test_smooth_step_reaches_its_height_with_zero_derivatives():
    ref = Reference(build(ReferenceParams, dict(kind='step', amplitude=0.02, offset=-0.01)))
    assert ref(0.0) == (-0.01, 0.0, 0.0, 0.0)
    end = ref(0.1 + 0.05)
    assert end[0] == pytest.approx(0.01) and end[1:] == (0.0, 0.0, 0.0)
    mid = ref(0.125)
    assert mid[0] == pytest.approx(0.0, abs=1e-15)      # symmetric polynomial: half way at half time


def test_csv_profile(tmp_path):
    f = tmp_path / 'profile.csv'
    ts = np.linspace(0.0, 1.0, 201)
    xs = 0.005 * np.sin(2 * math.pi * 2.0 * ts)
    f.write_text('time,position\n' + '\n'.join(f'{t!r},{x!r}' for t, x in zip(ts.tolist(), xs.tolist())) + '\n')
    ref = Reference(build(ReferenceParams, dict(kind='csv', csv_file=str(f))))
    w = 2 * math.pi * 2.0
    for t in (0.2, 0.37, 0.8):
        x, v, a, j = ref(t)
        assert x == pytest.approx(0.005 * math.sin(w * t), abs=1e-9)      # quintic spline, 5 ms knots
        assert v == pytest.approx(0.005 * w * math.cos(w * t), abs=1e-6)
        assert a == pytest.approx(-0.005 * w * w * math.sin(w * t), rel=1e-3, abs=1e-5)
    assert ref(2.0)[1:] == (0.0, 0.0, 0.0)                                # held after the end
    assert ref.amplitude() == pytest.approx(0.005, rel=1e-4)


@pytest.mark.parametrize('text,msg', [
    ('t,x\n0,0\n', 'header'),
    ('time,position\n0,0\n1,1\n', 'at least 6'),
    ('time,position\n' + '\n'.join(f'{i},0' for i in range(6)) + '\n3,0\n', 'increase'),
    ('time,position\n0,0\n1,abc\n', 'line 3'),
])
def test_bad_csv_is_refused_naming_the_file(tmp_path, text, msg):
    f = tmp_path / 'bad.csv'
    f.write_text(text)
    with pytest.raises(ParamError, match=msg) as exc:
        Reference(build(ReferenceParams, dict(kind='csv', csv_file=str(f))))
    assert 'bad.csv' in str(exc.value)


def test_missing_csv_is_refused():
    with pytest.raises(ParamError, match='nonexistent.csv'):
        Reference(build(ReferenceParams, dict(kind='csv', csv_file='/nonexistent.csv')))


def _fine(ref, period, f_max):
    t = np.linspace(0.0, period, int(200 * f_max * period) + 1)
    return np.array([ref(float(u)).x for u in t])


def test_a_band_multisine_lies_on_its_grid_and_its_peak_is_the_amplitude():
    """Components on multiples of 1/period inside the band, at most multisine_count of them, the
    slow ones of equal displacement below the corner; the peak of x_d over a period (on a grid
    10x finer than the one the peak was scaled on) is the amplitude, to the bound of a peak
    between grid points 1/20 of the fastest period apart: at most 1/cos(pi/20) = 1.0125 of it."""
    p = build(ReferenceParams, dict(kind='multisine', multisine_form='band',
                                    multisine_band=(2.0, 90.0), multisine_count=12,
                                    multisine_period=0.5, amplitude=0.006, ramp_time=0.0))
    ref = Reference(p)
    f = np.array(ref.params.multisine_frequencies)
    a = np.abs(ref.params.multisine_amplitudes)
    assert 2.0 <= f.min() and f.max() <= 90.0 and len(f) <= 12 and len(set(f)) == len(f)
    assert np.allclose(f * 0.5, np.round(f * 0.5), atol=1e-12)
    slow = f <= 5.0
    assert np.allclose(a[slow], a[slow][0]) and np.all(np.diff(a[~slow]) < 0)
    peak = np.max(np.abs(_fine(ref, 0.5, f.max())))
    assert 0.006 * (1 - 1e-9) <= peak <= 0.006 / math.cos(math.pi / 20), peak
    assert ref.amplitude() == 0.006


def test_schroeder_phases_lower_the_crest_factor():
    """The same components with Schroeder's phases have a lower crest factor (peak over RMS)
    than with zero phases, and below 2 (a sine's is 1.41; zero phases give about 3 here)."""
    freqs = tuple(float(k) for k in range(1, 21))
    amps = tuple(0.001 for _ in freqs)
    base = dict(kind='multisine', multisine_frequencies=freqs, multisine_amplitudes=amps,
                multisine_phases=(), ramp_time=0.0)
    crest = {}
    for law in ('given', 'schroeder'):
        x = _fine(Reference(build(ReferenceParams, dict(base, multisine_phase_law=law))), 1.0,
                  20.0)
        crest[law] = np.max(np.abs(x)) / np.sqrt(np.mean(x ** 2))
    assert crest['schroeder'] < 2.0 < crest['given'], crest


@pytest.mark.parametrize('values, word', [
    (dict(multisine_band=(50.0, 10.0)), 'multisine_band'),
    (dict(multisine_band=(1.0, 2.0, 3.0)), 'multisine_band'),
    (dict(multisine_phases=(0.0, 0.0, 0.0, 0.0)), 'multisine_phases'),
])
def test_bad_multisine_settings_are_refused_naming_the_parameter(values, word):
    with pytest.raises(ParamError, match=word):
        build(ReferenceParams, dict(kind='multisine', **values))


def test_the_excitation_period_is_the_trajectory_s():
    """excitation_period: a sine's 1/frequency, a band multisine's multisine_period, a component
    multisine's 1/gcd of its frequencies (2.5, 5, 7.5 Hz: 0.4 s), none for incommensurate
    components, a step or a sweep; checked against the trajectory: it repeats after the period
    (to 1e-9 of its amplitude) and not after 0.4 of it."""
    import dataclasses as dc
    from ehcascade_ros.core.reference import excitation_period
    p = dc.replace(ReferenceParams(), ramp_time=0.0)
    cases = [(p, 0.2),
             (dc.replace(p, kind='multisine', multisine_frequencies=(2.5, 5.0, 7.5)), 0.4),
             (dc.replace(p, kind='multisine', multisine_form='band', multisine_period=0.5,
                         multisine_band=(2.0, 40.0), multisine_count=8), 0.5)]
    for params, want in cases:
        period = excitation_period(params)
        assert period == pytest.approx(want, rel=1e-12), params
        ref = Reference(params)
        t = np.linspace(0.3, 1.3, 101)
        x = np.array([ref(v).x for v in t])
        amp = np.max(np.abs(x))
        assert np.max(np.abs(np.array([ref(v + period).x for v in t]) - x)) < 1e-9 * amp
        assert np.max(np.abs(np.array([ref(v + 0.4 * period).x for v in t]) - x)) > 0.01 * amp
    for params in (dc.replace(p, kind='multisine', multisine_frequencies=(2.0, math.pi)),
                   dc.replace(p, kind='step'), dc.replace(p, kind='sweep')):
        assert excitation_period(params) is None, params.kind
