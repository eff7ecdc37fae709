"""``twin.sh --one-process``: the whole twin (simulator, drive, logger, visualizer, monitor,
diagnosis) as nodes of one process.

Its messages between its nodes stay in that process, yet DDS still carries every topic to a
participant outside it (here the test's probe); the bag is complete and ``/clock`` and the Rerun
recording are there. With ``--respawn`` a killed process is restarted as one: the simulator
from rest, the drive with its command in force, the bag continued.
"""

import os
import re
import signal

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from twin_harness import Probe, Twin, stamp_ns

from vibsep_ros import interface
from vibsep_ros.interface import profiles
from vibsep_ros.supervisor.identity import started

pytestmark = pytest.mark.twin  # every test here starts whole twins (twin.sh)

DURATION_S = 20
NAMESPACE = '/one_process'
POSE_TOPIC = interface.resolve(NAMESPACE, interface.FRAME_POSE)
POSES_SEEN = 1000  # 5 s of poses at the probe: the twin runs, seen from outside


def test_one_process_twin_serves_outside_subscribers_and_records_everything(domain_id, tmp_path):
    out = tmp_path / 'rec'
    process = Twin(tmp_path / 'twin.log', '--namespace', NAMESPACE, '--one-process',
                   '--duration', str(DURATION_S), '--out', str(out), domain_id=domain_id,
                   logger=True, rerun=True)
    probe = Probe(domain_id, NAMESPACE)
    imu_topic, (imu_type, imu_qos) = next(iter(profiles.SENSOR_TOPICS.items()))
    imus = []
    probe.node.create_subscription(imu_type, imu_topic, imus.append, imu_qos)
    try:
        probe.wait_for_twin()
        probe.spin_until(lambda: len(probe.received[interface.FRAME_POSE]) > POSES_SEEN
                         and probe.received[interface.CLOCK] and imus, 60.0,
                         'poses, /clock and IMU samples at the outside subscriber')
        # --duration ends the run by itself; the probe keeps taking the messages meanwhile.
        probe.spin_until(lambda: process.process.poll() is not None, DURATION_S + 60.0,
                         'the twin to stop at the end of --duration')
        assert process.wait(0) == 0, process.log()
    finally:
        probe.close()
        process.kill()
    log = process.log()
    # One process: the supervisor started only the host, which holds every node.
    assert [start.name for start in started(log)] == ['host'], log
    statuses = {status.name for array in probe.received[interface.DIAGNOSTICS]
                for status in array.status}
    for node in ('simulator', 'motor', 'logger', 'visualizer', 'monitor', 'diagnosis'):
        assert interface.resolve(NAMESPACE, node) in statuses, statuses
    # The poses at the outside subscriber are the simulator's 200 Hz grid, none skipped.
    stamps = np.array([stamp_ns(m.header.stamp) for m in probe.received[interface.FRAME_POSE]])
    assert set(np.diff(stamps)) == {5_000_000}, sorted(set(np.diff(stamps)))[:5]

    summary = yaml.safe_load((out / 'bag_summary.yaml').read_text())
    assert summary['status'] == 'ok'
    lost = {topic: v['lost'] for topic, v in summary['topics'].items() if v['lost']}
    assert lost == {}, lost
    assert re.search(r'recording finished: .*/clock \d+ \(lost 0\)', log), log
    with AnyReader([out / 'bag']) as reader:
        counts = {}
        for connection, _, _ in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
        poses = [c for c in reader.connections if c.topic == POSE_TOPIC]
        recorded = np.array([stamp_ns(reader.deserialize(raw, c.msgtype).header.stamp)
                             for c, _, raw in reader.messages(connections=poses)])
    assert counts.get(interface.CLOCK, 0) > POSES_SEEN, counts
    assert counts == {topic: v['received'] for topic, v in summary['topics'].items()
                      if v['received']}
    # The bag holds every pose from its first one, within the first second: the logger
    # subscribes to a topic when its graph poll finds it, after the simulator created it, so
    # it can miss the state the simulator publishes at its creation, which the probe,
    # subscribed before the twin started, receives.
    assert recorded[0] <= 1_000_000_000, recorded[:3]
    assert set(np.diff(recorded)) == {5_000_000}, sorted(set(np.diff(recorded)))[:5]
    assert set(stamps[stamps >= recorded[0]]) <= set(recorded)
    recordings = sorted(out.glob('twin_*.rrd'))
    assert recordings and all(r.stat().st_size > 0 for r in recordings), recordings
    assert (out / 'twin.rbl').exists()


def newest(probe, topic):
    received = probe.received[topic]
    return received[-1].data if received else None


def test_killed_one_process_twin_restarts_whole_with_the_command_in_force(domain_id, tmp_path):
    out = tmp_path / 'rec'
    commanded = 80.0
    process = Twin(tmp_path / 'twin.log', '--namespace', NAMESPACE + '_respawn', '--one-process',
                   '--respawn', '--no-sensors', '--speed', '60', '--out', str(out),
                   domain_id=domain_id, logger=True)
    probe = Probe(domain_id, NAMESPACE + '_respawn')
    pose_topic = interface.resolve(NAMESPACE + '_respawn', interface.FRAME_POSE)
    try:
        probe.wait_for_twin()
        probe.command_speed(commanded)
        probe.spin_until(lambda: newest(probe, interface.SPEED_CMD_IN_FORCE) == commanded
                         and probe.count('logger', f'received {pose_topic}') > 200, 30.0,
                         'the command in force and the logger recording')
        pid = process.newest_pid('host')
        os.kill(pid, signal.SIGKILL)
        process.newest_pid('host', after=pid)
        probe.clear()
        # The restarted twin: the simulator from rest (its stamps start again near 0), the
        # drive with the command that was in force, ramping up from rest.
        probe.spin_until(lambda: probe.received[interface.FRAME_POSE]
                         and newest(probe, interface.SPEED_CMD_IN_FORCE) == commanded, 60.0,
                         'the restarted twin publishing with the command in force')
        first = stamp_ns(probe.received[interface.FRAME_POSE][0].header.stamp)
        assert first < 30e9, first
        probe.spin_until(lambda: probe.count('logger', f'received {pose_topic}') > 200, 60.0,
                         'the restarted logger recording')
        assert process.stop() == 0, process.log()
    finally:
        probe.close()
        process.kill()
    log = process.log()
    assert f'host exited with code {-signal.SIGKILL}' in log, log
    restart = re.search(r'restarted host \(restart 1; ([^)]*)\)', log)
    assert restart, log
    # The drive's command and switches come back; its setpoints do not (the shafts are at rest).
    assert f'initial_speed:={commanded}' in restart.group(1), restart.group(1)
    assert 'initial_setpoint' not in restart.group(1), restart.group(1)
    assert 'append:=true' in restart.group(1), restart.group(1)
    # The bag continued in a new split file, readable whole, the stamps going back once.
    with AnyReader([out / 'bag']) as reader:
        connections = [c for c in reader.connections if c.topic == pose_topic]
        stamps = np.array([stamp_ns(reader.deserialize(raw, c.msgtype).header.stamp)
                           for c, _, raw in reader.messages(connections=connections)])
    assert sorted(p.name for p in (out / 'bag').glob('*.mcap')) == ['bag_0.mcap', 'bag_1.mcap']
    assert np.count_nonzero(np.diff(stamps) < 0) == 1, stamps
