"""``identify``: the rig's model from recorded runs, as a params file for the controllers.

    identify RUN.mcap [MORE.mcap ...] --out identified.yaml [--json report.json]
             [--figure fit.png] [--no-validate]

Reads the LVDT, both chamber pressures, the current that reached the valve (and the supply-port
transducer where recorded) of each run, estimates C_v, β_e, C_L, the spool's frequency and
damping, the moving mass, the specimen's stiffness, the static load and the friction law
(core/identify.py: the method and its limits in doc/identification.md), and writes those the
recordings determine, inside their schema's range, as ``force_loop`` / ``position_loop``
parameters that layer onto a scenario; then re-runs the recorded scenario on the identified
model and reports how well it reproduces the recording. Where the model's structure does not
explain the recording it says so (a structure warning; the file is still written, exit 0).
Exit 2: a recording refused; 3: a file not written, or an internal error (a message, never a
traceback).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from ..core import identify as ident
from ..core import identify_checks as checks
from ..core import topics
from ..core.config import (CommonParams, ForceLoopParams, PositionLoopParams, build_groups,
                           layered_params)
from ..core.reference import ReferenceParams, excitation_period
from ..core.rig import SensorChainParams
from ..core.spec import ParamError
from ..recording.mcapio import RecordingError
from ..recording.run import RecordedRun, load_run

#: the per-sample topics identify reads (the sensors, the valve's current, the answer)
READ = tuple(t.path for t in (topics.LVDT, topics.PRESSURE_B, topics.PRESSURE_T,
                              topics.PRESSURE_S, topics.VALVE_COMMAND, topics.CURRENT))
#: the parameters written, per controller node, in this order
WRITTEN = {'force_loop': ('C_v', 'beta_e', 'C_L', 'valve_frequency', 'valve_damping', 'p_S',
                          'flow_gain_asymmetry', 'spool_overlap'),
           'position_loop': ('m_p', 'load_stiffness', 'load_force', 'F_c', 'F_s', 'v_s',
                             'sigma_v')}
#: the validation's level: the recorded scenario re-run on the identified model reproduces each
#: chamber pressure below 100 Hz to within this NRMSE [%] where the model's structure holds
#: (measured: 2.8-8.9 % on the 20 plants of the identification spread, 10.5 s each; 3.2 % on
#: the test's 4 s rig recording; what is left is the estimates' error and the closed loop's
#: answer to noise drawn apart). A payload of 1.5x and 3x with the mass held at the known gave 31 % and
#: 89 % (a colleague measured 78-96 % with payloads and specimens): above 20 %, a warning
VALIDATION_LEVEL = 20.0


def known_rig(run: RecordedRun, smoothing: float, given: dict | None = None,
              warn=print) -> tuple[ident.KnownRig, tuple]:
    """What is known (the controllers' geometry, mass, the acquisition: the recording's
    /force_loop and /position_loop parameters, over them those ``given`` from params files) and
    the controllers' friction estimates (the prior for an unresolved Stribeck hump). Never the
    simulated plant's parameters: a rig's truth is not in its recording. A run without a force
    loop (the PIDF) records no V_b, V_t, p_S, p_R, rated_current: given, or the schema's
    defaults (the rig sheet's estimates), said so."""
    given = given or {}

    def groups(node):
        values = run.values(node)
        if values is None and not given.get(node):
            if node == 'position_loop':
                raise ident.NotExcited(f'{run.path}: no parameters of /position_loop recorded: '
                                       f'identify needs the controllers\' model constants')
            names = ('V_b', 'V_t', 'p_S', 'p_R', 'rated_current', 'p_atm')
            warn(f'identify: {run.path} records no /force_loop (a PIDF run?) and no params file '
                 f'gives it: its {", ".join(names)} are the defaults, the rig sheet\'s '
                 f'ESTIMATES (give the force loop\'s file with --params-file)')
        return build_groups(node, {**(values or {}), **given.get(node, {})})
    return known_from(groups('force_loop'), groups('position_loop'), smoothing)


def known_from(fl: dict, pl: dict, smoothing: float) -> tuple[ident.KnownRig, tuple]:
    """:func:`known_rig` from the force and position loops' parameter groups."""
    f, p = fl[ForceLoopParams], pl[PositionLoopParams]
    sensors, common = pl[SensorChainParams], pl[CommonParams]
    known = ident.KnownRig(
        rate=common.control_rate, measurement_delay=sensors.measurement_delay,
        lvdt_filter_frequency=sensors.lvdt_filter_frequency,
        pressure_filter_frequency=sensors.pressure_filter_frequency, p_atm=f.p_atm,
        A_b=p.A_p, A_t=p.A_p, V_b=f.V_b, V_t=f.V_t, m_p=p.m_p, g=p.g, load_force=p.load_force,
        load_stiffness=p.load_stiffness, load_damping=p.load_damping, p_S=f.p_S, p_R=f.p_R,
        rated_current=f.rated_current, friction_smoothing_velocity=smoothing,
        valve_frequency=f.valve_frequency, valve_damping=f.valve_damping)
    return known, (p.F_c, p.F_s, p.v_s, p.sigma_v)


#: the friction law's tanh velocity identify holds fixed [m/s] (the rig sheet's estimate)
FRICTION_SMOOTHING = 2.0e-3


#: the parameters an identification study reports against the plant's truth: the hydraulics',
#: the friction law's and the moving mass (the specimen's parameters are 0 on most plants: an
#: error relative to 0 means nothing)
STUDIED = ident.HYDRAULICS + ('F_c', 'F_s', 'v_s', 'sigma_v', 'm_p')


def study_columns() -> list[tuple[str, type, str]]:
    """The columns an identification study (``analysis: identification``) adds to a sweep's
    rows: each parameter's estimate (:data:`STUDIED`), its error against the plant's truth,
    whether the truth is inside its 95 % interval; the friction force's worst error; identify's
    time."""
    from ..core.config import node_infos
    plant = node_infos('plant')
    cols = []
    for name in STUDIED:
        cols += [(f'identified_{name}', float, plant[name].unit),
                 (f'identified_{name}_error_pct', float, '% of the truth'),
                 (f'identified_{name}_inside', int, '1: the truth inside the 95 % interval')]
    return cols + [('identified_friction_error_pct', float, '% (worst over 10-200 mm/s)'),
                   ('identify_s', float, 's')]


def study_row(values: dict, result) -> dict:
    """The identification of one run of the batch core (``result``: its measured LVDT, chamber
    pressures and valve current; the known constants from ``values``' force and position loops)
    against the run's plant, as :func:`study_columns`. Raises NotExcited."""
    import time
    known, prior = known_from(build_groups('force_loop', values['force_loop']),
                              build_groups('position_loop', values['position_loop']),
                              FRICTION_SMOOTHING)
    sig = ident.run_signals(result, known)
    t0 = time.perf_counter()
    res = ident.identify([sig], known, prior=prior)
    row = dict(identify_s=time.perf_counter() - t0)
    truth = {n: getattr(result.scenario.plant, n) for n in STUDIED}
    for name, e in res.estimates.items():
        if name not in truth:
            continue
        row[f'identified_{name}'] = e.value
        row[f'identified_{name}_error_pct'] = 100.0 * (e.value / truth[name] - 1.0)
        row[f'identified_{name}_inside'] = int(e.low <= truth[name] <= e.high) \
            if e.identified else None
    row['identified_friction_error_pct'] = 100.0 * ident.friction_error(
        {n: res.estimates[n].value for n in ident.FRICTION}, truth, FRICTION_SMOOTHING)
    return row


def signals_of(run: RecordedRun, known: ident.KnownRig) -> ident.Signals:
    s = run.series
    missing = [k for k in ('x_meas', 'p_b_abs', 'p_t_abs', 'valve_command') if k not in s]
    if missing:
        raise ident.NotExcited(f'{run.path}: no {", ".join(missing)} recorded: identify needs '
                               f'the LVDT, both chamber pressures and the current that reached '
                               f'the valve (/plant/valve_command)')
    ps = s.get('p_supply')
    if ps is not None and not np.all(np.isfinite(ps)):
        ps = None
    ref = run.values('reference')
    period = excitation_period(build_groups('reference', ref)[ReferenceParams]) \
        if ref is not None else None
    return ident.condition(s['x_meas'], s['p_b_abs'], s['p_t_abs'], s['valve_command'], known,
                           ps, name=str(run.path), period=period)


def params_yaml(result: ident.Identification, sources: list[str], measured_supply: bool) -> str:
    """The estimates as a params file: each value with its unit and 95 % interval."""
    lines = ['# identified by `identify` from ' + ', '.join(sources),
             '# each value: the estimate; the comment: its unit and 95 % interval. Parameters',
             '# not identified are left out (the controller keeps its own), but for F_s, which',
             '# is then scaled with the identified F_c. Layer after the scenario and controller.']
    for node, names in WRITTEN.items():
        rows = []
        for n in names:
            e = result.estimates.get(n)
            if e is None or (not e.identified and n != 'F_s'):
                continue
            if n == 'p_S' and not measured_supply:
                continue
            why = checks.refused(n, node, float(e.value))
            if why is not None:
                # the writer's own guard: a value the node refuses never reaches the file
                lines.append(f'# {node}: {n} left out: {why}')
                continue
            note = (f'{e.unit}, 95 % [{e.low:.6g}, {e.high:.6g}]' if e.identified
                    else f'{e.unit}, not identified: {e.reason}')
            rows.append(f'    {n}: {float(e.value)!r}   # {note}')
        if rows:
            lines += [f'{node}:', '  ros__parameters:'] + rows
    return '\n'.join(lines) + '\n'


def report_dict(result: ident.Identification) -> dict:
    """What ``--json`` writes (``design_gain --bounds-from`` reads its intervals)."""
    def num(x):
        return float(x) if math.isfinite(x) else None     # JSON has no NaN nor infinity
    return dict(estimates={n: dict(value=num(e.value), low=num(e.low), high=num(e.high),
                                   unit=e.unit, node=e.node, identified=e.identified,
                                   reason=e.reason) for n, e in result.estimates.items()},
                residuals=result.residuals, rows=result.rows, noise=result.noise,
                notes=result.notes, residual_ratios={k: num(v) for k, v in
                                                     result.residual_ratios.items()},
                structure_warnings=list(result.structure_warnings))


def table(result: ident.Identification, prior: dict) -> str:
    out = [f'{"parameter":16s} {"estimate":>12s} {"95 % interval":>27s}  {"controller had":>14s}'
           f'  unit']
    for n, e in result.estimates.items():
        had = prior.get(n)
        had_s = f'{had:.4g}' if had is not None else '-'
        iv = f'[{e.low:.4g}, {e.high:.4g}]'
        out.append(f'{n:16s} {e.value:12.5g} {iv:>27s}  {had_s:>14s}  {e.unit}'
                   + ('' if e.identified else f'\n    not identified: {e.reason}'))
    return '\n'.join(out)


def validate(run: RecordedRun, result: ident.Identification, known: ident.KnownRig):
    """Re-run the recorded scenario (its reference, its controllers, their parameters at the
    start) on a simulated rig with the identified model and the controllers' sensor chain (the
    batch core: compiled once, then cached);
    NRMSE [%] (RMS difference over the recording's standard deviation) of the position, both
    pressures and the current against the recording, as they are and below 100 Hz, and the
    simulated series."""
    from ..core.batch import run_scenario_fast
    from ..core.runner import Scenario
    values = {n: run.values(n) for n in ('reference', 'position_loop', 'force_loop', 'recorder')
              if n in run.parameters}
    n = len(run.series['x_meas'])
    controller = values['position_loop']
    plant = {k: controller[k] for k in ('control_rate', 'command_delay') if k in controller}
    values.setdefault('force_loop', dict(plant))         # a PIDF run: no force loop ran
    plant.update(duration=n / known.rate, A_b=known.A_b, A_t=known.A_t, V_b=known.V_b,
                 V_t=known.V_t, m_p=known.m_p, g=known.g, p_S=known.p_S, p_R=known.p_R,
                 p_atm=known.p_atm, load_force=known.load_force,
                 load_stiffness=known.load_stiffness, load_damping=known.load_damping,
                 friction_smoothing_velocity=known.friction_smoothing_velocity)
    for k in ('lvdt_noise', 'lvdt_resolution', 'lvdt_filter_frequency', 'pressure_noise',
              'pressure_resolution', 'pressure_filter_frequency', 'measurement_delay'):
        if k in controller:
            plant[k] = controller[k]
    for name, e in result.estimates.items():
        if name == 'p_S' or (not e.identified and name != 'F_s'):
            continue
        plant[name] = float(e.value)
    # noise of its own: a recording of the simulated rig drew the default seed, and the same
    # draws would flatter the fit (a real rig's noise is its own anyway)
    plant['sensor_seed'] = 7
    if 'initial_position' not in plant:
        plant['initial_position'] = float(np.median(run.series['x_meas'][:20]))
    values['plant'] = plant
    values.setdefault('recorder', {})
    sc = Scenario.from_values(values, name='identified')
    sim = run_scenario_fast(sc).series     # the batch core: the scalar runner's run, compiled
    rec = run.series
    pairs = {'x [m]': (rec['x_meas'], sim['x_meas']),
             'p_b [Pa]': (rec['p_b_abs'] - known.p_atm, sim['p_b']),
             'p_t [Pa]': (rec['p_t_abs'] - known.p_atm, sim['p_t']),
             'current [A]': (rec['current'], sim['current'])}
    # the NRMSE of both as they are (the transducers' noise, drawn apart, in it) and below
    # 100 Hz (zero-phase: the model's fit, the noise mostly out)
    from scipy import signal
    sos = signal.butter(4, 100.0, fs=known.rate, output='sos')
    fit = {}
    for k, (a, b) in pairs.items():
        m = min(len(a), len(b))
        a, b = a[:m], b[:m]
        for tag, (x, y) in (('', (a, b)), (' below 100 Hz', (signal.sosfiltfilt(sos, a),
                                                             signal.sosfiltfilt(sos, b)))):
            fit[k + tag] = (float(100.0 * np.sqrt(np.mean((x - y) ** 2)) / np.std(x))
                            if np.std(x) else math.nan)
    return fit, sim


def validation_warnings(fit: dict) -> list[dict]:
    """A structure warning for each chamber pressure the identified model does not reproduce
    below 100 Hz to within :data:`VALIDATION_LEVEL`."""
    out = []
    for k in ('p_b [Pa] below 100 Hz', 'p_t [Pa] below 100 Hz'):
        v = fit.get(k)
        if v is not None and not (v <= VALIDATION_LEVEL):
            out.append(dict(equation='validation', figure=float(v), level=VALIDATION_LEVEL,
                            measure=f'NRMSE of {k} [%]',
                            text=f'the recorded scenario re-run on the identified model misses '
                                 f'{k.split()[0]} below 100 Hz by {v:.3g} % NRMSE (level '
                                 f'{VALIDATION_LEVEL:g} %): the identified model is not this '
                                 f'rig\'s'))
    return out


def figure(run: RecordedRun, sim: dict, known: ident.KnownRig, path: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    rec = run.series
    n = min(len(rec['x_meas']), len(sim['x_meas']))
    t = np.arange(n) / known.rate
    fig, ax = plt.subplots(3, 1, sharex=True, figsize=(9, 7))
    ax[0].plot(t, rec['x_meas'][:n] * 1e3, label='recorded')
    ax[0].plot(t, sim['x_meas'][:n] * 1e3, '--', label='identified model, simulated')
    ax[0].set_ylabel('x [mm]')
    ax[0].legend(loc='upper right')
    for i, (k, s) in enumerate((('p_b_abs', 'p_b'), ('p_t_abs', 'p_t')), start=1):
        ax[i].plot(t, (rec[k][:n] - known.p_atm) / 1e6)
        ax[i].plot(t, sim[s][:n] / 1e6, '--')
        ax[i].set_ylabel(f'{s} [MPa gauge]')
    ax[-1].set_xlabel('t [s]')
    fig.suptitle(f'{run.path.name}: recorded vs the identified model')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    """The command; every failure ends in a message and an exit code, never a traceback: 2 a
    recording refused, 3 a file that could not be written or an internal error (said where)."""
    try:
        return _main(argv)
    except OSError as exc:
        print(f'identify: could not write: {exc}', file=sys.stderr)
        return 3
    except Exception as exc:            # noqa: BLE001 (the one place that may: said, not raised)
        import traceback
        where = traceback.extract_tb(exc.__traceback__)[-1]
        print(f'identify: internal error, {type(exc).__name__}: {exc} (at '
              f'{Path(where.filename).name}:{where.lineno}); the params file, if written above, '
              f'stands', file=sys.stderr)
        return 3


def _main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='identify', description=__doc__.splitlines()[0])
    ap.add_argument('runs', nargs='+', metavar='RUN.mcap')
    ap.add_argument('--out', required=True, metavar='identified.yaml',
                    help='the params file written (force_loop and position_loop parameters)')
    ap.add_argument('--json', metavar='FILE', help='the estimates, intervals, residuals, fit')
    ap.add_argument('--figure', metavar='FILE.png', help='recorded vs simulated (first run)')
    ap.add_argument('--params-file', action='append', default=[], metavar='FILE.yaml',
                    help='the controllers\' files (their /force_loop, /position_loop and /** '
                         'sections, over what the recording holds): the model constants of a '
                         'run without a force loop')
    ap.add_argument('--no-validate', action='store_true',
                    help='skip the re-run of the recorded scenario on the identified model')
    ap.add_argument('--band', type=float, default=ident.Settings.band,
                    help='[Hz] low-pass of the chamber equations (default %(default)g)')
    ap.add_argument('--friction-band', type=float, default=ident.Settings.friction_band,
                    help='[Hz] low-pass of the motion equation (default %(default)g)')
    ap.add_argument('--friction-smoothing', type=float, default=FRICTION_SMOOTHING,
                    help='[m/s] the friction law\'s tanh velocity, fixed (default %(default)g, '
                         'the rig sheet\'s estimate)')
    ap.add_argument('--hold', action='append', default=[], choices=('m_p', 'load_stiffness',
                                                                   'load_force'),
                    help='hold this motion parameter at the controllers\' value (a mass known '
                         'from the drawing) instead of estimating it; repeatable')
    opts = ap.parse_args(argv)
    st = ident.Settings(band=opts.band, friction_band=opts.friction_band,
                        hold=tuple(opts.hold))
    try:
        runs = [load_run(p, topics_only=READ) for p in opts.runs]
        given = {n: v for n, v in layered_params(opts.params_file).items()
                 if n in ('force_loop', 'position_loop')} if opts.params_file else {}
        knowns = [known_rig(r, opts.friction_smoothing, given,
                            lambda m: print(m, file=sys.stderr)) for r in runs]
        known, prior = knowns[0]
        for r, (k, _) in zip(runs[1:], knowns[1:]):
            if k != known:
                raise ident.NotExcited(f'{r.path}: its rig constants or acquisition differ from '
                                       f'{runs[0].path}\'s: identify one rig at a time')
        sigs = [signals_of(r, known) for r in runs]
        measured_supply = all(s.p_s is not None for s in sigs)
        result = ident.identify(sigs, known, st, prior)
    except (ident.NotExcited, RecordingError, ParamError, OSError) + ident.NUMERICAL as exc:
        print(f'identify: refused: {exc}', file=sys.stderr)
        return 2
    had = {n: getattr(known, n) for n in ('p_S', 'valve_frequency', 'valve_damping')}
    f0 = runs[0].values('force_loop') or {}
    had.update({n: f0[n] for n in ('C_v', 'beta_e', 'C_L') if n in f0})
    had.update(zip(('F_c', 'F_s', 'v_s', 'sigma_v'), prior))
    had.update({n: getattr(known, n) for n in ('m_p', 'load_stiffness', 'load_force')})
    print(table(result, had))
    print('residual RMS: ' + ', '.join(f'{k} {v:.3g}' for k, v in result.residuals.items())
          + '; rows: ' + ', '.join(f'{k} {v}' for k, v in result.rows.items())
          + '; noise estimated: ' + ', '.join(f'{k} {v:.3g}' for k, v in result.noise.items()))
    for note in result.notes:
        print(note)
    Path(opts.out).write_text(params_yaml(result, [str(p) for p in opts.runs], measured_supply))
    print(f'wrote {opts.out}')
    report = report_dict(result)
    warnings = report['structure_warnings']
    if not opts.no_validate:
        try:
            fit, sim = validate(runs[0], result, known)
        except (ParamError, ValueError, ArithmeticError, np.linalg.LinAlgError,
                RuntimeError) as exc:
            # a check, not the result: its failure is said, the params file stands
            print(f'identify: the validation could not run ({type(exc).__name__}: {exc})',
                  file=sys.stderr)
            report['validation_error'] = f'{type(exc).__name__}: {exc}'
            fit, sim = None, None
        if fit is not None:
            print('validation (the recorded scenario re-run on the identified model), NRMSE: '
                  + ', '.join(f'{k} {v:.2f} %' for k, v in fit.items()))
            report['validation_nrmse_percent'] = fit
            warnings += validation_warnings(fit)
            if opts.figure:
                figure(runs[0], sim, known, Path(opts.figure))
                print(f'wrote {opts.figure}')
    for w in warnings:
        msg = f'identify: WARNING, the model\'s structure does not fit: {w["text"]}'
        print(msg)
        print(msg, file=sys.stderr)
    if not warnings:
        print('structure check: each equation\'s residual within '
              f'{checks.STRUCTURE_LEVEL:g} x its noise floor' + (
                  '' if opts.no_validate else f', the validation within {VALIDATION_LEVEL:g} %'))
    if opts.json:
        Path(opts.json).write_text(json.dumps(report, indent=1, default=float))
    return 0


if __name__ == '__main__':
    sys.exit(main())
