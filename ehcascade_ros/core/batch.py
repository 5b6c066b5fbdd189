"""The batch core: one in-process run compiled with numba, from the same kernels the scalar core
runs, for studies of thousands of runs (:mod:`ehcascade_ros.tools.sweep`).

:func:`run_scenario_fast` takes a :class:`.runner.Scenario` and returns the
:class:`.runner.RunResult` that :func:`.runner.run_scenario` returns for it, computed by
:func:`run_loop`: the sample loop of the scalar runner (sensors, reference, position loop, force
loop, command delay, interlock, plant) written once over the core's kernels (:mod:`.kernel`: the
plant's right-hand side and RK4 period, the lines, the sensor channels, eqs (11), (14), (16),
(20), the predictor, the PIDF, the adaptive laws, the interlock checks). There is no second copy of
an equation: compiled, :func:`run_loop` calls the compiled form of the functions the nodes call as
plain Python. What stays in Python is set-up (the parameters' constants, the spool transitions by
``expm``, the sample times, a CSV reference's spline, the sensor noise draws, in the order the
scalar sensors draw them) and the metrics.

The compiled loop is cached on disk (``EHCASCADE_NUMBA_CACHE``, default
``~/.cache/ehcascade_ros/numba``) under a hash of the core's sources, so a changed kernel is never
served from a stale cache; the first run on a machine compiles it (about a minute on 2 shared
cores), later processes load it in about a second.

:func:`run_loop` runs as plain Python too (``compiled=False``): the tests compare it with the
scalar runner there (same source, interpreted) and compiled (the batch core's numbers).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from . import kernel as _kernel
from .force_loop import ForceLoopParams, force_sample, spool_model_transition
from .friction import friction_force
from .interlock import (COMMAND_NOT_FINITE, InterlockParams, sample_violation,
                        violation_reason)
from .lines import LineModel
from .lti import second_order_transition
from .plant import (advance_period, advance_period_with_lines, amplifier_transition, clip_command,
                    equilibrium_state, rhs_constants, spool_transition)
from .pidf import PidfParams
from .observer import ObserverState, design as observer_design, observer_step
from .position_loop import PositionLoopParams, observer_input_at, position_sample
from .reference import RefSample, Reference, ReferenceParams, reference_sample, shift_reference
from .runner import SERIES, RunResult, Scenario, compute_metrics, metrics_lags
from .sensors import channel_read, filter_coefficient, noise_table, unfiltered
from .timebase import NS
from .velocity import lvdt_velocity


class SensorConstants(NamedTuple):
    lvdt_bias: float
    lvdt_noisy: bool
    lvdt_alpha: float
    lvdt_res: float
    pb_bias: float
    pt_bias: float
    ps_bias: float
    p_noisy: bool
    p_alpha: float
    p_res: float
    measurement_delay: int
    ideal_velocity: bool
    supply_sensor: bool


#: run_loop's error codes (0: none) and the input each names
ERRORS = {1: 'force loop input x_p', 2: 'force loop input v_p', 3: 'force loop input p_b',
          4: 'force loop input p_t', 5: 'force loop input F_pd', 6: 'force loop input dF_pd',
          7: 'force loop input accel', 11: 'force loop input accel_ahead', 8: 'supply_pressure is measured but the sample has no supply '
          'pressure (plant supply_transducer false?)', 9: 'velocity_source is ideal but the sample '
          'carries no velocity (plant sensor ideal_velocity is false)',
          10: 'force loop input p_b (the predicted load pressure)'}
COLUMNS = len(SERIES)


def run_loop(n, ts, t_next, refs, refs_ahead, noise, delay, rc, sp, am, steps, h, rated, pS, pR,
             p_atm, has_lines, L, y, x, v, pb, pt, s, sd, sa, sens, pos_p, pidf_p, pv_ideal, pv_phi,
             use_observer, ob_gain, pos_age, force_p, f_spool, f_spool_steps, cascade,
             pos_predicting, force_predicting, force_latency, T, measured_supply, ilk,
             trip_end_after, plant_age, p_alpha_pos, p_alpha_force, lvdt_alpha_pos):
    """The scalar runner's sample loop (:func:`.runner.run_scenario`) over the kernels: n samples
    at the times ``ts`` (t_next[k] = t_{k+1}), the reference table ``refs`` (x_d and its three
    derivatives a row) and ``refs_ahead`` (at t + delay·T), the sensor ``noise`` draws. Returns
    (series (samples, len(SERIES)), counters [current limit hits, gain guard hits, end-stop hits,
    cavitation floors, plant current clips, interlock trips], samples run, trip code, trip value,
    error code, error sample)."""
    nan = math.nan
    out_series = np.full((n, COLUMNS), nan)
    md = sens.measurement_delay
    hist = np.zeros((md + 1, 5))
    ly = by = ty = sy = 0.0
    lh = bh = th = sh = False
    p_started = False
    p_xf = p_vf = 0.0
    ob = ObserverState(0.0, 0.0, 0.0, 0.0, False)
    ob_u = 0.0
    pu_b = pu_t = fu_b = fu_t = 0.0       # the loops' previous transducer readings (unfiltered)
    pu_started = fu_started = False
    seen = 0.0                            # the PIDF's reference as the LVDT would read it
    seen_started = False
    fscale = 1.0
    integral = hp = prev_pL = 0.0
    has_prev = False
    pidf_hits = 0
    prev_current = 0.0
    gscale = 1.0
    ss = sds = 0.0
    guard_hits = force_hits = 0
    f_flight = np.zeros(force_latency)
    f_desired = np.full(force_latency, nan)
    p_flight = np.zeros(delay)
    stop_hits = floors = clips = 0
    tripped = False
    trips = 0
    tripped_at = 0.0
    trip_code = 0
    trip_value = 0.0
    done = n
    for k in range(n):
        t = ts[k]
        # read: the sensors, ``measurement_delay`` periods late
        m0, ly, lh = channel_read(sens.lvdt_bias, sens.lvdt_noisy, noise[k, 0], sens.lvdt_alpha,
                                  sens.lvdt_res, ly, lh, x)
        m1, by, bh = channel_read(sens.pb_bias, sens.p_noisy, noise[k, 1], sens.p_alpha,
                                  sens.p_res, by, bh, pb + p_atm)
        m2, ty, th = channel_read(sens.pt_bias, sens.p_noisy, noise[k, 2], sens.p_alpha,
                                  sens.p_res, ty, th, pt + p_atm)
        m4 = nan
        if sens.supply_sensor:
            port = y[L.i_supply_port] if has_lines else pS
            m4, sy, sh = channel_read(sens.ps_bias, sens.p_noisy, noise[k, 3], sens.p_alpha,
                                      sens.p_res, sy, sh, port + p_atm)
        j = k % (md + 1)
        hist[j, 0] = m0
        hist[j, 1] = m1
        hist[j, 2] = m2
        hist[j, 3] = v if sens.ideal_velocity else nan
        hist[j, 4] = m4
        jo = (k - md) % (md + 1) if k >= md else 0
        m_x, m_pb, m_pt, m_v, m_ps = hist[jo, 0], hist[jo, 1], hist[jo, 2], hist[jo, 3], hist[jo, 4]
        r = RefSample(refs[k, 0], refs[k, 1], refs[k, 2], refs[k, 3])
        ra = r
        if delay:
            ra = RefSample(refs_ahead[k, 0], refs_ahead[k, 1], refs_ahead[k, 2], refs_ahead[k, 3])
        # update: the position loop (its motion estimate, then eq (20) or the PIDF), then the
        # force loop on that estimate
        q_b, q_t = m_pb, m_pt
        if cascade:
            q_b = unfiltered(m_pb, pu_b, p_alpha_pos, pu_started)
            q_t = unfiltered(m_pt, pu_t, p_alpha_pos, pu_started)
            pu_b, pu_t, pu_started = m_pb, m_pt, True
        if use_observer:
            u = observer_input_at(pos_p, ob, fscale, r, pos_age, m_x, q_b - q_t)
            ob = observer_step(ob_gain, ob, pos_p.m_p, ob_u, u, m_x)
            ob_u = u
            x_est, v_pos, bias = ob.x, ob.v, ob.f / pos_p.m_p
        else:
            if pv_ideal and m_v != m_v:
                return out_series[:k], np.zeros(6, np.int64), k, 0, 0.0, 9, k
            v_pos, p_started, p_xf, p_vf = loop_velocity(pv_ideal, pv_phi, T, p_started, p_xf,
                                                         p_vf, m_x, m_v)
            x_est, bias = m_x, 0.0
        d, fscale, _, integral, hp, seen_state = position_sample(
            pos_p, pidf_p, T, pos_predicting, fscale, integral, hp, has_prev, prev_pL, r, ra,
            pos_age, x_est, q_b, q_t, v_pos, bias, lvdt_alpha_pos, seen, seen_started)
        seen, seen_started = seen_state
        if cascade:
            err = 0
            if not math.isfinite(d.position):
                err = 1
            elif not math.isfinite(d.velocity):
                err = 2
            elif not math.isfinite(m_pb):
                err = 3
            elif not math.isfinite(m_pt):
                err = 4
            elif not math.isfinite(d.F_pd):
                err = 5
            elif not math.isfinite(d.dF_pd):
                err = 6
            elif force_predicting and not math.isfinite(d.accel):
                err = 7
            elif force_predicting and not math.isfinite(d.accel_ahead):
                err = 11
            elif force_p.valve_step and not math.isfinite(d.force_loop_accel):
                err = 7
            elif measured_supply and not math.isfinite(m_ps):
                err = 8
            if err:
                return out_series[:k], np.zeros(6, np.int64), k, 0, 0.0, err, k
            p_S_law = m_ps - force_p.p_atm if measured_supply else force_p.p_S
            acting = f_flight[0] if force_latency else 0.0
            F_then = f_desired[0] if force_latency else nan
            r_b = unfiltered(m_pb, fu_b, p_alpha_force, fu_started)
            r_t = unfiltered(m_pt, fu_t, p_alpha_force, fu_started)
            fu_b, fu_t, fu_started = m_pb, m_pt, True
            o, gscale, ss, sds, _ = force_sample(
                force_p, T, force_latency, force_predicting, f_spool, f_spool_steps, prev_current,
                gscale, ss, sds, d.position, d.velocity, d.accel, d.accel_ahead, r_b, r_t,
                d.F_pd, d.dF_pd, p_S_law, d.force_loop_accel, f_flight, acting, F_then)
            if not math.isfinite(o.F_p):
                return out_series[:k], np.zeros(6, np.int64), k, 0, 0.0, 10, k
            prev_current = o.current
            if force_latency:
                f_flight[:-1] = f_flight[1:].copy()
                f_flight[-1] = o.current
                f_desired[:-1] = f_desired[1:].copy()
                f_desired[-1] = d.F_pd
            guard_hits += o.gain_guarded
            force_hits += o.limited
            i_cmd, S, F_pd, dF_pd, F_p, g_scale = (o.current, o.S, d.F_pd, d.dF_pd,
                                                   o.F_p_measured, o.valve_gain_scale)
            f_scale_rec = d.friction_scale
        else:
            has_prev = True
            prev_pL = m_pb - m_pt
            pidf_hits += d.limited
            i_cmd, S, F_pd, dF_pd, g_scale = d.current, nan, nan, nan, nan
            F_p = force_p.A_p * (m_pb - m_pt)
            f_scale_rec = nan
        row = out_series[k]
        row[0] = t
        row[1] = r.x
        row[2] = r.v
        row[3] = x
        row[4] = m_x
        row[5] = v
        row[6] = m_pb - force_p.p_atm
        row[7] = m_pt - force_p.p_atm
        row[8] = F_p
        row[9] = F_pd
        row[10] = dF_pd
        row[11] = i_cmd
        row[12] = S
        row[13] = s
        row[14] = m_ps - p_atm if sens.supply_sensor else pS
        row[15] = f_scale_rec
        row[16] = g_scale
        row[17] = d.velocity
        # write: the command delay, the plant's interlock, the plant
        if delay:
            acts = p_flight[0]
            p_flight[:-1] = p_flight[1:].copy()
            p_flight[-1] = i_cmd
            i_cmd = acts               # the answer to sample k - d acts now
        if not tripped:
            if not math.isfinite(i_cmd):
                code, value = COMMAND_NOT_FINITE, i_cmd
            else:
                x_then = shift_reference(r, -plant_age).x if plant_age > 0.0 else r.x
                code, value = sample_violation(ilk, m_x, m_pb - p_atm, m_pt - p_atm, p_atm, True,
                                               x_then)
            if code != 0:
                tripped = True
                trips += 1
                tripped_at = t
                trip_code = code
                trip_value = value
        if tripped:
            i_cmd = 0.0
        row[18] = i_cmd                # what the valve was given
        i_cmd, clipped = clip_command(i_cmd, rated)
        clips += clipped
        if has_lines:
            x, v, pb, pt, s, sd, sa, y, dh, df = advance_period_with_lines(
                rc, L, sp, am, steps, h, i_cmd, x, v, pb, pt, s, sd, sa, y)
        else:
            x, v, pb, pt, s, sd, sa, dh, df = advance_period(rc, sp, am, steps, h, i_cmd, x, v,
                                                             pb, pt, s, sd, sa, pS, pR)
        stop_hits += dh
        floors += df
        if tripped and trip_end_after > 0.0 and t_next[k] - tripped_at >= trip_end_after:
            done = k + 1
            break
    counters = np.zeros(6, np.int64)
    counters[0] = force_hits if cascade else pidf_hits
    counters[1] = guard_hits if cascade else 0
    counters[2] = stop_hits
    counters[3] = floors
    counters[4] = clips
    counters[5] = trips
    return out_series[:done], counters, done, trip_code, trip_value, 0, 0


@_kernel.kernel
def loop_velocity(ideal, phi, period, started, x_f, v_f, position, ideal_velocity):
    """A loop's velocity (:class:`.velocity.VelocityEstimator`): the ideal sensor's, or the LVDT
    differentiator's (``period`` [s] its transition ``phi``'s). Returns (velocity, started,
    filter position, filter velocity)."""
    if ideal:
        return ideal_velocity, started, x_f, v_f
    return lvdt_velocity(phi, period, started, x_f, v_f, position)


def reference_table(p, ts):
    """x_d and its derivatives (one row each) at the times ``ts`` [s] (every kind but csv)."""
    out = np.empty((len(ts), 4))
    for k in range(len(ts)):
        r = reference_sample(p, ts[k])
        out[k, 0] = r.x
        out[k, 1] = r.v
        out[k, 2] = r.a
        out[k, 3] = r.j
    return out


def friction_values(v, F_c, F_s, v_s, sigma_v, v_smooth):
    """:func:`.friction.friction_force` at each velocity of the array v [m/s] -> [N]."""
    out = np.empty(len(v))
    for k in range(len(v)):
        out[k] = friction_force(v[k], F_c, F_s, v_s, sigma_v, v_smooth)
    return out


def friction_array(v, F_c, F_s, v_s, sigma_v, v_smooth):
    """:func:`friction_values` compiled (the run's friction, for :mod:`.bounds`)."""
    return _compiled()[2](v, float(F_c), float(F_s), float(v_s), float(sigma_v), float(v_smooth))


_COERCE = {'float': float, 'int': int, 'bool': bool, 'str': str}


def _struct_class(cls):
    """A NamedTuple class with the fields of the parameter dataclass ``cls``, defined in this
    module under its own name (so numba's on-disk cache, which pickles the argument types, finds
    the same class in every process; a class made anew per process never matched)."""
    name = cls.__name__ + 'Struct'
    nt = NamedTuple(name, [(f.name, object) for f in dataclasses.fields(cls)])
    nt.__module__, nt.__qualname__ = __name__, name
    globals()[name] = nt
    return nt


_STRUCTS = {cls: _struct_class(cls) for cls in (PositionLoopParams, PidfParams, ForceLoopParams,
                                                InterlockParams, ReferenceParams)}


def as_struct(params):
    """A parameter dataclass as a NamedTuple with the same fields (what compiled code reads), each
    value of its declared type (an int given for a float is that float: one compiled signature);
    tuple fields become tuples of floats."""
    cls = type(params)
    vals = []
    for f in dataclasses.fields(cls):
        val = getattr(params, f.name)
        if isinstance(val, tuple):
            val = tuple(float(u) for u in val)
        elif f.type in _COERCE:
            val = _COERCE[f.type](val)
        vals.append(val)
    return _STRUCTS[cls](*vals)


def sample_times(n: int, rate: float, offset_ns: int = 0) -> np.ndarray:
    """t_k = stamp_seconds(sample_stamp_ns(k, rate) + offset_ns) [s] for k < n (:mod:`.timebase`:
    round(k·1e9/rate) ns, halves to even as Python's round, then / 1e9)."""
    k = np.arange(n, dtype=np.float64)
    stamps = np.round(k * NS / rate).astype(np.int64) + offset_ns
    return stamps / NS


def loop_arguments(sc: Scenario, n: int, compiled: bool) -> tuple:
    """The arguments of :func:`run_loop` for a scenario of n samples (``compiled``: parameters as
    NamedTuples for numba; else the dataclasses themselves)."""
    rate = sc.common.control_rate
    T = 1.0 / rate
    delay = sc.common.command_delay
    pl = sc.plant
    lines = LineModel(sc.lines, pl.p_atm) if sc.lines.supply_lines else None
    y = lines.initial_state() if lines else np.zeros(1)
    st = equilibrium_state(pl, ports=lines.port_pressures(y) if lines else None)
    h = T / pl.integration_steps
    ts = sample_times(n + 1, rate)
    horizon_ns = int(round(delay * NS / rate))
    ref = Reference(sc.reference)
    struct = as_struct if compiled else (lambda q: q)
    if sc.reference.kind == 'csv' or not compiled:
        def table(times):
            return np.array([tuple(ref(float(t))) for t in times]).reshape(len(times), 4)
    else:
        rp = struct(ref.params)       # (a multisine resolved into its components)

        def table(times):
            return _compiled()[1](rp, times)
    refs = table(ts[:n])
    refs_ahead = table(sample_times(n, rate, horizon_ns)) if delay else np.zeros((n, 4))
    supply_sensor = sc.lines.supply_lines or sc.sensors.supply_transducer
    se = sc.sensors
    sens = SensorConstants(
        se.lvdt_bias, se.lvdt_noise > 0.0, filter_coefficient(se.lvdt_filter_frequency, T),
        se.lvdt_resolution, se.pressure_b_bias, se.pressure_t_bias, se.pressure_s_bias,
        se.pressure_noise > 0.0, filter_coefficient(se.pressure_filter_frequency, T),
        se.pressure_resolution, se.measurement_delay, se.ideal_velocity, supply_sensor)
    noise = noise_table(se, n, supply_sensor)
    cascade = sc.position.mode == 'cascade'
    pos_md = sc.position_sensors.measurement_delay
    pos_predicting = delay + pos_md > 0 and sc.position.predict
    force_latency = delay + sc.force_sensors.measurement_delay
    force_predicting = force_latency > 0 and sc.force.predict
    pv = sc.position_velocity
    fp = sc.force
    f_spool = second_order_transition(fp.valve_frequency, fp.valve_damping, T)
    use_observer = pv.velocity_source == 'observer'
    pp = sc.position
    ob_gain = observer_design(sc.observer, sc.position_sensors, pp.m_p, pp.A_p, T)
    L = lines.constants if lines else _NO_LINES
    return (n, ts[:n], ts[1:], refs, refs_ahead, noise, delay, rhs_constants(pl),
            spool_transition(pl, h), amplifier_transition(pl, h), pl.integration_steps, h,
            pl.rated_current, pl.p_S, pl.p_R, pl.p_atm, lines is not None, L, y, st.x, st.v,
            st.p_b, st.p_t, st.spool, st.spool_rate, st.amplifier, sens, struct(sc.position), struct(sc.pidf),
            pv.velocity_source == 'ideal',
            second_order_transition(pv.velocity_filter_frequency, pv.velocity_filter_damping, T),
            use_observer, ob_gain, pos_md * T, struct(fp), f_spool,
            spool_model_transition(fp, T), cascade, pos_predicting, force_predicting,
            force_latency, T, fp.supply_pressure == 'measured', struct(sc.interlock),
            sc.interlock.trip_end_after, sc.sensors.measurement_delay * T,
            filter_coefficient(sc.position_sensors.pressure_filter_frequency, T),
            filter_coefficient(sc.force_sensors.pressure_filter_frequency, T),
            filter_coefficient(sc.position_sensors.lvdt_filter_frequency, T))


def _no_lines():
    from .lines import LineConstants
    z = np.ones(1)
    return LineConstants(1, 1, z, z, z, z, z, z, -1, -1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                         1.0, 0.0, 0, 0)


_NO_LINES = _no_lines()


def run_scenario_fast(sc: Scenario, steps: int | None = None,
                      compiled: bool = True) -> RunResult:
    """:func:`.runner.run_scenario` on the batch core (the same RunResult; ``compiled=False``
    runs the same loop as plain Python)."""
    rate = sc.common.control_rate
    n = steps if steps is not None else int(round(sc.run.duration * rate))
    if n <= 0:
        raise ValueError('the in-process runner needs a duration > 0 s')
    args = loop_arguments(sc, n, compiled)
    loop = _compiled()[0] if compiled else run_loop
    data, counters, done, trip_code, trip_value, err, err_k = loop(*args)
    if err:
        t = err_k / rate
        raise ValueError(f'{ERRORS[err]} is not finite at t = {t:.6g} s (sample {err_k})')
    series = {name: np.ascontiguousarray(data[:, j]) for j, name in enumerate(SERIES)}
    counters = dict(current_limit_hits=int(counters[0]), gain_guard_hits=int(counters[1]),
                    end_stop_hits=int(counters[2]), cavitation_floors=int(counters[3]),
                    plant_current_clips=int(counters[4]), interlock_trips=int(counters[5]))
    metrics = compute_metrics(series, counters, sc.report.metrics_start,
                              Reference(sc.reference).amplitude(), sc.name, sc.controller,
                              **metrics_lags(sc))
    metrics['interlock'] = violation_reason(sc.interlock, int(trip_code), float(trip_value),
                                            sc.plant.p_atm)
    return RunResult(sc, series, counters, metrics)


def source_hash(folder: Path | None = None) -> str:
    """A hash of the core's sources (``folder``: another copy of them): the compiled loop's cache
    key. Without ``folder`` it is the hash of the sources as they were when this module was
    imported (the code that runs), so an edit made while a process runs cannot file that
    process's compilation under the edited sources' key."""
    if folder is None:
        return _SOURCE_HASH
    return _hash_sources(folder)


def _hash_sources(folder: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(folder.glob('*.py')):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


_SOURCE_HASH = _hash_sources(Path(__file__).parent)


def cache_dir() -> Path:
    base = os.environ.get('EHCASCADE_NUMBA_CACHE') or os.path.join(
        os.path.expanduser('~'), '.cache', 'ehcascade_ros', 'numba')
    return Path(base) / source_hash()


_COMPILED = None


def _compiled():
    """(run_loop, reference_table, friction_values) compiled (numba), every kernel registered
    first."""
    global _COMPILED
    if _COMPILED is None:
        import numba
        from numba.extending import register_jitable
        numba.config.CACHE_DIR = str(cache_dir())
        for fn in _kernel.KERNELS:
            register_jitable(fn)
        _COMPILED = (numba.njit(cache=True)(run_loop), numba.njit(cache=True)(reference_table),
                     numba.njit(cache=True)(friction_values))

    return _COMPILED


def compile_batch_core() -> float:
    """Compile (or load from the cache) the batch core; returns the time it took [s]."""
    import time
    t0 = time.perf_counter()
    loop = _compiled()[0]
    from .config import config_dir, layered_params
    sc = Scenario.from_values(layered_params([str(config_dir() / 'scenarios' / 'nominal.yaml')]))
    loop(*loop_arguments(sc, 4, True))      # numba compiles (or loads) at the first call
    return time.perf_counter() - t0
