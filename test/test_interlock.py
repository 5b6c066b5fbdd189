"""Interlock and input-plausibility logic of the core (no ROS)."""

import math

import numpy as np
import pytest

from ehcascade_ros.core.inputs import InputLimits, check_measurement, check_values
from ehcascade_ros.core.interlock import Interlock, InterlockParams, following_reference
from ehcascade_ros.core.reference import Reference, ReferenceParams
from ehcascade_ros.core.runner import run_scenario

from helpers import scenario

ATM = 101325.0


@pytest.mark.parametrize('x,pb,pt,xd,what,tag', [
    (0.0495, 10e6, 10e6, 0.0495, 'position ', '(position_limit)'),
    (-0.06, 10e6, 10e6, None, 'position ', '(position_limit)'),
    (math.nan, 10e6, 10e6, None, 'position ', '(position_limit)'),
    (0.0, 23.5e6, 10e6, 0.0, 'bottom-chamber pressure', '(pressure_max)'),
    (0.0, 10e6, -ATM + 5e3, 0.0, 'top-chamber pressure', '(pressure_min)'),
    (0.01, 10e6, 10e6, 0.0, 'following error', '(position_error_limit)'),
])
def test_each_limit_trips_with_a_reason_naming_it(x, pb, pt, xd, what, tag):
    """The reason starts with the quantity and ends with the exact parameter tag ('position'
    alone would also match '(position_error_limit)')."""
    il = Interlock(InterlockParams())
    reason = il.check_sample(x, pb, pt, ATM, xd)
    assert reason is not None and reason.startswith(what) and reason.endswith(tag), reason


def test_inside_every_limit_nothing_trips_and_disabling_works():
    il = Interlock(InterlockParams())
    assert il.check_sample(0.0485, 22.9e6, 2e4, ATM, 0.0440) is None
    off = Interlock(InterlockParams(interlocks=False))
    assert off.check_sample(0.3, 99e6, -ATM, ATM, 0.0) is None
    assert off.check_command(math.nan) is not None     # a NaN never reaches the valve


def test_trip_latches_the_first_reason_and_reset_needs_the_cause_gone():
    il = Interlock(InterlockParams())
    assert il.trip('first', 0.1) and not il.trip('second', 0.2)
    assert il.reason == 'first' and il.trips == 1 and il.tripped_at == 0.1
    ok, msg = il.reset('position 0.06 m outside ...')
    assert not ok and 'still present' in msg and il.tripped
    ok, msg = il.reset(None)
    assert ok and not il.tripped and 'first' in msg
    assert il.reset(None) == (False, 'no interlock is tripped')


def test_runner_trips_on_a_reference_beyond_the_position_limit_and_holds():
    """A step to 50 mm (beyond the 49 mm limit): the position interlock trips, the valve goes to
    null, the actuator comes to rest inside the stroke, the run ends trip_end_after later."""
    import tempfile
    from pathlib import Path
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / 'step.yaml'
        f.write_text('reference:\n  ros__parameters:\n    kind: step\n    amplitude: 0.05\n'
                     '    step_time: 0.05\n    rise_time: 0.1\n'
                     'plant:\n  ros__parameters:\n    position_error_limit: 0.05\n')
        res = run_scenario(scenario('nominal', 'robust', extra=[f]))
    assert res.metrics['interlock'].endswith('(position_limit)'), res.metrics['interlock']
    s = res.series
    assert np.max(np.abs(s['x'])) < 0.051
    # the trip: the first sample the plant measured beyond the 49 mm limit
    i_trip = np.nonzero(np.abs(s['x_meas']) > 0.049)[0][0]
    t_trip, T = s['t'][i_trip], 1 / 2000.0
    # ended by the interlock trip_end_after (0.5 s) later, to the sample (the run stops at the
    # first sample whose successor is 0.5 s after the trip)
    assert abs(s['t'][-1] - (t_trip + InterlockParams().trip_end_after)) <= T
    # the valve at null: the spool, commanded 0 A from the trip on, settles at the valve's own
    # rate (240 Hz, time constant about 1 ms): below 1e-6 of its stroke 25 ms after the trip
    assert np.max(np.abs(s['spool'][s['t'] > t_trip + 0.025])) < 1e-6
    tail = s['t'] > s['t'][-1] - 0.05
    assert np.max(np.abs(s['v'][tail])) < 1e-3     # at rest (leakage creep only)


@pytest.mark.parametrize('pos,pb,pt,vel,what', [
    (math.nan, 1e7, 1e7, None, 'LVDT position'),
    (0.2, 1e7, 1e7, None, 'max_position'),
    (0.0, -5.0, 1e7, None, 'negative absolute'),
    (0.0, 1e7, math.inf, None, 'top-chamber'),
    (0.0, 1e7, 9e7, None, 'max_pressure'),
    (0.0, 1e7, 1e7, math.inf, 'velocity'),
])
def test_implausible_measurements_are_named(pos, pb, pt, vel, what):
    reason = check_measurement(InputLimits(), pos, pb, pt, vel)
    assert reason is not None and what in reason


def test_plausible_measurements_pass():
    assert check_measurement(InputLimits(), 0.05, 2.1e7, 1e5, math.nan) is None
    assert check_values(F_pd=1.0, dF_pd=-3.0) is None
    assert 'dF_pd' in check_values(F_pd=1.0, dF_pd=math.nan)


def test_a_late_reference_is_carried_forward_not_compared_stale():
    """A reference sample that reached the plant late (seen once in the composed rig over DDS: the
    newest one 30 ms old) must not be compared as it is: on the nominal 10 mm, 5 Hz sine a 10 ms
    old x_d differs from the true one by up to 3 mm, most of the 5 mm following-error limit. Carried
    along its own derivatives it agrees to the Taylor remainder max|x⁗_d|·Δt⁴/24."""
    ref = Reference(ReferenceParams(kind='sine', amplitude=0.010, frequency=5.0, ramp_time=0.0))
    w = 2 * math.pi * 5.0
    max_age, dt_max = 0.0105, 0.010
    worst_stale = worst_carried = 0.0
    for t_ref in np.linspace(0.0, 0.2, 401):
        for dt in (0.0005, 0.002, 0.005, 0.010):
            t = t_ref + dt
            exact = ref(t).x
            carried = following_reference(t, t_ref, ref(t_ref), max_age)
            worst_stale = max(worst_stale, abs(ref(t_ref).x - exact))
            worst_carried = max(worst_carried, abs(carried - exact))
    bound = 0.010 * w ** 4 * dt_max ** 4 / 24           # 4.1 µm
    assert worst_stale > 2.5e-3                         # what the old comparison would have seen
    # within the remainder bound (1e-9: rounding), and not trivially far inside it: the sine's
    # x⁗ reaches its maximum on this grid, so the worst case is the bound's order, not 10x below
    assert worst_carried <= bound * (1 + 1e-9) and worst_carried > bound / 10
    r = ref(0.1)
    assert following_reference(0.1, 0.1, r, max_age) == r.x          # on time: itself
    assert following_reference(0.1 + 0.011, 0.1, r, max_age) is None  # too old: no check
