"""Conversions between rclpy QoS profiles and the QoS records stored in a bag."""

import importlib
from collections.abc import Sequence

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

from vibsep_ros.bag.writer import INFINITE_DURATION_NS, QosProfile

# Replay publisher history. Latched topics keep rosbag2's default (Rosbag2QoS::default_history)
# so a late subscriber gets the last few values; streams keep many more, so a slow reliable
# subscriber is not overrun (keep-last drops unacknowledged samples).
LATCHED_REPLAY_DEPTH = 10
STREAM_REPLAY_DEPTH = 1000


def _duration_ns(duration) -> int:
    return min(int(duration.nanoseconds), INFINITE_DURATION_NS)


def record_from_rclpy(profile: QoSProfile) -> QosProfile:
    """A bag QoS record (rosbag2 v9 names) of an rclpy profile, e.g. a publisher's offer."""
    return QosProfile(
        history=HistoryPolicy(profile.history).name.lower(),
        depth=int(profile.depth),
        reliability=ReliabilityPolicy(profile.reliability).name.lower(),
        durability=DurabilityPolicy(profile.durability).name.lower(),
        deadline_ns=_duration_ns(profile.deadline),
        lifespan_ns=_duration_ns(profile.lifespan),
        liveliness=LivelinessPolicy(profile.liveliness).name.lower(),
        liveliness_lease_duration_ns=_duration_ns(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def _policy(enum, name: str):
    member = enum[name.upper()]
    return enum.SYSTEM_DEFAULT if member.name == 'UNKNOWN' else member


def _duration(nanoseconds: int) -> Duration:
    return Duration(nanoseconds=nanoseconds)


def subscription_qos(offers: Sequence[QoSProfile], depth: int) -> QoSProfile:
    """The subscription QoS that connects to every offer, as rosbag2's recorder chooses it.

    Reliable only if every publisher offers reliable, transient local only if every one
    offers it (so latched values are recorded); deadline and liveliness left unspecified.

    Parameters
    ----------
    offers : sequence of rclpy.qos.QoSProfile
        The publishers' offered profiles (``get_publishers_info_by_topic``).
    depth : int
        Subscription queue depth (messages).
    """
    reliable = bool(offers) and all(
        o.reliability == ReliabilityPolicy.RELIABLE for o in offers)
    latched = bool(offers) and all(
        o.durability == DurabilityPolicy.TRANSIENT_LOCAL for o in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def publisher_qos(records: Sequence[QosProfile]) -> QoSProfile:
    """The publisher QoS a replay offers for a topic recorded with ``records`` offers.

    As ``ros2 bag play``: the recorded profile when all offers agree on reliability and
    durability (history reset to keep-last), otherwise reliable volatile keep-last.

    Parameters
    ----------
    records : sequence of vibsep_ros.bag.writer.QosProfile
    """
    if not records or len({(r.reliability, r.durability, r.liveliness) for r in records}) != 1:
        return QoSProfile(depth=STREAM_REPLAY_DEPTH)
    first = records[0]
    durability = _policy(DurabilityPolicy, first.durability)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=LATCHED_REPLAY_DEPTH if durability == DurabilityPolicy.TRANSIENT_LOCAL
        else STREAM_REPLAY_DEPTH,
        reliability=_policy(ReliabilityPolicy, first.reliability),
        durability=durability,
        deadline=_duration(first.deadline_ns),
        lifespan=_duration(first.lifespan_ns),
        liveliness=_policy(LivelinessPolicy, first.liveliness),
        liveliness_lease_duration=_duration(first.liveliness_lease_duration_ns),
        avoid_ros_namespace_conventions=first.avoid_ros_namespace_conventions,
    )


def message_class(type_name: str) -> type:
    """The Python message class of ``pkg/msg/Type``.

    Raises
    ------
    ValueError
        If the name is malformed or the package's Python interface is not installed.
    """
    parts = type_name.split('/')
    if len(parts) != 3 or parts[1] != 'msg':
        raise ValueError(f'message type {type_name!r}: expected "pkg/msg/Type"')
    try:
        return getattr(importlib.import_module(f'{parts[0]}.msg'), parts[2])
    except (ImportError, AttributeError) as error:
        raise ValueError(f'message type {type_name!r}: not installed ({error})') from error
