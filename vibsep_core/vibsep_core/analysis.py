"""Steady-state amplitudes, linearisation about static equilibrium and natural modes.

Amplitudes and phases are single-sided and referred to the shaft angle: a coordinate moving as
``A cos(phi_d + phase)`` has amplitude ``A`` and ``phase_rad = phase``.
"""

from __future__ import annotations

import dataclasses
from typing import TypedDict

import numpy as np
from numpy.typing import ArrayLike

from .arrays import ComplexArray, FloatArray
from .integrate import Trajectory
from .model import (
    FRAME_COORDINATES,
    N_DOF,
    check_variant,
    damping_matrix,
    generalized_forces,
    mass_matrix,
    static_equilibrium,
    stiffness_matrix,
)
from .params import Params
from .spectrum import amplitude_spectrum, dominant_frequency_hz as spectrum_peak_hz
from .steady import steady_window

_AVERAGING_ANGLES = 24  # shaft angles over which the linear model is averaged per revolution


def harmonic_amplitude(shaft_angle: ArrayLike, signal: ArrayLike, order: int = 1) -> tuple[float, float]:
    """Amplitude and phase of the ``order``-th shaft harmonic of ``signal`` by least squares.

    Parameters
    ----------
    shaft_angle : ndarray, shape (n,)
        ``phi_d`` in rad over whole revolutions.
    signal : ndarray, shape (n,)
    order : int
        Harmonic number (1 = shaft frequency).

    Returns
    -------
    amplitude : float
        In the unit of ``signal``.
    phase_rad : float
        ``signal ~ amplitude cos(order phi_d + phase_rad)``.
    """
    angle = np.asarray(shaft_angle, dtype=float)
    columns = [np.ones_like(angle)]
    for k in range(1, max(order, 2) + 1):
        columns += [np.cos(k * angle), np.sin(k * angle)]
    coefficients, *_ = np.linalg.lstsq(np.column_stack(columns), np.asarray(signal, dtype=float),
                                       rcond=None)
    cosine, sine = coefficients[2 * order - 1], coefficients[2 * order]
    return float(np.hypot(cosine, sine)), float(np.arctan2(-sine, cosine))


def steady_state(traj: Trajectory) -> dict[str, dict[str, float]]:
    """``{coordinate: {'amplitude', 'phase_rad'}}`` at the shaft frequency for the frame's six."""
    window = steady_window(traj)
    result = {}
    for index, name in enumerate(FRAME_COORDINATES):
        amplitude, phase = harmonic_amplitude(traj.q[window, 6], traj.q[window, index])
        result[name] = {"amplitude": amplitude, "phase_rad": phase}
    return result


def dominant_frequency_hz(traj: Trajectory) -> float:
    """Frequency (Hz) of the largest spectral peak of the translation that moves most."""
    window = steady_window(traj)
    translations = traj.q[window, :3]
    spectrum = amplitude_spectrum(traj.t[window], translations - translations.mean(axis=0))
    largest = int(np.argmax(np.ptp(translations, axis=0)))
    return float(np.atleast_1d(spectrum_peak_hz(spectrum))[largest])


@dataclasses.dataclass(frozen=True)
class LinearModel:
    """The frame's six coordinates linearised about static equilibrium, shafts at speed.

    ``mass``, ``damping``, ``stiffness`` (6, 6) and the unbalance force amplitude ``force``
    (6,) complex, in N and N m, such that the steady response at shaft speed ``speed`` is
    ``X`` with ``(K - speed^2 M + i speed C) X = F`` and ``q = Re(X exp(i phi_d))``.
    Shaft-angle dependent terms are averaged over one revolution.
    """

    mass: FloatArray
    damping: FloatArray
    stiffness: FloatArray
    force: ComplexArray
    speed: float

    def response(self) -> ComplexArray:
        """Complex amplitudes (6,) of the frame coordinates, m and rad."""
        dynamic = self.stiffness - self.speed**2 * self.mass + 1j * self.speed * self.damping
        return np.linalg.solve(dynamic, self.force)


def _revolution(params: Params, variant: str) -> list[tuple[float, FloatArray]]:
    """``(shaft angle, state at rest)`` at each of the averaging angles of one revolution, the
    frame at static equilibrium; ``params`` of the geared drive (both shafts at one angle)."""
    check_variant(variant)
    equilibrium = static_equilibrium(variant, params)
    states = []
    for angle in 2 * np.pi * np.arange(_AVERAGING_ANGLES) / _AVERAGING_ANGLES:
        at_rest = equilibrium.copy()
        at_rest[6] = angle
        states.append((float(angle), at_rest))
    return states


def _geared(params: Params) -> Params:
    return params if params.drive == "geared" else params.replace(drive="geared")


def _spinning(at_rest: FloatArray, speed: float) -> FloatArray:
    """``at_rest`` with the shafts turning at ``speed`` (rad/s), the frame still."""
    spinning = at_rest.copy()
    spinning[N_DOF + 6] = speed
    return spinning


def _mean_stiffness(revolution: list[tuple[float, FloatArray]], params: Params, variant: str) -> FloatArray:
    stiffness: FloatArray = np.mean([stiffness_matrix(variant, state, params)[:6, :6]
                                     for _, state in revolution], axis=0)
    return stiffness


def _force_harmonic(revolution: list[tuple[float, FloatArray]], params: Params, speed: float,
                    variant: str) -> ComplexArray:
    force = np.zeros(6, dtype=np.complex128)
    for angle, at_rest in revolution:
        # A constant shaft speed needs no shaft acceleration: the frame feels only these forces.
        force += generalized_forces(variant, _spinning(at_rest, speed), params)[:6] * np.exp(-1j * angle)
    result: ComplexArray = 2 * force / len(revolution)
    return result


def frame_stiffness(params: Params, variant: str = "exact") -> FloatArray:
    """The frame's stiffness (6, 6) of :func:`linearize`, alone (a fraction of its cost)."""
    geared = _geared(params)
    return _mean_stiffness(_revolution(geared, variant), geared, variant)


def unbalance_force(params: Params, speed: float, variant: str = "exact") -> ComplexArray:
    """The unbalance force amplitude (6,) complex of :func:`linearize` at shaft speed ``speed``
    (rad/s), alone (a small fraction of its cost), N and N m."""
    geared = _geared(params)
    return _force_harmonic(_revolution(geared, variant), geared, float(speed), variant)


def linearize(params: Params, speed: float | None = None, variant: str = "exact") -> LinearModel:
    """Linear model of the frame at shaft speed ``speed`` (rad/s, default ``params.omega``).

    Mass, damping and stiffness come from the generated equations at static equilibrium; the
    force is the first shaft harmonic of the generalised force on the frame with the frame held
    at equilibrium and the shafts turning at constant ``speed``. For the self-synchronised drive
    it is the frame with the shafts held at phase difference ``gear_phase_error``
    (:mod:`vibsep_core.synchronisation` finds the phase they lock into). Each is averaged over
    the shaft angles of one revolution.
    """
    params = _geared(params)
    speed = params.omega if speed is None else float(speed)
    revolution = _revolution(params, variant)
    mass = np.mean([mass_matrix(variant, state[:N_DOF], params)[:6, :6] for _, state in revolution], axis=0)
    damping = np.mean([damping_matrix(variant, _spinning(state, speed), params)[:6, :6]
                       for _, state in revolution], axis=0)
    return LinearModel(mass=mass, damping=damping,
                       stiffness=_mean_stiffness(revolution, params, variant),
                       force=_force_harmonic(revolution, params, speed, variant), speed=speed)


class Modes(TypedDict):
    """What :func:`modes` returns (a plain dict, as ``vibsep modes --json`` prints it)."""

    #: Natural frequencies, Hz, ascending (6).
    natural_frequencies_hz: list[float]
    #: Damping ratio of each mode (6), dimensionless.
    damping_ratios: list[float]
    #: One ``{coordinate: component}`` per mode, real, largest component 1.
    mode_shapes: list[dict[str, float]]


def modes(params: Params, variant: str = "exact") -> Modes:
    """Natural frequencies, damping ratios and mode shapes of the linearised frame.

    The frame (with the shafts at rest) about static equilibrium; from the complex eigenvalues
    ``lambda = -zeta w_n +- i w_n sqrt(1 - zeta^2)`` of the damped system.

    Returns
    -------
    Modes
        ``natural_frequencies_hz`` (6,) ascending, ``damping_ratios`` (6,), ``mode_shapes``:
        one ``{coordinate: component}`` per mode, real, largest component 1.
    """
    model = linearize(params, speed=0.0, variant=variant)
    inverse_mass = np.linalg.inv(model.mass)
    system = np.block([[np.zeros((6, 6)), np.eye(6)],
                       [-inverse_mass @ model.stiffness, -inverse_mass @ model.damping]])
    eigenvalues, eigenvectors = np.linalg.eig(system)
    upper = eigenvalues.imag > 0
    eigenvalues, shapes = eigenvalues[upper], eigenvectors[:6, upper]
    if eigenvalues.size != 6:
        raise ValueError("a frame mode is overdamped or unstable; the modal summary needs six oscillating modes")
    order = np.argsort(np.abs(eigenvalues))
    natural = np.abs(eigenvalues[order])
    mode_shapes = []
    for column in shapes[:, order].T:
        largest = column[np.argmax(np.abs(column))]
        real = (column / largest).real
        mode_shapes.append({name: float(value) for name, value in zip(FRAME_COORDINATES, real, strict=True)})
    return {
        "natural_frequencies_hz": (natural / (2 * np.pi)).tolist(),
        "damping_ratios": (-eigenvalues[order].real / natural).tolist(),
        "mode_shapes": mode_shapes,
    }
