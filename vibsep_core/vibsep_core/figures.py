"""The operating figures of a vibrating screen, from tri-axial accelerometers at its supports.

Screen-monitoring vendors report per sensor: stroke (mm), acceleration (g), working angle (deg),
lateral motion (mm), and the speed (rpm); a weakening spring or an unequal exciter shows as
these drifting apart between the sensors. This module computes them from any accelerometer
samples in the virtual sensors' axes (:mod:`vibsep_core.sensors`: ``(X, Y, Z) = (y, -z, -x)``
of the paper frame), the twin's or a measured machine's.

Method, for each sensor over the last window (default 2 s) cut to whole shaft revolutions:

1. speed ``W``: given (e.g. from ``shafts/joint_states``, optionally with the shaft angle), or
   the frequency of the signals' fundamental: the largest peak of their amplitude spectrum,
   refined to the frequency whose least-squares fit of a constant and the first shaft orders
   leaves the least residual (the maximum-likelihood frequency in white noise);
2. the first shaft harmonics ``A_k`` (order ``k = 1 .. harmonics``) of each axis by least
   squares (:func:`vibsep_core.analysis.harmonic_amplitude`), mapped back to paper axes;
3. displacement harmonics ``D_k = -A_k / (k W)^2``: the constant term is not integrated, so
   sensor bias and gravity do not enter;
4. one revolution of the displacement ``u`` and acceleration ``a`` synthesised from them and
   measured like a simulated trajectory (:func:`vibsep_core.sifting.trajectory_metrics`):

- ``stroke_mm``: peak-to-peak of ``u`` along the principal direction;
- ``acceleration_g``: peak of ``|a . d|`` along the principal direction ``d``, in units of
  :data:`G_LEVEL`;
- ``working_angle_deg``: angle between the principal direction and the sifting surface (the
  ``direction_deg`` of the sifting metrics), in [0, 90];
- ``lateral_mm``: peak-to-peak of ``u`` along paper z (across the screen);
- ``rectilinearity``: minor/major axis ratio of the trajectory ellipse;
- ``speed_rpm``: ``W`` in revolutions per minute.

Across sensors, the spread of each figure is ``(max - min) / mean`` (NaN for a zero mean); the
range ``max - min`` in the figure's unit suits figures near zero (the working angle of a
``beta = 0`` machine).

The sensors are frame-fixed, so their axes turn with the frame; at the frame's amplitudes
(1e-4 rad) this changes the figures by about that fraction.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import minimize_scalar

from . import sifting
from .analysis import harmonic_amplitude
from .arrays import ComplexArray, FloatArray
from .axes import PAPER_TO_ROS
from .names import FIGURE_KEYS as FIGURE_KEYS  # re-exported: the monitors import it from here
from .spectrum import amplitude_spectrum

#: Acceleration of one g in the figures, m/s^2 (the paper's g; vendors quote g-levels with it).
G_LEVEL = 9.81
DEFAULT_WINDOW_S = 2.0
#: Shaft harmonics fitted and integrated: the fundamental and two more.
DEFAULT_HARMONICS = 3
#: Samples of the synthesised revolution: PCA exact for every fitted order, and the sampled
#: peak of a harmonic within 1 - cos(pi / 3600) = 4e-7 of the true one.
_CURVE_SAMPLES = 3600


@dataclasses.dataclass(frozen=True)
class PointFigures:
    """Operating figures of one sensor.

    Attributes
    ----------
    speed_rpm : float
        Shaft speed, rpm.
    stroke_mm, acceleration_g, working_angle_deg, lateral_mm, rectilinearity : float
        As the module docstring defines them; angle and rectilinearity are NaN for a sensor
        that does not move.
    displacement_harmonics : numpy.ndarray
        Complex ``D_k`` (harmonics, 3), m, paper axes: the displacement is
        ``Re(sum_k D_k exp(i k phi))`` with ``phi`` the shaft angle (when given) or ``W t`` from
        the window's first sample.
    revolutions : int
        Whole revolutions in the window.
    """

    speed_rpm: float
    stroke_mm: float
    acceleration_g: float
    working_angle_deg: float
    lateral_mm: float
    rectilinearity: float
    displacement_harmonics: ComplexArray
    revolutions: int

    def as_dict(self) -> dict[str, float | None]:
        """``{key: value}`` for :data:`FIGURE_KEYS`; undefined values are None (JSON null)."""
        return {key: _finite_or_none(getattr(self, key)) for key in FIGURE_KEYS}


@dataclasses.dataclass(frozen=True)
class MachineFigures:
    """Operating figures of all sensors of a machine at one speed.

    Attributes
    ----------
    speed_rpm : float
    sensors : dict of str to PointFigures
        In the order given.
    spread : dict of str to float
        ``(max - min) / mean`` over the sensors of each of :data:`FIGURE_KEYS` (dimensionless).
    range : dict of str to float
        ``max - min`` over the sensors, in each figure's unit.
    """

    speed_rpm: float
    sensors: dict[str, PointFigures]
    spread: dict[str, float]
    range: dict[str, float]

    def as_dict(self) -> dict[str, object]:
        """The JSON form: ``{"speed_rpm", "sensors": {name: {...}}, "spread": {...}}``."""
        return {"speed_rpm": self.speed_rpm,
                "sensors": {name: figures.as_dict() for name, figures in self.sensors.items()},
                "spread": {key: _finite_or_none(value) for key, value in self.spread.items()}}


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _check_rate(rate: float) -> float:
    if isinstance(rate, bool) or not isinstance(rate, (int, float, np.integer, np.floating)) \
            or not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"rate: must be a sampling rate > 0 Hz (got {rate!r})")
    return float(rate)


def _last_window(acceleration: ArrayLike, rate: float, window_s: float, name: str) -> FloatArray:
    samples = np.asarray(acceleration, dtype=float)
    if samples.ndim != 2 or samples.shape[1] != 3:
        raise ValueError(f"{name}: must have shape (n, 3), m/s^2 in sensor axes (got {samples.shape})")
    if not np.all(np.isfinite(samples)):
        raise ValueError(f"{name}: must be finite")
    if not (math.isfinite(window_s) and window_s > 0):
        raise ValueError(f"window_s: must be > 0 s (got {window_s!r})")
    count = round(window_s * rate)
    if samples.shape[0] < count or count < 8:
        raise ValueError(f"{name}: needs window_s = {window_s:g} s of samples, at least 8 ({count} at"
                         f" {rate:g} Hz; got {samples.shape[0]})")
    return samples[-count:]


def _residual(frequency_hz: float, windows: Sequence[FloatArray], rate: float, harmonics: int) -> float:
    """Squared residual of the least-squares fit of a constant and the first shaft orders at a
    frequency, summed over the axes of all windows: its minimum is the maximum-likelihood
    frequency in white noise (a periodogram peak is not, next to a large constant term)."""
    total = 0.0
    for window in windows:
        angle = 2 * np.pi * frequency_hz * np.arange(window.shape[0]) / rate
        orders = np.outer(angle, np.arange(1, harmonics + 1))
        design = np.column_stack([np.ones_like(angle), np.cos(orders), np.sin(orders)])
        coefficients, *_ = np.linalg.lstsq(design, window, rcond=None)
        total += float(np.sum((window - design @ coefficients) ** 2))
    return total


def shaft_speed(accelerations: Sequence[FloatArray] | FloatArray, rate: float, *,
                window_s: float = DEFAULT_WINDOW_S, harmonics: int = DEFAULT_HARMONICS) -> float:
    """Shaft speed from the fundamental of accelerometer signals.

    Parameters
    ----------
    accelerations : sequence of numpy.ndarray
        One (n_i, 3) array per sensor (or one array), m/s^2, uniformly sampled at ``rate``; the
        last ``window_s`` of each is used. The shaft frequency must be the largest peak of the
        acceleration spectrum (the machine runs, nothing else shakes it harder).
    rate : float
        Sampling rate, Hz.
    window_s : float
        Window, s; the frequency resolution before refinement is ``1 / window_s``.
    harmonics : int
        Shaft orders in the refining fit.

    Returns
    -------
    float
        rad/s.
    """
    rate = _check_rate(rate)
    arrays = [accelerations] if isinstance(accelerations, np.ndarray) and accelerations.ndim == 2 \
        else list(accelerations)
    if not arrays:
        raise ValueError("accelerations: need at least one sensor")
    windows = [_last_window(a, rate, window_s, "accelerations") for a in arrays]
    power = np.zeros(())  # takes the spectra's shape at the first sum
    for window in windows:
        spectrum = amplitude_spectrum(np.arange(window.shape[0]) / rate, window - window.mean(axis=0))
        power = power + np.sum(spectrum.amplitude ** 2, axis=1)
    # Below two revolutions per window a frequency is not resolved from the constant term.
    lowest = 2
    peak = lowest + int(np.argmax(power[lowest:]))
    resolution = spectrum.resolution_hz
    result = minimize_scalar(lambda f: _residual(f, windows, rate, harmonics), method="bounded",
                             bounds=((peak - 1) * resolution, (peak + 1) * resolution),
                             options={"xatol": 1e-7 * peak * resolution})
    return float(2 * np.pi * result.x)


def point_figures(acceleration: ArrayLike, rate: float, *, speed: float | None = None,
                  shaft_angle: ArrayLike | None = None,
                  window_s: float = DEFAULT_WINDOW_S, harmonics: int = DEFAULT_HARMONICS,
                  name: str = "acceleration") -> PointFigures:
    """Operating figures of one tri-axial accelerometer.

    Parameters
    ----------
    acceleration : array_like, shape (n, 3)
        Specific force, m/s^2, sensor axes ``(X, Y, Z) = (y, -z, -x)``, uniformly sampled.
    rate : float
        Sampling rate, Hz.
    speed : float, optional
        Shaft speed, rad/s, > 0; default :func:`shaft_speed` of this sensor.
    shaft_angle : array_like, shape (n,), optional
        Shaft angle at each sample, rad (the fits follow it, so the harmonics keep their phase
        and a slowly varying speed is followed); default ``speed * t``.
    window_s : float
        Length of the last window, s; it is cut to whole revolutions.
    harmonics : int
        Shaft orders fitted, >= 1.
    name : str
        Names the data in error messages.

    Returns
    -------
    PointFigures
    """
    rate = _check_rate(rate)
    if isinstance(harmonics, bool) or not isinstance(harmonics, (int, np.integer)) or harmonics < 1:
        raise ValueError(f"harmonics: must be an integer >= 1 (got {harmonics!r})")
    window = _last_window(acceleration, rate, window_s, name)
    count = window.shape[0]
    if shaft_angle is not None:
        angle = np.asarray(shaft_angle, dtype=float)
        if angle.shape != (np.shape(acceleration)[0],) or not np.all(np.isfinite(angle)):
            raise ValueError(f"shaft_angle: must be {np.shape(acceleration)[0]} finite angles in rad, one per"
                             f" sample of {name}")
        angle = angle[-count:]
        if speed is None:
            speed = (angle[-1] - angle[0]) * rate / (count - 1)
    elif speed is None:
        speed = shaft_speed(window, rate, window_s=window_s, harmonics=harmonics)
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed: must be a shaft speed > 0 rad/s (got {speed!r})")
    revolutions = math.floor(speed * count / (rate * 2 * np.pi) + 1e-9)
    if revolutions < 1:
        raise ValueError(f"window_s: {window_s:g} s holds less than one revolution at {speed:.6g} rad/s")
    whole = min(count, round(revolutions * 2 * np.pi * rate / speed))
    window = window[-whole:]
    angle = angle[-whole:] if shaft_angle is not None else speed * np.arange(whole) / rate
    if harmonics * speed >= np.pi * rate:
        raise ValueError(f"harmonics: order {harmonics} at {speed:.6g} rad/s is above the Nyquist frequency"
                         f" of {rate:g} Hz")
    acceleration_harmonics = np.empty((harmonics, 3), dtype=complex)
    for order in range(1, harmonics + 1):
        for axis in range(3):
            amplitude, phase = harmonic_amplitude(angle, window[:, axis], order)
            acceleration_harmonics[order - 1, axis] = amplitude * np.exp(1j * phase)
    # Sensor axes -> paper axes (row vectors: a_paper = PAPER_TO_ROS.T a_sensor).
    acceleration_harmonics = acceleration_harmonics @ PAPER_TO_ROS
    orders = np.arange(1, harmonics + 1)
    displacement_harmonics = -acceleration_harmonics / ((orders * speed) ** 2)[:, None]
    turn = np.exp(1j * np.outer(2 * np.pi * np.arange(_CURVE_SAMPLES) / _CURVE_SAMPLES, orders))
    displacement = np.real(turn @ displacement_harmonics)
    metrics = sifting.trajectory_metrics(displacement)
    along = np.real(turn @ acceleration_harmonics) @ np.nan_to_num(metrics.direction)
    return PointFigures(
        speed_rpm=float(speed * 60 / (2 * np.pi)),
        stroke_mm=1e3 * metrics.peak_to_peak_m,
        acceleration_g=float(np.abs(along).max() / G_LEVEL),
        working_angle_deg=metrics.direction_deg,
        lateral_mm=float(1e3 * np.ptp(displacement[:, 2])),
        rectilinearity=metrics.rectilinearity,
        displacement_harmonics=displacement_harmonics,
        revolutions=revolutions,
    )


def relative_spread(values: ArrayLike) -> float:
    """``(max - min) / mean`` of values (NaN if the mean is 0 or a value is NaN)."""
    values = np.asarray(values, dtype=float)
    mean = values.mean()
    return float((values.max() - values.min()) / mean) if mean != 0 else float("nan")


def machine_figures(accelerations: Mapping[str, FloatArray], rate: float, *, speed: float | None = None,
                    shaft_angles: Mapping[str, FloatArray] | None = None,
                    window_s: float = DEFAULT_WINDOW_S, harmonics: int = DEFAULT_HARMONICS) -> MachineFigures:
    """Operating figures of every sensor of a machine and their spread.

    Parameters
    ----------
    accelerations : mapping of str to array_like
        Sensor name -> its samples (n_i, 3), m/s^2, sensor axes, uniformly sampled at ``rate``
        (e.g. ``dict(zip(samples.names, np.moveaxis(samples.linear_acceleration, 1, 0)))`` of
        :func:`vibsep_core.sensors.read_trajectory`).
    rate : float
        Hz.
    speed : float, optional
        Shaft speed, rad/s; default the fundamental of all sensors together (:func:`shaft_speed`).
    shaft_angles : mapping of str to array_like, optional
        Shaft angle (n_i,) at each sensor's samples, rad; see :func:`point_figures`.
    window_s, harmonics
        As :func:`point_figures`.

    Returns
    -------
    MachineFigures
    """
    if not accelerations:
        raise ValueError("accelerations: need at least one sensor")
    rate = _check_rate(rate)
    if speed is None and shaft_angles is None:
        speed = shaft_speed([np.asarray(a, dtype=float) for a in accelerations.values()], rate,
                            window_s=window_s, harmonics=harmonics)
    points = {name: point_figures(samples, rate, speed=speed,
                                  shaft_angle=None if shaft_angles is None else shaft_angles[name],
                                  window_s=window_s, harmonics=harmonics, name=name)
              for name, samples in accelerations.items()}
    columns = {key: [getattr(figures, key) for figures in points.values()] for key in FIGURE_KEYS}
    speeds = [figures.speed_rpm for figures in points.values()]
    return MachineFigures(
        speed_rpm=float(np.mean(speeds)),
        sensors=points,
        spread={key: relative_spread(values) for key, values in columns.items()},
        range={key: float(np.ptp(values)) for key, values in columns.items()},
    )
