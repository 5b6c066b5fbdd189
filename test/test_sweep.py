"""The sweep command: study files, designs, rows equal to single runs, resume,
failures as rows, interruption, a 2-worker LocalCluster, the sweep report, the eq (21) bound
column. No ROS. The studies here run the nominal scenario shortened to SHORT seconds."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from ehcascade_ros.tools import sweep, sweep_report
from ehcascade_ros.core import bounds
from ehcascade_ros.core.friction import friction_force
from ehcascade_ros.core.montecarlo import spread
from ehcascade_ros.core.rig import C_V_DEFAULT
from ehcascade_ros.core.runner import Scenario, run_scenario
from ehcascade_ros.tools.study import StudyError, base_values, design_matrix, load_study, nominal

from helpers import CONFIG, scenario

ROOT = Path(__file__).resolve().parents[1]
SHORT = 0.3      # s: plant.duration of the test studies (metrics over 0.2-0.3 s)
BASE = dict(name='nominal', scenario=['nominal'], gains='rate_aware',
            set={'plant.duration': SHORT})


def study_file(tmp_path, design, controllers=('robust',), name='t', base=None, **top):
    doc = dict(name=name, base=dict(BASE, **(base or {})), controllers=list(controllers),
               design=design, **top)
    f = tmp_path / f'{name}.yaml'
    f.write_text(yaml.safe_dump(doc, sort_keys=False))
    return f


def sweep_run(path, out, **kw):
    logs = []
    s = sweep.run_study(sweep.make_plan(load_study(path)), out, progress=False,
                        log=logs.append, **kw)
    return s, logs


def rows_of(out) -> list[dict]:
    return pq.read_table(out).to_pylist()


def assert_rows_as_in_this_process(study, out, tmp_path, n):
    """The rows in ``out`` (from a cluster) are those of the same study run in this process,
    every column but the wall time, and there are n."""
    sweep_run(study, tmp_path / 'local.parquet')
    want = {r['run_id']: r for r in rows_of(tmp_path / 'local.parquet')}
    got = {r['run_id']: r for r in rows_of(out)}
    assert set(got) == set(want) and len(got) == n
    for rid, r in got.items():
        for k, v in r.items():
            assert k == 'wall_s' or same(v, want[rid][k]), (rid, k, v, want[rid][k])


def same(a, b) -> bool:
    """Equal values, NaN equal to NaN and to None (a float metric the run does not have)."""
    if isinstance(a, float) and math.isnan(a):
        return b is None or (isinstance(b, float) and math.isnan(b))
    return a == b


# --- study files -------------------------------------------------------------------------------

def test_every_study_file_under_config_loads_and_plans():
    """config/studies/ holds the promised studies, each valid with a base that builds for every
    controller; the Monte Carlo one is core.montecarlo's spread with test_adaptive's seed, the
    identification one its identification spread with bench_identify's."""
    files = sorted((CONFIG / 'studies').glob('*.yaml'))
    kinds = {}
    for f in files:
        plan = sweep.make_plan(load_study(f))
        kinds[plan.study.name] = plan.study.kind
        for c in plan.study.controllers:
            assert plan.matrices[c].shape == (plan.study.n, len(plan.study.varied))
    assert kinds == {'demo_montecarlo': 'monte_carlo', 'gain_grid': 'grid',
                     'estimates_lhs': 'latin_hypercube', 'identification': 'monte_carlo',
                     'structural': 'monte_carlo',
                     **{f'latency_{s}': 'grid' for s in ('nominal', 'cv_friction', 'supply_valve',
                                                         'experiment',
                                                         'experiment_close_coupled')}}
    mc = sweep.make_plan(load_study(CONFIG / 'studies' / 'demo_montecarlo.yaml'))
    assert mc.study.n == 200 and mc.study.controllers == ('robust', 'nominal', 'adaptive_robust',
                                                           'pidf')
    want = spread('plant_and_sensors', 200, 14)   # the rigs test_targets' Monte Carlo runs
    keys = [v.name for v in mc.study.varied]
    for c in mc.study.controllers:
        assert mc.matrices[c].tolist() == [[p[k] for k in keys] for p in want]
    # the identification study: bench_identify's 20 plants, identified
    ident = sweep.make_plan(load_study(CONFIG / 'studies' / 'identification.yaml'))
    assert ident.study.analysis == 'identification' and ident.study.n == 20
    want = spread('identification', 20, 11)
    keys = [v.name for v in ident.study.varied]
    assert ident.matrices['pidf'].tolist() == [[p[k] for k in keys] for p in want]
    # the structural family: bench_structural's rigs (its default seed), every deviation a column
    st = sweep.make_plan(load_study(CONFIG / 'studies' / 'structural.yaml'))
    want = spread('structural', 207, 37)
    keys = [v.name for v in st.study.varied]
    assert set(keys) == set(want[0])
    assert st.matrices['adaptive_robust'].tolist() == [[p[k] for k in keys] for p in want]


def _doc(**changes):
    doc = dict(name='v', base=dict(scenario=['nominal'], gains='simulation'),
               controllers=['robust'],
               design=dict(kind='grid', parameters={'force_loop.K': [2.0e+6, 3.0e+6]}))
    doc.update(changes)
    return yaml.safe_dump(doc, sort_keys=False)


def _design(**design):
    return _doc(design=design)


@pytest.mark.parametrize('text,where', [
    ('name: v\ndesign: [\n', 'malformed YAML'),
    (_doc(desing={}), "desing: unknown key (did you mean 'design'?)"),
    (_design(kind='grid', parameters={'plnt.C_v': [1.0]}),
     "design.parameters.plnt.C_v: no node 'plnt'"),
    (_design(kind='grid', parameters={'plant.C_x': [1.0]}),
     "design.parameters.plant.C_x: plant has no parameter 'C_x'"),
    (_design(kind='grid', parameters={'force_loop.mode': ['sliding']}),
     'design.parameters.force_loop.mode: force_loop.mode is a str parameter'),
    (_design(kind='grid', parameters={'force_loop.K': {'start': 1.0, 'stop': 2.0, 'num': 0}}),
     'design.parameters.force_loop.K.num: must be > 0'),
    (_design(kind='grid', parameters={'force_loop.K': {'start': 1.0, 'stop': 2.0}}),
     'design.parameters.force_loop.K.num: missing'),
    (_design(kind='latin_hypercube', n=8, seed=1,
             parameters={'force_loop.C_v': {'scale': [1.2, 0.8]}}),
     'design.parameters.force_loop.C_v.scale: low 1.2 must be below high 0.8'),
    (_design(kind='latin_hypercube', seed=1, parameters={'force_loop.C_v': {'scale': [0.8, 1.2]}}),
     'design.n: missing'),
    (_design(kind='monte_carlo', n=4, seed=1,
             parameters={'plant.beta_e': {'distribution': 'normal', 'mean': 1.0e9, 'std': -1.0}}),
     'design.parameters.plant.beta_e.std: must be > 0'),
    (_design(kind='monte_carlo', n=4, seed=1,
             parameters={'plant.beta_e': {'distribution': 'lognormal', 'range': [1.0, 2.0]}}),
     'design.parameters.plant.beta_e.distribution: expected uniform or normal'),
    (_design(kind='monte_carlo', n=4, seed=1, spread='unknown'), 'design.spread: expected one of'),
    (_design(kind='monte_carlo', n=4, seed=1, spread='plant',
             parameters={'plant.C_v': {'scale': [0.9, 1.1]}}),
     'design.parameters.plant.C_v: also varied by the spread'),
    (_doc(controllers=['robst']), 'controllers[0]: no file'),
    (_doc(base=dict(scenario=['nominal'], gains='simulation', set={'plant.duration': 'long'})),
     'base.set.plant.duration: plant.duration: expected a double'),
    (_doc(base=dict(scenario=['nominal'], gains='simulatoin')), 'base.gains: no file'),
    ('name: v\nname: w\n', "key 'name' given twice"),
    # the nominal of a scale must be non-zero: found when the base is read, before any run
    (_design(kind='grid', parameters={'plant.load_force': {'scale': [0.5, 1.5]}}),
     'design.parameters.plant.load_force: its nominal value is 0.0'),
])
def test_a_bad_study_file_is_refused_naming_the_file_and_the_key(tmp_path, text, where):
    f = tmp_path / 'bad.yaml'
    f.write_text(text)
    with pytest.raises(StudyError) as err:
        sweep.make_plan(load_study(f))
    assert str(f) in str(err.value) and where in str(err.value), str(err.value)


def test_the_command_refuses_a_bad_study_before_any_run(tmp_path, capsys):
    f = tmp_path / 'bad.yaml'
    f.write_text(_design(kind='grid', parameters={'position_loop.kp': [1.0e6]}))
    out = tmp_path / 'never'
    assert sweep.main([str(f), '--out', str(out), '--workers', '0', '--no-progress']) == 2
    msg = capsys.readouterr().err
    assert 'design.parameters.position_loop.kp' in msg and 'did you mean k_p' in msg
    assert not out.exists()


# --- designs -----------------------------------------------------------------------------------

def test_a_grid_is_the_full_factorial_first_parameter_slowest(tmp_path):
    f = study_file(tmp_path, dict(kind='grid', parameters={
        'force_loop.K': [1.0e+6, 2.0e+6],
        'position_loop.k_p': {'start': 5.0e+5, 'stop': 1.5e+6, 'num': 3},
        'plant.C_v': {'scale': [0.9, 1.1]}}))
    s = load_study(f)
    m = design_matrix(s, base_values(s, 'robust'))
    want = [[K, kp, C_V_DEFAULT * c] for K in (1.0e6, 2.0e6) for kp in (5.0e5, 1.0e6, 1.5e6)
            for c in (0.9, 1.1)]
    assert s.n == 12 and m.tolist() == want


def test_a_latin_hypercube_puts_one_point_in_each_slice_of_each_range(tmp_path):
    """LHS's defining property: with n points, each parameter's range cut into n equal slices
    holds one point per slice; the same seed gives the same points, another seed others."""
    def points(seed):
        f = study_file(tmp_path, dict(kind='latin_hypercube', n=10, seed=seed, parameters={
            'force_loop.beta_e': {'range': [7.0e+8, 1.3e+9]},
            'force_loop.C_v': {'scale': [0.85, 1.15]}}), name=f'lhs{seed}')
        s = load_study(f)
        return design_matrix(s, base_values(s, 'robust'))
    m = points(3)
    for col, (lo, hi) in zip((m[:, 0], m[:, 1] / C_V_DEFAULT), ((7.0e8, 1.3e9), (0.85, 1.15))):
        assert sorted(np.floor((col - lo) / (hi - lo) * 10).astype(int)) == list(range(10))
    assert np.array_equal(points(3), m) and not np.array_equal(points(4), m)


def test_monte_carlo_points_are_seeded_per_point_and_scale_the_nominal(tmp_path):
    """Point i comes from the seed sequence [seed, i]: a larger n keeps the first points; the
    uniform factors stay within their range of the nominal."""
    def points(n):
        f = study_file(tmp_path, dict(kind='monte_carlo', n=n, seed=7, parameters={
            'force_loop.beta_e': {'distribution': 'uniform', 'scale': [0.7, 1.3]},
            'plant.m_p': {'distribution': 'normal', 'scale': {'mean': 1.0, 'std': 0.05}},
            'plant.load_force': {'distribution': 'normal', 'mean': 0.0, 'std': 50.0}}),
            name=f'mc{n}')
        s = load_study(f)
        values = base_values(s, 'robust')
        assert nominal(values, s.varied[0]) == 1.0e9 and nominal(values, s.varied[1]) == 12.0
        return design_matrix(s, values)
    small, large = points(5), points(40)
    assert np.array_equal(large[:5], small)
    assert np.all((large[:, 0] >= 0.7e9) & (large[:, 0] <= 1.3e9))
    assert len(np.unique(large[:, 2])) == 40


# --- rows --------------------------------------------------------------------------------------

def test_the_metric_columns_are_the_runners_metrics():
    """The Parquet schema's metric columns are exactly the keys run_scenario's metrics have (the
    ones metrics.json has), so a metric added to compute_metrics fails here, not silently."""
    m = run_scenario(scenario('nominal', 'robust'), steps=500).metrics
    assert {k for k, _, _ in sweep.METRICS} == set(m) - {'scenario', 'controller'}


@pytest.fixture(scope='module')
def grid_sweep(tmp_path_factory):
    """A 2 x 2 grid (force_loop.K absolute, plant.C_v as factors) with three controllers, run in
    this process."""
    tmp = tmp_path_factory.mktemp('grid')
    f = study_file(tmp, dict(kind='grid', parameters={'force_loop.K': [2.0e+6, 4.0e+6],
                                                      'plant.C_v': {'scale': [0.9, 1.1]}}),
                   controllers=('robust', 'pidf', 'adaptive_robust'), name='grid')
    s, _ = sweep_run(f, tmp / 'grid.parquet')
    return f, tmp / 'grid.parquet', s


def test_rows_equal_single_in_process_runs(grid_sweep, tmp_path):
    """Each row's metrics and eq (21) bound equal runner.run_scenario's on a scenario built apart
    from the sweep (the study's params files plus a file with the point's values). Tolerance 1e-12
    relative: the same computation (the batch core compiles the scalar core's kernels; measured:
    equal to the last bit)."""
    f, out, summary = grid_sweep
    study = load_study(f)
    rows = rows_of(out)
    assert summary.ran == len(rows) == 12 and summary.failures == 0
    assert {r['run_id'] for r in rows} == {f'grid/{i:06d}/{c}' for i in range(4)
                                           for c in study.controllers}
    # factor x nominal, divided back: a product and a quotient, each rounded once (~2e-16),
    # so 12 digits tell 0.9 from 1.1 with room to spare
    assert {round(r['plant.C_v'] / C_V_DEFAULT, 12) for r in rows} == {0.9, 1.1}
    for r in rows:
        point = tmp_path / 'point.yaml'
        point.write_text(f'plant:\n  ros__parameters:\n    duration: {SHORT!r}\n'
                         f'    C_v: {r["plant.C_v"]!r}\n'
                         f'force_loop:\n  ros__parameters:\n    K: {r["force_loop.K"]!r}\n')
        res = run_scenario(Scenario.from_files(study.files[r['controller']] + [point], 'nominal',
                                               r['controller']))
        for key, want in res.metrics.items():
            got = r[key]
            if isinstance(want, float):
                assert math.isclose(got, want, rel_tol=1e-12, abs_tol=0.0), (r['run_id'], key)
            else:
                assert same(got, want), (r['run_id'], key, got, want)
        bound = bounds.eq21_bound(res) * 1e3
        assert same(r['eq21_bound_mm'], bound) or math.isclose(r['eq21_bound_mm'], bound,
                                                               rel_tol=1e-12)
        assert math.isnan(r['eq21_bound_mm']) == (r['controller'] == 'pidf')
        assert r['failure'] is None and r['seed'] is None and r['wall_s'] > 0.0


def test_the_results_carry_units_and_the_study(grid_sweep):
    _, out, _ = grid_sweep
    schema = pq.read_schema(sweep.part_files(out)[0])
    assert schema.field('plant.C_v').metadata == {b'unit': b'm^3/(s*A*sqrt(Pa))'}
    assert schema.field('force_loop.K').metadata == {b'unit': b'N/s'}
    assert schema.field('max_error_mm').metadata == {b'unit': b'mm'}
    meta = json.loads(schema.metadata[sweep.META_KEY])
    assert meta['study'] == 'grid' and meta['kind'] == 'grid' and meta['n'] == 4


def test_bad_configurations_and_trips_are_rows_and_the_study_completes(tmp_path):
    """A bulk modulus above its schema range: a configuration failure (NaN metrics, null counts);
    a following-error limit of 2 µm (the runs' error is ~0.1 mm): an interlock trip, its metrics
    kept; the other runs as usual; every part has the same columns."""
    f = study_file(tmp_path, dict(kind='grid', parameters={
        'plant.beta_e': [1.0e+9, 2.0e+10], 'plant.position_error_limit': [0.005, 2.0e-6]}),
        controllers=('robust', 'pidf'))
    out = tmp_path / 'f.parquet'
    s, _ = sweep_run(f, out, chunk=1, flush_s=0.0)
    rows = {(r['plant.beta_e'], r['plant.position_error_limit'], r['controller']): r
            for r in rows_of(out)}
    assert s.ran == len(rows) == 8 and s.failures == 6
    for ctl in ('robust', 'pidf'):
        ok, trip = rows[(1.0e9, 0.005, ctl)], rows[(1.0e9, 2.0e-6, ctl)]
        assert ok['failure'] is None and ok['interlock'] is None and ok['max_error_mm'] > 0.0
        assert trip['failure'].startswith('interlock: following error')
        assert trip['failure'] == f'interlock: {trip["interlock"]}' and trip['max_error_mm'] > 0.0
        for limit in (0.005, 2.0e-6):
            bad = rows[(2.0e10, limit, ctl)]
            assert bad['failure'].startswith('configuration: plant.beta_e: 20000000000.0 Pa is '
                                             'above the maximum'), bad['failure']
            assert all(math.isnan(bad[k]) for k, t, _ in sweep.METRICS if t is float)
            assert all(bad[k] is None for k, t, _ in sweep.METRICS if t is int)
            assert math.isnan(bad['eq21_bound_mm'])
    schemas = {pq.read_schema(p).remove_metadata() for p in sweep.part_files(out)}
    assert len(sweep.part_files(out)) == 8 and len(schemas) == 1


def test_an_exception_in_a_run_is_its_row():
    """The metrics window starting after the run's end: compute_metrics raises, the row says so."""
    s = load_study(CONFIG / 'studies' / 'gain_grid.yaml')
    values = base_values(s, 'robust')
    values['plant']['duration'] = SHORT
    values['recorder']['metrics_start'] = 0.5
    row = sweep.run_point(values, 'cv_friction', 'robust')
    assert row['failure'].startswith('ValueError: metrics_start 0.5 s is after the end of the run')
    assert 'max_error_mm' not in row and row['wall_s'] > 0.0


# --- the results directory: resume, refusal, interruption --------------------------------------

def test_resume_runs_only_what_is_not_there(tmp_path):
    """--limit 2, then the rest; again: nothing; a part file deleted: only its run again."""
    f = study_file(tmp_path, dict(kind='grid', parameters={
        'force_loop.K': [2.0e+6, 3.0e+6, 4.0e+6, 5.0e+6]}))
    out = tmp_path / 'r.parquet'
    s, _ = sweep_run(f, out, chunk=1, flush_s=0.0, limit=2)
    assert (s.ran, s.skipped) == (2, 0)
    s, logs = sweep_run(f, out, chunk=1, flush_s=0.0)
    assert (s.ran, s.skipped) == (2, 2) and logs[0].startswith('sweep t: 2 of 4 runs already in')
    parts = sweep.part_files(out)
    assert len(parts) == 4 and len(rows_of(out)) == 4
    s, logs = sweep_run(f, out, chunk=1, flush_s=0.0)
    assert (s.ran, s.skipped) == (0, 4) and sweep.part_files(out) == parts
    gone = pq.read_table(parts[1]).column('run_id').to_pylist()
    parts[1].unlink()
    s, _ = sweep_run(f, out, chunk=1, flush_s=0.0)
    assert (s.ran, s.skipped) == (1, 3)
    assert pq.read_table(sweep.part_files(out)[-1]).column('run_id').to_pylist() == gone
    ids = [r['run_id'] for r in rows_of(out)]
    assert sorted(ids) == sorted(set(ids)) and len(ids) == 4


def test_a_changed_study_is_refused_against_its_results(tmp_path, monkeypatch):
    f = study_file(tmp_path, dict(kind='grid', parameters={'force_loop.K': [2.0e+6, 3.0e+6]}))
    out = tmp_path / 'c.parquet'
    sweep_run(f, out)
    study_file(tmp_path, dict(kind='grid', parameters={'force_loop.K': [2.0e+6, 3.5e+6]}))
    with pytest.raises(sweep.StoreError, match='written by a different study .the design changed'):
        sweep_run(f, out)
    study_file(tmp_path, dict(kind='grid', parameters={'force_loop.K': [2.0e+6, 3.0e+6]}),
               base=dict(set={'plant.duration': 0.25}))
    with pytest.raises(sweep.StoreError, match='the params files of robust changed'):
        sweep_run(f, out)
    # the same study after the core's equations changed: its rows would mix two versions
    study_file(tmp_path, dict(kind='grid', parameters={'force_loop.K': [2.0e+6, 3.0e+6]}))
    from ehcascade_ros.core import batch
    monkeypatch.setattr(batch, 'source_hash', lambda folder=None: 'another version')
    with pytest.raises(sweep.StoreError, match="the core's code"):
        sweep_run(f, out)
    assert len(rows_of(out)) == 2


def test_two_sweeps_cannot_write_one_directory(tmp_path):
    from ehcascade_ros.tools.study import fingerprint
    f = study_file(tmp_path, dict(kind='grid', parameters={'force_loop.K': [2.0e+6]}))
    out = tmp_path / 'l.parquet'
    plan = sweep.make_plan(load_study(f))
    fp = fingerprint(plan.study, plan.bases)
    holder = sweep.ResultStore(out, sweep.arrow_schema(plan.study, fp), fp)
    try:
        with pytest.raises(sweep.StoreError, match='another sweep is writing to it'):
            sweep_run(f, out)
    finally:
        holder.close()
    s, _ = sweep_run(f, out)
    assert s.ran == 1


def _interrupt_on_call(monkeypatch, target, name, n, before=None):
    """Make ``target.name`` raise KeyboardInterrupt (a Ctrl-C) at its n-th call."""
    real = getattr(target, name)
    calls = []

    def fake(*a, **kw):
        calls.append(1)
        if len(calls) == n:
            if before:
                before(*a, **kw)
            raise KeyboardInterrupt
        return real(*a, **kw)
    monkeypatch.setattr(target, name, fake)


def test_an_interrupted_study_keeps_every_finished_row(tmp_path, monkeypatch):
    """Ctrl-C during the third chunk: the two chunks finished are written, the summary says
    interrupted; the same command completes the rest, no run twice."""
    f = study_file(tmp_path, dict(kind='grid', parameters={
        'force_loop.K': [2.0e+6, 3.0e+6, 4.0e+6, 5.0e+6, 6.0e+6]}))
    out = tmp_path / 'i.parquet'
    _interrupt_on_call(monkeypatch, sweep, 'run_chunk', 3)
    s, _ = sweep_run(f, out, chunk=1, flush_s=60.0)      # no part before the end
    assert s.interrupted and s.ran == 2 and len(rows_of(out)) == 2
    monkeypatch.undo()
    s, _ = sweep_run(f, out)
    assert not s.interrupted and (s.ran, s.skipped) == (3, 2)
    ids = [r['run_id'] for r in rows_of(out)]
    assert len(ids) == len(set(ids)) == 5


def test_an_interrupted_part_write_leaves_no_part_and_loses_no_row(tmp_path, monkeypatch):
    """Ctrl-C while a part is being written (half a file on disk): no part file appears, the
    rows stay buffered and the final flush writes them; nothing is left under a temporary name."""
    import pyarrow.parquet as pqm
    f = study_file(tmp_path, dict(kind='grid', parameters={'force_loop.K': [2.0e+6, 3.0e+6]}))
    out = tmp_path / 'w.parquet'

    def half_a_file(table, where, **kw):
        Path(where).write_bytes(b'PAR1' + b'\0' * 100)
    _interrupt_on_call(monkeypatch, pqm, 'write_table', 1, before=half_a_file)
    s, _ = sweep_run(f, out, chunk=1, flush_s=0.0)
    assert s.interrupted
    assert [r['run_id'] for r in rows_of(out)] == ['t/000000/robust'] and s.ran == 1
    assert len(sweep.part_files(out)) == 1 and not list(out.glob('.part-*'))


def test_ctrl_c_to_the_command_writes_what_finished(tmp_path):
    """The command in its own process, SIGINT once its progress bar has counted a finished run
    (read from its stderr as it comes, not slept for): exit 130, every run it reports is in the
    results, no temporary file; run again (here, --limit 3) it goes on with no run twice."""
    import re
    import select
    f = study_file(tmp_path, dict(kind='monte_carlo', n=2000, seed=1, parameters={
        'force_loop.K': {'distribution': 'uniform', 'scale': [0.8, 1.2]}}))
    out = tmp_path / 'k.parquet'
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, '-m', 'ehcascade_ros.tools.sweep', str(f), '--out', str(out), '--workers',
           '0', '--chunk', '1']
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    seen = b''
    try:
        deadline = time.monotonic() + 120.0
        while not re.search(rb'\| *[1-9][0-9]*/2000 ', seen):     # tqdm: "| 37/2000 [..."
            left = deadline - time.monotonic()
            assert left > 0, f'no finished run within 120 s: {seen[-500:]!r}'
            if select.select([p.stderr], [], [], left)[0]:
                chunk = os.read(p.stderr.fileno(), 65536)
                assert chunk, ('the command closed its stderr', p.communicate(), seen)
                seen += chunk
        p.send_signal(signal.SIGINT)
        stdout, rest = p.communicate(timeout=60)
        stdout, stderr = stdout.decode(), (seen + rest).decode(errors='replace')
    finally:
        p.kill()
    assert p.returncode == 130, (stdout, stderr)
    ran = int(stdout.split('runs:')[1].split()[0])
    assert 'interrupted' in stdout and 0 < ran < 2000
    assert len(rows_of(out)) == ran and not list(out.glob('.part-*'))
    again, _ = sweep_run(f, out, limit=3)
    assert (again.ran, again.skipped) == (3, ran)
    ids = [r['run_id'] for r in rows_of(out)]
    assert len(ids) == len(set(ids)) == ran + 3


# --- Dask --------------------------------------------------------------------------------------

def test_a_small_study_on_a_two_worker_local_cluster(tmp_path, capsys):
    """The command on a LocalCluster of 2 worker processes: the same rows as in this process."""
    f = study_file(tmp_path, dict(kind='monte_carlo', n=4, seed=5, parameters={
        'force_loop.K': {'distribution': 'uniform', 'scale': [0.8, 1.2]},
        'plant.m_p': {'distribution': 'normal', 'scale': {'mean': 1.0, 'std': 0.05}}}),
        controllers=('robust', 'pidf'))
    out = tmp_path / 'd.parquet'
    assert sweep.main([str(f), '--out', str(out), '--workers', '2', '--no-progress']) == 0
    text = capsys.readouterr().out
    assert 'runs:    8 done now (0 failed), 0 skipped' in text and '2 workers' in text
    assert 'runs/s' in text and 'peak RSS' in text
    assert_rows_as_in_this_process(f, out, tmp_path, 8)


# --- the report --------------------------------------------------------------------------------

@pytest.fixture(scope='module')
def failing_grid(tmp_path_factory):
    """3 bulk moduli (one out of range) x 2 following-error limits (one trips) x robust, pidf."""
    tmp = tmp_path_factory.mktemp('report')
    f = study_file(tmp, dict(kind='grid', parameters={
        'plant.beta_e': [8.0e+8, 1.2e+9, 2.0e+10], 'plant.position_error_limit': [0.005, 2.0e-6]}),
        controllers=('robust', 'pidf'), name='rep')
    sweep_run(f, tmp / 'rep.parquet')
    return tmp / 'rep.parquet'


def test_the_sweep_report_writes_its_figures_and_its_table(failing_grid, tmp_path, capsys):
    from ehcascade_ros.tools.report import main as report_main
    out = tmp_path / 'rep'
    assert report_main(['--sweep', str(failing_grid), '--out', str(out)]) == 0
    assert 'worst max' in capsys.readouterr().out
    for name in ('summary.json', 'summary.md', 'heatmap_robust.png', 'heatmap_pidf.png',
                 'bound_vs_error.png', 'max_error_distribution.png'):
        assert (out / name).stat().st_size > 0, name
    s = json.loads((out / 'summary.json').read_text())
    md = (out / 'summary.md').read_text()
    rows = rows_of(failing_grid)
    for ctl in ('robust', 'pidf'):
        mine = [r for r in rows if r['controller'] == ctl]
        ok = [r for r in mine if r['failure'] is None]
        e = np.array([r['max_error_mm'] for r in ok])
        got = s['controllers'][ctl]
        assert (got['runs'], got['failures'], len(ok)) == (6, 4, 2)
        assert got['median_max_error_mm'] == float(np.median(e))
        assert got['p95_max_error_mm'] == float(np.percentile(e, 95))
        assert got['worst_max_error_mm'] == float(e.max())
        worst = max(ok, key=lambda r: r['max_error_mm'])
        assert got['worst']['run_id'] == worst['run_id']
        assert got['worst']['parameters']['plant.beta_e'] == worst['plant.beta_e']
        bounded = [r for r in ok if not math.isnan(r['eq21_bound_mm'])]
        assert got['bound_defined'] == len(bounded) == (2 if ctl == 'robust' else 0)
        assert got['bound_violations'] == sum(r['max_error_mm'] > r['eq21_bound_mm']
                                              for r in bounded)
        assert f'| {ctl} | 6 runs | 4 runs | {np.median(e):.4f} mm |' in md
        assert f'{e.max():.4f} mm at `{worst["run_id"]}`' in md


def test_the_report_of_a_monte_carlo_sweep_bins_its_heat_maps(tmp_path):
    f = study_file(tmp_path, dict(kind='monte_carlo', n=12, seed=2, parameters={
        'plant.C_v': {'distribution': 'uniform', 'scale': [0.9, 1.1]},
        'plant.beta_e': {'distribution': 'uniform', 'scale': [0.8, 1.2]},
        'force_loop.K': {'distribution': 'uniform', 'scale': [0.8, 1.2]}}), name='mcr')
    sweep_run(f, tmp_path / 'mcr.parquet')
    s = sweep_report.write_report(tmp_path / 'mcr.parquet', tmp_path / 'out')
    assert s['controllers']['robust']['runs'] == 12 and s['kind'] == 'monte_carlo'
    assert s['figures'] == ['heatmap_robust.png', 'bound_vs_error.png',
                            'max_error_distribution.png']
    assert all((tmp_path / 'out' / p).stat().st_size > 0 for p in s['figures'])


def test_the_report_maps_the_factors_a_study_varies_independently(tmp_path):
    """The plant spread draws F_c, F_s and sigma_v with one friction factor: the report takes them
    as one factor (their ratios hold over every run), not three maps of a diagonal line; C_v and
    beta_e, drawn apart, stay factors of their own. Built from the spread itself (40 plants)."""
    plants = spread('plant', 40, 3)
    keys = ['plant.C_v', 'plant.F_c', 'plant.F_s', 'plant.sigma_v', 'plant.beta_e']
    cols = {k: np.array([p[k.split('.')[1]] for p in plants]) for k in keys}
    meta = dict(varied=[dict(key=k, unit='') for k in keys])
    got = sweep_report.factors(meta, cols)
    assert [f['key'] for f in got] == ['plant.C_v', 'plant.F_c, plant.F_s, plant.sigma_v',
                                       'plant.beta_e']
    friction = got[1]['values']
    assert np.allclose(friction, cols['plant.sigma_v'] / np.median(cols['plant.sigma_v']),
                       rtol=1e-12)
    # a factor 1e-6 apart in one run is another factor (the test of the ratio can fail)
    cols['plant.F_s'] = cols['plant.F_s'] * np.r_[1.0 + 1e-6, np.ones(39)]
    assert len(sweep_report.factors(meta, cols)) == 4
    # and the maps are drawn over those three factors
    cols.update(controller=np.array(['robust'] * 40, dtype=object),
                max_error_mm=np.linspace(0.1, 0.5, 40), failure=np.array([None] * 40))
    cols['plant.F_s'] = np.array([p['F_s'] for p in plants])
    meta.update(kind='monte_carlo', study='f', controllers=['robust'])
    assert sweep_report.heatmaps(meta, cols, tmp_path) == ['heatmap_robust.png']


def _garbage_part(d):
    (d / 'g.parquet').mkdir()
    (d / 'g.parquet' / 'part-00000.parquet').write_bytes(b'not parquet at all')
    return d / 'g.parquet' / 'part-00000.parquet', d / 'g.parquet'


@pytest.mark.parametrize('make,why', [
    (lambda d: (d / 'nothing.parquet',) * 2, 'no such file or directory'),
    (lambda d: ((d / 'empty.parquet').mkdir(), d / 'empty.parquet')[1:] * 2,
     'no part-*.parquet files'),
    (_garbage_part, 'not a readable Parquet file'),
])
def test_the_report_names_a_missing_or_malformed_parquet(tmp_path, capsys, make, why):
    """The message names the file at fault (a damaged part: the part, not its directory)."""
    from ehcascade_ros.tools.report import main as report_main
    path, given = make(tmp_path)
    assert report_main(['--sweep', str(given), '--out', str(tmp_path / 'o')]) == 1
    err = capsys.readouterr().err
    assert str(path) in err and why in err, err


# --- the eq (21) bound of each row -------------------------------------------------------------

def test_the_bounds_friction_is_the_cores():
    """core.bounds.friction (the kernel compiled, over a run's samples) against
    core.friction.friction_force (the kernel as Python) at 1001 velocities; 1e-12 relative
    (the compiled loop is bit-identical here; a compiler's fused multiply-add would be ~1e-16)."""
    v = np.linspace(-0.3, 0.3, 1001)
    args = (150.0, 200.0, 5.0e-3, 1000.0, 2.0e-3)
    want = np.array([friction_force(x, *args) for x in v])
    assert np.allclose(bounds.friction(v, *args), want, rtol=1e-12, atol=0.0)


def test_the_bound_holds_for_a_plant_heavier_than_the_controller_assumes(tmp_path):
    """Plant mass x1.2 (the spread's end), the controller keeping 12 kg: eq (21) gains the term
    (m̂ - m)·ẍ_d + (m̂ - m)·g, the bound counts it, and the true error stays below it, the
    surface inside the boundary layer (the bound's premise)."""
    heavy = tmp_path / 'heavy.yaml'
    heavy.write_text('plant:\n  ros__parameters:\n    m_p: 14.4\n')
    res = run_scenario(scenario('nominal', 'robust', extra=[heavy]))
    sc, s = res.scenario, res.series
    paper_form = bounds.l1_gain(sc.plant.m_p, sc.position.k_v, sc.position.k_p) * (
        sc.force.phi + np.max(np.abs(bounds.friction_mismatch(res))))
    full = bounds.eq21_bound(res)
    assert full > paper_form
    assert bounds.surface_ratio(res) < 1.0
    assert np.max(np.abs(s['x'] - s['x_d'])) <= full
    assert math.isnan(bounds.eq21_bound(run_scenario(scenario('nominal', 'pidf'), steps=500)))


def test_the_command_runs_on_an_existing_scheduler_and_leaves_it_running(tmp_path, capsys):
    """--scheduler: the rows of a cluster the command did not start equal this process's, the
    progress bar reports runs/s and the time left, and the cluster is still there afterwards
    (the command closes only what it started)."""
    import logging

    from distributed import Client, LocalCluster
    f = study_file(tmp_path, dict(kind='grid', parameters={'force_loop.K': [2.0e+6, 3.0e+6]}),
                   controllers=('robust',))
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster:
        out = tmp_path / 's.parquet'
        assert sweep.main([str(f), '--out', str(out), '--scheduler',
                           cluster.scheduler_address]) == 0
        cap = capsys.readouterr()
        assert 'runs:    2 done now (0 failed)' in cap.out and '1 worker' in cap.out
        assert 'run/s' in cap.err and '100%' in cap.err, cap.err      # tqdm: rate, done
        with Client(cluster.scheduler_address, timeout='30s') as client:
            assert len(client.scheduler_info()['workers']) == 1
    assert_rows_as_in_this_process(f, out, tmp_path, 2)


def test_the_summary_counts_bound_violations_and_failed_premises():
    """summarize on hand-made rows: one run above its bound, one whose surface left the boundary
    layer, one failed run and a PIDF row (no bound): each counted where it belongs."""
    nan = math.nan
    cols = dict(run_id=np.array(['s/0/robust', 's/1/robust', 's/2/robust', 's/0/pidf']),
                controller=np.array(['robust', 'robust', 'robust', 'pidf']),
                point=np.array([0, 1, 2, 0]), failure=np.array([None, None, 'x', None]),
                max_error_mm=np.array([2.0, 0.5, nan, 0.3]),
                eq21_bound_mm=np.array([1.0, 1.0, nan, nan]),
                eq21_surface_ratio=np.array([0.5, 1.2, nan, nan]),
                **{'plant.C_v': np.array([1.0, 2.0, 3.0, 1.0])})
    meta = dict(study='s', kind='grid', n=3, varied=[{'key': 'plant.C_v'}],
                controllers=['robust', 'pidf'])
    got = sweep_report.summarize(meta, cols)['controllers']
    r = got['robust']
    assert (r['runs'], r['failures'], r['bound_defined']) == (3, 1, 2)
    assert (r['bound_violations'], r['bound_premise_failed'], r['bound_ratio_max']) == (1, 1, 2.0)
    assert r['worst']['run_id'] == 's/0/robust' and r['worst']['parameters'] == {'plant.C_v': 1.0}
    assert (got['pidf']['bound_defined'], got['pidf']['bound_violations']) == (0, 0)


def test_an_identification_study_s_rows_are_the_identification_of_each_run(tmp_path):
    """``analysis: identification``: each row holds the identification of its run (the scalar
    runner's run of the point's plant, conditioned and identified here), each estimate's error
    against the point's own values and whether they lie in its 95 % interval, and the friction
    force's worst error over 10-200 mm/s (core.friction's scalar law). The study runs 3 s of the
    band multisine (three of its 1 s periods), enough to identify, not to be accurate. Equal to
    1e-12 relative: the batch core's run equals the scalar runner's to the last bit (test_batch)
    and identify is deterministic."""
    from ehcascade_ros.core import identify as ident
    from ehcascade_ros.core.config import build_groups, layered_params
    from ehcascade_ros.tools.identify import FRICTION_SMOOTHING, STUDIED, known_from
    f = study_file(tmp_path, dict(kind='monte_carlo', n=2, seed=11, spread='identification'),
                   controllers=('pidf',), name='ident',
                   base=dict(name='identification', scenario=['nominal', 'identification'],
                             set={'plant.duration': 3.0}),
                   analysis='identification')
    summary, _ = sweep_run(f, tmp_path / 'out.parquet')
    rows = rows_of(tmp_path / 'out.parquet')
    assert summary.failures == 0 and len(rows) == 2, [r['failure'] for r in rows]
    study = load_study(f)
    values = layered_params(study.files['pidf'])
    known, prior = known_from(build_groups('force_loop', values['force_loop']),
                              build_groups('position_loop', values['position_loop']),
                              FRICTION_SMOOTHING)
    plant_keys = [v.key for v in study.varied]
    assert {'plant.C_v', 'plant.beta_e', 'plant.valve_frequency', 'plant.F_c'} <= set(plant_keys)
    speeds = np.linspace(0.010, 0.2, 60)
    for r in rows:
        point = tmp_path / 'point.yaml'
        point.write_text(yaml.safe_dump({'plant': {'ros__parameters': dict(
            duration=3.0, **{k.split('.', 1)[1]: r[k] for k in plant_keys})}}))
        s = run_scenario(Scenario.from_files(study.files['pidf'] + [point])).series
        # (the band multisine repeats with its multisine_period: the instruments' lag)
        sig = ident.condition(s['x_meas'], s['p_b'] + known.p_atm, s['p_t'] + known.p_atm,
                              s['valve'], known, period=values['reference']['multisine_period'])
        est = ident.identify([sig], known, prior=prior).estimates
        truth = {n: r[f'plant.{n}'] if f'plant.{n}' in r else
                 nominal(values, sweep_varied(n)) for n in STUDIED}
        for n, t in truth.items():
            e = est[n]
            assert math.isclose(r[f'identified_{n}'], e.value, rel_tol=1e-12), (n, r, e)
            assert math.isclose(r[f'identified_{n}_error_pct'], 100.0 * (e.value / t - 1.0),
                                rel_tol=1e-9, abs_tol=1e-12), n
            assert r[f'identified_{n}_inside'] == (int(e.low <= t <= e.high) if e.identified
                                                   else None), (n, e, t)
        law = lambda p: np.array([friction_force(v, p['F_c'], p['F_s'], p['v_s'], p['sigma_v'],
                                                 FRICTION_SMOOTHING) for v in speeds])  # noqa
        worst = np.max(np.abs(law({n: est[n].value for n in ident.FRICTION}) / law(truth) - 1))
        assert math.isclose(r['identified_friction_error_pct'], 100.0 * worst, rel_tol=1e-9)
        assert r['identify_s'] > 0.0


def sweep_varied(name):
    """A plant parameter the study does not vary, as study.nominal looks it up."""
    from ehcascade_ros.tools.study import Varied
    return Varied(f'plant.{name}', 'plant', name, '', False)
