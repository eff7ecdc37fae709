"""The nominal machine from its recordings: fit the linear frame model's physical parameters.

A drawing's masses, spring rates, damping and exciter moment are not the machine's. From one or
more recordings with the shaft angle (coast-downs, run-ups, braked stops, steady running) this
module fits the parameters ``free`` names (default :data:`DEFAULT_FREE`: the frame's mass ``M``,
the leaf springs' ``k_x, k_y, k_z`` and ``b_x, b_y, b_z``, and the eccentricity ``y_d``, i.e. the
exciters' unbalance moment ``M_d y_d`` with ``M_d`` held), holding every other at the nominal
value, and says which of them the data could not determine.

Model
-----
At each evaluation :func:`vibsep_core.analysis.linearize` gives the frame's ``M, C, K`` and the
unbalance force at rest (``F_g``, gravity on the swinging masses) and at speed ``W``
(``F_g + W^2 F_c``); at the measured shaft angle the frame feels ``Re(F_c w(t) + F_g exp(i phi))``
with ``w = (phi'^2 - i phi'') exp(i phi)`` (:mod:`vibsep_core.identify`). The twelve first-order
modes of ``M q'' + C q' + K q = f`` are integrated exactly on the passage's grid (first-order
hold), from the steady response at the first sample's speed; steady running is the same
computation at a constant speed. The sensors read ``P (J q'' + G q)``: the point accelerations and
gravity seen through the tilt, the readout of :func:`vibsep_core.diagnosis.fault_model`. Each
channel's constant (gravity, the sensor's bias) is left out.

Fit
---
:func:`scipy.optimize.least_squares` over the factors ``value / nominal`` (bounded to
:data:`FACTOR_BOUNDS`), residuals weighted by each channel's noise on the low-passed, decimated
samples the identification fits. The residuals are correlated in time (the linear model's error
and the low-passed noise), so the covariance is the sandwich ``A S A`` with ``A = (J^T J)^-1``
(through the singular values of ``J``: a direction the data do not see has a huge variance, not
none) and ``S`` the Newey-West long-run covariance of the scores ``J_t^T r_t`` over a Bartlett
window of :data:`CORRELATION_S`; each variance is at least the white-noise one, ``A`` scaled by
the residual's variance. A parameter whose relative standard deviation exceeds
:data:`NOT_DETERMINED_STD` is reported in ``not_determined`` and held at its nominal value in
the calibrated machine. So is a damping parameter none of whose modes the recordings passed
(:func:`unpassed_dampers`): far from its resonances a mode's damping shows only as a degree or
two of phase, which a model's error of a tenth of a percent moves by more than the tolerance (a
steady run of 17 s at beta = 45 deg put ``b_x``, which damps only the modes at 32-63 Hz, 5.4 %
off with a stated 1.4 %); it keeps its fitted value in the calibrated machine, as the damping
that explains the response at the speeds run. The model's matrices are affine in the factors:
they are built once about the nominal machine (:func:`linear_pieces` and one change per
factor), and once more about the first fit's estimate.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares

from . import analysis, diagnosis, sensors
from .arrays import ComplexArray, FloatArray
from .blas import single_threaded
from .identify import ModalFit, Passage, ShaftMotion, first_order_response, shaft_motion
from .params import PARAM_KEYS, VECTOR_KEYS, ParameterError, Params

#: The parameters fitted without ``--free``.
DEFAULT_FREE = ("M", "k_x", "k_y", "k_z", "b_x", "b_y", "b_z", "y_d")
#: A parameter whose relative standard deviation exceeds this is not determined.
NOT_DETERMINED_STD = 0.02
#: Bounds of each factor ``value / nominal``.
FACTOR_BOUNDS = (0.2, 5.0)
#: Share of a mode's damping ratio a damping parameter must carry (``d ln zeta / d ln b``) for the
#: mode to count as one it damps.
DAMPING_SHARE = 0.2
#: Relative change of a damping parameter for its shares.
_SHARE_STEP = 0.01
#: Relative step of the finite-difference Jacobian.
_DIFF_STEP = 1e-4
#: Factor step of the affine basis (exact for the affine terms).
_BASIS_STEP = 0.1
#: Bandwidth of the Newey-West estimate of the residuals' autocorrelation, s: the Bartlett
#: window's half-width over the fitted samples. Chosen by coverage over 16 passages of machines
#: changed by up to 25 % (errors beyond 3 stds: 1 s 16 %, 3 s 10 %, 5 s 8 %; the largest error
#: 4.3, 3.6, 4.2 stds; the white covariance: 57 %, 7.2).
CORRELATION_S = 3.0


def _long_run_scores(jacobian: FloatArray, residual: FloatArray, shapes: Sequence[tuple[int, int]],
                     rates_hz: Sequence[float]) -> FloatArray:
    """The Newey-West (Bartlett-window) long-run covariance of the score ``J_t^T r_t`` (p, p).

    Each fitted sample ``t`` contributes the score ``s_t = sum_c J[t, c] r[t, c]``; the scores of
    one recording are correlated over :data:`CORRELATION_S` (the model's error and the filtered
    noise), those of different recordings are independent."""
    count = jacobian.shape[1]
    meat = np.zeros((count, count))
    start = 0
    for (samples, channels), rate in zip(shapes, rates_hz, strict=True):
        stop = start + samples * channels
        scores = np.einsum("tcp,tc->tp", jacobian[start:stop].reshape(samples, channels, count),
                           residual[start:stop].reshape(samples, channels))
        start = stop
        lags = min(samples - 1, max(1, round(CORRELATION_S * rate)))
        meat += scores.T @ scores
        for lag in range(1, lags + 1):
            cross = scores[lag:].T @ scores[:-lag]
            meat += (1.0 - lag / (lags + 1)) * (cross + cross.T)
    return meat


@dataclasses.dataclass(frozen=True)
class Calibration:
    """What :func:`calibrate` found.

    Attributes
    ----------
    params : Params
        The calibrated machine: the determined and the ``effective`` parameters at their fitted
        values, the rest nominal.
    parameters, std : dict of str to float
        Each free parameter's value in ``params`` and its standard deviation, SI.
    not_determined : tuple of str
        The free parameters the data could not determine: held at nominal, or, for a damping
        parameter of modes no recording passed, kept as an effective value (``why_not_determined``).
    residual : float
        ``||a_meas - a_model|| / ||a_meas||`` over the channels' varying part (dimensionless).
    why_not_determined : dict of str to str
        For each key of ``not_determined``, why.
    effective : tuple of str
        The keys of ``not_determined`` kept at their fitted value (the rest are held at nominal).
    """

    params: Params
    parameters: dict[str, float]
    std: dict[str, float]
    not_determined: tuple[str, ...]
    residual: float
    why_not_determined: dict[str, str] = dataclasses.field(default_factory=dict)
    effective: tuple[str, ...] = ()

    def as_dict(self) -> dict[str, object]:
        """The JSON form of ``vibsep calibrate --json``."""
        return {"parameters": self.parameters, "std": self.std, "not_determined": list(self.not_determined),
                "why_not_determined": self.why_not_determined, "effective": list(self.effective),
                "residual": self.residual}


@dataclasses.dataclass(frozen=True)
class _Recording:
    motion: ShaftMotion
    fit: ModalFit
    acceleration_readout: FloatArray  # (n_channels, 6): P J
    tilt_readout: FloatArray  # (n_channels, 6): P G

    def model(self, system: _LinearSystem) -> FloatArray:
        """The model's channels (n_fit, n_channels), m/s^2, each channel's mean left out."""
        stride = self.fit.stride
        step = float(self.motion.t[1] - self.motion.t[0])
        speed = float(self.motion.speed[0])
        unit = np.exp(1j * self.motion.angle)
        modal = np.empty((system.poles.size, self.fit.samples.shape[0]), dtype=complex)
        for k, pole in enumerate(system.poles):
            drive = system.unbalance_input[k] * self.motion.forcing + system.gravity_input[k] * unit
            modal[k] = first_order_response(drive, complex(pole), step, speed)[::stride]
        state = (system.vectors @ modal).real
        q, q_dot = state[:6], state[6:]
        force = (np.outer(system.unbalance, self.motion.forcing[::stride])
                 + np.outer(system.gravity, unit[::stride])).real
        q_ddot = system.inverse_mass @ (force - system.damping @ q_dot - system.stiffness @ q)
        channels: FloatArray = (self.acceleration_readout @ q_ddot + self.tilt_readout @ q).T
        centred: FloatArray = channels - channels.mean(axis=0)
        return centred

    @property
    def fit_rate_hz(self) -> float:
        """Rate of the fitted samples, Hz."""
        return 1.0 / (float(self.motion.t[1] - self.motion.t[0]) * self.fit.stride)

    def measured(self) -> FloatArray:
        data: FloatArray = self.fit.samples - self.fit.samples.mean(axis=0)
        return data


@dataclasses.dataclass(frozen=True)
class _LinearSystem:
    """``M q'' + C q' + K q = Re(F_c w + F_g exp(i phi))`` in its twelve first-order modes."""

    inverse_mass: FloatArray
    damping: FloatArray
    stiffness: FloatArray
    unbalance: ComplexArray  # F_c (6,), N s^2 (per rad^2/s^2 of w)
    gravity: ComplexArray  # F_g (6,), N
    poles: ComplexArray  # (12,)
    vectors: ComplexArray  # (12, 12)
    unbalance_input: ComplexArray  # (12,)
    gravity_input: ComplexArray  # (12,)


@dataclasses.dataclass(frozen=True)
class _Pieces:
    """``M, C, K`` (6, 6) and the forces ``F_c``, ``F_g`` (6,) complex: affine in the factors."""

    mass: FloatArray
    damping: FloatArray
    stiffness: FloatArray
    unbalance: ComplexArray
    gravity: ComplexArray

    def __add__(self, other: _Pieces) -> _Pieces:
        return _Pieces(*(a + b for a, b in zip(dataclasses.astuple(self), dataclasses.astuple(other), strict=True)))

    def scaled(self, factor: float) -> _Pieces:
        return _Pieces(*(factor * a for a in dataclasses.astuple(self)))

    def system(self) -> _LinearSystem:
        inverse_mass: FloatArray = np.asarray(np.linalg.inv(self.mass), dtype=np.float64)
        matrix = np.block([[np.zeros((6, 6)), np.eye(6)],
                           [-inverse_mass @ self.stiffness, -inverse_mass @ self.damping]])
        poles, vectors = np.linalg.eig(matrix)
        inverse = np.linalg.inv(vectors)
        lower = np.vstack([np.zeros((6, 6)), inverse_mass])
        return _LinearSystem(inverse_mass=inverse_mass, damping=self.damping, stiffness=self.stiffness,
                             unbalance=self.unbalance, gravity=self.gravity, poles=poles, vectors=vectors,
                             unbalance_input=inverse @ lower @ self.unbalance,
                             gravity_input=inverse @ lower @ self.gravity)


def linear_pieces(params: Params, variant: str = "exact") -> _Pieces:
    """The frame's linear model and its unbalance forcing from :func:`vibsep_core.analysis.linearize`:
    the force at speed ``W`` is ``F_g + W^2 F_c``."""
    rest = analysis.linearize(params, speed=0.0, variant=variant)
    spinning = analysis.linearize(params, speed=params.omega, variant=variant)
    return _Pieces(mass=rest.mass, damping=rest.damping, stiffness=rest.stiffness,
                   unbalance=(spinning.force - rest.force) / params.omega ** 2, gravity=rest.force)


def linear_system(params: Params, variant: str = "exact") -> _LinearSystem:
    """:func:`linear_pieces` in its twelve first-order modes."""
    return linear_pieces(params, variant).system()


class _AffineModel:
    """The pieces as ``P(c) + sum_j (f_j - c_j) D_j`` about factors ``c`` (exact where affine:
    mass in ``M``, damping in the ``b``, stiffness in the ``k``, force in ``y_d``)."""

    def __init__(self, machine: Callable[[FloatArray], Params], centre: FloatArray, variant: str) -> None:
        self.centre = centre.copy()
        self.base = linear_pieces(machine(centre), variant)
        self.slopes = []
        for j in range(centre.size):
            moved = centre.copy()
            moved[j] += _BASIS_STEP
            self.slopes.append((linear_pieces(machine(moved), variant) + self.base.scaled(-1.0)).scaled(
                1.0 / _BASIS_STEP))

    def system(self, factors: FloatArray) -> _LinearSystem:
        pieces = self.base
        for slope, change in zip(self.slopes, factors - self.centre, strict=True):
            pieces = pieces + slope.scaled(float(change))
        return pieces.system()


def _readouts(params: Params, positions: FloatArray, variant: str) -> tuple[FloatArray, FloatArray]:
    """``P J`` and ``P G`` (n_sensors * 3, 6) of :func:`vibsep_core.diagnosis.fault_model`'s readout
    ``P (-W^2 J + G)``, from it at W = 0 and W = 1."""
    at_rest = np.asarray(diagnosis.fault_model(params, 0.0, positions, variant=variant).readout.real, dtype=np.float64)
    at_one = np.asarray(diagnosis.fault_model(params, 1.0, positions, variant=variant).readout.real, dtype=np.float64)
    return at_rest - at_one, at_rest


def passed_band_hz(speeds: Sequence[FloatArray]) -> list[tuple[float, float]]:
    """Each recording's lowest and highest shaft frequency, Hz, from its speeds (rad/s)."""
    return [(float(np.min(np.abs(speed))) / (2 * math.pi), float(np.max(np.abs(speed))) / (2 * math.pi))
            for speed in speeds]


def unpassed_dampers(params: Params, keys: Sequence[str], bands: Sequence[tuple[float, float]],
                     variant: str = "exact") -> dict[str, str]:
    """The damping parameters of ``keys`` none of whose modes a recording passed, and why.

    A key is a damping parameter if it changes the frame's damping matrix and nothing else of
    :func:`linear_pieces`; the modes it damps are those whose damping ratio it carries at least
    :data:`DAMPING_SHARE` of (``d ln zeta / d ln value`` of :func:`vibsep_core.analysis.modes`).
    A mode is passed if its natural frequency ``f`` lies in a band ``(low, high)`` Hz of shaft
    frequencies widened by its half-power half-width ``zeta f``.

    Returns
    -------
    dict of str to str
        Key -> the reason, naming the modes it damps and the bands passed.
    """
    base = linear_pieces(params, variant)
    reference = analysis.modes(params, variant)
    frequencies = np.asarray(reference["natural_frequencies_hz"])
    ratios = np.asarray(reference["damping_ratios"])
    shown_bands = ", ".join(f"{low:.1f}-{high:.1f} Hz" for low, high in bands)
    passed = np.array([any(low - width <= frequency <= high + width for low, high in bands)
                       for frequency, width in zip(frequencies, ratios * frequencies, strict=True)])
    unpassed = {}
    for key in keys:
        moved = params.replace(**{key: getattr(params, key) * (1.0 + _SHARE_STEP)})
        change = linear_pieces(moved, variant) + base.scaled(-1.0)
        if not np.any(change.damping) or any(np.any(piece) for piece in (
                change.mass, change.stiffness, change.unbalance, change.gravity)):
            continue
        shares = (np.asarray(analysis.modes(moved, variant)["damping_ratios"]) / ratios - 1.0) / _SHARE_STEP
        damped = shares >= DAMPING_SHARE
        if not np.any(damped & passed):
            modes = ", ".join(f"{frequency:.3g}" for frequency in frequencies[damped]) or "none"
            unpassed[key] = (f"damps the modes at {modes} Hz, none of which the recordings passed "
                             f"(shaft {shown_bands})")
    return unpassed


def _check_free(nominal: Params, free: Sequence[str]) -> tuple[str, ...]:
    keys = tuple(free)
    if not keys:
        raise ParameterError("free", "name at least one parameter to fit")
    for key in keys:
        if key not in PARAM_KEYS or key in VECTOR_KEYS:
            raise ParameterError("free", f"{key!r} is not a scalar parameter of the model")
        if not getattr(nominal, key) > 0:
            raise ParameterError("free", f"{key} must be > 0 in the nominal machine to be fitted as a factor of it"
                                         f" (got {getattr(nominal, key)!r})")
    if len(set(keys)) != len(keys):
        raise ParameterError("free", f"names a parameter twice ({', '.join(keys)})")
    return keys


def calibrate(passages: Sequence[Passage], nominal: Params, free: Sequence[str] = DEFAULT_FREE, *,
              positions: ArrayLike | None = None, variant: str = "exact") -> Calibration:
    """Fit the free parameters of the linear frame model to recordings.

    Parameters
    ----------
    passages : sequence of Passage
        Recordings with the shaft angle, each of the sensors at ``positions`` (three channels,
        X, Y, Z, per sensor).
    nominal : Params
        The drawing's machine: the starting point and the value of everything held.
    free : sequence of str
        Scalar parameter keys to fit (each > 0 in ``nominal``).
    positions : array_like, shape (n_sensors, 3), optional
        Sensor points, paper body frame, m; default the four spring points.
    variant : {'exact', 'paper'}

    Returns
    -------
    Calibration

    Raises
    ------
    ParameterError
        A bad ``free`` key (field ``free``).
    ValueError
        No recordings, or channels that are not three per sensor.
    """
    keys = _check_free(nominal, free)
    if not passages:
        raise ValueError("recordings: give at least one")
    points = sensors.corner_positions(nominal) if positions is None else np.asarray(positions, dtype=float)
    for passage in passages:
        if passage.acceleration.shape[1] != 3 * len(points):
            raise ValueError(f"positions: {len(points)} sensors need {3 * len(points)} channels, a recording has "
                             f"{passage.acceleration.shape[1]}")
    with single_threaded():
        acceleration_readout, tilt_readout = _readouts(nominal, points, variant)
        recordings = []
        for passage in passages:
            motion = shaft_motion(passage)
            recordings.append(_Recording(motion=motion, fit=ModalFit(passage, motion),
                                         acceleration_readout=acceleration_readout, tilt_readout=tilt_readout))
        return _calibrate(recordings, nominal, keys, variant)


def _calibrate(recordings: list[_Recording], nominal: Params, keys: tuple[str, ...], variant: str) -> Calibration:
    measured = [recording.measured() for recording in recordings]
    weights = [recording.fit.weights for recording in recordings]

    def machine(factors: FloatArray) -> Params:
        return nominal.replace(**{key: getattr(nominal, key) * float(value)
                                  for key, value in zip(keys, factors, strict=True)})

    def misfits(factors: FloatArray, model: _AffineModel) -> list[FloatArray]:
        system = model.system(factors)
        return [(data - recording.model(system)) * weight
                for data, recording, weight in zip(measured, recordings, weights, strict=True)]

    def residuals(factors: FloatArray, model: _AffineModel) -> FloatArray:
        return np.concatenate([misfit.ravel() for misfit in misfits(factors, model)])

    count = len(keys)
    bounds = (np.full(count, FACTOR_BOUNDS[0]), np.full(count, FACTOR_BOUNDS[1]))
    estimate = np.ones(count)
    for _ in range(2):  # linearise about the nominal machine, then once more where the fit landed
        model = _AffineModel(machine, estimate, variant)
        solution = least_squares(residuals, estimate, args=(model,), bounds=bounds, x_scale=1.0,
                                 diff_step=_DIFF_STEP, xtol=1e-8, ftol=1e-10)
        estimate = solution.x
        # Each channel weighted by what the fit leaves of it (its noise and the model's error).
        weights = [weight / np.maximum(np.sqrt(np.mean(misfit ** 2, axis=0)), 1e-300)
                   for weight, misfit in zip(weights, misfits(estimate, model), strict=True)]
    solution = least_squares(residuals, estimate, args=(model,), bounds=bounds, x_scale=1.0,
                             diff_step=_DIFF_STEP, xtol=1e-8, ftol=1e-10)
    estimate = solution.x
    scale = math.sqrt(sum(float(np.sum((data * weight) ** 2)) for data, weight in zip(measured, weights, strict=True)))
    degrees = max(solution.fun.size - count - sum(r.fit.samples.shape[1] for r in recordings), 1)
    variance = float(np.sum(solution.fun ** 2)) / degrees
    jacobian = np.asarray(solution.jac, dtype=np.float64)
    _, singular, right = np.linalg.svd(jacobian, full_matrices=False)
    floor = max(float(singular.max()), 1e-300) * 1e-12
    bread = (right.T / np.maximum(singular, floor) ** 2) @ right  # (J^T J)^-1
    white = bread * variance  # as if every sample's residual were independent
    counts = [recording.fit.samples.shape for recording in recordings]
    meat = _long_run_scores(jacobian, np.asarray(solution.fun, dtype=np.float64), counts,
                            [recording.fit_rate_hz for recording in recordings])
    correlated = bread @ meat @ bread * (solution.fun.size / max(solution.fun.size - count, 1))
    # Never below the white-noise figure (a direction the data do not see keeps its huge variance).
    stds = np.sqrt(np.clip(np.maximum(np.diag(white), np.diag(correlated)), 0.0, None))
    why = {key: f"relative std {std:.3g} > {NOT_DETERMINED_STD}: held at nominal"
           for key, std in zip(keys, stds, strict=True) if std > NOT_DETERMINED_STD}
    held = np.array([1.0 if key in why else value for key, value in zip(keys, estimate, strict=True)])
    bands = passed_band_hz([recording.motion.speed[::recording.fit.stride] for recording in recordings])
    # Kept as fitted: the value that explains the response at the speeds run, which the diagnosis
    # at those speeds needs (the nominal one left a weak exciter's steady run unexplained).
    effective = {key: f"{reason}: kept as an effective value for the speeds run"
                 for key, reason in unpassed_dampers(machine(estimate), keys, bands, variant).items() if key not in why}
    why |= effective
    params = machine(held)
    return Calibration(params=params,
                       parameters={key: float(getattr(params, key)) for key in keys},
                       std={key: float(std * getattr(nominal, key)) for key, std in zip(keys, stds, strict=True)},
                       not_determined=tuple(key for key in keys if key in why),
                       residual=float(np.linalg.norm(solution.fun)) / scale,
                       why_not_determined={key: why[key] for key in keys if key in why},
                       effective=tuple(key for key in keys if key in effective))
