"""
ROS 2 MCAP files without rosbag2: write, read, describe and recover (ROS-free).

Files follow what ``ros2 bag record`` (Jazzy, ``rosbag2_storage_mcap``) writes, see
``notes/mcap_rerun.md``: profile ``ros2``; one schema per type named ``pkg/msg/Type`` holding the
complete ``ros2msg`` text (the ``.msg`` file plus every dependency, built like rosbag2's
``LocalMessageDefinitionSource``); ``cdr`` channels with the metadata ``offered_qos_profiles``
(YAML, Jazzy v9 format) and ``topic_type_hash``; chunks with message indexes. The optional
``rosbag2`` metadata record is left out (rosbag2 rebuilds it from the summary).

Chunks are closed by size and by log time (default at most 1 s per chunk) and the file is
flushed after each one, so a killed writer loses at most the open chunk, and :func:`recover`
turns the truncated file back into a finished one.

Log times must not decrease in an MCAP written for ``ros2 bag play`` (it orders by log time
through the message indexes). :meth:`Ros2McapWriter.write` clamps an older log time to the
newest one written so far and counts it in ``clamped``; the publish time is kept as given.
"""
import dataclasses
import io
import json
import math
import mmap
import os
from pathlib import Path
import re
import struct
import sys
import time
from typing import Dict, List, NamedTuple
import zlib

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.reader import make_reader
from mcap.records import (Attachment, Channel, Chunk, ChunkIndex, Header, Message, Metadata,
                          Schema)
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import yaml

PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
MAGIC = b'\x89MCAP0\r\n'
LIBRARY = 'gear_ros.io.bag_io (mcap-python)'
PARAMETER_EVENTS = '/parameter_events'

# RMW_DURATION_INFINITE as rosbag2 writes it.
INFINITE = {'sec': 9223372036, 'nsec': 854775807}
_PRIMITIVES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string'})
# rosbag2's MSG_FIELD_TYPE_REGEX (local_message_definition_source.cpp).
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_ROS_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_NAME = re.compile(rf'^({_ROS_NAME})/(?:({_ROS_NAME})/)?({_ROS_NAME})$')
_COMPRESSION = {'none': CompressionType.NONE, '': CompressionType.NONE,
                'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4}
_CHUNK_RECORD_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8   # opcode, length, message header
_INDEX_ENTRY = 16                                  # message index entry per message


class BagError(Exception):
    """A bag file that cannot be used; ``str()`` is one line naming the file."""


# --- interface definitions --------------------------------------------------------------------

def share_dirs():
    """
    Return the ``share`` directories searched for interface files, in order.

    ``<sys.prefix>/share`` first (the PyPI wheels install there; venv activation sets no
    ``AMENT_PREFIX_PATH``), then ``<p>/share`` for every ``AMENT_PREFIX_PATH`` entry.
    """
    dirs = [Path(sys.prefix) / 'share']
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix and Path(prefix) / 'share' not in dirs:
            dirs.append(Path(prefix) / 'share')
    return dirs


def _split_type(type_name):
    match = _TYPE_NAME.match(type_name)
    if not match:
        raise ValueError(f'invalid ROS type name {type_name!r} (expected pkg/msg/Type)')
    pkg, namespace, name = match.groups()
    return pkg, namespace or 'msg', name


def interface_file(type_name, ext='msg'):
    """
    Return the path of ``type_name``'s ``.msg`` (or ``.json``/``.idl``) file.

    Raises ``FileNotFoundError`` (one line, listing where it looked) when there is none.
    """
    pkg, namespace, name = _split_type(type_name)
    for share in share_dirs():
        path = share / pkg / namespace / f'{name}.{ext}'
        if path.is_file():
            return path
    searched = ', '.join(str(d) for d in share_dirs())
    raise FileNotFoundError(f'no {pkg}/{namespace}/{name}.{ext} under {searched}')


def _full_type(type_name):
    pkg, namespace, name = _split_type(type_name)
    return f'{pkg}/{namespace}/{name}'


def msgdef_text(type_name):
    r"""
    Return the complete ``ros2msg`` definition of ``type_name`` exactly as rosbag2 builds it.

    The root ``.msg`` verbatim, then depth first, each dependency not seen yet in sorted
    order: ``'\\n' + '=' * 80 + '\\nMSG: ' + dep + '\\n' + dep.msg``, where ``dep`` is the
    type as written in the field (a bare ``Foo`` means ``<pkg>/Foo``).
    """
    texts = {}

    def load(dep):
        if dep not in texts:
            texts[dep] = interface_file(dep).read_bytes().decode('utf-8')
        return texts[dep]

    seen = set()

    def append(dep, depth):
        if depth <= 0:
            raise ValueError(f'recursion too deep resolving {type_name}')
        text = load(dep)
        pkg = _split_type(dep)[0]
        deps = set()
        for field_type in _FIELD_TYPE.findall(text):
            if field_type in _PRIMITIVES:
                continue
            deps.add(field_type if '/' in field_type else f'{pkg}/{field_type}')
        result = text
        for sub in sorted(deps):
            if sub not in seen:
                seen.add(sub)
                result += '\n' + '=' * 80 + '\nMSG: ' + sub + '\n' + append(sub, depth - 1)
        return result

    return append(type_name, 50)


def type_hash(type_name):
    """Return the REP-2011 hash ``RIHS01_...`` of ``type_name`` ('' when unknown)."""
    try:
        data = json.loads(interface_file(type_name, 'json').read_text())
    except (FileNotFoundError, ValueError):
        return ''
    full = _full_type(type_name)
    for entry in data.get('type_hashes', []):
        if entry.get('type_name') == full:
            return entry.get('hash_string', '')
    return ''


# --- QoS metadata -----------------------------------------------------------------------------

def qos_profile(reliability='reliable', durability='volatile', history='keep_last', depth=10,
                deadline=None, lifespan=None, liveliness='automatic',
                liveliness_lease_duration=None, avoid_ros_namespace_conventions=False):
    """
    Return one QoS entry of ``offered_qos_profiles`` as rosbag2 (Jazzy, v9) writes it.

    Durations are ``{'sec': s, 'nsec': ns}`` dicts; ``None`` means infinite.
    """
    return {
        'history': history, 'depth': int(depth), 'reliability': reliability,
        'durability': durability, 'deadline': dict(deadline or INFINITE),
        'lifespan': dict(lifespan or INFINITE), 'liveliness': liveliness,
        'liveliness_lease_duration': dict(liveliness_lease_duration or INFINITE),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions)}


def duration_dict(nanoseconds):
    """Return ``{'sec', 'nsec'}`` for a duration in ns (``None`` or >= 2**63 - 1: infinite)."""
    if nanoseconds is None or nanoseconds >= 2 ** 63 - 1:
        return dict(INFINITE)
    sec, nsec = divmod(int(nanoseconds), 1_000_000_000)
    return {'sec': sec, 'nsec': nsec}


def offered_qos_profiles_yaml(profiles):
    """Return the ``offered_qos_profiles`` channel metadata string for a list of QoS dicts."""
    return yaml.safe_dump([dict(p) for p in profiles], default_flow_style=False,
                          sort_keys=False)


_V8_ENUMS = {
    'history': {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'},
    'reliability': {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                    4: 'best_available'},
    'durability': {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
                   4: 'best_available'},
    'liveliness': {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic', 4: 'unknown',
                   5: 'best_available'},
}


def parse_offered_qos_profiles(text):
    """
    Parse ``offered_qos_profiles`` metadata into QoS dicts (v9 strings or v8 integers).

    Missing keys take rosbag2's defaults; unparsable text gives ``[]`` (rosbag2 then uses its
    default QoS).
    """
    try:
        entries = yaml.safe_load(text) if text else []
    except yaml.YAMLError:
        return []
    if not isinstance(entries, list):
        return []
    profiles = []
    for entry in entries:
        if not isinstance(entry, dict):
            continue
        p = qos_profile()
        p.update({k: v for k, v in entry.items() if k in p})
        for key, names in _V8_ENUMS.items():
            if isinstance(p[key], int):
                p[key] = names.get(p[key], 'unknown')
        profiles.append(p)
    return profiles


# --- writing ----------------------------------------------------------------------------------

class Ros2McapWriter:
    """
    Write a ``ros2``-profile MCAP that ``ros2 bag``, rosbags, Foxglove and mcap_ros2 read.

    ``output`` is a path or a binary file object (left open). :meth:`write` takes raw CDR
    (``bytes``: stored unchanged, e.g. what a raw rclpy subscription receives) or a dict /
    message object (encoded with mcap_ros2's CDR encoder, exact length, zero padding).
    A chunk is closed when it holds ``chunk_size`` bytes or when a message would make it span
    more than ``chunk_seconds`` of log time; :meth:`maybe_flush` also closes it once it is
    that old on the caller's clock (call it from a timer when topics go quiet). Each closed
    chunk is flushed to the OS (``fsync=True`` also syncs it to the disk). Always
    :meth:`close` (or use ``with``): an unfinished file needs :func:`recover`.
    """

    def __init__(self, output, chunk_seconds=1.0, chunk_size=1024 * 1024, compression='none',
                 fsync=False, library=LIBRARY):
        if not chunk_seconds > 0.0 or not math.isfinite(chunk_seconds):
            raise ValueError(f'chunk_seconds must be a positive number, got {chunk_seconds!r}')
        if compression not in _COMPRESSION:
            raise ValueError(f'compression must be one of none, zstd, lz4, got {compression!r}')
        if isinstance(output, (str, os.PathLike)):
            self.path = Path(output)
            self._stream = open(self.path, 'wb')
            self._owns_stream = True
        else:
            self.path = None
            self._stream = output
            self._owns_stream = False
        self._chunk_ns = int(chunk_seconds * 1e9)
        self._chunk_size = int(chunk_size)
        self._fsync = fsync
        # The mcap writer never closes a chunk on its own: this class decides (size and time).
        self._writer = Writer(self._stream, chunk_size=2 ** 62,
                              compression=_COMPRESSION[compression])
        self._writer.start(profile=PROFILE, library=library)
        self._stream.flush()
        self._schemas = {}           # type name -> schema id
        self._texts = {}             # type name -> schema text
        self._encoders = {}          # type name -> mcap_ros2 encoder
        self._channels = {}          # topic -> (channel id, type name)
        self._chunk_start = None     # log time of the first message of the open chunk
        self._chunk_bytes = 0
        self._last_log_time = 0
        self.counts = {}             # topic -> messages written
        self.message_count = 0
        self.chunk_count = 0
        self.clamped = 0             # messages whose log time was raised to keep order
        self.closed = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def add_topic(self, topic, type_name, qos_profiles=None, type_hash_str=None):
        """
        Register ``topic`` of ``type_name`` (``pkg/msg/Type``); return its channel id.

        ``qos_profiles``: the publishers' offered QoS dicts (see :func:`qos_profile`; default
        one reliable, volatile, keep_last 10 entry). Registering again with the same type is a
        no-op; another type raises ``ValueError``.
        """
        self._check_open()
        type_name = _full_type(type_name)
        if topic in self._channels:
            channel_id, known = self._channels[topic]
            if known != type_name:
                raise ValueError(f'topic {topic} is already recorded as {known}, not {type_name}')
            return channel_id
        if type_name not in self._schemas:
            text = msgdef_text(type_name)
            self._texts[type_name] = text
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding=SCHEMA_ENCODING, data=text.encode('utf-8'))
        metadata = {
            'offered_qos_profiles': offered_qos_profiles_yaml(
                [qos_profile()] if qos_profiles is None else qos_profiles),
            'topic_type_hash': (type_hash(type_name) if type_hash_str in (None, '', 'INVALID')
                                else str(type_hash_str)),
        }
        channel_id = self._writer.register_channel(
            topic, MESSAGE_ENCODING, self._schemas[type_name], metadata)
        self._channels[topic] = (channel_id, type_name)
        self.counts[topic] = 0
        return channel_id

    def encode(self, type_name, message):
        """Return the CDR bytes of a dict or message object of ``type_name``."""
        type_name = _full_type(type_name)
        encoder = self._encoders.get(type_name)
        if encoder is None:
            text = self._texts.get(type_name) or msgdef_text(type_name)
            encoder = self._encoders[type_name] = serialize_dynamic(type_name, text)[type_name]
        return encoder(_plain(message))

    def write(self, topic, message, log_time_ns=None, publish_time_ns=None, type_name=None):
        """
        Add one message; return the log time used (ns).

        ``log_time_ns`` defaults to the wall clock now; ``publish_time_ns`` to the log time.
        ``type_name`` registers an unknown topic on the fly.
        """
        self._check_open()
        entry = self._channels.get(topic)
        if entry is None:
            if type_name is None:
                raise ValueError(f'topic {topic} was not added (call add_topic first)')
            self.add_topic(topic, type_name)
            entry = self._channels[topic]
        channel_id, known_type = entry
        if isinstance(message, (bytes, bytearray, memoryview)):
            data = bytes(message)
        else:
            data = self.encode(known_type, message)
        log_time = time.time_ns() if log_time_ns is None else int(log_time_ns)
        if log_time < self._last_log_time:
            log_time = self._last_log_time
            self.clamped += 1
        publish_time = log_time if publish_time_ns is None else int(publish_time_ns)
        if self._chunk_start is not None and log_time - self._chunk_start > self._chunk_ns:
            self._close_chunk()
        self._writer.add_message(channel_id=channel_id, log_time=log_time, data=data,
                                 publish_time=publish_time, sequence=0)
        self._last_log_time = log_time
        if self._chunk_start is None:
            self._chunk_start = log_time
        self._chunk_bytes += len(data) + _CHUNK_RECORD_OVERHEAD + _INDEX_ENTRY
        self.counts[topic] += 1
        self.message_count += 1
        if self._chunk_bytes >= self._chunk_size:
            self._close_chunk()
        return log_time

    def maybe_flush(self, now_ns=None):
        """Close the open chunk if it began ``chunk_seconds`` or more before ``now_ns``."""
        now = time.time_ns() if now_ns is None else now_ns
        if (not self.closed and self._chunk_start is not None
                and now - self._chunk_start >= self._chunk_ns):
            self._close_chunk()
            return True
        return False

    def flush(self):
        """Close the open chunk (if any) and flush the file."""
        self._check_open()
        self._close_chunk()

    def _close_chunk(self):
        if self._chunk_start is not None:
            self.chunk_count += 1
        self._writer.flush()          # finalises the chunk and its message indexes
        if self._fsync and hasattr(self._stream, 'fileno'):
            try:
                os.fsync(self._stream.fileno())
            except (OSError, io.UnsupportedOperation):
                pass
        self._chunk_start = None
        self._chunk_bytes = 0

    def close(self):
        """Finish the file (summary, footer); safe to call twice."""
        if self.closed:
            return
        self.closed = True
        if self._chunk_start is not None:
            self.chunk_count += 1
        self._writer.finish()
        self._stream.flush()
        if self._owns_stream:
            if self._fsync:
                os.fsync(self._stream.fileno())
            self._stream.close()

    def _check_open(self):
        if self.closed:
            raise ValueError('the MCAP writer is closed')


def _plain(obj):
    """
    Return an rclpy message object as the dict mcap_ros2's encoder expects (dicts as is).

    rclpy holds ``byte`` fields as 1-byte ``bytes`` and fixed-size arrays as numpy arrays;
    mcap_ros2 wants ints and lists. Found by duck typing, so no rclpy import is needed.
    """
    fields = getattr(obj, 'get_fields_and_field_types', None)
    if fields is None:
        return obj
    out = {}
    for name, ftype in fields().items():
        value = getattr(obj, name)
        if ftype == 'octet' and isinstance(value, bytes):
            value = value[0] if value else 0
        elif isinstance(value, list) and value and isinstance(value[0], bytes):
            value = b''.join(value)                    # byte[] / byte[N]
        elif isinstance(value, list):
            value = [_plain(v) for v in value]
        elif hasattr(value, 'tolist') and not isinstance(value, (bytes, str)):
            value = value.tolist()                     # numpy (fixed-size arrays)
        else:
            value = _plain(value)
        out[name] = value
    return out


# --- reading ----------------------------------------------------------------------------------

class TopicInfo(NamedTuple):
    """One topic of a bag."""

    name: str
    type: str  # noqa: A003 - rosbag2's TopicMetadata.type
    count: int
    serialization_format: str


@dataclasses.dataclass(frozen=True)
class BagSummary:
    """What :func:`describe` reports (times in ns since the epoch of the log time)."""

    path: str
    size_bytes: int
    start_ns: int
    end_ns: int
    duration_ns: int
    message_count: int
    topics: List[TopicInfo]
    profile: str = PROFILE
    library: str = ''
    chunk_count: int = 0
    offered_qos_profiles: Dict[str, list] = dataclasses.field(default_factory=dict)

    def topic(self, name):
        """Return the :class:`TopicInfo` of ``name`` or ``None``."""
        return next((t for t in self.topics if t.name == name), None)

    def to_dict(self):
        """Return a JSON-ready dict."""
        d = dataclasses.asdict(self)
        d['topics'] = [t._asdict() for t in self.topics]
        return d


class BagMessage(NamedTuple):
    """A decoded message (``message`` has the fields as attributes)."""

    topic: str
    type: str  # noqa: A003 - rosbag2's TopicMetadata.type
    log_time_ns: int
    publish_time_ns: int
    message: object


class RawMessage(NamedTuple):
    """A message as stored: CDR bytes plus what a player needs to publish them."""

    topic: str
    type: str  # noqa: A003 - rosbag2's TopicMetadata.type
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    schema_encoding: str
    schema_text: str
    metadata: Dict[str, str]


def _one_line(exc):
    text = ' '.join(str(exc).split()) or type(exc).__name__
    return text if len(text) < 200 else text[:197] + '...'


# --- bounded structural check -----------------------------------------------------------------
#
# mcap's readers trust the file's length fields (a flipped bit can ask for a 4 GiB read), check
# chunk CRCs only on request and without saying which chunk failed, and Rerun's MCAP reader hangs
# on a chunk whose inner record lengths are wrong. So every file is first walked here, record by
# record, with every length checked against the bytes that are really there: the framing of the
# data and summary sections, each chunk (compression known, decompressed size capped, CRC when
# stored, inner records framed exactly and agreeing with its message indexes), the summary CRC
# and the chunk index offsets. The framing is parsed by hand because it carries the offsets the
# errors name; record bodies are parsed with mcap's record classes. The chunk fields outside
# its CRC (time range) and its message indexes are checked against its records; the data
# section CRC in DataEnd is checked when one is stored (mcap's writers leave it 0 by default).

MAX_CHUNK_BYTES = 1 << 30           # largest decompressed chunk accepted (1 GiB)
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_MESSAGE_INDEX, _OP_CHUNK_INDEX, _OP_DATA_END = 7, 8, 15
_FOOTER_RECORD = 1 + 8 + 8 + 8 + 4
_CHUNK_FIXED = 8 + 8 + 8 + 4 + 4 + 8       # chunk fields other than compression and records
_MESSAGE_FIXED = 2 + 4 + 8 + 8
_RECORD_HEAD = struct.Struct('<BQ')


class CorruptChunk(Exception):
    """A chunk that fails its checks; ``str()`` is the reason (one line)."""


class BagLayout(NamedTuple):
    """What :func:`verify` found: the chunk records' start offsets, in file order."""

    size: int
    chunk_offsets: List[int]


def _strict(data):
    """Return a mcap ``ReadDataStream`` over ``data`` whose short reads raise."""
    return ReadDataStream(_ExactReader(io.BytesIO(data), len(data)))


def _frame(buf, pos, end):
    """Return ``(opcode, length)`` of the record at ``pos``; ``ValueError`` if it overruns."""
    if pos + 9 > end:
        raise ValueError(f'record at byte {pos}: {end - pos} bytes left, a record header needs 9')
    opcode, length = _RECORD_HEAD.unpack_from(buf, pos)
    if length > end - pos - 9:
        raise ValueError(f'record at byte {pos} (opcode {opcode:#04x}): length {length} runs '
                         f'{length - (end - pos - 9)} bytes past the end of its section')
    return opcode, length


def _decompress(compression, data, size):
    if compression == '':
        if size != len(data):
            raise CorruptChunk(f'uncompressed size {size} differs from its {len(data)} bytes')
        return data
    if size > MAX_CHUNK_BYTES:
        raise CorruptChunk(f'decompressed size {size} bytes exceeds the limit of '
                           f'{MAX_CHUNK_BYTES} bytes')
    try:
        if compression == 'zstd':
            import zstandard
            out = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data)).read(size + 1)
        elif compression == 'lz4':
            import lz4.frame
            out = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size + 1)
        else:
            raise CorruptChunk(f'unknown compression {compression!r}')
    except CorruptChunk:
        raise
    except Exception as exc:  # noqa: B902 - zstandard.ZstdError, RuntimeError (lz4), ...
        raise CorruptChunk(f'{compression} data does not decompress: {_one_line(exc)}') from None
    if len(out) != size:
        raise CorruptChunk(f'decompresses to {"more than " if len(out) > size else ""}'
                           f'{min(len(out), size + 1) - (len(out) > size)} bytes, not the '
                           f'{size} it declares')
    return out


def _walk_records(records, start, stop):
    """Frame ``records[start:stop]`` exactly, record by record; return the messages seen."""
    pos, messages = start, 0
    while pos < stop:
        opcode, length = _frame(records, pos, stop)
        if opcode == _OP_MESSAGE:
            if length < _MESSAGE_FIXED:
                raise CorruptChunk(f'message record at byte {pos} of the chunk is {length} '
                                   f'bytes long, less than the {_MESSAGE_FIXED} of its fields')
            messages += 1
        pos += 9 + length
    return messages


def chunk_records(chunk, message_index=None):
    """
    Return the records bytes of a mcap ``Chunk`` after checking it; :class:`CorruptChunk` if bad.

    Checked: the compression, the decompressed size (at most :data:`MAX_CHUNK_BYTES`), the CRC
    (when stored, i.e. non-zero), and that the inner records tile the data exactly. With
    ``message_index`` (the ``(log_time, offset, channel id)`` rows of the chunk's message
    indexes, an ``(n, 3)`` array) its offsets must be message records with those log times and
    channels, and the chunk's start and end times those of its messages (the fields the CRC
    does not cover). The message records are checked in bulk (numpy), what lies between them
    one by one.
    """
    records = _decompress(chunk.compression, chunk.data, chunk.uncompressed_size)
    if chunk.uncompressed_crc:
        crc = zlib.crc32(records)
        if crc != chunk.uncompressed_crc:
            raise CorruptChunk(f'CRC mismatch (stored {chunk.uncompressed_crc:#010x}, '
                               f'computed {crc:#010x})')
    try:
        n = len(records)
        if message_index is None or not len(message_index):
            _walk_records(records, 0, n)
            return records
        order = np.argsort(message_index[:, 1], kind='stable')
        offs, times = message_index[order, 1], message_index[order, 0]
        if int(offs[-1]) + _MESSAGE_FIXED + 9 > n:
            raise CorruptChunk(f'a message index points to byte {int(offs[-1])}, past the '
                               f"chunk's {n} bytes")
        ops = np.frombuffer(records, np.uint8)[offs]
        lens = _gather_u64(records, offs + np.uint64(1))
        if np.any(ops != _OP_MESSAGE) or np.any(lens < _MESSAGE_FIXED):
            raise CorruptChunk('a message index points to no message record')
        if np.any(lens > np.uint64(n)):
            raise CorruptChunk('a message record is longer than its chunk')
        ends = offs + np.uint64(9) + lens
        if int(ends[-1]) > n or np.any(ends[:-1] > offs[1:]):
            raise CorruptChunk('message records overlap or run past the chunk')
        if np.any(_gather_u64(records, offs + np.uint64(9 + 2 + 4)) != times):
            raise CorruptChunk("a message index time differs from its message's log time")
        channels = _gather_u64(records, offs + np.uint64(9)) & np.uint64(0xFFFF)
        if np.any(channels != message_index[order, 2]):
            raise CorruptChunk("a message index channel differs from its message's channel")
        unindexed = _walk_records(records, 0, int(offs[0]))
        for i in np.nonzero(ends[:-1] != offs[1:])[0]:
            unindexed += _walk_records(records, int(ends[i]), int(offs[i + 1]))
        unindexed += _walk_records(records, int(ends[-1]), n)
        if not unindexed and (chunk.message_start_time, chunk.message_end_time) != (
                int(times.min()), int(times.max())):
            raise CorruptChunk(f'its time range {chunk.message_start_time}..'
                               f'{chunk.message_end_time} is not that of its messages, '
                               f'{int(times.min())}..{int(times.max())}')
    except ValueError as exc:
        raise CorruptChunk(f'inner {exc}') from None
    return records


def _gather_u64(data, at):
    """Return the little-endian uint64 at each byte offset ``at`` of ``data`` (in bounds)."""
    # a view whose element i is the (unaligned) uint64 starting at byte i: one gather
    words = np.ndarray((len(data) - 7,), dtype='<u8', buffer=data, strides=(1,))
    return words[at]


def _read_chunk(body):
    try:
        return Chunk.read(_strict(body))
    except (McapError, struct.error, UnicodeDecodeError) as exc:
        raise CorruptChunk(f'unreadable chunk fields: {_one_line(exc)}') from None


def _message_index_entries(body):
    """Return the ``(log_time, offset, channel id)`` rows of a MessageIndex record body."""
    if len(body) < 6:
        raise ValueError('message index record shorter than its fields')
    (nbytes,) = struct.unpack_from('<I', body, 2)
    if nbytes != len(body) - 6 or nbytes % 16:
        raise ValueError(f'message index holds {len(body) - 6} bytes of entries but declares '
                         f'{nbytes}')
    (channel,) = struct.unpack_from('<H', body, 0)
    entries = np.frombuffer(body, '<u8', offset=6).reshape(-1, 2)
    return np.column_stack([entries, np.full(len(entries), channel, np.uint64)])


def _check_file(f, size, path):
    """Walk ``f`` (a finished MCAP of ``size`` bytes) and return its :class:`BagLayout`."""
    head = f.read(len(MAGIC))
    if head != MAGIC:
        raise BagError(f'{path}: not an MCAP file (no MCAP magic at the start)')
    f.seek(max(size - len(MAGIC), 0))
    if size < 2 * len(MAGIC) + _FOOTER_RECORD or f.read(len(MAGIC)) != MAGIC:
        raise BagError(f'{path}: unfinished MCAP (no footer: truncated, or the writer '
                       f'was killed); repair it with: gear-ros recover {path} FIXED.mcap')
    footer_at = size - len(MAGIC) - _FOOTER_RECORD
    f.seek(footer_at)
    footer = f.read(_FOOTER_RECORD)
    opcode, length, summary_start, summary_offset_start, summary_crc = struct.unpack(
        '<BQQQI', footer)
    if opcode != _OP_FOOTER or length != _FOOTER_RECORD - 9:
        raise BagError(f'{path}: corrupt MCAP: no footer record before the closing magic')
    if summary_start and not len(MAGIC) < summary_start <= footer_at:
        raise BagError(f'{path}: corrupt MCAP: the footer puts the summary at byte '
                       f'{summary_start}, outside the file')
    if summary_offset_start and not summary_start <= summary_offset_start <= footer_at:
        raise BagError(f'{path}: corrupt MCAP: the footer puts the summary offsets at byte '
                       f'{summary_offset_start}, outside the summary')
    f.seek(0)
    with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        data_end = summary_start or footer_at
        if summary_start and summary_crc:
            crc = zlib.crc32(mm[summary_start:footer_at + 1 + 8 + 8 + 8])
            if crc != summary_crc:
                raise BagError(f'{path}: corrupt MCAP: summary CRC mismatch (stored '
                               f'{summary_crc:#010x}, computed {crc:#010x})')
        try:
            chunk_offsets, index_offsets = _check_data(mm, data_end, path)
            chunk_index_offsets = _check_summary(mm, summary_start, footer_at)
        except ValueError as exc:
            raise BagError(f'{path}: corrupt MCAP: {_one_line(exc)}') from None
    known = set(chunk_offsets)
    for offset, length, message_indexes in chunk_index_offsets:
        if offset not in known:
            raise BagError(f'{path}: corrupt MCAP: the summary lists a chunk at byte {offset}, '
                           'where there is none')
        if not set(message_indexes) <= index_offsets:
            raise BagError(f'{path}: corrupt MCAP: the summary points the chunk at byte '
                           f'{offset} to message indexes that are not there')
    return BagLayout(size, chunk_offsets)


def _check_data(mm, data_end, path):
    pos = len(MAGIC)
    opcode, length = _frame(mm, pos, data_end)
    if opcode != _OP_HEADER:
        raise ValueError(f'the first record is opcode {opcode:#04x}, not a header')
    chunks, pending, index_offsets = [], None, set()

    def close(pending):
        k, offset, chunk, offsets = pending
        try:
            chunk_records(chunk, np.concatenate(offsets) if offsets else None)
        except CorruptChunk as exc:
            raise BagError(f'{path}: corrupt MCAP: chunk {k} (at byte {offset}): {exc}; '
                           f'`gear-ros recover {path} FIXED.mcap` keeps every intact chunk'
                           ) from None

    while pos < data_end:
        try:
            opcode, length = _frame(mm, pos, data_end)
        except ValueError as exc:
            if pos + 1 <= data_end and mm[pos] == _OP_CHUNK:
                raise ValueError(f'chunk {len(chunks)} (at byte {pos}): {exc}') from None
            raise
        body_at = pos + 9
        if opcode == _OP_CHUNK:
            if pending is not None:
                close(pending)
            try:
                chunk = _read_chunk(mm[body_at:body_at + length])
            except CorruptChunk as exc:
                raise BagError(f'{path}: corrupt MCAP: chunk {len(chunks)} (at byte {pos}): '
                               f'{exc}') from None
            pending = (len(chunks), pos, chunk, [])
            chunks.append(pos)
        elif opcode == _OP_MESSAGE_INDEX:
            if pending is None:
                raise ValueError(f'message index at byte {pos} follows no chunk')
            try:
                pending[3].append(_message_index_entries(mm[body_at:body_at + length]))
            except ValueError as exc:
                raise ValueError(f'message index at byte {pos} of chunk {pending[0]} (at byte '
                                 f'{pending[1]}): {exc}') from None
            index_offsets.add(pos)
        else:
            if pending is not None:
                close(pending)
                pending = None
            if opcode == _OP_DATA_END:
                if length >= 4:
                    (stored,) = struct.unpack_from('<I', mm, body_at)
                    crc = zlib.crc32(memoryview(mm)[:pos]) if stored else 0
                    if crc != stored:
                        raise ValueError(f'data section CRC mismatch (stored {stored:#010x}, '
                                         f'computed {crc:#010x})')
                pos = body_at + length
                break
        pos = body_at + length
    if pending is not None:
        close(pending)
    return chunks, index_offsets


def _check_summary(mm, summary_start, footer_at):
    """Frame the summary section; return the chunk indexes' (offset, length, index offsets)."""
    out = []
    pos = summary_start or footer_at
    while pos < footer_at:
        opcode, length = _frame(mm, pos, footer_at)
        if opcode == _OP_CHUNK_INDEX:
            try:
                index = ChunkIndex.read(_strict(mm[pos + 9:pos + 9 + length]))
            except (McapError, struct.error) as exc:
                raise ValueError(f'chunk index at byte {pos}: {_one_line(exc)}') from None
            out.append((index.chunk_start_offset, index.chunk_length,
                        list(index.message_index_offsets.values())))
        pos += 9 + length
    return out


_VERIFIED = {}


def verify(path):
    """
    Check that ``path`` is a whole, intact MCAP; return its :class:`BagLayout`.

    Raises :class:`BagError` (one line) naming the first problem: a corrupt chunk by its
    index (from 0, in file order) and byte offset. Bounded: no read past the file, no chunk
    decompressed beyond :data:`MAX_CHUNK_BYTES`. Remembered per (file, size, mtime).
    """
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise BagError(f'{path}: no such file') from None
    except OSError as exc:
        raise BagError(f'{path}: cannot read: {_one_line(exc)}') from None
    if p.is_dir():
        raise BagError(f'{path}: is a directory, not an MCAP file')
    key = (str(p.resolve()), st.st_size, st.st_mtime_ns, st.st_ino)
    if key not in _VERIFIED:
        try:
            with open(p, 'rb') as f:
                layout = _check_file(f, st.st_size, path)
        except OSError as exc:
            raise BagError(f'{path}: cannot read: {_one_line(exc)}') from None
        _VERIFIED.clear()
        _VERIFIED[key] = layout
    return _VERIFIED[key]


class _BoundedFile:
    """Seekable read-only file view whose reads past the end raise instead of allocating."""

    def __init__(self, f, size):
        self._f = f
        self._size = size

    def seekable(self):
        return True

    def seek(self, offset, whence=io.SEEK_SET):
        return self._f.seek(offset, whence)

    def tell(self):
        return self._f.tell()

    def read(self, n=-1):
        left = self._size - self._f.tell()
        if n is None or n < 0:
            n = left
        if n > left:                        # a corrupt length: refuse before allocating it
            raise EndOfFile(f'a read of {n} bytes at byte {self._f.tell()} runs past the end of '
                            f'the file ({left} bytes left)')
        return self._f.read(n)


def check_bag(path, profile=PROFILE):
    """
    Raise :class:`BagError` unless ``path`` is a finished, intact MCAP (of ``profile``).

    Return the file size in bytes. The structure, chunk CRCs and summary are checked by
    :func:`verify`.
    """
    layout = verify(path)
    try:
        with open(path, 'rb') as f:
            reader = make_reader(_BoundedFile(f, layout.size))
            header = reader.get_header()
            reader.get_summary()
    except OSError as exc:
        raise BagError(f'{path}: cannot read: {_one_line(exc)}') from None
    except (McapError, struct.error, ValueError, UnicodeDecodeError) as exc:
        raise BagError(f'{path}: corrupt MCAP: {_one_line(exc)}') from None
    if profile is not None and header.profile != profile:
        raise BagError(f'{path}: MCAP profile is {header.profile!r}, expected {profile!r} '
                       '(not a ROS 2 bag)')
    return layout.size


_READ_ERRORS = (McapError, struct.error, ValueError, KeyError, UnicodeDecodeError)


def _open_reader(f, path, size):
    reader = make_reader(_BoundedFile(f, size), decoder_factories=[DecoderFactory()])
    try:
        summary = reader.get_summary()
    except _READ_ERRORS as exc:
        raise BagError(f'{path}: corrupt MCAP: {_one_line(exc)}') from None
    return reader, summary


def describe(path):
    """Return a :class:`BagSummary` of a finished ros2 MCAP; :class:`BagError` otherwise."""
    size = check_bag(path)
    with open(path, 'rb') as f:
        reader, summary = _open_reader(f, path, size)
        try:
            header = reader.get_header()
        except _READ_ERRORS as exc:
            raise BagError(f'{path}: corrupt MCAP: {_one_line(exc)}') from None
        stats = summary.statistics if summary is not None else None
        if summary is None or stats is None:
            return _describe_by_scan(path, size, header)
        by_topic = {}
        for cid, channel in sorted(summary.channels.items()):
            schema = summary.schemas.get(channel.schema_id)
            entry = by_topic.setdefault(channel.topic, {
                'type': schema.name if schema else '', 'count': 0,
                'format': channel.message_encoding,
                'qos': parse_offered_qos_profiles(channel.metadata.get('offered_qos_profiles'))})
            entry['count'] += stats.channel_message_counts.get(cid, 0)
        start, end = ((stats.message_start_time, stats.message_end_time)
                      if stats.message_count else (0, 0))
        return BagSummary(
            path=str(path), size_bytes=size, start_ns=start, end_ns=end,
            duration_ns=end - start, message_count=stats.message_count,
            topics=[TopicInfo(n, e['type'], e['count'], e['format'])
                    for n, e in sorted(by_topic.items())],
            profile=header.profile, library=header.library, chunk_count=stats.chunk_count,
            offered_qos_profiles={n: e['qos'] for n, e in by_topic.items()})


def _describe_by_scan(path, size, header):
    by_topic, start, end, count, chunks = {}, None, None, 0, 0
    with open(path, 'rb') as f:
        try:
            for schema, channel, message in make_reader(_BoundedFile(f, size)).iter_messages(
                    log_time_order=False):
                entry = by_topic.setdefault(channel.topic, {
                    'type': schema.name if schema else '', 'count': 0,
                    'format': channel.message_encoding,
                    'qos': parse_offered_qos_profiles(
                        channel.metadata.get('offered_qos_profiles'))})
                entry['count'] += 1
                count += 1
                start = message.log_time if start is None else min(start, message.log_time)
                end = message.log_time if end is None else max(end, message.log_time)
        except _READ_ERRORS as exc:
            raise BagError(f'{path}: corrupt MCAP: {_one_line(exc)}') from None
    start, end = (start or 0), (end or 0)
    return BagSummary(
        path=str(path), size_bytes=size, start_ns=start, end_ns=end, duration_ns=end - start,
        message_count=count,
        topics=[TopicInfo(n, e['type'], e['count'], e['format'])
                for n, e in sorted(by_topic.items())],
        profile=header.profile, library=header.library, chunk_count=chunks,
        offered_qos_profiles={n: e['qos'] for n, e in by_topic.items()})


def _iter(path, topics, start_ns, decoded):
    size = check_bag(path)
    topic_list = None if topics is None else list(topics)
    with open(path, 'rb') as f:
        reader, _ = _open_reader(f, path, size)
        try:
            if decoded:
                for schema, channel, message, obj in reader.iter_decoded_messages(
                        topics=topic_list, starting_at=start_ns):
                    yield BagMessage(channel.topic, schema.name if schema else '',
                                     message.log_time, message.publish_time, obj)
            else:
                for schema, channel, message in reader.iter_messages(
                        topics=topic_list, starting_at=start_ns):
                    yield RawMessage(
                        channel.topic, schema.name if schema else '', message.log_time,
                        message.publish_time, message.data,
                        schema.encoding if schema else '',
                        schema.data.decode('utf-8', 'replace') if schema else '',
                        dict(channel.metadata))
        except _READ_ERRORS + (IndexError, TypeError, OverflowError) as exc:
            # mcap_ros2's CDR decoder: a message that does not match its schema
            raise BagError(f'{path}: corrupt MCAP: {_one_line(exc)}') from None


def iter_messages(path, topics=None, start_ns=None):
    """
    Yield :class:`BagMessage` (decoded with mcap_ros2) in log-time order.

    ``topics``: only these; ``start_ns``: only messages logged at or after this time.
    """
    return _iter(path, topics, start_ns, decoded=True)


def iter_raw(path, topics=None, start_ns=None):
    """Yield :class:`RawMessage` (CDR bytes as stored, plus schema) in log-time order."""
    return _iter(path, topics, start_ns, decoded=False)


# --- parameter events -------------------------------------------------------------------------

class ParameterChange(NamedTuple):
    """
    One parameter set in a ``/parameter_events`` message.

    ``kind`` is ``'new'`` (declared, the initial value), ``'changed'`` or ``'deleted'``
    (value ``None``). ``stamp_ns`` is the event's own stamp (the node's clock, sim time when
    the node uses it).
    """

    log_time_ns: int
    stamp_ns: int
    node: str
    name: str
    value: object
    kind: str


# rcl_interfaces/msg/ParameterType constants -> ParameterValue field.
_VALUE_FIELDS = {1: 'bool_value', 2: 'integer_value', 3: 'double_value', 4: 'string_value',
                 5: 'byte_array_value', 6: 'bool_array_value', 7: 'integer_array_value',
                 8: 'double_array_value', 9: 'string_array_value'}


def parameter_value(value):
    """Return the Python value of a decoded ``rcl_interfaces/msg/ParameterValue``."""
    field = _VALUE_FIELDS.get(getattr(value, 'type', 0))
    if field is None:
        return None
    v = getattr(value, field)
    if isinstance(v, (bytes, bytearray)):
        return list(v)
    if not isinstance(v, (bool, int, float, str)):
        v = list(v)
    return v


def parameter_timeline(path, topic=PARAMETER_EVENTS):
    """
    Return every parameter set recorded on ``/parameter_events`` as :class:`ParameterChange`.

    In log-time order; within a message: new, changed, deleted.
    """
    summary = describe(path)
    if summary.topic(topic) is None:
        return []
    changes = []
    for item in iter_messages(path, topics=[topic]):
        event = item.message
        stamp = int(event.stamp.sec) * 1_000_000_000 + int(event.stamp.nanosec)
        for kind, params in (('new', event.new_parameters), ('changed', event.changed_parameters),
                             ('deleted', event.deleted_parameters)):
            for p in params:
                value = None if kind == 'deleted' else parameter_value(p.value)
                changes.append(ParameterChange(item.log_time_ns, stamp, event.node, p.name,
                                               value, kind))
    return changes


# --- recovery ---------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class RecoverReport:
    """
    What :func:`recover` kept. ``source_finished``: the source already had its footer.

    ``skipped``: the corrupt parts left out, each ``{'chunk', 'offset', 'end', 'reason'}``
    (``chunk``: the chunk's index in file order from 0, ``None`` for a region that was not one
    chunk); ``messages_dropped``: messages whose channel definition was lost with them.
    """

    src: str
    dst: str
    source_finished: bool
    bytes_total: int
    bytes_used: int
    chunks_kept: int
    messages_kept: int
    topics: Dict[str, int]
    stopped: str
    skipped: List[dict] = dataclasses.field(default_factory=list)
    messages_dropped: int = 0

    def to_dict(self):
        """Return a JSON-ready dict."""
        return dataclasses.asdict(self)


class _Truncated(EndOfFile):
    pass


class _ExactReader:
    """File wrapper whose short reads raise, so a cut record is never taken as whole."""

    def __init__(self, f, size):
        self._f = f
        self._size = size
        self.pos = 0

    def read(self, n=-1):
        if n is None or n < 0:
            n = self._size - self.pos
        if n > self._size - self.pos:       # checked first: a cut length field may be huge
            raise _Truncated(f'the file ends {n - (self._size - self.pos)} bytes short of the '
                             'record')
        data = self._f.read(n)
        if len(data) < n:
            raise _Truncated('the file ended while reading')
        self.pos += n
        return data


def recover(src, dst, overwrite=False):
    """
    Rebuild a finished MCAP at ``dst`` from ``src`` truncated or corrupted anywhere.

    Every record that is complete up to the cut is kept: schemas, channels, metadata,
    attachments, messages outside chunks, and every chunk that passes the checks of
    :func:`chunk_records` (CRC included). A corrupt chunk is left out and reading goes on with
    the next one (after a corrupt length field: the next chunk that checks out, found by
    scanning); the report lists what was skipped. Channel definitions lost with a corrupt chunk
    are taken from the source's summary when it is intact. Message indexes and the summary are
    rebuilt (the output is uncompressed). Raises :class:`BagError` if ``src`` is missing or
    not MCAP, or ``dst`` exists (unless ``overwrite``) or is ``src``; ``OSError`` if ``dst``
    cannot be written.
    """
    src_p, dst_p = Path(src), Path(dst)
    if not src_p.exists():
        raise BagError(f'{src}: no such file')
    if src_p.is_dir():
        raise BagError(f'{src}: is a directory, not an MCAP file')
    if dst_p.exists() and src_p.resolve() == dst_p.resolve():
        raise BagError(f'{dst}: the output must not be the input file')
    if dst_p.exists() and not overwrite:
        raise BagError(f'{dst}: exists already (remove it or choose another name)')
    if not dst_p.parent.is_dir():
        raise BagError(f'{dst}: directory {dst_p.parent} does not exist')
    total = src_p.stat().st_size
    with open(src_p, 'rb') as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise BagError(f'{src}: not an MCAP file (no MCAP magic at the start)')
        if total < len(MAGIC) + 9:
            raise BagError(f'{src}: too short to hold an MCAP header (nothing to recover)')
        tmp = dst_p.with_name(dst_p.name + '.recovering')
        try:
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
                with open(tmp, 'wb') as out_f:
                    result = _Recovery(mm, total).run(out_f)
            if result is None:
                raise BagError(f'{src}: too short to hold an MCAP header (nothing to recover)')
            os.replace(tmp, dst_p)
        finally:
            if tmp.exists():
                tmp.unlink()
    return RecoverReport(src=str(src), dst=str(dst), source_finished=result.finished,
                         bytes_total=total, bytes_used=result.used, chunks_kept=result.chunks,
                         messages_kept=sum(result.topics.values()), topics=result.topics,
                         stopped=result.stopped, skipped=result.skipped,
                         messages_dropped=result.dropped)


def _summary_definitions(mm, total):
    """Schemas and channels of an intact summary (CRC checked when stored); else empty."""
    schemas, channels = {}, {}
    try:
        if total < 2 * len(MAGIC) + _FOOTER_RECORD or mm[total - len(MAGIC):] != MAGIC:
            return schemas, channels
        footer_at = total - len(MAGIC) - _FOOTER_RECORD
        opcode, length, start, _, crc = struct.unpack('<BQQQI', mm[footer_at:total - 8])
        if opcode != _OP_FOOTER or not len(MAGIC) < start <= footer_at:
            return schemas, channels
        if crc and zlib.crc32(mm[start:footer_at + 25]) != crc:
            return schemas, channels
        pos = start
        while pos < footer_at:
            opcode, length = _frame(mm, pos, footer_at)
            body = mm[pos + 9:pos + 9 + length]
            if opcode == _OP_SCHEMA:
                schema = Schema.read(_strict(body))
                schemas[schema.id] = schema
            elif opcode == _OP_CHANNEL:
                channel = Channel.read(_strict(body))
                channels[channel.id] = channel
            pos += 9 + length
    except _READ_ERRORS:
        return {}, {}
    return schemas, channels


def _next_chunk(mm, start, total, budget):
    """
    Return the offset of the first chunk at or after ``start`` that checks out, or None.

    ``budget`` (a one-item list, bytes) caps the work over all calls: each candidate whose
    fixed fields agree with its length costs its length; once spent, the scan gives up.
    """
    pos = start
    while True:
        pos = mm.find(b'\x06', pos, max(total - 9 - _CHUNK_FIXED, pos))
        if pos < 0:
            return None
        (length,) = struct.unpack_from('<Q', mm, pos + 1)
        if _CHUNK_FIXED <= length <= total - pos - 9:
            (clen,) = struct.unpack_from('<I', mm, pos + 9 + 28)
            if clen <= 16 and clen + _CHUNK_FIXED <= length:
                (dlen,) = struct.unpack_from('<Q', mm, pos + 9 + 32 + clen)
                if dlen == length - _CHUNK_FIXED - clen:
                    budget[0] -= length
                    if budget[0] < 0:
                        return None
                    try:
                        chunk_records(_read_chunk(mm[pos + 9:pos + 9 + length]))
                        return pos
                    except CorruptChunk:
                        pass
        pos += 1


class _Result(NamedTuple):
    finished: bool
    used: int
    chunks: int
    topics: Dict[str, int]
    stopped: str
    skipped: List[dict]
    dropped: int


class _Recovery:
    """One pass over a damaged MCAP (an mmap), copying what checks out into a new writer."""

    def __init__(self, mm, total):
        self.mm, self.total = mm, total
        self.writer = None
        self.schemas, self.channels = _summary_definitions(mm, total)   # fallbacks
        self.schema_ids, self.channel_ids, self.channel_topic, self.topics = {}, {}, {}, {}
        self.dropped = 0
        self.scan_budget = [4 * total]       # bytes _next_chunk may examine in all

    def add_channel(self, channel):
        if channel.id in self.channel_ids:
            return True
        sid = 0
        if channel.schema_id:
            if channel.schema_id not in self.schema_ids:
                schema = self.schemas.get(channel.schema_id)
                if schema is None:
                    return False
                self.schema_ids[schema.id] = self.writer.register_schema(
                    schema.name, schema.encoding, schema.data)
            sid = self.schema_ids[channel.schema_id]
        self.channel_ids[channel.id] = self.writer.register_channel(
            channel.topic, channel.message_encoding, sid, dict(channel.metadata))
        self.channel_topic[channel.id] = channel.topic
        self.topics.setdefault(channel.topic, 0)
        return True

    def add_message(self, message):
        if message.channel_id not in self.channel_ids:
            known = self.channels.get(message.channel_id)
            if known is None or not self.add_channel(known):
                self.dropped += 1
                return
        self.writer.add_message(channel_id=self.channel_ids[message.channel_id],
                                log_time=message.log_time, data=message.data,
                                publish_time=message.publish_time, sequence=message.sequence)
        self.topics[self.channel_topic[message.channel_id]] += 1

    def add(self, record):
        if isinstance(record, Schema):
            self.schemas.setdefault(record.id, record)
        elif isinstance(record, Channel):
            self.channels.setdefault(record.id, record)
            self.add_channel(record)
        elif isinstance(record, Message):
            self.add_message(record)

    def run(self, out_f):
        mm, total = self.mm, self.total
        pos, used, chunk_no, kept, finished = len(MAGIC), len(MAGIC), 0, 0, False
        skipped, stopped = [], 'end of file'
        while pos < total:
            try:
                opcode, length = _frame(mm, pos, total)
            except ValueError as exc:
                resume = (_next_chunk(mm, pos + 1, total, self.scan_budget) if self.writer
                          else None)
                if resume is None:
                    stopped = f'cut in the record at byte {pos}: {exc}'
                    break
                chunk = chunk_no if mm[pos] == _OP_CHUNK else None
                chunk_no += chunk is not None
                skipped.append({'chunk': chunk, 'offset': pos, 'end': resume,
                                'reason': f'unreadable: {exc}'})
                pos = resume
                continue
            end = pos + 9 + length
            body = mm[pos + 9:end]
            try:
                if self.writer is None:
                    if opcode != _OP_HEADER:
                        stopped = 'no header record after the magic'
                        break
                    header = Header.read(_strict(body))
                    self.writer = Writer(out_f, compression=CompressionType.NONE)
                    self.writer.start(profile=header.profile, library=header.library)
                elif opcode == _OP_CHUNK:
                    try:
                        chunk = _read_chunk(body)
                        records = chunk_records(chunk)
                    except CorruptChunk as exc:
                        skipped.append({'chunk': chunk_no, 'offset': pos, 'end': end,
                                        'reason': str(exc)})
                    else:
                        plain = Chunk(compression='', data=records, uncompressed_crc=0,
                                      uncompressed_size=len(records),
                                      message_start_time=chunk.message_start_time,
                                      message_end_time=chunk.message_end_time)
                        for item in breakup_chunk(plain):   # kept whole or not at all
                            self.add(item)
                        kept += 1
                    chunk_no += 1
                elif opcode == _OP_SCHEMA:
                    self.add(Schema.read(_strict(body)))
                elif opcode == _OP_CHANNEL:
                    self.add(Channel.read(_strict(body)))
                elif opcode == _OP_MESSAGE:
                    self.add(Message.read(_strict(body), length))
                elif opcode == 0x0C:                                        # Metadata
                    record = Metadata.read(_strict(body))
                    self.writer.add_metadata(record.name, dict(record.metadata))
                elif opcode == 0x09:                                        # Attachment
                    record = Attachment.read(_strict(body))
                    self.writer.add_attachment(record.create_time, record.log_time,
                                               record.name, record.media_type, record.data)
                elif opcode == _OP_DATA_END:
                    stopped = 'end of the data section'
                elif opcode == _OP_FOOTER:
                    finished = mm[end:end + len(MAGIC)] == MAGIC
                    stopped = ('footer (the file was finished)' if finished
                               else f'footer at byte {pos} without the closing magic')
                    used = end
                    break
            except _READ_ERRORS as exc:
                if self.writer is None:
                    stopped = f'unreadable header: {_one_line(exc)}'
                    break
                skipped.append({'chunk': None, 'offset': pos, 'end': end,
                                'reason': f'unreadable record (opcode {opcode:#04x}): '
                                          f'{_one_line(exc)}'})
            pos = used = end
        if self.writer is None:
            return None
        self.writer.finish()
        return _Result(finished, used, kept, self.topics, stopped, skipped, self.dropped)
