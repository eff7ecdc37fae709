"""A machine's IMU and shaft streams, taken in batches into ring buffers (the monitor's and the diagnosis').

A :class:`Source` subscribes to ``sensors/<name>/imu`` and ``shafts/joint_states`` of one
machine through an :class:`vibsep_ros.common.intake.Intake`; a timer of the owning node drains
the queues into one :class:`Ring` per stream (the IMU samples read from their serialized form,
a few microseconds each), and :meth:`Source.figures` gives the operating figures of the newest
window by :func:`vibsep_ros.analysis.figures.window_figures`, the code the offline tools run.
"""

import struct
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rcl_interfaces.msg import ParameterType  # type: ignore[import-untyped]  # rosidl-generated
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu, JointState  # type: ignore[import-untyped]  # rosidl-generated

from vibsep_ros import interface
from vibsep_ros.analysis.figures import ShaftSeries, WindowFigures, window_figures
from vibsep_ros.bag.reader import decode_joint_state
from vibsep_ros.common import cdr
from vibsep_ros.common.intake import Intake, drain
from vibsep_ros.common.runtime import descriptor
from vibsep_ros.interface import profiles
from vibsep_ros.interface.conversions import ns_from_stamp

#: Extra ring capacity beyond one window at ``max_sensor_rate``: the window is cut at a common
#: end time, so a sensor ahead of the others by a few samples still holds a whole window.
RING_MARGIN = 1.25
#: Joint states are published at most this often per sensor sample (200 Hz against 500 Hz).
JOINT_STATES_PER_SAMPLE = 1.0
#: Default s between drains of the subscription queues (20 Hz: 25 of the 2500 queued IMU
#: samples at 500 Hz, so a drain may come late by almost 5 s before one is lost).
DRAIN_PERIOD_S = 0.05
_VECTOR = struct.Struct('<3d')
# Bytes of an Imu after its header: orientation (4 doubles), its covariance (9), angular
# velocity (3), its covariance (9), linear acceleration (3), its covariance (9).
_IMU_BODY = 8 * (4 + 9 + 3 + 9 + 3 + 9)
_ACCELERATION_IN_BODY = 8 * (4 + 9 + 3 + 9)



def imu_acceleration(data: bytes) -> tuple[int, tuple[float, float, float]]:
    """Stamp and linear acceleration of one serialized ``sensor_msgs/Imu``.

    Parameters
    ----------
    data : bytes
        The message as the rmw delivers it (CDR with its 4-byte encapsulation header).

    Returns
    -------
    (int, tuple of 3 float)
        ``header.stamp`` in ns and ``linear_acceleration`` (x, y, z), m/s^2. Read in place for
        little-endian CDR (the header's frame_id is the only field of variable length); any
        other encoding is deserialized by rclpy.
    """
    if data[:2] == cdr.CDR_LITTLE_ENDIAN and len(data) >= 16:
        stamp_ns, header_end = cdr.header_stamp_and_end(data)
        body = cdr.aligned(header_end, 8)
        if len(data) == body + _IMU_BODY:
            return stamp_ns, _VECTOR.unpack_from(data, body + _ACCELERATION_IN_BODY)
    message = deserialize_message(data, Imu)
    a = message.linear_acceleration
    return ns_from_stamp(message.header.stamp), (a.x, a.y, a.z)


def _deserialize_joint_state(data: bytes) -> Any:
    return deserialize_message(data, JointState)


def read_joint_state(data: bytes) -> Any:
    """A serialized ``sensor_msgs/JointState`` as an object with its fields (``header.stamp``,
    ``name``, ``position``, ``velocity``, ``effort``): read in place for little-endian CDR
    (:func:`vibsep_ros.bag.reader.decode_joint_state`), deserialized by rclpy otherwise."""
    return decode_joint_state(data, _deserialize_joint_state)


class Ring:
    """The newest stamped samples of one stream in preallocated arrays.

    Parameters
    ----------
    capacity : int
        Samples kept.
    width : int
        Values per sample.
    """

    def __init__(self, capacity: int, width: int) -> None:
        self.resize(capacity, width)
        self.received = 0  # samples ever added
        self.last_receive: float | None = None  # time.monotonic() of the newest sample

    def resize(self, capacity: int, width: int) -> None:
        """Hold ``capacity`` samples from now on (the held ones are dropped)."""
        self.stamps = np.zeros(capacity, dtype=np.int64)
        self.values = np.zeros((capacity, width))
        self.size = 0  # samples held
        self.next = 0  # slot of the next sample

    def extend(self, stamps_ns: NDArray[np.int64], values: NDArray[np.float64]) -> None:
        """Add samples in arrival order: stamps (n,) int64 ns and values (n, width)."""
        count = len(stamps_ns)
        if not count:
            return
        self.received += count
        self.last_receive = time.monotonic()
        held = self.stamps[[self.next - 1]] if self.size else self.stamps[:0]  # the newest
        back = np.flatnonzero(np.diff(np.concatenate((held, stamps_ns))) < 0)
        if back.size:
            # Simulation time went back (a reset): what came before belongs to another run.
            self.size = 0
            start = back[-1] + 1 - len(held)
            stamps_ns, values = stamps_ns[start:], values[start:]
        capacity = len(self.stamps)
        stamps_ns, values = stamps_ns[-capacity:], values[-capacity:]
        slots = (self.next + np.arange(len(stamps_ns))) % capacity
        self.stamps[slots] = stamps_ns
        self.values[slots] = values
        self.next = (self.next + len(stamps_ns)) % capacity
        self.size = min(self.size + len(stamps_ns), capacity)

    def ordered(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """``(stamps, values)`` of the held samples, oldest first (copies)."""
        start = (self.next - self.size) % len(self.stamps)
        order = (start + np.arange(self.size)) % len(self.stamps)
        return self.stamps[order], self.values[order]


def declare_source_parameters(node: Node) -> None:
    """Declare the parameters of a node's :class:`Source` (the monitor's, the diagnosis')."""
    double, boolean = ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_BOOL
    node.declare_parameter('max_sensor_rate', 1000.0, descriptor(
        'Highest sensor rate the ring buffers hold a window of, Hz.', double,
        floating=(1.0, 20000.0)))
    node.declare_parameter('use_joint_states', True, descriptor(
        'Take the shaft angle of shafts/joint_states as the phase reference when present '
        '(else the speed comes from the signals\' fundamental).', boolean))
    node.declare_parameter('stale_timeout', 2.0, descriptor(
        'Wall-clock s without a sample after which a stream is reported stale.', double,
        floating=(0.1, 600.0)))
    node.declare_parameter('drain_period', DRAIN_PERIOD_S, descriptor(
        'Wall-clock s between drains of the subscription queues into the rings.', double,
        floating=(0.005, 0.5)))


class Source:
    """The IMU (and shaft) streams of one machine, subscribed on ``intake`` and drained by
    :meth:`drain` into the rings."""

    def __init__(self, node: Node, intake: Intake, namespace: str, names: Sequence[str], capacity: int,
                 joint_capacity: int, use_joint_states: bool) -> None:
        self.namespace = namespace  # '' for the node's own (relative names, remappable)
        self.rings = {name: Ring(capacity, 3) for name in names}
        self.shaft = Ring(joint_capacity, 4)  # shaft 1's angle and speed, shaft 2's (NaN if absent)
        self.topics = {name: self.topic(node, interface.sensor_topic(name)) for name in names}
        self._imu_subscriptions = {
            name: intake.subscribe_in_memory(Imu, self.topics[name], profiles.SENSOR_QOS, raw=True)
            for name in names}
        self._joint_subscription = (
            intake.subscribe_in_memory(JointState, self.topic(node, interface.JOINT_STATES),
                                       profiles.STATE_QOS, raw=True)
            if use_joint_states else None)

    def topic(self, node: Node, relative: str) -> str:
        """Name to subscribe to: relative in the node's own namespace, else absolute."""
        return interface.resolve(self.namespace, relative) if self.namespace else relative

    def label(self, node: Node) -> str:
        """The machine's namespace, as reports name it."""
        return self.namespace or node.get_namespace()

    def drain(self) -> None:
        """Take every queued sample into the rings."""
        for name, subscription in self._imu_subscriptions.items():
            stamps, accelerations = [], []
            for data, _ in drain(subscription):
                stamp_ns, acceleration = imu_acceleration(data)
                stamps.append(stamp_ns)
                accelerations.append(acceleration)
            if stamps:
                self.rings[name].extend(np.array(stamps, dtype=np.int64), np.array(accelerations))
        if self._joint_subscription is not None:
            stamps, values = [], []
            for data, _ in drain(self._joint_subscription):
                message = read_joint_state(data)
                if message.position and message.velocity:
                    stamps.append(ns_from_stamp(message.header.stamp))
                    two = len(message.position) > 1 and len(message.velocity) > 1
                    values.append((message.position[0], message.velocity[0],
                                   message.position[1] if two else np.nan, message.velocity[1] if two else np.nan))
            if stamps:
                self.shaft.extend(np.array(stamps, dtype=np.int64), np.array(values))

    def resize(self, capacity: int, joint_capacity: int) -> None:
        """Hold ``capacity`` IMU and ``joint_capacity`` joint samples from now on (drops the held)."""
        for ring in self.rings.values():
            ring.resize(capacity, 3)
        self.shaft.resize(joint_capacity, 4)

    def problem(self, node: Node, stale_timeout: float) -> str | None:
        """What keeps this machine from giving figures (a sentence), or None."""
        now = time.monotonic()
        for name, ring in self.rings.items():
            topic = interface.resolve(self.label(node), self.topics[name])
            if ring.received == 0 or ring.last_receive is None:
                return f'no samples on {topic} yet'
            if now - ring.last_receive > stale_timeout:
                return f'stale: no sample on {topic} for {now - ring.last_receive:.1f} s'
        return None

    def figures(self, window_s: float, harmonics: int) -> WindowFigures:
        """Operating figures of the newest ``window_s`` s (see :func:`window_figures`)."""
        stamps: dict[str, NDArray[np.int64]] = {}
        accelerations: dict[str, NDArray[np.float64]] = {}
        for name, ring in self.rings.items():
            stamps[name], accelerations[name] = ring.ordered()
        return window_figures(stamps, accelerations, window_s=window_s, harmonics=harmonics,
                              shaft=self.shaft_series())

    def shaft_series(self) -> ShaftSeries | None:
        """The held joint states, both shafts (None for fewer than 2)."""
        if self.shaft.size < 2:
            return None
        stamps, values = self.shaft.ordered()
        return ShaftSeries(stamps_ns=stamps, angle=values[:, 0], speed=values[:, 1],
                           shaft_2_position=values[:, 2], shaft_2_velocity=values[:, 3])
