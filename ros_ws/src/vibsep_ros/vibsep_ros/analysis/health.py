"""Diagnosis over the last window of stamped IMU samples (no rclpy).

The one path from stamped samples to :func:`vibsep_core.diagnosis.diagnose`, shared by the live
``diagnosis`` node (over its ring buffers) and ``vibsep diagnose BAG`` (over a recording), and
the health level the node reports from a diagnosis.

Sensors are the twin's ``corner_1`` .. ``corner_4`` at the spring points (a measured machine's
sensors use the same names, axes and units). Each sensor's window is its last
``round(window_s * rate)`` samples up to a common end, the shaft angle of ``shafts/joint_states``
interpolated at the samples when it covers them (:func:`vibsep_ros.analysis.figures.sensor_windows`).
"""

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from vibsep_core import diagnosis
from vibsep_core.names import SPRING_ERROR, SPRING_WARN, UNBALANCE_WARN
from vibsep_core.params import Params
from vibsep_core.sensors import corner_positions
from vibsep_ros.analysis.figures import (
    SensorDataError,
    ShaftSeries,
    Stamps,
    WindowTooShortError,
    sensor_windows,
)
from vibsep_ros.interface import DEFAULT_SENSOR_NAMES

# The levels of diagnostic_msgs/DiagnosticStatus (its byte field ``level``), so that a node
# reports health_level's unchanged; this room imports no ROS message.
OK, WARN, ERROR = b'\x00', b'\x01', b'\x02'


@dataclasses.dataclass(frozen=True)
class HealthLimits:
    """Levels of ``/diagnostics`` from a diagnosis.

    Attributes
    ----------
    spring_warn, spring_error : float
        WARN / ERROR when an observable spring factor is below these.
    unbalance_warn : float
        WARN when the two unbalance factors differ by more than this fraction of their mean.
    """

    spring_warn: float = SPRING_WARN
    spring_error: float = SPRING_ERROR
    unbalance_warn: float = UNBALANCE_WARN


def health_level(result: diagnosis.Diagnosis, limits: HealthLimits = HealthLimits()) -> tuple[bytes, str]:
    """``(level, reason)`` of a :class:`vibsep_core.diagnosis.Diagnosis`: :data:`OK`,
    :data:`WARN` or :data:`ERROR` (``DiagnosticStatus`` levels) and a sentence.

    Data the model does not explain are WARN with that finding, whatever the factors say; an
    overload (material on the deck), or data that material and weaker exciters explain alike,
    are WARN after the springs' levels."""
    if not result.explained:
        return WARN, result.findings[0]
    springs = result.spring_stiffness_factors
    seen = result.observable[:4]
    weakest = int(np.argmin(np.where(seen, springs, np.inf))) if seen.any() else None
    shafts = result.unbalance_factors
    mean = float(np.mean(shafts))
    imbalance = abs(float(shafts[0] - shafts[1])) / mean if mean > 0 else np.inf
    if weakest is not None and springs[weakest] < limits.spring_error:
        return ERROR, f'spring {weakest + 1} at {springs[weakest]:.2f} of nominal (< {limits.spring_error:g})'
    if weakest is not None and springs[weakest] < limits.spring_warn:
        return WARN, f'spring {weakest + 1} at {springs[weakest]:.2f} of nominal (< {limits.spring_warn:g})'
    overload = [text for text in result.findings if text.startswith((diagnosis.OVERLOAD, diagnosis.AMBIGUOUS))]
    if overload:
        return WARN, overload[0]
    if result.observable[4:].all() and imbalance > limits.unbalance_warn:
        return WARN, (f'unbalance factors {shafts[0]:.2f} and {shafts[1]:.2f} differ by {100 * imbalance:.0f} %'
                      f' (> {100 * limits.unbalance_warn:g} %)')
    return OK, '; '.join(result.findings)


def since_reference(stamps: Mapping[str, np.ndarray], accelerations: Mapping[str, np.ndarray],
                    shaft: ShaftSeries) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The sensor samples from the first joint state on.

    A live diagnosis whose joint-state subscription matched after its IMUs' would otherwise take
    its first windows without the shaft angle (:func:`window_diagnosis` needs it over the whole
    window), its speed and phase then from the signals alone.

    Parameters
    ----------
    stamps : mapping of str to ndarray of int
        Sensor name -> stamps (n_i,), ns, increasing.
    accelerations : mapping of str to ndarray
        Sensor name -> ``linear_acceleration`` (n_i, 3), m/s^2.
    shaft : vibsep_ros.analysis.figures.ShaftSeries
        The joint states.

    Returns
    -------
    (dict, dict)
        ``stamps`` and ``accelerations`` without the samples stamped before ``shaft``'s first.
    """
    first_ns = int(np.asarray(shaft.stamps_ns)[0])
    starts = {name: int(np.searchsorted(series, first_ns)) for name, series in stamps.items()}
    return ({name: series[starts[name]:] for name, series in stamps.items()},
            {name: np.asarray(accelerations[name])[starts[name]:] for name in stamps})


def window_diagnosis(stamps: Mapping[str, Stamps], accelerations: Mapping[str, ArrayLike],
                     params: Params, *, shaft: ShaftSeries | None = None,
                     window_s: float = diagnosis.MIN_WINDOW_S, end_ns: int | None = None,
                     thresholds: diagnosis.Thresholds | None = None,
                     names: Sequence[str] = DEFAULT_SENSOR_NAMES, positions: ArrayLike | None = None,
                     phase_offset_known: bool = True) -> diagnosis.Diagnosis:
    """Diagnose the last window of the four corner sensors.

    Parameters
    ----------
    stamps : mapping of str to array_like of int
        Sensor name -> stamps (n_i,), ns, increasing.
    accelerations : mapping of str to array_like
        Sensor name -> ``linear_acceleration`` (n_i, 3), m/s^2, sensor axes.
    params : vibsep_core.params.Params
        The nominal machine.
    shaft : vibsep_ros.analysis.figures.ShaftSeries, optional
        ``shaft_1`` joint states; the phase reference when they cover the window.
    window_s : float
        s, at least :data:`vibsep_core.diagnosis.MIN_WINDOW_S`.
    end_ns : int, optional
        Window end; default the newest stamp every sensor has.
    thresholds : vibsep_core.diagnosis.Thresholds, optional
        Default ``Thresholds()``.
    names : sequence of str
        The sensors at corners 1 .. 4, in corner order.
    positions : array_like, shape (4, 3), optional
        Their points, m, paper body frame (a channel map's); default the spring points.
    phase_offset_known : bool
        False when ``shaft``'s angle is shaft 1's up to an unknown constant (a tachometer pulse,
        an rpm channel): it gives the speed and the harmonics, the fit estimates the phase.

    Returns
    -------
    vibsep_core.diagnosis.Diagnosis

    Raises
    ------
    SensorDataError
        A corner sensor missing, too short for the window ("too short: ..."), non-uniform stamps,
        sensors at different rates.
    vibsep_core.diagnosis.DiagnosisError
        Not at steady speed, or the data do not fit.
    """
    if not window_s >= diagnosis.MIN_WINDOW_S:
        raise diagnosis.DiagnosisError(f'window_s: must be >= {diagnosis.MIN_WINDOW_S:g} s of steady running '
                                       f'(got {window_s!r})')
    missing = [name for name in names if name not in stamps or len(stamps[name]) == 0]
    if missing:
        raise SensorDataError(f'missing sensors/{{name}}/imu of {", ".join(missing)} (the diagnosis needs '
                              f'{", ".join(names)} at the spring points)')
    if end_ns is None:
        end_ns = min(int(stamps[name][-1]) for name in names)
    try:
        window = sensor_windows({name: stamps[name] for name in names}, accelerations, window_s, end_ns, shaft)
    except WindowTooShortError:
        available = min((np.asarray(stamps[name])[-1] - np.asarray(stamps[name])[0]) * 1e-9 for name in names)
        raise SensorDataError(f'too short: {available:.3g} s of sensor samples, the diagnosis needs '
                              f'{window_s:g} s of steady running') from None
    acceleration = np.stack([window.accelerations[name] for name in names], axis=1)
    shaft_angle = None if window.shaft_angles is None else window.shaft_angles[names[0]]
    count, rate = window.samples, window.rate
    return diagnosis.diagnose(acceleration, rate, params, shaft_angle=shaft_angle,
                              phase_offset_known=phase_offset_known,
                              positions=corner_positions(params) if positions is None else positions,
                              window_s=count / rate, min_window_s=0.999 * count / rate,
                              thresholds=thresholds or diagnosis.Thresholds())
