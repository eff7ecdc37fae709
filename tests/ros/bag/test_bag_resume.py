"""A killed writer's bag continued by a new writer (append=True), read back by rosbags."""

import shutil

import pytest
from geometry_msgs.msg import PoseStamped
from numpy.testing import assert_allclose
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader

from vibsep_ros.bag.writer import BagWriter, QosProfile, read_metadata_file

T0 = 1_700_000_000_000_000_000
TOPIC = '/vibsep/frame/pose'


def _pose(i):
    message = PoseStamped()
    message.header.stamp.sec, message.header.stamp.nanosec = divmod(i * 5_000_000, 1_000_000_000)
    message.pose.position.x = 1e-4 * i
    return message


def _write(writer, indices):
    for i in indices:
        writer.write(TOPIC, serialize_message(_pose(i)), T0 + i * 5_000_000)


def _killed_writer(path, flushed, unflushed):
    """What SIGKILL leaves: ``flushed`` poses on disk, ``unflushed`` more only in memory."""
    writer = BagWriter(path, chunk_size=1 << 20)
    writer.add_topic(TOPIC, 'geometry_msgs/msg/PoseStamped', [QosProfile()])
    _write(writer, range(flushed))
    writer.flush()
    _write(writer, range(flushed, flushed + unflushed))
    return writer  # never closed


def _xs(path):
    with AnyReader([path]) as reader:
        xs = [reader.deserialize(raw, c.msgtype).pose.position.x for c, _, raw in reader.messages()]
        return xs, reader.message_count


def test_append_continues_the_bag_with_a_new_split_file(tmp_path):
    bag = tmp_path / 'bag'
    _killed_writer(bag, 300, 20)
    with BagWriter(bag, append=True) as writer:
        assert writer.topics[TOPIC].message_count == 300
        _write(writer, range(400, 600))
    xs, count = _xs(bag)
    expected = [1e-4 * i for i in [*range(300), *range(400, 600)]]
    assert_allclose(xs, expected, rtol=0, atol=0)
    metadata = read_metadata_file(bag)
    assert count == metadata['message_count'] == 500
    assert [f['path'] for f in metadata['files']] == ['bag_0.mcap', 'bag_1.mcap']
    assert [f['message_count'] for f in metadata['files']] == [300, 200]
    assert metadata['topics_with_message_count'][0]['message_count'] == 500
    assert metadata['starting_time']['nanoseconds_since_epoch'] == T0
    assert metadata['duration']['nanoseconds'] == 599 * 5_000_000


def test_append_takes_the_counts_from_the_files_when_metadata_lags(tmp_path):
    """Killed between a flush and its metadata update: the file has more than metadata says."""
    bag = tmp_path / 'bag'
    writer = _killed_writer(bag, 100, 0)
    stale = tmp_path / 'stale.yaml'
    shutil.copy(bag / 'metadata.yaml', stale)
    _write(writer, range(100, 250))
    writer.flush()
    shutil.copy(stale, bag / 'metadata.yaml')
    assert read_metadata_file(bag)['message_count'] == 100
    with BagWriter(bag, append=True) as resumed:
        _write(resumed, range(300, 310))
    xs, count = _xs(bag)
    assert len(xs) == count == read_metadata_file(bag)['message_count'] == 260


def test_append_to_nothing_starts_a_bag_and_a_foreign_folder_is_still_refused(tmp_path):
    with BagWriter(tmp_path / 'new', append=True) as writer:
        writer.add_topic(TOPIC, 'geometry_msgs/msg/PoseStamped', [QosProfile()])
        _write(writer, range(5))
    assert _xs(tmp_path / 'new')[1] == 5
    foreign = tmp_path / 'foreign'
    foreign.mkdir()
    (foreign / 'notes.txt').write_text('not a bag')
    with pytest.raises(ValueError, match='exists and is not an empty directory'):
        BagWriter(foreign, append=True)
