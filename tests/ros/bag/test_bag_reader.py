"""The bag reader's own chunk ordering and Imu / JointState decoding against mcap and mcap_ros2.

Bags written with mcap_ros2's writer (an independent encoder) in small chunks; every message read
by ``iter_decoded_messages`` / ``iter_messages`` must come in mcap's ``log_time_order`` with the
values mcap_ros2's generic decoder gives, also when chunks overlap in time (mcap's ordering is
used then), for frame ids of every length modulo the alignment, and for a non-standard Imu
definition (the generic decoder is used then).
"""

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer

from vibsep_ros.bag.reader import Imu, JointState, iter_decoded_messages, iter_messages
from vibsep_ros.bag.writer import message_definition

IMU = 'sensor_msgs/msg/Imu'
JOINT_STATE = 'sensor_msgs/msg/JointState'


def _imu(rng, stamp_ns, frame_id):
    vector = lambda: dict(zip('xyz', rng.normal(size=3).tolist(), strict=True))  # noqa: E731
    return {'header': {'stamp': {'sec': stamp_ns // 10**9, 'nanosec': stamp_ns % 10**9}, 'frame_id': frame_id},
            'orientation': dict(zip('xyzw', rng.normal(size=4).tolist(), strict=True)),
            'orientation_covariance': rng.normal(size=9).tolist(), 'angular_velocity': vector(),
            'angular_velocity_covariance': rng.normal(size=9).tolist(), 'linear_acceleration': vector(),
            'linear_acceleration_covariance': rng.normal(size=9).tolist()}


def _joint_state(rng, stamp_ns, count):
    return {'header': {'stamp': {'sec': stamp_ns // 10**9, 'nanosec': stamp_ns % 10**9}, 'frame_id': 'f' * count},
            'name': [f'shaft_{i}' + 'x' * i for i in range(count)], 'position': rng.normal(size=count).tolist(),
            'velocity': rng.normal(size=count).tolist(), 'effort': rng.normal(size=count // 2).tolist()}


def _write(path, log_times, imu_definition):
    rng = np.random.default_rng(7)
    with open(path, 'wb') as stream:
        writer = Writer(stream, chunk_size=4096)
        imu = writer.register_msgdef(IMU, imu_definition)
        joints = writer.register_msgdef(JOINT_STATE, message_definition(JOINT_STATE))
        for i, log_time in enumerate(log_times):
            writer.write_message(f'/m/sensors/corner_{i % 3}/imu', imu, _imu(rng, log_time + 5, 'c' * (i % 11)),
                                 log_time=log_time, publish_time=log_time)
            if i % 4 == 0:
                writer.write_message('/m/shafts/joint_states', joints, _joint_state(rng, log_time, i % 5),
                                     log_time=log_time, publish_time=log_time)
        writer.finish()
    return path


def _fields(message):
    """A decoded message as nested dicts and lists (named tuples and mcap_ros2's objects alike)."""
    names = getattr(message, '_fields', None) or getattr(message, '__slots__', None)
    if names is not None and not isinstance(message, (str, bytes)):
        return {name: _fields(getattr(message, name)) for name in names}
    if isinstance(message, list):
        return [_fields(item) for item in message]
    return message


def _mcap_decoded(path, topics=None):
    with open(path, 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        return [(channel.topic, message.log_time, _fields(decoded)) for _, channel, message, decoded
                in reader.iter_decoded_messages(topics=topics, log_time_order=True)]


STEADY = np.arange(600) * 2_000_000  # in order: chunks do not overlap
TIES = np.repeat(np.arange(300) * 2_000_000, 2)  # equal log times, within and across chunks
SHUFFLED = np.random.default_rng(3).permutation(600) * 2_000_000  # chunks overlap: mcap's ordering


@pytest.mark.parametrize('log_times', [STEADY, TIES, SHUFFLED], ids=['in-order', 'ties', 'overlapping'])
@pytest.mark.parametrize('topics', [None, ['/m/sensors/corner_1/imu', '/m/shafts/joint_states']],
                         ids=['all', 'some'])
def test_decoded_messages_are_mcaps_in_its_order(tmp_path, log_times, topics):
    path = _write(tmp_path / 'bag.mcap', log_times.tolist(), message_definition(IMU))
    decoded = list(iter_decoded_messages([path], topics=topics))
    assert all(isinstance(message, JointState if topic.endswith('joint_states') else Imu)
               for topic, _, message in decoded)  # the fast decoders, not the fallback
    ours = [(topic, log_time, _fields(message)) for topic, log_time, message in decoded]
    theirs = _mcap_decoded(path, topics)
    assert len(ours) == len(theirs) > 100
    assert ours == theirs
    with open(path, 'rb') as stream:
        raw = [(channel.topic, message.log_time, message.data) for _, channel, message
               in make_reader(stream).iter_messages(topics=topics, log_time_order=True)]
    assert list(iter_messages([path], topics=topics)) == raw


def test_an_imu_of_another_definition_is_decoded_by_mcap_ros2(tmp_path):
    # The same fields with an extra one at the end: the fixed layout no longer holds.
    definition = message_definition(IMU).replace('linear_acceleration_covariance # Row major x, y z',
                                                 'linear_acceleration_covariance\nfloat64 temperature', 1)
    rng = np.random.default_rng(1)
    path = tmp_path / 'other.mcap'
    with open(path, 'wb') as stream:
        writer = Writer(stream)
        schema = writer.register_msgdef(IMU, definition)
        for i in range(20):
            writer.write_message('/m/sensors/corner_1/imu', schema, {**_imu(rng, i, 'imu'), 'temperature': i + 0.5},
                                 log_time=i, publish_time=i)
        writer.finish()
    ours = [_fields(message) for _, _, message in iter_decoded_messages([path])]
    assert ours == [fields for _, _, fields in _mcap_decoded(path)]
    assert [fields['temperature'] for fields in ours] == [i + 0.5 for i in range(20)]
