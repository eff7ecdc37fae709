"""What a respawned node is given back: the parameters a user changed at run time.

The supervisor's :class:`TwinWatch` keeps them from ``/parameter_events``;
:func:`restart_arguments` turns them into ``-p`` arguments, which rcl parses here the way a
restarted node's command line is parsed.
"""

import time

import pytest
from rclpy.parameter import Parameter

from vibsep_ros import interface
from vibsep_ros.nodes.motor import MotorNode
from vibsep_ros.supervisor.group import TwinWatch, restart_arguments

NAMESPACE = '/restore'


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
