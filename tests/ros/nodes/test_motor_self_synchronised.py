"""The drive of the self-synchronised machine (issue 20): a command and a switch per motor.

The drive runs in a private context against joint states published by the test (standing in for
the simulator, stamped in simulation time), and, for the torque of a tripped motor, against the
simulator of the 8-DOF machine.
"""

import functools
import math

import node_waits
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from numpy.testing import assert_allclose
from rcl_interfaces.msg import Log
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64
from std_srvs.srv import SetBool

from vibsep_ros import interface
from vibsep_ros.interface import conversions, profiles
from vibsep_ros.nodes.motor import MotorNode
from vibsep_ros.nodes.simulator import SimulatorNode

NAMESPACE = '/drivetest'
STEP_NS = 5_000_000  # one state period at 200 Hz

spin_until = functools.partial(node_waits.spin_until, timeout=20.0)


class Probe:
    """The user of the drive and its simulator stand-in: commands, switches, joint states
    (``stand_in=False`` beside a real simulator, which then feeds the drive in memory)."""

    def __init__(self, context, add, drive, executor, *, stand_in=True):
        self.node = add(Node('drive_probe', namespace=NAMESPACE, context=context))
        self.drive, self.executor = drive, executor
        self.setpoints = {name: [] for name in interface.MOTOR_SETPOINTS}
        for name, received in self.setpoints.items():
            self.node.create_subscription(Float64, name, received.append, profiles.SETPOINT_QOS)
        self.enabled = {name: [] for name in interface.MOTOR_ENABLED}
        for name, received in self.enabled.items():
            self.node.create_subscription(Bool, name, received.append, profiles.ENABLED_QOS)
        self.diagnostics = []
        self.node.create_subscription(DiagnosticArray, interface.DIAGNOSTICS, self.diagnostics.append,
                                      QoSProfile(depth=100))
        self.logs = []
        self.node.create_subscription(Log, '/rosout', self.logs.append, QoSProfile(depth=100))
        self.commands = {name: self.node.create_publisher(Float64, name, profiles.COMMAND_QOS)
                         for name in (interface.SPEED_CMD, *interface.MOTOR_SPEED_CMDS)}
        self.joints = self.node.create_publisher(JointState, interface.JOINT_STATES, profiles.STATE_QOS)
        self.stamp_ns = 0
        spin_until(executor, lambda: all(p.get_subscription_count() > 0 for p in self.commands.values())
                   and (self.joints.get_subscription_count() > 0 or not stand_in),
                   what='the drive subscriptions')
        spin_until(executor, lambda: all(self.setpoints.values()) and all(self.enabled.values()),
                   what='the latched setpoints and switches')

    def command(self, topic, value):
        self.commands[topic].publish(Float64(data=value))

    def run(self, count, speeds=(0.0, 0.0)):
        """Publish ``count`` joint states (motor 1's and motor 2's shaft speeds); return the
        setpoints (motor 1, motor 2) in force after each."""
        answers = []
        for _ in range(count):
            self.stamp_ns += STEP_NS
            message = JointState(name=list(interface.SHAFT_JOINTS),
                                 velocity=[speeds[0], -speeds[1]])  # shaft 2 in its own sense
            message.header.stamp = conversions.stamp_from_ns(self.stamp_ns)
            self.joints.publish(message)
            spin_until(self.executor, lambda: self.drive._last_stamp_ns == self.stamp_ns and all(
                received[-1].data == motor.setpoint for received, motor
                in zip(self.setpoints.values(), self.drive._motors, strict=True)),
                what='the drive taking the joint state')
            answers.append([received[-1].data for received in self.setpoints.values()])
        return np.array(answers)

    def switch(self, service, on):
        client = self.node.create_client(SetBool, service)
        assert client.wait_for_service(timeout_sec=10.0), f'no service {service}'
        future = client.call_async(SetBool.Request(data=on))
        spin_until(self.executor, future.done, what=f'answer of {service}')
        return future.result()

    def fresh_status(self):
        """The drive's diagnostics published after this call: (level, message, values)."""
        self.diagnostics.clear()
        wanted = interface.resolve(NAMESPACE, interface.MOTOR_NODE)

        def found():
            return next((s for a in self.diagnostics for s in a.status if s.name == wanted), None)
        spin_until(self.executor, lambda: found() is not None, what='the drive diagnostics')
        status = found()
        return status.level, status.message, {kv.key: kv.value for kv in status.values}


def motor(context, **parameters):
    overrides = [Parameter(k, value=v) for k, v in parameters.items()]
    return MotorNode(context=context, namespace=NAMESPACE, parameter_overrides=overrides)


@pytest.fixture
def drive(ros):
    context, executor, add = ros
    node = add(motor(context, initial_speed=20.0, acceleration=100.0, diagnostics_period=0.1))
    return node, Probe(context, add, node, executor)


def test_each_motor_takes_its_own_command(drive):
    node, probe = drive
    probe.command(interface.SPEED_CMD_2, 10.0)
    spin_until(probe.executor, lambda: node._motors[1].command == 10.0, what='motor 2 command')
    # 100 rad/s^2 over 5 ms joint states: 0.5 rad/s per state from the first (which starts the
    # clock); motor 1 toward 20, motor 2 toward 10.
    ramp = 0.5 * np.arange(50)
    assert_allclose(probe.run(50), np.column_stack([np.minimum(ramp, 20.0), np.minimum(ramp, 10.0)]),
                    atol=1e-12)
    probe.command(interface.SPEED_CMD_1, 15.0)
    spin_until(probe.executor, lambda: node._motors[0].command == 15.0, what='motor 1 command')
    assert_allclose(probe.run(12)[-1], [15.0, 10.0], atol=1e-12)
    probe.command(interface.SPEED_CMD, 12.0)  # both
    spin_until(probe.executor, lambda: [m.command for m in node._motors] == [12.0, 12.0],
               what='the common command')
    assert_allclose(probe.run(10)[-1], [12.0, 12.0], atol=1e-12)
    _, _, values = probe.fresh_status()
    assert values['speed_command_rad_s'] == '12' and values['speed_command_2_rad_s'] == '12'
    # Each setpoint topic's own count, which the logger checks its recording against.
    assert {name: int(values[interface.published_count_key(name)]) for name in interface.MOTOR_SETPOINTS} == {
        name: len(received) for name, received in probe.setpoints.items()}


@pytest.mark.parametrize('topic, value, words', [
    (interface.SPEED_CMD_2, math.nan, 'motor 2: speed command nan rad/s rejected'),
    (interface.SPEED_CMD_1, -3.0, 'motor 1: speed command -3.0 rad/s rejected'),
    (interface.SPEED_CMD_2, 161.0, 'motor 2: speed command 161.0 rad/s rejected'),
])
def test_bad_motor_command_is_rejected_naming_the_motor(drive, topic, value, words):
    node, probe = drive
    probe.command(topic, value)
    spin_until(probe.executor, lambda: any(words in log.msg for log in probe.logs), what='the warning')
    log = next(log for log in probe.logs if words in log.msg)
    assert log.level == Log.WARN and '[0, 160] rad/s' in log.msg and 'keeping 20 rad/s' in log.msg
    assert [m.command for m in node._motors] == [20.0, 20.0]
    assert probe.run(3).shape == (3, 2)  # the drive steps on


def test_tripped_motor_is_an_error_until_it_is_back_and_ramps_from_its_shaft(drive):
    node, probe = drive
    probe.run(60, speeds=(20.0, 20.0))
    assert probe.fresh_status()[0] == DiagnosticStatus.OK
    answer = probe.switch(interface.ENABLE_2_SERVICE, False)
    tripped_at = probe.stamp_ns * 1e-9
    assert answer.success and answer.message == f'motor 2 switched off at t = {tripped_at:.3f} s'
    spin_until(probe.executor, lambda: not probe.enabled[interface.MOTOR_ENABLED_2][-1].data,
               what='motor 2 off')
    assert probe.enabled[interface.MOTOR_ENABLED_1][-1].data
    level, message, values = probe.fresh_status()
    assert level == DiagnosticStatus.ERROR
    assert message == f'motor 2 switched off since t = {tripped_at:.3f} s'
    assert values['motor_2_enabled'] == 'False' and values['motor_1_enabled'] == 'True'
    # Off, motor 2's setpoint stays; its shaft slows down meanwhile.
    probe.command(interface.SPEED_CMD, 30.0)
    spin_until(probe.executor, lambda: node._motors[1].command == 30.0, what='the command')
    setpoints = probe.run(10, speeds=(20.0, 8.0))
    assert_allclose(setpoints[:, 1], 20.0, atol=0.0)
    assert_allclose(setpoints[-1, 0], 25.0, atol=1e-12)  # motor 1 ramps on: 10 x 0.5 rad/s
    assert probe.switch(interface.ENABLE_2_SERVICE, True).message.startswith('motor 2 switched on')
    spin_until(probe.executor, lambda: probe.enabled[interface.MOTOR_ENABLED_2][-1].data,
               what='motor 2 on')
    # Back on, it ramps from its shaft's speed (8 rad/s), not from its old setpoint.
    assert_allclose(probe.run(2, speeds=(25.0, 8.0))[:, 1], [8.5, 9.0], atol=1e-12)
    level, message, values = probe.fresh_status()
    assert (level, message, values['motor_2_enabled']) == (DiagnosticStatus.OK, 'running', 'True')
    assert probe.switch(interface.ENABLE_2_SERVICE, True).message == 'motor 2 already on'


def test_drive_off_switches_both_motors_and_warns(drive):
    _, probe = drive
    probe.run(3)
    assert probe.switch(interface.ENABLE_SERVICE, False).success
    spin_until(probe.executor, lambda: not any(r[-1].data for r in probe.enabled.values()),
               what='both motors off')
    level, message, values = probe.fresh_status()
    assert level == DiagnosticStatus.WARN and message.startswith('drive switched off since t = ')
    assert values['drive_enabled'] == 'False'
    assert probe.switch(interface.ENABLE_SERVICE, True).success
    spin_until(probe.executor, lambda: all(r[-1].data for r in probe.enabled.values()),
               what='both motors on')
    assert probe.fresh_status()[0] == DiagnosticStatus.OK


def test_switched_off_motor_gives_no_torque_in_the_twin(ros):
    context, executor, add = ros
    simulator = add(SimulatorNode(context=context, namespace=NAMESPACE, parameter_overrides=[
        Parameter('model.drive', value='self_synchronised'), Parameter('sensors_enabled', value=False)]))
    node = add(motor(context, initial_speed=60.0, acceleration=1000.0, diagnostics_period=0.1))
    probe = Probe(context, add, node, executor, stand_in=False)
    joints = []
    probe.node.create_subscription(JointState, interface.JOINT_STATES, joints.append, QoSProfile(depth=1000))
    spin_until(executor, lambda: joints and joints[-1].velocity[0] > 30.0, what='the shafts turning')
    assert joints[-1].effort[1] != 0.0
    assert probe.switch(interface.ENABLE_2_SERVICE, False).success
    spin_until(executor, lambda: simulator._sim.motor_enabled == (True, False), what='motor 2 off in the model')
    assert probe.fresh_status()[0] == DiagnosticStatus.ERROR
    after = states_after(executor, simulator, joints)
    assert all(message.effort[1] == 0.0 for message in after)
    assert all(message.effort[0] != 0.0 for message in after)
    assert probe.switch(interface.ENABLE_2_SERVICE, True).success
    spin_until(executor, lambda: simulator._sim.motor_enabled == (True, True), what='motor 2 on in the model')
    assert all(message.effort[1] != 0.0 for message in states_after(executor, simulator, joints))
    assert probe.fresh_status()[0] == DiagnosticStatus.OK


def states_after(executor, simulator, joints, count=10):
    """The first ``count`` joint states stamped after the simulator's present time."""
    now_ns = simulator._sim.step_count * 1_000_000

    def later():
        return [m for m in joints if conversions.ns_from_stamp(m.header.stamp) > now_ns]
    spin_until(executor, lambda: len(later()) >= count, what='joint states after the switch')
    return later()[:count]


def test_motor_2_starts_from_its_own_command_and_setpoint_or_from_motor_1s(ros):
    context, _, add = ros
    own = add(motor(context, initial_speed=20.0, initial_speed_2=12.5, initial_setpoint=18.0,
                    initial_setpoint_2=11.0))
    assert [(m.command, m.setpoint) for m in own._motors] == [(20.0, 18.0), (12.5, 11.0)]
    shared = add(motor(context, initial_speed=20.0, initial_setpoint=18.0))  # -1: motor 1's
    assert [(m.command, m.setpoint) for m in shared._motors] == [(20.0, 18.0), (20.0, 18.0)]


@pytest.mark.parametrize('parameters, words', [
    ({'initial_speed_2': 170.0}, 'initial_speed_2: speed command 170.0 rad/s rejected: must be a '
                                 'finite number in [0, 160] rad/s'),
    ({'initial_speed_2': -0.5}, 'initial_speed_2: speed command -0.5 rad/s rejected'),
    ({'initial_setpoint_2': 250.0}, 'initial_setpoint_2: must be -1 or in [0, max_setpoint 200] '
                                    'rad/s (got 250)'),
    ({'initial_setpoint_2': -0.5}, 'initial_setpoint_2: must be -1 or in [0, max_setpoint 200]'),
])
def test_bad_initial_value_of_motor_2_is_refused_naming_it(ros, parameters, words):
    context, _, _ = ros
    with pytest.raises(ValueError) as refused:
        motor(context, **parameters)
    assert words in str(refused.value)


def test_out_of_range_or_mistyped_restore_parameter_is_refused_by_ros(ros):
    context, _, _ = ros
    for argument, refusal in (('initial_speed_2:=-2.0', InvalidParameterValueException),
                              ('initial_enabled_2:=0.5', InvalidParameterTypeException)):
        with pytest.raises(refusal, match=argument.split(':=')[0]):
            MotorNode(context=context, namespace=NAMESPACE, cli_args=['--ros-args', '-p', argument])


def test_a_drive_started_with_a_motor_off_keeps_it_off_with_its_error(ros):
    context, executor, add = ros
    node = add(motor(context, initial_speed=20.0, acceleration=100.0, diagnostics_period=0.1,
                     initial_enabled_2=False))
    probe = Probe(context, add, node, executor)
    assert [r[-1].data for r in probe.enabled.values()] == [True, False]
    level, message, values = probe.fresh_status()
    assert (level, message) == (DiagnosticStatus.ERROR, 'motor 2 switched off before the first joint state')
    assert values['motor_2_enabled'] == 'False'
    assert_allclose(probe.run(5)[-1], [2.0, 0.0], atol=1e-12)  # motor 2 gives nothing, holds 0
    assert probe.switch(interface.ENABLE_2_SERVICE, True).message.startswith('motor 2 switched on')
    spin_until(executor, lambda: probe.enabled[interface.MOTOR_ENABLED_2][-1].data, what='motor 2 on')
    assert probe.fresh_status()[0] == DiagnosticStatus.OK
