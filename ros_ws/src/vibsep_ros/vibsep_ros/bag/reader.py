"""Reading rosbag2 MCAP bags: files, topics and messages in receive-time order."""

import dataclasses
import struct
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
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


def iter_messages(files: Iterable[Path],
                  topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, bytes]]:
    """``(topic, log_time_ns, data)`` of the bag's files in receive-time order."""
    for path in files:
        with open(path, 'rb') as stream:
            reader, _ = _open_reader(path, stream)
            for _, channel, message in _undamaged(path, reader.iter_messages(
                    topics=topics, log_time_order=True)):
                yield channel.topic, message.log_time, message.data


def iter_decoded_messages(files: Iterable[Path],
                          topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, Any]]:
    """``(topic, log_time_ns, message)`` decoded from the bag's own definitions (mcap_ros2)."""
    for path in files:
        with open(path, 'rb') as stream:
            reader, _ = _open_reader(path, stream, [DecoderFactory()])
            for _, channel, message, decoded in _undamaged(path, reader.iter_decoded_messages(
                    topics=topics, log_time_order=True)):
                yield channel.topic, message.log_time, decoded


def message_count(files: Iterable[Path]) -> int:
    """Messages in the bag's files (from their summaries)."""
    total = 0
    for path in files:
        with open(path, 'rb') as stream:
            _, summary = _open_reader(path, stream)
            total += summary.statistics.message_count
    return total
