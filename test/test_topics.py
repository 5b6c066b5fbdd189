"""The registry of topics and nodes (core/topics.py) is the one place their names, types and QoS
are written: no other module of the package spells a topic's name, and what the running graph
offers on each topic is what the registry says."""

import ast
import os
import re
from pathlib import Path


from ehcascade_ros.core import topics
from ehcascade_ros.tools.graph import Graph

from helpers import CONFIG, controller_files

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / 'ehcascade_ros'
INSTALL = Path(os.environ.get('EHCASCADE_INSTALL', REPO / 'install'))


def _spellings(t: topics.Topic) -> set[str]:
    """The quoted literals that would be a second definition of a topic's name: its absolute
    name, its private one (``~/name``), and its relative one where that is a path (a bare word,
    ``lvdt``, ``reference``, ``interlock``, is also a node's name or a parameter's value)."""
    out = {t.path}
    if '/' in t.name:
        out.add(t.name)
    if t.node:
        out.add(t.private_name)
    return out


def _code(path: Path) -> str:
    """A module's text without its docstring (usage examples there name topics for the user),
    line numbers kept."""
    text = path.read_text()
    doc = ast.get_docstring(ast.parse(text), clean=False)
    if doc is None:
        return text
    node = ast.parse(text).body[0]
    lines = text.splitlines(keepends=True)
    start, end = node.lineno - 1, node.end_lineno
    return ''.join(lines[:start] + ['\n'] * (end - start) + lines[end:])


def test_no_module_but_the_registry_spells_a_topic_name():
    found = []
    for path in sorted(PACKAGE.rglob('*.py')):
        if path.name == 'topics.py' and path.parent.name == 'core':
            continue
        text = _code(path)
        for t in topics.TOPICS:
            for name in _spellings(t):
                for m in re.finditer(r"""(['"])%s\1""" % re.escape(name), text):
                    line = text.count('\n', 0, m.start()) + 1
                    found.append(f'{path.relative_to(REPO)}:{line}: {m.group(0)}')
    assert not found, 'topic names spelled outside core/topics.py:\n' + '\n'.join(found)


def test_the_registry_is_consistent():
    assert len({t.path for t in topics.TOPICS}) == len(topics.TOPICS)     # each once
    assert all(t.qos in topics.QOS_KINDS for t in topics.TOPICS)
    assert all(t.per_sample and t.run_clock for t in topics.SAMPLE_TOPICS)
    assert set(topics.CASCADE_PATH) <= set(topics.SAMPLE_TOPICS)
    assert set(topics.NODES_PIDF) < set(topics.NODES_CASCADE) == set(topics.CONTROL_NODES)


def test_the_running_graph_offers_what_the_registry_says(tmp_path):
    """Every topic the registry lists that has a publisher in the running graph (the cascade,
    recorder on) has the registry's type, and the QoS of its kind: reliability and durability,
    as discovery reports them (it does not report the history)."""
    from ehcascade_ros.nodes.common import QOS

    files = [CONFIG / 'scenarios' / 'nominal.yaml'] + controller_files('robust')
    short = tmp_path / 'short.yaml'
    short.write_text('plant:\n  ros__parameters:\n    duration: 60.0\n')
    g = Graph(files + [short], install_dir=INSTALL, log_dir=tmp_path / 'logs',
              record=tmp_path / 'run.mcap', collect=False)
    seen, wrong = set(), []
    with g:
        g.start(120)
        # running: every node's publishers are there once the plant has done samples
        assert g.spin_until(lambda: g.collector.plant_samples() >= 200, 120), g.logs
        for t in topics.TOPICS:
            for info in g.node.get_publishers_info_by_topic(t.path):
                if info.node_name == g.node.get_name():
                    continue
                seen.add(t.path)
                want = QOS[t.qos]
                got = info.qos_profile
                if info.topic_type != t.type:
                    wrong.append(f'{t.path} from {info.node_name}: type {info.topic_type}')
                for what in ('reliability', 'durability'):
                    if getattr(got, what) != getattr(want, what):
                        wrong.append(f'{t.path} from {info.node_name}: {what} '
                                     f'{getattr(got, what)}, registry {getattr(want, what)}')
    assert not wrong, '\n'.join(wrong)
    # the control path and the plant's own topics were all there to be checked
    assert {t.path for t in topics.CASCADE_PATH} | {topics.INTERLOCK.path, topics.COMPLETE.path,
                                                     topics.DIAGNOSTICS.path} <= seen, seen
