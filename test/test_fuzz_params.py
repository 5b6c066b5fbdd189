"""Parameter fuzzing with counts: every declared parameter of every node of the graph set through its
parameter services (as `ros2 param set` does) to values of every ROS parameter type, drawn from its
schema entry (core/spec.py: in range and out of it, at an open lower end, the choices and others),
one at a time and atomically in groups (mostly admissible values, so the accepted branch runs);
seeded, the counts printed.

Asserted: every parameter a node declares is the schema's (but rclpy's own) and every schema entry
is declared; no node exits; every refusal gives a reason; no accepted value is one the schema
entry refuses (type, range with its open end, choices, read-only: the rules restated from the
entry's data, not the nodes' check) or differs from what the node then reports; a refused atomic
group changes nothing; at least a tenth of the groups are accepted; and afterwards, the initial values restored, the graph runs and answers
samples. The values are set before the run starts: accepted extreme values (a 1 kg piston with a
1e12 N/s sliding gain) would trip the plant's interlock, and a lockstep run ends 0.5 s after a
trip, which would leave nothing to answer (the on-set validation is the same before and during a
run; live changes while running are tested in test_nodes.py and test_realtime.py).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ehcascade_ros.core.config import node_infos
from ehcascade_ros.tools.graph import Graph

from helpers import CONFIG

REPO = Path(__file__).resolve().parents[1]
INSTALL = Path(os.environ.get('EHCASCADE_INSTALL', REPO / 'install'))
NODES = ('reference', 'position_loop', 'force_loop', 'plant', 'recorder')
GROUPS = 200                   # random atomic groups of 2-4 parameters over the graph's nodes


#: the ROS parameter type of each schema type (rcl_interfaces/ParameterType)
ROS_TYPE = {bool: 1, int: 2, float: 3, str: 4, tuple: 8, list: 9}


def _numbers(info, rng) -> list:
    """Numbers for a numeric parameter from its schema entry: inside its range (its ends, one
    within, one log-uniform across a wide positive range), outside it (beyond each end, and the
    lower end itself where it is open), and NaN, ±inf for doubles."""
    lo, hi = info.lo, info.hi
    integer = info.type is int
    if lo is None and hi is None:
        return [int(rng.integers(-10, 11)), 0, 2**62] if integer else [float(rng.normal(0, 1e3))]
    out = []
    if lo is not None:
        out += [lo - abs(lo) - 1, lo]
        out += [lo + 1 if integer else (lo + abs(lo) * 1e-9 if lo else 1e-12)]
    if hi is not None:
        out += [hi, hi + abs(hi) + 1]
    if lo is not None and hi is not None:
        out.append(int(rng.integers(lo, hi + 1)) if integer else lo + (hi - lo) * rng.random())
        if not integer and lo > 0 and hi / lo > 1e3:
            out.append(float(np.exp(rng.uniform(math.log(lo), math.log(hi)))))
    if not integer:
        out += [math.nan, math.inf, -math.inf]
    return [int(x) if integer else float(x) for x in out]


def _values(info, rng) -> list:
    """Values of every parameter type for one parameter, drawn from its schema entry
    (core/spec.py: type, range, whether the lower end is open, the choices): for its own type
    some the schema admits and some it refuses; one of every other type; and NOT_SET (what
    `ros2 param delete` sends)."""
    from rcl_interfaces.msg import ParameterType as T
    from rcl_interfaces.msg import ParameterValue as V
    out = []
    t = info.type
    doubles = _numbers(info, rng) if t in (float, tuple) else [float(rng.normal(0, 1e3))]
    out += [V(type=T.PARAMETER_DOUBLE, double_value=x) for x in doubles]
    ints = _numbers(info, rng) if t is int else [0, int(rng.integers(-10, 11)), 2**62]
    out += [V(type=T.PARAMETER_INTEGER, integer_value=i) for i in ints]
    out += [V(type=T.PARAMETER_BOOL, bool_value=b) for b in ((True, False) if t is bool else
                                                            (bool(rng.integers(0, 2)),))]
    strings = ['', 'nan', 'far', '1.0', 'sliding', 'pidf', '*']
    if info.choices:
        strings = list(info.choices) + ['', info.choices[0] + 'x', info.choices[0].upper()]
    out += [V(type=T.PARAMETER_STRING, string_value=str(x)) for x in (
        strings if t is str else [rng.choice(strings)])]
    if t is tuple:
        inside = [x for x in doubles if _refused_number(info, x) is None] or [0.0]
        outside = [x for x in doubles if _refused_number(info, x) is not None]
        arrays = [inside, [], [inside[0], outside[0]] if outside else inside]
    else:
        arrays = [list(rng.normal(0, 5, int(rng.integers(0, 4)))), [1.0, math.nan]]
    out += [V(type=T.PARAMETER_DOUBLE_ARRAY, double_array_value=[float(x) for x in a])
            for a in arrays]
    out += [V(type=T.PARAMETER_BYTE_ARRAY, byte_array_value=[b'\x01', b'\x02']),
            V(type=T.PARAMETER_BOOL_ARRAY, bool_array_value=[True, False]),
            V(type=T.PARAMETER_INTEGER_ARRAY, integer_array_value=[1, -2]),
            V(type=T.PARAMETER_STRING_ARRAY, string_array_value=['/lvdt', 'x']),
            V(type=T.PARAMETER_STRING_ARRAY, string_array_value=[]),
            V(type=T.PARAMETER_NOT_SET)]
    return out


def _refused_number(info, x) -> str | None:
    if isinstance(x, float) and not math.isfinite(x):
        return f'{x} is not finite'
    if info.lo is not None and (x <= info.lo if info.lo_open else x < info.lo):
        return f'{x} below {"or at " if info.lo_open else ""}{info.lo}'
    if info.hi is not None and x > info.hi:
        return f'{x} above {info.hi}'
    return None


def _schema_refuses(info, v) -> str | None:
    """Why the schema's entry for a parameter refuses a value (None if it admits it): the rules of
    core/spec.py's param() fields restated here from its data (type, lo, hi, lo_open, choices,
    read_only), not by calling the check the nodes run."""
    from rclpy.parameter import parameter_value_to_python
    if info.read_only:
        return 'read-only'
    if v.type != ROS_TYPE[info.type]:
        return f'type {v.type}, the schema says {info.type.__name__}'
    x = parameter_value_to_python(v)
    for e in ([x] if info.type in (float, int) else list(x) if info.type is tuple else []):
        why = _refused_number(info, e)
        if why:
            return why
    if info.type is str and info.choices and x not in info.choices:
        return f'{x!r} is not one of {info.choices}'
    return None


def _plain(v):
    """A ParameterValue as a comparable Python value (NaN-aware equality via repr)."""
    from rclpy.parameter import parameter_value_to_python
    x = parameter_value_to_python(v)
    return repr([float(e) if isinstance(e, float) else e for e in x]) if isinstance(
        x, (list, tuple)) or hasattr(x, 'tolist') else repr(x)


def test_every_parameter_of_every_node_fuzzed_then_the_graph_answers(tmp_path, figures):
    from rcl_interfaces.msg import Parameter as ParamMsg
    from rcl_interfaces.srv import (DescribeParameters, GetParameters, ListParameters,
                                    SetParameters, SetParametersAtomically)
    short = tmp_path / 'long.yaml'
    short.write_text('plant:\n  ros__parameters:\n    duration: 30.0\n')
    files = [CONFIG / 'scenarios' / 'nominal.yaml', CONFIG / 'gains' / 'simulation.yaml',
             CONFIG / 'controllers' / 'robust.yaml', short]
    rng = np.random.default_rng(16)
    counts = dict(sets=0, accepted=0, refused=0, admissible_refused=0, groups=0,
                  groups_accepted=0)
    problems = []
    admissible_refused = []
    schema = {node: node_infos(node) for node in NODES}
    with Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs',
               record=tmp_path / 'fuzz.mcap') as g:
        def call(node, srv, name, req):
            if (node, name) not in clients:
                clients[(node, name)] = g.node.create_client(srv, f'/{node}/{name}')
            res = g.call(clients[(node, name)], req, timeout=60)
            assert res is not None, (node, name, req)
            return res
        clients = {}
        names, desc, initial = {}, {}, {}
        for node in NODES:
            names[node] = sorted(call(node, ListParameters, 'list_parameters',
                                      ListParameters.Request()).result.names)
            ds = call(node, DescribeParameters, 'describe_parameters',
                      DescribeParameters.Request(names=names[node])).descriptors
            desc[node] = dict(zip(names[node], ds))
            vals = call(node, GetParameters, 'get_parameters',
                        GetParameters.Request(names=names[node])).values
            initial[node] = dict(zip(names[node], vals))
        assert sum(len(v) for v in names.values()) > 100       # the schema's, not a handful

        def now(node, name):
            return call(node, GetParameters, 'get_parameters',
                        GetParameters.Request(names=[name])).values[0]

        # every parameter a node declares is the schema's, but for rclpy's own (use_sim_time,
        # start_type_description_service: lockstep needs the first; set back below)
        foreign = {node: sorted(set(names[node]) - set(schema[node])) for node in NODES}
        assert all(set(f) <= {'use_sim_time', 'start_type_description_service'}
                   for f in foreign.values()), foreign
        missing = {node: sorted(set(schema[node]) - set(names[node])) for node in NODES}
        assert not any(missing.values()), missing
        for node in NODES:
            for name in names[node]:
                if name not in schema[node]:
                    continue
                info = schema[node][name]
                for v in _values(info, rng):
                    r = call(node, SetParameters, 'set_parameters', SetParameters.Request(
                        parameters=[ParamMsg(name=name, value=v)])).results[0]
                    counts['sets'] += 1
                    if not r.successful:
                        counts['refused'] += 1
                        if not r.reason:
                            problems.append((node, name, v, 'refused without a reason'))
                        if _schema_refuses(info, v) is None:
                            # admitted by the entry alone, refused by a rule across parameters
                            # (the node's validate: e.g. a lower end above the upper)
                            counts['admissible_refused'] += 1
                            admissible_refused.append((node, name, _plain(v), r.reason))
                        continue
                    counts['accepted'] += 1
                    why = _schema_refuses(info, v)
                    if why:
                        problems.append((node, name, v, f'accepted: {why}'))
                    elif _plain(now(node, name)) != _plain(v):
                        problems.append((node, name, v, f'reports {now(node, name)}'))
        # atomic groups: all or nothing
        # atomic groups of 2-4 parameters, writable ones (one in ten read-only), each value one
        # the schema admits 4 times in 5, else any of _values: of every type
        writable = {node: [n for n, i in schema[node].items() if not i.read_only] for node in NODES}
        for _ in range(GROUPS):
            node = str(rng.choice([n for n in NODES if writable[n]]))
            pool = writable[node] if rng.random() > 0.1 else list(schema[node])
            pick = [str(n) for n in rng.choice(pool, size=min(len(pool), int(rng.integers(2, 5))),
                                               replace=False)]
            before = {n: _plain(now(node, n)) for n in pick}

            def draw(n):
                vals = _values(schema[node][n], rng)
                ok = [v for v in vals if _schema_refuses(schema[node][n], v) is None]
                return ok[int(rng.integers(0, len(ok)))] if ok and rng.random() < 0.8 else \
                    vals[int(rng.integers(0, len(vals)))]
            group = [ParamMsg(name=n, value=draw(n)) for n in pick]
            r = call(node, SetParametersAtomically, 'set_parameters_atomically',
                     SetParametersAtomically.Request(parameters=group)).result
            counts['groups'] += 1
            after = {n: _plain(now(node, n)) for n in pick}
            if r.successful:
                counts['groups_accepted'] += 1
                for p in group:
                    why = _schema_refuses(schema[node][p.name], p.value)
                    if why or after[p.name] != _plain(p.value):
                        problems.append((node, p.name, p.value, f'group accepted: {why or after}'))
            elif not r.reason or after != before:
                problems.append((node, pick, 'group refused', r.reason, before, after))
        assert all(p.alive() for p in g.procs.values()), {n: p.alive() for n, p in g.procs.items()}
        # the initial values back (read-only ones never changed), then the run
        for node in NODES:
            back = [ParamMsg(name=n, value=v) for n, v in initial[node].items()
                    if not desc[node][n].read_only and _plain(now(node, n)) != _plain(v)]
            if back:
                r = call(node, SetParametersAtomically, 'set_parameters_atomically',
                         SetParametersAtomically.Request(parameters=back)).result
                assert r.successful, (node, r.reason)
            for n, v in initial[node].items():
                assert _plain(now(node, n)) == _plain(v), (node, n)
        g.start()
        col = g.collector
        assert g.spin_until(lambda: len(col.data['current']) >= 400, 120), col.counts
    figures(f'fuzzed parameters: {sum(len(v) for v in names.values())} parameters on '
            f'{len(NODES)} nodes; {counts["sets"]} single sets ({counts["accepted"]} accepted, '
            f'{counts["refused"]} refused with a reason); {counts["groups"]} atomic groups '
            f'({counts["groups_accepted"]} accepted); {counts["admissible_refused"]} values the '
            f'schema entry admits refused by a rule across parameters; problems {len(problems)}'
            + ''.join(f'\n  {node}.{name} = {v}: {reason}'
                      for node, name, v, reason in admissible_refused),
            parameters=sum(len(v) for v in names.values()), problems=len(problems), **counts)
    assert not problems, problems[:5]
    # the accepted branch of the groups runs (most draws are admissible)
    assert counts['groups_accepted'] >= GROUPS // 10, counts
    assert all(c == 0 for c in g.exit_codes.values()), (g.exit_codes, g.logs)
    assert counts['accepted'] > 0 and counts['refused'] > counts['accepted']
