"""The windows of a long bag, one every ``every_s``, read in one pass (``vibsep monitor BAG --every``).

A bag of hours (1.2 GB an hour of the twin) does not fit in memory as
:func:`vibsep_ros.bag.sensor_data.read_sensor_recording` holds it; :func:`iter_bag_windows`
decodes its messages once, in log order, and keeps only the samples the next window needs: those
stamped after ``next end - window_s - margin``, for each sensor of the machine and for its joint
states. The windows end on a grid of the samples' clock, ``first stamp + window_s + k every_s``;
each is handed on once every sensor has samples past its end (and the joint states too, unless
they lag the sensors by more than :data:`JOINT_STATES_LAG_S` or the bag has none). After a
simulator reset (a sample's stamp steps back) the grid starts again from the new stamps.
"""

import dataclasses
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap_ros2.decoder import McapROS2DecodeError

from vibsep_ros.analysis.figures import ShaftSeries
from vibsep_ros.bag.reader import BagReadError, bag_files, iter_decoded_messages, read_topics
from vibsep_ros.bag.sensor_data import SensorRecording, SensorSeries, joint_values, machine_topics
from vibsep_ros.interface import JOINT_STATES

#: Samples kept before a window's start, s: the stamps' jitter never leaves it a sample short.
MARGIN_S = 0.5
#: The joint states may lag the sensors in log order by this much, s, before a window is handed
#: on without them covering it (their recording stopped early, or they are missing).
JOINT_STATES_LAG_S = 1.0


@dataclasses.dataclass(frozen=True)
class BagWindow:
    """One window of a bag.

    Attributes
    ----------
    end_ns : int
        The window's end on the samples' clock, ns (its last sample is stamped at or before it).
    recording : vibsep_ros.bag.sensor_data.SensorRecording
        The samples from ``MARGIN_S`` before the window's start to its end (and the joint states
        around it), for :func:`vibsep_ros.analysis.figures.window_figures` with ``end_ns``.
    """

    end_ns: int
    recording: SensorRecording


class _Buffer:
    """The newest samples of one stream: stamps and rows of values, appended in stamp order."""

    def __init__(self) -> None:
        self.stamps: list[int] = []
        self.rows: list[tuple[float, ...]] = []

    @property
    def newest(self) -> int | None:
        return self.stamps[-1] if self.stamps else None

    def drop_before(self, stamp_ns: int) -> None:
        start = int(np.searchsorted(np.asarray(self.stamps, dtype=np.int64), stamp_ns, side='left'))
        del self.stamps[:start], self.rows[:start]

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.stamps, dtype=np.int64), np.asarray(self.rows, dtype=float)


def iter_bag_windows(bag: str | Path, every_s: float, window_s: float, *, namespace: str | None = None,
                     names: Sequence[str] | None = None) -> Iterator[BagWindow]:
    """The windows of a bag's sensors, one every ``every_s`` s of the samples' clock.

    Parameters
    ----------
    bag : str or Path
        rosbag2 directory or one ``.mcap`` file.
    every_s : float
        Time between window ends, s, > 0.
    window_s : float
        Window length, s, > 0.
    namespace : str, optional
        Whose sensors, when the bag holds several machines.
    names : sequence of str, optional
        Sensors (default all of the machine's).

    Yields
    ------
    BagWindow
        At most ``window_s + MARGIN_S`` (and ``JOINT_STATES_LAG_S``) of samples each.

    Raises
    ------
    BagReadError
        The bag is missing, cut, or not MCAP.
    SensorDataError
        As :func:`vibsep_ros.bag.sensor_data.machine_topics`.
    """
    files = bag_files(bag)
    namespace, topic_names = machine_topics(bag, files, namespace, names)
    joint_topic = f'{namespace}/{JOINT_STATES}'
    has_joints = joint_topic in read_topics(files)
    window_ns, every_ns = round(window_s * 1e9), round(every_s * 1e9)
    margin_ns, lag_ns = round(MARGIN_S * 1e9), round(JOINT_STATES_LAG_S * 1e9)
    sensors = {name: _Buffer() for name in topic_names.values()}
    joints = _Buffer()
    end: int | None = None  # the next window's end

    def ready(flush: bool) -> bool:
        newest = [buffer.newest for buffer in sensors.values()]
        if end is None or any(stamp is None for stamp in newest):
            return False
        oldest_newest = min(stamp for stamp in newest if stamp is not None)
        if oldest_newest < end:
            return False
        covered = (not has_joints or flush or (joints.newest is not None and joints.newest >= end)
                   or oldest_newest >= end + lag_ns)
        return covered

    def window(end_ns: int) -> BagWindow:
        series = {}
        for topic, name in topic_names.items():
            stamps, values = sensors[name].arrays()
            series[name] = SensorSeries(topic=topic, stamps_ns=stamps, linear_acceleration=values[:, :3],
                                        angular_velocity=values[:, 3:],
                                        rate=1e9 / float(np.median(np.diff(stamps))) if stamps.size > 1 else 0.0)
        shaft = None
        if len(joints.stamps) >= 2:
            stamps, values = joints.arrays()
            shaft = ShaftSeries(stamps_ns=stamps, angle=values[:, 0], speed=values[:, 1],
                                shaft_2_position=values[:, 2], shaft_2_velocity=values[:, 3])
        return BagWindow(end_ns=end_ns, recording=SensorRecording(namespace=namespace, sensors=series, shaft=shaft))

    def restart() -> None:
        nonlocal end
        for buffer in (*sensors.values(), joints):
            buffer.stamps.clear()
            buffer.rows.clear()
        end = None

    try:
        for topic, _, message in iter_decoded_messages(files, topics=[*topic_names, joint_topic]):
            stamp = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
            buffer = joints if topic == joint_topic else sensors[topic_names[topic]]
            if buffer.newest is not None and stamp < buffer.newest:
                restart()  # the simulator was reset: another run from here
            if end is None and topic != joint_topic:
                end = stamp + window_ns
            if end is not None and stamp < end - window_ns - margin_ns:
                continue  # before the next window: never needed
            if topic == joint_topic:
                values = joint_values(message)
                if values is None:
                    continue
                buffer.stamps.append(stamp)
                buffer.rows.append(values)
            else:
                a, w = message.linear_acceleration, message.angular_velocity
                buffer.stamps.append(stamp)
                buffer.rows.append((a.x, a.y, a.z, w.x, w.y, w.z))
            while end is not None and ready(flush=False):
                yield window(end)
                end += every_ns
                for held in (*sensors.values(), joints):
                    held.drop_before(end - window_ns - margin_ns)
    except (McapError, McapROS2DecodeError, EOFError) as error:
        raise BagReadError(f'bag {bag}: cannot decode its messages ({error})') from error
    while end is not None and ready(flush=True):
        yield window(end)
        end += every_ns
