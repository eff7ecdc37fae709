"""``vibsep bag repair BAG``: make a bag cut by a hard stop readable again.

vibsep's logger leaves a finished file after every flush, so a killed logger needs no repair;
but a power loss or a full disk in the middle of a write, or another writer (``ros2 bag
record``) killed before finishing, leaves an ``.mcap`` file without a valid summary and
footer, which ``rosbags`` and ``mcap``'s indexed reader refuse. The repair reads the file
sequentially (``mcap.stream_reader.StreamReader``) up to the last whole chunk, writes those
records into a finished file (the cut original is kept beside it as ``<name>.mcap.cut``), and
rebuilds ``metadata.yaml`` from the files. Finished files are left as they are.
"""

import argparse
import dataclasses
import os
import struct
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Header, McapRecord as Record, Message, Metadata, Schema, Statistics
from mcap.stream_reader import StreamReader
from mcap.summary import Summary
from mcap.writer import CompressionType, Writer

from vibsep_core.exit_codes import EXIT_USAGE
from vibsep_ros.bag.writer import FileRecord, TopicRecord, bag_metadata, parse_qos_profiles, write_metadata_file

CUT_SUFFIX = '.cut'
# What a sequential read of a file cut at an arbitrary byte raises.
_CUT_ERRORS = (McapError, struct.error, EOFError, ValueError, zstandard.ZstdError)


@dataclasses.dataclass
class FileReport:
    """Outcome for one ``.mcap`` file."""

    path: str
    repaired: bool
    messages: int


@dataclasses.dataclass
class RepairReport:
    """Outcome for a bag: per-file results and the total message count."""

    files: list[FileReport]

    @property
    def messages(self) -> int:
        return sum(f.messages for f in self.files)

    def __str__(self) -> str:
        lines = [f'{f.path}: {"repaired" if f.repaired else "intact"}, {f.messages} messages'
                 for f in self.files]
        return '\n'.join([*lines, f'total: {self.messages} messages'])


def _is_finished(path: Path) -> bool:
    try:
        with open(path, 'rb') as stream:
            summary = make_reader(stream).get_summary()
            return summary is not None and summary.statistics is not None
    except _CUT_ERRORS:
        return False


def _summary(path: Path) -> tuple[Summary, Statistics]:
    """The summary of a finished file and its statistics; ValueError if it has none."""
    with open(path, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    if summary is None or summary.statistics is None:
        raise ValueError(f'{path}: no summary statistics (not a finished MCAP file)')
    return summary, summary.statistics


def _whole_records(path: Path) -> Iterator[Record]:
    """Records of ``path`` in file order, stopping silently at the cut."""
    with open(path, 'rb') as stream:
        records = StreamReader(stream, validate_crcs=True).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except _CUT_ERRORS:
                # The cut: everything before it was whole.
                return
            yield record


def repair_file(path: str | os.PathLike[str]) -> FileReport:
    """Rewrite a cut ``.mcap`` file as a finished one; keep the original as ``.mcap.cut``.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file.

    Returns
    -------
    FileReport
        Whether it needed repair and how many messages it holds now.

    Raises
    ------
    ValueError
        If the file has no valid MCAP header at all.
    """
    path = Path(path)
    if _is_finished(path):
        _, statistics = _summary(path)
        return FileReport(path.name, False, statistics.message_count)
    temporary = path.with_name(path.name + '.tmp')
    messages = 0
    schema_ids, channel_ids = {}, {}
    with open(temporary, 'wb') as stream:
        writer = None
        for record in _whole_records(path):
            if isinstance(record, Header):
                writer = Writer(stream, compression=CompressionType.ZSTD)
                writer.start(profile=record.profile, library=record.library)
            elif writer is None:
                break
            elif isinstance(record, Schema) and record.id not in schema_ids:
                schema_ids[record.id] = writer.register_schema(
                    record.name, record.encoding, record.data)
            elif isinstance(record, Channel) and record.id not in channel_ids:
                channel_ids[record.id] = writer.register_channel(
                    record.topic, record.message_encoding, schema_ids.get(record.schema_id, 0),
                    record.metadata)
            elif isinstance(record, Message) and record.channel_id in channel_ids:
                writer.add_message(channel_ids[record.channel_id], record.log_time,
                                   record.data, record.publish_time, record.sequence)
                messages += 1
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, record.metadata)
        if writer is None:
            temporary.unlink()
            raise ValueError(f'{path}: not an MCAP file (no valid header), cannot repair')
        writer.finish()
    os.replace(path, path.with_name(path.name + CUT_SUFFIX))
    os.replace(temporary, path)
    return FileReport(path.name, True, messages)


def _bag_files(bag_dir: Path) -> list[Path]:
    def index(p: Path) -> int:
        suffix = p.stem.rsplit('_', 1)[-1]
        return int(suffix) if suffix.isdigit() else -1
    return sorted(bag_dir.glob('*.mcap'), key=lambda p: (index(p), p.name))


def rebuild_metadata(bag_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """Rebuild ``metadata.yaml`` of a bag directory from its (finished) ``.mcap`` files."""
    bag_dir = Path(bag_dir)
    topics: dict[str, TopicRecord] = {}
    files = []
    for path in _bag_files(bag_dir):
        file_record = FileRecord(path.name)
        summary, statistics = _summary(path)
        for channel in summary.channels.values():
            if channel.topic not in topics:
                schema = summary.schemas.get(channel.schema_id)
                topics[channel.topic] = TopicRecord(
                    channel.topic, schema.name if schema else '',
                    parse_qos_profiles(channel.metadata.get('offered_qos_profiles', '')),
                    channel.metadata.get('topic_type_hash', ''),
                    channel.message_encoding)
        for channel_id, count in statistics.channel_message_counts.items():
            topics[summary.channels[channel_id].topic].message_count += count
        if statistics.message_count:
            file_record.start_ns = statistics.message_start_time
            file_record.end_ns = statistics.message_end_time
            file_record.message_count = statistics.message_count
        files.append(file_record)
    metadata = bag_metadata(list(topics.values()), files)
    write_metadata_file(bag_dir, metadata)
    return metadata


def repair_bag(bag_dir: str | os.PathLike[str]) -> RepairReport:
    """Repair every cut file of a bag directory and rebuild its ``metadata.yaml``.

    Parameters
    ----------
    bag_dir : str or Path
        A rosbag2 bag directory (or a single ``.mcap`` file's directory).

    Raises
    ------
    ValueError
        If ``bag_dir`` is not a directory holding ``.mcap`` files.
    """
    bag_dir = Path(bag_dir)
    paths = _bag_files(bag_dir) if bag_dir.is_dir() else []
    if not paths:
        raise ValueError(f'bag {bag_dir}: not a directory with .mcap files')
    report = RepairReport([repair_file(p) for p in paths])
    rebuild_metadata(bag_dir)
    return report


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``vibsep bag repair``."""
    parser.add_argument('bag', type=Path, help='bag directory to repair')


def run(args: argparse.Namespace) -> int:
    """Run ``vibsep bag repair`` with parsed ``args``; returns the exit code."""
    try:
        report = repair_bag(args.bag)
    except (ValueError, OSError) as error:
        print(f'vibsep bag repair: {error}', file=sys.stderr)
        return EXIT_USAGE
    print(report)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``vibsep bag repair`` as a program: parse ``argv`` (default ``sys.argv[1:]``) and run it."""
    parser = argparse.ArgumentParser(prog='vibsep bag repair', description=__doc__)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
