"""Frequency response: steady amplitudes against shaft speed from the linearised model.

At each shaft speed ``W`` the frame's steady response is ``X`` with
``(K - W^2 M + i W C(W)) X = F(W)`` (:func:`vibsep_core.analysis.linearize`; the gyroscopic
damping and the unbalance force change with speed) and ``q = Re(X exp(i phi_d))``. A
sifting point's displacement phasor is ``U = J X`` with ``J`` the (3, 6) Jacobian of its
position (:func:`vibsep_core.model.body_points`) at static equilibrium; its trajectory over one
revolution is the ellipse ``Re(U exp(i phi))``, measured by
:func:`vibsep_core.sifting.trajectory_metrics` like a simulated trajectory.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from . import analysis, model, sifting
from .arrays import ComplexArray, FloatArray
from .params import Params

#: Samples of the synthesised trajectory over one revolution (whole period: PCA exact).
_ELLIPSE_SAMPLES = 32
#: Position step (m, rad) of the central-difference Jacobian of the sifting points.
_JACOBIAN_STEP = 1e-6


@dataclass(frozen=True)
class FrequencyResponse:
    """Steady response of the linearised frame over a range of shaft speeds.

    Attributes
    ----------
    speed_rad_s : numpy.ndarray
        Shaft speeds, shape (n,), rad/s, ascending.
    amplitudes : numpy.ndarray
        Complex amplitudes of the frame coordinates x, y, z (m) and psi, theta, phi (rad),
        shape (n, 6); ``q = Re(X exp(i phi_d))``.
    natural_frequencies_hz : numpy.ndarray
        Natural frequencies of the frame, shape (6,), Hz, ascending.
    local_points : numpy.ndarray
        Sifting points in frame coordinates, shape (n_points, 3), m.
    sifting_amplitude_m, sifting_direction_deg, sifting_rectilinearity : numpy.ndarray
        Per speed and point, shape (n, n_points): semi-major axis (m), direction angle (deg)
        and minor/major ratio of the trajectory ellipse (see :mod:`vibsep_core.sifting`).
    """

    speed_rad_s: FloatArray
    amplitudes: ComplexArray
    natural_frequencies_hz: FloatArray
    local_points: FloatArray
    sifting_amplitude_m: FloatArray
    sifting_direction_deg: FloatArray
    sifting_rectilinearity: FloatArray


def point_jacobian(params: Params, local_points: FloatArray, variant: str = "exact") -> FloatArray:
    """Jacobian of frame-fixed points' positions by the six frame coordinates at equilibrium.

    Returns
    -------
    numpy.ndarray
        Shape (n_points, 3, 6), m/m and m/rad.
    """
    equilibrium = model.static_equilibrium(variant, params.replace(drive="geared"))[:model.N_DOF]
    jacobian = np.empty((len(local_points), 3, 6))
    for column in range(6):
        step = np.zeros(model.N_DOF)
        step[column] = _JACOBIAN_STEP
        ahead = model.body_points(variant, equilibrium + step, local_points)
        behind = model.body_points(variant, equilibrium - step, local_points)
        jacobian[:, :, column] = (ahead - behind) / (2 * _JACOBIAN_STEP)
    return jacobian


def default_speeds(params: Params, natural_frequencies_hz: Sequence[float] | FloatArray,
                   count: int = 400) -> FloatArray:
    """Speeds (rad/s) from 0.2 of the lowest to 1.5 times the larger of the highest natural
    frequency and ``omega``, evenly spaced, with each natural frequency and ``omega`` included."""
    low = 0.2 * 2 * math.pi * min(natural_frequencies_hz)
    high = 1.5 * max(2 * math.pi * max(natural_frequencies_hz), params.omega)
    marks = [2 * math.pi * f for f in natural_frequencies_hz] + [params.omega]
    return np.unique(np.concatenate([np.linspace(low, high, count), marks]))


def frequency_response(params: Params, speeds_rad_s: ArrayLike | None = None, *, variant: str = "exact",
                       local_points: FloatArray | None = None) -> FrequencyResponse:
    """Steady amplitudes of the frame and the sifting points against shaft speed.

    Parameters
    ----------
    params : Params
    speeds_rad_s : array_like, optional
        Shaft speeds, rad/s, > 0; default :func:`default_speeds`.
    variant : {'exact', 'paper'}
    local_points : numpy.ndarray, optional
        Sifting points (n_points, 3), m; default :func:`vibsep_core.model.default_sifting_grid`.

    Returns
    -------
    FrequencyResponse
    """
    natural = np.asarray(analysis.modes(params, variant)["natural_frequencies_hz"])
    speeds = (default_speeds(params, natural) if speeds_rad_s is None
              else np.sort(np.asarray(speeds_rad_s, dtype=float).ravel()))
    if speeds.size == 0 or not np.all(np.isfinite(speeds)) or speeds[0] <= 0:
        raise ValueError("speeds_rad_s: must be finite shaft speeds > 0 rad/s")
    points = (model.default_sifting_grid(params) if local_points is None
              else np.asarray(local_points, dtype=float))
    jacobian = point_jacobian(params, points, variant)
    phases = np.exp(1j * 2 * np.pi * np.arange(_ELLIPSE_SAMPLES) / _ELLIPSE_SAMPLES)
    amplitudes = np.empty((speeds.size, 6), dtype=complex)
    shape = (speeds.size, len(points))
    sift_amplitude, sift_direction, sift_rect = np.empty(shape), np.empty(shape), np.empty(shape)
    for i, speed in enumerate(speeds):
        amplitudes[i] = analysis.linearize(params, speed=speed, variant=variant).response()
        for j, phasor in enumerate(jacobian @ amplitudes[i]):
            metrics = sifting.trajectory_metrics(np.real(np.outer(phases, phasor)))
            sift_amplitude[i, j] = metrics.amplitude_m
            sift_direction[i, j] = metrics.direction_deg
            sift_rect[i, j] = metrics.rectilinearity
    return FrequencyResponse(speed_rad_s=speeds, amplitudes=amplitudes,
                             natural_frequencies_hz=natural, local_points=points,
                             sifting_amplitude_m=sift_amplitude,
                             sifting_direction_deg=sift_direction,
                             sifting_rectilinearity=sift_rect)


def write_csv(response: FrequencyResponse, path: str | Path) -> None:
    """One row per speed: speed (rad/s, Hz), |X| and phase of each coordinate, sifting extremes."""
    names = model.FRAME_COORDINATES
    with Path(path).open("w", encoding="utf-8", newline="") as stream:
        writer = csv.writer(stream, lineterminator="\n")
        writer.writerow(["speed_rad_s", "frequency_hz"]
                        + [f"{n}_amplitude" for n in names] + [f"{n}_phase_rad" for n in names]
                        + ["sifting_amplitude_min_m", "sifting_amplitude_max_m",
                           "sifting_rectilinearity_max"])
        for i, speed in enumerate(response.speed_rad_s):
            writer.writerow([repr(float(v)) for v in (
                speed, speed / (2 * math.pi), *np.abs(response.amplitudes[i]),
                *np.angle(response.amplitudes[i]), response.sifting_amplitude_m[i].min(),
                response.sifting_amplitude_m[i].max(), np.nanmax(response.sifting_rectilinearity[i]))])
