"""The force loop's bandwidth from its valve model (G4): the rate's k_o for the rig sheet's spool
or a faster one, a lower k_o where the model's spool lags more, and the cascade on a slow valve."""

import dataclasses
import math

import numpy as np
import pytest

from ehcascade_ros.core.config import layered_params
from ehcascade_ros.core.gain_design import REFERENCE_SPOOL, design_gains, valve_limited_k_o
from ehcascade_ros.core.runner import Scenario, run_scenario

from helpers import CONFIG, controller_files


def _lag(omega, frequency, damping):
    """The spool's phase lag [rad] from its transfer function w²/(s² + 2ζws + w²) (numpy)."""
    w = 2 * np.pi * frequency
    s = 1j * omega
    return -np.angle(w * w / (s * s + 2 * damping * w * s + w * w))


def _values(controller='adaptive_robust', **force):
    v = layered_params([CONFIG / 'scenarios' / 'nominal.yaml', *controller_files(controller)])
    v.setdefault('force_loop', {}).update(force)
    return v


def test_the_rig_sheets_spool_and_faster_ones_keep_the_rates_k_o():
    """Bit for bit: the paper's design is unchanged wherever the valve is no slower."""
    for f, z in (REFERENCE_SPOOL, (300.0, 1.1), (240.0, 0.7), (1000.0, 2.0)):
        assert valve_limited_k_o(800.0, f, z) == 800.0
        assert valve_limited_k_o(500.0, f, z) == 500.0
    sc = Scenario.from_values(_values(), 'x')
    assert sc.force.k_o == 800.0 and sc.force.K == 800.0 * sc.force.phi


@pytest.mark.parametrize('frequency,damping', [(150.0, 0.8), (123.0, 1.0), (200.0, 1.1),
                                               (180.0, 0.9)])
def test_a_slower_spool_gets_the_k_o_where_it_lags_as_the_sheets_does(frequency, damping):
    """The lag at the designed k_o equals the sheet's spool's at 800 1/s (numpy's transfer
    function, not the design's formula), to the bisection's 1e-9 (1e-6 rad asked)."""
    k = valve_limited_k_o(800.0, frequency, damping)
    assert k < 800.0
    assert _lag(k, frequency, damping) == pytest.approx(_lag(800.0, *REFERENCE_SPOOL), abs=1e-6)
    d = design_gains('force_loop', dict(
        _flat(_values(valve_frequency=frequency, valve_damping=damping)['force_loop'])))
    assert d['k_o'] == k and d['K'] == pytest.approx(k * _flat(_values()['force_loop'])['phi'])


def _flat(force_values):
    """Every force-loop parameter (defaults under the given), as the design reads them."""
    from ehcascade_ros.core.config import NODE_GROUPS
    from ehcascade_ros.core.spec import infos
    out = {}
    for cls in NODE_GROUPS['force_loop']:
        for i in infos(cls):
            out.setdefault(i.name, i.default)
    out.update(force_values)
    return out


def test_the_cascade_on_a_slow_valve_holds_with_the_valve_told():
    """The structural family's slow valve (150 Hz, damping 0.8, a 400 Hz amplifier lag), the
    force loop told the spool's second-order part: with (G4) the adaptive cascade (with the
    disturbance compensation) tracks within 0.25 mm (measured 0.166; the PIDF 0.148), with the
    rate's k_o kept it rings (measured 2.25 mm: over 5x)."""
    rig = dict(valve_frequency=150.0, valve_damping=0.8, amplifier_frequency=400.0)
    r = dataclasses.replace
    runs = {}
    for k_o in (None, 800.0):
        v = _values(valve_frequency=150.0, valve_damping=0.8)
        if k_o is not None:
            v['force_loop'].update(k_o=k_o, K=k_o * 3500.0)
        sc = Scenario.from_values(v, 'slow valve')
        sc = r(sc, plant=r(sc.plant, **rig), position=r(sc.position, disturbance_compensation=1.0))
        runs[k_o] = run_scenario(sc).metrics
    assert runs[None]['interlock'] is None and runs[None]['max_error_mm'] < 0.25
    assert runs[800.0]['max_error_mm'] > 5 * runs[None]['max_error_mm']
