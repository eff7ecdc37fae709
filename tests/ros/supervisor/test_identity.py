"""Who a supervised process is (vibsep_ros.supervisor.identity), and the names it is given."""

import os
import sys
from pathlib import Path

import pytest

from vibsep_ros.supervisor import main as supervisor
from vibsep_ros.supervisor.identity import NodeIdentity, Started, Twin, started


def test_a_lone_twins_node_is_named_by_its_kind_a_fleets_with_its_number():
    assert NodeIdentity('simulator').name == 'simulator'
    assert NodeIdentity('simulator', 2).name == 'simulator_2'
    # A kind with an underscore stays whole: nothing is parsed back out of the name.
    assert NodeIdentity('speed_logger', 3).kind == 'speed_logger'


@pytest.mark.parametrize('kind, twin, message', [
    ('', None, 'kind: must be'),
    ('a/b', None, 'kind: must be'),
    ('motor', 0, 'twin: must be a fleet number'),
    ('motor', True, 'twin: must be a fleet number'),
])
def test_a_bad_identity_is_refused_by_field(kind, twin, message):
    with pytest.raises(ValueError, match=message):
        NodeIdentity(kind, twin)


def test_the_fleet_numbers_its_twins_and_only_the_first_publishes_the_clock():
    twins = supervisor.fleet(supervisor.parse_args(['--fleet', '3', '--namespace', '/m']), Path('/out'))
    assert [twin.number for twin in twins] == [1, 2, 3]
    assert [twin.namespace for twin in twins] == ['/m_1', '/m_2', '/m_3']
    assert [twin.out_dir for twin in twins] == [Path('/out/m_1'), Path('/out/m_2'), Path('/out/m_3')]
    assert [twin.publishes_clock for twin in twins] == [True, False, False]
    assert twins[1].node('motor') == NodeIdentity('motor', 2)
    (alone,) = supervisor.fleet(supervisor.parse_args([]), Path('/out'))
    assert alone == Twin(None, '/vibsep', Path('/out'), True)


@pytest.mark.parametrize('identity, nodes, held', [
    (NodeIdentity('motor'), [], ()),
    (NodeIdentity('host', 2), ['logger', 'simulator'], ('logger', 'simulator')),
])
def test_the_start_the_supervisor_reports_reads_back_with_its_pid_and_held_nodes(capsys, identity, nodes, held):
    group = supervisor.Group()
    # A host's command names its nodes after --node; `python -c pass` ignores them and exits.
    argv = [sys.executable, '-c', 'pass', *[token for node in nodes for token in (supervisor.NODE_FLAG, node)]]
    group.start(identity, argv, dict(os.environ))
    (_, process), = group.children
    process.wait(timeout=30)
    reported = capsys.readouterr().err
    assert started(f'noise\n{reported}more noise (pid 7)\n') == [Started(identity.name, process.pid, held)]
    assert started(reported)[0].runs(identity.name)
    assert all(started(reported)[0].runs(node) for node in nodes)
    assert not started(reported)[0].runs('visualizer')
