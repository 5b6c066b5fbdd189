"""In-process scenario runner: the control cycle (:mod:`.cycle`) on the simulated rig, tick after
tick in simulated time, deterministically, and the run's metrics.

Sample k (t_k = k·T): the sensors read the plant, the reference gives x_d(t_k), the loops answer,
and the plant advances one period with the answer to sample k - d (``command_delay`` d; 0 A before
the first), as the node graph's plant applies it in lockstep.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .cycle import CommandPath, ControlCycle, Controllers
from .hardware import SimulatedRig
from .config import (CommonParams, PlantRunParams, ReportParams, build_groups, designed_values,
                     layered_params)
from .gain_design import DESIGNED
from .force_loop import ForceLoop, ForceLoopParams
from .interlock import Interlock, InterlockParams
from .lines import LineParams
from .pidf import PidfParams
from .position_loop import PositionController, PositionLoopParams
from .reference import Reference, ReferenceParams
from .observer import ObserverParams
from .rig import PlantParams, SensorChainParams, SensorParams
from .timebase import sample_stamp_ns, stamp_seconds
from .velocity import VelocityParams


@dataclass
class Scenario:
    """Everything one run needs, as validated parameter groups per node."""
    name: str
    controller: str
    common: CommonParams
    plant: PlantParams
    sensors: SensorParams
    run: PlantRunParams
    reference: ReferenceParams
    position: PositionLoopParams
    pidf: PidfParams
    position_velocity: VelocityParams
    force: ForceLoopParams
    report: ReportParams
    observer: ObserverParams = field(default_factory=ObserverParams)
    position_sensors: SensorChainParams = field(default_factory=SensorChainParams)
    force_sensors: SensorChainParams = field(default_factory=SensorChainParams)
    interlock: InterlockParams = field(default_factory=InterlockParams)
    lines: LineParams = field(default_factory=LineParams)
    files: list = field(default_factory=list)
    design: dict = field(default_factory=dict)    # {node: .gain_design.DesignReport}

    @classmethod
    def from_values(cls, values: dict[str, dict[str, Any]], name: str = 'custom',
                    controller: str = '', files=()) -> 'Scenario':
        g, design = {}, {}
        for n, v in values.items():
            v, report = designed_values(n, v) if n in DESIGNED else (v, None)
            g[n] = build_groups(n, v)
            if report is not None:
                design[n] = report
        rates = {g[n][CommonParams].control_rate for n in ('plant', 'reference', 'position_loop',
                                                           'force_loop')}
        if len(rates) != 1:
            raise ValueError(f'control_rate differs between nodes: {sorted(rates)} Hz')
        delays = {g[n][CommonParams].command_delay for n in ('plant', 'reference', 'position_loop',
                                                            'force_loop')}
        if len(delays) != 1:
            raise ValueError(f'command_delay differs between nodes: {sorted(delays)} periods '
                             f'(set it once, under /**)')
        pos = g['position_loop'][PositionLoopParams]
        force = g['force_loop'][ForceLoopParams]
        if not controller:
            adaptive = force.valve_step or force.valve_gain_adaptation or pos.friction_adaptation
            controller = 'pidf' if pos.mode == 'pidf' else (
                ('adaptive_robust' if adaptive else 'robust') if force.mode == 'sliding'
                else 'nominal')
        return cls(name=name, controller=controller, common=g['plant'][CommonParams],
                   plant=g['plant'][PlantParams], sensors=g['plant'][SensorParams],
                   run=g['plant'][PlantRunParams], reference=g['reference'][ReferenceParams],
                   position=pos, pidf=g['position_loop'][PidfParams],
                   position_velocity=g['position_loop'][VelocityParams], force=force,
                   report=g['recorder'][ReportParams], interlock=g['plant'][InterlockParams],
                   lines=g['plant'][LineParams], observer=g['position_loop'][ObserverParams],
                   position_sensors=g['position_loop'][SensorChainParams],
                   force_sensors=g['force_loop'][SensorChainParams],
                   files=list(files), design=design)

    @classmethod
    def from_files(cls, files, name: str = 'custom', controller: str = '') -> 'Scenario':
        files = [str(f) for f in files]
        return cls.from_values(layered_params(files), name, controller, files)


SERIES = ('t', 'x_d', 'v_d', 'x', 'x_meas', 'v', 'p_b', 'p_t', 'F_p', 'F_pd', 'dF_pd', 'current',
          'S', 'spool', 'p_supply', 'friction_scale', 'valve_gain_scale', 'v_est', 'valve')


@dataclass
class RunResult:
    scenario: Scenario
    series: dict[str, np.ndarray]
    counters: dict[str, int]
    metrics: dict[str, Any]


def run_scenario(sc: Scenario, steps: int | None = None) -> RunResult:
    """Run a scenario for ``run.duration`` (or ``steps`` control periods) and compute its metrics."""
    rate = sc.common.control_rate
    T = 1.0 / rate
    n = steps if steps is not None else int(round(sc.run.duration * rate))
    if n <= 0:
        raise ValueError('the in-process runner needs a duration > 0 s')
    hw = SimulatedRig(sc.plant, sc.sensors, sc.lines, T)
    plant = hw.plant
    ref = Reference(sc.reference)
    cascade = sc.position.mode == 'cascade'
    delay = sc.common.command_delay
    controllers = build_controllers(sc)
    interlock = Interlock(sc.interlock)
    cycle = ControlCycle(hw, controllers, ref, CommandPath(delay, T), interlock, rate,
                         sc.sensors.measurement_delay, sc.plant.p_atm)
    p_atm_pos = sc.force.p_atm
    p_atm = sc.plant.p_atm
    rec = {k: [] for k in SERIES}
    app = {k: rec[k].append for k in SERIES}
    nan = math.nan
    st = plant.state
    ie = sc.interlock.trip_end_after
    for k in range(n):
        x, v, spool = st.x, st.v, st.spool       # the truth at the readings (before the write)
        s, u = cycle.tick(k)
        m, r, d = s.meas, s.ref, u.position
        if cascade:
            S, F_pd, dF_pd, F_p = u.force.S, d.F_pd, d.dF_pd, u.force.F_p_measured
            g_scale = u.force.valve_gain_scale
        else:
            S, F_pd, dF_pd, g_scale = nan, nan, nan, nan
            F_p = sc.force.A_p * (m.p_b_abs - m.p_t_abs)
        app['t'](s.t); app['x_d'](r.x); app['v_d'](r.v); app['x'](x); app['x_meas'](m.position)
        app['v'](v); app['p_b'](m.p_b_abs - p_atm_pos); app['p_t'](m.p_t_abs - p_atm_pos)
        app['F_p'](F_p); app['F_pd'](F_pd); app['dF_pd'](dF_pd); app['current'](u.current)
        app['S'](S); app['spool'](spool)
        app['p_supply'](m.p_s_abs - p_atm if hw.supply_sensor else sc.plant.p_S)
        app['friction_scale'](d.friction_scale if cascade else nan)
        app['valve_gain_scale'](g_scale)
        app['v_est'](d.velocity)
        app['valve'](cycle.valve)        # what the valve was given over the period
        if interlock.tripped and ie > 0 and stamp_seconds(sample_stamp_ns(k + 1, rate)) - \
                interlock.tripped_at >= ie:
            break
    series = {k: np.asarray(v, dtype=float) for k, v in rec.items()}
    counters = dict(**controllers.counters(),
                    end_stop_hits=plant.end_stop_hits, cavitation_floors=plant.cavitation_floors,
                    plant_current_clips=plant.current_clips, interlock_trips=interlock.trips)
    metrics = compute_metrics(series, counters, sc.report.metrics_start, ref.amplitude(),
                              sc.name, sc.controller, **metrics_lags(sc))
    metrics['interlock'] = interlock.reason
    return RunResult(sc, series, counters, metrics)


def build_controllers(sc: Scenario) -> Controllers:
    """The scenario's position loop and (cascade) force loop, as the loop nodes build theirs."""
    T, delay = 1.0 / sc.common.control_rate, sc.common.command_delay
    pos = PositionController(sc.position, sc.pidf, sc.position_velocity, T, delay,
                             sc.position_sensors, sc.observer)
    force = ForceLoop(sc.force, T, delay, sc.force_sensors.measurement_delay,
                      sc.force_sensors.pressure_filter_frequency) \
        if sc.position.mode == 'cascade' else None
    return Controllers(pos, force)


def metrics_lags(sc: Scenario) -> dict[str, int]:
    """The lags :func:`compute_metrics` aligns a run's series with [samples]: the readings' age
    (the rig's measurement delay) and the force error's (a predicting force loop desires F_pd for
    the instant its command acts)."""
    from .sensors import filter_coefficient
    md = sc.sensors.measurement_delay
    predicting = sc.position.mode == 'cascade' and sc.force.predict and \
        sc.common.command_delay + sc.force_sensors.measurement_delay > 0
    return dict(measurement_lag=md,
                force_error_lag=sc.common.command_delay + md if predicting else 0,
                lvdt_alpha=filter_coefficient(sc.sensors.lvdt_filter_frequency,
                                              1.0 / sc.common.control_rate))


def _lagged(a: np.ndarray, lag: int) -> np.ndarray:
    """a[k - lag] at sample k (NaN before the first)."""
    return a if lag == 0 else np.concatenate([np.full(lag, np.nan), a[:-lag]])


def seen_by_the_lvdt(x_d: np.ndarray, alpha: float, lag: int) -> np.ndarray:
    """What the LVDT would read of a piston on the reference x_d: its first-order filter
    (coefficient ``alpha``, started at the first sample as :func:`.sensors.channel_read` is) and
    ``lag`` samples of delay."""
    from scipy.signal import lfilter
    if alpha < 1.0 and len(x_d):
        x_d = lfilter([alpha], [1.0, alpha - 1.0], x_d, zi=[(1.0 - alpha) * x_d[0]])[0]
    return _lagged(x_d, lag)


def compute_metrics(series: dict[str, np.ndarray], counters: dict[str, int], metrics_start: float,
                    amplitude: float, scenario: str, controller: str,
                    force_error_lag: int = 0, measurement_lag: int = 0,
                    lvdt_alpha: float = 1.0) -> dict[str, Any]:
    """The metrics row of one run, from measured signals (what the rig's own sensors report).

    The position error compares the LVDT with what it would read on the reference (its filter of
    coefficient ``lvdt_alpha`` and its delay, ``measurement_lag`` samples: the readings of sample k
    were taken that many periods before), so it is the tracking error as the LVDT sees it,
    without the sensor's own lag. ``force_error_lag`` (samples): a
    predicting force loop's F_pd of sample k is the force desired for sample k + lag, which the
    transducers of sample k + lag report, so the force error compares those two.

    Position error e = x_LVDT - LVDT(x_d) over t >= metrics_start; velocity estimate
    error v_loop - v (the loop's estimate against the plant's truth at the same instant; a series
    'v_est' the run may not have: None); force error F_p - F_pd (cascade only;
    None for the PIDF baseline, which has no desired force); current peak over the whole run;
    supply ripple = peak-to-peak of the valve supply-port pressure (the supply transducer) over the
    same window, 0 for the ideal constant supply.
    """
    t = series['t']
    w = t >= metrics_start - 1e-12
    if not w.any():
        raise ValueError(f'metrics_start {metrics_start} s is after the end of the run ({t[-1]} s)')
    e = series['x_meas'][w] - seen_by_the_lvdt(series['x_d'], lvdt_alpha, measurement_lag)[w]
    ef = series['F_p'][w] - _lagged(series['F_pd'], force_error_lag)[w]
    ev = None
    if 'v_est' in series and 'v' in series:
        dv = series['v_est'][w] - _lagged(series['v'], measurement_lag)[w]
        dv = dv[np.isfinite(dv)]
        ev = float(np.sqrt(np.mean(dv * dv))) if len(dv) else None
    ef = ef[np.isfinite(ef)]       # none: no desired force (PIDF); a few: samples not computed
    max_e = float(np.max(np.abs(e)))
    rms_e = float(np.sqrt(np.mean(e * e)))
    # current roughness: RMS of the current's second difference over the window [A] (the
    # ringing after a velocity reversal shows there; a smooth current has a second difference of
    # order its curvature times T^2). Samples without a current (skipped ticks) are left out.
    cur = series['current'][w]
    d2 = cur[2:] - 2.0 * cur[1:-1] + cur[:-2]
    d2 = d2[np.isfinite(d2)]
    roughness = float(np.sqrt(np.mean(d2 * d2))) if len(d2) else None
    ps = series.get('p_supply')
    ripple = float(np.ptp(ps[w])) / 1e6 if ps is not None and np.all(np.isfinite(ps[w])) else 0.0
    row = dict(scenario=scenario, controller=controller,
               max_error_mm=max_e * 1e3, rms_error_mm=rms_e * 1e3,
               max_error_pct=100.0 * max_e / amplitude if amplitude > 0 else None,
               rms_error_pct=100.0 * rms_e / amplitude if amplitude > 0 else None,
               rms_force_error_n=float(np.sqrt(np.mean(ef * ef))) if len(ef) else None,
               # (a recording's samples that no controller computed, a real-time rig's skipped
               # ticks, have no current: NaN)
               peak_current_a=float(np.nanmax(np.abs(series['current']))),
               current_roughness_a=roughness,
               velocity_estimate_rms_error_m_s=ev,
               current_limit_hits=int(counters['current_limit_hits']),
               supply_ripple_mpa=ripple,
               gain_guard_hits=int(counters.get('gain_guard_hits', 0)),
               end_stop_hits=int(counters.get('end_stop_hits', 0)),
               metrics_start_s=metrics_start, duration_s=float(t[-1] + (t[1] - t[0])),
               samples=int(len(t)))
    return row
