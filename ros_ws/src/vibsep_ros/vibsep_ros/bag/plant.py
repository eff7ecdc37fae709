"""A plant's recording (CSV or WAV through a channel map) as the bag path's arrays (no rclpy).

:mod:`vibsep_core.recordings` reads a data logger's file through its channel map into a
:class:`vibsep_core.recordings.Recording`; :func:`sensor_recording` wraps it as the
:class:`vibsep_ros.bag.sensor_data.SensorRecording` that :func:`read_sensor_recording` gives for a
bag, so that ``vibsep monitor`` and ``vibsep diagnose`` run one code path for both: the same
stamps and accelerations per sensor, and shaft 1 from the speed channel as the
``ShaftSeries`` a bag's ``shafts/joint_states`` give.
"""

from pathlib import Path

import numpy as np

from vibsep_core.channel_map import ChannelMap, load_channel_map
from vibsep_core.figures import DEFAULT_HARMONICS
from vibsep_core.recordings import Recording, read_recording
from vibsep_ros.analysis.figures import ShaftSeries
from vibsep_ros.bag.sensor_data import SensorRecording, SensorSeries
from vibsep_ros.interface import sensor_topic

#: The name of a plant recording's machine in the commands' output (it has no namespace).
PLANT_NAMESPACE = ''


def shaft_series(recording: Recording) -> ShaftSeries | None:
    """Shaft 1 of the speed channel as the bag path's ``ShaftSeries`` (None without one)."""
    shaft = recording.shaft
    if shaft is None:
        return None
    return ShaftSeries(stamps_ns=shaft.stamps_ns, angle=shaft.angle, speed=shaft.speed)


def sensor_recording(recording: Recording) -> SensorRecording:
    """A recording as the bag reader's :class:`SensorRecording` (the same arrays, not copied).

    Each sensor's ``topic`` is its relative ``sensors/<name>/imu`` and its angular velocity
    zero (not measured); ``shaft`` is :func:`shaft_series`.
    """
    zeros = np.zeros((recording.stamps_ns.size, 3))
    sensors = {name: SensorSeries(topic=sensor_topic(name), stamps_ns=recording.stamps_ns,
                                  linear_acceleration=recording.acceleration[:, index],
                                  angular_velocity=zeros, rate=recording.rate)
               for index, name in enumerate(recording.names)}
    return SensorRecording(namespace=PLANT_NAMESPACE, sensors=sensors, shaft=shaft_series(recording))


def read_plant_recording(path: str | Path, channel_map: ChannelMap | str | Path, *, last_s: float | None = None,
                         end_s: float | None = None,
                         harmonics: int = DEFAULT_HARMONICS) -> tuple[Recording, SensorRecording]:
    """Read a recording through its channel map (a path or a loaded map).

    Returns
    -------
    recording : vibsep_core.recordings.Recording
        With the clipped channels and the orientation warnings.
    sensors : SensorRecording
        :func:`sensor_recording` of it.

    Raises
    ------
    vibsep_core.channel_map.RecordingError
        A bad map or file: one line naming the file and the field, line or channel.
    """
    if not isinstance(channel_map, ChannelMap):
        channel_map = load_channel_map(channel_map)
    recording = read_recording(path, channel_map, last_s=last_s, end_s=end_s, harmonics=harmonics)
    return recording, sensor_recording(recording)


def recording_notes(recording: Recording) -> list[str]:
    """What the output should say with the figures: each clipped channel (its harmonics are
    wrong) and each sensor whose static reading is not gravity on +Z (the map's axes)."""
    return [clipped.describe() for clipped in recording.clipped] + list(recording.orientation_warnings())
