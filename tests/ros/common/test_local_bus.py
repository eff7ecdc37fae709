"""Messages handed in memory to the readers of their publisher's own process (common/local_bus.py),
with DDS (a private context, real Fast DDS) as the reference for what a reader receives."""

import node_waits
import pytest
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from vibsep_ros.common.intake import Intake, drain
from vibsep_ros.common.local_bus import bus_of

TOPIC = '/bustest/shafts/joint_states'
TIMEOUT_S = 15.0
QOS = QoSProfile(depth=50)


def _state(index):
    message = JointState(name=['shaft'], position=[0.01 * index], velocity=[104.7], effort=[float(index)])
    message.header.stamp.sec, message.header.stamp.nanosec = index, 1000 * index
    return message


@pytest.fixture
def node(ros):
    context, executor, add = ros
    owner = add(Node('owner', namespace='/bustest', context=context))
    intake = Intake(owner)
    yield owner, intake, executor
    intake.destroy()


def _take_until(executor, subscription, count):
    taken = []
    node_waits.spin_until(executor, lambda: taken.extend(drain(subscription)) or len(taken) >= count,
                          TIMEOUT_S, f'{count} messages')
    return taken


@pytest.mark.parametrize('raw', [True, False])
def test_an_offered_topic_reaches_its_reader_in_memory_in_order(node, raw):
    owner, intake, _ = node
    reader = intake.subscribe_in_memory(JointState, TOPIC, QOS, raw=raw)
    local = bus_of(owner.context).offer(TOPIC)
    assert reader.in_memory
    assert list(intake.node.subscriptions) == [], 'the DDS subscription is destroyed'
    sent = [serialize_message(_state(i)) for i in range(20)]
    for data in sent:
        local.deliver(data)
    taken = list(drain(reader))
    assert [info['publication_sequence_number'] for _, info in taken] == list(range(1, 21))
    received = [info['received_timestamp'] for _, info in taken]
    assert received == sorted(received)
    if raw:
        assert [data for data, _ in taken] == sent
    else:
        assert [m.effort[0] for m, _ in taken] == [float(i) for i in range(20)]
        assert taken[7][0] == deserialize_message(sent[7], JointState)
    assert list(drain(reader)) == [], 'a message is taken once'


def test_a_reader_made_before_the_offer_keeps_what_dds_brought(node):
    """Messages of a DDS publisher taken while the topic was not offered, those still queued kept
    through the swap, then the in-memory ones: nothing lost, nothing twice."""
    owner, intake, executor = node
    reader = intake.subscribe_in_memory(JointState, TOPIC, QOS, raw=True)
    spied = []
    owner.create_subscription(JointState, TOPIC, spied.append, QOS)
    publisher = owner.create_publisher(JointState, TOPIC, QOS)
    node_waits.spin_until(executor, lambda: publisher.get_subscription_count() == 2, TIMEOUT_S,
                          'both readers matched')
    publisher.publish(_state(0))
    first = _take_until(executor, reader, 1)
    publisher.publish(_state(1))
    publisher.publish(_state(2))
    # Arrived (the spy, a reader of the same process, has them) and not yet taken.
    node_waits.spin_until(executor, lambda: len(spied) == 3, TIMEOUT_S, 'the spy had all three')
    assert not reader.in_memory
    bus_of(owner.context).offer(TOPIC).deliver(serialize_message(_state(3)))
    rest = list(drain(reader))
    stamps = [deserialize_message(data, JointState).header.stamp.sec for data, _ in first + rest]
    assert stamps == [0, 1, 2, 3]


def test_a_reader_keeps_its_depth_as_dds_keep_last_does(node):
    owner, intake, _ = node
    reader = intake.subscribe_in_memory(JointState, TOPIC, QoSProfile(depth=5), raw=True)
    local = bus_of(owner.context).offer(TOPIC)
    for index in range(12):
        local.deliver(serialize_message(_state(index)))
    taken = list(drain(reader))
    assert [info['publication_sequence_number'] for _, info in taken] == [8, 9, 10, 11, 12]


def test_a_topic_nobody_offers_comes_over_dds(node):
    owner, intake, executor = node
    reader = intake.subscribe_in_memory(JointState, TOPIC, QOS, raw=False)
    bus_of(owner.context).offer('/bustest/another_topic')
    publisher = owner.create_publisher(JointState, TOPIC, QOS)
    node_waits.spin_until(executor, lambda: publisher.get_subscription_count() == 1, TIMEOUT_S,
                          'the reader matched')
    for index in range(3):
        publisher.publish(_state(index))
    taken = _take_until(executor, reader, 3)
    assert not reader.in_memory
    assert [m.header.stamp.sec for m, _ in taken] == [0, 1, 2]
    assert all(info['publication_sequence_number'] >= 1 for _, info in taken)


def test_another_process_context_is_not_fed_in_memory(node, domain_id):
    """A second context stands for another process: its reader gets the topic over DDS only."""
    owner, _, _ = node
    other = rclpy.Context()
    rclpy.init(context=other, domain_id=domain_id)
    try:
        outsider = Node('outsider', namespace='/bustest', context=other)
        outside_intake = Intake(outsider)
        reader = outside_intake.subscribe_in_memory(JointState, TOPIC, QOS, raw=True)
        bus_of(owner.context).offer(TOPIC).deliver(serialize_message(_state(0)))
        assert not reader.in_memory
        assert list(drain(reader)) == []
        outside_intake.destroy()
        outsider.destroy_node()
    finally:
        rclpy.try_shutdown(context=other)


def test_a_reader_unsubscribed_is_fed_no_more(node):
    owner, intake, _ = node
    bus = bus_of(owner.context)
    reader = intake.subscribe_in_memory(JointState, TOPIC, QOS, raw=True)
    kept = intake.subscribe_in_memory(JointState, TOPIC, QOS, raw=True)
    local = bus.offer(TOPIC)
    assert bus.readers(TOPIC) == (reader, kept)
    intake.unsubscribe(reader)
    assert bus.readers(TOPIC) == (kept,)
    local.deliver(serialize_message(_state(0)))
    assert list(drain(reader)) == []
    assert len(list(drain(kept))) == 1


def test_a_destroyed_intake_leaves_no_reader_on_the_bus(ros):
    context, _, add = ros
    owner = add(Node('owner', namespace='/bustest', context=context))
    intake = Intake(owner)
    intake.subscribe_in_memory(JointState, TOPIC, QOS, raw=True)
    bus = bus_of(context)
    bus.offer(TOPIC)
    assert len(bus.readers(TOPIC)) == 1
    intake.destroy()
    assert bus.readers(TOPIC) == ()


def test_one_bus_per_context(ros):
    context, _, _ = ros
    assert bus_of(context) is bus_of(context)
    other = rclpy.Context()
    assert bus_of(other) is not bus_of(context)
