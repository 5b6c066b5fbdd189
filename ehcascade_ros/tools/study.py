"""Study files of the ``sweep`` command (``config/studies/<name>.yaml``): what to vary (``node.param``
or ``/**.param``), how (``grid``, ``latin_hypercube``, ``monte_carlo``), on which base scenario and
controllers; pure (no Dask, no files written).

The file format, with an example of each design, is in the manual (doc/studies.md, "Study
files"). A malformed file, an unknown key, node or parameter, a parameter that is not numeric or a
bad range is a :class:`StudyError` naming the file and the key; a value outside the parameter's
admissible range is not: that run becomes a row with the reason.
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..core.config import GRAPH_NODES, build_groups, config_dir, layered_params, node_infos
from ..core.config import _Loader as config_loader
from ..core.montecarlo import SPREADS, spread as named_spread
from ..core.rig import PlantParams, SensorParams
from ..core.spec import ParamError, ParamInfo, check_value

KINDS = ('grid', 'latin_hypercube', 'monte_carlo')
TOP_KEYS = {'name', 'description', 'base', 'controllers', 'design', 'analysis'}
#: what a study may do with each run besides its metrics
ANALYSES = ('identification',)
BASE_KEYS = {'name', 'scenario', 'gains', 'controller_gains', 'set'}
DESIGN_KEYS = {'grid': {'kind', 'parameters'},
               'latin_hypercube': {'kind', 'n', 'seed', 'parameters'},
               'monte_carlo': {'kind', 'n', 'seed', 'spread', 'parameters'}}


class StudyError(ValueError):
    """A study file that cannot be run; the message names the file and the key at fault."""


# --- YAML --------------------------------------------------------------------------------------

class _Loader(config_loader):
    """The params files' loader (scalars typed as rcl types them: 3e8 is a double) that also
    refuses a key written twice (PyYAML keeps the last silently)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = key_node.value if isinstance(key_node, yaml.ScalarNode) else None
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    'while reading a mapping', node.start_mark, f'key {key!r} given twice',
                    key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


# --- the parsed study --------------------------------------------------------------------------

@dataclass(frozen=True)
class Varied:
    """One varied parameter: a column of the results."""
    key: str            # 'plant.C_v'
    node: str
    name: str
    unit: str
    is_int: bool


@dataclass(frozen=True)
class Axis:
    """How one parameter is varied: ``kind`` values (grid: the list), uniform (low, high) or
    normal (mean, std); ``relative``: the numbers are factors of the nominal."""
    var: Varied
    kind: str
    numbers: tuple
    relative: bool


@dataclass(frozen=True)
class Study:
    path: str
    name: str
    scenario: str                        # the rows' scenario label
    controllers: tuple[str, ...]
    files: dict                          # controller -> [params files], layered in order
    fixed: dict                          # node -> {param: value}, base.set
    kind: str
    n: int                               # points of the design
    seed: int | None
    spread: str | None
    axes: tuple[Axis, ...]
    varied: tuple[Varied, ...]           # columns: the spread's (if any), then the axes'
    spec: dict                           # the normalized design, for the fingerprint
    analysis: str | None = None          # ANALYSES: each run also identified

    def where(self, key: str) -> str:
        return f'study file {self.path}: {key}'


def _err(path, key, msg) -> StudyError:
    return StudyError(f'study file {path}: {key}: {msg}' if key else f'study file {path}: {msg}')


def _keys(path, where, d, allowed, required=()):
    if not isinstance(d, dict):
        raise _err(path, where, f'expected a mapping, got {type(d).__name__} {d!r}')
    unknown = sorted(set(d) - set(allowed))
    if unknown:
        hint = difflib.get_close_matches(unknown[0], allowed, n=1)
        raise _err(path, f'{where}.{unknown[0]}' if where else unknown[0],
                   'unknown key' + (f' (did you mean {hint[0]!r}?)' if hint else '')
                   + f'; known: {", ".join(sorted(allowed))}')
    for k in required:
        if k not in d:
            raise _err(path, f'{where}.{k}' if where else k, 'missing')


def _mapping(path, where, d) -> dict:
    """An optional mapping ({} when absent)."""
    if d is None:
        return {}
    if not isinstance(d, dict):
        raise _err(path, where, f'expected a mapping, got {type(d).__name__} {d!r}')
    return d


def _number(path, key, v, *, integer=False, positive=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or \
            (integer and not isinstance(v, int)):
        raise _err(path, key, f'expected {"an integer" if integer else "a number"}, got {v!r}')
    if not math.isfinite(v):
        raise _err(path, key, f'{v!r} is not finite')
    if positive and not v > 0:
        raise _err(path, key, f'must be > 0, got {v!r}')
    return v


def _names(path, s, where):
    if isinstance(s, str):
        s = [s]
    if not isinstance(s, list) or not s or not all(isinstance(x, str) and x for x in s):
        raise _err(path, where, f'expected a name or a non-empty list of names, got {s!r}')
    return s


def _file(path, where, folder: Path, name: str) -> str:
    f = folder / f'{name}.yaml'
    if not f.is_file():
        have = sorted(p.stem for p in folder.glob('*.yaml'))
        raise _err(path, where, f'no file {f} (there: {", ".join(have)})')
    return str(f)


#: the node name of a parameter every node of the graph has (control_rate, command_delay), set on
#: all of them, as a params file's /** section does
ALL_NODES = '/**'


def nodes_of(node: str) -> tuple[str, ...]:
    """The graph nodes a parameter's node name stands for."""
    return GRAPH_NODES if node == ALL_NODES else (node,)


def parse_key(path, where, key) -> tuple[Varied, ParamInfo]:
    """A ``node.param`` name checked against the schema (core.config.node_infos); ``/**.param``
    for one every node has."""
    if not isinstance(key, str) or '.' not in key:
        raise _err(path, where, f'{key!r}: name a parameter as node.param, e.g. plant.C_v')
    node, name = key.split('.', 1)
    if node == ALL_NODES:
        missing = [n for n in GRAPH_NODES if name not in node_infos(n)]
        if missing:
            raise _err(path, where, f'/**.{name}: not every node has {name!r} '
                                    f'({", ".join(missing)} do not); name the node')
        info = node_infos(GRAPH_NODES[0])[name]
        return Varied(key, node, name, info.unit, info.type is int), info
    if node not in GRAPH_NODES:
        raise _err(path, where, f'no node {node!r} (nodes: {", ".join(GRAPH_NODES)}, or /** '
                                f'for a parameter every node has)')
    infos = node_infos(node)
    if name not in infos:
        hint = difflib.get_close_matches(name, infos, n=3)
        raise _err(path, where, f'{node} has no parameter {name!r}'
                   + (f' (did you mean {", ".join(hint)}?)' if hint else ''))
    info = infos[name]
    return Varied(key, node, name, info.unit, info.type is int), info


def _pair(path, key, v, what):
    if not isinstance(v, list) or len(v) != 2:
        raise _err(path, key, f'expected [{what}], got {v!r}')
    return tuple(_number(path, f'{key}[{i}]', x) for i, x in enumerate(v))


def _linspace(path, key, d):
    _keys(path, key, d, {'start', 'stop', 'num'}, ('start', 'stop', 'num'))
    num = _number(path, f'{key}.num', d['num'], integer=True, positive=True)
    a, b = (_number(path, f'{key}.{k}', d[k]) for k in ('start', 'stop'))
    return tuple(float(x) for x in np.linspace(a, b, num))


def _grid_axis(path, key, var, info, spec) -> Axis:
    relative = False
    if isinstance(spec, dict) and 'scale' in spec:
        _keys(path, key, spec, {'scale'})
        spec, relative, key = spec['scale'], True, f'{key}.scale'
        if var.is_int:
            raise _err(path, key, f'{var.key} is an integer parameter: give its values')
    if isinstance(spec, dict):
        values = _linspace(path, key, spec)
        if var.is_int:
            raise _err(path, key, f'{var.key} is an integer parameter: give its values as a list')
    elif isinstance(spec, list) and spec:
        values = tuple(_number(path, f'{key}[{i}]', x, integer=var.is_int)
                       for i, x in enumerate(spec))
    else:
        raise _err(path, key, f'expected a list of values, {{start, stop, num}} or {{scale: ...}}, '
                   f'got {spec!r}')
    if len(set(values)) != len(values):
        raise _err(path, key, f'values repeat: {list(values)}')
    if not relative and not var.is_int:
        values = tuple(float(v) for v in values)
    return Axis(var, 'values', values, relative)


def _range_axis(path, key, var, spec, allowed=('range', 'scale'), extra=()) -> Axis:
    """uniform in {range: [low, high]} or {scale: [low, high]}"""
    _keys(path, key, spec, set(allowed) | set(extra))
    given = [k for k in allowed if k in spec]
    if len(given) != 1:
        raise _err(path, key, f'give exactly one of {", ".join(allowed)}')
    k = given[0]
    lo, hi = _pair(path, f'{key}.{k}', spec[k], 'low, high')
    if not lo < hi:
        raise _err(path, f'{key}.{k}', f'low {lo!r} must be below high {hi!r}')
    return Axis(var, 'uniform', (float(lo), float(hi)), k == 'scale')


def _normal_axis(path, key, var, spec) -> Axis:
    _keys(path, key, spec, {'distribution', 'mean', 'std', 'scale'})
    if 'scale' in spec:
        if 'mean' in spec or 'std' in spec:
            raise _err(path, key, 'give mean and std, or scale: {mean, std}, not both')
        s = spec['scale']
        _keys(path, f'{key}.scale', s, {'mean', 'std'}, ('mean', 'std'))
        where, relative = f'{key}.scale', True
    else:
        s, where, relative = spec, key, False
        _keys(path, key, s, {'distribution', 'mean', 'std'}, ('mean', 'std'))
    mean = _number(path, f'{where}.mean', s['mean'])
    std = _number(path, f'{where}.std', s['std'])
    if not std > 0:
        raise _err(path, f'{where}.std', f'must be > 0, got {std!r}')
    return Axis(var, 'normal', (float(mean), float(std)), relative)


def _continuous(path, key, var):
    if var.is_int:
        raise _err(path, key, f'{var.key} is an integer parameter: vary it on a grid')


def load_study(path: str | Path, cfg: Path | None = None) -> Study:
    """Read and validate a study file; resolves the base's params files under ``cfg`` (default:
    core.config.config_dir()). Raises :class:`StudyError`."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise StudyError(f'study file {path}: {exc.strerror}') from None
    try:
        doc = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        raise StudyError(f'study file {path}: malformed YAML: {exc}') from None
    _keys(path, '', doc, TOP_KEYS, ('base', 'controllers', 'design'))
    name = doc.get('name', path.stem)
    if not isinstance(name, str) or not re.fullmatch(r'[A-Za-z0-9_.-]+', name):
        raise _err(path, 'name', f'expected a name of letters, digits, _ . -, got {name!r}')
    if not isinstance(doc.get('description', ''), str):
        raise _err(path, 'description', 'expected text')
    cfg = Path(cfg) if cfg is not None else config_dir()

    base = doc['base']
    _keys(path, 'base', base, BASE_KEYS, ('scenario', 'gains'))
    scen = _names(path, base['scenario'], 'base.scenario')
    label = base.get('name', scen[-1])
    if not isinstance(label, str) or not label:
        raise _err(path, 'base.name', f'expected a name, got {label!r}')
    common = [_file(path, f'base.scenario[{i}]', cfg / 'scenarios', s) for i, s in enumerate(scen)]
    if not isinstance(base['gains'], str):
        raise _err(path, 'base.gains', f'expected a name, got {base["gains"]!r}')
    common.append(_file(path, 'base.gains', cfg / 'gains', base['gains']))
    cg = _mapping(path, 'base.controller_gains', base.get('controller_gains'))
    controllers = _names(path, doc['controllers'], 'controllers')
    if len(set(controllers)) != len(controllers):
        raise _err(path, 'controllers', f'a controller is named twice: {controllers}')
    files = {}
    for i, ctl in enumerate(controllers):
        f = common + [_file(path, f'controllers[{i}]', cfg / 'controllers', ctl)]
        if ctl in cg:
            if not isinstance(cg[ctl], str):
                raise _err(path, f'base.controller_gains.{ctl}',
                           f'expected a name, got {cg[ctl]!r}')
            f.append(_file(path, f'base.controller_gains.{ctl}', cfg / 'gains', cg[ctl]))
        files[ctl] = f
    for ctl in cg:
        _file(path, f'base.controller_gains.{ctl}', cfg / 'controllers', ctl)
    fixed: dict[str, dict[str, Any]] = {}
    for k, v in _mapping(path, 'base.set', base.get('set')).items():
        var, info = parse_key(path, f'base.set.{k}', k)
        if info.type is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        try:
            v = check_value(info, v, var.node)
        except ParamError as exc:
            raise _err(path, f'base.set.{k}', str(exc)) from None
        fixed.setdefault(var.node, {})[var.name] = v

    design = doc['design']
    if not isinstance(design, dict) or design.get('kind') not in KINDS:
        raise _err(path, 'design.kind', f'expected one of {", ".join(KINDS)}, got '
                   f'{design.get("kind") if isinstance(design, dict) else design!r}')
    kind = design['kind']
    _keys(path, 'design', design, DESIGN_KEYS[kind], ('parameters',) if kind != 'monte_carlo'
          else ())
    params = _mapping(path, 'design.parameters', design.get('parameters'))
    if kind != 'monte_carlo' and not params:
        raise _err(path, 'design.parameters', 'name at least one parameter')
    axes = []
    for k, spec in params.items():
        key = f'design.parameters.{k}'
        var, info = parse_key(path, key, k)
        if info.type not in (float, int):
            raise _err(path, key, f'{k} is a {info.type.__name__} parameter: only numeric ones '
                       'can be varied')
        if var.node in fixed and var.name in fixed[var.node]:
            raise _err(path, key, f'{k} is also fixed in base.set')
        if kind == 'grid':
            axes.append(_grid_axis(path, key, var, info, spec))
        elif kind == 'latin_hypercube':
            _continuous(path, key, var)
            axes.append(_range_axis(path, key, var, spec))
        else:
            _continuous(path, key, var)
            if not isinstance(spec, dict):
                raise _err(path, key,
                           f'expected {{distribution: uniform|normal, ...}}, got {spec!r}')
            dist = spec.get('distribution', 'uniform')
            if dist == 'uniform':
                axes.append(_range_axis(path, key, var, spec, extra=('distribution',)))
            elif dist == 'normal':
                axes.append(_normal_axis(path, key, var, spec))
            else:
                raise _err(path, f'{key}.distribution', f'expected uniform or normal, got {dist!r}')
    seed = n = None
    spread = None
    if kind == 'grid':
        n = int(np.prod([len(a.numbers) for a in axes]))
    else:
        for k in ('n', 'seed'):
            if k not in design:
                raise _err(path, f'design.{k}', 'missing')
        n = _number(path, 'design.n', design['n'], integer=True, positive=True)
        seed = _number(path, 'design.seed', design['seed'], integer=True)
        if seed < 0:
            raise _err(path, 'design.seed', f'must be >= 0, got {seed}')
    varied = []
    if kind == 'monte_carlo':
        spread = design.get('spread')
        if spread is not None and spread not in SPREADS:
            raise _err(path, 'design.spread',
                       f'expected one of {", ".join(SPREADS)}, got {spread!r}')
        if spread is None and not axes:
            raise _err(path, 'design', 'give a spread, parameters or both')
        if spread:
            for k in named_spread(spread, 1, 0)[0]:
                varied.append(parse_key(path, 'design.spread', f'plant.{k}')[0])
            clash = {v.key for v in varied} & {a.var.key for a in axes}
            if clash:
                raise _err(path, f'design.parameters.{sorted(clash)[0]}', 'also varied by the '
                           f'spread {spread}')
            clash = {v.name for v in varied} & set(fixed.get('plant', {}))
            if clash:
                raise _err(path, f'base.set.plant.{sorted(clash)[0]}',
                           f'varied by the spread {spread}')
    varied += [a.var for a in axes]
    analysis = doc.get('analysis')
    if analysis is not None and analysis not in ANALYSES:
        raise _err(path, 'analysis', f'expected one of {", ".join(ANALYSES)}, got {analysis!r}')
    spec = dict(kind=kind, n=n, seed=seed, spread=spread,
                axes=[[a.var.key, a.kind, list(a.numbers), a.relative] for a in axes])
    if analysis:
        spec['analysis'] = analysis
    return Study(str(path), name, label, tuple(controllers), files, fixed, kind, n, seed, spread,
                 tuple(axes), tuple(varied), spec, analysis)


# --- the base values and the design's points ---------------------------------------------------

def base_values(study: Study, controller: str) -> dict[str, dict[str, Any]]:
    """The controller's layered params files plus ``base.set``, the graph nodes only (what
    Scenario.from_values needs), validated: a base that does not build is a StudyError."""
    from ..core.runner import Scenario
    try:
        values = layered_params(study.files[controller])
    except ParamError as exc:
        raise StudyError(f'{study.where("base")} ({controller}): {exc}') from None
    values = {n: dict(values[n]) for n in GRAPH_NODES}
    for node, kv in study.fixed.items():
        for n in nodes_of(node):
            values[n].update(kv)
    try:
        Scenario.from_values(values, study.scenario, controller, study.files[controller])
    except (ParamError, ValueError) as exc:
        raise StudyError(f'{study.where("base")} ({controller}): the base scenario does not '
                         f'build: {exc}') from None
    return values


def nominal(values: dict, var: Varied) -> float:
    """The base's value of a parameter (the schema's default where the files give none)."""
    node = nodes_of(var.node)[0]
    v = values[node].get(var.name)
    return node_infos(node)[var.name].default if v is None else v


def design_matrix(study: Study, values: dict) -> np.ndarray:
    """The design's points as absolute values, shape (n, len(study.varied)), for one controller's
    base ``values`` (factors of the nominal resolve against them). Point i does not depend on n
    for monte_carlo; grid points run with the first parameter slowest."""
    cols = []
    if study.spread:
        groups = build_groups('plant', values['plant'])
        pts = named_spread(study.spread, study.n, study.seed, base=groups[PlantParams],
                           sensors=groups[SensorParams])
        cols += [np.array([p[v.name] for p in pts], dtype=float)
                 for v in study.varied[:len(study.varied) - len(study.axes)]]
    if study.kind == 'grid':
        grids = list(itertools.product(*[a.numbers for a in study.axes]))
        raw = np.array(grids, dtype=float).reshape(len(grids), len(study.axes))
    elif study.kind == 'latin_hypercube':
        from scipy.stats import qmc
        u = qmc.LatinHypercube(d=len(study.axes), rng=study.seed).random(study.n)
        raw = np.column_stack([a.numbers[0] + u[:, j] * (a.numbers[1] - a.numbers[0])
                               for j, a in enumerate(study.axes)]) if study.axes else \
            np.zeros((study.n, 0))
    else:
        raw = np.zeros((study.n, len(study.axes)))
        for i in range(study.n):
            rng = np.random.default_rng([study.seed, i])
            for j, a in enumerate(study.axes):
                raw[i, j] = rng.uniform(*a.numbers) if a.kind == 'uniform' else \
                    rng.normal(*a.numbers)
    for j, a in enumerate(study.axes):
        col = raw[:, j]
        if a.relative:
            nom = nominal(values, a.var)
            if not nom:
                raise StudyError(f'{study.where("design.parameters." + a.var.key)}: its nominal '
                                 f'value is {nom!r}: a scale cannot vary it; give absolute values')
            col = col * nom
        cols.append(col)
    return np.column_stack(cols) if cols else np.zeros((study.n, 0))


def run_id(study: Study, point: int, controller: str) -> str:
    """Stable id of a run: the study's name, the point's index and the controller."""
    return f'{study.name}/{point:06d}/{controller}'


def fingerprint(study: Study, bases: dict[str, dict]) -> dict:
    """What a results directory must agree on to be resumed: the study's name, its scenario
    label, the design, and per controller the content of its base (the layered values and
    base.set, so an edited gains file counts), and the core's code (a resumed study never mixes
    rows of two versions of the equations)."""
    from ..core.batch import source_hash
    def h(obj):
        text = json.dumps(obj, sort_keys=True, default=repr)
        return hashlib.sha256(text.encode()).hexdigest()[:16]
    return dict(study=study.name, scenario=study.scenario, design=h(study.spec),
                controllers={c: h(bases[c]) for c in study.controllers},
                columns=[v.key for v in study.varied], core=source_hash())
