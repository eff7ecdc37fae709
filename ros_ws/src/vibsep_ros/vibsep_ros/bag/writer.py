"""rosbag2-compatible MCAP bag writer (no rclpy needed).

A bag is a directory ``<dir>`` holding ``metadata.yaml`` (``rosbag2_bagfile_information``,
version 9, as ``ros2 bag record -s mcap`` writes it in Jazzy) and ``<dir>_0.mcap``,
``<dir>_1.mcap`` ... Each MCAP file has profile ``ros2``, one ``ros2msg`` schema per message
type holding the full definition text (dependencies appended after a line of 80 ``=`` and
``MSG: pkg/Type``, read from the installed ``.msg`` files), one ``cdr`` channel per topic with
``offered_qos_profiles`` and ``topic_type_hash`` metadata, zstd chunks, and, when finished, the
``rosbag2`` metadata record.

Retention (``retain_bytes``, ``retain_duration``): once the bag's files together hold more
bytes, or the oldest finished file ended longer ago than the duration before the newest
message, the oldest finished files are deleted, whole, and ``metadata.yaml`` lists only the
files left with their counts (topics with no message left stay listed with count 0). The file
being written is never deleted, so the limit holds to within one split file.

Hard-stop safety: a chunk is closed and written whenever it holds ``chunk_size`` bytes or
``flush_interval`` seconds have passed since the last flush, together with a complete end of
file (:mod:`vibsep_ros.bag.mcap_file`), and ``metadata.yaml`` is rewritten (atomically)
right after. After SIGKILL the bag opens directly with everything but the last
``flush_interval``; after a power loss in the middle of a write, ``vibsep bag repair``
(:mod:`vibsep_ros.bag.repair`) turns the cut file back into a finished one.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import re
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader

from vibsep_ros.bag.mcap_file import FILE_MODE, McapFile

METADATA_FILE_NAME = 'metadata.yaml'
METADATA_VERSION = 9
ROS_DISTRO = 'jazzy'
STORAGE_IDENTIFIER = 'mcap'
MCAP_PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
DEFINITION_SEPARATOR = '=' * 80
LIBRARY = 'vibsep bag_writer'

# rmw's RMW_DURATION_INFINITE as rosbag2 stores it: {sec: 9223372036, nsec: 854775807}.
INFINITE_DURATION_NS = 2**63 - 1

_PRIMITIVE_TYPES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'})
# Same field-type rule as rosbag2_storage_mcap's message definition cache: the first word of a
# line, optionally followed by an array suffix.
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_TYPE_NAME = re.compile(r'^([a-zA-Z][a-zA-Z0-9_]*)/(?:msg/)?([a-zA-Z][a-zA-Z0-9_]*)$')


class MessageDefinitionError(ValueError):
    """A message type whose ``.msg`` definition cannot be found or parsed."""


class BagWriteError(OSError):
    """Writing the bag failed (disk full, unwritable path, ...); the data written so far stays."""


def _split_type_name(type_name: str) -> tuple[str, str]:
    match = _TYPE_NAME.match(type_name)
    if match is None:
        raise MessageDefinitionError(
            f'message type {type_name!r}: expected "pkg/msg/Type" or "pkg/Type"')
    return match.group(1), match.group(2)


def _share_directories() -> list[Path]:
    """The ``share`` directories of ``$AMENT_PREFIX_PATH``, or of ``sys.prefix`` when it is unset.

    Unsourced (a laptop with the venv alone) ``AMENT_PREFIX_PATH`` is unset, while the ROS
    wheels install the ``.msg`` files into the environment's own ``share``.
    """
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '') or sys.prefix
    return [Path(p) / 'share' for p in prefixes.split(os.pathsep) if p]


def _interface_file(type_name: str, suffix: str) -> Path:
    package, name = _split_type_name(type_name)
    for share in _share_directories():
        candidate = share / package / 'msg' / f'{name}{suffix}'
        if candidate.is_file():
            return candidate
    raise MessageDefinitionError(
        f'message type {type_name!r}: no {package}/msg/{name}{suffix} under AMENT_PREFIX_PATH '
        f'share directories {[str(s) for s in _share_directories()]}')


@functools.cache
def message_definition(type_name: str) -> str:
    """Full ``ros2msg`` definition text of a message type, as rosbag2 stores it in MCAP.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type`` (or ``pkg/Type``).

    Returns
    -------
    str
        The type's ``.msg`` text followed, depth first in sorted order, by each dependency
        not yet listed: a newline, 80 ``=``, ``MSG: pkg/Type`` and its ``.msg`` text.

    Raises
    ------
    MessageDefinitionError
        If a ``.msg`` file is missing from every ``$AMENT_PREFIX_PATH/share``.
    """
    seen: set[str] = set()

    def expand(name: str) -> str:
        package, _ = _split_type_name(name)
        text = _interface_file(name, '.msg').read_text(encoding='utf-8')
        result = text
        for dependency in _dependencies(text, package):
            if dependency not in seen:
                seen.add(dependency)
                result += f'\n{DEFINITION_SEPARATOR}\nMSG: {dependency}\n' + expand(dependency)
        return result

    return expand(type_name)


def _dependencies(text: str, package: str) -> list[str]:
    found = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVE_TYPES:
            continue
        found.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(found)


@functools.cache
def type_description_hash(type_name: str) -> str:
    """RIHS01 type hash of an installed message type (from its generated ``.json``)."""
    description = json.loads(_interface_file(type_name, '.json').read_text(encoding='utf-8'))
    return description['type_hashes'][0]['hash_string']


def _duration_yaml(nanoseconds: int) -> dict[str, int]:
    return {'sec': nanoseconds // 1_000_000_000, 'nsec': nanoseconds % 1_000_000_000}


@dataclasses.dataclass(frozen=True)
class QosProfile:
    """One offered QoS profile in rosbag2's metadata v9 vocabulary.

    Policy values are rmw's lower-case names (``keep_last``, ``reliable``, ``best_effort``,
    ``transient_local``, ``volatile``, ``automatic``, ``unknown`` ...); durations in ns,
    ``INFINITE_DURATION_NS`` for infinite.
    """

    history: str = 'keep_last'
    depth: int = 10
    reliability: str = 'reliable'
    durability: str = 'volatile'
    deadline_ns: int = INFINITE_DURATION_NS
    lifespan_ns: int = INFINITE_DURATION_NS
    liveliness: str = 'automatic'
    liveliness_lease_duration_ns: int = INFINITE_DURATION_NS
    avoid_ros_namespace_conventions: bool = False

    def as_yaml_dict(self) -> dict:
        """The mapping rosbag2 writes for this profile (same keys, same order)."""
        return {
            'history': self.history,
            'depth': self.depth,
            'reliability': self.reliability,
            'durability': self.durability,
            'deadline': _duration_yaml(self.deadline_ns),
            'lifespan': _duration_yaml(self.lifespan_ns),
            'liveliness': self.liveliness,
            'liveliness_lease_duration': _duration_yaml(self.liveliness_lease_duration_ns),
            'avoid_ros_namespace_conventions': self.avoid_ros_namespace_conventions,
        }

    @classmethod
    def from_yaml_dict(cls, data: Mapping) -> QosProfile:
        """Inverse of :meth:`as_yaml_dict` (also accepts rosbag2's older integer policies)."""
        def policy(key: str, names: Sequence[str]) -> str:
            value = data[key]
            return names[value] if isinstance(value, int) else str(value)

        def duration(key: str) -> int:
            return int(data[key]['sec']) * 1_000_000_000 + int(data[key]['nsec'])

        return cls(
            history=policy('history', ('system_default', 'keep_last', 'keep_all', 'unknown')),
            depth=int(data['depth']),
            reliability=policy(
                'reliability', ('system_default', 'reliable', 'best_effort', 'unknown')),
            durability=policy(
                'durability', ('system_default', 'transient_local', 'volatile', 'unknown')),
            deadline_ns=duration('deadline'),
            lifespan_ns=duration('lifespan'),
            liveliness=policy(
                'liveliness', ('system_default', 'automatic', 'manual_by_node',
                               'manual_by_topic', 'unknown')),
            liveliness_lease_duration_ns=duration('liveliness_lease_duration'),
            avoid_ros_namespace_conventions=bool(data['avoid_ros_namespace_conventions']),
        )


# libyaml's emitter writes the same text as PyYAML's, five times faster: metadata.yaml is
# rewritten at every flush.
_YAML_DUMPER = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)


def _dump_yaml(data) -> str:
    return yaml.dump(data, Dumper=_YAML_DUMPER, default_flow_style=False, sort_keys=False)


def qos_profiles_yaml(profiles: Sequence[QosProfile]) -> str:
    """The ``offered_qos_profiles`` channel metadata string, a YAML sequence as rosbag2 dumps it."""
    if not profiles:
        return ''
    return _dump_yaml([p.as_yaml_dict() for p in profiles]).rstrip('\n')


def parse_qos_profiles(text: str) -> list[QosProfile]:
    """Parse an ``offered_qos_profiles`` string (channel metadata) back into profiles."""
    if not text.strip():
        return []
    return [QosProfile.from_yaml_dict(p) for p in yaml.safe_load(text)]


@dataclasses.dataclass
class TopicRecord:
    """A topic of the bag: its metadata and how many messages were written."""

    name: str
    type_name: str
    offered_qos_profiles: list[QosProfile]
    type_hash: str
    serialization_format: str = MESSAGE_ENCODING
    message_count: int = 0

    def metadata_entry(self) -> dict:
        return {
            'topic_metadata': {
                'name': self.name,
                'type': self.type_name,
                'serialization_format': self.serialization_format,
                'offered_qos_profiles': [p.as_yaml_dict() for p in self.offered_qos_profiles],
                'type_description_hash': self.type_hash,
            },
            'message_count': self.message_count,
        }


@dataclasses.dataclass
class FileRecord:
    """One ``.mcap`` file of the bag: receive-time span (ns) and message count."""

    path: str
    start_ns: int | None = None
    end_ns: int | None = None
    message_count: int = 0
    # Messages per topic in this file (what deleting it takes from the topics' counts).
    topic_counts: dict = dataclasses.field(default_factory=dict)

    def add(self, log_time_ns: int, topic: str) -> None:
        # Comparisons rather than min() and max(): this runs for every message.
        if self.start_ns is None or log_time_ns < self.start_ns:
            self.start_ns = log_time_ns
        if self.end_ns is None or log_time_ns > self.end_ns:
            self.end_ns = log_time_ns
        self.message_count += 1
        counts = self.topic_counts
        counts[topic] = counts.get(topic, 0) + 1

    def metadata_entry(self) -> dict:
        return {
            'path': self.path,
            'starting_time': {'nanoseconds_since_epoch': self.start_ns or 0},
            'duration': {'nanoseconds': (self.end_ns or 0) - (self.start_ns or 0)},
            'message_count': self.message_count,
        }


def bag_metadata(topics: Sequence[TopicRecord], files: Sequence[FileRecord],
                 custom_data: Mapping[str, str] | None = None) -> dict:
    """The ``rosbag2_bagfile_information`` mapping (version 9) of a bag.

    Parameters
    ----------
    topics : sequence of TopicRecord
        Topics with their message counts.
    files : sequence of FileRecord
        The bag's files in order, with receive-time spans in ns.
    custom_data : mapping of str to str, optional
        Free key-value data (rosbag2's ``custom_data``).
    """
    starts = [f.start_ns for f in files if f.start_ns is not None]
    ends = [f.end_ns for f in files if f.end_ns is not None]
    start = min(starts) if starts else 0
    return {
        'version': METADATA_VERSION,
        'storage_identifier': STORAGE_IDENTIFIER,
        'duration': {'nanoseconds': (max(ends) - start) if ends else 0},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(f.message_count for f in files),
        'topics_with_message_count': [t.metadata_entry() for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f.path for f in files],
        'files': [f.metadata_entry() for f in files],
        'custom_data': dict(custom_data or {}),
        'ros_distro': ROS_DISTRO,
    }


#: First digits of the stand-ins for a document's integers in a :class:`MetadataTemplate`'s dump:
#: 19-digit numbers (below 2**63) that no field of a bag's metadata holds.
_STAND_IN_BASE = 7_306_151_948_262_700_000
_STAND_IN = re.compile(r'7306151948262\d{6}')


def _integers_and_layout(node: Any, integers: list[int], layout: list[Any]) -> None:
    """Append ``node``'s integers (depth first) to ``integers`` and everything else to ``layout``."""
    if isinstance(node, int) and not isinstance(node, bool):
        integers.append(node)
        layout.append(int)
    elif isinstance(node, dict):
        layout.append(dict)
        for key, value in node.items():
            layout.append(key)
            _integers_and_layout(value, integers, layout)
        layout.append(len(node))
    elif isinstance(node, list):
        layout.append(list)
        for value in node:
            _integers_and_layout(value, integers, layout)
        layout.append(len(node))
    else:
        layout.append(node)


def _with_stand_ins(node: Any, count: list[int]) -> Any:
    """``node`` with its integers replaced by ``_STAND_IN_BASE + i``, in the order of the walk."""
    if isinstance(node, int) and not isinstance(node, bool):
        count[0] += 1
        return _STAND_IN_BASE + count[0] - 1
    if isinstance(node, dict):
        return {key: _with_stand_ins(value, count) for key, value in node.items()}
    if isinstance(node, list):
        return [_with_stand_ins(value, count) for value in node]
    return node


class MetadataTemplate:
    """The YAML text of documents that differ only in their integers, dumped once per layout.

    A recording bag's ``metadata.yaml`` changes at a flush only in its counts and times, while
    dumping it through the YAML emitter took about 8 ms of the logger's time each 0.5 s. The
    template dumps a document once with stand-ins for its integers and fills the numbers into
    that text; a document of another layout (a topic or a file more, other strings) is dumped
    again.
    """

    def __init__(self) -> None:
        self._layout: tuple[Any, ...] | None = None
        self._pieces: list[str] = []

    def render(self, document: Mapping) -> str:
        """The text ``yaml.dump`` gives for ``document`` (block style, keys in order)."""
        integers: list[int] = []
        layout: list[Any] = []
        _integers_and_layout(dict(document), integers, layout)
        key = tuple(layout)
        if key != self._layout:
            text = _dump_yaml(_with_stand_ins(dict(document), [0]))
            self._pieces = _STAND_IN.split(text)
            self._layout = key
            if len(self._pieces) != len(integers) + 1:
                raise ValueError(f'metadata template: {len(integers)} integers, '
                                 f'{len(self._pieces) - 1} stand-ins in the dump')
        parts = [self._pieces[0]]
        for value, piece in zip(integers, self._pieces[1:], strict=True):
            parts.append(str(value))
            parts.append(piece)
        return ''.join(parts)


DIRECTORY_MODE = 0o755  # with FILE_MODE: readable by everyone, writable by the owner


def open_recording_file(path: str | os.PathLike[str], mode: str = 'w', **kwargs: Any) -> IO[Any]:
    """``open(path, mode)`` for a new recording file, created with :data:`FILE_MODE`."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, FILE_MODE)
    os.fchmod(fd, FILE_MODE)
    return os.fdopen(fd, mode, **kwargs)


def write_metadata_file(bag_dir: Path, metadata: Mapping,
                        template: MetadataTemplate | None = None) -> None:
    """Write ``metadata.yaml`` atomically (temporary file, fsync, rename).

    ``template``, when given, makes the text (the same as the YAML dump, faster for a bag
    rewritten at every flush)."""
    target = Path(bag_dir) / METADATA_FILE_NAME
    temporary = target.with_name(METADATA_FILE_NAME + '.tmp')
    document = {'rosbag2_bagfile_information': dict(metadata)}
    text = _dump_yaml(document) if template is None else template.render(document)
    try:
        with open_recording_file(temporary, 'w', encoding='utf-8') as stream:
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, target)
    except OSError as error:
        raise BagWriteError(error.errno, f'cannot write {target}: {error.strerror}') from error


def read_metadata_file(bag_dir: Path) -> dict:
    """The ``rosbag2_bagfile_information`` mapping of a bag directory's ``metadata.yaml``."""
    path = Path(bag_dir) / METADATA_FILE_NAME
    with open(path, encoding='utf-8') as stream:
        document = yaml.safe_load(stream)
    if not isinstance(document, dict) or 'rosbag2_bagfile_information' not in document:
        raise ValueError(f'{path}: no rosbag2_bagfile_information mapping')
    return document['rosbag2_bagfile_information']


# -- continuing a bag a killed writer left behind (a restarted logger) --------------------
#
# The killed writer's ``metadata.yaml`` gives the topics (type, offered QoS, type hash) and the
# files; each file's own MCAP summary (complete up to its last flush) gives its messages per
# topic and its time span, so the
# counts of the continued bag are those of the files as they are, even if the writer was killed
# between a flush and its metadata update. A file whose summary cannot be read (cut in the
# middle of a write; ``vibsep bag repair`` mends it) keeps the counts ``metadata.yaml`` gave it.


@dataclasses.dataclass
class ResumedBag:
    """What a :class:`BagWriter` needs to continue a bag."""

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


def resume_bag(bag_dir: str | os.PathLike[str]) -> ResumedBag:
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


class BagWriter:
    """Write a rosbag2 MCAP bag directory that survives a hard stop.

    Parameters
    ----------
    path : str or Path
        Bag directory to create; must not exist or be empty.
    max_bagfile_size : int
        Start a new ``.mcap`` file once the current one holds this many bytes (0: never).
    max_bagfile_duration : float
        Start a new file once a message's receive time is this many seconds after the
        current file's first message (0: never).
    chunk_size : int
        Uncompressed bytes of messages after which a chunk is closed and written.
    flush_interval : float
        Seconds after which a partly filled chunk is written anyway; bounds what a SIGKILL
        loses. :meth:`flush_if_due` should be called at least this often when idle.
    fsync : bool
        Also ``fsync`` each flush, so the data survives power loss, not only a killed process.
    retain_bytes : int
        Delete the oldest finished files while all files hold more bytes than this (0: keep
        everything). Needs a split limit.
    retain_duration : float
        Delete the oldest finished files that ended more than this many seconds of receive
        time before the newest message (0: keep everything). Needs a split limit.
    custom_data : mapping of str to str, optional
        Stored as rosbag2 ``custom_data`` in the metadata.
    append : bool
        If ``path`` holds a bag (``metadata.yaml``), continue it with a new split file
        (:func:`resume_bag`) instead of refusing the non-empty directory.

    Raises
    ------
    BagWriteError
        If the directory cannot be created or written.
    ValueError
        On a non-empty directory or an out-of-range setting.
    """

    def __init__(self, path: str | os.PathLike[str], *, max_bagfile_size: int = 0, max_bagfile_duration: float = 0.0,
                 chunk_size: int = 1024 * 1024, flush_interval: float = 0.5, fsync: bool = True,
                 retain_bytes: int = 0, retain_duration: float = 0.0,
                 custom_data: Mapping[str, str] | None = None, append: bool = False) -> None:
        if max_bagfile_size < 0:
            raise ValueError(f'max_bagfile_size: must be >= 0 bytes (got {max_bagfile_size})')
        if max_bagfile_duration < 0:
            raise ValueError(
                f'max_bagfile_duration: must be >= 0 s (got {max_bagfile_duration})')
        if chunk_size < 1024:
            raise ValueError(f'chunk_size: must be >= 1024 bytes (got {chunk_size})')
        if not 0 < flush_interval <= 60:
            raise ValueError(f'flush_interval: must be in (0, 60] s (got {flush_interval})')
        if retain_bytes < 0 or not retain_duration >= 0:
            raise ValueError(f'retain_bytes, retain_duration: must be >= 0 (got {retain_bytes} '
                             f'bytes, {retain_duration} s)')
        if (retain_bytes or retain_duration) and not (max_bagfile_size or max_bagfile_duration):
            raise ValueError('retain_bytes, retain_duration: files are deleted whole, so '
                             'max_bagfile_size or max_bagfile_duration must be > 0')
        self.path = Path(path)
        self._max_size = int(max_bagfile_size)
        self._max_duration_ns = int(max_bagfile_duration * 1e9)
        self._chunk_size = int(chunk_size)
        self._flush_interval_ns = int(flush_interval * 1e9)
        self._fsync = fsync
        self._retain_bytes = int(retain_bytes)
        self._retain_duration_ns = int(retain_duration * 1e9)
        # Sizes of the finished files, bytes, by name (the open one is asked for its own).
        self._finished_sizes: dict[str, int] = {}
        self.deleted_files = 0
        self._files_opened = 0
        self.deleted_messages = 0
        self._custom_data = dict(custom_data or {})
        self._topics: dict[str, TopicRecord] = {}
        self._files: list[FileRecord] = []
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._file: McapFile  # the file being written, from _open_file below on
        self._last_flush_ns = time.monotonic_ns()
        self._closed = False
        self._metadata_template = MetadataTemplate()
        if append and (self.path / METADATA_FILE_NAME).is_file():
            resumed = resume_bag(self.path)
            self._topics = resumed.topics
            self._files, self._finished_sizes = resumed.files, resumed.sizes
            self._files_opened = resumed.next_index
        elif self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise ValueError(f'bag path {self.path}: exists and is not an empty directory')
        try:
            if not self.path.exists():
                self.path.mkdir(parents=True)
                self.path.chmod(DIRECTORY_MODE)
        except OSError as error:
            raise BagWriteError(
                error.errno, f'cannot create bag directory {self.path}: {error.strerror}'
            ) from error
        self._open_file()

    # -- public API --------------------------------------------------------------------------

    @property
    def topics(self) -> dict[str, TopicRecord]:
        """Topics by name, with their message counts so far."""
        return self._topics

    @property
    def files(self) -> list[FileRecord]:
        """The bag's files so far."""
        return self._files

    @property
    def message_count(self) -> int:
        """Messages written so far, all files."""
        return sum(f.message_count for f in self._files)

    def add_topic(self, name: str, type_name: str,
                  offered_qos_profiles: Sequence[QosProfile] = (),
                  type_hash: str | None = None) -> TopicRecord:
        """Register a topic (idempotent for the same type).

        Parameters
        ----------
        name : str
            Fully qualified topic name.
        type_name : str
            ``pkg/msg/Type``.
        offered_qos_profiles : sequence of QosProfile
            The publishers' offered QoS, replayed by ``vibsep replay`` / ``ros2 bag play``.
        type_hash : str, optional
            RIHS01 hash; looked up from the installed interface when omitted.

        Raises
        ------
        ValueError
            If the topic is already registered with another type.
        MessageDefinitionError
            If the type's definition is not installed.
        """
        existing = self._topics.get(name)
        if existing is not None:
            if existing.type_name != type_name:
                raise ValueError(f'topic {name}: already recorded as {existing.type_name}, '
                                 f'cannot add it as {type_name}')
            return existing
        message_definition(type_name)
        record = TopicRecord(name, type_name, list(offered_qos_profiles),
                             type_hash or type_description_hash(type_name))
        self._topics[name] = record
        self._register_channel(record)
        return record

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None, sequence: int = 0) -> None:
        """Append one serialized (CDR) message, as received.

        Parameters
        ----------
        topic : str
            A registered topic.
        data : bytes
            Serialized message, stored unchanged.
        log_time_ns : int
            Receive time, ns since the epoch (rosbag2's recv_timestamp).
        publish_time_ns : int, optional
            Send time, ns; defaults to ``log_time_ns``.
        sequence : int
            Publisher's sequence number, 0 if unknown.
        """
        if self._closed:
            raise ValueError(f'bag {self.path}: already closed')
        record = self._topics.get(topic)
        if record is None:
            raise ValueError(f'topic {topic}: not registered (call add_topic first)')
        current = self._files[-1]
        if self._split_due(current, log_time_ns):
            self._finish_file()
            self._open_file()
            current = self._files[-1]
            self._apply_retention(int(log_time_ns))
        self._file.add_message(
            self._channel_ids[topic], log_time=int(log_time_ns), data=bytes(data),
            publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns),
            sequence=int(sequence) & 0xFFFFFFFF)
        record.message_count += 1
        current.add(int(log_time_ns), topic)
        if self._file.pending_bytes >= self._chunk_size:
            self.flush()
        elif time.monotonic_ns() - self._last_flush_ns >= self._flush_interval_ns:
            self.flush_if_due()

    def flush_if_due(self) -> bool:
        """Flush when the flush interval has passed since the last one; True if it flushed."""
        if not self._closed and self._file.pending_bytes and \
                time.monotonic_ns() - self._last_flush_ns >= self._flush_interval_ns:
            self.flush()
            return True
        return False

    def flush(self) -> None:
        """Write the open chunk, hand it to the OS (fsync if enabled), update metadata.yaml."""
        if self._closed:
            return
        try:
            self._file.flush()
            if self._fsync:
                self._file.fsync()
        except OSError as error:
            raise self._write_error(error) from error
        self._last_flush_ns = time.monotonic_ns()
        self._write_metadata()

    def close(self) -> None:
        """Finish the current file (summary, index, ``rosbag2`` record) and metadata.yaml."""
        if self._closed:
            return
        self._closed = True
        self._finish_file()
        self._write_metadata()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- internals ---------------------------------------------------------------------------

    def _split_due(self, current: FileRecord, log_time_ns: int) -> bool:
        if current.start_ns is None:  # no message yet (the first one sets it)
            return False
        if self._max_size and self._file.size >= self._max_size:
            return True
        return bool(self._max_duration_ns
                    and log_time_ns - current.start_ns >= self._max_duration_ns)

    def _write_error(self, error: OSError) -> BagWriteError:
        """Stop writing after an I/O error; the file keeps every chunk flushed before it."""
        self._closed = True
        name = self._files[-1].path if self._files else self.path
        failure = BagWriteError(
            error.errno, f'cannot write bag file {self.path / name}: {error.strerror}; '
            f'data up to the last flush is kept (run "vibsep bag repair {self.path}")')
        self._file.abandon()
        return failure

    def _open_file(self) -> None:
        # Numbered by files opened, not files left (retention deletes the oldest).
        file_record = FileRecord(f'{self.path.name}_{self._files_opened}.mcap')
        try:
            self._file = McapFile(self.path / file_record.path, MCAP_PROFILE, LIBRARY)
        except OSError as error:
            raise BagWriteError(error.errno, f'cannot create {self.path / file_record.path}: '
                                f'{error.strerror}') from error
        self._files.append(file_record)
        self._files_opened += 1
        self._schema_ids = {}
        self._channel_ids = {}
        for record in self._topics.values():
            self._register_channel(record)
        self._write_metadata()

    def _register_channel(self, record: TopicRecord) -> None:
        schema_id = self._schema_ids.get(record.type_name)
        if schema_id is None:
            schema_id = self._file.register_schema(
                name=record.type_name, encoding=SCHEMA_ENCODING,
                data=message_definition(record.type_name).encode('utf-8'))
            self._schema_ids[record.type_name] = schema_id
        self._channel_ids[record.name] = self._file.register_channel(
            topic=record.name, message_encoding=record.serialization_format,
            schema_id=schema_id,
            metadata={'offered_qos_profiles': qos_profiles_yaml(record.offered_qos_profiles),
                      'topic_type_hash': record.type_hash})

    def _finish_file(self) -> None:
        try:
            self._file.add_metadata('rosbag2', {'serialized_metadata': _dump_yaml(
                bag_metadata(list(self._topics.values()), self._files, self._custom_data))})
            if self._fsync:
                self._file.fsync()
            self._file.close()
        except OSError as error:
            raise self._write_error(error) from error
        self._finished_sizes[self._files[-1].path] = self._file.size

    def _apply_retention(self, newest_ns: int) -> None:
        """Delete the oldest finished files beyond the retention limits (not the open one)."""
        def over_limit() -> bool:
            oldest = self._files[0]
            if self._retain_duration_ns and oldest.end_ns is not None and \
                    newest_ns - oldest.end_ns > self._retain_duration_ns:
                return True
            total = sum(self._finished_sizes.values()) + self._file.size
            return bool(self._retain_bytes and total > self._retain_bytes)

        deleted = False
        while len(self._files) > 1 and over_limit():
            oldest = self._files.pop(0)
            try:
                (self.path / oldest.path).unlink(missing_ok=True)
            except OSError as error:
                self._files.insert(0, oldest)
                raise BagWriteError(error.errno, f'cannot delete {self.path / oldest.path} '
                                    f'(retention): {error.strerror}') from error
            self._finished_sizes.pop(oldest.path, None)
            for topic, count in oldest.topic_counts.items():
                self._topics[topic].message_count -= count
            self.deleted_files += 1
            self.deleted_messages += oldest.message_count
            deleted = True
        if deleted:
            self._write_metadata()

    def _write_metadata(self) -> None:
        write_metadata_file(
            self.path, bag_metadata(list(self._topics.values()), self._files, self._custom_data),
            self._metadata_template)
