"""``vibsep-ros motor off|on [1|2]``: the drive's switches from the command line.

The drive (``MotorNode``) runs in the test's private context; ``vibsep-ros`` runs as the user
runs it, a process on the same DDS domain, and the test spins the drive until it exits. What the
command prints is the drive's own answer; what the drive did is read independently from its
latched ``motor/enabled_1`` and ``motor/enabled_2`` (each motor's power).
"""

import os
import subprocess
import sys
from pathlib import Path

import node_waits
import pytest
from rclpy.node import Node
from std_msgs.msg import Bool

from vibsep_ros import interface
from vibsep_ros.interface import profiles
from vibsep_ros.nodes.motor import MotorNode

NAMESPACE = '/clitest'
VIBSEP_ROS = Path(sys.executable).with_name('vibsep-ros')
TIMEOUT_S = 30.0


@pytest.fixture
def drive(ros):
    context, executor, add = ros
    add(MotorNode(context=context, namespace=NAMESPACE))
    probe = add(Node('switch_probe', namespace=NAMESPACE, context=context))
    powered = {name: [] for name in interface.MOTOR_ENABLED}
    for name, received in powered.items():
        probe.create_subscription(Bool, name, lambda message, into=received: into.append(message.data),
                                  profiles.ENABLED_QOS)
    node_waits.spin_until(executor, lambda: all(powered.values()), TIMEOUT_S, 'the latched switches')
    return executor, powered


def vibsep_ros(executor, domain_id, *argv):
    """Run ``vibsep-ros --namespace NAMESPACE ARGV`` while spinning the drive; (code, stdout, stderr)."""
    environment = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id)}
    process = subprocess.Popen([str(VIBSEP_ROS), '--namespace', NAMESPACE, '--timeout', '20', *argv],
                               env=environment, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        node_waits.spin_until(executor, lambda: process.poll() is not None, TIMEOUT_S, 'vibsep-ros to answer')
    finally:
        if process.poll() is None:
            process.kill()
    out, err = process.communicate(timeout=TIMEOUT_S)
    return process.returncode, out, err


@pytest.mark.parametrize('argv, answer, power', [
    (('motor', 'off'), 'drive switched off before the first joint state', [False, False]),
    (('motor', 'off', '2'), 'motor 2 switched off before the first joint state', [True, False]),
    (('motor', 'on'), 'drive already on', [True, True]),
])
def test_motor_switches_answer_with_what_the_drive_said(drive, domain_id, argv, answer, power):
    executor, powered = drive
    code, out, err = vibsep_ros(executor, domain_id, *argv)
    assert (code, out.strip()) == (0, answer), err
    node_waits.spin_until(executor, lambda: [received[-1] for received in powered.values()] == power,
                          TIMEOUT_S, f'motor power {power}')


def test_motor_off_then_on_again(drive, domain_id):
    executor, powered = drive
    assert vibsep_ros(executor, domain_id, 'motor', 'off', '1')[:2] == (0, 'motor 1 switched off before the first '
                                                                        'joint state\n')
    assert vibsep_ros(executor, domain_id, 'motor', 'on', '1')[:2] == (0, 'motor 1 switched on before the first '
                                                                       'joint state\n')
    node_waits.spin_until(executor, lambda: powered[interface.MOTOR_ENABLED[0]][-2:] == [False, True],
                          TIMEOUT_S, 'motor 1 off and on again')


@pytest.mark.parametrize('argv', [('motor',), ('motor', 'of'), ('motor', 'off', '3')])
def test_bad_switch_arguments_exit_2(argv):
    result = subprocess.run([str(VIBSEP_ROS), *argv], capture_output=True, text=True, timeout=TIMEOUT_S,
                            check=False)
    assert result.returncode == 2 and 'motor' in result.stderr.splitlines()[-1], result.stderr
