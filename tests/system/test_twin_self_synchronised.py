"""A live self-synchronised twin (issue 20): the exciters lock at the averaged theory's phase, a
tripped motor is the drive's ERROR while the machine runs on, a mismatch beyond the capture torque
is the monitor's WARN for losing step."""

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from std_srvs.srv import SetBool
from twin_harness import Probe, Twin

from vibsep_ros import interface
from vibsep_ros.interface import profiles
from vibsep_ros.interface.conversions import ns_from_stamp as stamp_ns

pytestmark = pytest.mark.twin  # starts a whole twin (twin.sh)

NS = interface.DEFAULT_NAMESPACE
SPEED = 104.72  # rad/s, both motors
VIBSEP = shutil.which('vibsep') or str(Path(sys.executable).with_name('vibsep'))
#: How close the live phase difference must come to the theory's stable phase, rad. The
#: averaged theory and the simulation agree within 2 a = 0.005 rad at this speed
#: (vibsep_core/doc/self_synchronisation.md); the monitor averages a window of joint states.
PHASE_TOLERANCE_RAD = 0.05


def wrapped(angle):
    """``angle`` wrapped to (-pi, pi], rad."""
    return math.atan2(math.sin(angle), math.cos(angle))


def design_check():
    """``vibsep sync --json`` of the paper's machine without its gear (the averaged theory)."""
    done = subprocess.run([VIBSEP, 'sync', '--json'], capture_output=True, text=True, timeout=120, check=True)
    return json.loads(done.stdout)


@pytest.fixture
def twin(domain_id, tmp_path):
    params = tmp_path / 'self_synchronised.yaml'
    params.write_text('/**/simulator:\n  ros__parameters:\n    model.drive: self_synchronised\n')
    twin = Twin(tmp_path / 'twin.log', '--params-file', str(params), '--speed', str(SPEED),
                domain_id=domain_id)
    probe = Probe(domain_id, NS)
    metrics = []
    probe.node.create_subscription(DiagnosticArray, interface.MONITOR_METRICS, metrics.append,
                                   profiles.METRICS_QOS)
    try:
        yield twin, probe, metrics
    finally:
        probe.close()
        twin.kill()


def exciters(metrics):
    """The newest ``exciters`` status of ``monitor/metrics`` as a dict (None before one)."""
    for array in reversed(metrics):
        for status in array.status:
            if status.name == 'exciters':
                return {kv.key: kv.value for kv in status.values}
    return None


def newest_status(probe, name):
    """(level, message) of the newest /diagnostics status ``name`` (None before one)."""
    for array in reversed(probe.received[interface.DIAGNOSTICS]):
        for status in array.status:
            if status.name == name:
                return status.level, status.message
    return None


def test_exciters_lock_a_tripped_motor_is_an_error_a_mismatch_loses_step(twin):
    twin, probe, metrics = twin
    check = design_check()
    stable = check['stable_phase_difference_rad']
    twin.child_pid('simulator')  # after the set-up, which compiles the kernels when the core changed
    probe.wait_for_twin()

    def locked_at_theory():
        values = exciters(metrics)
        return (values is not None and values['locked'] == 'true'
                and abs(wrapped(float(values['phase_difference_rad']) - stable)) < PHASE_TOLERANCE_RAD)
    probe.spin_until(locked_at_theory, 60.0, f'the exciters locked at {stable:.4f} rad')
    values = exciters(metrics)
    print(f"locked: phase difference {values['phase_difference_rad']} rad (theory {stable:.4f}), "
          f"working angle {values['implied_working_angle_deg']} deg")
    # The same phase from the joint states (each shaft in its own sense: the sum of the positions).
    joint = probe.received[interface.JOINT_STATES][-1]
    assert abs(wrapped(joint.position[0] + joint.position[1] - stable)) < PHASE_TOLERANCE_RAD
    assert joint.effort[1] != 0.0

    drive = interface.resolve(NS, interface.MOTOR_NODE)
    answer = probe.call(SetBool, interface.ENABLE_2_SERVICE, SetBool.Request(data=False))
    assert answer.success and answer.message.startswith('motor 2 switched off at t = ')
    probe.spin_until(lambda: (newest_status(probe, drive) or (None,))[0] == DiagnosticStatus.ERROR,
                     15.0, "the drive's ERROR")
    _, message = newest_status(probe, drive)
    assert message.startswith('motor 2 switched off since t = ')
    # The machine runs on, on motor 1; shaft 2 without torque, 2 s (simulated) after the trip.
    tripped_ns = round(float(answer.message.split('t = ')[1].split(' s')[0]) * 1e9)

    def since_trip():
        return [m for m in probe.received[interface.JOINT_STATES]
                if stamp_ns(m.header.stamp) > tripped_ns + 2_000_000_000]
    probe.spin_until(since_trip, 20.0, 'joint states 2 s after the trip')
    joint = since_trip()[0]
    assert joint.effort[1] == 0.0 and joint.velocity[0] > 0.9 * SPEED
    print(f'motor 2 tripped: shaft speeds {joint.velocity[0]:.3f} and {-joint.velocity[1]:.3f} rad/s')

    assert probe.call(SetBool, interface.ENABLE_2_SERVICE, SetBool.Request(data=True)).success
    probe.spin_until(lambda: newest_status(probe, drive) == (DiagnosticStatus.OK, 'running'), 15.0,
                     'the drive OK again')

    # Motor 2 slower by more than the largest speed mismatch that still locks: no lock.
    mismatch = 2.0 * check['max_speed_mismatch_rad_s']
    message_type, qos = profiles.TOPICS[interface.SPEED_CMD_2]
    command = probe.node.create_publisher(message_type, interface.SPEED_CMD_2, qos)
    probe.spin_until(lambda: command.get_subscription_count() > 0, 10.0, 'the drive listening')
    command.publish(message_type(data=SPEED - mismatch))
    monitor = interface.resolve(NS, interface.MONITOR_NODE) + '/exciters'
    probe.spin_until(lambda: (newest_status(probe, monitor) or (None,))[0] == DiagnosticStatus.WARN,
                     30.0, "the monitor's WARN for losing step")
    print(f'losing step at a {mismatch:.2f} rad/s mismatch: {newest_status(probe, monitor)[1]}')
    assert twin.stop() == 0
