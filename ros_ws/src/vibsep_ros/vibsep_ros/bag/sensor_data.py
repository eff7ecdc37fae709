"""IMU and shaft series from a recorded bag (no rclpy: decoded with mcap_ros2).

A bag (a rosbag2 directory or one ``.mcap`` file, from the vibsep logger, ``ros2 bag record``
or any MCAP writer) holding ``<namespace>/sensors/<name>/imu`` (``sensor_msgs/msg/Imu``) of any
namespace, and optionally ``<namespace>/shafts/joint_states``, becomes numpy series on the
samples' own clock (``header.stamp``, simulation time for the twin). ``vibsep monitor`` and
``vibsep diagnose`` read bags through :func:`read_sensor_recording`.
"""

import dataclasses
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap_ros2.decoder import McapROS2DecodeError
from numpy.typing import NDArray

from vibsep_ros.analysis.figures import SensorDataError, ShaftSeries, last_samples
from vibsep_ros.bag.reader import BagReadError, RecordedTopic, bag_files, iter_decoded_messages, read_topics
from vibsep_ros.interface import SHAFT_JOINTS

IMU_TYPE = 'sensor_msgs/msg/Imu'
JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
_IMU_TOPIC = re.compile(r'(?P<namespace>(/[^/]+)*)/sensors/(?P<name>[^/]+)/imu\Z')
_JOINT_STATES = '/shafts/joint_states'


@dataclasses.dataclass(frozen=True)
class SensorSeries:
    """One IMU's samples.

    Attributes
    ----------
    topic : str
    stamps_ns : numpy.ndarray
        Shape (n,), int64, ``header.stamp`` in ns, increasing.
    linear_acceleration : numpy.ndarray
        Shape (n, 3), m/s^2, sensor axes.
    angular_velocity : numpy.ndarray
        Shape (n, 3), rad/s, sensor axes.
    rate : float
        Hz, from the stamps (checked uniform).
    """

    topic: str
    stamps_ns: np.ndarray
    linear_acceleration: np.ndarray
    angular_velocity: np.ndarray
    rate: float


@dataclasses.dataclass(frozen=True)
class SensorRecording:
    """The IMUs of one machine in a bag.

    Attributes
    ----------
    namespace : str
        The machine's namespace (``''`` for the root).
    sensors : dict of str to SensorSeries
        By sensor name, in name order.
    shaft : vibsep_ros.analysis.figures.ShaftSeries or None
        ``shaft_1`` of ``<namespace>/shafts/joint_states`` when recorded.
    """

    namespace: str
    sensors: dict[str, SensorSeries]
    shaft: ShaftSeries | None

    @property
    def stamps(self) -> dict[str, NDArray[np.int64]]:
        """Sensor name -> stamps (n,), ns (for :func:`vibsep_ros.analysis.figures.window_figures`)."""
        return {name: series.stamps_ns for name, series in self.sensors.items()}

    @property
    def accelerations(self) -> dict[str, NDArray[np.float64]]:
        """Sensor name -> linear acceleration (n, 3), m/s^2."""
        return {name: series.linear_acceleration for name, series in self.sensors.items()}


def imu_topics(topics: Mapping[str, RecordedTopic]) -> dict[str, dict[str, str]]:
    """``{namespace: {sensor name: topic}}`` of the ``sensors/<name>/imu`` Imu topics."""
    found: dict[str, dict[str, str]] = {}
    for topic, record in topics.items():
        match = _IMU_TOPIC.match(topic)
        if match and record.type_name == IMU_TYPE:
            found.setdefault(match['namespace'], {})[match['name']] = topic
    return found


def _since_last_reset(stamps: NDArray[np.int64]) -> int:
    """Index of the first sample after the simulation clock last went back (a reset), else 0."""
    back = np.flatnonzero(np.diff(stamps) < 0)
    return int(back[-1]) + 1 if back.size else 0


def joint_values(message: Any) -> tuple[float, float, float, float] | None:
    """``(angle, speed, shaft_2_position, shaft_2_velocity)`` of a decoded ``JointState``, by the
    joints' names (:class:`vibsep_ros.analysis.figures.ShaftSeries`; shaft 2's NaN when it is not
    there), None without ``shaft_1``."""
    names = list(message.name)
    if SHAFT_JOINTS[0] not in names:
        return None
    index = names.index(SHAFT_JOINTS[0])
    if len(message.position) <= index or len(message.velocity) <= index:
        return None
    other = names.index(SHAFT_JOINTS[1]) if SHAFT_JOINTS[1] in names else len(message.position)
    two = len(message.position) > other and len(message.velocity) > other
    return (message.position[index], message.velocity[index],
            message.position[other] if two else math.nan, message.velocity[other] if two else math.nan)


def machine_topics(bag: str | Path, files: Sequence[Path], namespace: str | None = None,
                   names: Sequence[str] | None = None) -> tuple[str, dict[str, str]]:
    """The machine of a bag whose sensors are read, and their topics.

    Returns
    -------
    namespace : str
        The machine's (``''`` for the root).
    topics : dict of str to str
        ``sensors/<name>/imu`` topic -> sensor name, in name order (or the order of ``names``).

    Raises
    ------
    SensorDataError
        As :func:`read_sensor_recording`: no Imu topics (of ``namespace``), several machines and
        no ``namespace``, a named sensor missing.
    """
    by_namespace = imu_topics(read_topics(files))
    if not by_namespace:
        raise SensorDataError(f'bag {bag}: no sensor_msgs/msg/Imu topics named <namespace>/sensors/<name>/imu')
    if namespace is not None:
        namespace = '/' + namespace.strip('/') if namespace.strip('/') else ''
        if namespace not in by_namespace:
            raise SensorDataError(f'bag {bag}: no sensors/<name>/imu topics in namespace {namespace or "/"} '
                                  f'(found in {", ".join(ns or "/" for ns in sorted(by_namespace))})')
    elif len(by_namespace) > 1:
        machines = ', '.join(ns or '/' for ns in sorted(by_namespace))
        raise SensorDataError(f'bag {bag}: sensors of several machines ({machines}); choose one with --namespace')
    else:
        namespace = next(iter(by_namespace))
    available = by_namespace[namespace]
    names = sorted(available) if names is None else list(names)
    missing = [name for name in names if name not in available]
    if missing:
        raise SensorDataError(
            f'bag {bag}: missing {", ".join(f"{namespace}/sensors/{name}/imu" for name in missing)} '
            f'(has {", ".join(sorted(available))})')
    topic_names = {available[name]: name for name in names}
    return namespace, topic_names


def read_sensor_recording(bag: str | Path, *, namespace: str | None = None, names: Sequence[str] | None = None,
                          min_samples: int = 2, window_s: float | None = None,
                          end_ns: int | None = None) -> SensorRecording:
    """Load the IMU series (and shaft 1) of one machine from a bag.

    Parameters
    ----------
    bag : str or Path
        rosbag2 directory or one ``.mcap`` file.
    namespace : str, optional
        Whose sensors (e.g. ``'/vibsep'``); needed only when the bag holds several machines.
    names : sequence of str, optional
        Sensors to load (default all of the namespace); every one must be there.
    min_samples : int
        Fewest samples a sensor needs.
    window_s : float, optional
        Keep only each sensor's last window of this length, s, ending at ``end_ns`` (default
        the newest stamp every sensor has), checked long enough and uniformly sampled.
    end_ns : int, optional
        End of that window, ns on the samples' clock.

    Returns
    -------
    SensorRecording
        After a simulator reset in the recording, only the samples since the last one. Each
        series' ``rate`` is from its median stamp interval (over the window: checked uniform).

    Raises
    ------
    BagReadError
        The bag is missing, cut, or not MCAP.
    SensorDataError
        No ``sensors/<name>/imu`` topics (of ``namespace``), a named sensor missing, fewer than
        ``min_samples`` samples; with ``window_s``: too short for it, non-uniform stamps in it.
    """
    files = bag_files(bag)
    namespace, topic_names = machine_topics(bag, files, namespace, names)
    joint_topic = namespace + _JOINT_STATES
    wanted = [*topic_names, joint_topic]
    samples: dict[str, list[tuple[int, float, float, float, float, float, float]]] = {
        name: [] for name in topic_names.values()}
    joints: list[tuple[int, float, float, float, float]] = []
    try:
        for topic, _, message in iter_decoded_messages(files, topics=wanted):
            stamp = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
            if topic == joint_topic:
                joint = joint_values(message)
                if joint is not None:
                    joints.append((stamp, *joint))
                continue
            a, w = message.linear_acceleration, message.angular_velocity
            samples[topic_names[topic]].append((stamp, a.x, a.y, a.z, w.x, w.y, w.z))
    except (McapError, McapROS2DecodeError, EOFError) as error:
        raise BagReadError(f'bag {bag}: cannot decode its messages ({error})') from error
    sensors = {}
    for topic, name in topic_names.items():
        rows = samples[name]
        if len(rows) < min_samples:
            raise SensorDataError(f'bag {bag}: {topic} has {len(rows)} samples, fewer than the {min_samples} needed')
        stamps = np.array([row[0] for row in rows], dtype=np.int64)
        values = np.array([row[1:] for row in rows], dtype=float)
        # One publisher's samples arrive in order; a step back is a simulator reset.
        start = _since_last_reset(stamps)
        stamps, values = stamps[start:], values[start:]
        if stamps.size < min_samples:
            raise SensorDataError(f'bag {bag}: {topic} has {stamps.size} samples since the last reset, '
                                  f'fewer than the {min_samples} needed')
        sensors[name] = SensorSeries(topic=topic, stamps_ns=stamps, linear_acceleration=values[:, :3].copy(),
                                     angular_velocity=values[:, 3:].copy(),
                                     rate=1e9 / float(np.median(np.diff(stamps))))
    if window_s is not None:
        sensors = _last_windows(sensors, window_s, end_ns)
    shaft = None
    if len(joints) >= 2:
        table = np.array(joints, dtype=float)
        stamps = np.array([row[0] for row in joints], dtype=np.int64)
        start = _since_last_reset(stamps)
        shaft = ShaftSeries(stamps_ns=stamps[start:], angle=table[start:, 1], speed=table[start:, 2],
                            shaft_2_position=table[start:, 3], shaft_2_velocity=table[start:, 4])
    return SensorRecording(namespace=namespace, sensors=sensors, shaft=shaft)


def _last_windows(sensors, window_s, end_ns):
    if end_ns is None:
        end_ns = min(int(series.stamps_ns[-1]) for series in sensors.values())
    cut = {}
    for name, series in sensors.items():
        window, rate = last_samples(series.topic, series.stamps_ns, window_s, end_ns)
        cut[name] = dataclasses.replace(
            series, stamps_ns=series.stamps_ns[window], linear_acceleration=series.linear_acceleration[window],
            angular_velocity=series.angular_velocity[window], rate=rate)
    return cut
