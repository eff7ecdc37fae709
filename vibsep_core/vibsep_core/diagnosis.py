"""Which spring is weakening, which exciter is off: model-based diagnosis from accelerometers.

From the tri-axial accelerometers at the four spring supports (:mod:`vibsep_core.sensors` axes,
``(X, Y, Z) = (y, -z, -x)`` of the paper frame) over at least 20 s of steady running, estimate
the fault parameters of the model against a nominal machine (:class:`vibsep_core.params.Params`):
``spring_stiffness_factors`` (4) and ``unbalance_factors`` (2), each with a standard deviation,
and say in words what is wrong.

Method
------
1. **Speed and phase reference.** With the shaft angle ``phi_d`` at each sample (from
   ``shafts/joint_states``) the speed is the slope of the angle; without it the speed is the
   signals' fundamental (:func:`vibsep_core.figures.shaft_speed`) and ``phi_d = W t``. The run is
   steady if the speed of each quarter of the window is within ``max_speed_change`` of the mean
   and the size of its first harmonic within ``max_amplitude_change`` (a run-up in the window).
2. **First shaft harmonic** of the 12 axes by least squares over whole revolutions (a constant
   and the first :data:`FITTED_ORDERS` orders): complex amplitudes ``A`` with
   ``a(t) = Re(A exp(i phi_d))``. The constant absorbs gravity and sensor bias, so neither
   enters. The fit's residual gives each axis's noise standard deviation ``s`` and the
   amplitude's ``s sqrt(2 / n)`` per real component.
3. **Linear model with fault parameters.** At the measured speed ``W`` the frame's response is
   ``X = (K(f) - W^2 M + i W C)^-1 (u_1 F_1 + u_2 F_2)`` (:func:`vibsep_core.analysis.linearize`),
   with ``K(f) = K_0 + sum_i f_i K_i`` affine in the spring factors and the force linear in the
   unbalance factors (each shaft's eccentricity multiplies its force). The sensors read
   ``A = P (-W^2 J X + X_rot x g_vec)``: the point acceleration (``J``, the (3, 6) Jacobian of
   the sensor point, :func:`vibsep_core.frf.point_jacobian`), plus gravity seen through the
   frame's tilt, mapped to sensor axes by ``P`` (:data:`vibsep_core.axes.PAPER_TO_ROS`). Without
   a shaft angle an overall phase ``exp(i alpha)`` is a nuisance parameter.
4. **Weighted least squares** (:func:`scipy.optimize.least_squares`, trust-region reflective,
   analytic Jacobian, factors bounded to [0, 3]): residuals ``(A_meas - A_model) / sigma`` with
   ``sigma^2 = (s^2 2/n) + (MODEL_ERROR |A|)^2`` (the linear model's own error against the
   nonlinear twin, measured in the tests, is an error floor). The basis (``K_i``, ``F_j``, ``M``,
   ``C``) is rebuilt once at the estimate so that what is only nearly affine (the static
   equilibrium, the unbalance's own inertia) is taken where the machine is.
5. **Uncertainty**: covariance ``(J^T J)^-1`` of the weighted problem, scaled by the reduced
   chi-square when that exceeds 1. A factor whose standard deviation exceeds
   ``max_observable_std`` is reported as not observable rather than as a number to act on.
6. **Does the model explain the data?** The reduced chi-square of the fit against the error
   model of step 4 is about 1 (at most) when the data are the fault model's plus noise. Above
   ``Thresholds.max_chi_square`` (4: a residual twice the error model's; the chance that noise
   alone gets there with 17 degrees of freedom is below 1e-5) something outside the fault model
   changed the machine (material on the deck, a wrong nominal mass, a loose bolt): the diagnosis
   says "the model does not explain these data" with the residual, and no factor is reported
   as observable (a least-squares compromise between faults that are not there is no finding).

Static tilt is not used: a sensor's bias (default +/-0.05 m/s^2) is 5 mrad of tilt, far more
than a weak spring tilts the frame. Higher harmonics are not used: the model's first harmonic
carries the faults; the second is a small nonlinear effect the linear model does not predict.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import OptimizeResult, least_squares

from . import analysis, frf, sensors
from .arrays import BoolArray, ComplexArray, FloatArray
from .axes import PAPER_TO_ROS
from .figures import shaft_speed
from .model import N_DOF, body_points, static_equilibrium
from .names import CORNER_LABELS
from .params import Params

#: Shortest steady window a diagnosis accepts, s.
MIN_WINDOW_S = 20.0
#: Shaft orders in the harmonic fit (the higher ones only keep the first clean).
FITTED_ORDERS = 3
#: Relative error of the linear model's sensor amplitudes against the nonlinear twin (measured
#: at most 4e-5 of the largest amplitude in tests/core/test_diagnosis.py), used as a floor.
MODEL_ERROR = 5e-5
#: Largest change of the vibration's first harmonic between quarters of a steady window, of the
#: quarters' mean: noise leaves ~0.2 %, a spring at 0.6 of nominal changes it by ~0.8 %, an exciter
#: at 0.8 or 10 % of the frame's mass on the deck by ~10 %, a run-up inside the window by tens of %.
MAX_AMPLITUDE_CHANGE = 0.05
#: Quarters of the window whose mean speeds are compared for the steady-speed check.
_SPEED_SEGMENTS = 4
#: Segments whose first-harmonic phases refine the speed when no shaft angle is given.
_PHASE_SEGMENTS = 16
#: Factor change of the central differences that build the affine basis (exact for affine terms).
_BASIS_STEP = 0.1
_FACTOR_BOUNDS = (0.0, 3.0)
#: Material mass change (fraction of the frame's ``M``) of the one-sided difference of its basis
#: (the mass matrix is affine in it; the static sag nearly so).
_MATERIAL_STEP = 0.1
#: Largest material mass the fit tries, in frame masses ``M`` above the nominal's.
_MATERIAL_BOUND = 3.0
#: Drop of the fit's chi-square (not reduced) that the material mass must bring to be a finding:
#: 25 = a 5 sigma improvement for one more parameter (chance of it from noise alone 6e-7).
MATERIAL_SIGNIFICANCE = 25.0
NO_FAULT = "no fault found"
#: How the finding of a fit the model does not explain begins.
UNEXPLAINED = "the model does not explain these data"
#: How the finding of material on the deck begins.
OVERLOAD = "overload"
#: How the finding begins when material and the exciters' unbalance explain the data alike.
AMBIGUOUS = "these data cannot tell material on the deck from the exciters' unbalance"


class DiagnosisError(ValueError):
    """Data a diagnosis cannot use: too short, not at steady speed, or malformed."""


@dataclasses.dataclass(frozen=True)
class Thresholds:
    """When an estimate becomes a finding.

    Attributes
    ----------
    spring_tolerance : float
        A spring factor further than this from 1 is reported (dimensionless).
    unbalance_tolerance : float
        An unbalance factor further than this from 1 is reported.
    max_observable_std : float
        A factor with a larger standard deviation is reported as not observable.
    max_chi_square : float
        A fit with a larger reduced chi-square (against the error model: the harmonics' noise
        and :data:`MODEL_ERROR`) does not explain the data (dimensionless).
    material_tolerance : float
        A material mass further than this fraction of the frame's mass ``M`` from the nominal's
        is reported (overload).
    """

    spring_tolerance: float = 0.1
    unbalance_tolerance: float = 0.05
    max_observable_std: float = 0.1
    max_chi_square: float = 4.0
    material_tolerance: float = 0.02


@dataclasses.dataclass(frozen=True)
class Harmonics:
    """First shaft harmonic of every sensor axis over a window of whole revolutions.

    Attributes
    ----------
    amplitudes : numpy.ndarray
        Complex, shape (n_sensors, 3), m/s^2, sensor axes: ``a = Re(A exp(i phi_d))``.
    amplitude_std : numpy.ndarray
        Shape (n_sensors, 3), m/s^2: standard deviation of the real (and of the imaginary) part.
    speed_rad_s, speed_std : float
        Mean shaft speed over the window and its standard deviation, rad/s.
    samples : int
        Samples in the fitted window.
    phase_referenced : bool
        True if the phases refer to the shaft angle, False if to the window's first sample.
    """

    amplitudes: ComplexArray
    amplitude_std: FloatArray
    speed_rad_s: float
    speed_std: float
    samples: int
    phase_referenced: bool


@dataclasses.dataclass(frozen=True)
class Diagnosis:
    """Estimated faults of a machine, their uncertainty and what they mean.

    Attributes
    ----------
    spring_stiffness_factors, spring_stiffness_factors_std : numpy.ndarray
        Shape (4,), corner order: stiffness of each leaf spring relative to nominal, and its
        standard deviation.
    unbalance_factors, unbalance_factors_std : numpy.ndarray
        Shape (2,): each shaft's unbalance relative to nominal, and its standard deviation.
    material_mass_kg, material_mass_kg_std : float
        Material on the deck at the nominal's ``material_position``, kg, and its standard
        deviation: the estimate of the fit with the material free (also when it is no finding).
    material_found : bool
        Whether the material mass improves the fit significantly (:data:`MATERIAL_SIGNIFICANCE`):
        the factors are then those of the fit with it, otherwise of the fit without it.
    material_unbalance_correlation : float
        Multiple correlation (0..1) of the material mass with the two unbalance factors in the
        fit with the material free: near 1 the data cannot tell material from unbalance.
    phase_difference_rad, phase_difference_std : float
        Phase of shaft 2 behind shaft 1, rad, wrapped to (-pi, pi]: estimated for the
        self-synchronised drive (with its std), the nominal ``gear_phase_error`` (std 0) geared.
    speed_rad_s, speed_std : float
        Shaft speed and its standard deviation, rad/s.
    residual : float
        ``||A_meas - A_model|| / ||A_meas||`` over the 12 axes (dimensionless).
    chi_square : float
        Reduced chi-square of the fit against the error model (dimensionless; about 1 or below
        when the model explains the data).
    explained : bool
        Whether ``chi_square`` is within ``Thresholds.max_chi_square``; if not, the factors are
        the fit's best compromise, not findings.
    observable : numpy.ndarray
        Shape (6,) bool: springs 1-4, shafts 1-2 with a standard deviation below the threshold
        (all False when the data are not explained).
    findings : tuple of str
        One sentence per finding, or :data:`NO_FAULT`.
    """

    spring_stiffness_factors: FloatArray
    spring_stiffness_factors_std: FloatArray
    unbalance_factors: FloatArray
    unbalance_factors_std: FloatArray
    material_mass_kg: float
    material_mass_kg_std: float
    material_found: bool
    material_unbalance_correlation: float
    phase_difference_rad: float
    phase_difference_std: float
    speed_rad_s: float
    speed_std: float
    residual: float
    chi_square: float
    explained: bool
    observable: BoolArray
    findings: tuple[str, ...]

    def as_dict(self) -> dict[str, object]:
        """The JSON form of ``vibsep diagnose --json`` (keys exactly as documented)."""
        return {
            "spring_stiffness_factors": self.spring_stiffness_factors.tolist(),
            "spring_stiffness_factors_std": self.spring_stiffness_factors_std.tolist(),
            "unbalance_factors": self.unbalance_factors.tolist(),
            "unbalance_factors_std": self.unbalance_factors_std.tolist(),
            "material_mass_kg": self.material_mass_kg,
            "material_mass_kg_std": self.material_mass_kg_std,
            "material_unbalance_correlation": self.material_unbalance_correlation,
            "phase_difference_rad": self.phase_difference_rad,
            "speed_rad_s": self.speed_rad_s,
            "residual": self.residual,
            "chi_square": self.chi_square,
            "explained": self.explained,
            "findings": list(self.findings),
        }


def _check_inputs(acceleration: ArrayLike, rate: float,
                  shaft_angle: ArrayLike | None) -> tuple[FloatArray, float, FloatArray | None]:
    samples = np.asarray(acceleration, dtype=float)
    if samples.ndim != 3 or samples.shape[2] != 3 or samples.shape[1] < 1:
        raise DiagnosisError(f"acceleration: must have shape (n, n_sensors, 3), m/s^2 (got {samples.shape})")
    if not np.all(np.isfinite(samples)):
        raise DiagnosisError("acceleration: must be finite")
    if isinstance(rate, bool) or not isinstance(rate, (int, float, np.integer, np.floating)) \
            or not (math.isfinite(rate) and rate > 0):
        raise DiagnosisError(f"rate: must be a sampling rate > 0 Hz (got {rate!r})")
    angle = None
    if shaft_angle is not None:
        angle = np.asarray(shaft_angle, dtype=float)
        if angle.shape != (samples.shape[0],) or not np.all(np.isfinite(angle)):
            raise DiagnosisError(f"shaft_angle: must be {samples.shape[0]} finite angles in rad, one per sample")
    return samples, float(rate), angle


def _check_steady(segment_speeds: FloatArray, max_change: float) -> None:
    mean = float(np.mean(segment_speeds))
    if not mean > 0:
        raise DiagnosisError(f"not at steady speed: the shafts do not turn (mean speed {mean:.4g} rad/s)")
    change = float(np.max(np.abs(segment_speeds - mean)) / mean)
    if change > max_change:
        raise DiagnosisError(f"not at steady speed: the speed changes by {100 * change:.2g} % over the window"
                             f" (quarters at {', '.join(f'{s:.4g}' for s in segment_speeds)} rad/s; at most"
                             f" {100 * max_change:.2g} %)")


def _check_steady_vibration(design: FloatArray, flat: FloatArray, max_change: float) -> None:
    """Raise unless the first harmonic's size (RSS over the axes) of each quarter of the window
    is within ``max_change`` of the quarters' mean.

    A run-up, a coast-down or a change of the machine inside the window is not steady running,
    even when the speed check lets it through: the phase of the signals cannot follow a run-up
    (its quarters' speeds come out steady) and a fit over it reads as weaker exciters.
    """
    sizes = []
    for quarter in np.array_split(np.arange(flat.shape[0]), _SPEED_SEGMENTS):
        coefficients, *_ = np.linalg.lstsq(design[quarter], flat[quarter], rcond=None)
        sizes.append(math.hypot(np.linalg.norm(coefficients[1]), np.linalg.norm(coefficients[1 + FITTED_ORDERS])))
    quarters = np.array(sizes)
    mean = float(np.mean(quarters))
    change = float(np.max(np.abs(quarters - mean)) / mean) if mean > 0 else math.inf
    if change > max_change:
        raise DiagnosisError(f"not at steady running: the vibration at the shaft speed changes by {100 * change:.2g} %"
                             f" over the window (quarters at {', '.join(f'{q:.4g}' for q in quarters)} m/s^2; at"
                             f" most {100 * max_change:.2g} %): a run-up, a coast-down or a change of the machine")


def _speed_from_signals(samples: FloatArray, rate: float) -> tuple[float, float, FloatArray]:
    """Shaft speed (rad/s), its std and the quarters' speeds from the signals alone.

    A coarse speed from the fundamental of the last 2 s (:func:`vibsep_core.figures.shaft_speed`),
    refined by the drift of the first harmonic's phase across :data:`_PHASE_SEGMENTS` segments:
    at a speed off by ``dW`` the phase of every axis grows as ``dW t``. Cheaper than refining
    the fundamental over the whole window, and as exact.
    """
    per_sensor = list(np.moveaxis(samples, 1, 0))
    speed = shaft_speed(per_sensor, rate)
    flat = samples.reshape(samples.shape[0], -1)
    times = np.arange(flat.shape[0]) / rate
    segments = np.array_split(np.arange(flat.shape[0]), _PHASE_SEGMENTS)
    centres = np.array([times[s].mean() for s in segments])
    for _ in range(2):
        segment_phasors = []
        for segment in segments:
            angle = speed * times[segment]
            design = np.column_stack([np.ones_like(angle), np.cos(angle), np.sin(angle)])
            coefficients, *_ = np.linalg.lstsq(design, flat[segment], rcond=None)
            segment_phasors.append(coefficients[1] - 1j * coefficients[2])
        phasors = np.array(segment_phasors)
        # Each segment's phase against the mean phasor, weighted by the axes' amplitudes.
        phases = np.unwrap(np.angle(phasors @ np.conj(phasors.mean(axis=0))))
        drift, offset = np.polyfit(centres, phases, 1)
        speed += drift
    per_quarter = np.array_split(np.arange(_PHASE_SEGMENTS), _SPEED_SEGMENTS)
    quarter_speeds = np.array([speed + np.polyfit(centres[q], phases[q], 1)[0] - drift for q in per_quarter])
    scatter = np.std(phases - (drift * centres + offset))
    speed_std = float(scatter / (np.std(centres) * math.sqrt(_PHASE_SEGMENTS)))
    return float(speed), speed_std, quarter_speeds


def first_harmonics(acceleration: ArrayLike, rate: float, *, shaft_angle: ArrayLike | None = None,
                    window_s: float = MIN_WINDOW_S, min_window_s: float = MIN_WINDOW_S,
                    max_speed_change: float = 0.01,
                    max_amplitude_change: float = MAX_AMPLITUDE_CHANGE) -> Harmonics:
    """First shaft harmonic of each accelerometer axis over the last ``window_s`` of data.

    Parameters
    ----------
    acceleration : array_like, shape (n, n_sensors, 3)
        Specific force, m/s^2, sensor axes, uniformly sampled at ``rate``.
    rate : float
        Hz.
    shaft_angle : array_like, shape (n,), optional
        ``phi_d`` at each sample, rad (unwrapped or not). Without it the speed comes from the
        signals and the phase from the window's first sample.
    window_s : float
        Length of the last window, s; cut to whole revolutions.
    min_window_s : float
        Shortest window accepted, s.
    max_speed_change : float
        Largest relative deviation of a quarter-window's mean speed from the window's mean.
    max_amplitude_change : float
        Largest relative deviation of a quarter-window's first-harmonic size (RSS over every
        axis) from the quarters' mean.

    Returns
    -------
    Harmonics

    Raises
    ------
    DiagnosisError
        Data too short ("too short: ..."), not at steady speed ("not at steady speed: ...") or
        malformed.
    """
    samples, rate, angle = _check_inputs(acceleration, rate, shaft_angle)
    if not (math.isfinite(window_s) and window_s >= min_window_s):
        raise DiagnosisError(f"window_s: must be >= {min_window_s:g} s of steady running (got {window_s!r})")
    count = round(window_s * rate)
    available = samples.shape[0] / rate
    if samples.shape[0] < count:
        raise DiagnosisError(f"too short: {available:.3g} s of sensor data, needs {window_s:g} s of steady running")
    samples = samples[-count:]
    segments = np.array_split(np.arange(count), _SPEED_SEGMENTS)
    if angle is not None:
        angle = np.unwrap(angle[-count:])
        times = np.arange(count) / rate
        segment_speeds = np.array([np.polyfit(times[s], angle[s], 1)[0] for s in segments])
        _check_steady(np.abs(segment_speeds), max_speed_change)
        slope, offset = np.polyfit(times, angle, 1)
        # phi_d turns negative for a reversed motor: the harmonic is then at -phi_d's frequency.
        speed = abs(float(slope))
        speed_std = float(np.std(angle - (slope * times + offset)) * math.sqrt(12 / count) * rate / count)
    else:
        speed, speed_std, segment_speeds = _speed_from_signals(samples, rate)
        _check_steady(segment_speeds, max_speed_change)
        angle = speed * np.arange(count, dtype=np.float64) / rate
    if FITTED_ORDERS * speed >= math.pi * rate:
        raise DiagnosisError(f"rate: {rate:g} Hz is too low for order {FITTED_ORDERS} at {speed:.4g} rad/s")
    turns = abs(angle - angle[-1]) / (2 * math.pi)
    first = int(np.searchsorted(-turns, -math.floor(turns[0])))  # whole revolutions ending at the last sample
    angle, samples = angle[first:], samples[first:]
    orders = np.outer(angle, np.arange(1, FITTED_ORDERS + 1))
    design = np.column_stack([np.ones_like(angle), np.cos(orders), np.sin(orders)])
    flat = samples.reshape(samples.shape[0], -1)
    _check_steady_vibration(design, flat, max_amplitude_change)
    coefficients, *_ = np.linalg.lstsq(design, flat, rcond=None)
    noise = np.std(flat - design @ coefficients, axis=0) * math.sqrt(flat.shape[0] / (flat.shape[0] - design.shape[1]))
    # a = c cos(phi) + s sin(phi) = Re((c - i s) exp(i phi)).
    amplitudes = coefficients[1] - 1j * coefficients[1 + FITTED_ORDERS]
    return Harmonics(amplitudes=amplitudes.reshape(samples.shape[1], 3),
                     amplitude_std=(noise * math.sqrt(2 / flat.shape[0])).reshape(samples.shape[1], 3),
                     speed_rad_s=speed, speed_std=speed_std, samples=flat.shape[0],
                     phase_referenced=shaft_angle is not None)


#: Model parameters of the fit, in order: the four spring factors, the two unbalance factors,
#: the material mass on the deck (kg) and the phase between the exciters (rad).
PARAMETER_NAMES = ("spring_1", "spring_2", "spring_3", "spring_4", "unbalance_1", "unbalance_2",
                   "material_mass", "phase_difference")
_MATERIAL, _DELTA = 6, 7


@dataclasses.dataclass(frozen=True)
class FaultModel:
    """The linear model's sensor amplitudes as a function of the fault parameters at one speed.

    ``A(f, u, m, delta) = B (K_0 + sum_i f_i K_i + (m - m_0) D_m - W^2 M + i W C)^-1
    (u_1 F_1 + u_2 F_2 exp(-i (delta - delta_0)))``, flattened to the sensor axes (n_sensors * 3,):
    spring factors ``f``, unbalance factors ``u``, the material mass ``m`` (kg) on the deck at its
    position and the phase ``delta`` (rad) of shaft 2 behind shaft 1.

    Attributes
    ----------
    constant_stiffness : numpy.ndarray
        ``K_0`` (6, 6): the stiffness that does not scale with the leaf-spring factors.
    spring_stiffness : numpy.ndarray
        ``K_i`` (4, 6, 6): each leaf spring's stiffness at factor 1.
    dynamic_rest : numpy.ndarray
        ``-W^2 M + i W C`` (6, 6), complex, at the material mass ``m_0``.
    shaft_forces : numpy.ndarray
        ``F_j`` (2, 6) complex: each shaft's force at unbalance factor 1, N and N m, at
        ``delta_0``.
    readout : numpy.ndarray
        ``B`` (n_sensors * 3, 6) complex: sensor-axis accelerations per frame amplitude.
    material_dynamic : numpy.ndarray
        ``D_m`` (6, 6) complex: the dynamic stiffness per kg of material at its position
        (``dK/dm - W^2 dM/dm + i W dC/dm``).
    material_mass : float
        ``m_0``, kg: the material mass where the model is linearised.
    phase_difference : float
        ``delta_0``, rad: the exciters' phase difference of ``F_2``.
    """

    constant_stiffness: FloatArray
    spring_stiffness: FloatArray
    dynamic_rest: ComplexArray
    shaft_forces: ComplexArray
    readout: ComplexArray
    material_dynamic: ComplexArray
    material_mass: float
    phase_difference: float

    def _full(self, parameters: ArrayLike) -> FloatArray:
        """The eight parameters; six or seven given take the model's own material and phase."""
        values = np.asarray(parameters, dtype=float)
        full = np.array([*values[:_MATERIAL], self.material_mass, self.phase_difference])
        full[_MATERIAL:values.size] = values[_MATERIAL:]
        return full

    def response(self, parameters: ArrayLike) -> tuple[ComplexArray, ComplexArray, ComplexArray]:
        """Frame amplitudes ``X`` (6,), the dynamic stiffness (6, 6) and the forces of each shaft
        (2, 6) at ``parameters`` (f_1..f_4, u_1, u_2[, m[, delta]])."""
        full = self._full(parameters)
        dynamic = (self.constant_stiffness + np.tensordot(full[:4], self.spring_stiffness, axes=1)
                   + self.dynamic_rest + (full[_MATERIAL] - self.material_mass) * self.material_dynamic)
        forces = self.shaft_forces * np.array([1.0, np.exp(-1j * (full[_DELTA] - self.phase_difference))])[:, None]
        return np.linalg.solve(dynamic, full[4:6] @ forces), dynamic, forces

    def amplitudes(self, parameters: ArrayLike) -> ComplexArray:
        """Sensor-axis amplitudes (n_sensors * 3,) complex, m/s^2, at ``parameters``
        (f_1..f_4, u_1, u_2[, m[, delta]])."""
        amplitudes: ComplexArray = self.readout @ self.response(parameters)[0]
        return amplitudes

    def jacobian(self, parameters: ArrayLike) -> tuple[ComplexArray, ComplexArray]:
        """Amplitudes (m,) and their derivatives (m, 8) by the parameters of
        :data:`PARAMETER_NAMES` (per factor, per kg, per rad)."""
        full = self._full(parameters)
        response, dynamic, forces = self.response(full)
        # dX/df_i = -D^-1 K_i X ; dX/du_j = D^-1 F_j ; dX/dm = -D^-1 D_m X ; dX/ddelta = -i u_2 D^-1 F_2.
        right = np.column_stack([-(k @ response) for k in self.spring_stiffness] + list(forces)
                                + [-(self.material_dynamic @ response), -1j * full[5] * forces[1]])
        return self.readout @ response, self.readout @ np.linalg.solve(dynamic, right)


def _at(params: Params, parameters: FloatArray) -> Params:
    return params.replace(spring_stiffness_factors=[float(v) for v in parameters[:4]],
                          unbalance_factors=[float(v) for v in parameters[4:6]],
                          material_mass=float(parameters[_MATERIAL]),
                          gear_phase_error=float(np.angle(np.exp(1j * parameters[_DELTA]))))


def fault_model(params: Params, speed: float, positions: ArrayLike | None = None, factors: ArrayLike | None = None,
                variant: str = "exact") -> FaultModel:
    """Build the :class:`FaultModel` of ``params`` at shaft speed ``speed`` (rad/s).

    Parameters
    ----------
    params : Params
        The nominal machine (its damping factors and the material's position are kept).
    speed : float
        rad/s.
    positions : array_like, shape (n_sensors, 3), optional
        Sensor points, paper body frame, m; default the four spring points.
    factors : array_like, shape (6,), (7,) or (8,), optional
        Where to linearise (f_1..f_4, u_1, u_2[, m[, delta]]); default the nominal ``params``'
        own (``material_mass``, ``gear_phase_error``).
    variant : {'exact', 'paper'}
    """
    nominal = [*params.spring_stiffness_factors, *params.unbalance_factors, params.material_mass,
               params.gear_phase_error]
    point = np.asarray(nominal if factors is None else factors, dtype=float)
    point = np.concatenate([point, nominal[point.size:]])
    here = analysis.linearize(_at(params, point), speed=speed, variant=variant)
    spring_stiffness = np.empty((4, 6, 6))
    for i in range(4):
        up, down = point.copy(), point.copy()
        up[i] += _BASIS_STEP
        down[i] = max(down[i] - _BASIS_STEP, 0.0)
        spring_stiffness[i] = ((analysis.frame_stiffness(_at(params, up), variant)
                                - analysis.frame_stiffness(_at(params, down), variant)) / (up[i] - down[i]))
    shaft_forces = np.empty((2, 6), dtype=complex)
    for j in range(2):
        alone = point.copy()
        alone[4:6] = 0.0
        alone[4 + j] = 1.0
        shaft_forces[j] = analysis.unbalance_force(_at(params, alone), speed, variant)
    # The material's mass enters the mass matrix linearly; its weight's sag of the springs nearly so.
    heavier = point.copy()
    heavier[_MATERIAL] += _MATERIAL_STEP * params.M
    loaded = analysis.linearize(_at(params, heavier), speed=speed, variant=variant)
    per_kg = 1.0 / (_MATERIAL_STEP * params.M)
    material_dynamic = np.asarray(((loaded.stiffness - here.stiffness) - speed**2 * (loaded.mass - here.mass)
                                   + 1j * speed * (loaded.damping - here.damping)) * per_kg, dtype=np.complex128)
    points = sensors.corner_positions(params) if positions is None else np.asarray(positions, dtype=float)
    jacobian = frf.point_jacobian(_at(params, point), points, variant)  # (n_sensors, 3, 6)
    gravity = np.array([params.g, 0.0, 0.0])
    readout = -speed**2 * jacobian.astype(complex)
    # Gravity seen through the tilt: R^T(-g_vec) gains rot x g_vec to first order.
    for column in range(3):
        unit_rotation = np.zeros(3)
        unit_rotation[column] = 1.0
        readout[:, :, 3 + column] += np.cross(unit_rotation, gravity)
    # The sensors turn with the frame's static tilt (material on the deck sags it unevenly).
    equilibrium = static_equilibrium(variant, _at(params, point).replace(drive="geared"))[:N_DOF]
    corners = body_points(variant, equilibrium, np.vstack([np.zeros(3), np.eye(3)]))
    to_sensor = PAPER_TO_ROS @ (corners[1:] - corners[0])  # rows of R^T: the body axes in the paper frame
    readout = np.einsum("ij,sjk->sik", to_sensor, readout).reshape(-1, 6)
    constant = here.stiffness - np.tensordot(point[:4], spring_stiffness, axes=1)
    return FaultModel(constant_stiffness=constant, spring_stiffness=spring_stiffness,
                      dynamic_rest=-speed**2 * here.mass + 1j * speed * here.damping,
                      shaft_forces=shaft_forces, readout=readout, material_dynamic=material_dynamic,
                      material_mass=float(point[_MATERIAL]), phase_difference=float(point[_DELTA]))


def _fit(model: FaultModel, measured: ComplexArray, sigma: FloatArray, start: FloatArray, free: list[int],
         with_phase: bool, bounds: tuple[FloatArray, FloatArray]) -> tuple[OptimizeResult, FloatArray]:
    """Weighted least squares over the parameters ``free`` (indices into the eight of
    :data:`PARAMETER_NAMES`), the others held at ``start``, plus an overall phase if
    ``with_phase``. Returns the solution and the eight parameters at it."""
    weights = 1.0 / sigma
    start = np.asarray(start, dtype=float)

    def split(x: FloatArray) -> tuple[FloatArray, complex]:
        full = start.copy()
        full[free] = x[:len(free)]
        return full, (np.exp(1j * x[len(free)]) if with_phase else 1.0)

    def residuals(x: FloatArray) -> FloatArray:
        full, turn = split(x)
        difference = (measured - turn * model.amplitudes(full)) * weights
        return np.concatenate([difference.real, difference.imag])

    def jacobian(x: FloatArray) -> FloatArray:
        full, turn = split(x)
        predicted, derivative = model.jacobian(full)
        columns = [-turn * derivative[:, free] * weights[:, None]]
        if with_phase:
            columns.append((-1j * turn * predicted * weights)[:, None])
        stacked = np.hstack(columns)
        return np.vstack([stacked.real, stacked.imag])

    x0 = start[free]
    low, high = list(bounds[0][free]), list(bounds[1][free])
    if _DELTA in free or with_phase:
        # Start inside the basin: at the spring factors of ``start`` the amplitudes are linear in
        # the two shafts' complex forces c_1 = u_1 exp(i alpha), c_2 = u_2 exp(i (alpha - d)).
        columns = np.column_stack([model.readout @ np.linalg.solve(model.response(start)[1], force)
                                   for force in model.response(start)[2]])
        if _DELTA not in free:
            columns = (columns @ start[4:6])[:, None]
        coefficients = np.linalg.lstsq(columns * weights[:, None], measured * weights, rcond=None)[0]
        alpha = float(np.angle(coefficients[0]))
        if _DELTA in free:
            x0 = x0.copy()
            x0[free.index(_DELTA)] = start[_DELTA] - float(np.angle(coefficients[1] / coefficients[0]))
        if with_phase:
            x0 = np.append(x0, alpha)
            low.append(-np.inf)
            high.append(np.inf)
    solution = least_squares(residuals, np.clip(x0, low, high), jac=jacobian, bounds=(low, high),
                             method="trf", x_scale="jac", xtol=1e-10, ftol=1e-12)
    return solution, split(solution.x)[0]


def _percent(value: float) -> str:
    return f"{100 * value:.0f} %" if abs(value) >= 0.01 else f"{100 * value:.1f} %"


def describe(factors: FloatArray, stds: FloatArray, observable: BoolArray, thresholds: Thresholds) -> tuple[str, ...]:
    """Findings in words from the six factors (f_1..f_4, u_1, u_2), their stds and observability
    (the springs' and the exciters'; :func:`diagnose` adds the material's)."""
    findings = []
    for i in range(4):
        if not observable[i]:
            findings.append(f"spring {i + 1} ({CORNER_LABELS[i]}) stiffness not observable from these data"
                            f" (\u00b1 {_percent(stds[i])})")
        elif abs(factors[i] - 1) > thresholds.spring_tolerance:
            findings.append(f"spring {i + 1} ({CORNER_LABELS[i]}) at {_percent(factors[i])} of nominal stiffness"
                            f" (\u00b1 {_percent(stds[i])})")
    for j in range(2):
        k = 4 + j
        if not observable[k]:
            findings.append(f"exciter {j + 1}'s unbalance not observable from these data (\u00b1 {_percent(stds[k])})")
        elif abs(factors[k] - 1) > thresholds.unbalance_tolerance:
            findings.append(f"exciter {j + 1} at {_percent(factors[k])} of its unbalance"
                            f" (\u00b1 {_percent(stds[k])})")
    return tuple(findings)


def _material_findings(mass: float, std: float, nominal: float, frame_mass: float,
                       thresholds: Thresholds) -> tuple[str, ...]:
    if std > thresholds.max_observable_std * frame_mass:
        return (f"material on the deck not observable from these data (\u00b1 {std:.2g} kg)",)
    if abs(mass - nominal) <= thresholds.material_tolerance * frame_mass:
        return ()
    where = f"nominal {nominal:.3g} kg" if nominal > 0 else "none nominal"
    word = OVERLOAD if mass > nominal else "less material than nominal"
    return (f"{word}: about {mass:.2g} kg on the deck (\u00b1 {std:.2g} kg; {where})",)


def _multiple_correlation(covariance: FloatArray, target: int, others: list[int]) -> float:
    """How much of ``target``'s variance the ``others`` explain: the multiple correlation (0..1)."""
    link = covariance[others, target]
    explained = float(link @ np.linalg.pinv(covariance[np.ix_(others, others)]) @ link)
    return math.sqrt(min(max(explained / covariance[target, target], 0.0), 1.0)) if covariance[target, target] > 0 \
        else 0.0


def unexplained_finding(residual: float, chi_square: float, thresholds: Thresholds) -> str:
    """The finding of a fit the model does not explain: the residual, how far above the error model."""
    return (f"{UNEXPLAINED}: relative residual {residual:.2g}, {math.sqrt(chi_square):.3g} times the error"
            f" model's (reduced chi-square {chi_square:.3g} > {thresholds.max_chi_square:g}); the factors are a"
            " compromise, not findings (something outside the springs, unbalances and material has changed)")


@dataclasses.dataclass(frozen=True)
class _Estimate:
    parameters: FloatArray  # the eight of PARAMETER_NAMES
    stds: FloatArray  # (8,), 0 for a parameter held
    covariance: FloatArray  # of the free parameters, in ``free`` order
    free: list[int]
    chi_square: float  # reduced
    cost: float  # sum of squared weighted residuals
    turn: complex


def _estimate(model: FaultModel, measured: ComplexArray, sigma: FloatArray, start: FloatArray, free: list[int],
              with_phase: bool, bounds: tuple[FloatArray, FloatArray]) -> _Estimate:
    solution, parameters = _fit(model, measured, sigma, start, free, with_phase, bounds)
    cost = float(np.sum(solution.fun ** 2))
    chi_square = cost / max(2 * measured.size - solution.x.size, 1)
    covariance = np.linalg.pinv(solution.jac.T @ solution.jac, rcond=1e-12) * max(chi_square, 1.0)
    stds = np.zeros(len(PARAMETER_NAMES))
    stds[free] = np.sqrt(np.clip(np.diag(covariance)[:len(free)], 0, None))
    return _Estimate(parameters=parameters, stds=stds, covariance=covariance[:len(free), :len(free)], free=free,
                     chi_square=chi_square, cost=cost,
                     turn=np.exp(1j * solution.x[-1]) if with_phase else 1.0)


def diagnose(acceleration: ArrayLike, rate: float, params: Params, *, shaft_angle: ArrayLike | None = None,
             phase_offset_known: bool = True, positions: ArrayLike | None = None,
             window_s: float = MIN_WINDOW_S, min_window_s: float = MIN_WINDOW_S, max_speed_change: float = 0.01,
             max_amplitude_change: float = MAX_AMPLITUDE_CHANGE, thresholds: Thresholds = Thresholds(),
             variant: str = "exact") -> Diagnosis:
    """Estimate the spring and unbalance factors and the material on the deck of a running
    machine from its accelerometers.

    Parameters
    ----------
    acceleration : array_like, shape (n, n_sensors, 3)
        Specific force, m/s^2, sensor axes ``(X, Y, Z) = (y, -z, -x)``, uniformly at ``rate``,
        the last ``window_s`` at steady speed.
    rate : float
        Sampling rate, Hz.
    params : Params
        The nominal machine; its factors and ``material_mass`` are the starting point and the
        reference of "nominal", its ``material_position`` where material sits on the deck.
        With ``drive: self_synchronised`` the exciters' phase difference is estimated too.
    shaft_angle : array_like, shape (n,), optional
        ``phi_d`` (``shafts/joint_states`` ``shaft_1``) at each sample, rad.
    phase_offset_known : bool
        False when ``shaft_angle`` is shaft 1's angle up to an unknown constant (a tachometer
        pulse whose angle at the pulse is not calibrated, an integrated rpm signal): it then
        gives the speed and the harmonics, and the overall phase is estimated as without it.
    positions : array_like, shape (n_sensors, 3), optional
        Sensor points, paper body frame, m; default :func:`vibsep_core.sensors.corner_positions`.
    window_s, min_window_s, max_speed_change, max_amplitude_change : float
        See :func:`first_harmonics`.
    thresholds : Thresholds
    variant : {'exact', 'paper'}

    Returns
    -------
    Diagnosis

    Raises
    ------
    DiagnosisError
        Too short, not at steady speed, or malformed data (the message says which).
    """
    harmonics = first_harmonics(acceleration, rate, shaft_angle=shaft_angle, window_s=window_s,
                                min_window_s=min_window_s, max_speed_change=max_speed_change,
                                max_amplitude_change=max_amplitude_change)
    points = sensors.corner_positions(params) if positions is None else np.asarray(positions, dtype=float)
    if points.shape != (harmonics.amplitudes.shape[0], 3):
        raise DiagnosisError(f"positions: must be one (x, y, z) per sensor, {harmonics.amplitudes.shape[0]}"
                             f" sensors (got shape {points.shape})")
    measured = harmonics.amplitudes.reshape(-1)
    sigma = np.sqrt(harmonics.amplitude_std.reshape(-1) ** 2 + (MODEL_ERROR * np.abs(measured).max()) ** 2)
    nominal = np.array([*params.spring_stiffness_factors, *params.unbalance_factors, params.material_mass,
                        params.gear_phase_error], dtype=float)
    with_phase = not (harmonics.phase_referenced and phase_offset_known)
    geared = params.drive != "self_synchronised"
    plain = list(range(6)) + ([] if geared else [_DELTA])
    loaded = [*plain, _MATERIAL]
    bounds = (np.array([_FACTOR_BOUNDS[0]] * 6 + [0.0, -np.inf]),
              np.array([_FACTOR_BOUNDS[1]] * 6 + [_MATERIAL_BOUND * params.M + params.material_mass, np.inf]))
    speed = harmonics.speed_rad_s
    # Linearise at the nominal machine and fit without and with material; then once more where
    # the better of the two landed (what is only nearly affine is taken where the machine is).
    model = fault_model(params, speed, points, nominal, variant)
    without = _estimate(model, measured, sigma, nominal, plain, with_phase, bounds)
    with_material = _estimate(model, measured, sigma, without.parameters, loaded, with_phase, bounds)
    material_found = without.cost - with_material.cost > MATERIAL_SIGNIFICANCE
    start = with_material.parameters if material_found else without.parameters
    model = fault_model(params, speed, points, start, variant)
    final = _estimate(model, measured, sigma, start, loaded if material_found else plain, with_phase, bounds)
    material = final if material_found else _estimate(model, measured, sigma, final.parameters, loaded,
                                                      with_phase, bounds)
    estimate, stds = final.parameters, final.stds
    mass, mass_std = float(material.parameters[_MATERIAL]), float(material.stds[_MATERIAL])
    position = material.free.index(_MATERIAL)
    correlation = _multiple_correlation(material.covariance, position, [material.free.index(k) for k in (4, 5)])
    residual = float(np.linalg.norm(measured - final.turn * model.amplitudes(estimate)) / np.linalg.norm(measured))
    explained = final.chi_square <= thresholds.max_chi_square
    observable = (stds[:6] <= thresholds.max_observable_std) & explained
    nominal_scale = np.where(nominal[:6] > 0, nominal[:6], 1.0)
    if explained:
        findings = describe(estimate[:6] / nominal_scale, stds[:6] / nominal_scale, observable, thresholds)
        if material_found:
            findings += _material_findings(mass, mass_std, params.material_mass, params.M, thresholds)
        exciters = any(text.startswith("exciter") for text in findings)
        if material_found or exciters:
            # The other explanation: the exciters alone (material at nominal), or the material
            # alone (unbalances at nominal). If it fits as well, these data cannot decide.
            held = estimate.copy()
            if material_found:
                other, held[_MATERIAL] = plain, nominal[_MATERIAL]
            else:
                other, held[4:6] = [k for k in loaded if k not in (4, 5)], nominal[4:6]
            alternative = _estimate(model, measured, sigma, held, other, with_phase, bounds)
            if alternative.chi_square <= thresholds.max_chi_square:
                exciters_alone = alternative if material_found else final
                material_alone = final if material_found else alternative
                mass_alone, mass_alone_std = material_alone.parameters[_MATERIAL], material_alone.stds[_MATERIAL]
                findings += (f"{AMBIGUOUS} (correlation {correlation:.3f} between the material mass and the"
                             " unbalance factors): exciters at"
                             f" {_percent(exciters_alone.parameters[4] / nominal_scale[4])} and"
                             f" {_percent(exciters_alone.parameters[5] / nominal_scale[5])} of their unbalance or"
                             f" about {mass_alone:.2g} \u00b1 {mass_alone_std:.2g} kg on the deck explain them alike;"
                             " a coast-down through the resonances or a machine at beta \u2260 0 would separate them",)
        findings = findings or (NO_FAULT,)
    else:
        findings = (unexplained_finding(residual, final.chi_square, thresholds),)
    delta = float(np.angle(np.exp(1j * estimate[_DELTA])))
    return Diagnosis(spring_stiffness_factors=estimate[:4].copy(), spring_stiffness_factors_std=stds[:4].copy(),
                     unbalance_factors=estimate[4:6].copy(), unbalance_factors_std=stds[4:6].copy(),
                     material_mass_kg=mass, material_mass_kg_std=mass_std, material_found=material_found,
                     material_unbalance_correlation=correlation,
                     phase_difference_rad=delta, phase_difference_std=float(stds[_DELTA]),
                     speed_rad_s=speed, speed_std=harmonics.speed_std, residual=residual,
                     chi_square=final.chi_square, explained=explained, observable=observable, findings=findings)
