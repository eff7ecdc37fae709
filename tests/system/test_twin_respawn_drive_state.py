"""twin.sh --respawn --process-per-node: a drive SIGKILLed after motor 2 was given its own command
and tripped.

The restarted drive comes back with motor 2's command, setpoint and switch of the one before
(the supervisor keeps the drive's latched topics and passes them as ``initial_*`` parameters):
motor 2 stays off, motor 1 and the drive on.
"""

import os
import signal

import pytest
from std_srvs.srv import SetBool
from twin_harness import Probe, Twin

from vibsep_ros import interface
from vibsep_ros.interface import profiles

pytestmark = pytest.mark.twin  # starts a whole twin (twin.sh)

NAMESPACE = '/respawn_drive'
SPEED, SPEED_2 = 60.0, 30.0


def newest(probe, topic):
    received = probe.received[topic]
    return received[-1].data if received else None


def test_killed_drive_comes_back_with_motor_2_tripped_and_its_own_command(domain_id, tmp_path):
    process = Twin(tmp_path / 'twin.log', '--namespace', NAMESPACE, '--respawn', '--no-monitor',
                   '--process-per-node', '--no-sensors', '--speed', str(SPEED), '--out', str(tmp_path / 'rec'),
                   domain_id=domain_id)
    probe = Probe(domain_id, NAMESPACE)
    try:
        probe.wait_for_twin()
        command_2 = probe.node.create_publisher(profiles.TOPICS[interface.SPEED_CMD_2][0],
                                                interface.SPEED_CMD_2, profiles.COMMAND_QOS)
        probe.spin_until(lambda: command_2.get_subscription_count() > 0, 30.0, 'the drive on speed_cmd_2')
        command_2.publish(profiles.TOPICS[interface.SPEED_CMD_2][0](data=SPEED_2))
        probe.spin_until(lambda: newest(probe, interface.SETPOINT_2) == SPEED_2, 30.0,
                         "motor 2's setpoint at its command")
        assert probe.call(SetBool, interface.ENABLE_2_SERVICE, SetBool.Request(data=False)).success
        probe.spin_until(lambda: (probe.status(interface.MOTOR_NODE) or {}).get(
            'motor_2_enabled') == 'False', 30.0, 'the drive reporting motor 2 off')
        before = {topic: newest(probe, topic) for topic in (
            interface.SETPOINT_2, interface.SPEED_CMD_2_IN_FORCE, *interface.ENABLE_IN_FORCE,
            *interface.MOTOR_ENABLED)}
        assert before[interface.MOTOR_ENABLED_2] is False and before[interface.ENABLE_IN_FORCE[2]] is False

        pid = process.newest_pid('motor')
        os.kill(pid, signal.SIGKILL)
        probe.clear()
        process.newest_pid('motor', after=pid)
        probe.spin_until(lambda: (probe.status(interface.MOTOR_NODE) or {}).get(
            'commands_accepted') == '0', 30.0, 'diagnostics of the restarted drive')
        probe.spin_until(lambda: all(probe.received[topic] for topic in before), 30.0,
                         'the restarted drive latched topics')
        assert {topic: newest(probe, topic) for topic in before} == before
        status = probe.status(interface.MOTOR_NODE)
        assert (status['motor_2_enabled'], status['motor_1_enabled'], status['drive_enabled']) == (
            'False', 'True', 'True')
        assert (status['speed_command_rad_s'], status['speed_command_2_rad_s']) == (
            f'{SPEED:g}', f'{SPEED_2:g}')
        assert 'initial_enabled_2:=false' in process.log()
        assert process.stop() == 0
    finally:
        probe.close()
        process.kill()
