"""The supply/return line model against known physics, and the paper's accumulator claim."""

import dataclasses
import math

import numpy as np
import pytest

from ehcascade_ros.core.lines import LineModel, LineParams
from ehcascade_ros.core.runner import run_scenario
from ehcascade_ros.core.spec import build

from helpers import CONFIG, scenario


def _frequencies(model: LineModel, y0: np.ndarray) -> np.ndarray:
    """Natural frequencies [Hz] of the linearized model at y0 (no valve flow), from the Jacobian of
    its own rhs by central differences."""
    n = len(y0)
    J = np.empty((n, n))
    for i in range(n):
        d = np.zeros(n)
        d[i] = 1e-3 * max(1.0, abs(y0[i]))
        J[:, i] = (model.rhs(y0 + d, 0.0, 0.0) - model.rhs(y0 - d, 0.0, 0.0)) / (2 * d[i])
    ev = np.linalg.eigvals(J)
    f = np.sort(np.abs(ev.imag[ev.imag > 1e-3])) / (2 * math.pi)
    return f


def _one_hose(**over):
    """The supply side reduced to one 3.048 m hose: the valve-side hose 1 cm, tiny port volume,
    no accumulators, negligible friction."""
    base = dict(supply_lines=True, hose_length_valve=0.01, port_volume=1e-9,
                accumulator_location='none', fluid_viscosity=1e-7, line_segments=10)
    base.update(over)
    return build(LineParams, base)


def _korteweg(p: LineParams) -> float:
    """Wave speed [m/s] in an elastic-walled line, Korteweg's form, written from the parameters
    and not from the model: c = sqrt(beta/rho) / sqrt(1 + beta·D/(E·e)), where the hose's
    effective wall modulus stands for E·e/D (a thin wall of modulus E and thickness e round a
    bore D: its volume grows by dV/V = dp·D/(E·e))."""
    return math.sqrt(p.oil_bulk_modulus / p.fluid_density) / math.sqrt(
        1.0 + p.oil_bulk_modulus / p.hose_wall_bulk_modulus)


@pytest.mark.parametrize('k', [1, 2])
def test_open_closed_line_has_its_quarter_wave_modes(k):
    """Pump end open (a huge volume holds its pressure), valve end closed: f_k = (2k-1)·c/(4L),
    with c = sqrt(beta/rho) corrected for the wall compliance (Korteweg).

    Tolerance: an N-segment lumped ladder has f_k/f_exact = sin(theta)/theta with
    theta = (2k-1)·pi/(4N) (its dispersion), plus 0.5 % for the 1 cm second hose and residual
    friction: 0.60 % for k = 1 and 1.42 % for k = 2 at N = 10."""
    p = _one_hose(pump_volume=1e3)
    m = LineModel(p)
    y0 = m.initial_state()
    y0[m.sl[0]] = 10e6                       # below the relief: the relief valve is closed
    f = _frequencies(m, y0)
    c, L = _korteweg(p), p.hose_length_pump       # not the model's own formula
    exact = (2 * k - 1) * c / (4 * L)
    theta = (2 * k - 1) * math.pi / (4 * p.line_segments)
    tol = (1 - math.sin(theta) / theta) + 0.005
    supply = f[f < 10 * c / L]               # the supply side's modes (the return side has its own)
    got = min(supply, key=lambda x: abs(x - exact))
    assert got == pytest.approx(exact, rel=tol)


@pytest.mark.parametrize('k', [1, 2])
def test_closed_closed_line_has_its_half_wave_modes(k):
    """Both ends closed (a tiny pump volume, relief shut): f_k = k·c/(2L); tolerance as above with
    theta = k·pi/(2N): 0.91 % for k = 1, 2.14 % for k = 2."""
    p = _one_hose(pump_volume=1e-9)
    m = LineModel(p)
    y0 = m.initial_state()
    y0[m.sl[0]] = 10e6
    f = _frequencies(m, y0)
    c, L = _korteweg(p), p.hose_length_pump       # not the model's own formula
    exact = k * c / (2 * L)
    theta = k * math.pi / (2 * p.line_segments)
    tol = (1 - math.sin(theta) / theta) + 0.005
    got = min(f, key=lambda x: abs(x - exact))
    assert got == pytest.approx(exact, rel=tol)


def test_wall_compliance_lowers_the_wave_speed():
    """The model's wave speed against Korteweg's, for the default hose and for a steel tube
    (E = 200 GPa, 1.5 mm wall, 12.7 mm bore: E·e/D = 23.6 GPa, c = 1312 m/s in this oil)."""
    rigid = _one_hose(hose_wall_bulk_modulus=1e16)
    soft = _one_hose()
    steel = _one_hose(hose_wall_bulk_modulus=200e9 * 1.5e-3 / 12.7e-3)
    assert rigid.wave_speed() == pytest.approx(math.sqrt(1.6e9 / 870.0), rel=1e-6)
    for p in (soft, steel):
        assert p.wave_speed() == pytest.approx(_korteweg(p), rel=1e-12)
    assert steel.wave_speed() == pytest.approx(1312.4, abs=0.5)
    assert soft.wave_speed() < 0.6 * rigid.wave_speed()


def test_valve_closure_gives_the_joukowsky_surge():
    """Rigid wall, steady flow Q through a 3.048 m line into the valve, which closes at t = 0:
    the valve-end pressure jumps by rho·c·dv (dv = Q/A) until the wave returns after 2L/c.

    Measured as the mean rise over 0.3..0.8 of 2L/c with 60 segments (the lumped chain rings at its
    cut-off frequency around the front); tolerance 3 %, the friction-free ladder's mean plateau
    error at that resolution being well under 1 %. (Viscosity 1e-7 m²/s: the laminar pressure drop
    over the line is then 0.02 % of the surge.)"""
    # one uniform 3.048 m line of 60 segments: both hoses 1.524 m, no accumulator between them
    p = _one_hose(hose_wall_bulk_modulus=1e16, pump_volume=1e3, line_segments=30,
                  hose_length_pump=1.524, hose_length_valve=1.524)
    m = LineModel(p)
    A = math.pi * p.hose_bore ** 2 / 4
    Q = 2e-4                                  # 12 L/min: dv = 0.705 m/s
    y = m.initial_state()
    ps, qs, pr, qr = m.sl
    y[ps] = 10e6
    y[qs] = Q
    c, L, rho = p.wave_speed(), p.hose_length_pump + p.hose_length_valve, p.fluid_density
    T2 = 2 * L / c
    h = T2 / 4000
    ts, port = [], []
    t = 0.0
    while t < T2:
        k1 = m.rhs(y, 0.0, 0.0)
        k2 = m.rhs(y + 0.5 * h * k1, 0.0, 0.0)
        k3 = m.rhs(y + 0.5 * h * k2, 0.0, 0.0)
        k4 = m.rhs(y + h * k3, 0.0, 0.0)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += h
        ts.append(t)
        port.append(m.port_pressures(y)[0])
    ts, port = np.array(ts), np.array(port)
    window = (ts > 0.3 * T2) & (ts < 0.8 * T2)
    rise = np.mean(port[window]) - 10e6
    assert rise == pytest.approx(rho * c * Q / A, rel=0.03)


def test_accumulator_compliance_follows_the_gas_law():
    """Above its precharge an accumulator adds V_gas/(n·p) of compliance: checked against the
    change of its oil volume V0·(1 - (p0/p)^(1/n)) between two pressures."""
    from ehcascade_ros.core.lines import accumulator_capacitance
    V0, p0, n, atm = 1e-3, 14e6, 1.4, 101325.0

    def oil(pg):
        return V0 * (1 - ((p0 + atm) / (pg + atm)) ** (1 / n))
    for pg in (15e6, 18e6, 21e6):
        dp = 1e3
        num = (oil(pg + dp) - oil(pg - dp)) / (2 * dp)
        assert accumulator_capacitance(pg, V0, p0, n, atm) == pytest.approx(
            num, rel=1e-6)
    assert accumulator_capacitance(13e6, V0, p0, n, atm) == 0.0


def _experiment(name, controller, seconds=0.6):
    f = CONFIG / 'scenarios' / f'{name}.yaml'
    sc = scenario('nominal', controller, gains='experiment', extra=[f])
    sc.run = dataclasses.replace(sc.run, duration=seconds)
    return run_scenario(sc)


def test_close_coupled_accumulators_reduce_the_supply_port_ripple():
    """The paper's point about its rig: accumulators on the manifold, a hose away from the valve,
    do little for the pressure at the valve's supply port; close-coupled to the valve they smooth
    it. Same gains, same reference, robust cascade."""
    far = _experiment('experiment', 'robust').metrics['supply_ripple_mpa']
    near = _experiment('experiment_close_coupled', 'robust').metrics['supply_ripple_mpa']
    assert near < 0.7 * far, (near, far)
    assert far > 0.05                 # the lines do make a visible ripple at the port


def test_fixed_step_integration_with_lines_converges():
    """The line states ride in the same RK4 as the actuator. Against 32 steps a period (converged:
    8 steps differ from it by 60 Pa), the default 4 steps stay within 0.1 µm in position and 5 kPa at
    the supply port, about 1 % of the 0.6 MPa ripple the experiment scenario measures."""
    from ehcascade_ros.core.plant import Plant
    sc = scenario('nominal', 'robust', gains='experiment',
                  extra=[CONFIG / 'scenarios' / 'experiment.yaml'])
    cur = run_scenario(sc, steps=500).series['current']
    out = {}
    for n in (4, 32):
        pl = Plant(dataclasses.replace(sc.plant, integration_steps=n), 1 / 2000, lines=sc.lines)
        xs, ps = [], []
        for c in cur:
            pl.advance(float(c))
            xs.append(pl.state.x)
            ps.append(pl.supply_port_pressure())
        out[n] = np.array(xs), np.array(ps)
    assert np.max(np.abs(out[4][0] - out[32][0])) < 1e-7
    assert np.max(np.abs(out[4][1] - out[32][1])) < 5e3


def test_measured_supply_pressure_reaches_the_force_law():
    """With supply_pressure measured the force loop uses the supply transducer's p_S in g_F (a
    lower supply gives a smaller g_F, so a larger current for the same demand)."""
    from ehcascade_ros.core.force_loop import ForceLoop, ForceLoopParams
    nominal = ForceLoop(ForceLoopParams(), 5e-4)
    measured = ForceLoop(ForceLoopParams(supply_pressure='measured'), 5e-4)
    atm = 101325.0
    args = (0.0, 0.05, 0.0, 0.0, 11e6 + atm, 10e6 + atm, 400.0, 2e5)
    a = nominal.step(*args)
    b = measured.step(*args, p_s_abs=16.8e6 + atm)
    assert b.g_F < a.g_F and abs(b.current) > abs(a.current)
    with pytest.raises(ValueError, match='supply'):
        ForceLoop(ForceLoopParams(supply_pressure='measured'), 5e-4).step(*args)


def test_measurement_delay_holds_the_readings_back():
    from ehcascade_ros.core.plant import PlantState
    from ehcascade_ros.core.rig import SensorParams
    from ehcascade_ros.core.sensors import Sensors
    from helpers import IDEAL_SENSORS
    s = Sensors(build(SensorParams, {**IDEAL_SENSORS, 'measurement_delay': 3}), 5e-4, 0.0)
    got = [s.read(PlantState(0.001 * k, 0.0, 1e7, 1e7, 0.0, 0.0)).position for k in range(8)]
    assert got == [0.0, 0.0, 0.0, 0.0, 0.001, 0.002, 0.003, 0.004]


def test_paper_fig5_claim_on_the_model():
    """Fig 5: on the rig with lines and manifold accumulators, the robust cascade tracks comparably
    to the nominal one while using lower current peaks. The model's answer, stated in the manual
    (doc/lines.md): it holds (errors within 30 % of each other, a lower peak for the robust
    cascade)."""
    rob = _experiment('experiment', 'robust', seconds=1.2).metrics
    nom = _experiment('experiment', 'nominal', seconds=1.2).metrics
    assert rob['peak_current_a'] < nom['peak_current_a']
    assert 0.7 < rob['max_error_mm'] / nom['max_error_mm'] < 1.3
