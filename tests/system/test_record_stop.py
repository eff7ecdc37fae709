"""The logger as a real process: a clean stop finishes the bag, SIGKILL loses at most ~1 s."""

import os
import resource
import signal
import subprocess
import sys
import time

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from std_msgs.msg import Float64
from twin_harness import Probe

from vibsep_ros import interface
from vibsep_ros.bag.writer import read_metadata_file
from vibsep_ros.interface import profiles

NAMESPACE = '/stoptest'
TOPIC = NAMESPACE + '/frame/x'
RATE_HZ = 200.0


@pytest.fixture
def ros(domain_id):
    """A DDS participant of the test: ``(node, executor, probe)``."""
    probe = Probe(domain_id, NAMESPACE)
    yield probe.node, probe.executor, probe
    probe.close()


@pytest.fixture
def start_logger(domain_id, tmp_path):
    processes = []

    def start(bag, file_size_limit=None, chunk_size=1024 * 1024):
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))

        def limit_file_size():
            # Writes beyond the limit fail with EFBIG, as they fail with ENOSPC on a full disk.
            resource.setrlimit(resource.RLIMIT_FSIZE, (file_size_limit, file_size_limit))
        process = subprocess.Popen(
            [sys.executable, '-m', 'vibsep_ros.nodes.logger', '--ros-args',
             '-p', f'output:={bag}', '-p', f'record_namespace:={NAMESPACE}',
             '-p', f'summary_file:={tmp_path / "summary.yaml"}', '-p', f'chunk_size:={chunk_size}',
             '-p', 'discovery_period:=0.1', '-p', 'diagnostics_period:=0.2'],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            preexec_fn=limit_file_size if file_size_limit else None)
        processes.append(process)
        return process

    yield start
    for process in processes:
        if process.poll() is None:
            process.kill()
        process.communicate(timeout=10)


def publish_for(node, executor, publisher, seconds, first=0):
    """Publish values first, first+1, ... at RATE_HZ; returns [(value, wall time ns)]."""
    sent = []
    start = time.monotonic()
    while time.monotonic() - start < seconds:
        value = first + len(sent)
        publisher.publish(Float64(data=float(value)))
        sent.append((value, time.time_ns()))
        next_time = start + len(sent) / RATE_HZ
        while time.monotonic() < next_time:
            executor.spin_once(timeout_sec=max(0.0, next_time - time.monotonic()))
    return sent


def recorded_values(bag):
    with AnyReader([bag]) as reader:
        return [reader.deserialize(raw, c.msgtype).data
                for c, _, raw in reader.messages() if c.topic == TOPIC]


def recorded_count(bag):
    """Message count of TOPIC that the bag's metadata.yaml states."""
    return {t['topic_metadata']['name']: t['message_count']
            for t in read_metadata_file(bag)['topics_with_message_count']}[TOPIC]


@pytest.mark.parametrize('stop_signal', [signal.SIGINT, signal.SIGTERM])
def test_clean_stop_finishes_bag_with_every_message(ros, start_logger, tmp_path, stop_signal):
    node, executor, probe = ros
    publisher = node.create_publisher(Float64, 'frame/x', profiles.STATE_QOS)
    reports = {}

    def on_diagnostics(message):
        for status in message.status:
            if status.name.endswith('/logger'):
                reports.update({v.key: v.value for v in status.values})
    node.create_subscription(DiagnosticArray, interface.DIAGNOSTICS, on_diagnostics, 10)
    logger = start_logger(tmp_path / 'bag')
    probe.spin_until(publisher.get_subscription_count, 20, 'logger subscription')
    sent = publish_for(node, executor, publisher, 1.0)
    probe.spin_until(lambda: reports.get(f'received {TOPIC}') == str(len(sent)), 10,
               'logger diagnostics counting every message')
    logger.send_signal(stop_signal)
    output, _ = logger.communicate(timeout=15)
    assert logger.returncode == 0, output
    assert recorded_values(tmp_path / 'bag') == [float(v) for v, _ in sent]
    summary = yaml.safe_load((tmp_path / 'summary.yaml').read_text())
    assert summary['topics'][TOPIC]['received'] == len(sent)
    assert summary['lost'] == 0
    # The recording spans the receive times of its first and last message: the 1 s of
    # publishing and the logger's own reports (every 0.2 s) around it, from before this probe's
    # publisher was discovered (as long as this machine took) to the stop. The bag holds them
    # in the order recorded.
    with open(tmp_path / 'bag' / 'bag_0.mcap', 'rb') as stream:
        log_times = [message.log_time for _, _, message in
                     make_reader(stream).iter_messages(log_time_order=False)]
    assert summary['recorded_duration_s'] == round((log_times[-1] - log_times[0]) * 1e-9, 3)
    assert summary['recorded_duration_s'] > 0.9


def test_sigkill_keeps_all_but_the_last_second(ros, start_logger, tmp_path):
    node, executor, probe = ros
    publisher = node.create_publisher(Float64, 'frame/x', profiles.STATE_QOS)
    logger = start_logger(tmp_path / 'bag')
    probe.spin_until(publisher.get_subscription_count, 20, 'logger subscription')
    sent = publish_for(node, executor, publisher, 3.0)
    killed_at = time.time_ns()
    logger.kill()
    logger.wait(timeout=10)
    before_last_second = [v for v, t in sent if t <= killed_at - 1_000_000_000]

    # The file opens as the kill left it.
    values = recorded_values(tmp_path / 'bag')
    # Contiguous from the first message the subscription got, through 1 s before the kill.
    assert values == [float(v) for v in range(int(values[0]), int(values[-1]) + 1)]
    assert values[0] == 0.0
    assert values[-1] >= before_last_second[-1]
    # metadata.yaml follows each file write: a kill between the two leaves it one flush behind.
    assert len(before_last_second) <= recorded_count(tmp_path / 'bag') <= len(values)
    repair = subprocess.run(
        [sys.executable, '-m', 'vibsep_core.cli', 'bag', 'repair', str(tmp_path / 'bag')],
        capture_output=True, text=True, timeout=60)
    assert repair.returncode == 0, repair.stdout + repair.stderr
    assert 'intact' in repair.stdout


def test_full_disk_stops_recording_keeps_the_bag_and_the_node(ros, start_logger, tmp_path):
    node, executor, probe = ros
    publisher = node.create_publisher(Float64, 'frame/x', profiles.STATE_QOS)
    errors = []

    def on_diagnostics(message):
        errors.extend(s.message for s in message.status
                      if s.name.endswith('/logger') and s.level == DiagnosticStatus.ERROR)
    node.create_subscription(DiagnosticArray, interface.DIAGNOSTICS, on_diagnostics, 10)
    logger = start_logger(tmp_path / 'bag', file_size_limit=30_000, chunk_size=2048)
    probe.spin_until(publisher.get_subscription_count, 20, 'logger subscription')
    first = 0
    while not errors:
        # ~60 bytes a message on disk: the limit is reached after a few hundred.
        first += len(publish_for(node, executor, publisher, 0.5, first))
        assert first < 20_000, 'the file size limit was never reached'
    assert 'File too large' in errors[0] and 'vibsep bag repair' in errors[0]
    # Still running and reporting after the failure.
    count = len(errors)
    probe.spin_until(lambda: len(errors) > count, 5, 'diagnostics after the failure')
    assert logger.poll() is None
    logger.send_signal(signal.SIGINT)
    output, _ = logger.communicate(timeout=15)
    assert logger.returncode == 0, output
    summary = yaml.safe_load((tmp_path / 'summary.yaml').read_text())
    assert summary['status'] == 'error'
    repair = subprocess.run(
        [sys.executable, '-m', 'vibsep_core.cli', 'bag', 'repair', str(tmp_path / 'bag')],
        capture_output=True, text=True, timeout=60)
    assert repair.returncode == 0, repair.stdout + repair.stderr
    values = recorded_values(tmp_path / 'bag')
    assert len(values) > 100
    assert values == [float(v) for v in range(len(values))]
