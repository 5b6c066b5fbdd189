"""``regress``: controller regression from a recorded run.

    regress RUN.mcap [--set force_loop.K=4.0e+6 ...] [--json OUT.json] [--expect-identical]

Feeds the recorded sensor (/lvdt, both pressures) and reference streams through the controllers'
update of the control cycle (core.cycle.Controllers, the loops the nodes and the rig run) with the recorded parameters, or with
changed ones, and compares the desired force and the servovalve current with the recorded ones. Live
parameter changes recorded on ``/<node>/applied_parameters`` are applied at the sample they acted
from. Unchanged parameters reproduce the recorded current exactly (the controller is deterministic
and the recording holds its inputs bit for bit); a changed gain shows its effect on yesterday's run.
Note that this is open loop: the recorded plant response is replayed, not re-simulated.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass

import numpy as np

from ..core.cycle import Controllers
from ..core.config import CommonParams, build_groups, node_infos, rcl_scalar
from ..core.force_loop import ForceLoop, ForceLoopParams
from ..core.observer import ObserverParams
from ..core.pidf import PidfParams
from ..core.position_loop import PositionController, PositionLoopParams
from ..core.reference import RefSample
from ..core.rig import SensorChainParams
from ..core.sensors import Measurement
from ..core.spec import ParamError
from ..core.velocity import VelocityParams
from ..recording.mcapio import RecordingError
from ..recording.run import RecordedRun, load_run


@dataclass
class Regression:
    samples: int
    current: np.ndarray          # recomputed [A]
    current_recorded: np.ndarray
    F_pd: np.ndarray
    F_pd_recorded: np.ndarray

    def summary(self) -> dict:
        """Compared over the samples that have a recorded answer (a run stopped by SIGINT can end
        with a sample the force loop had not answered yet)."""
        have = np.isfinite(self.current_recorded) & np.isfinite(self.current)
        di = self.current[have] - self.current_recorded[have]
        df = self.F_pd - self.F_pd_recorded
        fin = np.isfinite(df)
        return dict(samples=self.samples, samples_compared=int(have.sum()),
                    current_identical=bool(np.array_equal(self.current[have],
                                                          self.current_recorded[have])),
                    current_samples_differing=int(np.count_nonzero(di)),
                    max_current_diff_ma=float(np.max(np.abs(di))) * 1e3,
                    rms_current_diff_ma=float(np.sqrt(np.mean(di * di))) * 1e3,
                    desired_force_identical=bool(np.array_equal(self.F_pd[fin],
                                                                self.F_pd_recorded[fin])),
                    max_desired_force_diff_n=float(np.max(np.abs(df[fin]))) if fin.any() else None)


def _node_values(run: RecordedRun, node: str, overrides: dict) -> dict:
    vals = run.values(node)
    if vals is None:
        # without them the regression would run the defaults and report a difference that is
        # not the controller's
        raise RecordingError(f'{run.path}: the parameters /{node} started with are not in the '
                             f'file (metadata ehcascade_ros/parameters/{node}): cannot regress')
    vals.update(overrides.get(node, {}))
    return vals


def parse_overrides(items) -> dict[str, dict]:
    """``node.param=value`` items, values typed as rcl types them (``4.0e+6`` a double)."""
    out: dict[str, dict] = {}
    for item in items or ():
        key, sep, text = item.partition('=')
        node, dot, name = key.partition('.')
        if not sep or not dot or node not in ('position_loop', 'force_loop'):
            raise ParamError(f'--set {item!r}: write position_loop.NAME=VALUE or force_loop.NAME=VALUE')
        if name not in node_infos(node):
            raise ParamError(f'--set {item!r}: {node} has no parameter {name}')
        out.setdefault(node, {})[name] = rcl_scalar(text, quoted=False)
    return out


def regress(run: RecordedRun, overrides: dict | None = None) -> Regression:
    overrides = overrides or {}
    pv = _node_values(run, 'position_loop', overrides)
    pg = build_groups('position_loop', pv)
    period = 1.0 / pg[CommonParams].control_rate
    delay = pg[CommonParams].command_delay
    pos = PositionController(pg[PositionLoopParams], pg[PidfParams], pg[VelocityParams], period,
                             delay, pg[SensorChainParams], pg[ObserverParams])
    cascade = pg[PositionLoopParams].mode == 'cascade'
    fv = _node_values(run, 'force_loop', overrides) if cascade else {}
    fg = build_groups('force_loop', fv) if cascade else None
    force = (ForceLoop(fg[ForceLoopParams], period, delay, fg[SensorChainParams].measurement_delay,
                       fg[SensorChainParams].pressure_filter_frequency) if cascade else None)
    loops = Controllers(pos, force)
    events = {}
    for stamp, node, changed in run.applied:
        # a changed value given with --set wins over the recorded live change of the same name
        changed = {k: v for k, v in changed.items() if k not in overrides.get(node, {})}
        events.setdefault(stamp, []).append((node, changed))
    s = run.series
    n = len(s['stamp_ns'])
    cur = np.full(n, math.nan)
    fpd = np.full(n, math.nan)
    pos_ran = _computed(s.get('position.position_error'), n)
    force_ran = _computed(s.get('force.sliding_surface'), n)
    for k in range(n):
        for node, changed in events.get(int(s['stamp_ns'][k]), ()):
            if node == 'position_loop':
                pv.update({a: tuple(b) if isinstance(b, list) else b for a, b in changed.items()})
                pg = build_groups('position_loop', pv)
                pos.set_params(pg[PositionLoopParams], pg[PidfParams], pg[VelocityParams])
            elif node == 'force_loop' and force is not None:
                fv.update(changed)
                fg = build_groups('force_loop', fv)
                force.params = fg[ForceLoopParams]
        ref = RefSample(s['x_d'][k], s['v_d'][k], s['a_d'][k], s['j_d'][k])
        x, pb, pt, vm = s['x_meas'][k], s['p_b_abs'][k], s['p_t_abs'][k], s['v_meas'][k]
        if not all(map(math.isfinite, (x, pb, pt) + tuple(ref))):
            # a sample whose inputs were not all recorded (the run was stopped there): the
            # controllers' state after it would be a guess, so the comparison ends here
            cur[k:] = math.nan
            break
        if not pos_ran[k]:
            continue            # a sample the loops skipped (too late to answer): so here
        ahead = RefSample(s['x_d_ahead'][k], s['v_d_ahead'][k], s['a_d_ahead'][k],
                          s['j_d_ahead'][k]) if pos.predicting and delay else None
        if ahead is not None and not all(map(math.isfinite, ahead)):
            # the reference d periods ahead is not in the file (the rig records the reference
            # at its samples: the last d have none): the comparison ends here
            cur[k:] = math.nan
            break
        ps = s['p_supply'][k] if 'p_supply' in s else math.nan    # absolute, if recorded
        u = loops.update(ref, Measurement(x, pb, pt, vm, ps), ahead, run_force=force_ran[k])
        fpd[k] = u.position.F_pd if cascade else math.nan
        cur[k] = u.current
    return Regression(n, cur, s['current'], fpd, s['F_pd'])


def _computed(state, n: int) -> np.ndarray:
    """Which samples a loop computed: those with its recorded state, and every sample after the
    last one that has it (a run stopped there: compared as far as it was recorded). A sample
    without it before that was skipped by the loop: the composed rig skips a tick whose answer
    could not come in time any more, the separate loops a sample that a newer one superseded."""
    ran = np.ones(n, dtype=bool)
    if state is not None:
        fin = np.isfinite(state)
        have = np.flatnonzero(fin)
        if len(have):
            ran[:have[-1]] = fin[:have[-1]]
    return ran


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('file', help='a recorded run (.mcap)')
    ap.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE',
                    help='change a controller parameter (repeatable)')
    ap.add_argument('--json', help='write the comparison to this file')
    ap.add_argument('--expect-identical', action='store_true',
                    help='exit 2 unless the recomputed current equals the recorded one exactly')
    args = ap.parse_args(argv)
    try:
        overrides = parse_overrides(args.set)
    except ParamError as exc:
        print(f'regress: {exc}', file=sys.stderr)
        return 1
    try:
        run = load_run(args.file)
        res = regress(run, overrides).summary()
    except RecordingError as exc:
        print(f'regress: {exc}', file=sys.stderr)
        return 1
    except ParamError as exc:
        # the recorded parameters (or an override against them) do not make a valid controller
        print(f'regress: {args.file}: {exc}', file=sys.stderr)
        return 1
    res['file'], res['changed'] = args.file, args.set
    print(f'{args.file}: {res["samples"]} samples; recomputed current '
          + ('identical to the recorded one' if res['current_identical'] else
             f'differs in {res["current_samples_differing"]} samples: max '
             f'{res["max_current_diff_ma"]:.4g} mA, rms {res["rms_current_diff_ma"]:.4g} mA')
          + (f'; desired force max diff {res["max_desired_force_diff_n"]:.4g} N'
             if res['max_desired_force_diff_n'] is not None else ''))
    if args.json:
        with open(args.json, 'w') as fh:
            json.dump(res, fh, indent=2)
    if args.expect_identical and not res['current_identical']:
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
