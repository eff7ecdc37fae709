"""The host (several of a twin's nodes in one process) and how ``twin.sh --shared`` and
``--one-process`` build it."""

import sys
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix

from vibsep_ros import interface
from vibsep_ros.common import runtime
from vibsep_ros.supervisor import main as supervisor
from vibsep_ros.supervisor.group import restart_arguments, restart_command
from vibsep_ros.supervisor.host import NODES, OWN_THREAD_SWITCH_INTERVAL_S, READERS, main as host_main, parse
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
    (['--node', 'replay', '--ros-args'], "got 'replay'"),
])
def test_parse_refuses_what_is_not_a_list_of_hosted_nodes(argv, message):
    with pytest.raises(ValueError, match=message):
        parse(argv)


def commands(*argv):
    """``[(name, argv)]`` of the nodes ``twin.sh ARGV`` starts, in start order."""
    return [(identity.name, node_argv) for identity, node_argv in supervisor.node_commands(
        supervisor.parse_args(list(argv)), EXECUTABLES, Path('/out'))]


def test_shared_puts_each_twins_readers_in_one_host_started_first():
    plain = dict(commands('--fleet', '2', '--process-per-node'))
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
    assert READERS == ('logger', 'visualizer', 'monitor', 'diagnosis')
    assert set(NODES) == {*READERS, 'simulator', 'motor'}


@pytest.mark.parametrize('layout', [(), ('--one-process',)], ids=['default', 'one-process'])
def test_one_process_puts_each_whole_twin_in_one_host_recorders_first(layout):
    plain = dict(commands('--fleet', '2', '--process-per-node'))
    one = commands('--fleet', '2', *layout)
    assert [name for name, _ in one] == ['host_1', 'host_2']
    for index in (1, 2):
        hosted = parse(dict(one)[f'host_{index}'][1:])
        # The recorders first (destroyed last: they see the end), then the twin's start order.
        assert [name for name, _ in hosted] == ['logger', 'visualizer', 'simulator', 'motor',
                                                'monitor', 'diagnosis']
        for name, arguments in hosted:
            assert arguments == plain[f'{name}_{index}'][1:]
    # Only the first twin of a fleet publishes /clock, as with processes of their own.
    clocks = [dict(parse(dict(one)[f'host_{index}'][1:]))['simulator'] for index in (1, 2)]
    assert 'publish_clock:=true' in clocks[0] and 'publish_clock:=false' in clocks[1]
    # A twin of the simulator and drive alone is still one process.
    bare = commands('--one-process', '--no-log', '--no-rerun', '--no-monitor', '--no-sensors')
    assert [name for name, _ in bare] == ['host']
    assert [name for name, _ in parse(bare[0][1][1:])] == ['simulator', 'motor']


@pytest.mark.parametrize('layouts', [
    ['--shared', '--one-process'], ['--shared', '--process-per-node'],
    ['--one-process', '--process-per-node'],
])
def test_the_layouts_are_one_choice(layouts, capsys):
    with pytest.raises(SystemExit):
        supervisor.parse_args(layouts)
    assert 'not allowed with argument' in capsys.readouterr().err


def test_a_process_per_node_starts_each_node_alone_the_readers_late():
    started = commands('--process-per-node')
    assert [name for name, _ in started] == ['logger', 'visualizer', 'simulator', 'motor',
                                             'monitor', 'diagnosis']
    assert all(argv[0] == str(EXECUTABLES / name) for name, argv in started)
    assert [name for name, _ in started if supervisor.is_late(NodeIdentity(name))] == [
        'visualizer', 'monitor', 'diagnosis']


def test_shared_leaves_out_disabled_nodes_and_needs_two_to_host():
    hosted = parse(dict(commands('--shared', '--no-rerun', '--no-sensors'))['host'][1:])
    assert [name for name, _ in hosted] == ['logger', 'monitor']
    # One reader left: nothing to share, it runs as its own process.
    alone = commands('--shared', '--no-rerun', '--no-sensors', '--no-monitor')
    assert [name for name, _ in alone] == ['logger', 'simulator', 'motor']


@pytest.mark.parametrize('argv, recording', [
    ([], {'host'}),
    (['--no-log', '--no-rerun'], set()),
    (['--no-log', '--no-rerun', '--process-per-node'], set()),
    (['--no-log', '--shared'], {'host'}),
    (['--no-rerun', '--process-per-node'], {'logger'}),
])
def test_only_processes_with_a_logger_or_visualizer_write_recordings(argv, recording):
    """The supervisor makes the recordings' folder only for these (no empty folders)."""
    nodes = supervisor.node_commands(supervisor.parse_args(argv), EXECUTABLES, Path('/out'))
    assert {identity.name for identity, command in nodes if supervisor.records(identity, command)} == recording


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


def test_a_restarted_one_process_twin_gives_the_drive_its_commands_not_its_setpoints():
    """The simulator restarts with the drive, from rest: the drive ramps up again from rest to
    the command in force, with the switches in force; a drive of its own process takes over
    the turning shafts at the setpoints in force instead."""
    (_, host), = commands('--one-process')
    in_force = {interface.SPEED_CMD_IN_FORCE: 80.0, interface.SPEED_CMD_2_IN_FORCE: 70.0,
                interface.SETPOINT: 75.0, interface.SETPOINT_2: 65.0,
                interface.ENABLE_IN_FORCE[2]: False}
    argv, _ = restart_command('host', host, in_force, {})
    drive = dict(parse(argv[1:]))['motor']
    before = dict(parse(host[1:]))['motor']
    assert drive[len(before):] == ['-p', 'initial_speed:=80.0', '-p', 'initial_speed_2:=70.0',
                                   '-p', 'initial_enabled_2:=false']
    assert dict(parse(argv[1:]))['logger'][-2:] == ['-p', 'append:=true']
    alone = restart_arguments('motor', in_force)
    assert 'initial_setpoint:=75.0' in alone and 'initial_setpoint_2:=65.0' in alone


@pytest.fixture
def switch_interval():
    """The test process's GIL switch interval before the test, restored after it."""
    before = sys.getswitchinterval()
    yield before
    sys.setswitchinterval(before)


@pytest.mark.parametrize('nodes, own_thread', [
    (('logger', 'simulator', 'motor', 'visualizer'), True),
    (('motor',), True),
    (('logger', 'visualizer', 'monitor', 'diagnosis'), False),
], ids=['one-process', 'drive', 'shared'])
def test_a_host_with_a_node_in_its_own_thread_shortens_the_gil_switch_interval(
        switch_interval, monkeypatch, nodes, own_thread):
    seen = {}

    def run_nodes(entries, *_, **options):
        seen.update(interval=sys.getswitchinterval(), nodes=[name for _, _, name in entries],
                    own_thread=options['own_thread'])
        return 0

    monkeypatch.setattr(runtime, 'run_nodes', run_nodes)
    argv = [token for name in nodes for token in ('--node', name, '--ros-args', '-r', '__ns:=/host_test')]
    assert host_main(argv) == 0
    assert seen['nodes'] == list(nodes)
    assert any(name in seen['own_thread'] for name in nodes) == own_thread
    expected = OWN_THREAD_SWITCH_INTERVAL_S if own_thread else switch_interval
    assert seen['interval'] == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize('layout', [(), ('--process-per-node',)], ids=['one process', 'process per node'])
def test_realtime_priority_reaches_the_simulator_and_only_it(layout):
    def simulator_parameters(*argv):
        nodes = dict(commands(*layout, *argv))
        simulator = (dict(parse(nodes['host'][1:]))['simulator'] if 'host' in nodes
                     else nodes['simulator'][1:])
        others = [argument for name, node_argv in nodes.items() for argument in node_argv
                  if name not in ('simulator', 'host')]
        return simulator, others

    simulator, others = simulator_parameters('--realtime-priority', '50')
    assert 'realtime_priority:=50' in simulator
    assert not any('realtime_priority' in argument for argument in others)
    assert not any('realtime_priority' in argument for argument in simulator_parameters()[0])


@pytest.mark.parametrize('value', ['-1', '100'])
def test_a_realtime_priority_out_of_range_is_refused_by_name(capsys, value):
    with pytest.raises(SystemExit) as stopped:
        supervisor.parse_args(['--realtime-priority', value])
    assert stopped.value.code == 2
    assert f'--realtime-priority: must be in [0, 99] (got {value})' in capsys.readouterr().err
