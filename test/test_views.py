"""The shipped views (config/foxglove/ehcascade.json, config/plotjuggler/ehcascade.xml): every topic
and field a layout names exists in a recording of the graph and gives a number there, decoded with
mcap_ros2's pure-Python decoder (independent of rclpy's serializer). The recording is made here:
the experiment scenario (supply lines on, so /pressure/supply is published) through the graph in
lockstep, with the recorder."""

import json
import math
import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from ehcascade_ros.graph import run_graph

from helpers import CONFIG

REPO = Path(__file__).resolve().parents[1]
INSTALL = Path(os.environ.get('EHCASCADE_INSTALL', REPO / 'install'))
FOXGLOVE = CONFIG / 'foxglove' / 'ehcascade.json'
PLOTJUGGLER = CONFIG / 'plotjuggler' / 'ehcascade.xml'


@pytest.fixture(scope='module')
def recording(tmp_path_factory):
    """{topic: [decoded message, ...]} of a short experiment run (0.05 s) through the graph."""
    tmp = tmp_path_factory.mktemp('views')
    extra = tmp / 'short.yaml'
    extra.write_text('plant:\n  ros__parameters:\n    duration: 0.05\n')
    files = [CONFIG / 'scenarios' / 'nominal.yaml', CONFIG / 'scenarios' / 'experiment.yaml',
             CONFIG / 'gains' / 'experiment.yaml', CONFIG / 'controllers' / 'robust.yaml', extra]
    path = tmp / 'views.mcap'
    g = run_graph(files, install_dir=INSTALL, log_dir=tmp / 'logs', timeout=180, record=path,
                  collect=False)
    assert g.completed and all(c == 0 for c in g.exit_codes.values()), g.logs
    out: dict[str, list] = {}
    with open(path, 'rb') as fh:
        for _, channel, _, msg in make_reader(fh, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages():
            out.setdefault(channel.topic, []).append(msg)
    return out


def _walk(msg, steps):
    """Follow field names and [i] indexes from a decoded message."""
    for step in steps:
        msg = msg[step] if isinstance(step, int) else getattr(msg, step)
    return msg


def _steps(field_path: str, sep: str) -> list:
    """'points[0].positions[0]' (sep '.') or 'points[0]/positions[0]' (sep '/') -> steps."""
    steps = []
    for part in field_path.split(sep):
        m = re.fullmatch(r'(\w+)((?:\[\d+\])*)', part)
        assert m, f'not a field path: {field_path!r}'
        steps.append(m.group(1))
        steps += [int(i) for i in re.findall(r'\[(\d+)\]', m.group(2))]
    return steps


def _split_topic(path: str, topics, sep: str) -> tuple[str, str]:
    """The recorded topic a layout path starts with (the longest that fits), and the rest."""
    fits = [t for t in topics if path.startswith(t + sep)]
    assert fits, f'{path}: no recorded topic starts it (recorded: {sorted(topics)})'
    topic = max(fits, key=len)
    return topic, path[len(topic) + 1:]


def _check_number(topic, msgs, steps, path):
    assert msgs, f'{path}: {topic} has no message in the recording'
    for msg in msgs:
        value = _walk(msg, steps)
        assert isinstance(value, (int, float)) and math.isfinite(value), (path, value)


def test_the_foxglove_layout_names_only_recorded_topics_and_fields(recording):
    layout = json.loads(FOXGLOVE.read_text())
    panels = layout['configById']
    # every panel the mosaic places is configured, and every configured one is placed
    placed = set(re.findall(r'"([A-Za-z]+![\w-]+)"', json.dumps(layout['layout'])))
    assert placed == set(panels), (placed, set(panels))
    kinds = {k.split('!')[0] for k in panels}
    assert {'Plot', 'RawMessages', 'Parameters'} <= kinds
    paths = []
    for key, cfg in panels.items():
        if key.startswith('Plot!'):
            assert cfg['paths'], key
            paths += [p['value'] for p in cfg['paths']]
        elif key.startswith('RawMessages!'):
            topic, rest = _split_topic(cfg['topicPath'], recording, '.')
            assert recording[topic], cfg['topicPath']
            for msg in recording[topic]:
                _walk(msg, _steps(rest, '.'))            # resolves in every message
    for path in paths:
        topic, rest = _split_topic(path, recording, '.')
        _check_number(topic, recording[topic], _steps(rest, '.'), path)
    # the plots the README promises
    for want in ('/lvdt.position[0]', '/reference.points[0].positions[0]',
                 '/servovalve_current.effort[0]', '/desired_force.vector.x',
                 '/pressure/supply.fluid_pressure'):
        assert want in paths, want


def test_the_plotjuggler_layout_names_only_recorded_topics_and_fields(recording):
    """Series names as PlotJuggler's ROS 2 parser makes them: a sensor_msgs/JointState field by
    joint name (/<topic>/<name>/position|velocity|effort), any other field by its path."""
    root = ET.parse(PLOTJUGGLER).getroot()
    curves = [c.get('name') for c in root.iter('curve')]
    assert len(curves) >= 10 and len(set(curves)) == len(curves)
    for name in curves:
        topic, rest = _split_topic(name, recording, '/')
        msgs = recording[topic]
        assert msgs, f'{name}: {topic} has no message in the recording'
        if hasattr(msgs[0], 'name') and hasattr(msgs[0], 'effort'):          # a JointState
            joint, _, field = rest.rpartition('/')
            assert field in ('position', 'velocity', 'effort'), name
            for msg in msgs:
                i = list(msg.name).index(joint)
                assert math.isfinite(getattr(msg, field)[i]), name
        else:
            _check_number(topic, msgs, _steps(rest, '/'), name)
