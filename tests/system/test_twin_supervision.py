"""Several twins side by side, --duration, and a node that dies under the supervisor."""

import os
import signal
import time

import pytest
from twin_harness import Probe, Twin

from vibsep_ros import interface

pytestmark = pytest.mark.twin  # every test here starts whole twins (twin.sh)


@pytest.fixture
def twins(domain_id, tmp_path):
    started = []

    def start(name, *args, domain_id=domain_id):
        twin = Twin(tmp_path / f'{name}.log', *args, domain_id=domain_id)
        started.append(twin)
        return twin

    probes = []

    def probe(namespace, domain_id=domain_id):
        probes.append(Probe(domain_id, namespace))
        return probes[-1]

    yield start, probe
    for p in probes:
        p.close()
    for twin in started:
        twin.kill()


def test_namespaced_twins_do_not_see_each_others_commands_and_die_alone(twins):
    start, probe = twins
    left = start('left', '--namespace', '/left', '--speed', '0')
    # A process per node: the simulator dies alone, and its drive is stopped with it.
    right = start('right', '--namespace', '/right', '--speed', '0', '--process-per-node')
    left_probe, right_probe = probe('/left'), probe('/right')
    left_probe.wait_for_twin()
    right_probe.wait_for_twin()

    left_probe.command_speed(60.0)
    left_probe.spin_until(lambda: left_probe.shaft_speed() > 30.0, 30.0, 'left shafts turning')
    right_probe.clear()
    right_probe.spin_until(lambda: len(right_probe.received[interface.JOINT_STATES]) >= 100, 10.0,
                           'joint states of the right twin')
    assert max(abs(m.velocity[0]) for m in right_probe.received[interface.JOINT_STATES]) < 1e-6
    assert right_probe.fresh_status(interface.MOTOR_NODE)['speed_command_rad_s'] == '0'
    assert left_probe.fresh_status(interface.MOTOR_NODE)['speed_command_rad_s'] == '60'

    # A node that dies is reported with its exit code and its group stops; the other twin runs.
    simulator = right.child_pid('simulator')
    motor = right.child_pid('motor')
    os.kill(simulator, signal.SIGKILL)
    code = right.wait(timeout=40.0)
    assert code == 1
    assert f'simulator exited with code {-signal.SIGKILL}; stopping the others' in right.log()
    with pytest.raises(ProcessLookupError):
        os.kill(motor, 0)
    left_probe.clear()
    left_probe.spin_until(lambda: len(left_probe.received[interface.FRAME_POSE]) > 50, 10.0,
                          'poses of the left twin after the right one stopped')
    assert left.stop() == 0, left.log()


def test_duration_ends_the_run_with_exit_code_0(twins):
    start, _ = twins
    twin = start('short', '--namespace', '/short', '--duration', '4', '--rtf', '2')
    assert twin.wait(timeout=60.0) == 0, twin.log()
    assert 'duration of 4 s reached; stopping' in twin.log()


@pytest.mark.parametrize('layout, process', [((), 'host'), (('--process-per-node',), 'simulator')],
                         ids=['one-process', 'process-per-node'])
def test_bad_configuration_stops_the_twin_with_one_line(twins, tmp_path, layout, process):
    start, _ = twins
    params = tmp_path / 'bad.yaml'
    params.write_text('/**/simulator:\n  ros__parameters:\n    model.k_y: -3.0\n')
    twin = start('bad', '--namespace', '/bad', '--params-file', str(params), *layout)
    assert twin.wait(timeout=60.0) == 2, twin.log()
    log = twin.log()
    assert 'cannot start: k_y: must be >= 0 N/m (got -3.0)' in log
    assert f'{process} exited with code 2; stopping the others' in log
    assert 'Traceback' not in log


def test_nodes_stop_when_the_supervisor_is_killed(twins):
    start, _ = twins
    twin = start('orphans', '--namespace', '/orphans')
    pids = [twin.child_pid('simulator'), twin.child_pid('motor')]
    os.kill(twin.process.pid, signal.SIGKILL)
    twin.wait(timeout=10.0)
    deadline = time.monotonic() + 30.0
    while any(alive(pid) for pid in pids):
        assert time.monotonic() < deadline, 'nodes outlived their killed supervisor'
        time.sleep(0.1)


def alive(pid):
    """True while ``pid`` runs (a zombie, exited but not yet reaped, counts as stopped)."""
    try:
        with open(f'/proc/{pid}/stat') as stat:
            return stat.read().split(')')[-1].split()[0] != 'Z'
    except FileNotFoundError:
        return False
