"""Eq (18)'s check of the configured sliding gain (core.robust_check): the verdict, K_min against an
independent evaluation of eq (18), the box's sources; the last test runs the rig (ROS) for the
force loop's start-up warning."""

import dataclasses
import itertools
import json
import subprocess

import numpy as np
import pytest

from ehcascade_ros.core.config import designed_values
from ehcascade_ros.core.force_loop import ForceLoopParams
from ehcascade_ros.core.gain_design import Envelope, Uncertainty
from ehcascade_ros.core.robust_check import check_eq18, uncertainty_box
from ehcascade_ros.tools.graph import find_executable

from helpers import CONFIG, controller_files


def designed_force_loop() -> ForceLoopParams:
    """The force loop as it starts by default: the rate-aware design at 2 kHz (K = k_o·Φ)."""
    v, _ = designed_values('force_loop', {})
    return dataclasses.replace(ForceLoopParams(), K=v['K'], k_o=v['k_o'])


def eq18_numpy(m: ForceLoopParams, unc: Uncertainty, env: Envelope, levels: int = 5) -> float:
    """K_min of eq (18), written out here from eqs (3), (4), (9), (10): f_F, g_F on a grid of the
    envelope (x_p over the stroke, v_p, p_L, Ḟ_pd each signed) and of the parameter box (``levels``
    values of each ± range, its corners among them), numpy throughout."""
    A, span = m.A_p, m.p_S - m.p_R
    x = np.linspace(-0.5 * env.stroke, 0.5 * env.stroke, 21)[:, None, None, None]
    v = np.linspace(-env.max_velocity, env.max_velocity, 11)[None, :, None, None]
    pL = np.linspace(-env.max_load_pressure, env.max_load_pressure, 13)[None, None, :, None] * span
    dF = np.array([-env.max_dF_pd, 0.0, env.max_dF_pd])[None, None, None, :]
    vb, vt = m.V_b + A * x, m.V_t - A * x

    def f_F(beta, C_L):                                          # (9) with (3)
        return A * (-beta * v * (A / vb + A / vt) - beta * C_L * pL * (1 / vb + 1 / vt))

    def g_F(beta, C_v, p_S, sgn):                                # (10) with (4)
        arg = np.clip(1.0 - pL * sgn / (p_S - m.p_R), 0.0, None)
        return A * beta * C_v * np.sqrt((p_S - m.p_R) / 2.0) * np.sqrt(arg) * (1 / vb + 1 / vt)

    f_hat = f_F(m.beta_e, m.C_L)
    sup = np.max(np.abs(dF - f_hat))                             # sup |Ḟ_pd - f̂_F|
    grid = [np.linspace(1 - u, 1 + u, levels) for u in (unc.beta_e, unc.C_v, unc.p_S, unc.C_L)]
    delta_f, ratios = 0.0, []
    for kb, kc, ks, kl in itertools.product(*grid):
        delta_f = max(delta_f, np.max(np.abs(f_hat - f_F(m.beta_e * kb, m.C_L * kl))))
        for sgn in (-1.0, 1.0):
            g_hat = g_F(m.beta_e, m.C_v, m.p_S, sgn)
            g = g_F(m.beta_e * kb, m.C_v * kc, m.p_S * ks, sgn)
            ok = (g > 0) & (g_hat > 0)
            ratios.append((g_hat[ok] / g[ok]).min(initial=np.inf))
            ratios.append(1.0 / (g_hat[ok] / g[ok]).max(initial=0.0))
    delta_g = max(1.0, 1.0 / min(ratios))                        # (19): 1/δ_g <= ĝ/g <= δ_g
    return delta_g * (env.eta + delta_f) + abs(1.0 - delta_g) * sup


#: the two evaluations' agreement: the extremes of eq (18)'s terms lie on the envelope's and the
#: box's corners (f_F is linear in v_p, p_L and each parameter and its 1/V' terms are largest at
#: the stroke ends; ĝ/g does not depend on x_p and is monotonic in p_L and each parameter), which
#: both grids hold, so they agree to the rounding of the sums (~1e-15 relative) - 1e-9 leaves room
AGREEMENT = 1e-9


def test_the_default_box_does_not_meet_eq18_and_its_layer_would_exceed_the_actuator():
    """On the default box (beta_e ±30 %, C_v ±10 %, p_S ±20 %, C_L ±100 %) and envelope the
    designed K = k_o·Φ = 2.4e6 N/s is below K_min ≈ 1e7 N/s, and K_min/k_o is a layer wider than
    the actuator's whole pressure force A_p·(p_S - p_R) = 10.08 kN."""
    m = designed_force_loop()
    unc, sources = uncertainty_box()
    c = check_eq18(m, unc, Envelope(), sources)
    assert c.K_min == pytest.approx(eq18_numpy(m, unc, Envelope()), rel=AGREEMENT)
    assert c.K == m.k_o * m.phi and c.K < c.K_min
    assert not c.met and not c.reachable and c.status == 'not met (out of reach)'
    assert c.phi_needed == pytest.approx(c.K_min / m.k_o, rel=1e-15)
    assert c.actuator_force == pytest.approx(4.8e-4 * 21e6, rel=1e-15)
    assert c.phi_needed > c.actuator_force
    text = c.verdict()
    assert 'NOT met' in text and 'out of reach' in text
    for name, pct in (('beta_e', 30), ('C_v', 10), ('p_S', 20), ('C_L', 100)):
        assert f'{name} ±{pct} % (default estimate)' in text
    assert f'{c.K_min:.4g} N/s' in text and f'{c.phi_needed:.4g} N' in text


def test_a_small_box_meets_eq18_with_the_designed_gain():
    """±5 % on every parameter: K_min (checked against the numpy evaluation) below the designed K."""
    m = designed_force_loop()
    unc = Uncertainty(0.05, 0.05, 0.05, 0.05)
    c = check_eq18(m, unc)
    assert c.K_min == pytest.approx(eq18_numpy(m, unc, Envelope()), rel=AGREEMENT)
    assert c.met and c.status == 'met' and c.K >= c.K_min
    assert c.verdict().startswith('eq (18) met')


def test_a_box_between_is_reachable_by_a_wider_layer():
    """±15 %: not met at Φ = 3000 N, but the layer it needs is within the actuator's force; with
    that Φ (K = k_o·Φ as the design sets it) the check is met."""
    m = designed_force_loop()
    unc = Uncertainty(0.15, 0.15, 0.15, 0.15)
    c = check_eq18(m, unc)
    assert not c.met and c.reachable and c.status == 'not met (reachable)'
    wider = dataclasses.replace(m, phi=c.phi_needed, K=m.k_o * c.phi_needed)
    assert check_eq18(wider, unc).met


def identified_file(tmp_path):
    f = tmp_path / 'identified.json'
    f.write_text(json.dumps({'estimates': {
        'beta_e': dict(value=1.0e9, low=0.96e9, high=1.03e9, identified=True),
        'C_v': dict(value=2.0e-8, low=1.9e-8, high=2.05e-8, identified=True),
        'C_L': dict(value=2.0e-13, low=0.0, high=5.0e-13, identified=False)}}))
    return f


def test_the_box_from_an_identified_file_names_its_source(tmp_path):
    """identify --json's 95 % intervals give the box where identified (the wider side, as a
    fraction), the default estimate elsewhere, and a value given wins over both."""
    f = identified_file(tmp_path)
    unc, src = uncertainty_box(str(f))
    assert unc.beta_e == pytest.approx(0.04) and unc.C_v == pytest.approx(0.05)
    assert unc.p_S == Uncertainty().p_S and unc.C_L == Uncertainty().C_L
    assert src['beta_e'] == f'identified, {f}' and src['C_L'] == 'default estimate'
    unc, src = uncertainty_box(str(f), given=dict(beta_e=0.1))
    assert unc.beta_e == 0.1 and src['beta_e'] == 'given'
    unc, src = uncertainty_box(str(f))
    assert f'beta_e ±4 % (identified, {f})' in check_eq18(designed_force_loop(), unc,
                                                         sources=src).verdict()


def test_the_rig_warns_once_at_start_up_naming_the_box_and_its_sources(tmp_path, ws_env):
    """The composed rig with the robust cascade and eq18_bounds_from an identified file: the force
    loop says once, at WARN, that eq (18) is not met, with the core check's figures (the box from
    the file where identified, the default estimate elsewhere) - the same text as the core's -
    and its recorded /diagnostics carry the verdict and K_min."""
    from ehcascade_ros.recording.run import load_run
    f = identified_file(tmp_path)
    short = tmp_path / 'short.yaml'
    short.write_text(f'plant:\n  ros__parameters:\n    duration: 0.1\n'
                     f'force_loop:\n  ros__parameters:\n    eq18_bounds_from: {str(f)!r}\n')
    record = tmp_path / 'run.mcap'
    args = [find_executable(ws_env, 'rig'), '--record', str(record), '--ros-args']
    for p in [CONFIG / 'scenarios' / 'nominal.yaml'] + controller_files('robust') + [short]:
        args += ['--params-file', str(p)]
    out = subprocess.run(args, env=ws_env, capture_output=True, text=True, timeout=120,
                         start_new_session=True)
    assert out.returncode == 0, out.stderr + out.stdout
    lines = [ln for ln in (out.stderr + out.stdout).splitlines() if 'eq (18)' in ln]
    unc, src = uncertainty_box(str(f))
    expect = check_eq18(designed_force_loop(), unc, Envelope(), src).verdict()
    assert len(lines) == 1 and lines[0].startswith('[WARN]'), lines
    assert lines[0].endswith(f'[force_loop]: {expect}'), (lines[0], expect)
    assert f'beta_e ±4 % (identified, {f})' in lines[0] and 'p_S ±20 % (default estimate)' in lines[0]
    diag = load_run(record).diagnostics['force_loop']
    K_min = check_eq18(designed_force_loop(), unc, Envelope(), src).K_min
    assert diag['eq18'] == 'not met' and diag['eq18_K_min_N_s'] == f'{K_min:.6g}', diag
