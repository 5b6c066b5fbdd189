"""Params files: rcl's typing, layering, and refusals that name the thing at fault."""

import pytest

from ehcascade_ros.core.config import (NODE_GROUPS, config_dir, layered_params, node_infos,
                                       rcl_scalar, read_params_file)
from ehcascade_ros.core.runner import Scenario
from ehcascade_ros.core.spec import ParamError

from helpers import CONFIG


@pytest.mark.parametrize('text,value', [
    ('3e8', 3e8), ('3.0e+8', 3e8), ('5', 5), ('5.0', 5.0), ('.5', 0.5), ('0x10', 16), ('010', 8),
    ('+5', 5), ('-3', -3), ('true', True), ('True', True), ('yes', True), ('on', True), ('y', True),
    ('off', False), ('1_000', '1_000'), ('abc', 'abc'), ('sliding', 'sliding'),
])
def test_scalars_are_typed_as_rcl_types_them(text, value):
    got = rcl_scalar(text, quoted=False)
    assert got == value and type(got) is type(value)


def test_quoted_scalars_stay_strings(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text('plant:\n  ros__parameters:\n    a: "5"\n    b: \'true\'\n    c: !!str 42\n'
                 '    on: 1.0\n    nested: {inner: 7}\n    arr: [1.0, 2.5]\n')
    got = read_params_file(f)['plant']
    assert got == {'a': '5', 'b': 'true', 'c': '42', 'on': 1.0, 'nested.inner': 7, 'arr': [1.0, 2.5]}


def test_layering_is_file_order_and_wildcard_applies_to_every_node(tmp_path):
    a = tmp_path / 'a.yaml'
    b = tmp_path / 'b.yaml'
    a.write_text('/**:\n  ros__parameters:\n    control_rate: 1000.0\n'
                 'force_loop:\n  ros__parameters:\n    K: 1.0e+6\n')
    b.write_text('force_loop:\n  ros__parameters:\n    K: 2.0e+6\n'
                 '/**:\n  ros__parameters:\n    control_rate: 4000.0\n')
    v = layered_params([a, b])
    assert v['force_loop']['K'] == 2e6
    assert all(v[n]['control_rate'] == 4000.0 for n in ('plant', 'reference', 'position_loop',
                                                        'force_loop'))


@pytest.mark.parametrize('text,msg', [
    ('plant:\n  ros__parameters:\n    bogus: 1.0\n', 'bogus'),
    ('plant:\n  ros__parameters:\n    m_p: 12\n', 'plant.m_p: expected a double'),
    ('plant:\n  ros__parameters:\n    m_p: -1.0\n', 'plant.m_p'),
    ('force_loop:\n  ros__parameters:\n    mode: slide\n', 'force_loop.mode'),
    ('plant:\n  ros__parameters:\n    m_p: .nan\n', 'not a finite'),
    ('plant:\n  ros__parameters:\n    m_p: [1.0\n', 'malformed YAML'),
    ('plant:\n  ros_parameters:\n    m_p: 1.0\n', 'ros__parameters'),
    ('plnat:\n  ros__parameters:\n    m_p: 1.0\n', "'plnat' names no node"),
    ('/**:\n  ros__parameters:\n    K: 1.0\n', 'not every node'),
    ('plant:\n  ros__parameters:\n    m_p:\n', 'no value'),
    ('plant:\n  ros__parameters:\n    stroke: 0.2\n    initial_position: 0.15\n', 'outside'),
])
def test_bad_files_are_refused_naming_the_key(tmp_path, text, msg):
    f = tmp_path / 'bad.yaml'
    f.write_text(text)
    with pytest.raises(ParamError, match=msg.replace('.', r'\.').replace('(', r'\(')
                       .replace("'", "'")):
        Scenario.from_files([CONFIG / 'scenarios' / 'nominal.yaml', f])


def test_every_config_file_loads():
    """Every params file under config/ loads on its own, and they are there: every file the main
    job's demo.yaml names (an empty or misplaced config folder fails here). The sweep's study
    files (config/studies/) are not params files: test_sweep loads them."""
    import yaml
    root = config_dir()
    found = {f.relative_to(root).as_posix() for f in root.rglob('*.yaml')
             if f.relative_to(root).parts[0] != 'studies'} - {'demo.yaml'}
    demo = yaml.safe_load((root / 'demo.yaml').read_text())
    named = set()
    for run in demo['runs']:
        named |= {f'scenarios/{n}.yaml' for n in run['scenario']}
        named |= {f'gains/{run["gains"]}.yaml'} | {f'controllers/{c}.yaml' for c in run['controllers']}
    assert len(named) >= 10 and named <= found, sorted(named - found)
    for f in sorted(found):
        Scenario.from_files([root / f])


def test_no_parameter_name_clashes_and_every_parameter_says_its_unit_source():
    for node in NODE_GROUPS:
        for info in node_infos(node).values():
            assert info.description
            # every number carries its unit ('1' for a dimensionless one)
            assert info.type not in (float, int, tuple) or info.unit, info.name
            if info.source == 'estimate':
                assert 'ESTIMATE' in info.text()
