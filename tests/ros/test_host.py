"""The host (several of a twin's nodes in one process) and how ``twin.sh --shared`` builds it."""

from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix

from vibsep_ros import supervisor
from vibsep_ros.host import NODES, parse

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
    return supervisor.node_commands(supervisor.parse_args(list(argv)), EXECUTABLES, Path('/out'))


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
    assert not supervisor.is_late('host_3')
