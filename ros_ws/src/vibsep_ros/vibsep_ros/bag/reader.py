"""Reading rosbag2 MCAP bags: files, topics and messages in receive-time order.

The order is mcap's ``log_time_order`` (log time, then position in the file). When the chunks of
a file do not overlap in time (every bag the vibsep logger and rosbag2 write), that order is
each chunk's messages sorted in turn, which :func:`_ordered_records` does without mcap's
per-message heap; otherwise mcap orders them. ``sensor_msgs/msg/Imu`` and ``JointState`` messages of
the standard definitions are decoded by :func:`_decode_imu` (one ``struct`` call at fixed offsets)
and :func:`decode_joint_state` instead of mcap_ros2's generic decoder, to the same values; every
other type by mcap_ros2. Either way a
file is read one chunk at a time.
"""

import collections
import dataclasses
import io
import itertools
import struct
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import DecoderNotFoundError, McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, ChunkIndex, Schema
from mcap.stream_reader import get_chunk_data_stream
from mcap.summary import Summary
from mcap_ros2.decoder import DecoderFactory

from vibsep_ros.bag.writer import METADATA_FILE_NAME, parse_qos_profiles, read_metadata_file
from vibsep_ros.interface import DEFAULT_NAMESPACE


class BagReadError(ValueError):
    """A bag that cannot be replayed (missing, cut, not MCAP)."""


@dataclasses.dataclass(frozen=True)
class RecordedTopic:
    """A topic as the bag recorded it."""

    name: str
    type_name: str
    qos_profiles: tuple


def bag_files(bag: str | Path) -> list[Path]:
    """The ``.mcap`` files of a bag, in recording order.

    Parameters
    ----------
    bag : str or Path
        Bag directory (``metadata.yaml`` lists the files) or one ``.mcap`` file.
    """
    bag = Path(bag)
    if bag.is_file():
        return [bag]
    if (bag / METADATA_FILE_NAME).is_file():
        metadata = read_metadata_file(bag)
        files = [bag / name for name in metadata.get('relative_file_paths', [])]
    else:
        files = sorted(bag.glob('*.mcap'))
    if not files:
        raise BagReadError(f'bag {bag}: no .mcap files')
    return files


def recorded_namespace(bag: str | Path) -> str:
    """The namespace a vibsep logger recorded (``custom_data``), else the default one."""
    bag = Path(bag)
    if bag.is_dir() and (bag / METADATA_FILE_NAME).is_file():
        custom = read_metadata_file(bag).get('custom_data') or {}
        if custom.get('namespace'):
            return custom['namespace']
    return DEFAULT_NAMESPACE


# What reading a damaged file (cut, zero-filled, random bytes) raises from mcap and its
# decompressors (lz4.frame raises RuntimeError); each becomes a BagReadError naming the file
# and the repair command.
_DAMAGE_ERRORS = (McapError, ValueError, EOFError, struct.error, zstandard.ZstdError,
                  RuntimeError)


def _damaged(path: Path, error) -> BagReadError:
    detail = str(error) or "the file ends early (empty or cut)"
    return BagReadError(f'{path}: {detail}; if the recorder was killed, run '
                        f'"vibsep bag repair {path.parent}" first')


def _open_reader(path: Path, stream, decoder_factories=()):
    try:
        reader = make_reader(stream, decoder_factories=list(decoder_factories))
        summary = reader.get_summary()
    except _DAMAGE_ERRORS as error:
        raise _damaged(path, error) from error
    if summary is None or summary.statistics is None:
        raise BagReadError(f'{path}: no summary (cut file?); run '
                           f'"vibsep bag repair {path.parent}" first')
    return reader, summary


def _undamaged(path: Path, records):
    """``records`` of ``path``, a damaged record ending them with a BagReadError."""
    try:
        yield from records
    except _DAMAGE_ERRORS as error:
        raise _damaged(path, error) from error


def read_topics(files: Iterable[Path]) -> dict[str, RecordedTopic]:
    """Topics of the bag's files: name -> RecordedTopic (type and offered QoS)."""
    topics = {}
    for path in files:
        with open(path, 'rb') as stream:
            _, summary = _open_reader(path, stream)
            for channel in summary.channels.values():
                schema = summary.schemas.get(channel.schema_id)
                if channel.topic not in topics and schema is not None:
                    topics[channel.topic] = RecordedTopic(
                        channel.topic, schema.name, tuple(parse_qos_profiles(
                            channel.metadata.get('offered_qos_profiles', ''))))
    return topics


def _chunks_in_time_order(summary: Summary, topics: list[str] | None) -> list[ChunkIndex] | None:
    """The chunks that may hold ``topics`` (all: None) by start time, or None if two overlap in time.

    A chunk is skipped as mcap skips it: its message index names none of the topics' channels.
    """
    if not summary.chunk_indexes:
        return None
    wanted = None if topics is None else {
        channel_id for channel_id, channel in summary.channels.items() if channel.topic in topics}
    chunks = sorted((chunk for chunk in summary.chunk_indexes
                     if wanted is None or not chunk.message_index_offsets
                     or wanted.intersection(chunk.message_index_offsets)),
                    key=lambda chunk: (chunk.message_start_time, chunk.chunk_start_offset))
    for before, after in itertools.pairwise(chunks):
        if before.message_end_time > after.message_start_time:
            return None
    return chunks


_RECORD_HEAD = struct.Struct('<BQ')  # opcode, content length
_MESSAGE_HEAD = struct.Struct('<HIQQ')  # channel id, sequence, log time, publish time
_MESSAGE_OPCODE = 0x05


def _chunk_messages(stream, chunk_index: ChunkIndex) -> list[tuple[int, int, int, bytes]]:
    """``(log_time, index, channel_id, data)`` of the Message records of one chunk, in file order."""
    stream.seek(chunk_index.chunk_start_offset + 1 + 8, io.SEEK_SET)
    content, size = get_chunk_data_stream(Chunk.read(ReadDataStream(stream)))
    data = content.read(size)
    messages: list[tuple[int, int, int, bytes]] = []
    position = 0
    while position < size:
        opcode, length = _RECORD_HEAD.unpack_from(data, position)
        position += _RECORD_HEAD.size
        if opcode == _MESSAGE_OPCODE:
            channel_id, _, log_time, _ = _MESSAGE_HEAD.unpack_from(data, position)
            messages.append((log_time, len(messages), channel_id,
                             data[position + _MESSAGE_HEAD.size:position + length]))
        position += length
    if position != size:
        raise McapError(f'a record of the chunk at offset {chunk_index.chunk_start_offset} runs past its end')
    return messages


def _ordered_records(stream, reader, summary: Summary,
                     topics: list[str] | None) -> Iterator[tuple[Channel, int, bytes]]:
    """``(channel, log_time, data)`` of one file's messages in mcap's log-time order (then position)."""
    chunks = _chunks_in_time_order(summary, topics)
    if chunks is None:
        for _, channel, message in reader.iter_messages(topics=topics, log_time_order=True):
            yield channel, message.log_time, message.data
        return
    channels = summary.channels
    for chunk_index in chunks:
        messages = _chunk_messages(stream, chunk_index)
        messages.sort()  # by log time, ties by position
        for log_time, _, channel_id, data in messages:
            channel = channels[channel_id]
            if topics is None or channel.topic in topics:
                yield channel, log_time, data


def iter_messages(files: Iterable[Path],
                  topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, bytes]]:
    """``(topic, log_time_ns, data)`` of the bag's files in receive-time order."""
    wanted = None if topics is None else list(topics)
    for path in files:
        with open(path, 'rb') as stream:
            reader, summary = _open_reader(path, stream)
            for channel, log_time, data in _undamaged(path, _ordered_records(stream, reader, summary, wanted)):
                yield channel.topic, log_time, data


class Time(NamedTuple):
    """``builtin_interfaces/msg/Time``."""

    sec: int
    nanosec: int


class Header(NamedTuple):
    """``std_msgs/msg/Header``."""

    stamp: Time
    frame_id: str


class Quaternion(NamedTuple):
    """``geometry_msgs/msg/Quaternion``."""

    x: float
    y: float
    z: float
    w: float


class Vector3(NamedTuple):
    """``geometry_msgs/msg/Vector3``."""

    x: float
    y: float
    z: float


class Imu(NamedTuple):
    """``sensor_msgs/msg/Imu`` as :func:`_decode_imu` reads it (the fields of mcap_ros2's object)."""

    header: Header
    orientation: Quaternion
    orientation_covariance: list[float]
    angular_velocity: Vector3
    angular_velocity_covariance: list[float]
    linear_acceleration: Vector3
    linear_acceleration_covariance: list[float]


#: The fields (type, name) of each message of the standard ``sensor_msgs/msg/Imu`` definition.
_IMU_DEFINITION = {
    'sensor_msgs/msg/Imu': [
        ('std_msgs/Header', 'header'), ('geometry_msgs/Quaternion', 'orientation'),
        ('float64[9]', 'orientation_covariance'), ('geometry_msgs/Vector3', 'angular_velocity'),
        ('float64[9]', 'angular_velocity_covariance'), ('geometry_msgs/Vector3', 'linear_acceleration'),
        ('float64[9]', 'linear_acceleration_covariance')],
    'geometry_msgs/Quaternion': [('float64', 'x'), ('float64', 'y'), ('float64', 'z'), ('float64', 'w')],
    'geometry_msgs/Vector3': [('float64', 'x'), ('float64', 'y'), ('float64', 'z')],
    'std_msgs/Header': [('builtin_interfaces/Time', 'stamp'), ('string', 'frame_id')],
    'builtin_interfaces/Time': [('int32', 'sec'), ('uint32', 'nanosec')],
}
_CDR_LITTLE_ENDIAN = b'\x00\x01'
_IMU_FLOATS = struct.Struct('<37d')  # orientation to linear_acceleration_covariance
_TIME_AND_LENGTH = struct.Struct('<iII')  # stamp.sec, stamp.nanosec, length of frame_id


class JointState(NamedTuple):
    """``sensor_msgs/msg/JointState`` as :func:`decode_joint_state` reads it."""

    header: Header
    name: list[str]
    position: list[float]
    velocity: list[float]
    effort: list[float]


_JOINT_STATE_DEFINITION = {
    'sensor_msgs/msg/JointState': [('std_msgs/Header', 'header'), ('string[]', 'name'), ('float64[]', 'position'),
                                   ('float64[]', 'velocity'), ('float64[]', 'effort')],
    'std_msgs/Header': _IMU_DEFINITION['std_msgs/Header'],
    'builtin_interfaces/Time': _IMU_DEFINITION['builtin_interfaces/Time'],
}
_UINT32 = struct.Struct('<I')


def _definition_fields(name: str, text: str) -> dict[str, list[tuple[str, str]]]:
    """Message name -> its fields (type, name) of a ``ros2msg`` schema (constants and defaults left out)."""
    fields: dict[str, list[tuple[str, str]]] = collections.defaultdict(list)
    current = name
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if line.startswith('MSG:'):
            current = line[4:].strip()
        elif line and not line.startswith('=') and '=' not in line:
            parts = line.split()
            fields[current].append((parts[0], parts[1]))
    return dict(fields)


def _decode_imu(data: bytes, generic: Callable[[bytes], Any]) -> Any:
    """An ``Imu`` from its little-endian CDR ``data``; another encoding or size: ``generic(data)``."""
    if data[:2] != _CDR_LITTLE_ENDIAN or len(data) < 16:
        return generic(data)
    sec, nanosec, length = _TIME_AND_LENGTH.unpack_from(data, 4)
    start = 16 + length
    start += -(start - 4) % 8  # the float64s align to 8 after the 4-byte encapsulation header
    if length == 0 or len(data) != start + _IMU_FLOATS.size or data[15 + length] != 0:
        return generic(data)
    v = _IMU_FLOATS.unpack_from(data, start)
    return Imu(Header(Time(sec, nanosec), data[16:15 + length].decode()), Quaternion(*v[0:4]), list(v[4:13]),
               Vector3(*v[13:16]), list(v[16:25]), Vector3(*v[25:28]), list(v[28:37]))


def decode_joint_state(data: bytes, generic: Callable[[bytes], Any]) -> Any:
    """A ``JointState`` from its little-endian CDR ``data``; another encoding or a bad size: ``generic(data)``.

    About a third of the time of rclpy's deserialization: the live readers of the 200 Hz joint
    states take their bytes and call this too."""
    if data[:2] != _CDR_LITTLE_ENDIAN or len(data) < 16:
        return generic(data)
    sec, nanosec, length = _TIME_AND_LENGTH.unpack_from(data, 4)
    frame_end = 16 + length
    try:
        frame_id = data[16:frame_end - 1].decode()
        position = frame_end + -(frame_end - 4) % 4
        count, = _UINT32.unpack_from(data, position)
        position += 4
        names = []
        for _ in range(count):
            position += -(position - 4) % 4
            size, = _UINT32.unpack_from(data, position)
            names.append(data[position + 4:position + 3 + size].decode())
            position += 4 + size
        arrays = []
        for _ in range(3):
            position += -(position - 4) % 4
            count, = _UINT32.unpack_from(data, position)
            position += 4
            if count:
                position += -(position - 4) % 8
            arrays.append(list(struct.unpack_from(f'<{count}d', data, position)))
            position += 8 * count
    except (struct.error, UnicodeDecodeError):
        return generic(data)
    if position != len(data) or length == 0:
        return generic(data)
    return JointState(Header(Time(sec, nanosec), frame_id), names, *arrays)


#: Fast decoders by ROS type: (the standard definition's fields, the decoder).
_FAST_DECODERS = {'sensor_msgs/msg/Imu': (_IMU_DEFINITION, _decode_imu),
                  'sensor_msgs/msg/JointState': (_JOINT_STATE_DEFINITION, decode_joint_state)}


def _decoder(factory: DecoderFactory, channel: Channel, schema: Schema | None) -> Callable[[bytes], Any]:
    """The decoder of ``channel``'s messages: of :data:`_FAST_DECODERS` for their standard definitions,
    else mcap_ros2's."""
    generic = factory.decoder_for(channel.message_encoding, schema)
    if generic is None:
        raise DecoderNotFoundError(f'no decoder for message encoding {channel.message_encoding}, schema {schema}')
    if schema is None or schema.name not in _FAST_DECODERS:
        return generic
    definition, fast = _FAST_DECODERS[schema.name]
    if (schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
            and _definition_fields(schema.name, schema.data.decode(errors='replace')) == definition):
        return lambda data: fast(data, generic)
    return generic


def iter_decoded_messages(files: Iterable[Path],
                          topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, Any]]:
    """``(topic, log_time_ns, message)`` decoded from the bag's own definitions (mcap_ros2).

    ``sensor_msgs/msg/Imu`` and ``JointState`` of the standard definitions come as :class:`Imu` and
    :class:`JointState` named tuples with the fields and values mcap_ros2 gives.
    """
    wanted = None if topics is None else list(topics)
    factory = DecoderFactory()
    for path in files:
        with open(path, 'rb') as stream:
            reader, summary = _open_reader(path, stream)
            decoders: dict[int, Callable[[bytes], Any]] = {}
            for channel, log_time, data in _undamaged(path, _ordered_records(stream, reader, summary, wanted)):
                decode = decoders.get(channel.id)
                if decode is None:
                    decode = decoders[channel.id] = _decoder(
                        factory, channel, summary.schemas.get(channel.schema_id))
                yield channel.topic, log_time, decode(data)


def message_count(files: Iterable[Path]) -> int:
    """Messages in the bag's files (from their summaries)."""
    total = 0
    for path in files:
        with open(path, 'rb') as stream:
            _, summary = _open_reader(path, stream)
            total += summary.statistics.message_count
    return total
