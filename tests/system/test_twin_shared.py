"""``twin.sh --fleet 2 --shared``: each twin's logger, visualizer, monitor and diagnosis run as
nodes of one process, and each still records, shows and reports exactly its own twin."""

import os
import subprocess
from pathlib import Path

import pytest
import yaml
from rosbags.highlevel import AnyReader
from twin_harness import TWIN_SH

from vibsep_ros import interface
from vibsep_ros.interface import profiles
from vibsep_ros.supervisor.host import READERS as HOST_READERS
from vibsep_ros.supervisor.identity import started

pytestmark = pytest.mark.twin  # every test here starts whole twins (twin.sh)

DURATION_S = 25
NAMESPACES = ('/shared_1', '/shared_2')


@pytest.fixture(scope='module')
def shared_run(domain_id, tmp_path_factory):
    out = tmp_path_factory.mktemp('shared') / 'run'
    result = subprocess.run(
        ['bash', str(TWIN_SH), '--namespace', '/shared', '--fleet', '2', '--shared',
         '--duration', str(DURATION_S), '--out', str(out)],
        env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id)),
        capture_output=True, text=True, timeout=DURATION_S + 150)
    assert result.returncode == 0, result.stdout + result.stderr
    return out, result.stderr


def test_one_host_process_per_twin_holds_its_readers(shared_run):
    _, log = shared_run
    processes = {start.name: start.held for start in started(log)}
    assert sorted(processes) == ['host_1', 'host_2', 'motor_1', 'motor_2',
                                 'simulator_1', 'simulator_2'], log
    assert sorted(processes['host_1']) == sorted(processes['host_2']) == sorted(HOST_READERS), log


@pytest.mark.parametrize('index', [1, 2])
def test_each_twin_records_shows_and_reports_only_its_own(shared_run, index):
    out, _ = shared_run
    namespace, other = NAMESPACES[index - 1], NAMESPACES[2 - index]
    twin_dir = out / namespace.strip('/')
    summary = yaml.safe_load((twin_dir / 'bag_summary.yaml').read_text())
    assert summary['status'] == 'ok'
    # Nothing lost on the reliable topics (best-effort /clock is not counted, as in the soak).
    lost = {topic: v['lost'] for topic, v in summary['topics'].items()
            if v['lost'] and topic != interface.CLOCK}
    assert lost == {}, lost
    with AnyReader([twin_dir / 'bag']) as reader:
        topics = {c.topic for c in reader.connections}
        diagnostics = [c for c in reader.connections if c.topic == interface.DIAGNOSTICS]
        reported = [status for connection, _, raw in reader.messages(connections=diagnostics)
                    for status in reader.deserialize(raw, connection.msgtype).status]
        statuses = {status.name for status in reported}
        metrics = [c for c in reader.connections
                   if c.topic == interface.resolve(namespace, interface.MONITOR_METRICS)]
        metrics_count = sum(1 for _ in reader.messages(connections=metrics))
    assert {interface.resolve(namespace, t) for t in profiles.SENSOR_TOPICS} <= topics
    assert not [t for t in topics if t.startswith(other + '/')]
    # The hosted nodes run under their own names, in their twin's namespace.
    for node in ('logger', 'visualizer', 'monitor', 'diagnosis'):
        assert f'{namespace}/{node}' in statuses, statuses
    assert not [s for s in statuses if s.startswith(other + '/')]
    # The monitor's figures once its first window is full, one at each of its ticks (1 Hz of
    # wall clock, so how many fit in the run depends on how soon this machine started it): each
    # of its reports with figures counted one more published, and the bag holds them (nothing
    # lost on its reliable topics, above, counts against the monitor's counter too).
    key = interface.published_count_key(interface.MONITOR_METRICS)
    counted = [int(value.value) for status in reported if status.name == f'{namespace}/monitor'
               for value in status.values if value.key == key]
    assert metrics_count > 0 and counted, (metrics_count, counted)
    assert counted == list(range(counted[0], counted[0] + len(counted))), counted
    recordings = list(Path(twin_dir).glob('twin*.rrd'))
    assert recordings and all(r.stat().st_size > 0 for r in recordings), recordings
