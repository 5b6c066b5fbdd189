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

from ehcascade_ros.tools.graph import run_graph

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
    # the plots the manual promises (Views, doc/recording.md)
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


def _ws_client(url: str, topic: str, got: list, stop, errors: list, subscribed) -> None:
    """A Foxglove WebSocket protocol client (thread body): subscribes to ``topic`` once the
    server advertises it (then sets ``subscribed``), and appends (schema, log_time, payload) of
    each message to ``got``."""
    import struct

    from websockets.sync.client import connect
    try:
        with connect(url, subprotocols=['foxglove.sdk.v1', 'foxglove.websocket.v1'],
                     open_timeout=30, max_size=None) as ws:
            schemas = {}
            while not stop.is_set():
                try:
                    frame = ws.recv(timeout=0.2)
                except TimeoutError:
                    continue
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg.get('op') == 'advertise':
                        for ch in msg['channels']:
                            if ch['topic'] == topic and not schemas:
                                schemas[1] = ch
                                ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                                    {'id': 1, 'channelId': ch['id']}]}))
                                subscribed.set()
                    continue
                if frame[0] == 0x01:                      # MessageData
                    sub, log_time = struct.unpack_from('<IQ', frame, 1)
                    got.append((schemas[sub], log_time, bytes(frame[13:])))
    except Exception as exc:  # noqa: BLE001 - reported by the test
        errors.append(repr(exc))


def test_the_viewer_serves_the_live_graph_to_a_foxglove_websocket_client(tmp_path):
    """viewer, beside a lockstep graph with the recorder: a WebSocket client of the Foxglove
    protocol subscribes to /lvdt and decodes the CDR it receives with the schema the viewer
    advertises (mcap_ros2's decoder): its samples are the recording's, value for value, and
    their log times are the sample stamps."""
    import signal
    import subprocess
    import threading

    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    from ehcascade_ros.tools.graph import Graph, find_executable, private_dds_env, workspace_env
    from ehcascade_ros.recording.run import load_run
    env = private_dds_env(workspace_env(INSTALL), int(os.environ['ROS_DOMAIN_ID']))
    viewer = subprocess.Popen([find_executable(env, 'viewer'), '--ros-args', '-p', 'port:=0'],
                              env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True)
    stop, subscribed, got, errors, client = threading.Event(), threading.Event(), [], [], None
    try:
        url = None
        for line in viewer.stderr:                     # the port it got: an event, not a wait
            m = re.search(r'on (ws://\S+)', line)
            if m:
                url = m.group(1)
                break
        assert url, f'the viewer did not say where it serves (exit code {viewer.poll()})'
        viewer_log = []                                 # its log, for a failure's message
        threading.Thread(target=lambda: [viewer_log.append(ln) for ln in viewer.stderr],
                         daemon=True).start()
        client = threading.Thread(target=_ws_client, args=(url, '/lvdt', got, stop, errors,
                                                           subscribed), daemon=True)
        longer = tmp_path / 'longer.yaml'      # 3 s: a few hundred samples at the least
        longer.write_text('plant:\n  ros__parameters:\n    duration: 3.0\n')
        files = [CONFIG / 'scenarios' / 'nominal.yaml', CONFIG / 'gains' / 'simulation.yaml',
                 CONFIG / 'controllers' / 'robust.yaml', longer]
        path = tmp_path / 'live.mcap'
        with Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', record=path) as g:
            # the client connects once the viewer serves /lvdt, as a user opens a connection to a
            # running viewer. Connected before, while the channel was being made, its subscription
            # was now and then never registered by the server: 'forwarded to clients: nothing;
            # received with no client subscribed: /lvdt 6000' (3 runs of 14; a race between a
            # channel's creation and a client's handshake, suspected in foxglove-sdk, not proven)
            assert g.spin_until(lambda: any('serving /lvdt' in ln for ln in viewer_log), 60), \
                ''.join(viewer_log)
            client.start()
            # before sample 0: the client has subscribed to the advertised /lvdt and the viewer's
            # DDS reader of it is on the graph; start() then waits for the plant's writer to
            # report it matched too. (A fast clean-clone run ended the 3 s before the viewer had
            # found /lvdt: 0 samples heard.)
            assert g.spin_until(lambda: subscribed.is_set() and any(
                i.node_name == 'viewer' for i in g.node.get_subscriptions_info_by_topic('/lvdt'))
                or errors, 60), ('client subscribed', subscribed.is_set(), errors)
            g.start()
            assert g.spin_until(lambda: len(got) >= 200 or errors or g.collector.completed, 120)
            assert not errors, errors
            heard = len(got)
            assert g.spin_until(lambda: g.collector.completed, 120)
            g.drain()
    finally:
        stop.set()
        if client is not None and client.is_alive():
            client.join(timeout=10)
        os.killpg(viewer.pid, signal.SIGINT)
        viewer.wait(timeout=30)
    assert viewer.returncode == 0
    assert heard >= 200, f'{heard} samples heard over the WebSocket; viewer: ' + ''.join(
        ln for ln in viewer_log if '/lvdt' in ln or 'forwarded' in ln or 'client' in ln)
    ch = got[0][0]
    assert ch['encoding'] == 'cdr' and ch['schemaName'] == 'sensor_msgs/msg/JointState'
    decode = DecoderFactory().decoder_for('cdr', Schema(
        id=1, name=ch['schemaName'], encoding=ch['schemaEncoding'], data=ch['schema'].encode()))
    run = load_run(path)
    recorded = dict(zip(run.series['stamp_ns'].tolist(), run.series['x_meas'].tolist()))
    for _, log_time, payload in got:
        m = decode(payload)
        stamp = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        assert log_time == stamp
        assert m.position[0] == recorded[stamp], stamp
