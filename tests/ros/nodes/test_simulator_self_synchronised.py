"""The simulator of the self-synchronised drive (issue 20): two shafts, two motors, 8 DOF.

The live twin runs in a private context; what it publishes is compared with the core run offline
from rest with the same setpoints (``FixedStepSimulator`` for the joint states, ``simulate`` and
``read_trajectory`` for the IMUs). A switched-off motor is checked against the documented
offline stand-in, a motor of zero torque (``T_s_2 = 0``).
"""

import functools

import node_waits
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from numpy.testing import assert_allclose
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Bool, Float64
from std_srvs.srv import SetBool, Trigger

from vibsep_core.integrate import FixedStepSimulator, simulate
from vibsep_core.params import load_params
from vibsep_core.sensors import SensorSet, read_trajectory
from vibsep_ros import interface
from vibsep_ros.interface import conversions, profiles
from vibsep_ros.nodes.simulator import SimulatorNode

NAMESPACE = '/synctest'
STEPS_PER_STATE = 5  # 1 ms physics steps, 200 Hz states
RUN_S = 0.6  # simulated s compared
DEPTH = 5000  # every message of a run fits the probe's queues
NOISE_FREE = {'accel_noise_density': 0.0, 'accel_bias': 0.0, 'gyro_noise_density': 0.0}

TIMEOUT_S = 30.0  # s: the bound of a wait for a message or an answer, unless told
spin_until = functools.partial(node_waits.spin_until, timeout=TIMEOUT_S)


def simulator(context, **parameters):
    overrides = [Parameter(k, value=v) for k, v in parameters.items()]
    return SimulatorNode(context=context, namespace=NAMESPACE, parameter_overrides=overrides)


class Probe:
    """Records joint states, corner_1's IMU and /diagnostics; commands the simulator as the drive."""

    def __init__(self, context, add):
        self.node = add(Node('sync_probe', namespace=NAMESPACE, context=context))
        self.joints, self.imu, self.diagnostics = [], [], []
        reliable = QoSProfile(depth=DEPTH)
        self.node.create_subscription(JointState, interface.JOINT_STATES, self.joints.append, reliable)
        self.node.create_subscription(Imu, interface.sensor_topic('corner_1'), self.imu.append, reliable)
        self.node.create_subscription(*profiles.TOPICS[interface.DIAGNOSTICS][:1], interface.DIAGNOSTICS,
                                      self.diagnostics.append, QoSProfile(depth=100))
        self.setpoints = [self.node.create_publisher(Float64, name, profiles.SETPOINT_QOS)
                          for name in interface.MOTOR_SETPOINTS]
        self.enabled = [self.node.create_publisher(Bool, name, profiles.ENABLED_QOS)
                        for name in interface.MOTOR_ENABLED]

    def call(self, executor, service_type, name, request):
        return node_waits.call_service(self.node, executor, service_type, name, request, TIMEOUT_S)

    def simulator_status(self):
        for array in reversed(self.diagnostics):
            for status in array.status:
                if status.name == interface.resolve(NAMESPACE, interface.SIMULATOR_NODE):
                    return status, {kv.key: kv.value for kv in status.values}
        return None, None


def newest_run(messages):
    """The messages after the last stamp that went back (a reset), with their stamps, ns."""
    stamps = np.array([conversions.ns_from_stamp(m.header.stamp) for m in messages])
    back = np.flatnonzero(np.diff(stamps) < 0)
    start = back[-1] + 1 if back.size else 0
    return messages[start:], stamps[start:]


@pytest.fixture
def twin(ros):
    context, executor, add = ros
    probe = Probe(context, add)
    node = add(simulator(context, **{'model.drive': 'self_synchronised', 'real_time_factor': 0.0,
                                     'diagnostics_period': 0.2, **NOISE_FREE}))
    return node, probe, executor


@pytest.mark.parametrize('setpoint_2, motor_2_on', [(90.0, True), (100.0, False)])
def test_joint_states_and_imus_equal_the_core_run_offline(twin, setpoint_2, motor_2_on):
    node, probe, executor = twin
    setpoint = 100.0
    spin_until(executor, lambda: node._sim.step_count > 100, what='the twin running')
    assert probe.call(executor, SetBool, interface.PAUSE_SERVICE, SetBool.Request(data=True)).success
    probe.setpoints[0].publish(Float64(data=setpoint))
    probe.setpoints[1].publish(Float64(data=setpoint_2))
    probe.enabled[1].publish(Bool(data=motor_2_on))
    spin_until(executor, lambda: (node._setpoint, node._setpoint_2, node._sim.motor_enabled)
               == (setpoint, setpoint_2, (True, motor_2_on)), what='setpoints and switch applied')
    assert probe.call(executor, Trigger, interface.RESET_SERVICE, Trigger.Request()).success
    assert probe.call(executor, SetBool, interface.PAUSE_SERVICE, SetBool.Request(data=False)).success
    spin_until(executor, lambda: node._sim.t >= RUN_S, what=f'{RUN_S} s simulated')
    assert probe.call(executor, SetBool, interface.PAUSE_SERVICE, SetBool.Request(data=True)).success
    last_ns = node._sim.step_count // STEPS_PER_STATE * STEPS_PER_STATE * 1_000_000
    last_imu_ns = node._sim.step_count // 2 * 2 * 1_000_000  # 500 Hz: every other step
    spin_until(executor, lambda: probe.joints and probe.joints[-1].header.stamp
               == conversions.stamp_from_ns(last_ns) and probe.imu and probe.imu[-1].header.stamp
               == conversions.stamp_from_ns(last_imu_ns), what='the last joint state and IMU sample')
    joints, joint_stamps = newest_run(probe.joints)
    imu, imu_stamps = newest_run(probe.imu)
    assert joint_stamps[0] == 0 and len(joints) > 100 and len(imu) > 200

    # Offline, the same machine; the switched-off motor 2 as a motor of no torque.
    params = load_params().replace(drive='self_synchronised')
    if not motor_2_on:
        params = params.replace(T_s_2=0.0, T_k_2=0.0)
    offline = FixedStepSimulator('exact', params, 1e-3)
    expected = {0: (offline.state.copy(), 0.0, 0.0)}
    while offline.step_count * 1_000_000 < joint_stamps[-1]:
        offline.advance(STEPS_PER_STATE, setpoint, setpoint_2)
        expected[offline.step_count * 1_000_000] = (offline.state.copy(), offline.torque, offline.torque_2)
    for message, stamp in zip(joints, joint_stamps, strict=True):
        state, torque, torque_2 = expected[int(stamp)]
        assert message.name == ['shaft_1', 'shaft_2']
        # Each shaft in its own sense: shaft 2 turns at -phi_2 (state: phi_1, phi_2 at 6, 7;
        # their rates at 14, 15).
        assert_allclose(message.position, [state[6], -state[7]], rtol=0, atol=1e-9)
        assert_allclose(message.velocity, [state[14], -state[15]], rtol=0, atol=1e-7)
        assert_allclose(message.effort, [torque, -torque_2], rtol=0, atol=1e-9)
    if not motor_2_on:
        assert all(message.effort[1] == 0.0 for message in joints)
        final = expected[int(joint_stamps[-1])][0]
        assert final[14] - final[15] > 1.0  # the unpowered shaft 2 lags behind

    run = simulate(params, RUN_S, variant='exact', dt=1e-3, sample_dt=1e-3, setpoint=setpoint,
                   setpoint_2=setpoint_2)
    readings = read_trajectory(SensorSet.corners(params, **NOISE_FREE), run, noise=False)
    by_stamp = {round(t * 1e9): index for index, t in enumerate(readings.t)}
    compared = 0
    for message, stamp in zip(imu, imu_stamps, strict=True):
        if int(stamp) in by_stamp:
            index = by_stamp[int(stamp)]
            a = message.linear_acceleration
            assert_allclose([a.x, a.y, a.z], readings.linear_acceleration[index, 0], rtol=0, atol=1e-8)
            w = message.angular_velocity
            assert_allclose([w.x, w.y, w.z], readings.angular_velocity[index, 0], rtol=0, atol=1e-10)
            compared += 1
    assert compared > 200

    probe.diagnostics.clear()
    spin_until(executor, lambda: probe.simulator_status()[0] is not None, what='diagnostics')
    status, values = probe.simulator_status()
    assert status.level == DiagnosticStatus.OK
    assert values['drive'] == 'self_synchronised'
    assert values['motor_enabled'] == f'True, {motor_2_on}'
    assert float(values['setpoint_2_rad_s']) == setpoint_2


@pytest.mark.parametrize('name, value, reason', [
    ('model.drive', 'belt', "drive: must be one of geared, self_synchronised (got 'belt')"),
    ('model.motor_model', 'stepper', "motor_model: must be one of linear, induction (got 'stepper')"),
    ('model.T_s_2', -1.0, 'T_s_2: must be >= 0 N m (got -1.0)'),
    ('model.s_k_2', 2.0, 's_k_2: must be in [0.001, 1]'),
    ('model.drive', 3.0, 'Wrong parameter type'),
])
def test_bad_drive_parameters_are_refused_and_the_twin_runs_on(twin, name, value, reason):
    node, _, executor = twin
    before = node._sim.params
    result = node.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful
    assert reason in result.reason
    assert node._sim.params is before
    steps = node._sim.step_count
    spin_until(executor, lambda: node._sim.step_count > steps + 50, what='the twin running on')


def test_drive_change_at_run_time_goes_on_from_rest(ros):
    context, executor, add = ros
    probe = Probe(context, add)
    node = add(simulator(context, real_time_factor=0.0))
    spin_until(executor, lambda: node._sim.step_count > 100, what='the geared twin running')
    assert node._sim.state.size == 14
    result = node.set_parameters([Parameter('model.drive', value='self_synchronised'),
                                  Parameter('model.motor_model', value='induction')])[0]
    assert result.successful, result.reason
    assert node._sim.state.size == 16 and node._sim.params.motor_model == 'induction'
    steps = node._sim.step_count
    spin_until(executor, lambda: node._sim.step_count > steps + 50, what='the 8-DOF twin running')
    spin_until(executor, lambda: probe.joints and probe.joints[-1].header.stamp.nanosec
               >= conversions.stamp_from_ns(steps * 1_000_000).nanosec + 50_000_000,
               what='joint states of the 8-DOF twin')
    assert len(probe.joints[-1].position) == 2
