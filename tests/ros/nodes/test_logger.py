"""Logger node over real DDS in a private context: counts, values, QoS, losses, errors."""

import functools
import time

import node_waits
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from numpy.testing import assert_allclose
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

from vibsep_ros import interface
from vibsep_ros.bag.writer import read_metadata_file
from vibsep_ros.common.shedding import shed_key
from vibsep_ros.interface import profiles
from vibsep_ros.nodes.logger import BagLogger

# Per process, so that parallel runs of the suite (other checkouts, CI) do not cross-talk.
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
    setpoint = source.create_publisher(Float64, interface.SETPOINT, profiles.SETPOINT_QOS)
    # Published before the logger exists: recorded only if the logger matches the latched QoS.
    setpoint.publish(Float64(data=80.0))
    poses = source.create_publisher(PoseStamped, interface.FRAME_POSE, profiles.STATE_QOS)
    clock = source.create_publisher(Clock, interface.CLOCK, profiles.CLOCK_QOS)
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
    late = source.create_publisher(Float64, 'late/topic', profiles.STATE_QOS)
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
    poses = source.create_publisher(PoseStamped, interface.FRAME_POSE, profiles.STATE_QOS)
    diagnostics = source.create_publisher(DiagnosticArray, interface.DIAGNOSTICS,
                                          profiles.DIAGNOSTICS_QOS)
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
    # The report says 25 were sent after the first one, 20 of them arrived. It is checked once a
    # later message shows the stream went on (until then the rest may still be in flight).
    diagnostics.publish(_published_counter(35))
    spin_until(executor, lambda: logger.summary()['topics']['/diagnostics']['received'] >= 2,
               what='second counter')
    assert stats().get('lost') == 0
    poses.publish(_pose(35))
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
    status = next(s for r in reports for s in r.status if s.level == DiagnosticStatus.ERROR)
    assert 'cannot create bag directory' in status.message
    assert logger.finish()['status'] == 'error'


def test_a_rate_the_publisher_sheds_is_recorded_as_shed_not_lost(ros, tmp_path, capfd):
    """Every other pose published, the publisher's count and its shed announced: lost 0, and
    the summary and the final line say the publisher shed it."""
    context, executor, add = ros
    source = add(Node('source', namespace=NAMESPACE, context=context))
    poses = source.create_publisher(PoseStamped, interface.FRAME_POSE, profiles.STATE_QOS)
    diagnostics = source.create_publisher(DiagnosticArray, interface.DIAGNOSTICS,
                                          profiles.DIAGNOSTICS_QOS)
    logger = add(make_logger(context, tmp_path / 'bag'))
    topic = NAMESPACE + '/' + interface.FRAME_POSE
    stats = lambda: logger.summary()['topics'].get(topic, {})  # noqa: E731
    spin_until(executor, lambda: poses.get_subscription_count() and
               diagnostics.get_subscription_count(), what='logger subscriptions')
    for i in range(10):
        poses.publish(_pose(i))
    spin_until(executor, lambda: stats().get('received') == 10, what='first poses')
    diagnostics.publish(_published_counter(10))
    spin_until(executor, lambda: logger.summary()['topics']['/diagnostics']['received'] >= 1,
               what='baseline counter')
    note = 'at 100 Hz of 200 Hz'
    shed = DiagnosticStatus(name='simulator/shedding', values=[
        KeyValue(key=shed_key(interface.FRAME_POSE), value=note)])
    for i in range(10, 30, 2):  # every other pose: 10 published
        poses.publish(_pose(i))
    spin_until(executor, lambda: stats().get('received') == 20, what='shed poses')
    report = _published_counter(20)
    report.status.append(shed)
    diagnostics.publish(report)
    spin_until(executor, lambda: logger.summary()['topics']['/diagnostics']['received'] >= 2,
               what='second counter')
    poses.publish(_pose(30))
    spin_until(executor, lambda: stats().get('received') == 21, what='a later pose')
    summary = logger.finish()
    assert summary['lost'] == 0 and summary['topics'][topic]['lost'] == 0
    assert summary['topics'][topic]['shed_by_publisher'] == f'{note} (announced in 1 reports)'
    assert f'{topic} 21 (lost 0, shed by the publisher: {note}' in capfd.readouterr().err


def test_messages_after_a_bag_failure_are_counted_not_written(ros, tmp_path):
    context, executor, add = ros
    (tmp_path / 'file').write_text('not a directory')
    source = add(Node('source', namespace=NAMESPACE, context=context))
    poses = source.create_publisher(PoseStamped, interface.FRAME_POSE, profiles.STATE_QOS)
    logger = add(make_logger(context, tmp_path / 'file' / 'bag'))
    topic = NAMESPACE + '/' + interface.FRAME_POSE
    spin_until(executor, lambda: poses.get_subscription_count(), what='logger subscription')
    for i in range(7):
        poses.publish(_pose(i))
    spin_until(executor, lambda: logger.summary()['topics'].get(topic, {}).get('received') == 7,
               what='poses')
    summary = logger.finish()
    assert (summary['topics'][topic]['not_written'], summary['not_written']) == (7, 7)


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
    reliable = source.create_publisher(Float64, 'mixed', profiles.STATE_QOS)
    logger = add(make_logger(context, tmp_path / 'bag'))
    received = lambda: logger.summary()['topics'].get(  # noqa: E731
        NAMESPACE + '/mixed', {}).get('received', 0)
    spin_until(executor, reliable.get_subscription_count, what='reliable subscription')
    reliable.publish(Float64(data=1.0))
    spin_until(executor, lambda: received() == 1, what='reliable message')
    best_effort = source.create_publisher(Float64, 'mixed', profiles.CLOCK_QOS)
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


def test_messages_sent_before_the_subscription_are_recorded_and_their_gaps_are_no_loss(
        ros, tmp_path):
    """A volatile reader in a process whose other readers repair their history (twin.sh
    --shared) is handed some of those repairs: messages sent before it subscribed, with holes
    (a fresh-clone run counted 279 'lost' on three IMUs so). They are recorded; their missing
    numbers and the jump to the first message sent after the subscription are not counted; a
    gap after it is."""
    context, executor, add = ros
    source = add(Node('source', namespace=NAMESPACE, context=context))
    source.create_publisher(PoseStamped, interface.FRAME_POSE, profiles.STATE_QOS)
    logger = add(make_logger(context, tmp_path / 'bag'))
    topic = interface.resolve(NAMESPACE, interface.FRAME_POSE)
    spin_until(executor, lambda: logger._recorded.get(topic) is not None,
               what='the logger subscribing')
    stats = logger._stats[topic]
    assert stats.owed_from_ns > 0

    def record(sequence, sent_ns):
        info = {'source_timestamp': sent_ns, 'received_timestamp': time.time_ns(),
                'publication_sequence_number': sequence}
        logger._record(topic, stats, serialize_message(_pose(sequence)), info, 1)

    before = [*range(100, 140), 162, 193, *range(252, 260)]
    for sequence in before:
        record(sequence, stats.owed_from_ns - 1_000_000_000 + sequence * 1000)
    for sequence in range(400, 420):
        record(sequence, stats.owed_from_ns + sequence * 1000)
    assert (stats.received, stats.lost) == (len(before) + 20, 0)
    record(425, stats.owed_from_ns + 425 * 1000)
    assert (stats.sequence_gaps, stats.lost) == (5, 5)


def test_two_publishers_on_one_topic_no_false_gap_then_a_real_gap_counted(ros, tmp_path):
    """Two nodes publish one topic; later the logger's 5-message queue overflows."""
    context, executor, add = ros
    sources = [add(Node(f'source_{i}', namespace=NAMESPACE, context=context)) for i in (1, 2)]
    publishers = [s.create_publisher(PoseStamped, interface.FRAME_POSE, profiles.STATE_QOS)
                  for s in sources]
    logger = add(make_logger(context, tmp_path / 'bag', queue_depth=5))
    stats = lambda: logger.summary()['topics'].get(NAMESPACE + '/frame/pose', {})  # noqa: E731
    spin_until(executor, lambda: all(p.get_subscription_count() for p in publishers),
               what='logger subscription')
    for i in range(N_POSES):
        publishers[i % 2].publish(_pose(i))
        # Each one recorded before the next: the queue of 5 never fills, however many timer
        # callbacks a loaded machine lets fall due in between.
        spin_until(executor, lambda i=i: stats().get('received') == i + 1, what=f'pose {i}')
    assert (stats()['lost'], stats()['publishers']) == (0, 2)

    # A witness in its own executor tells when everything arrived; meanwhile the logger is
    # not spun, so its queue of 5 keeps only the newest.
    witness_executor = SingleThreadedExecutor(context=context)
    witness = Node('witness', namespace=NAMESPACE, context=context)
    witness_executor.add_node(witness)
    seen = []
    witness.create_subscription(PoseStamped, interface.FRAME_POSE, seen.append,
                                profiles.STATE_QOS)
    spin_until(witness_executor, lambda: publishers[0].get_subscription_count() == 2,
               what='witness subscription')
    burst = 20 * 5
    for i in range(burst):
        publishers[0].publish(_pose(N_POSES + i))
    spin_until(witness_executor, lambda: len(seen) == burst, what='burst at the witness')
    witness_executor.remove_node(witness)
    witness.destroy_node()
    witness_executor.shutdown()
    spin_until(executor, lambda: stats()['received'] > N_POSES, what='burst at the logger')
    summary = logger.finish()['topics'][NAMESPACE + '/frame/pose']
    assert summary['received'] - N_POSES + summary['lost'] == burst
    assert summary['lost'] >= burst - 5


def test_another_twins_clock_and_diagnostics_are_not_recorded(ros, tmp_path):
    """Twin /logtest and twin /other in one domain: /logtest's logger keeps its own only."""
    context, executor, add = ros
    own = add(Node('simulator', namespace=NAMESPACE, context=context))
    other = add(Node('simulator', namespace='/other', context=context))
    own_diagnostics, other_diagnostics = (
        node.create_publisher(DiagnosticArray, interface.DIAGNOSTICS, profiles.DIAGNOSTICS_QOS)
        for node in (own, other))
    other_clock = other.create_publisher(Clock, interface.CLOCK, profiles.CLOCK_QOS)
    logger = add(make_logger(context, tmp_path / 'bag', extra_topics=[
        interface.CLOCK, interface.DIAGNOSTICS]))
    topics = lambda: logger.summary()['topics']  # noqa: E731
    spin_until(executor, lambda: own_diagnostics.get_subscription_count() and
               other_diagnostics.get_subscription_count(), what='diagnostics subscription')
    for i in range(20):
        for node, publisher in ((own, own_diagnostics), (other, other_diagnostics)):
            publisher.publish(DiagnosticArray(status=[DiagnosticStatus(
                name=node.get_fully_qualified_name(), message=str(i))]))
        other_clock.publish(Clock())
        executor.spin_once(timeout_sec=0.001)
    spin_until(executor, lambda: topics()['/diagnostics']['received'] == 20,
               what='own diagnostics')
    # The other twin's clock was never subscribed; once this twin publishes /clock too, the
    # topic cannot be told apart by message and is not recorded.
    own_clock = own.create_publisher(Clock, interface.CLOCK, profiles.CLOCK_QOS)
    spin_until(executor, lambda: topics().get('/clock', {}).get('skipped'),
               what='/clock skipped')
    own_clock.publish(Clock())
    assert '/other/simulator' in topics()['/clock']['skipped']
    summary = logger.finish()
    with AnyReader([tmp_path / 'bag']) as reader:
        names = [s.name for c, _, raw in reader.messages() if c.topic == '/diagnostics'
                 for s in reader.deserialize(raw, c.msgtype).status]
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert names == [own.get_fully_qualified_name()] * 20
    assert '/clock' not in counts and summary['lost'] == 0


def test_retention_deletes_the_oldest_split_files_and_the_rest_reads_back(ros, tmp_path):
    context, executor, add = ros
    source = add(Node('source', namespace=NAMESPACE, context=context))
    poses = source.create_publisher(PoseStamped, interface.FRAME_POSE, profiles.STATE_QOS)
    logger = add(make_logger(context, tmp_path / 'bag', chunk_size=2048,
                             max_bagfile_size=8192, retain_bytes=30_000))
    received = lambda: logger.summary()['topics'].get(  # noqa: E731
        NAMESPACE + '/frame/pose', {}).get('received', 0)
    spin_until(executor, poses.get_subscription_count, what='logger subscription')
    for batch in range(3):
        # STATE_QOS keeps 100 at the publisher and the logger's queue 1000: none overwritten.
        for i in range(batch * N_POSES, (batch + 1) * N_POSES):
            poses.publish(_pose(i))
            if i % 50 == 49:
                spin_until(executor, lambda i=i: received() == i + 1, what=f'pose {i}')
    summary = logger.finish()
    assert summary['lost'] == 0 and summary['deleted_files'] > 0
    with AnyReader([tmp_path / 'bag']) as reader:
        zs = [reader.deserialize(raw, c.msgtype).pose.position.z
              for c, _, raw in reader.messages() if c.topic == NAMESPACE + '/frame/pose']
    kept = len(zs)
    assert kept < 3 * N_POSES
    assert_allclose(zs, [1e-5 * i for i in range(3 * N_POSES - kept, 3 * N_POSES)],
                    rtol=0, atol=0)
    assert {t['topic_metadata']['name']: t['message_count'] for t in read_metadata_file(
        tmp_path / 'bag')['topics_with_message_count']}[NAMESPACE + '/frame/pose'] == kept


def test_clock_is_recorded_again_without_false_loss_when_the_other_twin_leaves(ros, tmp_path):
    context, executor, add = ros
    own = add(Node('simulator', namespace=NAMESPACE, context=context))
    other = add(Node('simulator', namespace='/other', context=context))
    clock = own.create_publisher(Clock, interface.CLOCK, profiles.CLOCK_QOS)
    logger = add(make_logger(context, tmp_path / 'bag', extra_topics=[interface.CLOCK]))
    stats = lambda: logger.summary()['topics'].get('/clock', {})  # noqa: E731

    def publish_recorded(count):
        start = stats().get('received', 0)
        for i in range(count):
            clock.publish(Clock())
            spin_until(executor, lambda i=i: stats()['received'] == start + i + 1,
                       what=f'clock {start + i}')

    spin_until(executor, clock.get_subscription_count, what='clock subscription')
    publish_recorded(50)
    other_clock = other.create_publisher(Clock, interface.CLOCK, profiles.CLOCK_QOS)
    spin_until(executor, lambda: stats().get('skipped'), what='/clock skipped')
    for _ in range(100):
        clock.publish(Clock())  # not recorded: another twin publishes /clock too
    other.destroy_publisher(other_clock)
    spin_until(executor, lambda: not stats().get('skipped') and
               clock.get_subscription_count(), what='/clock recorded again')
    publish_recorded(50)
    assert (stats()['received'], stats()['lost']) == (100, 0)
