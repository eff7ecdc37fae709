"""Continue a bag a writer left behind (a killed logger restarted): its topics and files so far.

The killed writer's ``metadata.yaml`` gives the topics (type, offered QoS, type hash) and the
files; each file's own MCAP summary (complete up to its last flush, see
:mod:`vibsep_ros.bag.writer`) gives its messages per topic and its time span, so the
counts of the continued bag are those of the files as they are, even if the writer was killed
between a flush and its metadata update. A file whose summary cannot be read (cut in the
middle of a write; ``vibsep bag repair`` mends it) keeps the counts ``metadata.yaml`` gave it.
"""

import dataclasses
import re
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader

from vibsep_ros.bag.writer import FileRecord, QosProfile, TopicRecord, read_metadata_file


@dataclasses.dataclass
class ResumedBag:
    """What a :class:`~vibsep_ros.bag.writer.BagWriter` needs to continue a bag."""

    topics: dict  # name -> TopicRecord, counts over the files left
    files: list  # FileRecord of each file on disk, in order
    sizes: dict  # file name -> bytes
    next_index: int  # number of the next split file (<dir>_<n>.mcap)


def _file_counts(path, record):
    """Fill ``record`` (a FileRecord) from the MCAP summary of ``path``; False if unreadable."""
    try:
        with open(path, 'rb') as stream:
            summary = make_reader(stream).get_summary()
    except (McapError, OSError, ValueError, EOFError):
        return False
    if summary is None or summary.statistics is None:
        return False
    statistics = summary.statistics
    topics = {channel_id: channel.topic for channel_id, channel in summary.channels.items()}
    record.topic_counts = {topics[channel_id]: count for channel_id, count
                           in statistics.channel_message_counts.items() if count}
    record.message_count = statistics.message_count
    if statistics.message_count:
        record.start_ns, record.end_ns = statistics.message_start_time, statistics.message_end_time
    return True


def resume_bag(bag_dir):
    """The state of the bag in ``bag_dir`` for appending split files to it.

    Raises
    ------
    ValueError
        ``metadata.yaml`` is missing entries or not a rosbag2 metadata file.
    OSError
        It cannot be read.
    """
    bag_dir = Path(bag_dir)
    metadata = read_metadata_file(bag_dir)
    try:
        topics = {}
        for entry in metadata.get('topics_with_message_count') or []:
            topic = entry['topic_metadata']
            topics[topic['name']] = TopicRecord(
                topic['name'], topic['type'],
                [QosProfile.from_yaml_dict(q) for q in topic.get('offered_qos_profiles') or []],
                topic.get('type_description_hash', ''),
                topic.get('serialization_format', 'cdr'), int(entry['message_count']))
        listed = {entry['path']: entry for entry in metadata.get('files') or []}
    except (KeyError, TypeError) as error:
        raise ValueError(f'{bag_dir}/metadata.yaml: not a rosbag2 metadata file ({error!r} '
                         f'missing or malformed)') from None
    pattern = re.compile(rf'{re.escape(bag_dir.name)}_(\d+)\.mcap')
    on_disk = sorted((int(m.group(1)), p.name) for p in bag_dir.iterdir()
                     if (m := pattern.fullmatch(p.name)))
    files, sizes, read = [], {}, {}
    for _, name in on_disk:
        if name not in listed:
            continue  # opened by the killed writer but never listed: not part of the bag
        entry = listed[name]
        record = FileRecord(name, int(entry['starting_time']['nanoseconds_since_epoch']),
                            int(entry['starting_time']['nanoseconds_since_epoch'])
                            + int(entry['duration']['nanoseconds']), int(entry['message_count']))
        read[name] = _file_counts(bag_dir / name, record)
        if record.message_count == 0:
            record.start_ns = record.end_ns = None
        files.append(record)
        sizes[name] = (bag_dir / name).stat().st_size
    if files and all(read.values()):
        for topic in topics.values():
            topic.message_count = sum(f.topic_counts.get(topic.name, 0) for f in files)
    return ResumedBag(topics, files, sizes, on_disk[-1][0] + 1 if on_disk else 0)
