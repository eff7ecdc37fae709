"""Logger node over real DDS in a private context: counts, values, QoS, losses, errors."""

import functools
import os
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from numpy.testing import assert_allclose
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

import node_waits
from vibsep_ros import interface
from vibsep_ros.bag.writer import read_metadata_file
from vibsep_ros.logger import BagLogger

# Per process, so that parallel runs of the suite (other checkouts, CI) do not cross-talk.
DOMAIN_ID = 100 + os.getpid() % 130
NAMESPACE = '/logtest'
N_POSES = 300


spin_until = functools.partial(node_waits.spin_until, timeout=10.0)


def make_logger(context, bag, **parameters):
    overrides = [Parameter('output', value=str(bag)),
                 Parameter('record_namespace', value=NAMESPACE),
                 Parameter('discovery_period', value=0.1)]
    overrides += [Parameter(k, value=v) for k, v in parameters.items()]
    return BagLogger(context=context, parameter_overrides=overrides)


def _pose(i):
    message = PoseStamped()
    message.header.frame_id = interface.WORLD_FRAME
    message.header.stamp.sec, message.header.stamp.nanosec = divmod(i * 5_000_000, 10**9)
    message.pose.position.z = 1e-5 * i
    message.pose.orientation.w = 1.0
    return message


def test_records_every_message_with_values_and_qos(ros, tmp_path):
    context, executor, add = ros
    source = add(Node('source', namespace=NAMESPACE, context=context))
    setpoint = source.create_publisher(Float64, interface.SETPOINT, interface.SETPOINT_QOS)
    # Published before the logger exists: recorded only if the logger matches the latched QoS.
    setpoint.publish(Float64(data=80.0))
    poses = source.create_publisher(PoseStamped, interface.FRAME_POSE, interface.STATE_QOS)
    clock = source.create_publisher(Clock, interface.CLOCK, interface.CLOCK_QOS)
    logger = add(make_logger(context, tmp_path / 'bag', extra_topics=[interface.CLOCK]))
    spin_until(executor, lambda: poses.get_subscription_count() and
               clock.get_subscription_count() and logger.summary()['topics'].get(
                   NAMESPACE + '/' + interface.SETPOINT, {}).get('received'),
               what='logger subscriptions')
    for i in range(N_POSES):
        poses.publish(_pose(i))
        tick = Clock()
        tick.clock.nanosec = i * 5_000_000
        clock.publish(tick)
        executor.spin_once(timeout_sec=0.001)
    late = source.create_publisher(Float64, 'late/topic', interface.STATE_QOS)
    spin_until(executor, late.get_subscription_count, what='late topic subscription')
    late.publish(Float64(data=-1.5))
    topics = lambda: logger.summary()['topics']  # noqa: E731
    spin_until(executor, lambda: topics()[NAMESPACE + '/frame/pose']['received'] == N_POSES
               and topics()['/clock']['received'] == N_POSES
               and topics().get(NAMESPACE + '/late/topic', {}).get('received') == 1,
               what='all messages recorded')
    summary = logger.finish()
    assert summary['status'] == 'ok' and summary['lost'] == 0

    expected_counts = {NAMESPACE + '/frame/pose': N_POSES, '/clock': N_POSES,
                       NAMESPACE + '/motor/setpoint': 1, NAMESPACE + '/late/topic': 1}
    with AnyReader([tmp_path / 'bag']) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in reader.connections}
        zs = [reader.deserialize(raw, c.msgtype).pose.position.z
              for c, _, raw in reader.messages() if c.topic.endswith('frame/pose')]
    assert counts == expected_counts
    assert qos[NAMESPACE + '/motor/setpoint'].durability.name == 'TRANSIENT_LOCAL'
    assert qos['/clock'].reliability.name == 'BEST_EFFORT'
    assert_allclose(zs, [1e-5 * i for i in range(N_POSES)], rtol=0, atol=0)

    with open(tmp_path / 'bag' / 'bag_0.mcap', 'rb') as stream:
        decoded = {}
        for _, channel, _, message in make_reader(
                stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            decoded.setdefault(channel.topic, []).append(message)
    assert decoded[NAMESPACE + '/motor/setpoint'][0].data == 80.0
    assert [m.clock.nanosec for m in decoded['/clock']] == \
        [i * 5_000_000 for i in range(N_POSES)]
    metadata = read_metadata_file(tmp_path / 'bag')
    assert {t['topic_metadata']['name']: t['message_count']
            for t in metadata['topics_with_message_count']} == expected_counts
    assert metadata['message_count'] == sum(expected_counts.values())


def _published_counter(count):
    status = DiagnosticStatus(name='simulator', values=[
        KeyValue(key=interface.published_count_key(interface.FRAME_POSE), value=str(count))])
    return DiagnosticArray(status=[status])


def test_gap_against_publisher_counter_is_reported(ros, tmp_path):
    """The publisher's counter says 5 more were sent than arrived: lost 5, status WARN."""
    context, executor, add = ros
    source = add(Node('source', namespace=NAMESPACE, context=context))
    poses = source.create_publisher(PoseStamped, interface.FRAME_POSE, interface.STATE_QOS)
    diagnostics = source.create_publisher(DiagnosticArray, interface.DIAGNOSTICS,
                                          interface.DIAGNOSTICS_QOS)
    reports = []
    source.create_subscription(DiagnosticArray, interface.DIAGNOSTICS, reports.append, 10)
    logger = add(make_logger(context, tmp_path / 'bag', diagnostics_period=0.2))
    stats = lambda: logger.summary()['topics'].get(NAMESPACE + '/frame/pose', {})  # noqa: E731
    spin_until(executor, lambda: poses.get_subscription_count() and
               diagnostics.get_subscription_count() > 1, what='logger subscriptions')
    for i in range(10):
        poses.publish(_pose(i))
    spin_until(executor, lambda: stats().get('received') == 10, what='first poses')
    diagnostics.publish(_published_counter(10))
    spin_until(executor, lambda: logger.summary()['topics']['/diagnostics']['received'] >= 1,
               what='baseline counter')
    for i in range(10, 30):
        poses.publish(_pose(i))
    spin_until(executor, lambda: stats().get('received') == 30, what='more poses')
    # A count is checked at the next report (messages sent just before it may be in flight).
    diagnostics.publish(_published_counter(35))
    diagnostics.publish(_published_counter(35))
    spin_until(executor, lambda: stats().get('lost') == 5, what='gap of 5')
    spin_until(executor, lambda: any(
        s.name == logger.get_fully_qualified_name() and s.level == DiagnosticStatus.WARN
        for r in reports for s in r.status), what='WARN diagnostics')
    assert logger.finish()['lost'] == 5


def test_unwritable_output_reports_error_and_keeps_running(ros, tmp_path):
    context, executor, add = ros
    (tmp_path / 'file').write_text('not a directory')
    logger = add(make_logger(context, tmp_path / 'file' / 'bag', diagnostics_period=0.2))
    listener = add(Node('listener', context=context))
    reports = []
    listener.create_subscription(DiagnosticArray, interface.DIAGNOSTICS, reports.append, 10)
    spin_until(executor, lambda: any(s.level == DiagnosticStatus.ERROR
                                     for r in reports for s in r.status),
               what='ERROR diagnostics')
    status = [s for r in reports for s in r.status if s.level == DiagnosticStatus.ERROR][0]
    assert 'cannot create bag directory' in status.message
    assert logger.finish()['status'] == 'error'


@pytest.mark.parametrize('name, value, reason', [
    ('discovery_period', 0.001, 'discovery_period: must be in'),
    ('output', '/tmp/elsewhere', 'read-only'),
])
def test_bad_parameter_change_is_refused(ros, tmp_path, name, value, reason):
    context, _, add = ros
    logger = add(make_logger(context, tmp_path / 'bag'))
    result = logger.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful
    assert reason in result.reason
    logger.finish()


def test_publisher_with_incompatible_qos_is_recorded_after_resubscribing(ros, tmp_path):
    """A best-effort publisher joining a reliable topic is recorded too (rosbag2 #967)."""
    context, executor, add = ros
    source = add(Node('source', namespace=NAMESPACE, context=context))
    reliable = source.create_publisher(Float64, 'mixed', interface.STATE_QOS)
    logger = add(make_logger(context, tmp_path / 'bag'))
    received = lambda: logger.summary()['topics'].get(  # noqa: E731
        NAMESPACE + '/mixed', {}).get('received', 0)
    spin_until(executor, reliable.get_subscription_count, what='reliable subscription')
    reliable.publish(Float64(data=1.0))
    spin_until(executor, lambda: received() == 1, what='reliable message')
    best_effort = source.create_publisher(Float64, 'mixed', interface.CLOCK_QOS)
    deadline = time.monotonic() + 10
    while received() < 2:
        assert time.monotonic() < deadline, 'best-effort publisher never recorded'
        best_effort.publish(Float64(data=2.0))
        executor.spin_once(timeout_sec=0.05)
    logger.finish()
    with AnyReader([tmp_path / 'bag']) as reader:
        values = [reader.deserialize(raw, c.msgtype).data for c, _, raw in reader.messages()
                  if c.topic == NAMESPACE + '/mixed']
    assert values[0] == 1.0 and 2.0 in values
