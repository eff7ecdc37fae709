"""A subscriber of another DDS vendor on the other host: Eclipse Cyclone DDS reads the twin's poses.

    python cyclone_listener.py DOMAIN_ID NAMESPACE OUTPUT

No rclpy: a plain Cyclone DDS participant (PyPI ``cyclonedds``, its own C library) at Cyclone's
defaults (participant lease 10 s), reading the DDS topic a ROS 2 ``PoseStamped`` publisher of
``<NAMESPACE>/frame/pose`` writes (``rt`` prefix, type ``geometry_msgs::msg::dds_::PoseStamped_``).
Lines, to OUTPUT:

- ``ready <monotonic s>`` once the reader exists;
- ``pose <monotonic s> <stamp ns>`` per pose received;
- ``participant <monotonic s> alive|gone <guid>`` when Cyclone discovers a remote participant or
  drops it (lease expired or deleted);
- ``writer <monotonic s> alive|gone <participant guid>`` when it discovers or drops a writer of
  the pose topic (so the test knows which participant is the simulator's).

CLOCK_MONOTONIC is one clock for every network namespace of the machine, so the test compares
these times with its own. Runs until SIGINT or SIGTERM.
"""

import signal
import sys
import threading
import time
from dataclasses import dataclass

import cyclonedds.idl.annotations as annotate
from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsParticipant, BuiltinTopicDcpsPublication
from cyclonedds.core import InstanceState, Policy, Qos, ReadCondition, SampleState, ViewState, WaitSet
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, uint32
from cyclonedds.sub import DataReader, InvalidSample
from cyclonedds.topic import Topic
from cyclonedds.util import duration


# The ROS 2 IDL of the messages, with the names rosidl gives their DDS types.
@dataclass
@annotate.final
class Time(IdlStruct, typename='builtin_interfaces::msg::dds_::Time_'):
    sec: int32
    nanosec: uint32


@dataclass
@annotate.final
class Header(IdlStruct, typename='std_msgs::msg::dds_::Header_'):
    stamp: Time
    frame_id: str


@dataclass
@annotate.final
class Point(IdlStruct, typename='geometry_msgs::msg::dds_::Point_'):
    x: float64
    y: float64
    z: float64


@dataclass
@annotate.final
class Quaternion(IdlStruct, typename='geometry_msgs::msg::dds_::Quaternion_'):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
@annotate.final
class Pose(IdlStruct, typename='geometry_msgs::msg::dds_::Pose_'):
    position: Point
    orientation: Quaternion


@dataclass
@annotate.final
class PoseStamped(IdlStruct, typename='geometry_msgs::msg::dds_::PoseStamped_'):
    header: Header
    pose: Pose


def dds_topic(namespace, name):
    """The DDS topic of ROS topic ``name`` under ``namespace`` (``rt/`` + the full name)."""
    return 'rt' + '/'.join(['', *namespace.strip('/').split('/'), name]).replace('//', '/')


def main(domain_id, namespace, output):
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    participant = DomainParticipant(int(domain_id))  # Cyclone's default QoS: lease 10 s
    name = dds_topic(namespace, 'frame/pose')
    topic = Topic(participant, name, PoseStamped)
    # As the twin's state writers (profiles.STATE_QOS): reliable, keep last, volatile.
    qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(1000))
    poses = DataReader(participant, topic, qos=qos)
    participants = BuiltinDataReader(participant, BuiltinTopicDcpsParticipant)
    writers = BuiltinDataReader(participant, BuiltinTopicDcpsPublication)
    waitset = WaitSet(participant)
    unread = SampleState.NotRead | ViewState.Any | InstanceState.Any
    pose_ready = ReadCondition(poses, unread)
    peers_ready = ReadCondition(participants, unread)
    writers_ready = ReadCondition(writers, unread)
    for condition in (pose_ready, peers_ready, writers_ready):
        waitset.attach(condition)
    pose_writers = {}  # writer guid -> its participant's guid (a disposed sample may lack it)
    own = str(participant.guid)
    with open(output, 'w', buffering=1, encoding='utf-8') as stream:
        stream.write(f'ready {time.monotonic():.6f}\n')
        while not stop.is_set():
            waitset.wait(duration(milliseconds=100))
            for sample in poses.take(N=1000, condition=pose_ready):
                if isinstance(sample, InvalidSample):  # a writer gone: no data
                    continue
                stamp = sample.header.stamp
                stream.write(f'pose {time.monotonic():.6f} {stamp.sec * 1_000_000_000 + stamp.nanosec}\n')
            for sample in participants.take(N=100, condition=peers_ready):
                guid = str(sample.key)
                if guid == own:
                    continue
                alive = sample.sample_info.instance_state == InstanceState.Alive
                stream.write(f'participant {time.monotonic():.6f} {"alive" if alive else "gone"} {guid}\n')
            for sample in writers.take(N=100, condition=writers_ready):
                alive = sample.sample_info.instance_state == InstanceState.Alive
                key = str(sample.key)
                if alive and sample.topic_name == name:
                    pose_writers[key] = str(sample.participant_key)
                elif alive or key not in pose_writers:
                    continue
                state = 'alive' if alive else 'gone'
                stream.write(f'writer {time.monotonic():.6f} {state} {pose_writers[key]}\n')
    return 0


if __name__ == '__main__':
    sys.exit(main(*sys.argv[1:]))
