"""A bag's sensors and shaft angle as a speed passage for ``vibsep identify`` and ``vibsep calibrate``.

Those commands live in :mod:`vibsep_core.cli` (they draw with matplotlib, which this package
does not import); they read a rosbag2 bag through :func:`read_passage` here, with the same reader
as ``vibsep monitor`` and ``vibsep diagnose`` (:func:`vibsep_ros.bag.sensor_data.read_sensor_recording`),
and CSV or WAV recordings through :mod:`vibsep_core.recordings` themselves.
"""

from functools import reduce
from pathlib import Path

import numpy as np

from vibsep_core.identify import Passage, passage_from_sensors
from vibsep_ros.bag.sensor_data import read_sensor_recording


def read_passage(bag: str | Path, namespace: str | None = None) -> Passage:
    """The ``sensors/<name>/imu`` of one machine in a bag at their common stamps, with
    ``shafts/joint_states``' shaft 1 angle.

    Raises
    ------
    vibsep_ros.bag.reader.BagReadError, vibsep_ros.analysis.figures.SensorDataError
        An unreadable bag or no sensors.
    vibsep_core.identify.IdentificationError
        No joint states (no speed reference), or too few common samples.
    """
    recording = read_sensor_recording(bag, namespace=namespace)
    names = list(recording.sensors)
    common = reduce(np.intersect1d, [series.stamps_ns for series in recording.sensors.values()])
    acceleration = np.stack([series.linear_acceleration[np.searchsorted(series.stamps_ns, common)]
                             for series in recording.sensors.values()], axis=1)
    shaft = recording.shaft
    return passage_from_sensors(common, acceleration, names, None if shaft is None else shaft.stamps_ns,
                                None if shaft is None else shaft.angle)
