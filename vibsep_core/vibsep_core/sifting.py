"""Trajectories of sifting-surface points and how equal, rectilinear and steady they are.

The paper's requirement (§1): every point of the sifting surface moves on an equal, rectilinear,
steady trajectory. This module measures that for any simulated run.

Conventions
-----------
Positions are in the paper's fixed frame ``Oxyz`` (metres), +x pointing down (gravity).
The sifting surface is the frame's local ``y``-``z`` plane at ``x = x_s``; at static
equilibrium the frame's axes coincide with the fixed axes, so the surface normal is the fixed
``x`` axis.

For one point with displacement samples ``u(t)`` over a steady window (whole shaft revolutions),
the trajectory ellipse comes from principal component analysis of ``u``: the eigenvalues
``l1 >= l2 >= l3`` of the covariance matrix of ``u`` and its eigenvectors. For a harmonic motion
``u(t) = a cos(W t) + b sin(W t)`` sampled uniformly over whole periods, ``sqrt(2 l1)`` and
``sqrt(2 l2)`` are exactly the ellipse's semi-major and semi-minor axes; this is what makes the
definitions below exact on the paper's steady motion.

- amplitude: ``sqrt(2 l1)`` (m), the semi-major axis, i.e. the single-sided amplitude along
  the principal direction;
- peak-to-peak: range of the displacement projected on the principal direction (m); ``2 A``
  for a pure harmonic, larger when harmonics or drift are present;
- rectilinearity: ``sqrt(l2 / l1)``, the minor/major axis ratio, 0 for a line, 1 for a circle;
- principal direction: unit eigenvector of ``l1``, oriented to point up (``-x``) or, if it
  lies in the surface, towards ``+y`` (then ``+z``);
- direction angle: angle between the principal direction and the sifting surface, degrees in
  [0, 90]: ``asin(-d_x)``. A frame translating along the excitation force of inclination
  ``beta`` gives ``beta``.

Across the points: amplitude spread ``(max - min) / mean`` of the amplitudes (dimensionless),
and direction spread, the largest angle between the principal axes of any two points (degrees,
[0, 90]); it sees differences in inclination and in azimuth alike and has no wrap-around.
Points that hardly move (amplitude below :data:`MIN_RESOLVED_AMPLITUDE_M`) have no defined
direction: their direction and rectilinearity are NaN and they are left out of the direction
spread.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import model, spectrum, steady
from .arrays import FloatArray
from .integrate import Trajectory

#: Samples per shaft revolution at which the trajectories are analysed. Resampled onto exactly
#: the whole revolutions of the steady window, the PCA covariance is exact for every shaft
#: harmonic below order 12 (discrete orthogonality); the paper case's harmonics above the
#: first are below 1e-3 of it. Fewer samples than the 1 kHz record: the frame kinematics are
#: evaluated once per sample.
SAMPLES_PER_REVOLUTION = 24

#: Amplitude (m) below which a trajectory is treated as standing still: its direction and
#: shape are round-off, not motion (a frame with ``y_d = 0`` moves by about 1e-18 m).
MIN_RESOLVED_AMPLITUDE_M = 1e-12


@dataclass(frozen=True)
class TrajectoryMetrics:
    """Shape of one point's trajectory over a steady window.

    Attributes
    ----------
    amplitude_m : float
        Semi-major axis of the trajectory ellipse, m.
    peak_to_peak_m : float
        Range of the displacement along the principal direction, m.
    minor_amplitude_m : float
        Semi-minor axis of the trajectory ellipse, m.
    rectilinearity : float
        Minor/major axis ratio in [0, 1]; NaN for a point that does not move.
    direction : numpy.ndarray
        Principal direction, unit vector, shape (3,), fixed frame; NaN for a point that does
        not move.
    direction_deg : float
        Angle between the principal direction and the sifting surface, degrees in [0, 90];
        NaN for a point that does not move.
    """

    amplitude_m: float
    peak_to_peak_m: float
    minor_amplitude_m: float
    rectilinearity: float
    direction: FloatArray
    direction_deg: float


def _oriented(direction: FloatArray) -> FloatArray:
    """Flip a principal axis so that it points up (-x), else +y, else +z."""
    for component, sign in ((0, -1.0), (1, 1.0), (2, 1.0)):
        if abs(direction[component]) > 1e-12:
            return direction if sign * direction[component] > 0 else -direction
    return direction


def trajectory_metrics(displacement: FloatArray) -> TrajectoryMetrics:
    """Principal-component description of one point's trajectory.

    Parameters
    ----------
    displacement : numpy.ndarray
        Positions (or displacements; the mean is removed) of one point, shape (n, 3), m, fixed
        frame, sampled uniformly over whole periods of the motion, n >= 3.

    Returns
    -------
    TrajectoryMetrics
        Amplitude, peak-to-peak, rectilinearity and direction as the module docstring defines.
    """
    samples = np.asarray(displacement, dtype=float)
    if samples.ndim != 2 or samples.shape[1] != 3 or samples.shape[0] < 3:
        raise ValueError(f"displacement: must have shape (n >= 3, 3) (got {samples.shape})")
    if not np.all(np.isfinite(samples)):
        raise ValueError("displacement: must be finite")
    centred = samples - samples.mean(axis=0)
    covariance = centred.T @ centred / samples.shape[0]
    eigenvalues, eigenvectors = np.linalg.eigh(covariance)  # ascending
    major, minor = np.sqrt(2.0 * np.clip(eigenvalues[[2, 1]], 0.0, None))
    axis = eigenvectors[:, 2]
    projection = centred @ axis
    peak_to_peak = float(projection.max() - projection.min())
    if major < MIN_RESOLVED_AMPLITUDE_M:
        nan = float("nan")
        return TrajectoryMetrics(float(major), peak_to_peak, float(minor), nan,
                                 np.full(3, nan), nan)
    direction = _oriented(axis)
    direction_deg = float(np.degrees(np.arcsin(np.clip(-direction[0], -1.0, 1.0))))
    return TrajectoryMetrics(
        amplitude_m=float(major),
        peak_to_peak_m=peak_to_peak,
        minor_amplitude_m=float(minor),
        rectilinearity=float(minor / major),
        direction=direction,
        direction_deg=direction_deg,
    )


def uniformity(metrics: list[TrajectoryMetrics]) -> dict[str, float]:
    """How equal the trajectories of several points are.

    Parameters
    ----------
    metrics : list of TrajectoryMetrics
        One entry per sifting point, at least one.

    Returns
    -------
    dict
        ``amplitude_spread``: ``(max - min) / mean`` of the amplitudes (dimensionless; NaN if
        nothing moves); ``direction_spread_deg``: largest angle between the principal axes of
        any two moving points, degrees in [0, 90] (0 for fewer than two moving points, NaN if
        none moves).
    """
    if not metrics:
        raise ValueError("metrics: need at least one sifting point")
    amplitudes = np.array([m.amplitude_m for m in metrics])
    mean_amplitude = amplitudes.mean()
    amplitude_spread = (float((amplitudes.max() - amplitudes.min()) / mean_amplitude)
                        if mean_amplitude >= MIN_RESOLVED_AMPLITUDE_M else float("nan"))
    directions = np.array([m.direction for m in metrics if np.isfinite(m.direction_deg)])
    if len(directions) == 0:
        direction_spread = float("nan")
    else:
        # atan2(|a x b|, |a . b|) keeps full precision for nearly parallel axes (arccos does not).
        sines = np.linalg.norm(np.cross(directions[:, None, :], directions[None, :, :]), axis=-1)
        cosines = np.abs(directions @ directions.T)
        direction_spread = float(np.degrees(np.arctan2(sines, cosines).max()))
    return {"amplitude_spread": amplitude_spread, "direction_spread_deg": direction_spread}


@dataclass(frozen=True)
class SiftingAnalysis:
    """Trajectories and metrics of the sifting-surface points over a run's steady window.

    Attributes
    ----------
    local_points : numpy.ndarray
        Points in frame coordinates, shape (n_points, 3), m.
    t : numpy.ndarray
        Times, shape (n_t,), s: :data:`SAMPLES_PER_REVOLUTION` per revolution over the whole
        revolutions of the steady window.
    positions : numpy.ndarray
        Positions of the points in the fixed frame, shape (n_t, n_points, 3), m.
    points : list of TrajectoryMetrics
        One per point, in the order of ``local_points``.
    uniformity : dict
        :func:`uniformity` of ``points``.
    """

    local_points: FloatArray
    t: FloatArray
    positions: FloatArray
    points: list[TrajectoryMetrics]
    uniformity: dict[str, float]


def analyse(trajectory: Trajectory, local_points: FloatArray | None = None,
            x_s: float | None = None) -> SiftingAnalysis:
    """Measure the sifting-surface trajectories of a simulated run.

    Parameters
    ----------
    trajectory : vibsep_core.integrate.Trajectory
        A run long enough for :func:`vibsep_core.steady.steady_window`.
    local_points : numpy.ndarray, optional
        Points in frame coordinates, shape (n_points, 3), m; default
        :func:`vibsep_core.model.default_sifting_grid` in the plane ``x = x_s``.
    x_s : float, optional
        Plane of the default grid, m (default ``x_1``); ignored with ``local_points``.

    Returns
    -------
    SiftingAnalysis
    """
    if local_points is None:
        local_points = model.default_sifting_grid(trajectory.params, x_s)
    local_points = np.asarray(local_points, dtype=float)
    if local_points.ndim != 2 or local_points.shape[1] != 3 or len(local_points) == 0:
        raise ValueError(f"local_points: must have shape (n >= 1, 3) (got {local_points.shape})")
    window = steady.steady_window(trajectory)
    times, coordinates = spectrum.whole_revolution_samples(
        trajectory.t[window], trajectory.q[window, 6], trajectory.q[window],
        SAMPLES_PER_REVOLUTION)
    positions = model.body_points(trajectory.variant, coordinates, local_points)
    metrics = [trajectory_metrics(positions[:, i]) for i in range(len(local_points))]
    return SiftingAnalysis(local_points=local_points, t=times, positions=positions,
                           points=metrics, uniformity=uniformity(metrics))


def _finite_or_none(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def json_fields(result: SiftingAnalysis) -> dict[str, object]:
    """The ``sifting_points`` and ``sifting_uniformity`` fields of ``vibsep simulate --json``.

    Undefined values (a point that does not move) are ``None`` (JSON ``null``).
    """
    return {
        "sifting_points": [
            {"local_position_m": [float(c) for c in position],
             "amplitude_m": m.amplitude_m,
             "peak_to_peak_m": m.peak_to_peak_m,
             "direction_deg": _finite_or_none(m.direction_deg),
             "rectilinearity": _finite_or_none(m.rectilinearity)}
            for position, m in zip(result.local_points, result.points, strict=True)],
        "sifting_uniformity": {key: _finite_or_none(value)
                               for key, value in result.uniformity.items()},
    }


def summary_row(result: SiftingAnalysis) -> dict[str, float]:
    """Flat sifting-surface columns for a sweep table (NaN where undefined).

    ``sifting_amplitude_mean_m`` (m), ``sifting_amplitude_spread`` (-),
    ``sifting_direction_mean_deg`` and ``sifting_direction_spread_deg`` (deg),
    ``sifting_rectilinearity_max`` (-, the least rectilinear point).
    """
    directions = np.array([m.direction_deg for m in result.points])
    rectilinearity = np.array([m.rectilinearity for m in result.points])
    moving = np.isfinite(directions)
    return {
        "sifting_amplitude_mean_m": float(np.mean([m.amplitude_m for m in result.points])),
        "sifting_amplitude_spread": result.uniformity["amplitude_spread"],
        "sifting_direction_mean_deg": float(directions[moving].mean()) if moving.any() else np.nan,
        "sifting_direction_spread_deg": result.uniformity["direction_spread_deg"],
        "sifting_rectilinearity_max": float(rectilinearity[moving].max()) if moving.any() else np.nan,
    }
