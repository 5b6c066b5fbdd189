"""Recording to MCAP, reading it back with an independent CDR decoder, truncation, replay, the
controller regression and the report.

The graph tests start the installed executables over real DDS on loopback (conftest sets
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a private ROS_DOMAIN_ID).
"""

import contextlib
import json
import re
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory  # independent of rclpy's (Fast CDR) serializer

from ehcascade_ros.core.runner import Scenario, run_scenario
from ehcascade_ros.tools.graph import Graph, find_executable, ros_args, run_graph
from ehcascade_ros.recording import msgdefs
from ehcascade_ros.recording.mcapio import (RecordingError, RunWriter, TruncatedRecording,
                                            read_info, read_messages, stamp_of)

from helpers import CONFIG, controller_files

REPO = Path(__file__).resolve().parents[1]
INSTALL = Path(os.environ.get('EHCASCADE_INSTALL', REPO / 'install'))


# --- the file format, without a graph --------------------------------------------------------------

def _joint_states(n):
    from sensor_msgs.msg import JointState
    out = []
    for k in range(n):
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = k // 2000, (k % 2000) * 500_000
        m.header.frame_id = 'piston'
        m.name = ['piston']
        m.position = [0.001 * k + 1e-17 * k]
        m.velocity = [math.sin(k)]
        out.append(m)
    return out


def test_writer_output_reads_back_with_an_independent_decoder(tmp_path):
    """Written with rclpy's serializer, read with mcap_ros2's pure-Python CDR decoder built from the
    schema text we stored: every field equal, and the file is in rosbag2's ROS 2 profile."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Bool
    msgs = _joint_states(3000)
    path = tmp_path / 'run.mcap'
    w = RunWriter(path, chunk_size=16 * 1024)
    w.add_channel('/lvdt', 'sensor_msgs/msg/JointState',
                  [dict(history='keep_all', depth=0, reliability='reliable', durability='volatile')],
                  run_clock_stamps=True)
    w.add_channel('/flag', 'std_msgs/msg/Bool', [{}])
    # stamped, but not by the run's clock (as /rosout in lockstep): logged at the time given
    w.add_channel('/other_clock', 'sensor_msgs/msg/JointState', [{}])
    for m in msgs:
        w.write('/lvdt', serialize_message(m), now_ns=-1)
    w.write('/flag', serialize_message(Bool(data=True)), now_ns=123)
    w.write('/other_clock', serialize_message(msgs[0]), now_ns=456)
    w.add_metadata('ehcascade_ros/run', dict(scenario='x', metrics_start=0.2))
    w.close()
    with open(path, 'rb') as fh:
        r = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert r.get_header().profile == 'ros2'
        summary = r.get_summary()
        assert summary.statistics.message_count == 3002
        assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
        assert len(summary.chunk_indexes) > 3                     # chunked
        sch = {s.name: s for s in summary.schemas.values()}
        assert sch['sensor_msgs/msg/JointState'].encoding == 'ros2msg'
        text = sch['sensor_msgs/msg/JointState'].data.decode()
        assert text.startswith(msgdefs.msg_text('sensor_msgs', 'JointState'))
        assert '\n' + '=' * 80 + '\nMSG: std_msgs/Header\n' in text
        assert '\n' + '=' * 80 + '\nMSG: builtin_interfaces/Time\n' in text
        ch = {c.topic: c for c in summary.channels.values()}
        assert ch['/lvdt'].message_encoding == 'cdr'
        qos = yaml.safe_load(ch['/lvdt'].metadata['offered_qos_profiles'])
        assert qos[0]['reliability'] == 'reliable' and qos[0]['history'] == 'keep_all'
        assert set(qos[0]) == {'history', 'depth', 'reliability', 'durability', 'deadline',
                               'lifespan', 'liveliness', 'liveliness_lease_duration',
                               'avoid_ros_namespace_conventions'}
        assert ch['/lvdt'].metadata['topic_type_hash'].startswith('RIHS01_')
        got = []
        for schema, channel, message, dec in r.iter_decoded_messages(log_time_order=False):
            if channel.topic == '/flag':
                assert dec.data is True and message.log_time == message.publish_time == 123
                continue
            if channel.topic == '/other_clock':
                assert message.log_time == message.publish_time == 456
                continue
            stamp = dec.header.stamp.sec * 1_000_000_000 + dec.header.stamp.nanosec
            assert message.log_time == message.publish_time == stamp
            got.append(dec)
        names = {m.name for m in r.iter_metadata()}
        assert {'ehcascade_ros/run', 'rosbag2'} <= names
    assert len(got) == len(msgs)
    for a, b in zip(msgs, got):
        assert (a.header.stamp.sec, a.header.stamp.nanosec) == (b.header.stamp.sec,
                                                                 b.header.stamp.nanosec)
        assert a.header.frame_id == b.header.frame_id and list(a.name) == list(b.name)
        assert list(a.position) == list(b.position) and list(a.velocity) == list(b.velocity)
        assert list(a.effort) == list(b.effort) == []


def test_truncated_file_is_read_up_to_the_cut_with_a_warning(tmp_path):
    from rclpy.serialization import serialize_message
    path = tmp_path / 'run.mcap'
    w = RunWriter(path, chunk_size=8 * 1024, compression='lz4')
    w.add_channel('/lvdt', 'sensor_msgs/msg/JointState', [{}], run_clock_stamps=True)
    for m in _joint_states(2000):
        w.write('/lvdt', serialize_message(m), 0)
    w.close()
    with open(path, 'rb') as fh:
        chunks = sorted(make_reader(fh).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    cut = chunks[5].chunk_start_offset + chunks[5].chunk_length // 2       # in the middle of chunk 5
    with open(path, 'rb') as fh, open(tmp_path / 'cut.mcap', 'wb') as out:
        out.write(fh.read(cut))
    with pytest.warns(TruncatedRecording, match='cut.mcap'):
        recs = list(read_messages(tmp_path / 'cut.mcap'))
    # exactly the messages of the five complete chunks before the cut, in order
    with open(path, 'rb') as fh:
        full = [m.log_time for _, _, m in make_reader(fh).iter_messages()]
    before = [t for t in full if t <= chunks[4].message_end_time]
    assert [m.log_time for m in recs] == before
    assert 0 < len(before) < len(full)


def test_a_garbled_metadata_value_is_left_out_with_a_warning(tmp_path):
    """MCAP gives metadata records no CRC: one character of a value changed reads as another
    value (a metrics window of 0.7 s for 0.2 s). RunWriter's records carry a checksum: the record
    with a changed character is left out, with a warning naming the file and the record; the
    others read as written, without the checksum key. The changed record is found by its bytes
    and garbled in the file, as damage would."""
    path = tmp_path / 'run.mcap'
    w = RunWriter(path)
    w.add_channel('/flag', 'std_msgs/msg/Bool', [{}])
    w.add_metadata('ehcascade_ros/run', dict(scenario='x', metrics_start=0.2))
    w.add_metadata('ehcascade_ros/parameters/force_loop', dict(K=3.0e6, phi=3000.0))
    w.close()
    info = read_info(path)
    assert metadata_values(info) == {'ehcascade_ros/run': {'scenario': '"x"', 'metrics_start': '0.2'},
                                     'ehcascade_ros/parameters/force_loop': {'K': '3000000.0',
                                                                              'phi': '3000.0'}}
    data = bytearray(path.read_bytes())
    at = data.index(b'0.2')
    data[at + 2] = ord('7')                    # 0.2 -> 0.7, a valid value
    (tmp_path / 'bad.mcap').write_bytes(bytes(data))
    with pytest.warns(TruncatedRecording, match=r"bad\.mcap.*'ehcascade_ros/run' is damaged"):
        bad = read_info(tmp_path / 'bad.mcap')
    assert metadata_values(bad) == {'ehcascade_ros/parameters/force_loop': {'K': '3000000.0',
                                                                             'phi': '3000.0'}}


def test_a_garbled_summary_is_not_trusted(tmp_path):
    """mcap's reader does not check the footer's summary CRC: a channel record there with one
    letter changed read as a channel of another topic, and replay then left that topic's messages
    out without a word. The summary is checked: the file is read by a scan of its data section,
    with a warning naming the file, and gives the topics and counts it holds."""
    import struct
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Bool
    path = tmp_path / 'run.mcap'
    w = RunWriter(path)
    w.add_channel('/flag', 'std_msgs/msg/Bool', [{}])
    for _ in range(5):
        w.write('/flag', serialize_message(Bool(data=True)), now_ns=7)
    w.close()
    data = bytearray(path.read_bytes())
    summary_start, = struct.unpack_from('<Q', data, len(data) - 8 - 29 + 9)
    at = data.index(b'/flag', summary_start)
    data[at + 1] = ord('g')                       # /flag -> /glag in the summary's channel only
    (tmp_path / 'bad.mcap').write_bytes(bytes(data))
    assert read_info(path).topics == {'/flag': 'std_msgs/msg/Bool'}
    with pytest.warns(TruncatedRecording, match=r'bad\.mcap.*summary cannot be read'):
        bad = read_info(tmp_path / 'bad.mcap')
    assert bad.topics == {'/flag': 'std_msgs/msg/Bool'} and bad.counts == {'/flag': 5}


def metadata_values(info) -> dict:
    return {k: v for k, v in info.metadata.items() if k != 'rosbag2'}


@pytest.mark.parametrize('content,msg', [(None, 'no such file'), (b'', 'empty'),
                                         (b'PK\x03\x04 a zip file', 'not an MCAP')])
def test_missing_empty_or_foreign_file_is_a_clear_error(tmp_path, content, msg):
    f = tmp_path / 'x.mcap'
    if content is not None:
        f.write_bytes(content)
    with pytest.raises(RecordingError, match=msg) as exc:
        list(read_messages(f))
    assert 'x.mcap' in str(exc.value)


def test_unwritable_or_existing_output_is_refused_before_anything_runs(tmp_path):
    # (a read-only directory would not stop root, who runs CI; a file in the way stops anyone)
    blocker = tmp_path / 'file'
    blocker.write_text('')
    with pytest.raises(RecordingError, match='cannot write'):
        RunWriter(blocker / 'x.mcap')          # a file where a directory should be
    existing = tmp_path / 'old.mcap'
    existing.write_bytes(b'old data')
    with pytest.raises(RecordingError, match='exists'):
        RunWriter(existing)
    assert existing.read_bytes() == b'old data'   # nothing recorded is lost


# --- the recorder in the graph -----------------------------------------------------------------

def _files(tmp, scenario='nominal', controller='robust', duration=None, extra=''):
    files = [CONFIG / 'scenarios' / 'nominal.yaml']
    if scenario != 'nominal':
        files.append(CONFIG / 'scenarios' / f'{scenario}.yaml')
    files += controller_files(controller)
    if duration is not None or extra:
        f = Path(tmp) / 'extra.yaml'
        f.write_text(('' if duration is None else
                      f'plant:\n  ros__parameters:\n    duration: {duration!r}\n') + extra)
        files.append(f)
    return files


@pytest.fixture(scope='module')
def full_run(tmp_path_factory):
    """A full scenario (nominal, robust, 1.2 s) through the graph with the recorder."""
    tmp = tmp_path_factory.mktemp('full')
    files = _files(tmp)
    path = tmp / 'nominal_robust.mcap'
    g = run_graph(files, install_dir=INSTALL, log_dir=tmp / 'logs', timeout=180, record=path,
                  collect=False, node_args={'recorder': ['-p', 'scenario:=nominal', '-p',
                                                         'controller:=robust']})
    assert g.completed and all(c == 0 for c in g.exit_codes.values()), g.logs
    return path, files


def test_recorder_received_exactly_what_was_published(full_run):
    """Lockstep, full scenario: per topic, the count in the file equals what the publishing node
    says it published (final /diagnostics, recorded in the same file), and every sample is there."""
    from ehcascade_ros.recording.run import load_run
    path, files = full_run
    info = read_info(path)
    assert not info.truncated
    run = load_run(path)
    published = {}
    for node, values in run.diagnostics.items():
        for k, v in values.items():
            if k.startswith('published '):
                published[k.split(' ', 1)[1]] = int(v)
    for topic in ('/lvdt', '/pressure/bottom', '/pressure/top', '/clock', '/reference',
                  '/desired_force', '/servovalve_current', '/force_loop/state',
                  '/position_loop/state'):
        assert info.counts[topic] == published[topic], topic
        # every sample; /clock every clock_decimation (10) samples
        assert info.counts[topic] >= (240 if topic == '/clock' else 2400), topic
    assert len(run.series['stamp_ns']) == 2400
    md = info.metadata
    assert json.loads(md['ehcascade_ros/counts']['/lvdt']) == info.counts['/lvdt']
    assert json.loads(md['ehcascade_ros/gaps']['unanswered_samples']) == 0


def test_recording_holds_the_full_parameter_set_and_time_agrees(full_run):
    from ehcascade_ros import __version__
    path, files = full_run
    info = read_info(path)
    md = info.metadata
    run = {k: json.loads(v) for k, v in md['ehcascade_ros/run'].items()}
    assert run['version'] == __version__ and run['scenario'] == 'nominal'
    assert run['controller'] == 'robust' and run['metrics_start'] == 0.2
    for node in ('plant', 'reference', 'position_loop', 'force_loop', 'recorder'):
        assert f'ehcascade_ros/parameters/{node}' in md, node
        assert f'ehcascade_ros/parameters_final/{node}' in md, node
    fl = {k: json.loads(v) for k, v in md['ehcascade_ros/parameters/force_loop'].items()}
    # the gains the node designed at start-up for its rate and latency are the ones recorded
    from ehcascade_ros.core.gain_design import cascade_design
    k_o = cascade_design(fl['control_rate'], fl['command_delay'] + fl['measurement_delay'],
                         fl['m_p']).k_o
    assert fl['gain_design'] == 'rate_aware' and fl['mode'] == 'sliding'
    assert fl['k_o'] == k_o and fl['K'] == k_o * fl['phi']
    _assert_one_time_base(path, 0, int(1.2e9))
    # log_time, publish_time and the header stamp agree (simulated time)
    with open(path, 'rb') as fh:
        r = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, message, dec in r.iter_decoded_messages(
                topics=['/lvdt', '/servovalve_current', '/reference', '/clock']):
            st = dec.clock if channel.topic == '/clock' else dec.header.stamp
            assert message.log_time == message.publish_time == st.sec * 10**9 + st.nanosec
    # every sample once; the reference one ahead; /clock every 10th sample (a re-sent sample is a
    # second message with the same stamp: counted apart, see _by_stamp)
    got = _by_stamp(path, ['/lvdt', '/servovalve_current', '/reference', '/clock'])
    assert {t: len(v) for t, v in got.items()} == {'/lvdt': 2400, '/servovalve_current': 2400,
                                                    '/reference': 2401, '/clock': 240}


def _assert_one_time_base(path, lo_ns: int, hi_ns: int) -> None:
    """Every record of the file in the run's clock domain: log_time = publish_time within
    [lo_ns, hi_ns] — in lockstep [0, duration] of simulated time (the recorder's clock before the
    first /clock reads 0), in real time the wall-clock interval in which the graph ran (before the
    fix, the wall-clock /rosout records of a lockstep run made its span 57 years). The file's
    statistics (start, end, counts per channel) agree with its records, read one by one with
    mcap's own reader."""
    with open(path, 'rb') as fh:
        r = make_reader(fh)
        stats = r.get_summary().statistics
        times, counts, outside = [], {}, []
        for _, channel, message in r.iter_messages(log_time_order=False):
            assert message.log_time == message.publish_time, channel.topic
            times.append(message.log_time)
            counts[channel.id] = counts.get(channel.id, 0) + 1
            if not lo_ns <= message.log_time <= hi_ns:
                outside.append((channel.topic, message.log_time))
    assert not outside, (f'{path}: {len(outside)} records outside [{lo_ns}, {hi_ns}] ns, '
                         f'the first {outside[:3]}')
    assert (stats.message_start_time, stats.message_end_time) == (min(times), max(times))
    assert stats.message_count == len(times)
    assert {k: v for k, v in stats.channel_message_counts.items() if v} == counts


def _by_stamp(path, topics) -> dict[str, dict[int, bytes]]:
    """Per topic, the CDR payload of each distinct sample stamp, in stamp order. The plant re-sends
    a sample that is unanswered after ``resend_timeout`` (0.5 s; at start-up, before the chain's
    first answer, a loaded machine takes that long) and the loops answer a re-sent sample again,
    unchanged: the recording then holds the same message twice. Every repeat must carry exactly
    the bytes of the first (the answers are idempotent), and there are no more repeats of a sample
    than the plant says it re-sent."""
    out: dict[str, dict[int, bytes]] = {t: {} for t in topics}
    repeats: dict[str, int] = {t: 0 for t in topics}
    with open(path, 'rb') as fh:
        r = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, message, dec in r.iter_decoded_messages(topics=list(topics)):
            st = dec.clock if channel.topic == '/clock' else dec.header.stamp
            s = st.sec * 10**9 + st.nanosec
            seen = out[channel.topic]
            if s in seen:
                assert seen[s] == message.data, (channel.topic, s)   # an identical re-send
                repeats[channel.topic] += 1
            else:
                seen[s] = message.data
    from ehcascade_ros.recording.run import load_run
    resends = int(load_run(path).diagnostics['plant']['resends'])
    assert all(n <= resends for n in repeats.values()), (repeats, resends)
    return {t: dict(sorted(v.items())) for t, v in out.items()}


def test_recorded_values_equal_the_inprocess_run(full_run):
    """Decoded independently, the recorded LVDT and current are the in-process runner's, bit for bit."""
    path, files = full_run
    ref = run_scenario(Scenario.from_files(files))
    got = _by_stamp(path, ['/lvdt', '/servovalve_current'])
    dec = _independent_decoder(path)
    x = [dec('/lvdt', b).position[0] for b in got['/lvdt'].values()]
    i = [dec('/servovalve_current', b).effort[0] for b in got['/servovalve_current'].values()]
    assert np.array_equal(np.array(x), ref.series['x_meas'])
    assert np.array_equal(np.array(i), ref.series['current'])


def _independent_decoder(path):
    """decode(topic, cdr_bytes) with mcap_ros2's decoder and the schemas stored in the file."""
    with open(path, 'rb') as fh:
        summary = make_reader(fh).get_summary()
    factory, decoders = DecoderFactory(), {}
    by_topic = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}

    def decode(topic, data):
        if topic not in decoders:
            decoders[topic] = factory.decoder_for('cdr', by_topic[topic])
        return decoders[topic](data)
    return decode


def test_regression_reproduces_the_recorded_current_exactly_and_shows_a_gain_change(full_run):
    from ehcascade_ros.recording.run import load_run
    from ehcascade_ros.tools.regress import parse_overrides, regress
    path, _ = full_run
    run = load_run(path)
    same = regress(run).summary()
    assert same['current_identical'] and same['desired_force_identical']
    changed = regress(run, parse_overrides(['force_loop.K=2.0e+6'])).summary()
    assert not changed['current_identical'] and changed['max_current_diff_ma'] > 0.01
    assert changed['desired_force_identical']           # the outer loop did not change
    outer = regress(run, parse_overrides(['position_loop.k_p=5.0e+5'])).summary()
    assert not outer['desired_force_identical'] and not outer['current_identical']
    # a file without a loop's start parameters is refused, naming the file and the node (the
    # defaults would report a difference that is not the controller's)
    import dataclasses

    from ehcascade_ros.recording.mcapio import RecordingError
    for node in ('position_loop', 'force_loop'):
        bad = dataclasses.replace(run, parameters={k: v for k, v in run.parameters.items()
                                                   if k != node})
        with pytest.raises(RecordingError, match=f'{path.name}.*/{node} started with'):
            regress(bad)


def test_a_run_with_a_command_delay_regresses_and_reports_as_the_runner(tmp_path):
    """command_delay 2, lockstep, recorded: the regression (which must feed the predictor the
    reference point ahead and the commands in flight) reproduces every recorded current, and the
    report's metrics (force error aligned by the delay) are the in-process runner's."""
    from ehcascade_ros.recording.run import load_run
    from ehcascade_ros.tools.regress import regress
    from ehcascade_ros.tools.report import run_metrics
    files = _files(tmp_path, 'cv_friction', duration=0.4,
                   extra='/**:\n  ros__parameters:\n    command_delay: 2\n')
    path = tmp_path / 'delayed.mcap'
    g = run_graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', timeout=180, record=path,
                  collect=False)
    assert g.completed and all(c == 0 for c in g.exit_codes.values()), g.logs
    run = load_run(path)
    assert not np.array_equal(run.series['x_d_ahead'], run.series['x_d'])
    res = regress(run).summary()
    assert res['samples_compared'] == 800 and res['current_identical'], res
    ref = run_scenario(Scenario.from_files(files)).metrics
    row = run_metrics(run)
    for k in ('max_error_mm', 'rms_error_mm', 'rms_force_error_n', 'peak_current_a',
              'current_roughness_a'):
        assert row[k] == ref[k], k


def test_regression_replays_live_parameter_changes_at_the_sample_they_acted(tmp_path):
    """K and k_p changed while recording: the regression applies the recorded applied_parameters
    events and still reproduces every recorded current exactly; ignoring them would not."""
    from ehcascade_ros.recording.run import load_run
    from ehcascade_ros.tools.regress import regress
    from test_nodes import _set
    files = _files(tmp_path, duration=60.0)
    path = tmp_path / 'live.mcap'
    with Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', record=path) as g:
        g.start()
        col = g.collector
        assert g.spin_until(lambda: len(col.data['force_state']) > 300, 60)
        assert _set(g, 'force_loop', K=2.0e6, phi=4000.0)[0].successful
        assert g.spin_until(lambda: len(col.data['force_state']) > 700, 60)
        assert _set(g, 'position_loop', k_p=6.0e5)[0].successful
        assert g.spin_until(lambda: len(col.data['force_state']) > 1100, 60)
        # and the recorder has them too (its once-a-second /diagnostics): it is not in the loop
        # and can lag; publishers stopped before it take what it has not received yet with them
        # (seen on a loaded clean clone: 931 samples recorded of the 1100 heard here)
        rec = lambda t: int(col.diagnostics.get('recorder', {}).get(f'received {t}', 0))  # noqa
        assert g.spin_until(lambda: min(rec(t) for t in ('/lvdt', '/servovalve_current',
                                                         '/force_loop/state')) > 1100, 60), \
            col.diagnostics.get('recorder')
    run = load_run(path)
    assert {node for _, node, _ in run.applied} == {'force_loop', 'position_loop'}
    res = regress(run).summary()
    # the 1100 samples the recorder had received are in the file, and the comparison runs well
    # past the last change (applied at about sample 700)
    last_change = int(np.searchsorted(run.series['stamp_ns'], max(t for t, _, _ in run.applied)))
    assert res['samples_compared'] > 1000 and res['samples_compared'] > last_change + 200, \
        (res, last_change)
    assert res['current_identical'] and res['desired_force_identical'], res
    run.applied = []
    assert not regress(run).summary()['current_identical']


def test_report_metrics_from_the_recording_equal_the_runner_and_plots_are_written(full_run,
                                                                                   tmp_path):
    from ehcascade_ros.tools.report import main as report
    path, files = full_run
    foreign = tmp_path / 'notes.mcap'
    foreign.write_text('not a recording')
    assert report([str(path), str(foreign), '--out', str(tmp_path / 'rep'),
                   '--figure', f'fig={path}']) == 0
    rows = json.loads((tmp_path / 'rep' / 'metrics.json').read_text())
    assert len(rows) == 1
    ref = run_scenario(Scenario.from_files(files, 'nominal', 'robust')).metrics
    for k in ('max_error_mm', 'rms_error_mm', 'max_error_pct', 'rms_force_error_n',
              'peak_current_a', 'current_roughness_a', 'velocity_estimate_rms_error_m_s',
              'current_limit_hits'):
        assert rows[0][k] == ref[k], k
    # (from the simulated plant's /plant/truth against the loop's estimate: a real number)
    assert 0.0 < rows[0]['velocity_estimate_rms_error_m_s'] < 0.05
    png = (tmp_path / 'rep' / 'fig.png').read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n' and len(png) > 20000
    assert 'max |e| [mm]' in (tmp_path / 'rep' / 'metrics.txt').read_text()


def test_replay_republishes_the_right_messages_in_order(full_run, tmp_path, ws_env):
    """replay with a topic selection and a remap: a subscriber gets every recorded message of those
    topics, in order, on the remapped name; /clock comes from the log. (Half speed: a Python
    subscriber in this test process must keep within the topics' 1000-sample queue.)"""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from ehcascade_ros.nodes.common import SAMPLE_QOS
    path, _ = full_run
    counts = read_info(path).counts
    rclpy.init()
    node = Node('replay_check')
    got = {'/lvdt_replayed': [], '/servovalve_current': []}
    clocks = []
    for t in got:
        node.create_subscription(JointState, t, lambda m, t=t: got[t].append(
            m.header.stamp.sec * 10**9 + m.header.stamp.nanosec), SAMPLE_QOS)
    node.create_subscription(Clock, '/clock', lambda m: clocks.append(m), 10)
    ex = EventsExecutor()
    ex.add_node(node)
    proc = subprocess.Popen(
        [find_executable(ws_env, 'replay'), '--ros-args', '-p', f'input:={path}', '-p',
         'rate:=0.5', '-p', "topics:=['/lvdt','/servovalve_current']", '-p',
         "remap:=['/lvdt:=/lvdt_replayed']", '-p', 'wait_for_subscribers:=60.0'], env=ws_env, start_new_session=True,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        t0 = time.monotonic()
        while proc.poll() is None and time.monotonic() - t0 < 120:
            ex.spin_once(timeout_sec=0.05)
        t1 = time.monotonic()
        while time.monotonic() - t1 < 1.0:
            ex.spin_once(timeout_sec=0.05)
        out = proc.communicate(timeout=10)[0]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    assert proc.returncode == 0, out
    assert len(got['/lvdt_replayed']) == counts['/lvdt']
    assert len(got['/servovalve_current']) == counts['/servovalve_current']
    assert got['/lvdt_replayed'] == sorted(got['/lvdt_replayed'])
    assert clocks and max(c.clock.sec * 10**9 + c.clock.nanosec for c in clocks) <= \
        got['/lvdt_replayed'][-1]


def _line_reader(proc) -> 'queue.Queue':
    """The lines of ``proc``'s stdout, as they come, on a queue (a reader thread)."""
    import queue
    import threading
    q: queue.Queue = queue.Queue()

    def pump():
        for line in proc.stdout:
            q.put(line.rstrip('\n'))
        q.put(None)
    threading.Thread(target=pump, daemon=True).start()
    return q


def _wait_line(q, pred, timeout: float, what: str) -> str:
    """The first line of ``q`` for which ``pred`` holds, within ``timeout`` s (else fail, naming
    ``what`` and the last lines seen)."""
    import queue
    seen = []
    t_end = time.monotonic() + timeout
    while True:
        try:
            line = q.get(timeout=max(0.0, t_end - time.monotonic()))
        except queue.Empty:
            line = None
        if line is None:
            pytest.fail(f'{what}: not seen within {timeout:g} s; last lines {seen[-5:]}')
        seen.append(line)
        if pred(line):
            return line


def test_replay_loops_a_given_number_of_times_and_ends_by_itself(full_run, ws_env):
    """loop with loops 3, heard by a subscriber in its own process: every recorded message of the
    topics exactly 3 times, in the file's order each time, and the replay exits 0 by itself (it
    waits for the subscribers' acknowledgements first, so the last pass is not lost). Half speed
    (as above: a Python subscriber within the 1000-sample queue)."""
    path, _ = full_run
    topics = ['/lvdt', '/servovalve_current']
    order = {t: [] for t in topics}
    for rec in read_messages(path, topics=set(topics)):
        order[rec.topic].append(stamp_of(rec.data))
    listener = subprocess.Popen([sys.executable, str(Path(__file__).parent / 'replay_listener.py')]
                                + topics, env=ws_env, start_new_session=True,
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    replay = None
    try:
        lines = _line_reader(listener)
        _wait_line(lines, lambda s: s == 'ready', 60, 'the listener ready')
        replay = subprocess.Popen(
            [find_executable(ws_env, 'replay'), '--ros-args', '-p', f'input:={path}', '-p',
             'rate:=0.5', '-p', 'loop:=true', '-p', 'loops:=3', '-p',
             "topics:=['/lvdt','/servovalve_current']", '-p', 'wait_for_subscribers:=60.0'],
            env=ws_env, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True)
        out = replay.communicate(timeout=240)[0]
        assert replay.returncode == 0, out
        assert 'replay done' in out and '3 passes' in out, out
        assert 'pass 1: 1.0 s of log time played' in out, out      # the progress lines
        total = 3 * sum(len(v) for v in order.values())
        _wait_line(lines, lambda s: s == f'count {total}', 60, f'{total} messages heard')
        os.killpg(listener.pid, signal.SIGINT)
        got = json.loads(_wait_line(lines, lambda s: s.startswith('{'), 30, 'the listener\'s '
                                    'stamps'))
    finally:
        for proc in (replay, listener):
            if proc is not None and proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
                proc.wait(timeout=30)
    for t in topics:
        assert len(got[t]) == 3 * len(order[t]), t
        assert got[t] == order[t] * 3, t


def test_replay_skips_a_gap_in_the_log_time_with_a_warning_and_ends(tmp_path, ws_env):
    """A file as the recorder wrote them before the single time base: samples in simulated time
    (0.1 s) with a wall-clock record among them (57 years later). The replay skips the jump there
    and the one back, naming the topic and the size of each, plays every record and exits 0 by
    itself (without the skip it would wait 57 years: the subprocess timeout fails the test)."""
    from rclpy.serialization import serialize_message
    msgs = _joint_states(200)              # 0.1 s at 2 kHz
    path = tmp_path / 'old.mcap'
    w = RunWriter(path)
    w.add_channel('/lvdt', 'sensor_msgs/msg/JointState', [{}], run_clock_stamps=True)
    w.add_channel('/rosout_like', 'sensor_msgs/msg/JointState', [{}])
    wall = 1_797_404_646 * 10**9
    for k, m in enumerate(msgs):
        w.write('/lvdt', serialize_message(m), now_ns=0)
        if k == 100:
            w.write('/rosout_like', serialize_message(m), now_ns=wall)
    w.close()
    p = subprocess.run([find_executable(ws_env, 'replay'), '--ros-args', '-p', f'input:={path}',
                        '-p', 'wait_for_subscribers:=0.0'], env=ws_env, capture_output=True,
                       text=True, timeout=60, start_new_session=True)
    assert p.returncode == 0, p.stderr
    jump = (wall - stamp_of(serialize_message(msgs[100]))) / 1e9
    assert f'jumps forward {jump:.6g} s before a /rosout_like record' in p.stderr, p.stderr
    back = (wall - stamp_of(serialize_message(msgs[101]))) / 1e9
    assert f'jumps back {back:.6g} s before a /lvdt record' in p.stderr, p.stderr
    assert 'replay done: 201 messages in 1 pass' in p.stderr, p.stderr


def test_replay_progress_counts_the_log_time_once_where_topics_interleave(tmp_path, ws_env):
    """Records of different topics come a little out of log-time order (each topic's answer is
    written when it arrives): here B's record of sample k is written after A's, 0.4 periods
    earlier in log time. 1.5 s of log time is one progress line a pass ('1.0 s'); a replay that
    summed every step forward counted 1.4 x 1.5 = 2.1 s ('2.0 s' too; seen on a demo file with all
    its topics: 2.7 s for 1.2 s)."""
    from rclpy.serialization import serialize_message
    msgs = _joint_states(3000)             # 1.5 s at 2 kHz
    path = tmp_path / 'interleaved.mcap'
    w = RunWriter(path)
    for topic in ('/a', '/b'):
        w.add_channel(topic, 'sensor_msgs/msg/JointState', [{}])
    for m in msgs:
        t = stamp_of(serialize_message(m))
        w.write('/a', serialize_message(m), now_ns=t)
        w.write('/b', serialize_message(m), now_ns=max(0, t - 200_000))
    w.close()
    p = subprocess.run([find_executable(ws_env, 'replay'), '--ros-args', '-p', f'input:={path}',
                        '-p', 'wait_for_subscribers:=0.0', '-p', 'rate:=5.0', '-p', 'loop:=true',
                        '-p', 'loops:=2'], env=ws_env, capture_output=True, text=True,
                       timeout=60, start_new_session=True)
    assert p.returncode == 0, p.stderr
    progress = re.findall(r'pass (\d+): ([\d.]+) s of log time played', p.stderr)
    assert progress == [('1', '1.0'), ('2', '1.0')], p.stderr
    assert 'replay done: 12000 messages in 2 passes' in p.stderr, p.stderr


def test_sigint_mid_run_and_a_dead_peer_leave_a_readable_recording(tmp_path):
    """The force loop is killed (SIGKILL) mid-run: the plant stalls (lockstep), the run is stopped
    by SIGINT; the recorder closes the file properly with everything received up to then."""
    files = _files(tmp_path, duration=30.0)
    path = tmp_path / 'cut.mcap'
    with Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', record=path,
               collect=False) as g:
        g.start()
        # the plant's once-a-second /diagnostics say how far it got: a file size (the metadata
        # alone can reach it) and a fixed second were seen to leave 0 samples on a loaded machine
        assert g.spin_until(lambda: g.collector.plant_samples() >= 400, 60)
        os.killpg(g.procs['force_loop'].proc.pid, signal.SIGKILL)
    assert g.exit_codes['recorder'] == 0 and g.exit_codes['plant'] == 0
    info = read_info(path)
    assert not info.truncated
    assert info.counts['/lvdt'] > 100
    assert 'ehcascade_ros/counts' in info.metadata
    # everything received up to the stop: lockstep, so each sample follows the answer to the one
    # before; the answers recorded are those to the first m samples (in order, none missing) and
    # the samples end 0 to 2 past them: usually the last sample (its answer never came: the loop
    # was dead), possibly one more whose answer reached the plant but not the recorder (a writer
    # killed between the two deliveries), or none: the last answer reached the plant, and the
    # stop's SIGINT came before the plant had taken it and published the next sample (seen once
    # on a loaded machine: 737 samples, 737 answers). Re-sent samples repeat a stamp: counted once.
    lvdt = sorted({stamp_of(r.data) for r in read_messages(path, topics={'/lvdt'})})
    current = [stamp_of(r.data) for r in read_messages(path, topics={'/servovalve_current'})]
    m = len(current)
    assert m >= 100 and current == lvdt[:m], (m, len(lvdt))
    assert len(lvdt) - m <= 2, (len(lvdt), m)      # (and >= 0: current == lvdt[:m])


def _readable_lvdt(path):
    """A function giving the /lvdt records readable in ``path`` while it is being written (its
    complete chunks); it reads the file at most every 0.2 s (a spin condition is asked every
    50 ms)."""
    import warnings
    last = {'t': -1.0, 'n': 0}

    def count() -> int:
        if time.monotonic() - last['t'] >= 0.2 and path.exists():
            with warnings.catch_warnings():
                warnings.simplefilter('ignore', TruncatedRecording)
                try:
                    last['n'] = sum(1 for _ in read_messages(path, topics={'/lvdt'}))
                except RecordingError:          # not even the header written yet
                    last['n'] = 0
            last['t'] = time.monotonic()
        return last['n']
    return count


def test_a_killed_recorder_leaves_a_file_readable_up_to_its_last_chunk(tmp_path):
    files = _files(tmp_path, duration=30.0)
    path = tmp_path / 'killed.mcap'
    with Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', record=path,
               collect=False, node_args={'recorder': ['-p', 'flush_period:=0.2']}) as g:
        g.start()
        # the event itself: the file, read as it is written, holds flushed chunks with more
        # than 200 samples (a file size alone can be the metadata)
        readable = _readable_lvdt(path)
        assert g.spin_until(lambda: readable() > 200, 60)
        os.killpg(g.procs['recorder'].proc.pid, signal.SIGKILL)
    with pytest.warns(TruncatedRecording, match='killed.mcap'):
        recs = sum(1 for r in read_messages(path) if r.topic == '/lvdt')
    assert recs > 100


def test_a_plant_waiting_for_the_recorder_and_the_recorder_say_what_they_wait_for(tmp_path):
    """Real time, the plant waiting for the recorder, no loops: nobody publishes the current the
    recorder awaits, so it never gets ready and the plant never takes sample 0. Each says so in
    its log (the recorder naming the topic) instead of waiting in silence, and both stop
    cleanly on SIGINT; the file holds no sample."""
    extra = ('plant:\n  ros__parameters:\n    mode: realtime\n    startup_timeout: 1.0\n'
             '/**:\n  ros__parameters:\n    use_sim_time: false\n')
    path = tmp_path / 'waiting.mcap'
    with Graph(_files(tmp_path, extra=extra), install_dir=INSTALL, log_dir=tmp_path / 'logs',
               record=path, nodes=('plant',), collect=False) as g:
        g.start()
        plant, recorder = g.procs['plant'].log, g.procs['recorder'].log
        assert g.spin_until(lambda: 'waiting for the recorder active' in plant()
                            and 'a publisher of /servovalve_current' in recorder(), 30), \
            (plant()[-600:], recorder()[-600:])
        assert 'ready: every awaited topic' not in recorder()
    assert all(c == 0 for c in g.exit_codes.values()), (g.exit_codes, g.logs)
    assert sum(1 for r in read_messages(path) if r.topic == '/lvdt') == 0


@contextlib.contextmanager
def _own_node(name: str, **kwargs):
    """This test's own node (rclpy already initialised), spun in a thread by an executor of its
    own, which runs coroutine callbacks (the events executor does not)."""
    import threading
    import rclpy
    import rclpy.executors
    node = rclpy.create_node(name, **kwargs)
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    threading.Thread(target=executor.spin, daemon=True).start()
    try:
        yield node
    finally:
        executor.shutdown()
        node.destroy_node()


def _serve_first_unanswered(node, srv_type, name: str, answer) -> list:
    """A service on ``node`` that never answers its first request (as when Fast DDS drops the
    response) and answers the next ones with ``answer(response)``; returns the times of the
    requests, as they come. (Reentrant: the next request runs while the first one waits.)"""
    from rclpy.callback_groups import ReentrantCallbackGroup
    from rclpy.task import Future
    asked = []

    async def callback(request, response):
        asked.append(time.monotonic())
        if len(asked) == 1:
            await Future()                     # never done
        return answer(response)
    node.create_service(srv_type, name, callback, callback_group=ReentrantCallbackGroup())
    return asked


def test_a_parameter_request_left_unanswered_is_sent_again(tmp_path, ws_env):
    """A node that never answers the recorder's first list_parameters request, as when Fast DDS
    drops the response (its client reader not matched yet): the recorder asks again, gets
    ready, and the file holds that node's parameters. The node is this test's own, named
    /reference, publishing /reference (the one topic the recorder is told to wait for)."""
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, ListParameters
    from ehcascade_ros.core import topics
    from ehcascade_ros.nodes.wiring import publisher
    from helpers import Watch, finish
    path = tmp_path / 'resent.mcap'

    def names(response):
        response.result.names = ['amplitude']
        return response

    def values(request, response):
        response.values = [ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                          double_value=0.01)]
        return response

    with Watch(ws_env, 'resend_test') as w, \
            _own_node('reference', start_parameter_services=False) as fake:
        publisher(fake, topics.REFERENCE)
        asked = _serve_first_unanswered(fake, ListParameters, '/reference/list_parameters', names)
        fake.create_service(GetParameters, '/reference/get_parameters', values)
        proc = subprocess.Popen(
            [find_executable(ws_env, 'recorder'), '--ros-args', '-p', f'output:={path}',
             '-p', "wait_for_topics:=['/reference']"], env=ws_env, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, start_new_session=True)
        diag = w.col.diagnostics
        try:
            assert w.spin_until(lambda: int(diag.get('recorder', {}).get(
                'parameter_requests_resent', 0)) >= 1 and len(asked) >= 2, 30, proc), \
                (asked, diag.get('recorder'))
        finally:
            os.killpg(proc.pid, signal.SIGINT)
            out = finish(proc)
    assert proc.returncode == 0, out
    assert 'ready: every awaited topic has a publisher, the parameters are recorded' in out, out
    recorded = read_info(path).metadata['ehcascade_ros/parameters/reference']
    assert {k: json.loads(v) for k, v in recorded.items()} == {'amplitude': 0.01}, recorded


def test_a_plant_asks_the_recorders_state_again_when_unanswered(tmp_path, ws_env):
    """A real-time plant that waits for the recorder asks /recorder/get_state until it hears
    'active'; a request left unanswered (a response Fast DDS dropped) is asked again, and the
    plant's cycle starts. The recorder is this test's own node: its first get_state request is
    never answered, the next ones say active; it publishes /recorder/transition_event (whose
    publisher the plant watches once the recorder is active)."""
    from lifecycle_msgs.msg import State
    from lifecycle_msgs.srv import GetState
    from ehcascade_ros.core import topics
    from ehcascade_ros.nodes.wiring import publisher
    from helpers import Watch, finish

    def active(response):
        response.current_state = State(id=State.PRIMARY_STATE_ACTIVE, label='active')
        return response

    with Watch(ws_env, 'reask_test') as w, _own_node('recorder') as fake:
        publisher(fake, topics.RECORDER_TRANSITIONS)
        asked = _serve_first_unanswered(fake, GetState, '/recorder/get_state', active)
        proc = subprocess.Popen(
            [find_executable(ws_env, 'plant')] + ros_args(_files(tmp_path)) +
            ['-p', 'mode:=realtime', '-p', 'use_sim_time:=false', '-p', 'wait_for_recorder:=true',
             '-p', 'interlocks:=false'], env=ws_env, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, start_new_session=True)
        try:
            assert w.spin_until(lambda: w.col.plant_samples() > 0, 30, proc), asked
        finally:
            os.killpg(proc.pid, signal.SIGINT)
            out = finish(proc)
    assert len(asked) >= 2, asked
    assert proc.returncode == 0, out


def test_realtime_gaps_are_reported_in_the_file_and_on_diagnostics(tmp_path):
    """Real time: the force loop dies, the plant keeps its clock, the samples go unanswered; the
    recorder counts them and says so in the file.

    Interlocks off: this test is about what the recording says of unanswered samples, and the
    staleness interlock (20 periods, 10 ms) can trip on the separate graph's jitter on two shared
    cores before the kill (seen: a trip at sample 46, the plant ending 0.5 s later, before the
    kill, with the chain still answering). With them off the plant keeps its clock for the whole
    3 s, and the force loop dies once the plant's /diagnostics report 1 s of samples done: the
    other 4000 samples go unanswered. (The plant's writers are slower until the dead reader's
    lease ends, 5 s with config/dds/fastdds.xml: 60 s is ample for the rest.)"""
    extra = 'plant:\n  ros__parameters:\n    mode: realtime\n    duration: 3.0\n' \
            '    interlocks: false\n/**:\n  ros__parameters:\n    use_sim_time: false\n'
    files = _files(tmp_path, extra=extra)
    path = tmp_path / 'rt.mcap'
    wall_before = time.time_ns()
    with Graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', record=path,
               collect=False) as g:
        g.start()
        assert g.spin_until(lambda: g.collector.plant_samples() >= 2000, 60)   # 1 s in
        assert not g.collector.completed
        os.killpg(g.procs['force_loop'].proc.pid, signal.SIGKILL)
        assert g.spin_until(lambda: g.collector.completed, 60, stop_on_death=False)
        diag = g.collector.diagnostics
        # the recorder's /diagnostics (once a second, and at the completion it has heard)
        assert g.spin_until(lambda: int(diag.get('recorder', {}).get('unanswered_samples', 0))
                            > 100, 10, stop_on_death=False), diag.get('recorder')
    wall_after = time.time_ns()
    info = read_info(path)
    gaps = json.loads(info.metadata['ehcascade_ros/gaps']['unanswered_samples'])
    assert gaps > 100                                                # and in the file
    from ehcascade_ros.recording.run import load_run
    run = load_run(path)
    assert int(run.diagnostics['plant']['late_commands']) > 100
    _assert_one_time_base(path, wall_before, wall_after)     # the wall clock, for every record


PER_SAMPLE_TOPICS = ('/lvdt', '/pressure/bottom', '/pressure/top', '/desired_force',
                     '/servovalve_current', '/force_loop/state', '/position_loop/state',
                     '/plant/truth', '/plant/valve_command')


@pytest.mark.parametrize('delay,controller', [(0, 'robust'), (2, 'robust'),
                                              (0, 'adaptive_robust')])
def test_rig_records_every_sample_as_the_runner_computes_it(tmp_path, ws_env, delay, controller):
    """The composed rig with --record, lockstep: every sample in the file once, decoded with an
    independent decoder equal to the in-process runner's bit for bit (position, pressures,
    reference from its blocks, desired force, current, sliding surface), the file's counts are
    what the publishing process says it published, and the nodes' final /diagnostics (answers to
    /scenario_complete) are in it; adaptive_robust's estimates in the state topics equal the
    runner's too. Then: an existing file is refused before the run starts."""
    extra = 'recorder:\n  ros__parameters:\n    metrics_start: 0.0\n' + (
        f'/**:\n  ros__parameters:\n    command_delay: {delay}\n' if delay else '')
    files = _files(tmp_path, 'cv_friction', controller, duration=0.2, extra=extra)
    params = sum((['--params-file', str(f)] for f in files), [])
    out = tmp_path / 'rig.mcap'
    args = [find_executable(ws_env, 'rig'), '--record', str(out), '--ros-args'] + params
    p = subprocess.run(args, env=ws_env, capture_output=True, text=True, timeout=120,
                       start_new_session=True)
    assert p.returncode == 0, p.stderr
    info = read_info(out)
    from ehcascade_ros.recording.run import load_run
    run = load_run(out)
    diag = run.diagnostics
    assert {'plant', 'reference', 'position_loop', 'force_loop', 'rig_publisher'} <= set(diag), diag
    assert int(diag['plant']['sample']) == 400 and int(diag['plant']['cycles']) == 400
    for topic in PER_SAMPLE_TOPICS + ('/reference', '/clock'):
        assert info.counts[topic] == int(diag['rig_publisher'][f'published {topic}']), topic
    assert info.counts['/lvdt'] == 400 and info.counts['/reference'] == 400 // 20
    ref = run_scenario(Scenario.from_files(files))
    dec = _independent_decoder(out)
    got = _by_stamp(out, list(PER_SAMPLE_TOPICS))
    x = [dec('/lvdt', b).position[0] for b in got['/lvdt'].values()]
    pb = [dec('/pressure/bottom', b).fluid_pressure for b in got['/pressure/bottom'].values()]
    i = [dec('/servovalve_current', b).effort[0] for b in got['/servovalve_current'].values()]
    fpd = [dec('/desired_force', b).vector.x for b in got['/desired_force'].values()]
    S = [dec('/force_loop/state', b).position[0] for b in got['/force_loop/state'].values()]
    truth = [dec('/plant/truth', b) for b in got['/plant/truth'].values()]
    valve = [dec('/plant/valve_command', b).effort[0] for b in got['/plant/valve_command'].values()]
    fstate = [dec('/force_loop/state', b) for b in got['/force_loop/state'].values()]
    pstate = [dec('/position_loop/state', b) for b in got['/position_loop/state'].values()]
    g_scale = [m.position[list(m.name).index('valve_gain_scale')] for m in fstate]
    f_scale = [m.position[list(m.name).index('friction_scale')] for m in pstate]
    for name, mine, theirs in (('x', x, ref.series['x_meas']), ('current', i, ref.series['current']),
                               ('F_pd', fpd, ref.series['F_pd']), ('S', S, ref.series['S']),
                               ('p_b', np.array(pb) - 101325.0, ref.series['p_b']),
                               ('valve_gain_scale', g_scale, ref.series['valve_gain_scale']),
                               ('friction_scale', f_scale, ref.series['friction_scale']),
                               ('x_true', [m.position[0] for m in truth], ref.series['x']),
                               ('v_true', [m.velocity[0] for m in truth], ref.series['v']),
                               ('valve_command', valve, ref.series['valve'])):
        assert np.array_equal(np.array(mine), theirs), name
    if controller == 'adaptive_robust':       # the estimates moved (the comparison can fail)
        assert np.ptp(g_scale) > 0.0 and np.ptp(f_scale) > 0.0
    assert np.array_equal(run.series['x_d'], ref.series['x_d'])       # from the blocks
    _assert_one_time_base(out, 0, int(0.2e9))
    p = subprocess.run(args, env=ws_env, capture_output=True, text=True, timeout=120,
                       start_new_session=True)
    assert p.returncode == 1 and 'exists' in p.stderr          # refused before the run starts


@pytest.mark.parametrize('controller', ['robust', 'nominal', 'pidf', 'adaptive_robust'])
def test_regress_reproduces_every_controllers_recording_exactly(tmp_path, ws_env, controller):
    """Each controller's recording (the composed rig, lockstep, command delay 1, measured sensors,
    designed gains) regresses to the recorded current bit for bit on every sample, through the
    same update of the control cycle the rig ran; the comparison can fail: a changed gain of the
    loop that drives the valve differs."""
    from ehcascade_ros.recording.run import load_run
    from ehcascade_ros.tools.regress import parse_overrides, regress
    extra = '/**:\n  ros__parameters:\n    command_delay: 1\n'
    files = _files(tmp_path, 'cv_friction', controller, duration=0.3, extra=extra)
    out = tmp_path / 'rig.mcap'
    args = [find_executable(ws_env, 'rig'), '--record', str(out), '--ros-args'] + sum(
        (['--params-file', str(f)] for f in files), [])
    p = subprocess.run(args, env=ws_env, capture_output=True, text=True, timeout=120,
                       start_new_session=True)
    assert p.returncode == 0, p.stderr
    run = load_run(out)
    res = regress(run).summary()
    # the last sample's reference d periods ahead is not recorded: compared up to it
    assert res['current_identical'] and res['samples_compared'] == 600 - 1, res
    change = {'pidf': 'position_loop.pidf_P=20.0', 'nominal': 'force_loop.k_o=500.0'}.get(
        controller, 'force_loop.phi=2000.0')
    assert not regress(run, parse_overrides([change])).summary()['current_identical']


def _demo_kinds():
    """Each (gain set, controller) of make demo's runs, with the first run that has it."""
    from ehcascade_ros.tools.demo import demo_runs
    kinds = {}
    for run in demo_runs(CONFIG):
        gains = next(Path(f).stem for f in run['files'] if Path(f).parent.name == 'gains')
        kinds.setdefault((gains, run['controller']), run)
    return kinds


@pytest.mark.parametrize('kind', sorted(_demo_kinds()), ids='-'.join)
def test_regress_reproduces_each_kind_of_make_demo_recording(tmp_path, kind):
    """A recording of each gain set x controller make demo runs (its own files, the separate
    graph, 0.3 s) regresses to the recorded current exactly on every sample: the separate loops
    split the cycle's update in two nodes, regress runs it whole (make demo checks each of its
    recordings so too)."""
    from ehcascade_ros.recording.run import load_run
    from ehcascade_ros.tools.regress import regress
    run = _demo_kinds()[kind]
    short = tmp_path / 'short.yaml'
    short.write_text('plant:\n  ros__parameters:\n    duration: 0.3\n')
    path = tmp_path / 'demo_kind.mcap'
    g = run_graph(run['files'] + [short], install_dir=INSTALL, log_dir=tmp_path / 'logs',
                  timeout=180, record=path, collect=False)
    assert g.completed and all(c == 0 for c in g.exit_codes.values()), g.logs
    res = regress(load_run(path)).summary()
    assert res['current_identical'] and res['samples_compared'] >= 600 - 1, res


@pytest.mark.parametrize('controller', ['adaptive_robust', 'pidf'])
def test_the_rig_and_the_separate_graph_record_the_same_state_values(tmp_path, ws_env, controller):
    """Lockstep, d = 2 (the loops predict): the composed rig's recording (its rows, published by
    rig_io from the row's field list) and the separate graph's (each loop node publishing its
    own state) hold, sample for sample, the same value of every named field of
    /position_loop/state and /force_loop/state, and the same current, decoded independently.
    Two fields swapped in the row's list (x_pred and v_pred, tried) make this fail."""
    extra = '/**:\n  ros__parameters:\n    command_delay: 2\n'
    files = _files(tmp_path, 'cv_friction', controller, duration=0.1, extra=extra)
    params = sum((['--params-file', str(f)] for f in files), [])
    rig = tmp_path / 'rig.mcap'
    p = subprocess.run([find_executable(ws_env, 'rig'), '--record', str(rig), '--ros-args']
                       + params, env=ws_env, capture_output=True, text=True, timeout=120,
                       start_new_session=True)
    assert p.returncode == 0, p.stderr
    graph = tmp_path / 'graph.mcap'
    run_graph(files, install_dir=INSTALL, log_dir=tmp_path / 'logs', record=graph, timeout=120)
    topics = ['/position_loop/state', '/servovalve_current'] + (
        ['/force_loop/state'] if controller != 'pidf' else [])
    a, b = _by_stamp(rig, topics), _by_stamp(graph, topics)
    da, db = _independent_decoder(rig), _independent_decoder(graph)
    for topic in topics:
        assert len(a[topic]) == len(b[topic]) == 200, (topic, len(a[topic]), len(b[topic]))
        assert list(a[topic]) == list(b[topic]), topic          # the same stamps
        for stamp in a[topic]:
            ma, mb = da(topic, a[topic][stamp]), db(topic, b[topic][stamp])
            assert list(ma.name) == list(mb.name), topic
            va = list(ma.position) + list(ma.effort)
            vb = list(mb.position) + list(mb.effort)
            assert np.array_equal(va, vb, equal_nan=True), (topic, stamp, list(ma.name), va, vb)
