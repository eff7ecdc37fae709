"""The host (several of a twin's nodes in one process) and how ``twin.sh --shared`` builds it."""

from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix

from vibsep_ros.supervisor import main as supervisor
from vibsep_ros.supervisor.group import restart_arguments, restart_command
from vibsep_ros.supervisor.host import NODES, parse
from vibsep_ros.supervisor.identity import NodeIdentity

EXECUTABLES = Path(get_package_prefix('vibsep_ros')) / 'lib' / 'vibsep_ros'


def test_parse_splits_the_nodes_and_keeps_each_ones_arguments():
    argv = ['--node', 'logger', '--ros-args', '-r', '__ns:=/a', '-p', 'output:=/x/bag',
            '--node', 'monitor', '--ros-args', '-r', '__ns:=/a', '--', 'extra']
    assert parse(argv) == [('logger', ['--ros-args', '-r', '__ns:=/a', '-p', 'output:=/x/bag']),
                           ('monitor', ['--ros-args', '-r', '__ns:=/a', '--', 'extra'])]


@pytest.mark.parametrize('argv, message', [
    ([], 'must start with --node'),
    (['logger', '--node', 'monitor'], 'must start with --node'),
    (['--node'], "got 'nothing'"),
    (['--node', 'simulator', '--ros-args'], "got 'simulator'"),
])
def test_parse_refuses_what_is_not_a_list_of_hosted_nodes(argv, message):
    with pytest.raises(ValueError, match=message):
        parse(argv)


def commands(*argv):
    """``[(name, argv)]`` of the nodes ``twin.sh ARGV`` starts, in start order."""
    return [(identity.name, node_argv) for identity, node_argv in supervisor.node_commands(
        supervisor.parse_args(list(argv)), EXECUTABLES, Path('/out'))]


def test_shared_puts_each_twins_readers_in_one_host_started_first():
    plain = dict(commands('--fleet', '2'))
    shared = commands('--fleet', '2', '--shared')
    assert [name for name, _ in shared] == ['host_1', 'simulator_1', 'motor_1',
                                            'host_2', 'simulator_2', 'motor_2']
    for index in (1, 2):
        host = dict(shared)[f'host_{index}']
        assert host[0] == str(EXECUTABLES / 'host')
        hosted = parse(host[1:])
        # Every node the twin would run on its own, with the arguments it would get there.
        assert [name for name, _ in hosted] == ['logger', 'visualizer', 'monitor', 'diagnosis']
        for name, arguments in hosted:
            assert arguments == plain[f'{name}_{index}'][1:]
            assert f'__ns:=/vibsep_{index}' in arguments
        assert dict(shared)[f'simulator_{index}'] == plain[f'simulator_{index}']
    assert set(NODES) == {'logger', 'visualizer', 'monitor', 'diagnosis'}


def test_shared_leaves_out_disabled_nodes_and_needs_two_to_host():
    hosted = parse(dict(commands('--shared', '--no-rerun', '--no-sensors'))['host'][1:])
    assert [name for name, _ in hosted] == ['logger', 'monitor']
    # One reader left: nothing to share, it runs as its own process.
    alone = commands('--shared', '--no-rerun', '--no-sensors', '--no-monitor')
    assert [name for name, _ in alone] == ['logger', 'simulator', 'motor']


def test_a_host_is_stopped_with_the_recorders_last():
    assert 'host' in supervisor.RECORDERS
    assert not supervisor.is_late(NodeIdentity('host', 3))


def test_a_restarted_host_gives_each_node_it_holds_its_own_restart_arguments():
    """As the same nodes restarted in processes of their own: the logger continues its bag,
    and each node gets back the parameters changed on it (the drive's are not the host's)."""
    (_, host), *_ = commands('--shared')
    changed = {'logger': {'drain_period': 0.04}, 'visualizer': {'motion_scale': 30.0},
               'motor': {'kp': 0.25}}
    argv, extra = restart_command('host', host, {}, changed)
    assert argv[0] == host[0]
    before, after = dict(parse(host[1:])), dict(parse(argv[1:]))
    assert list(after) == list(before)
    for name, arguments in after.items():
        added = restart_arguments(name, {}, changed.get(name))
        assert arguments == before[name] + added
    assert after['logger'][-4:] == ['-p', 'drain_period:=0.04', '-p', 'append:=true']
    assert after['visualizer'][-2:] == ['-p', 'motion_scale:=30.0']
    assert after['monitor'] == before['monitor']
    assert extra == ['-p', 'drain_period:=0.04', '-p', 'append:=true',
                     '-p', 'motion_scale:=30.0']
    # Any other node: its command and its own arguments, as before hosts.
    drive = dict(commands('--shared'))['motor']
    assert restart_command('motor', drive, {}, changed) == (
        [*drive, '-p', 'kp:=0.25'], ['-p', 'kp:=0.25'])
