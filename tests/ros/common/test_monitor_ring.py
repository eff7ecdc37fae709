"""The monitor's batched intake pieces: IMU samples and joint states read from their CDR bytes, rings
filled in batches."""

import numpy as np
import pytest
from numpy.testing import assert_array_equal
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu, JointState

from vibsep_ros.common.sources import Ring, imu_acceleration, read_joint_state


@pytest.mark.parametrize('frame_id', ['', 'a', 'corner_1', 'corner_1_imu', 'vibsep/corner_4/imu_link_long'])
@pytest.mark.parametrize('sec, nanosec, acceleration', [
    (0, 0, (0.0, 0.0, 0.0)),
    (12, 345_000_000, (1.5, -2.5, 9.81)),
    (2_000_000, 999_999_999, (-1e-300, 3.25e12, float('inf'))),
])
def test_imu_acceleration_equals_the_message_fields(frame_id, sec, nanosec, acceleration):
    message = Imu()
    message.header.frame_id = frame_id
    message.header.stamp.sec, message.header.stamp.nanosec = sec, nanosec
    message.orientation.w = 0.5  # the other fields hold values that must not be read instead
    message.angular_velocity.x = 7.0
    message.linear_acceleration.x, message.linear_acceleration.y, message.linear_acceleration.z = acceleration
    message.linear_acceleration_covariance[0] = 3.0
    stamp_ns, read = imu_acceleration(serialize_message(message))
    assert stamp_ns == sec * 1_000_000_000 + nanosec
    assert read == acceleration


@pytest.mark.parametrize('frame_id, names, values', [
    ('vibsep/world', ['shaft_1', 'shaft_2'], [[0.25, -0.25], [104.7, -104.7], [0.5, -0.5]]),
    ('', ['shaft'], [[3.0], [-1.5], []]),
    ('vibsep/world_', ['a', 'shaft_22', 'abc'], [[1.0, 2.0, 3.0], [], [7.0, 8.0, 9.0]]),
])
def test_a_joint_state_read_from_its_bytes_equals_rclpys(frame_id, names, values):
    """Independent answer: rclpy's deserialization of the same bytes (names of every length
    modulo 4 move the doubles' padding; empty arrays have none)."""
    message = JointState(name=names, position=values[0], velocity=values[1], effort=values[2])
    message.header.frame_id = frame_id
    message.header.stamp.sec, message.header.stamp.nanosec = 41, 999_000_001
    data = serialize_message(message)
    read, expected = read_joint_state(data), deserialize_message(data, JointState)
    assert (read.header.stamp.sec, read.header.stamp.nanosec, read.header.frame_id) == (41, 999_000_001, frame_id)
    assert list(read.name) == list(expected.name)
    for field in ('position', 'velocity', 'effort'):
        assert list(getattr(read, field)) == list(getattr(expected, field)), field


def _one_by_one(samples, capacity):
    """What a ring holds after adding ``(stamp, value)`` samples singly: a stamp going back drops the held."""
    held = []
    for stamp, value in samples:
        if held and stamp < held[-1][0]:
            held = []
        held = [*held, (stamp, value)][-capacity:]
    return held


@pytest.mark.parametrize('seed', range(40))
def test_batches_hold_what_single_samples_would(seed):
    rng = np.random.default_rng(seed)
    capacity = int(rng.integers(1, 12))
    ring, added, stamp = Ring(capacity, 2), [], 0
    for _ in range(int(rng.integers(1, 8))):
        stamps = []
        for _ in range(int(rng.integers(0, 2 * capacity + 3))):
            # Mostly forward, sometimes back (a simulator reset), sometimes repeated.
            stamp = stamp + int(rng.integers(0, 3)) if rng.random() > 0.1 else int(rng.integers(0, stamp + 1))
            stamps.append(stamp)
        values = rng.normal(size=(len(stamps), 2))
        ring.extend(np.array(stamps, dtype=np.int64), values)
        added += list(zip(stamps, map(tuple, values), strict=True))
    expected = _one_by_one(added, capacity)
    stamps, values = ring.ordered()
    assert_array_equal(stamps, [s for s, _ in expected])
    assert_array_equal(values.reshape(-1, 2), np.array([v for _, v in expected]).reshape(-1, 2))
    assert ring.received == len(added)
