"""PatchedMessage: the bytes it fills carry what rclpy's serialization of the same message does;
the pose readers: what they read from bytes is what rclpy's deserialization gives."""

import random

import numpy as np
import pytest
from geometry_msgs.msg import Pose, PoseArray, PoseStamped, TwistStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState

from vibsep_ros.common.cdr import PatchedMessage, _set, pose_array_positions, pose_stamped_values

POSE = ['position.x', 'position.y', 'position.z',
        'orientation.x', 'orientation.y', 'orientation.z', 'orientation.w']


def imu():
    message = Imu()
    message.header.frame_id = 'vibsep/corner_1'
    message.orientation_covariance[0] = -1.0
    message.linear_acceleration_covariance[4] = 4.5e-6
    return message, [f'{v}.{a}' for v in ('linear_acceleration', 'angular_velocity') for a in 'xyz']


def pose():
    message = PoseStamped()
    message.header.frame_id = 'vibsep/world'
    return message, [f'pose.{f}' for f in POSE]


def twist():
    message = TwistStamped()
    message.header.frame_id = 'v'  # a frame of odd length: the doubles' padding moves
    return message, [f'twist.{v}.{a}' for v in ('linear', 'angular') for a in 'xyz']


def joints():
    message = JointState(name=['shaft_1', 'shaft_2'], position=[0.0, 0.0],
                         velocity=[0.0, 0.0], effort=[0.0, 0.0])
    return message, [f'{v}.{i}' for v in ('position', 'velocity', 'effort') for i in (0, 1)]


def points():
    message = PoseArray(poses=[Pose() for _ in range(9)])
    message.header.frame_id = 'vibsep/world'
    return message, [f'poses.{i}.{f}' for i in range(9) for f in POSE]


@pytest.mark.parametrize('make', [imu, pose, twist, joints, points])
def test_filled_bytes_are_the_serialization_of_the_same_message(make):
    message, fields = make()
    patched = PatchedMessage(message, fields)
    generator = random.Random(7)
    for _ in range(20):
        # Extreme and ordinary values, negative stamps' seconds included.
        values = [generator.choice([generator.gauss(0.0, 10.0), 1e-300, -1e300, 0.0, -0.0])
                  for _ in fields]
        sec, nanosec = generator.randint(-2**31, 2**31 - 1), generator.randint(0, 999_999_999)
        data = patched.fill(sec, nanosec, values)
        expected = make()[0]
        expected.header.stamp.sec, expected.header.stamp.nanosec = sec, nanosec
        for path, value in zip(fields, values, strict=True):
            _set(expected, path, value)
        # Same length and same message; the alignment padding is not compared: Fast CDR leaves
        # it unwritten, so two serializations of one message may differ there.
        assert len(data) == len(serialize_message(expected))
        assert deserialize_message(data, type(message)) == expected


def test_clock_stamp_only():
    patched = PatchedMessage(Clock(), [], stamp='clock')
    message = deserialize_message(patched.fill(12, 345_000_000), Clock)
    assert (message.clock.sec, message.clock.nanosec) == (12, 345_000_000)


def test_a_field_that_cannot_be_told_apart_is_refused():
    message, fields = pose()
    # The same field twice: the first sentinel is overwritten, so it is nowhere in the bytes.
    with pytest.raises(ValueError, match=r'pose\.position\.x: must occur once .*found 0 times'):
        PatchedMessage(message, [fields[0], fields[0]])


@pytest.mark.parametrize('samples', [1, 21, 50])
def test_markers_with_a_stamp_in_every_marker(samples):
    """The simulator's sifting markers: ten stamps and every point's coordinates filled."""
    from visualization_msgs.msg import MarkerArray

    from vibsep_ros.nodes.simulator import marker_template

    message, fields, stamps = marker_template(9, samples)
    patched = PatchedMessage(message, fields, stamp=stamps)
    generator = random.Random(samples)
    values = [generator.gauss(0.0, 1.0) for _ in fields]
    data = patched.fill(7, 25_000_000, values)
    expected = marker_template(9, samples)[0]
    for marker in expected.markers:
        marker.header.stamp.sec, marker.header.stamp.nanosec = 7, 25_000_000
    for path, value in zip(fields, values, strict=True):
        _set(expected, path, value)
    # The colours are float32: compared as rclpy's own serialization carries them.
    assert len(data) == len(serialize_message(expected))
    assert deserialize_message(data, MarkerArray) == deserialize_message(
        serialize_message(expected), MarkerArray)
    assert len(expected.markers) == 10 and len(expected.markers[1].points) == samples


def _random_pose(rng, message, prefix=''):
    for path in POSE:
        _set(message, prefix + path, rng.uniform(-2.0, 2.0))
    return message


# Frame names of every length modulo 8 move the doubles' alignment padding.
@pytest.mark.parametrize('frame_id', ['', 'v', 'vi', 'vibsep/world', 'vibsep/world1', 'a' * 13])
def test_pose_stamped_values_are_those_rclpy_deserializes(frame_id):
    rng = random.Random(len(frame_id))
    message = _random_pose(rng, PoseStamped(), 'pose.')
    message.header.frame_id = frame_id
    message.header.stamp.sec, message.header.stamp.nanosec = 1_234_567, 890_123_456
    stamp_ns, values = pose_stamped_values(serialize_message(message))
    back = deserialize_message(serialize_message(message), PoseStamped)
    assert stamp_ns == 1_234_567_890_123_456
    assert values == tuple(float(v) for v in (
        back.pose.position.x, back.pose.position.y, back.pose.position.z, back.pose.orientation.x,
        back.pose.orientation.y, back.pose.orientation.z, back.pose.orientation.w))


@pytest.mark.parametrize('frame_id, count', [('vibsep/world', 15), ('v', 1), ('vib', 0), ('', 40)])
def test_pose_array_positions_are_those_rclpy_deserializes(frame_id, count):
    rng = random.Random(count)
    message = PoseArray(poses=[_random_pose(rng, Pose()) for _ in range(count)])
    message.header.frame_id = frame_id
    message.header.stamp.sec, message.header.stamp.nanosec = 7, 5
    stamp_ns, positions = pose_array_positions(serialize_message(message))
    back = deserialize_message(serialize_message(message), PoseArray)
    assert stamp_ns == 7_000_000_005
    assert positions.shape == (count, 3)
    assert np.array_equal(positions, np.array(
        [[p.position.x, p.position.y, p.position.z] for p in back.poses]).reshape(count, 3))


def test_a_big_endian_serialization_is_refused():
    data = bytearray(serialize_message(PoseStamped()))
    data[1] = 0
    with pytest.raises(ValueError, match='little-endian CDR'):
        pose_stamped_values(bytes(data))

