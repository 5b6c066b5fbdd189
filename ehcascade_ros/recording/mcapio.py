"""MCAP files in the ROS 2 profile rosbag2's MCAP storage writes, and reading them back robustly.

Writing (:class:`RunWriter`): header profile ``ros2``; one schema per type (name
``pkg/msg/Type``, encoding ``ros2msg``, the full definition from :mod:`.msgdefs`); one channel per
topic (message encoding ``cdr``, metadata ``offered_qos_profiles`` in the Jazzy YAML form and
``topic_type_hash``); messages carry the CDR bytes as received; chunked and compressed (zstd by
default), with message indexes, statistics and the summary section; a ``rosbag2`` metadata record
with the bag metadata YAML at the end, as rosbag2 writes it, so ``ros2 bag info`` shows the topics.

Reading (:func:`read_messages`): the summary when the file is complete; a linear scan when it is
not (a run cut short, a crashed recorder): every complete chunk is returned and a warning says where
the file ends. A missing, empty or foreign file raises :class:`RecordingError` naming the file.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import struct
import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import yaml
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer

from . import msgdefs

MAGIC = b'\x89MCAP0\r\n'
#: a Message record: opcode, record length, channel id, sequence, log time, publish time, data
_MESSAGE_HEAD = struct.Struct('<BQHIQQ')
_MESSAGE_OPCODE = 0x05
_FAST_MCAP = importlib.metadata.version('mcap') == '1.6.0'
INFINITE = dict(sec=9223372036, nsec=854775807)


try:
    from zstandard import ZstdError as _ZstdError
except ImportError:                      # pragma: no cover - mcap's zstd support is installed
    _ZstdError = McapError
#: what a damaged file makes the readers raise (found by fuzzing, test_fuzz_files.py): mcap's
#: own errors (a record length past the limit, a cut record), struct and decoding errors of
#: garbled records, zstd's on a garbled chunk, a lookup of a garbled id, an allocation for a
#: garbled length, a seek to a garbled offset; lz4's errors are RuntimeErrors
_DAMAGE = (McapError, struct.error, ValueError, AssertionError, KeyError, IndexError, EOFError,
           OverflowError, MemoryError, RuntimeError, OSError, _ZstdError)


class SummaryCrcError(ValueError):
    """The summary section does not match the footer's CRC."""


def _check_summary_crc(fh) -> None:
    """The footer's summary_crc against the bytes it covers (the summary section up to the footer's
    summary_offset_start field, MCAP's rule; 0: not computed). mcap's reader does not check it: a
    garbled channel record there read as a channel of another topic."""
    fh.seek(0, os.SEEK_END)
    size = fh.tell()
    if size < 8 + 29 + 8:
        return
    fh.seek(size - 8 - 29)
    footer = fh.read(29)
    if footer[0] != 0x02:
        return
    summary_start, = struct.unpack_from('<Q', footer, 9)
    crc, = struct.unpack_from('<I', footer, 25)
    end = size - 8 - 4
    if crc == 0 or summary_start == 0 or not 8 <= summary_start < end:
        return
    fh.seek(summary_start)
    if zlib.crc32(fh.read(end - summary_start)) != crc:
        raise SummaryCrcError('the summary section does not match its CRC')


def _what(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0][:160] if str(exc).strip() else ''
    return f'{type(exc).__name__}: {text}' if text else type(exc).__name__


class RecordingError(RuntimeError):
    """A recording that cannot be read or written; the message names the file."""


class TruncatedRecording(UserWarning):
    """A recording that ends before its summary: read up to the last complete chunk."""


def qos_yaml(profiles: list[dict]) -> str:
    """offered_qos_profiles in rosbag2's Jazzy (metadata version 9) form: policies as strings."""
    out = []
    for p in profiles:
        out.append(dict(history=p.get('history', 'unknown'), depth=int(p.get('depth', 0)),
                        reliability=p.get('reliability', 'reliable'),
                        durability=p.get('durability', 'volatile'), deadline=dict(INFINITE),
                        lifespan=dict(INFINITE), liveliness=p.get('liveliness', 'automatic'),
                        liveliness_lease_duration=dict(INFINITE),
                        avoid_ros_namespace_conventions=False))
    return yaml.safe_dump(out, sort_keys=False, default_flow_style=False).rstrip('\n')


def stamp_of(data: bytes) -> int:
    """Stamp [ns] of a CDR message whose first field is a Header or Time (bytes 4..12)."""
    endian = '<' if data[1] == 1 else '>'
    sec, nsec = struct.unpack_from(endian + 'iI', data, 4)
    return sec * 1_000_000_000 + nsec


@dataclass
class _Channel:
    id: int
    topic: str
    type: str
    stamped: bool
    qos: list = field(default_factory=list)
    at_stamp: bool = False      # log_time = its stamp (of the run's clock), else the time given
    count: int = 0


class _MessageIndex(MessageIndex):
    """The same record, written with one pack instead of two per entry."""

    def write(self, stream) -> None:
        n = len(self.records)
        stream.start_record(0x07)          # MESSAGE_INDEX
        stream.write(struct.pack(f'<HI{2 * n}Q', self.channel_id, 16 * n,
                                 *[v for entry in self.records for v in entry]))
        stream.finish_record()


class RunWriter:
    """Writes one run. Open it before the run starts: an unwritable path fails here, not later."""

    def __init__(self, path: str | os.PathLike, *, chunk_size: int = 512 * 1024,
                 compression: str = 'zstd', overwrite: bool = False, library: str = 'ehcascade_ros'):
        self.path = Path(path)
        mode = 'wb' if overwrite else 'xb'
        try:
            if self.path.parent and not self.path.parent.exists():
                self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.path, mode)
        except FileExistsError:
            raise RecordingError(f'recording {self.path}: the file exists (set overwrite to replace '
                                 f'it)') from None
        except OSError as exc:
            raise RecordingError(f'recording {self.path}: cannot write: {exc.strerror}') from None
        comp = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE}[compression]
        self._w = Writer(self._fh, chunk_size=chunk_size, compression=comp)
        self._w.start(profile='ros2', library=library)
        self._schemas: dict[str, int] = {}
        self.channels: dict[str, _Channel] = {}
        self.first_ns = None
        self.last_ns = None
        self.closed = False

    def add_channel(self, topic: str, type_name: str, qos_profiles: list[dict], *,
                    run_clock_stamps: bool = False) -> None:
        """A channel for ``topic``. ``run_clock_stamps``: its messages are stamped by the run's
        clock (the samples: simulated time in lockstep, the wall clock in real time), and are
        logged at their stamp; any other message is logged at the time :meth:`write` is given."""
        if topic in self.channels:
            return
        if type_name not in self._schemas:
            try:
                text = msgdefs.definition(type_name)
            except msgdefs.DefinitionNotFound:
                text = ''
            self._schemas[type_name] = self._w.register_schema(
                name=type_name, encoding='ros2msg' if text else 'unknown', data=text.encode())
        cid = self._w.register_channel(
            topic=topic, message_encoding='cdr', schema_id=self._schemas[type_name],
            metadata={'offered_qos_profiles': qos_yaml(qos_profiles),
                      'topic_type_hash': msgdefs.type_hash(type_name)})
        stamped = msgdefs.stamp_first(type_name) if self._schemas[type_name] else False
        self.channels[topic] = _Channel(cid, topic, type_name, stamped,
                                        yaml.safe_load(qos_yaml(qos_profiles)) or [],
                                        at_stamp=stamped and run_clock_stamps)

    def write(self, topic: str, data: bytes, now_ns: int) -> int:
        """Write one message; log_time = publish_time = its header stamp on a channel of the run's
        clock stamps, else ``now_ns`` (the recorder's clock, in the run's clock domain: a /rosout
        record is stamped by the wall clock in lockstep too). Returns the time used. A failing
        disk raises RecordingError."""
        ch = self.channels[topic]
        t = stamp_of(data) if ch.at_stamp else now_ns
        try:
            self._add_message(ch.id, t, data, ch.count)
        except OSError as exc:
            raise RecordingError(f'recording {self.path}: write failed: {exc.strerror}') from None
        ch.count += 1
        self.first_ns = t if self.first_ns is None else min(self.first_ns, t)
        self.last_ns = t if self.last_ns is None else max(self.last_ns, t)
        return t

    def _add_message(self, channel_id: int, t: int, data: bytes, sequence: int) -> None:
        """``Writer.add_message`` with the same effect on the file, at a fifth of its cost
        (measured: 32 µs a message, the composed rig's largest cost at 2 kHz, for its Message
        object, statistics and a RecordBuilder's six packs and seeks; here one pack). It uses the
        writer's internals of mcap 1.6.0 (pinned in requirements.txt), with the library's own
        add_message as the fallback for any other version or an unchunked file; the recording
        tests read every file back with mcap's reader and an independent decoder."""
        w = self._w
        cb = getattr(w, '_Writer__chunk_builder', None)
        stats = getattr(w, '_Writer__statistics', None)
        if cb is None or stats is None or not _FAST_MCAP:
            w.add_message(channel_id=channel_id, log_time=t, data=data, publish_time=t,
                          sequence=sequence)
            return
        if stats.message_count == 0 or t < stats.message_start_time:
            stats.message_start_time = t
        if t > stats.message_end_time:
            stats.message_end_time = t
        stats.channel_message_counts[channel_id] += 1
        stats.message_count += 1
        if cb.num_messages == 0 or t < cb.message_start_time:
            cb.message_start_time = t
        if t > cb.message_end_time:
            cb.message_end_time = t
        index = cb.message_indices.get(channel_id)
        if index is None:
            index = cb.message_indices[channel_id] = _MessageIndex(channel_id=channel_id,
                                                                   records=[])
        buf = cb.record_writer._buffer
        index.records.append((t, buf.tell()))
        cb.num_messages += 1
        buf.write(_MESSAGE_HEAD.pack(_MESSAGE_OPCODE, 22 + len(data), channel_id, sequence, t, t))
        buf.write(data)
        w._Writer__maybe_finalize_chunk()

    def write_stamped(self, topic: str, data: bytes, stamp_ns: int) -> None:
        """:meth:`write` for a caller that knows the message's stamp (the composed rig)."""
        ch = self.channels[topic]
        try:
            self._add_message(ch.id, stamp_ns, data, ch.count)
        except OSError as exc:
            raise RecordingError(f'recording {self.path}: write failed: {exc.strerror}') from None
        ch.count += 1
        if self.first_ns is None or stamp_ns < self.first_ns:
            self.first_ns = stamp_ns
        if self.last_ns is None or stamp_ns > self.last_ns:
            self.last_ns = stamp_ns

    def add_metadata(self, name: str, values: dict) -> None:
        """A metadata record; every value JSON-encoded (so types survive: 5.0 stays a double), and
        a checksum of the record (MCAP gives metadata none: a garbled value would read as
        another value)."""
        encoded = {str(k): json.dumps(v) for k, v in values.items()}
        encoded[METADATA_CRC] = _metadata_crc(name, encoded)
        try:
            self._w.add_metadata(name, encoded)
        except OSError as exc:
            raise RecordingError(f'recording {self.path}: write failed: {exc.strerror}') from None

    def flush(self) -> None:
        """Close the current chunk and push it to the OS, so a crash loses at most what came since."""
        try:
            self._w.flush()
        except OSError as exc:
            raise RecordingError(f'recording {self.path}: write failed: {exc.strerror}') from None

    def counts(self) -> dict[str, int]:
        return {c.topic: c.count for c in self.channels.values()}

    def close(self) -> None:
        """Write the summary and close. After a write failure the file is closed as it is (readable
        up to its last complete chunk); the RecordingError says so."""
        if self.closed:
            return
        self.closed = True
        try:
            self._w.add_metadata('rosbag2', {'serialized_metadata': self._bag_metadata()})
            self._w.finish()
        except OSError as exc:
            raise RecordingError(f'recording {self.path}: could not finish the file: '
                                 f'{exc.strerror}') from None
        finally:
            try:
                self._fh.close()
            except OSError:
                pass

    def _bag_metadata(self) -> str:
        start = self.first_ns or 0
        dur = (self.last_ns - start) if self.last_ns is not None else 0
        total = sum(c.count for c in self.channels.values())
        topics = []
        for c in self.channels.values():
            topics.append(dict(topic_metadata=dict(
                name=c.topic, type=c.type, serialization_format='cdr',
                offered_qos_profiles=c.qos,
                type_description_hash=msgdefs.type_hash(c.type)), message_count=c.count))
        doc = dict(version=9, storage_identifier='mcap', duration=dict(nanoseconds=dur),
                   starting_time=dict(nanoseconds_since_epoch=start), message_count=total,
                   topics_with_message_count=topics, compression_format='', compression_mode='',
                   relative_file_paths=[self.path.name],
                   files=[dict(path=self.path.name, starting_time=dict(
                       nanoseconds_since_epoch=start), duration=dict(nanoseconds=dur),
                       message_count=total)],
                   custom_data={}, ros_distro='jazzy')
        return yaml.safe_dump(doc, sort_keys=False)


# --- reading -------------------------------------------------------------------------------------

@dataclass
class Recorded:
    topic: str
    type: str
    log_time: int
    data: bytes


#: the key of the checksum a metadata record written by RunWriter carries (left out on reading)
METADATA_CRC = 'crc32'


def _metadata_crc(name: str, values: dict[str, str]) -> str:
    """CRC-32 of a metadata record's name and its values but the checksum, as 8 hex digits."""
    body = '\n'.join([name] + [f'{k}={values[k]}' for k in sorted(values) if k != METADATA_CRC])
    return f'{zlib.crc32(body.encode()):08x}'


def _keep_metadata(info: 'RunInfo', out: dict, name: str, values: dict[str, str]) -> None:
    """A metadata record read: kept in ``out`` without its checksum, or, when the checksum does
    not match, left out with a warning naming the file and the record (a record without one,
    written by another tool, is kept as it is)."""
    values = dict(values)
    crc = values.pop(METADATA_CRC, None)
    if crc is not None and crc != _metadata_crc(name, values):
        warnings.warn(TruncatedRecording(
            f'{info.path}: its metadata record {name!r} is damaged (its checksum does not match); '
            f'left out'), stacklevel=3)
        return
    out[name] = values


@dataclass
class RunInfo:
    """What a recording holds, besides its messages."""
    path: Path
    truncated: bool = False
    topics: dict[str, str] = field(default_factory=dict)      # topic -> type
    counts: dict[str, int] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    qos: dict[str, str] = field(default_factory=dict)


def _check_file(path: Path) -> None:
    if not path.exists():
        raise RecordingError(f'{path}: no such file')
    if path.is_dir():
        raise RecordingError(f'{path}: is a directory; give the .mcap file')
    if path.stat().st_size == 0:
        raise RecordingError(f'{path}: the file is empty')
    with open(path, 'rb') as fh:
        if fh.read(len(MAGIC)) != MAGIC:
            raise RecordingError(f'{path}: not an MCAP file (no MCAP magic at the start)')


def read_messages(path: str | os.PathLike, info: RunInfo | None = None,
                  topics: set[str] | None = None) -> Iterator[Recorded]:
    """All messages of a recording in file order (the recorder writes them in time order). Falls
    back to a linear scan for a truncated file and warns (TruncatedRecording) where it stops. Fills
    ``info`` as it reads (topics, counts, metadata)."""
    path = Path(path)
    _check_file(path)
    info = info if info is not None else RunInfo(path)
    info.path = path
    complete = False
    summary_error = None
    try:
        with open(path, 'rb') as fh:
            reader = make_reader(fh, validate_crcs=True)
            summary = reader.get_summary()
            if summary is not None:
                _check_summary_crc(fh)
                _fill_info(info, summary, reader)
                complete = True
    except _DAMAGE as exc:
        summary_error = exc
    n = 0
    if complete:
        # a complete file: its summary said what it holds; the messages are streamed (mcap's
        # seeking reader keeps what it read: 0.5 GB for a 60 s log, the stream reader 18 MB)
        with open(path, 'rb') as fh:
            try:
                # CRCs checked: a chunk garbled inside still decompresses, into garbage
                for schema, channel, message in NonSeekingReader(
                        fh, validate_crcs=True).iter_messages(log_time_order=False):
                    n += 1
                    if topics and channel.topic not in topics:
                        continue
                    yield Recorded(channel.topic, schema.name if schema else '',
                                   message.log_time, message.data)
            except _DAMAGE as exc:
                # a damaged record inside a file that was closed properly: what came before it
                # is good (each chunk is checked as a whole), the rest cannot be read
                info.truncated = True
                warnings.warn(TruncatedRecording(
                    f'{path}: the recording is damaged after its first {n} messages '
                    f'({_what(exc)}); read those only'), stacklevel=2)
        return
    # the summary is missing or unreadable: scan from the start, up to where the file ends
    info.truncated = True
    with open(path, 'rb') as fh:
        reader = NonSeekingReader(fh, validate_crcs=True)
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                info.topics.setdefault(channel.topic, schema.name if schema else '')
                info.qos.setdefault(channel.topic, channel.metadata.get('offered_qos_profiles', ''))
                if topics and channel.topic not in topics:
                    continue
                info.counts[channel.topic] = info.counts.get(channel.topic, 0) + 1
                n += 1
                yield Recorded(channel.topic, schema.name if schema else '', message.log_time,
                               message.data)
        except _DAMAGE as exc:
            warnings.warn(TruncatedRecording(
                f'{path}: the recording ends early or is damaged ({_what(exc)}); read {n} '
                f'messages up to the last complete chunk'), stacklevel=2)
            return
        if summary_error is not None:
            warnings.warn(TruncatedRecording(
                f'{path}: its summary cannot be read ({_what(summary_error)}); read {n} '
                f'messages by scanning the file'), stacklevel=2)
        else:
            warnings.warn(TruncatedRecording(f'{path}: the recording has no summary (not '
                                             f'closed); read {n} messages'), stacklevel=2)


def _fill_info(info: RunInfo, summary, reader) -> None:
    for cid, ch in summary.channels.items():
        sch = summary.schemas.get(ch.schema_id)
        info.topics[ch.topic] = sch.name if sch else ''
        info.qos[ch.topic] = ch.metadata.get('offered_qos_profiles', '')
        if summary.statistics is not None:
            info.counts[ch.topic] = summary.statistics.channel_message_counts.get(cid, 0)
    for md in reader.iter_metadata():
        _keep_metadata(info, info.metadata, md.name, md.metadata)


def read_info(path: str | os.PathLike) -> RunInfo:
    """Topics, counts and metadata of a recording (scans it if truncated)."""
    info = RunInfo(Path(path))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always', TruncatedRecording)   # ours only: not a third party's
        it = read_messages(path, info)
        try:
            first = next(it)
        except StopIteration:
            first = None
        if info.truncated and first is not None:
            for _ in it:
                pass
        elif first is not None:
            it.close()
    for w in caught:
        warnings.warn(w.message, stacklevel=2)
    if info.truncated and not info.metadata:
        info.metadata = _scan_metadata(info)
    return info


def _scan_metadata(info: RunInfo) -> dict:
    from mcap.records import Metadata
    from mcap.stream_reader import StreamReader
    out: dict = {}
    with open(info.path, 'rb') as fh:
        try:
            for rec in StreamReader(fh).records:
                if isinstance(rec, Metadata):
                    _keep_metadata(info, out, rec.name, rec.metadata)
        except _DAMAGE:
            pass
    return out


def metadata_json(md: dict[str, str]) -> dict:
    """Values of a metadata record written by :meth:`RunWriter.add_metadata` (JSON-encoded)."""
    out = {}
    for k, v in md.items():
        try:
            out[k] = json.loads(v)
        except (ValueError, TypeError):
            out[k] = v
    return out
