"""What a respawned node is given back: the parameters a user changed at run time, and the
drive's commands, setpoints and switches in force.

The supervisor's :class:`TwinWatch` keeps them from ``/parameter_events`` and the drive's latched
topics; :func:`restart_arguments` turns them into ``-p`` arguments, which rcl parses here the way
a restarted node's command line is parsed.
"""

import functools
import time

import node_waits
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import SetBool

from vibsep_ros import interface
from vibsep_ros.interface import conversions, profiles
from vibsep_ros.nodes.motor import MotorNode
from vibsep_ros.supervisor.group import RESTORED_DRIVE_STATE, TwinWatch, restart_arguments

NAMESPACE = '/restore'
STEP_NS = 5_000_000  # one state period at 200 Hz
#: The drive's latched topics: what it restores from, and each motor's power.
LATCHED = (*(topic for _, topic in RESTORED_DRIVE_STATE), *interface.MOTOR_ENABLED)

spin_until = functools.partial(node_waits.spin_until, timeout=20.0)


@pytest.mark.parametrize('value', [
    175.5, 1e-300, 2, True, 'text with spaces', '1.0', 'true', '', [1.0, 0.5, 2.0], [1, 2],
    ['a', 'b c'], [True, False]])
def test_changed_values_come_back_with_their_type(ros, value):
    context, _, _ = ros
    parameter = Parameter('restored', value=value)
    node = MotorNode(context=context, namespace=NAMESPACE, cli_args=[
        '--ros-args', *restart_arguments('other', {}, {'restored': value})])
    try:
        node.declare_parameter('restored', parameter.type_)
        assert node.get_parameter('restored').value == value
    finally:
        node.destroy_node()


def test_restarted_drive_keeps_a_raised_limit_and_the_command_above_the_default(ros):
    context, executor, add = ros
    watch = TwinWatch(NAMESPACE, context)
    add(watch.node)
    drive = add(MotorNode(context=context, namespace=NAMESPACE))
    default_limit = drive.get_parameter('max_speed').value
    raised = default_limit + 40.0
    assert drive.set_parameters([Parameter('max_speed', value=raised),
                                 Parameter('kp', value=0.25)])[0].successful
    deadline = time.monotonic() + 10.0
    while watch.changed.get(interface.MOTOR_NODE) != {'max_speed': raised, 'kp': 0.25}:
        assert time.monotonic() < deadline, f'parameter events not kept: {watch.changed}'
        executor.spin_once(timeout_sec=0.05)
    # The command in force above the default limit, as the drive's latched topics hand it over.
    in_force = {interface.SPEED_CMD_IN_FORCE: default_limit + 20.0, interface.SETPOINT: 90.0}
    arguments = restart_arguments(interface.MOTOR_NODE, in_force,
                                  watch.changed[interface.MOTOR_NODE])
    restarted = MotorNode(context=context, namespace=NAMESPACE, cli_args=['--ros-args', *arguments])
    try:
        assert restarted.get_parameter('max_speed').value == raised
        assert restarted.get_parameter('kp').value == 0.25
        assert restarted.get_parameter('initial_speed').value == default_limit + 20.0
    finally:
        restarted.destroy_node()
    # Without the raised limit the same command would be refused at start: what the watch fixes.
    with pytest.raises(ValueError, match='initial_speed'):
        MotorNode(context=context, namespace=NAMESPACE, cli_args=[
            '--ros-args', *restart_arguments(interface.MOTOR_NODE, in_force)])


def test_events_of_other_twins_and_nested_namespaces_are_not_kept(ros):
    context, executor, add = ros
    watch = TwinWatch(NAMESPACE, context)
    add(watch.node)
    others = [add(MotorNode(context=context, namespace=namespace))
              for namespace in (NAMESPACE + '_2', NAMESPACE + '/inner')]
    mine = add(MotorNode(context=context, namespace=NAMESPACE))
    for node in (*others, mine):
        assert node.set_parameters([Parameter('kp', value=0.125)])[0].successful
    deadline = time.monotonic() + 10.0
    while interface.MOTOR_NODE not in watch.changed:
        assert time.monotonic() < deadline, 'parameter event of the twin not kept'
        executor.spin_once(timeout_sec=0.05)
    # The three events were published before the twin's own, in one context: spin a little
    # more so any of the others would have arrived too.
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    assert watch.changed == {interface.MOTOR_NODE: {'kp': 0.125}}


def latched_values(context, executor):
    """What a subscriber that starts now gets on the drive's latched topics: ``{topic: data}``."""
    node = Node('latched_reader', namespace=NAMESPACE, context=context)
    executor.add_node(node)
    try:
        received = {}
        for topic in LATCHED:
            message_type = profiles.TOPICS[topic][0]
            node.create_subscription(message_type, topic, functools.partial(received.__setitem__, topic),
                                     profiles.LATEST_SETPOINT_QOS)
        spin_until(executor, lambda: len(received) == len(LATCHED), what='every latched topic')
        return {topic: message.data for topic, message in received.items()}
    finally:
        executor.remove_node(node)
        node.destroy_node()


@pytest.mark.parametrize('switched_off', [
    (interface.ENABLE_2_SERVICE,), (interface.ENABLE_2_SERVICE, interface.ENABLE_SERVICE),
    (interface.ENABLE_1_SERVICE,), ()])
def test_restarted_drive_publishes_the_commands_setpoints_and_switches_of_the_one_before(
        ros, switched_off):
    context, executor, add = ros
    watch = TwinWatch(NAMESPACE, context)
    add(watch.node)
    drive = MotorNode(context=context, namespace=NAMESPACE, parameter_overrides=[
        Parameter('initial_speed', value=20.0), Parameter('acceleration', value=100.0)])
    executor.add_node(drive)
    probe = add(Node('restore_probe', namespace=NAMESPACE, context=context))
    commands = {topic: probe.create_publisher(Float64, topic, profiles.COMMAND_QOS)
                for topic in interface.MOTOR_SPEED_CMDS}
    joints = probe.create_publisher(JointState, interface.JOINT_STATES, profiles.STATE_QOS)
    spin_until(executor, lambda: joints.get_subscription_count() > 0 and all(
        p.get_subscription_count() > 0 for p in commands.values()), what='the drive subscriptions')
    for topic, value in zip(interface.MOTOR_SPEED_CMDS, (15.0, 10.0), strict=True):
        commands[topic].publish(Float64(data=value))
    spin_until(executor, lambda: [m.command for m in drive._motors] == [15.0, 10.0],
               what='the motor commands')
    # 100 rad/s^2 over 5 ms states: 0.5 rad/s per state after the first, motor 2 up to its 10.
    for count in range(1, 26):
        message = JointState(name=list(interface.SHAFT_JOINTS), velocity=[0.0, 0.0])
        message.header.stamp = conversions.stamp_from_ns(count * STEP_NS)
        joints.publish(message)
        spin_until(executor, lambda: drive._last_stamp_ns == count * STEP_NS,  # noqa: B023
                   what='the drive taking the joint state')
    for service in switched_off:
        client = probe.create_client(SetBool, service)
        assert client.wait_for_service(timeout_sec=10.0), f'no service {service}'
        future = client.call_async(SetBool.Request(data=False))
        spin_until(executor, future.done, what=f'answer of {service}')
        assert future.result().success
    on = {service: service not in switched_off for service in (
        interface.ENABLE_SERVICE, interface.ENABLE_1_SERVICE, interface.ENABLE_2_SERVICE)}
    powered = [on[interface.ENABLE_SERVICE] and on[s] for s in interface.MOTOR_ENABLE_SERVICES]
    expected = {interface.SPEED_CMD_IN_FORCE: 15.0, interface.SPEED_CMD_2_IN_FORCE: 10.0,
                interface.SETPOINT: 12.0, interface.SETPOINT_2: 10.0,
                **dict(zip(interface.ENABLE_IN_FORCE, on.values(), strict=True)),
                **dict(zip(interface.MOTOR_ENABLED, powered, strict=True))}
    restored = {topic: value for topic, value in expected.items() if topic not in interface.MOTOR_ENABLED}
    spin_until(executor, lambda: watch.in_force == restored, what='the watch keeping the drive state')
    before = latched_values(context, executor)
    assert before == expected
    executor.remove_node(drive)
    drive.destroy_node()  # as killed: the watch keeps what it had

    arguments = restart_arguments(interface.MOTOR_NODE, watch.in_force)
    restarted = add(MotorNode(context=context, namespace=NAMESPACE, cli_args=[
        '--ros-args', *arguments, '-p', 'diagnostics_period:=0.1']))
    assert latched_values(context, executor) == before
    assert [m.command for m in restarted._motors] == [15.0, 10.0]
    diagnostics = []
    probe.create_subscription(DiagnosticArray, interface.DIAGNOSTICS, diagnostics.append, QoSProfile(depth=100))
    wanted = restarted.get_fully_qualified_name()
    spin_until(executor, lambda: any(s.name == wanted for a in diagnostics for s in a.status),
               what='the restarted drive diagnostics')
    status = next(s for a in diagnostics for s in a.status if s.name == wanted)
    off = [f'motor {number} switched off' for number, service in
           enumerate(interface.MOTOR_ENABLE_SERVICES, start=1) if not on[service]]
    level = (DiagnosticStatus.ERROR if off else
             DiagnosticStatus.WARN if not on[interface.ENABLE_SERVICE] else DiagnosticStatus.OK)
    assert status.level == level and all(words in status.message for words in off), status.message
