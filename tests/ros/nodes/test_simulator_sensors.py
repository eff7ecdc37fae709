"""The simulator's virtual IMUs (issue 11 s.2) over real DDS in a private context and executor."""

import functools
import math

import node_waits
import numpy as np
import pytest
from numpy.testing import assert_allclose
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64
from std_srvs.srv import SetBool

from vibsep_core.params import load_params
from vibsep_core.sensors import LiveSensors, SensorSet
from vibsep_ros import interface
from vibsep_ros.interface import conversions, profiles
from vibsep_ros.nodes.simulator import SimulatorNode

NAMESPACE = '/sensortest'
NAMES = interface.DEFAULT_SENSOR_NAMES
DEFAULT_RATE_HZ = 500.0

spin_until = functools.partial(node_waits.spin_until, timeout=20.0)


def simulator(context, **parameters):
    overrides = [Parameter(k, value=v) for k, v in parameters.items()]
    return SimulatorNode(context=context, namespace=NAMESPACE, parameter_overrides=overrides)


class ImuProbe:
    """Records every message of the sensor topics of ``names``."""

    def __init__(self, context, add, names=NAMES):
        self.node = add(Node('imu_probe', namespace=NAMESPACE, context=context))
        self.received = {name: [] for name in names}
        for name in names:
            self.node.create_subscription(Imu, interface.sensor_topic(name),
                                          self.received[name].append, profiles.SENSOR_QOS)

    def stamps_ns(self, name):
        return np.array([conversions.ns_from_stamp(m.header.stamp) for m in self.received[name]])

    def wait_for(self, executor, count, what):
        for messages in self.received.values():
            messages.clear()
        spin_until(executor, lambda: all(len(m) >= count for m in self.received.values()),
                   what=what)

    def acceleration(self, name):
        return np.array([[m.linear_acceleration.x, m.linear_acceleration.y,
                          m.linear_acceleration.z] for m in self.received[name]])


def test_imu_topics_frames_covariances_and_rate_by_stamps(ros):
    context, executor, add = ros
    probe = ImuProbe(context, add)
    add(simulator(context, real_time_factor=1.0))
    # Messages before discovery matched the probe are lost (volatile QoS): count from later.
    probe.wait_for(executor, 5, 'first IMU samples')
    probe.wait_for(executor, 100, '100 IMU samples per sensor')
    sensors = SensorSet.corners(load_params())
    for name in NAMES:
        first = probe.received[name][0]
        assert first.header.frame_id == f'vibsep/{name}'
        assert first.orientation_covariance[0] == -1.0
        # Densities and rate: sigma_d^2 = density^2 * rate on the diagonals, 0 elsewhere.
        accel_variance = sensors.accel_noise_density ** 2 * DEFAULT_RATE_HZ
        gyro_variance = sensors.gyro_noise_density ** 2 * DEFAULT_RATE_HZ
        assert_allclose(np.reshape(first.linear_acceleration_covariance, (3, 3)),
                        accel_variance * np.eye(3), rtol=1e-12, atol=0.0)
        assert_allclose(np.reshape(first.angular_velocity_covariance, (3, 3)),
                        gyro_variance * np.eye(3), rtol=1e-12, atol=0.0)
        stamps = probe.stamps_ns(name)
        assert np.all(np.diff(stamps) == 1_000_000_000 / DEFAULT_RATE_HZ), np.diff(stamps)
    types = dict(probe.node.get_topic_names_and_types())
    for name in NAMES:
        assert types[f'{NAMESPACE}/sensors/{name}/imu'] == ['sensor_msgs/msg/Imu']


def test_at_rest_the_accelerometers_read_plus_g_on_z_within_the_noise(ros):
    context, executor, add = ros
    probe = ImuProbe(context, add)
    node = add(simulator(context, real_time_factor=0.0, **{'model.y_d': 0.0}))
    probe.wait_for(executor, 5, 'first IMU samples')
    probe.wait_for(executor, 400, '400 IMU samples per sensor')
    sensors = node._sensor_set
    count = len(probe.received[NAMES[0]])
    # Each axis: constant bias within +-accel_bias, white noise averaged over the samples.
    tolerance = sensors.accel_bias + 5.0 * sensors.accel_noise_std / math.sqrt(count)
    for name in NAMES:
        mean = probe.acceleration(name).mean(axis=0)
        assert_allclose(mean, [0.0, 0.0, load_params().g], rtol=0.0, atol=tolerance)
        spread = probe.acceleration(name).std(axis=0)
        assert_allclose(spread, sensors.accel_noise_std, rtol=0.25)


def test_noise_free_readings_equal_the_core_sensors_at_the_published_state(ros):
    context, executor, add = ros
    probe = ImuProbe(context, add)
    node = add(simulator(context, real_time_factor=0.0, sensor_rate=200.0,
                         accel_noise_density=0.0, accel_bias=0.0, gyro_noise_density=0.0))
    drive = probe.node.create_publisher(Float64, interface.SETPOINT, profiles.SETPOINT_QOS)
    drive.publish(Float64(data=104.72))
    spin_until(executor, lambda: node._setpoint == 104.72, what='the setpoint')
    spin_until(executor, lambda: node._sim.t > 0.5, what='0.5 s of run-up')
    pause = probe.node.create_client(SetBool, interface.PAUSE_SERVICE)
    future = pause.call_async(SetBool.Request(data=True))
    spin_until(executor, future.done, what='pause')
    paused_ns = round(node._sim.t * 1e9)
    spin_until(executor, lambda: all(m and conversions.ns_from_stamp(m[-1].header.stamp) == paused_ns
                                     for m in probe.received.values()), what='the paused sample')
    live = LiveSensors(SensorSet.corners(load_params(), accel_noise_density=0.0, accel_bias=0.0,
                                         gyro_noise_density=0.0), 'exact', load_params())
    expected_force, expected_rate = live.read(node._sim.state, 104.72)
    assert np.abs(expected_rate).max() > 1e-3  # the frame is moving: a meaningful comparison
    for index, name in enumerate(NAMES):
        message = probe.received[name][-1]
        force = message.linear_acceleration
        rate = message.angular_velocity
        assert_allclose([force.x, force.y, force.z], expected_force[index], rtol=1e-12, atol=1e-12)
        assert_allclose([rate.x, rate.y, rate.z], expected_rate[index], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize('name, value, reason', [
    ('sensor_rate', 300.0, 'sensor_rate: must be a whole number of physics steps'),
    ('sensor_rate', 2000.0, 'out of range'),
    ('sensor_names', ['corner_1', 'corner_1', 'corner_3', 'corner_4'], 'sensor_names: must be unique'),
    ('sensor_names', ['corner_1', '2nd', 'corner_3', 'corner_4'],
     "sensor_names: each must be a letter followed by letters, digits or '_'"),
    ('sensor_positions', [0.1, 0.2, 0.3], 'sensor_positions: must be 4 (x, y, z) triples'),
    ('accel_noise_density', -1.0, 'out of range'),
    ('sensor_seed', -3, 'out of range'),
])
def test_bad_sensor_parameters_are_refused_with_a_reason_and_the_node_keeps_running(
        ros, name, value, reason):
    context, executor, add = ros
    probe = ImuProbe(context, add)
    node = add(simulator(context, real_time_factor=1.0))
    before = node._sensor_set
    result = node.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful
    assert reason in result.reason, result.reason
    assert node._sensor_set is before
    probe.wait_for(executor, 20, 'IMU samples after the refused change')
