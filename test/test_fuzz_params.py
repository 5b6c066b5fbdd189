"""Parameter fuzzing with counts (issue 13): every declared parameter of every node of the graph set
through its parameter services (as `ros2 param set` does) to values of every ROS parameter type,
in range and out of it, one at a time and atomically in groups; seeded, the counts printed.

Asserted: no node exits; every refusal gives a reason; no accepted value lies outside its
descriptor (type, range, read-only) or differs from what the node then reports; a refused atomic
group changes nothing; and afterwards, the initial values restored, the graph runs and answers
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

from ehcascade_ros.graph import Graph

from helpers import CONFIG

REPO = Path(__file__).resolve().parents[1]
INSTALL = Path(os.environ.get('EHCASCADE_INSTALL', REPO / 'install'))
NODES = ('reference', 'position_loop', 'force_loop', 'plant', 'recorder')
GROUPS = 200                   # random atomic groups of 2-4 parameters over the graph's nodes


def _values(desc, rng) -> list:
    """Values of every parameter type for one parameter: for its own type some in its range and
    some outside it (and NaN, ±inf for doubles); one of every other type; and NOT_SET (what
    `ros2 param delete` sends)."""
    from rcl_interfaces.msg import ParameterType as T
    from rcl_interfaces.msg import ParameterValue as V
    out = []
    if desc.floating_point_range:
        r = desc.floating_point_range[0]
        lo, hi = r.from_value, r.to_value
        inside = [lo, hi, lo + (hi - lo) * rng.random()]
        if lo > 0 and hi / lo > 1e3:
            inside.append(float(np.exp(rng.uniform(math.log(lo), math.log(hi)))))
        outside = [lo - abs(lo) - 1.0, hi + abs(hi) + 1.0]
    else:
        inside, outside = [float(rng.normal(0, 1e3))], []
    for x in inside + outside + [math.nan, math.inf, -math.inf]:
        out.append(V(type=T.PARAMETER_DOUBLE, double_value=float(x)))
    if desc.integer_range:
        r = desc.integer_range[0]
        ints = [r.from_value, r.to_value, int(rng.integers(r.from_value, r.to_value + 1)),
                r.from_value - 1, r.to_value + 1]
    else:
        ints = [0, int(rng.integers(-10, 11)), 2**62]
    for i in ints:
        out.append(V(type=T.PARAMETER_INTEGER, integer_value=int(i)))
    out += [V(type=T.PARAMETER_BOOL, bool_value=bool(rng.integers(0, 2))),
            V(type=T.PARAMETER_STRING, string_value=str(rng.choice(['', 'nan', 'far', '1.0',
                                                                    'sliding', 'pidf', '*']))),
            V(type=T.PARAMETER_BYTE_ARRAY, byte_array_value=[b'\x01', b'\x02']),
            V(type=T.PARAMETER_BOOL_ARRAY, bool_array_value=[True, False]),
            V(type=T.PARAMETER_INTEGER_ARRAY, integer_array_value=[1, -2]),
            V(type=T.PARAMETER_DOUBLE_ARRAY, double_array_value=list(rng.normal(0, 5, int(
                rng.integers(0, 4))))),
            V(type=T.PARAMETER_DOUBLE_ARRAY, double_array_value=[1.0, math.nan]),
            V(type=T.PARAMETER_STRING_ARRAY, string_array_value=['/lvdt', 'x']),
            V(type=T.PARAMETER_NOT_SET)]
    return out


def _plain(v):
    """A ParameterValue as a comparable Python value (NaN-aware equality via repr)."""
    from rclpy.parameter import parameter_value_to_python
    x = parameter_value_to_python(v)
    return repr([float(e) if isinstance(e, float) else e for e in x]) if isinstance(
        x, (list, tuple)) or hasattr(x, 'tolist') else repr(x)


def _outside(desc, v) -> str | None:
    """Why an accepted value breaks its descriptor (None if it does not)."""
    if desc.read_only:
        return 'read-only'
    if not desc.dynamic_typing and v.type != desc.type:
        return f'type {v.type}, declared {desc.type}'
    if desc.floating_point_range and v.type == 3:
        r = desc.floating_point_range[0]
        if not (r.from_value <= v.double_value <= r.to_value):
            return f'{v.double_value} outside [{r.from_value}, {r.to_value}]'
    if desc.integer_range and v.type == 2:
        r = desc.integer_range[0]
        if not (r.from_value <= v.integer_value <= r.to_value):
            return f'{v.integer_value} outside [{r.from_value}, {r.to_value}]'
    return None


def test_every_parameter_of_every_node_fuzzed_then_the_graph_answers(tmp_path):
    from rcl_interfaces.msg import Parameter as ParamMsg
    from rcl_interfaces.srv import (DescribeParameters, GetParameters, ListParameters,
                                    SetParameters, SetParametersAtomically)
    short = tmp_path / 'long.yaml'
    short.write_text('plant:\n  ros__parameters:\n    duration: 30.0\n')
    files = [CONFIG / 'scenarios' / 'nominal.yaml', CONFIG / 'gains' / 'simulation.yaml',
             CONFIG / 'controllers' / 'robust.yaml', short]
    rng = np.random.default_rng(16)
    counts = dict(sets=0, accepted=0, refused=0, groups=0, groups_accepted=0)
    problems = []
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

        for node in NODES:
            for name in names[node]:
                if name == 'use_sim_time':        # rclpy's own; lockstep needs it (set back below)
                    continue
                for v in _values(desc[node][name], rng):
                    r = call(node, SetParameters, 'set_parameters', SetParameters.Request(
                        parameters=[ParamMsg(name=name, value=v)])).results[0]
                    counts['sets'] += 1
                    if not r.successful:
                        counts['refused'] += 1
                        if not r.reason:
                            problems.append((node, name, v, 'refused without a reason'))
                        continue
                    counts['accepted'] += 1
                    why = _outside(desc[node][name], v)
                    if why:
                        problems.append((node, name, v, f'accepted: {why}'))
                    elif _plain(now(node, name)) != _plain(v):
                        problems.append((node, name, v, f'reports {now(node, name)}'))
        # atomic groups: all or nothing
        for _ in range(GROUPS):
            node = NODES[int(rng.integers(0, len(NODES)))]
            pick = [str(n) for n in rng.choice(names[node], size=min(len(names[node]), int(
                rng.integers(2, 5))), replace=False) if n != 'use_sim_time']
            before = {n: _plain(now(node, n)) for n in pick}
            group = [ParamMsg(name=n, value=_values(desc[node][n], rng)[int(rng.integers(0, 7))])
                     for n in pick]
            r = call(node, SetParametersAtomically, 'set_parameters_atomically',
                     SetParametersAtomically.Request(parameters=group)).result
            counts['groups'] += 1
            after = {n: _plain(now(node, n)) for n in pick}
            if r.successful:
                counts['groups_accepted'] += 1
                for p in group:
                    why = _outside(desc[node][p.name], p.value)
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
    print(f'\nfuzzed parameters: {sum(len(v) for v in names.values())} parameters on '
          f'{len(NODES)} nodes; {counts["sets"]} single sets ({counts["accepted"]} accepted, '
          f'{counts["refused"]} refused with a reason); {counts["groups"]} atomic groups '
          f'({counts["groups_accepted"]} accepted); problems {len(problems)}')
    assert not problems, problems[:5]
    assert all(c == 0 for c in g.exit_codes.values()), (g.exit_codes, g.logs)
    assert counts['accepted'] > 0 and counts['refused'] > counts['accepted']
