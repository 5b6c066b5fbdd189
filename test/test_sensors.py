"""Sensor models: the rig sheet's chain by default, each imperfection as specified, reproducible."""

import math
import statistics

import pytest

from ehcascade_ros.core.plant import PlantState
from ehcascade_ros.core.rig import SensorParams
from ehcascade_ros.core.sensors import Sensors
from ehcascade_ros.core.spec import build

from helpers import IDEAL_SENSORS

T = 1.0 / 2000.0
ST = PlantState(0.004, 0.1, 10.7e6, 10.3e6, 0.0, 0.0)


def sensors(**kw):
    """Sensor parameters with no imperfection but ``kw``."""
    return build(SensorParams, {**IDEAL_SENSORS, **kw})


def test_the_default_chain_is_the_rig_sheets():
    """shared/rig-parameters.md, "Sensors of the paper's rig" (estimates): a 16-bit LVDT over the
    102 mm stroke, 1-2 µm of noise; 0.1 % of a 35 MPa full scale of transducer noise, 16 bits;
    first-order ~1 kHz filters; one control period of acquisition delay; no velocity sensor."""
    d = SensorParams()
    assert d.lvdt_resolution == pytest.approx(0.102 / 2**16)
    assert 1e-6 <= d.lvdt_noise <= 2e-6
    assert d.pressure_noise == pytest.approx(0.001 * 35e6)
    assert d.pressure_resolution == pytest.approx(35e6 / 2**16)
    assert d.lvdt_filter_frequency == d.pressure_filter_frequency == 1000.0
    assert d.measurement_delay == 1 and not d.ideal_velocity
    m = Sensors(d, T, 101325.0).read(ST)
    assert math.isnan(m.velocity) and m.position != ST.x


def test_an_ideal_reading_is_the_truth_with_absolute_pressure():
    m = Sensors(sensors(), T, 101325.0).read(ST)
    assert m.position == ST.x and m.velocity == ST.v
    assert m.p_b_abs == ST.p_b + 101325.0 and m.p_t_abs == ST.p_t + 101325.0


def test_noise_is_seeded_and_has_its_standard_deviation():
    p = sensors(lvdt_noise=1e-5, pressure_noise=2e4, sensor_seed=7)
    a = [Sensors(p, T, 0.0).read(ST) for _ in range(1)]
    s1, s2 = Sensors(p, T, 0.0), Sensors(p, T, 0.0)
    r1 = [s1.read(ST) for _ in range(4000)]
    r2 = [s2.read(ST) for _ in range(4000)]
    assert r1 == r2 and a[0] == r1[0]
    sd = statistics.pstdev(m.position for m in r1)
    # sample std of 4000 Gaussian draws: relative standard error 1/sqrt(2·4000) = 1.1 %; 5 % is 4.5 sigma
    assert sd == pytest.approx(1e-5, rel=0.05)
    other = [Sensors(sensors(lvdt_noise=1e-5, sensor_seed=8), T, 0.0).read(ST)]
    assert other[0].position != r1[0].position


def test_bias_quantization_and_filter():
    p = sensors(lvdt_bias=1e-4, lvdt_resolution=1e-5, ideal_velocity=False)
    m = Sensors(p, T, 0.0).read(ST)
    assert m.position == pytest.approx(1e-5 * round((ST.x + 1e-4) / 1e-5), abs=1e-18)
    assert math.isnan(m.velocity)
    # first-order filter: a step input reaches 1 - exp(-2 pi f t) after t
    p = sensors(pressure_filter_frequency=50.0)
    s = Sensors(p, T, 0.0)
    s.read(PlantState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    n = 20
    for _ in range(n):
        m = s.read(PlantState(0.0, 0.0, 1e6, 1e6, 0.0, 0.0))
    assert m.p_b_abs == pytest.approx(1e6 * (1 - math.exp(-2 * math.pi * 50.0 * n * T)), rel=1e-12)
