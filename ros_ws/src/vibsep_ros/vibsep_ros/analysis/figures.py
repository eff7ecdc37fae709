"""Operating figures over the last window of stamped IMU samples (no rclpy).

The one path from stamped samples to :func:`vibsep_core.figures.machine_figures`, shared by the
live ``monitor`` node (over its ring buffers) and ``vibsep monitor BAG`` (over a recording), so
that both give the same figures for the same samples.

The window of each sensor is its last ``round(window_s * rate)`` samples stamped at or before a
common end time (default: the newest sample every sensor has). The rate comes from the stamps
(``sensor_msgs/Imu`` ``header.stamp``, simulation time or the machine's clock, integer ns) and
must be uniform: a dropped or duplicated sample would shift the shaft harmonics' phases.
"""

import dataclasses
import math
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from vibsep_core import figures, spec

#: One stream's sample stamps, ns, increasing: an int64 array or a sequence of ints.
Stamps = np.ndarray | Sequence[int]

#: Largest deviation of one sample interval from the window's mean interval, as a fraction of
#: it: stamp jitter of a measured machine passes, a dropped sample (one whole interval) does not.
STAMP_JITTER_FRACTION = 0.25
#: Largest relative difference between the sensors' rates that still counts as one rate.
RATE_AGREEMENT = 1e-3
#: Newest samples whose stamps give the first rate estimate (the sample count of the window).
RATE_ESTIMATE_SAMPLES = 64


class SensorDataError(ValueError):
    """Samples that do not give figures: missing, too short, or not uniformly sampled."""


class WindowTooShortError(SensorDataError):
    """Fewer samples than the window needs."""


@dataclasses.dataclass(frozen=True)
class ShaftSeries:
    """The shafts of ``shafts/joint_states``: shaft 1 is the phase reference of the figures.

    Attributes
    ----------
    stamps_ns : numpy.ndarray
        Shape (n,), int64, ns.
    angle : numpy.ndarray
        Shape (n,), rad (``phi_d`` or ``phi_1``, not wrapped).
    speed : numpy.ndarray
        Shape (n,), rad/s.
    shaft_2_position, shaft_2_velocity : numpy.ndarray or None
        Shape (n,): ``shaft_2``'s joint position (rad) and velocity (rad/s) as published, in its
        own sense of rotation (``-phi_d`` geared, ``-phi_2`` self-synchronised), so that the
        phase difference is ``angle + shaft_2_position``; NaN where a message had no shaft 2,
        None when not read.
    """

    stamps_ns: np.ndarray
    angle: np.ndarray
    speed: np.ndarray
    shaft_2_position: np.ndarray | None = None
    shaft_2_velocity: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class WindowFigures:
    """Figures of one window and where it lies.

    Attributes
    ----------
    figures : vibsep_core.figures.MachineFigures
    end_ns : int
        Stamp of the window's last sample, ns.
    samples : int
        Samples per sensor in the window.
    rate : float
        Sample rate from the stamps, Hz.
    speed_source : str
        ``'shafts/joint_states'`` (shaft angle interpolated at the samples) or ``'fundamental'``.
    """

    figures: figures.MachineFigures
    end_ns: int
    samples: int
    rate: float
    speed_source: str


def uniform_rate(stamps_ns: ArrayLike, what: str) -> float:
    """Sample rate, Hz, of uniformly spaced stamps.

    Parameters
    ----------
    stamps_ns : array_like of int, shape (n,)
        ns, n >= 2.
    what : str
        Names the samples in the error message (e.g. the topic).

    Raises
    ------
    SensorDataError
        If the stamps do not increase or an interval is off their mean by more than
        :data:`STAMP_JITTER_FRACTION` of it.
    """
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    if stamps.size < 2:
        raise SensorDataError(f'{what}: needs at least 2 samples for a rate (got {stamps.size})')
    intervals = np.diff(stamps)
    if np.any(intervals <= 0):
        raise SensorDataError(f'{what}: stamps must increase (sample {int(np.argmin(intervals)) + 1} '
                              'is not later than the one before)')
    mean = (stamps[-1] - stamps[0]) / (stamps.size - 1)
    worst = int(np.argmax(np.abs(intervals - mean)))
    if abs(intervals[worst] - mean) > STAMP_JITTER_FRACTION * mean:
        raise SensorDataError(
            f'{what}: non-uniform stamps: interval {int(intervals[worst])} ns after sample {worst} '
            f'against a mean of {mean:.0f} ns (a dropped or repeated sample); figures need '
            'uniformly sampled signals')
    return 1e9 / mean


def last_samples(name: str, stamps_ns: ArrayLike, window_s: float, end_ns: int) -> tuple[slice, float]:
    """Where the last window of one sensor lies in its samples, and its rate.

    Parameters
    ----------
    name : str
        Names the sensor (or topic) in error messages.
    stamps_ns : array_like of int, shape (n,)
        Increasing, ns.
    window_s : float
        s.
    end_ns : int
        The window holds the last ``round(window_s * rate)`` samples stamped at or before it.

    Returns
    -------
    window : slice
    rate : float
        Hz, from the window's stamps.

    Raises
    ------
    SensorDataError
        Too few samples for the window, or non-uniform stamps in it.
    """
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    stop = int(np.searchsorted(stamps, end_ns, side='right'))
    # A first rate from the newest intervals sets the count; the whole window is checked after.
    rate = uniform_rate(stamps[max(0, stop - RATE_ESTIMATE_SAMPLES):stop], name)
    count = round(window_s * rate)
    if count < 8 or stop < count:
        raise WindowTooShortError(
            f'{name}: too short for the window: window_s = {window_s:g} s needs {max(count, 8)} samples '
            f'at {rate:.6g} Hz, the data hold {stop} up to the window end')
    window = slice(stop - count, stop)
    return window, uniform_rate(stamps[window], name)


def window_figures(stamps: Mapping[str, Stamps], accelerations: Mapping[str, ArrayLike], *,
                   window_s: float = figures.DEFAULT_WINDOW_S, harmonics: int = figures.DEFAULT_HARMONICS,
                   shaft: ShaftSeries | None = None, end_ns: int | None = None) -> WindowFigures:
    """Operating figures of the sensors over their last window.

    Parameters
    ----------
    stamps : mapping of str to array_like of int
        Sensor name -> sample stamps (n_i,), ns, increasing.
    accelerations : mapping of str to array_like
        Sensor name -> ``linear_acceleration`` (n_i, 3), m/s^2, sensor axes.
    window_s : float
        Window length, s (cut to whole revolutions by the figures).
    harmonics : int
        Shaft orders fitted.
    shaft : ShaftSeries, optional
        Joint states of the same machine. When they cover the window, the shaft angle at each
        sample (linear interpolation) is the phase reference and sets the speed; otherwise the
        speed comes from the signals' fundamental.
    end_ns : int, optional
        Window end, ns; default the newest stamp that every sensor (and, when they are recent,
        the joint states) has.

    Returns
    -------
    WindowFigures

    Raises
    ------
    SensorDataError
        No sensors, too few samples for the window, non-uniform stamps, sensors at different
        rates.
    ValueError
        From :func:`vibsep_core.figures.machine_figures` (e.g. no whole revolution).
    """
    if not stamps:
        raise SensorDataError('no sensors: need at least one sensors/<name>/imu stream')
    if not (isinstance(window_s, (int, float)) and math.isfinite(window_s) and window_s > 0):
        raise SensorDataError(f'window_s: must be > 0 s (got {window_s!r})')
    empty = [name for name, series in stamps.items() if len(series) == 0]
    if empty:
        raise SensorDataError(f'no samples from {", ".join(empty)}')
    if end_ns is None:
        end_ns = min(int(series[-1]) for series in stamps.values())
        # Joint states come at their own rate (200 Hz against 500): end where they do, so that
        # the newest window has its phase reference instead of flipping to the fundamental.
        if shaft is not None and len(shaft.stamps_ns) >= 2 and \
                end_ns - window_s * 1e9 < shaft.stamps_ns[-1] < end_ns:
            end_ns = int(shaft.stamps_ns[-1])
    window = sensor_windows(stamps, accelerations, window_s, end_ns, shaft)
    result = figures.machine_figures(window.accelerations, window.rate, shaft_angles=window.shaft_angles,
                                     window_s=window.samples / window.rate, harmonics=harmonics)
    return WindowFigures(figures=result, end_ns=window.end_ns, samples=window.samples, rate=window.rate,
                         speed_source='fundamental' if window.shaft_angles is None else 'shafts/joint_states')


@dataclasses.dataclass(frozen=True)
class SensorWindows:
    """The same last window of several sensors, and the shaft angle at its samples.

    Attributes
    ----------
    accelerations : dict of str to numpy.ndarray
        Sensor name -> ``linear_acceleration`` (samples, 3), m/s^2, sensor axes.
    stamps : dict of str to numpy.ndarray
        Sensor name -> stamps (samples,), int64, ns.
    rate : float
        The sensors' common sample rate, Hz.
    shaft_angles : dict of str to numpy.ndarray or None
        Sensor name -> shaft 1 angle at its samples (samples,), rad; None when the joint states
        do not cover the window.
    """

    accelerations: dict[str, np.ndarray]
    stamps: dict[str, np.ndarray]
    rate: float
    shaft_angles: dict[str, np.ndarray] | None

    @property
    def samples(self) -> int:
        """Samples per sensor."""
        return next(iter(self.stamps.values())).size

    @property
    def end_ns(self) -> int:
        """Stamp of the window's last sample (the earliest over the sensors), ns."""
        return min(int(series[-1]) for series in self.stamps.values())


def sensor_windows(stamps: Mapping[str, Stamps], accelerations: Mapping[str, ArrayLike], window_s: float,
                   end_ns: int, shaft: ShaftSeries | None = None) -> SensorWindows:
    """Cut every sensor to its last ``window_s`` up to ``end_ns``, with the shaft angle.

    Parameters
    ----------
    stamps : mapping of str to array_like of int
        Sensor name -> sample stamps (n_i,), ns, increasing; the window's sensors.
    accelerations : mapping of str to array_like
        Sensor name -> ``linear_acceleration`` (n_i, 3), m/s^2 (at least the names of ``stamps``).
    window_s : float
        s.
    end_ns : int
        Each window holds the last samples stamped at or before it.
    shaft : ShaftSeries, optional
        Joint states; the shaft angle is interpolated at the samples when they cover the window.

    Returns
    -------
    SensorWindows
        Every sensor with the same number of samples.

    Raises
    ------
    SensorDataError
        Too few samples (:class:`WindowTooShortError`), non-uniform stamps, sensors at
        different rates.
    """
    windows, rates, cuts = {}, {}, {}
    for name, series in stamps.items():
        cuts[name], rates[name] = last_samples(name, series, window_s, end_ns)
        windows[name] = np.asarray(accelerations[name], dtype=float)[cuts[name]]
    rate = float(np.mean(list(rates.values())))
    if max(abs(r - rate) for r in rates.values()) > RATE_AGREEMENT * rate:
        raise SensorDataError('sensors at different rates: ' + ', '.join(
            f'{name} {value:.6g} Hz' for name, value in rates.items()))
    count = min(window.shape[0] for window in windows.values())
    windows = {name: window[-count:] for name, window in windows.items()}
    window_stamps = {name: np.asarray(stamps[name], dtype=np.int64)[cuts[name]][-count:] for name in stamps}
    shaft_angles = None
    if shaft is not None and len(shaft.stamps_ns) >= 2:
        reference = np.asarray(shaft.stamps_ns, dtype=np.int64)
        first = min(int(series[0]) for series in window_stamps.values())
        last = max(int(series[-1]) for series in window_stamps.values())
        if reference[0] <= first and last <= reference[-1]:
            # Relative to the first joint state, so that float64 keeps the ns of long runs.
            shaft_angles = {name: np.interp((series - reference[0]).astype(float),
                                            (reference - reference[0]).astype(float), shaft.angle)
                            for name, series in window_stamps.items()}
    return SensorWindows(accelerations=windows, stamps=window_stamps, rate=rate, shaft_angles=shaft_angles)


def spec_deviations(machine_spec: spec.Spec, machine: figures.MachineFigures) -> dict[str, dict[str, spec.Deviation]]:
    """Each sensor's figures (and the machine's speed) against the machine's specification.

    Returns
    -------
    dict of str to dict of str to vibsep_core.spec.Deviation
        Sensor name -> specified figure -> its deviation (:func:`vibsep_core.spec.deviations`).
    """
    return {name: spec.deviations(machine_spec, {**{key: getattr(point, key) for key in figures.FIGURE_KEYS},
                                                 'speed_rpm': point.speed_rpm}, name)
            for name, point in machine.sensors.items()}


def worst_deviation(found: Mapping[str, Mapping[str, spec.Deviation]]) -> spec.Deviation | None:
    """The deviation of the highest level over every sensor (the first in order), None for none."""
    return spec.worst({f'{name}/{key}': item for name, items in found.items() for key, item in items.items()})


def spec_values(found: Mapping[str, spec.Deviation]) -> dict[str, float | str]:
    """One sensor's deviations as the keys of ``monitor/metrics`` and ``vibsep monitor --json``:
    ``nominal/<figure>``, ``deviation/<figure>`` (figure's unit), ``deviation_pct/<figure>`` (%)
    and ``level/<figure>`` (``OK``, ``WARN``, ``ERROR``)."""
    values: dict[str, float | str] = {}
    for key, item in found.items():
        values.update({f'nominal/{key}': item.nominal, f'deviation/{key}': item.deviation,
                       f'deviation_pct/{key}': item.deviation_pct, f'level/{key}': item.level.name})
    return values
