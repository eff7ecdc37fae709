"""The MCAP bag writer against independent readers (rosbags, mcap + mcap_ros2)."""

import os
import shutil
import stat
import struct
import subprocess
import sys
import textwrap
import zlib

import pytest
import yaml
from geometry_msgs.msg import PoseStamped
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
from numpy.testing import assert_allclose
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from sensor_msgs.msg import JointState

from vibsep_ros.bag.repair import repair_bag
from vibsep_ros.bag.writer import (
    BagWriteError,
    BagWriter,
    FileRecord,
    MetadataTemplate,
    QosProfile,
    TopicRecord,
    bag_metadata,
    message_definition,
    parse_qos_profiles,
    qos_profiles_yaml,
    read_metadata_file,
    type_description_hash,
)

T0 = 1_700_000_000_000_000_000
LATCHED = QosProfile(history='unknown', depth=0, durability='transient_local')


def _pose(i):
    m = PoseStamped()
    m.header.frame_id = 'vibsep/world'
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(i * 5_000_000, 1_000_000_000)
    m.pose.position.x = 1e-4 * i
    m.pose.orientation.w = 1.0
    return m


def _joints(i):
    return JointState(name=['shaft_1', 'shaft_2'], position=[0.1 * i, -0.1 * i],
                      velocity=[104.7, -104.7], effort=[0.5, -0.5])


def _write_bag(path, n, **options):
    """n poses at 200 Hz and n // 2 joint states, receive times T0 + 5 ms k."""
    with BagWriter(path, **options) as writer:
        writer.add_topic('/vibsep/frame/pose', 'geometry_msgs/msg/PoseStamped', [QosProfile()])
        writer.add_topic('/vibsep/shafts/joint_states', 'sensor_msgs/msg/JointState', [LATCHED])
        for i in range(n):
            writer.write('/vibsep/frame/pose', serialize_message(_pose(i)), T0 + i * 5_000_000)
            if i % 2 == 0:
                writer.write('/vibsep/shafts/joint_states', serialize_message(_joints(i)),
                             T0 + i * 5_000_000 + 1)
    return path


@pytest.fixture(scope='module')
def small_bag(tmp_path_factory):
    return _write_bag(tmp_path_factory.mktemp('bags') / 'run', 400, chunk_size=4096)


@pytest.mark.parametrize('type_name', [
    'geometry_msgs/msg/PoseStamped', 'sensor_msgs/msg/JointState',
    'visualization_msgs/msg/MarkerArray', 'diagnostic_msgs/msg/DiagnosticArray',
    'rosgraph_msgs/msg/Clock', 'geometry_msgs/msg/PoseArray'])
def test_definition_text_parses_to_the_reference_type_store(type_name):
    """Every type in the full text parses (rosbags' parser) to the Jazzy type store's fields."""
    store = get_typestore(Stores.ROS2_JAZZY)
    text = message_definition(type_name)
    parsed = get_types_from_msg(text.split('\n' + '=' * 80 + '\n')[0], type_name)
    for block in text.split('\n' + '=' * 80 + '\n')[1:]:
        header, body = block.split('\n', 1)
        assert header.startswith('MSG: ')
        package, name = header[5:].split('/')
        parsed.update(get_types_from_msg(body, f'{package}/msg/{name}'))
    for name, (_, fields) in parsed.items():
        assert fields == store.fielddefs[name][1], name
    assert type_description_hash(type_name) == store.hash_rihs01(type_name)


def test_definitions_come_from_sys_prefix_without_the_ros_environment(monkeypatch):
    """Unsourced (AMENT_PREFIX_PATH unset) the environment's own share holds the definitions."""
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
    message_definition.cache_clear()
    try:
        type_name = 'sensor_msgs/msg/Imu'
        assert type_description_hash(type_name) == \
            get_typestore(Stores.ROS2_JAZZY).hash_rihs01(type_name)
    finally:
        message_definition.cache_clear()


def test_qos_yaml_round_trip():
    profiles = [QosProfile(), QosProfile(reliability='best_effort', depth=1, lifespan_ns=10**10)]
    text = qos_profiles_yaml(profiles)
    assert parse_qos_profiles(text) == profiles
    assert yaml.safe_load(text)[1]['lifespan'] == {'sec': 10, 'nsec': 0}


def test_rosbags_reads_every_message_with_values(small_bag):
    with AnyReader([small_bag]) as reader:
        assert reader.message_count == 600
        poses = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                 if c.topic == '/vibsep/frame/pose']
        joints = [c for c in reader.connections if c.topic == '/vibsep/shafts/joint_states']
        assert joints[0].ext.offered_qos_profiles[0].durability.name == 'TRANSIENT_LOCAL'
    assert_allclose([p.pose.position.x for p in poses], [1e-4 * i for i in range(400)],
                    rtol=0, atol=0)
    assert [p.header.stamp.nanosec for p in poses[:3]] == [0, 5_000_000, 10_000_000]


def test_mcap_reader_decodes_and_summary_matches(small_bag):
    with open(small_bag / 'run_0.mcap', 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        assert {c.message_encoding for c in summary.channels.values()} == {'cdr'}
        assert all({'offered_qos_profiles', 'topic_type_hash'} <= set(c.metadata)
                   for c in summary.channels.values())
        assert {ci.compression for ci in summary.chunk_indexes} == {'zstd'}
        positions = [m.position[0] for _, c, _, m in reader.iter_decoded_messages()
                     if c.topic == '/vibsep/shafts/joint_states']
        records = list(reader.iter_metadata())
    assert_allclose(positions, [0.1 * i for i in range(0, 400, 2)], rtol=0, atol=0)
    assert [r.name for r in records] == ['rosbag2']
    embedded = yaml.safe_load(records[0].metadata['serialized_metadata'])
    assert embedded['message_count'] == 600


def test_metadata_yaml_counts_match_file(small_bag):
    metadata = read_metadata_file(small_bag)
    assert metadata['version'] == 9
    assert metadata['storage_identifier'] == 'mcap'
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in metadata['topics_with_message_count']}
    assert counts == {'/vibsep/frame/pose': 400, '/vibsep/shafts/joint_states': 200}
    assert metadata['message_count'] == 600
    assert metadata['starting_time']['nanoseconds_since_epoch'] == T0
    assert metadata['duration']['nanoseconds'] == 399 * 5_000_000


def _metadata_document(topic_counts, file_spans, custom_data=None):
    topics = [TopicRecord(name, 'geometry_msgs/msg/PoseStamped', [QosProfile(), LATCHED], 'RIHS01_ab',
                          message_count=count) for name, count in topic_counts.items()]
    files = [FileRecord(f'run_{index}.mcap', start, end, count)
             for index, (start, end, count) in enumerate(file_spans)]
    return {'rosbag2_bagfile_information': bag_metadata(topics, files, custom_data)}


def _yaml_dump(document):
    """The independent answer: PyYAML's pure-Python emitter, as rosbag2-style block YAML."""
    return yaml.dump(document, Dumper=yaml.SafeDumper, default_flow_style=False, sort_keys=False)


def test_metadata_template_gives_the_yaml_dump_as_counts_and_layout_change():
    """One template through a bag's life: counts growing, a topic and a file added, custom data
    set, a file deleted; each text is the dump's, whether or not the layout was dumped before."""
    template = MetadataTemplate()
    steps = [
        ({'/a': 0}, [(None, None, 0)], None),
        ({'/a': 7}, [(T0, T0 + 35, 7)], None),
        ({'/a': 2**63 - 1}, [(T0, T0 + 2**62, 2**63 - 1)], None),
        ({'/a': 9, '/vibsep/b': 1}, [(T0, T0 + 45, 10)], None),
        ({'/a': 9, '/vibsep/b': 3}, [(T0, T0 + 45, 10), (T0 + 50, T0 + 90, 2)], None),
        ({'/a': 9, '/vibsep/b': 3}, [(T0, T0 + 45, 10), (T0 + 50, T0 + 95, 3)], {'vibsep.twin': 'x 1'}),
        ({'/a': 0, '/vibsep/b': 2}, [(T0 + 50, T0 + 95, 3)], {'vibsep.twin': 'x 1'}),
        ({'/a': 11}, [(T0, T0 + 35, 7)], None),
    ]
    for topic_counts, file_spans, custom_data in steps:
        document = _metadata_document(topic_counts, file_spans, custom_data)
        assert template.render(document) == _yaml_dump(document)


def test_metadata_yaml_of_a_writer_is_the_dump_of_its_content(tmp_path):
    """After each flush the file's text is what dumping its own content gives (block YAML, rosbag2's
    key order), so tools reading it line by line see what a YAML reader sees."""
    writer = BagWriter(tmp_path / 'live', chunk_size=4096, max_bagfile_size=8192)
    writer.add_topic('/vibsep/frame/pose', 'geometry_msgs/msg/PoseStamped', [QosProfile()])
    for flushes in range(1, 5):
        for i in range(100 * (flushes - 1), 100 * flushes):
            writer.write('/vibsep/frame/pose', serialize_message(_pose(i)), T0 + i * 5_000_000)
        writer.flush()
        text = (tmp_path / 'live' / 'metadata.yaml').read_text(encoding='utf-8')
        assert text == _yaml_dump(yaml.safe_load(text))
        assert read_metadata_file(tmp_path / 'live')['message_count'] == 100 * flushes
    assert len(read_metadata_file(tmp_path / 'live')['files']) > 1
    writer.close()


@pytest.mark.parametrize('options, files', [
    ({'max_bagfile_size': 8192, 'chunk_size': 2048}, 'several'),
    ({'max_bagfile_duration': 0.5}, 4),
])
def test_split_bag_reads_back_whole(tmp_path, options, files):
    bag = _write_bag(tmp_path / 'split', 400, **options)
    metadata = read_metadata_file(bag)
    names = sorted(p.name for p in bag.glob('*.mcap'))
    assert metadata['relative_file_paths'] == [f'split_{i}.mcap' for i in range(len(names))]
    assert len(names) == files if isinstance(files, int) else len(names) > 2
    assert sum(f['message_count'] for f in metadata['files']) == 600
    with AnyReader([bag]) as reader:
        xs = [reader.deserialize(raw, c.msgtype).pose.position.x
              for c, _, raw in reader.messages() if c.topic == '/vibsep/frame/pose']
    assert_allclose(xs, [1e-4 * i for i in range(400)], rtol=0, atol=0)


def test_bag_is_readable_after_each_flush_without_close(tmp_path):
    """What a SIGKILL leaves (the files as they are after a flush) opens with both readers."""
    writer = BagWriter(tmp_path / 'live', chunk_size=4096)
    writer.add_topic('/vibsep/frame/pose', 'geometry_msgs/msg/PoseStamped', [QosProfile()])
    for flushes in range(1, 4):
        for i in range(100 * (flushes - 1), 100 * flushes):
            writer.write('/vibsep/frame/pose', serialize_message(_pose(i)), T0 + i * 5_000_000)
        writer.flush()
        snapshot = tmp_path / f'snapshot_{flushes}'
        shutil.copytree(tmp_path / 'live', snapshot)
        with AnyReader([snapshot]) as reader:
            xs = [reader.deserialize(raw, c.msgtype).pose.position.x
                  for c, _, raw in reader.messages()]
        assert_allclose(xs, [1e-4 * i for i in range(100 * flushes)], rtol=0, atol=0)
        with open(snapshot / 'live_0.mcap', 'rb') as stream:
            summary = make_reader(stream).get_summary()
        assert summary.statistics.message_count == 100 * flushes
        assert read_metadata_file(snapshot)['message_count'] == 100 * flushes
    writer.close()


def test_topic_type_conflict_is_rejected(tmp_path):
    with BagWriter(tmp_path / 'b') as writer:
        writer.add_topic('/a', 'std_msgs/msg/Float64')
        with pytest.raises(ValueError, match='/a: already recorded as std_msgs/msg/Float64'):
            writer.add_topic('/a', 'geometry_msgs/msg/PoseStamped')
        with pytest.raises(ValueError, match='/b: not registered'):
            writer.write('/b', b'', T0)


@pytest.mark.parametrize('option, value, message', [
    ('chunk_size', 10, 'chunk_size: must be >= 1024 bytes'),
    ('flush_interval', 0.0, r'flush_interval: must be in \(0, 60\] s'),
    ('max_bagfile_size', -1, 'max_bagfile_size: must be >= 0 bytes'),
])
def test_bad_options_name_the_field(tmp_path, option, value, message):
    with pytest.raises(ValueError, match=message):
        BagWriter(tmp_path / 'b', **{option: value})


def test_unwritable_directory_is_a_clear_error(tmp_path):
    (tmp_path / 'file').write_text('x')
    with pytest.raises(BagWriteError, match='cannot create bag directory'):
        BagWriter(tmp_path / 'file' / 'bag')


def test_file_size_limit_keeps_flushed_data_readable(tmp_path):
    """A write refused by the OS (EFBIG here, as ENOSPC on a full disk) keeps every flush.

    metadata.yaml is rewritten after each flush, so its count is what was flushed; after
    ``repair_bag`` at least that many messages read back, in order.
    """
    script = textwrap.dedent(f'''
        import resource
        from rclpy.serialization import serialize_message
        from std_msgs.msg import Float64
        from vibsep_ros.bag.writer import BagWriteError, BagWriter
        resource.setrlimit(resource.RLIMIT_FSIZE, (60_000, 60_000))
        writer = BagWriter({str(tmp_path / 'full')!r}, chunk_size=2048)
        writer.add_topic('/x', 'std_msgs/msg/Float64')
        try:
            for i in range(100_000):
                writer.write('/x', serialize_message(Float64(data=float(i))), {T0} + i)
        except BagWriteError as error:
            print(error)
    ''')
    result = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                            timeout=60, env=os.environ, check=True)
    assert 'File too large' in result.stdout and 'vibsep bag repair' in result.stdout
    flushed = read_metadata_file(tmp_path / 'full')['message_count']
    assert flushed > 1000
    report = repair_bag(tmp_path / 'full')
    with AnyReader([tmp_path / 'full']) as reader:
        values = [reader.deserialize(raw, c.msgtype).data for c, _, raw in reader.messages()]
    assert len(values) >= flushed
    assert values == [float(i) for i in range(len(values))]
    assert report.messages == len(values)
    assert read_metadata_file(tmp_path / 'full')['message_count'] == len(values)


def test_file_end_follows_the_mcap_specification(small_bag):
    """Footer CRC over the summary as the MCAP spec defines it; chunk CRCs valid."""
    data = (small_bag / 'run_0.mcap').read_bytes()
    assert data[:8] == data[-8:] == b'\x89MCAP0\r\n'
    footer = data[-8 - 29:-8]  # opcode, length, summary_start, summary_offset_start, crc
    opcode, length, summary_start, offset_start, crc = struct.unpack('<BQQQI', footer)
    assert (opcode, length) == (0x02, 20)
    assert summary_start < offset_start < len(data) - 8 - 29
    assert zlib.crc32(data[summary_start:len(data) - 8 - 4]) == crc
    with open(small_bag / 'run_0.mcap', 'rb') as stream:
        records = list(StreamReader(stream, validate_crcs=True).records)
    assert sum(isinstance(r, Message) for r in records) == 600


@pytest.mark.parametrize('options', [
    {'max_bagfile_duration': 0.25, 'retain_duration': 0.6},
    {'max_bagfile_size': 8192, 'chunk_size': 2048, 'retain_bytes': 30_000},
])
def test_retention_keeps_the_newest_whole_files_and_metadata_matches(tmp_path, options):
    """400 poses (2 s): the oldest files are gone, what is left is the newest, read whole."""
    bag = _write_bag(tmp_path / 'kept', 400, **options)
    metadata = read_metadata_file(bag)
    left = sorted(bag.glob('*.mcap'), key=lambda p: int(p.stem.rsplit('_', 1)[1]))
    assert metadata['relative_file_paths'] == [p.name for p in left]
    assert left[0].name != 'kept_0.mcap', 'nothing was deleted'
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        times = [t for c, t, _ in reader.messages() if c.topic == '/vibsep/frame/pose']
        xs = [reader.deserialize(raw, c.msgtype).pose.position.x
              for c, _, raw in reader.messages() if c.topic == '/vibsep/frame/pose']
    first = 400 - len(xs)
    # A contiguous tail of the poses, the newest one included.
    assert_allclose(xs, [1e-4 * i for i in range(first, 400)], rtol=0, atol=0)
    assert {t['topic_metadata']['name']: t['message_count']
            for t in metadata['topics_with_message_count']} == counts
    assert metadata['message_count'] == sum(counts.values()) == \
        sum(f['message_count'] for f in metadata['files'])
    assert metadata['starting_time']['nanoseconds_since_epoch'] == min(
        f['starting_time']['nanoseconds_since_epoch'] for f in metadata['files'])
    for path in left:
        with open(path, 'rb') as stream:
            assert make_reader(stream).get_summary().statistics.message_count > 0
    if 'retain_duration' in options:
        # Deleted whole files only: at least the retained span is left, at most one file more.
        span_s = (times[-1] - times[0]) * 1e-9
        assert options['retain_duration'] <= span_s + 0.005
        assert span_s <= options['retain_duration'] + 2 * options['max_bagfile_duration']
    else:
        sizes = [p.stat().st_size for p in left]
        assert sum(sizes) - max(sizes) <= options['retain_bytes']


@pytest.mark.parametrize('options, message', [
    ({'retain_bytes': -1, 'max_bagfile_size': 8192}, 'retain_bytes, retain_duration: must be'),
    ({'retain_duration': 60.0}, 'max_bagfile_size or max_bagfile_duration must be > 0'),
])
def test_bad_retention_names_the_field(tmp_path, options, message):
    with pytest.raises(ValueError, match=message):
        BagWriter(tmp_path / 'b', **options)


@pytest.fixture
def permissive_umask():
    """umask 0 for the test: modes are then the writer's own, not the umask's."""
    previous = os.umask(0)
    yield
    os.umask(previous)


def test_recordings_are_0644_in_a_0755_folder_whatever_the_umask(tmp_path, permissive_umask):
    bag = _write_bag(tmp_path / 'modes', 10)
    assert stat.S_IMODE(bag.stat().st_mode) == 0o755
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in bag.iterdir()}
    assert modes == {'metadata.yaml': 0o644, 'modes_0.mcap': 0o644}
