"""adaptive_robust: the valve step and the adapted estimates, without ROS (the targets against the
other controllers are test_targets.py's).

Every run here is the deterministic in-process runner on the rig's measured sensors."""

import math

import numpy as np
import pytest

from ehcascade_ros.core.config import layered_params
from ehcascade_ros.core.force_loop import ForceLoopParams, force_law
from ehcascade_ros.core.gain_design import INNER_GAIN_UNCERTAINTY
from ehcascade_ros.core.rig import C_V_DEFAULT
from ehcascade_ros.core.runner import Scenario, run_scenario

from helpers import scenario

SWITCHES_OFF = dict(position_loop=dict(friction_adaptation=False, acceleration_output='model',
                                       friction_smoothing_velocity=0.002),
                    force_loop=dict(valve_step=False, valve_gain_adaptation=False, phi=3000.0))


def _files(name, controller, gains='rate_aware', ideal=False):
    return [str(f) for f in scenario(name, controller, gains, ideal=ideal).files]


def _with(files, overrides, name='custom', controller=''):
    values = {node: dict(v) for node, v in layered_params(files).items()}
    for node, vals in overrides.items():
        values.setdefault(node, {}).update(vals)
    return Scenario.from_values(values, name, controller)


def test_switched_off_it_is_the_paper_robust_law_bit_for_bit():
    """The valve step and both adaptations off, and the robust law's Φ and friction smoothing:
    every sample equals the robust cascade's (both designed for the rate and the
    latency). Each part switched on alone changes the run (so the comparison can fail)."""
    robust = run_scenario(scenario('cv_friction', 'robust')).series
    files = _files('cv_friction', 'adaptive_robust')
    off = run_scenario(_with(files, SWITCHES_OFF)).series
    for key in ('x', 'current', 'F_pd', 'dF_pd', 'S'):
        assert np.array_equal(off[key], robust[key]), key
    assert np.all(off['friction_scale'] == 1.0) and np.all(off['valve_gain_scale'] == 1.0)
    for node, switch, on in (('force_loop', 'valve_step', True),
                             ('force_loop', 'valve_gain_adaptation', True),
                             ('position_loop', 'friction_adaptation', True)):
        one = {n: dict(v) for n, v in SWITCHES_OFF.items()}
        one[node][switch] = on
        assert not np.array_equal(run_scenario(_with(files, one)).series['current'],
                                  robust['current']), switch


def test_force_law_with_unit_scale_and_no_valve_step_is_eq16():
    """The law's new arguments at their neutral values give eq (16)'s numbers exactly."""
    p = ForceLoopParams()
    args = (0.003, 0.12, 11.2e6, 9.9e6, 500.0, 2.0e5, 1.0)
    assert force_law(p, *args) == force_law(p, *args, valve_gain_scale=1.0, accel=3.0)


def test_the_valve_step_leads_by_the_spool_model_time_constant():
    """(V1): the lead is (2ζ_v/ω_v)·A_p·β_e·(A_p/V_b' + A_p/V_t')·a/ĝ_F, so it is linear in the
    acceleration and zero at rest; checked against the formula written out."""
    p = ForceLoopParams(valve_step=True)
    base = force_law(ForceLoopParams(), 0.0, 0.1, 11e6, 10e6, 400.0, 1e5, 1.0)
    out = force_law(p, 0.0, 0.1, 11e6, 10e6, 400.0, 1e5, 1.0, accel=8.0)
    A = p.A_p
    tau = 2 * p.valve_damping / (2 * math.pi * p.valve_frequency)
    expected = tau * A * p.beta_e * (A / p.V_b + A / p.V_t) * 8.0 / out.g_F
    assert out.i_valve == pytest.approx(expected, rel=1e-12)
    assert out.current == pytest.approx(base.current + expected, rel=1e-12)
    assert force_law(p, 0.0, 0.1, 11e6, 10e6, 400.0, 1e5, 1.0, accel=0.0).current == base.current


@pytest.mark.parametrize('plant, key, truth', [
    (dict(C_v=1.1 * C_V_DEFAULT), 'valve_gain_scale', 1.1),
    (dict(F_c=300.0, F_s=400.0, sigma_v=2000.0), 'friction_scale', 2.0),
    (dict(F_c=75.0, F_s=100.0, sigma_v=500.0), 'friction_scale', 0.5)])
def test_an_estimate_converges_to_a_constant_mismatch(plant, key, truth):
    """One mismatch at a time, the estimate over the last 0.2 s of the 1.2 s run is near it, and
    the other estimate near 1. Tolerances are twice the floor measured with no mismatch at all
    (the nominal rig on its measured sensors: friction scale within 5.7 % of 1, valve gain scale
    within 1.0 %: the transducers' noise moves them, and they absorb what the valve step leaves
    of the spool's lag at each reversal): friction 11.4 % absolute, valve gain 2 % (measured:
    valve gain 0.5 % off 1.1, friction 2.3 % off 2 and 6.2 % off 0.5; the others 5.7 % and
    1.0 %)."""
    floor = dict(friction_scale=0.057, valve_gain_scale=0.010)
    sc = _with(_files('nominal', 'adaptive_robust'), dict(plant=plant), 'one', 'adaptive_robust')
    s = run_scenario(sc).series
    tail = s['t'] >= 1.0
    assert np.all(np.abs(s[key][tail] - truth) <= 2 * floor[key]), (key, s[key][tail][[0, -1]])
    other = 'friction_scale' if key == 'valve_gain_scale' else 'valve_gain_scale'
    assert np.all(np.abs(s[other][tail] - 1.0) <= 2 * floor[other]), (other,
                                                                       s[other][tail][[0, -1]])


def test_projection_keeps_the_estimates_in_their_bounds():
    """Truth outside the bounds (friction x2 with the scale capped at 1.5, C_v x1.1 with the valve
    gain capped at 1.05): every sample's estimate stays inside, and each reaches its bound and
    ends within 0.5 % of it (the measurement noise moves it inwards now and then)."""
    sc = _with(_files('nominal', 'adaptive_robust'),
               dict(plant=dict(F_c=300.0, F_s=400.0, sigma_v=2000.0, C_v=1.1 * C_V_DEFAULT),
                    position_loop=dict(friction_scale_max=1.5),
                    force_loop=dict(valve_gain_scale_max=1.05)), 'bounds', 'adaptive_robust')
    s = run_scenario(sc).series
    f, g = s['friction_scale'], s['valve_gain_scale']
    assert np.all((f >= 0.4) & (f <= 1.5)) and np.all((g >= 0.7) & (g <= 1.05))
    assert f.max() == 1.5 and f[-1] >= 1.5 - 0.005 and g.max() == 1.05 and g[-1] >= 1.05 - 0.005


def test_the_papers_boundary_layer_leaves_a_small_margin():
    """The finding behind Φ = 3500 N: with the paper's simulation gains under its simulation
    conditions the nominal model's inner loop limit-cycles once K is raised by less than 1.3
    (measured: stable to 1.18x, ringing at ~220 Hz from 1.2x), so a bulk modulus 30 % above the
    estimate would make it ring."""
    from ehcascade_ros.core.gain_design import inner_loop_gain_margin
    values = layered_params(_files('nominal', 'robust', 'simulation', ideal=True))
    assert inner_loop_gain_margin(values, largest=1.4) < INNER_GAIN_UNCERTAINTY


def test_the_limit_cycle_detector_on_signals_with_and_without_one():
    """limit_cycles on built signals: a 5 Hz command at 1 A with a ring above 100 Hz of a known
    amplitude (on exact FFT bins, so the spectrum's peaks are the amplitudes' ratio), white noise
    of 0.01 A. A ring of 0.6 A (above half the 5 Hz peak) is one, 0.4 A is not; 2 A at 90 Hz is
    below the band it watches; a ring that dies within the settling samples is not."""
    from ehcascade_ros.core.gain_design import limit_cycles
    rate, n = 2000.0, 4000                       # 2 s: 0.5 Hz bins
    t = np.arange(n) / rate
    noise = 0.01 * np.random.default_rng(1).standard_normal(n)

    def signal(ring, f_ring=220.0, until=None):
        r = ring * np.sin(2 * np.pi * f_ring * t)
        if until is not None:
            r[until:] = 0.0
        return np.sin(2 * np.pi * 5.0 * t) + r + noise
    assert not limit_cycles(signal(0.0), rate, 0)
    assert limit_cycles(signal(0.6), rate, 0)
    assert not limit_cycles(signal(0.4), rate, 0)
    assert limit_cycles(signal(0.6, 120.0), rate, 0)
    assert not limit_cycles(signal(2.0, 90.0), rate, 0)
    assert not limit_cycles(signal(2.0, until=1000), rate, 1000)


RATES_AND_DELAYS = [(2000.0, 0), (2000.0, 1), (4000.0, 1), (1000.0, 1), (500.0, 1)]
#: at 500 Hz with a period of command delay a plant whose β_e is 30 % above the estimate trips the
#: following-error limit: not the inner loop's gain (K lowered to 0.6x trips as well, K raised to
#: 1.3x does not; the manual, Control)
BETA_E_LIMIT = pytest.mark.xfail(strict=True, reason='500 Hz with a command delay: the cascade '
                                 'does not hold a β_e 30 % above its estimate')


def _ringing(tmp_path, controller, rate, d):
    """rings(force_loop=..., plant=...): does the closed loop limit-cycle or trip with these
    values changed; and the scenario's designed K and plant β_e."""
    from ehcascade_ros.core.gain_design import limit_cycles
    extra = tmp_path / 'rate.yaml'
    extra.write_text(f'/**:\n  ros__parameters:\n    control_rate: {rate}\n'
                     f'    command_delay: {d}\n')
    values = layered_params([str(f) for f in scenario('nominal', controller,
                                                       extra=[extra]).files])
    base = Scenario.from_values(values, 'margin', controller)

    def rings(force_loop=None, plant=None):
        v = {node: dict(vals) for node, vals in values.items()}
        v['force_loop'].update(force_loop or {})
        v['plant'].update(plant or {})
        sc = Scenario.from_values(v, 'margin', controller)
        r = run_scenario(sc)
        settle = int(round(2.0 * sc.report.metrics_start * rate))
        return r.metrics.get('interlock') or limit_cycles(r.series['current'], rate, settle)
    return rings, base.force.K, base.plant.beta_e


@pytest.mark.parametrize('controller', ['adaptive_robust', 'robust'])
@pytest.mark.parametrize('rate,d', RATES_AND_DELAYS)
def test_the_inner_loop_keeps_its_gain_margin_in_the_closed_loop(tmp_path, controller, rate, d):
    """The rate-aware design's force loop (K/Φ = k_o of (G1)) keeps the gain margin the eq (18)
    design's bound asks of the inner loop, INNER_GAIN_UNCERTAINTY (β_e 30 % above its estimate
    raises the loop's gain by that much, and no estimate adapts it), checked in the closed loop:
    the nonlinear plant with the rig's sensors and the controllers, K raised by that factor,
    neither limit-cycles nor trips. The check can fail: K raised 4x makes the same loop ring
    (measured: it starts between 1.4x at 500 Hz and 3.1x at 1 kHz, the manual's table)."""
    rings, K, _ = _ringing(tmp_path, controller, rate, d)
    assert not rings(force_loop=dict(K=K * INNER_GAIN_UNCERTAINTY))
    assert rings(force_loop=dict(K=K * 4.0))


@pytest.mark.parametrize('controller', ['adaptive_robust', 'robust'])
@pytest.mark.parametrize('rate,d', [p if p != (500.0, 1) else pytest.param(*p, marks=BETA_E_LIMIT)
                                    for p in RATES_AND_DELAYS])
def test_a_bulk_modulus_at_its_bound_neither_rings_nor_trips(tmp_path, controller, rate, d):
    """The plant's β_e 30 % above the controllers' estimate (INNER_GAIN_UNCERTAINTY): the
    closed loop neither limit-cycles nor trips."""
    rings, _, beta_e = _ringing(tmp_path, controller, rate, d)
    assert not rings(plant=dict(beta_e=beta_e * INNER_GAIN_UNCERTAINTY))


def test_projection_holds_only_an_outward_rate():
    """(A2)/(V2)'s Proj: at a bound an outward rate is zeroed (and reported), an inward one acts;
    inside, the Euler step; the result is clipped to the interval."""
    from ehcascade_ros.core.projection import projected_step
    assert projected_step(2.2, 5.0, 0.4, 2.2, 0.01) == (2.2, 0.0, True)
    assert projected_step(2.2, -5.0, 0.4, 2.2, 0.01) == (2.2 - 0.05, -5.0, False)
    assert projected_step(0.4, -1.0, 0.4, 2.2, 0.01) == (0.4, 0.0, True)
    assert projected_step(1.0, 3.0, 0.4, 2.2, 0.1) == (1.3, 3.0, False)
    assert projected_step(2.19, 5.0, 0.4, 2.2, 0.01) == (2.2, 5.0, False)     # clipped on the way
