"""The one paper -> REP-103 mapping, quaternions, names, and the frame angular velocity."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vibsep_core.model import frame_rotation
from vibsep_ros import interface
from vibsep_ros.interface import conversions
from vibsep_ros.interface.conversions import frame_angular_velocity, ns_from_stamp, stamp_from_ns


def rotate_by_quaternion(q, v):
    """Rotate v by the unit quaternion q = (x, y, z, w): v' = q v q*, by Hamilton products."""
    def product(a, b):
        ax, ay, az, aw = a
        bx, by, bz, bw = b
        return np.array([aw * bx + ax * bw + ay * bz - az * by,
                         aw * by - ax * bz + ay * bw + az * bx,
                         aw * bz + ax * by - ay * bx + az * bw,
                         aw * bw - ax * bx - ay * by - az * bz])
    conjugate = np.array([-q[0], -q[1], -q[2], q[3]])
    return product(product(q, np.append(v, 0.0)), conjugate)[:3]


@pytest.mark.parametrize('paper, world', [
    ((1.0, 0.0, 0.0), (0.0, 0.0, -1.0)),   # paper +x is down: world -Z
    ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0)),    # paper y is world X
    ((0.0, 0.0, 1.0), (0.0, -1.0, 0.0)),   # paper z is world -Y
])
def test_axes_map_as_design_says(paper, world):
    assert_allclose(conversions.vector_to_ros(paper), world, atol=0.0)


def test_mapping_is_a_proper_rotation():
    assert_allclose(conversions.PAPER_TO_ROS @ conversions.PAPER_TO_ROS.T, np.eye(3), atol=0.0)
    assert math.isclose(np.linalg.det(conversions.PAPER_TO_ROS), 1.0)


@pytest.mark.parametrize('angles', [(0.0, 0.0, 0.0), (0.3, 0.0, 0.0), (0.0, -0.7, 0.0),
                                    (0.0, 0.0, 2.9), (0.4, -1.1, 2.5), (3.0, 0.2, -3.1)])
def test_quaternion_rotates_like_the_matrix_in_world_frame(angles):
    rotation = frame_rotation('exact', angles)
    world_rotation = conversions.rotation_to_ros(rotation)
    q = conversions.quaternion_from_rotation(world_rotation)
    assert math.isclose(np.linalg.norm(q), 1.0, rel_tol=1e-12)
    for local in np.eye(3):
        # A frame-fixed vector mapped to the world, against the quaternion acting in the world.
        expected = conversions.vector_to_ros(rotation @ local)
        assert_allclose(rotate_by_quaternion(q, conversions.vector_to_ros(local)), expected,
                        atol=1e-12)


def test_quaternion_of_small_angle_matrix_is_nearest_rotation():
    angles = (1e-3, -2e-3, 5e-4)
    q = conversions.quaternion_from_rotation(frame_rotation('paper', angles))
    # To first order a rotation by the vector a has quaternion (a/2, 1).
    assert_allclose(q[:3], np.array(angles) / 2, rtol=1e-5)


def test_reflection_is_refused():
    with pytest.raises(ValueError, match='reflection'):
        conversions.quaternion_from_rotation(np.diag([1.0, 1.0, -1.0]))


@pytest.mark.parametrize('namespace, name, expected', [
    ('/vibsep', interface.FRAME_POSE, '/vibsep/frame/pose'),
    ('vibsep', interface.RESET_SERVICE, '/vibsep/simulator/reset'),
    ('/a/b/', interface.SPEED_CMD, '/a/b/motor/speed_cmd'),
    ('/', interface.SETPOINT, '/motor/setpoint'),
    ('/vibsep', interface.CLOCK, '/clock'),
])
def test_resolve(namespace, name, expected):
    assert interface.resolve(namespace, name) == expected


def euler_rate_angular_velocity(angles, rates):
    """Eq. 13 read in the fixed frame: psi_dot e_x + theta_dot Rx e_y + phi_dot Rx Ry e_z."""
    psi, theta, _ = angles
    rot_x = np.array([[1, 0, 0], [0, math.cos(psi), -math.sin(psi)],
                      [0, math.sin(psi), math.cos(psi)]])
    rot_y = np.array([[math.cos(theta), 0, math.sin(theta)], [0, 1, 0],
                      [-math.sin(theta), 0, math.cos(theta)]])
    return (rates[0] * np.array([1.0, 0, 0]) + rates[1] * rot_x @ [0, 1.0, 0]
            + rates[2] * rot_x @ rot_y @ [0, 0, 1.0])


@pytest.mark.parametrize('angles, rates', [
    ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
    ((0.2, 0.0, 0.0), (0.0, 2.0, 0.0)),
    ((0.2, -0.4, 0.1), (0.5, -1.0, 3.0)),
    ((1.0, 0.7, -2.0), (-0.3, 0.8, 0.2)),
])
def test_frame_angular_velocity_exact(angles, rates):
    state = np.zeros(14)
    state[3:6], state[10:13] = angles, rates
    state[7:10] = (0.1, -0.2, 0.3)  # translation must not leak into the rotation rate
    assert_allclose(frame_angular_velocity('exact', state),
                    euler_rate_angular_velocity(angles, rates), atol=1e-7)


def test_frame_angular_velocity_paper_is_the_angle_rates_of_eq_14():
    state = np.zeros(14)
    state[3:6], state[10:13] = (1e-3, 2e-3, -1e-3), (0.5, -0.2, 0.1)
    assert_allclose(frame_angular_velocity('paper', state), (0.5, -0.2, 0.1), atol=0.0)


@pytest.mark.parametrize('ns, sec, nanosec', [(0, 0, 0), (5_000_000, 0, 5_000_000),
                                              (12_345_000_000_001, 12345, 1)])
def test_stamp_from_ns(ns, sec, nanosec):
    stamp = stamp_from_ns(ns)
    assert (stamp.sec, stamp.nanosec) == (sec, nanosec)
    assert ns_from_stamp(stamp) == ns


def test_shaft_joints_turn_opposite():
    positions, velocities, efforts = conversions.shaft_joint_values(1.5, 100.0, 0.2)
    assert positions == [1.5, -1.5] and velocities == [100.0, -100.0] and efforts == [0.2, -0.2]


def test_shafts_of_the_self_synchronised_drive_each_in_its_own_sense():
    positions, velocities, efforts = conversions.shaft_joint_values(1.5, 100.0, 0.2, 4.0, 98.0, 0.3)
    assert positions == [1.5, -4.0] and velocities == [100.0, -98.0] and efforts == [0.2, -0.3]
    # The phase difference phi_1 - phi_2 is the sum of the two positions.
    assert positions[0] + positions[1] == 1.5 - 4.0
    with pytest.raises(TypeError, match='angle_2, speed_2, torque_2'):
        conversions.shaft_joint_values(1.5, 100.0, 0.2, angle_2=4.0)


@pytest.mark.parametrize('variant', ['exact', 'paper'])
def test_frame_angular_velocity_reads_the_rates_of_a_16_long_state(variant):
    geared, ungeared = np.zeros(14), np.zeros(16)
    geared[3:6] = ungeared[3:6] = (0.02, -0.01, 0.03)
    geared[10:13] = ungeared[11:14] = (0.5, -0.2, 0.1)  # after 7 or 8 coordinates
    geared[13], ungeared[14:16] = 100.0, (100.0, 99.0)  # shaft speeds must not leak in
    ungeared[8:11] = (0.7, 0.8, 0.9)  # nor the translation rates
    assert_allclose(frame_angular_velocity(variant, ungeared), frame_angular_velocity(variant, geared),
                    rtol=0, atol=0)
