"""Natural frequencies and damping of the frame from a run-up or coast-down, by fitting the transient.

A passage through the resonances (a coast-down with the drive off, a run-up, a braked stop)
excites the frame's modes in a few cycles each: the peaks of the speed-synchronous amplitude
against speed (the quasi-steady Bode plot) lag behind the natural frequencies, by 11-13 % on the
paper's machine in a 34 s coast-down. Reading peaks is not identification; this module fits the
transient itself.

Method
------
1. **Shaft motion.** The measured shaft angle (joint states, a tachometer's pulses or an rpm
   channel integrated) is interpolated by a cubic spline, which gives ``phi``, ``phi'`` and
   ``phi''`` at every instant.
2. **Order tracking** (:func:`order_track`): the first shaft order of every channel over
   consecutive windows of :data:`TRACK_REVOLUTIONS` revolutions
   (:func:`vibsep_core.analysis.harmonic_amplitude`), against the window's mean speed: the Bode
   plot, and the starting frequencies (its peaks).
3. **The forcing.** Each unbalance ``m`` at radius ``e`` on a shaft at angle ``phi`` pushes the
   frame with ``m e (phi'^2 cos(phi + a) + phi'' sin(phi + a))`` along each direction (``a`` the
   direction's phase): every generalised force on the frame is ``Re(F w(t))`` with one complex
   amplitude ``F`` per force component and the one complex signal
   ``w = (phi'^2 - i phi'') exp(i phi)``. The constant ``F`` (the force geometry,
   :func:`vibsep_core.analysis.linearize` for a model) is absorbed into the participations
   below, so the identification needs no model of the machine.
4. **Modal model.** Mode ``r`` (natural frequency ``f_r``, damping ratio ``zeta_r``) responds as
   ``eta'' + 2 zeta_r w_r eta' + w_r^2 eta = w(t)`` (``w_r = 2 pi f_r``), integrated exactly for
   a forcing linear between the points of a grid of at least :data:`SIMULATION_RATE_HZ`
   (first-order hold), from the steady response at the first sample's speed. Every channel is
   ``a_c(t) = sum_r (Re/Im of eta_r, eta_r')  p_cr + (Re/Im of w, phi'^2 w, exp(i phi)) q_c + c_c``:
   four real participations per mode and channel (the pole-residue form of a pair of complex
   poles, with the gravity that a tilt shows an accelerometer), the modes the passage does not
   reach as quasi-static terms, the gravity torque of the unbalances, and a constant (gravity
   and the sensor's bias).
5. **Fit.** Variable projection: for given frequencies and damping ratios the participations are
   a linear least-squares solution, so :func:`scipy.optimize.least_squares` adjusts only the
   ``2 R`` nonlinear numbers, residuals weighted by each channel's noise. Each mode starts from
   a scan of frequencies around its peak; the covariance is ``(J^T J)^-1`` of the projected
   residual's Jacobian, scaled by the residual's variance.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import CubicSpline
from scipy.optimize import OptimizeResult, least_squares
from scipy.signal import decimate, find_peaks, lfilter, lfiltic

from .analysis import harmonic_amplitude
from .arrays import ComplexArray, FloatArray
from .blas import single_threaded

#: Revolutions per order-tracking window.
TRACK_REVOLUTIONS = 2.0
#: Fewest points per cycle of the fastest shaft frequency on the grid the modal responses are
#: integrated on (a finer grid than the samples' where they have fewer): a forcing linear between
#: points then loses (2 pi / 24)^2 / 12 = 0.6 % of its amplitude at the top speed.
GRID_PER_CYCLE = 24
#: Fewest revolutions a recording must turn between its slowest and fastest speed.
MIN_REVOLUTIONS = 20.0
#: Frequencies scanned (log-spaced over the passed speeds) for each new mode's start.
SCAN_POINTS = 24
#: Damping ratio each mode starts from.
START_DAMPING = 0.05
#: Fraction of the residual's sum of squares a new mode must remove to be kept.
MIN_IMPROVEMENT = 0.1
MAX_MODES = 4
#: Rate the passage is low-passed and decimated to for the fit, Hz (the shaft orders of a
#: machine below 3000 rpm lie under its Nyquist frequency).
FIT_RATE_HZ = 100.0
#: Largest deviation of a sample interval from the median one, as a fraction of it.
STAMP_JITTER = 0.25
#: Prominence of a Bode peak, in the natural log of the summed squared amplitudes.
PEAK_PROMINENCE = 0.5
#: Bode points below this fraction of the top speed are left out of the peak search (the
#: response vanishes as speed^4 there).
LOW_SPEED_FRACTION = 0.1


class IdentificationError(ValueError):
    """Data an identification cannot use: no speed reference, no passage, malformed."""


@dataclasses.dataclass(frozen=True)
class Passage:
    """Accelerometer channels and the shaft angle over a run-up or coast-down.

    Attributes
    ----------
    t : numpy.ndarray
        Sample times, shape (n,), s, uniform.
    acceleration : numpy.ndarray
        Shape (n, n_channels), m/s^2.
    channels : tuple of str
        One name per column, e.g. ``corner_1.X``.
    shaft_t : numpy.ndarray
        Times of the shaft angle's samples, shape (m,), s, increasing.
    shaft_angle : numpy.ndarray
        Shaft angle ``phi_d``, shape (m,), rad, unwrapped (its offset does not matter).
    """

    t: FloatArray
    acceleration: FloatArray
    channels: tuple[str, ...]
    shaft_t: FloatArray
    shaft_angle: FloatArray

    @property
    def rate(self) -> float:
        """Sampling rate, Hz."""
        return float((self.t.size - 1) / (self.t[-1] - self.t[0]))


def passage_from_sensors(stamps_ns: ArrayLike, acceleration: ArrayLike, names: Sequence[str],
                         shaft_stamps_ns: ArrayLike | None, shaft_angle: ArrayLike | None) -> Passage:
    """A :class:`Passage` of tri-axial sensors: ``acceleration`` (n, n_sensors, 3) m/s^2 at
    ``stamps_ns`` (n,) ns; the shaft angle (m,) rad at ``shaft_stamps_ns`` (m,) ns.

    Raises
    ------
    IdentificationError
        No shaft angle (a speed reference is needed), too few samples, or malformed arrays.
    """
    if shaft_stamps_ns is None or shaft_angle is None:
        raise IdentificationError("no speed reference: the identification needs the shaft angle "
                                  "(shafts/joint_states in a bag, a tachometer or rpm channel in the channel map)")
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    samples = np.asarray(acceleration, dtype=float)
    if samples.ndim != 3 or samples.shape[0] != stamps.size or samples.shape[2] != 3 or len(names) != samples.shape[1]:
        raise IdentificationError(f"acceleration: must have shape (n, {len(names)}, 3) with one stamp per sample"
                                  f" (got {samples.shape}, {stamps.size} stamps)")
    if stamps.size < 100 or np.any(np.diff(stamps) <= 0):
        raise IdentificationError(f"stamps_ns: must be at least 100 increasing stamps (got {stamps.size})")
    if not np.all(np.isfinite(samples)):
        raise IdentificationError("acceleration: must be finite")
    intervals = np.diff(stamps)
    median = float(np.median(intervals))
    uneven = np.flatnonzero(np.abs(intervals - median) > STAMP_JITTER * median)
    if uneven.size:
        at = (stamps[uneven[0]] - stamps[0]) * 1e-9
        raise IdentificationError(f"stamps_ns: must be uniform; the interval at t = {at:.3f} s is "
                                  f"{intervals[uneven[0]] * 1e-6:.3g} ms against {median * 1e-6:.3g} ms "
                                  "(a lost sample?)")
    shaft_t = np.asarray(shaft_stamps_ns, dtype=np.int64)
    angle = np.asarray(shaft_angle, dtype=float)
    keep = np.concatenate([[True], np.diff(shaft_t) > 0])
    if angle.shape != shaft_t.shape or keep.sum() < 4 or not np.all(np.isfinite(angle)):
        raise IdentificationError("shaft_angle: must be at least 4 finite angles in rad, one per shaft stamp")
    # Only the samples the shaft angle spans have a phase reference (a live twin's first joint
    # state comes a few ms after its first IMU sample): the others are left out.
    inside = (stamps >= shaft_t[keep][0]) & (stamps <= shaft_t[keep][-1])
    if inside.sum() < 100:
        raise IdentificationError(f"shaft angle: spans {inside.sum()} of the {stamps.size} sensor samples;"
                                  " at least 100 are needed")
    stamps, samples = stamps[inside], samples[inside]
    origin = int(stamps[0])
    channels = tuple(f"{name}.{axis}" for name in names for axis in "XYZ")
    return Passage(t=np.asarray((stamps - origin) * 1e-9, dtype=np.float64),
                   acceleration=samples.reshape(stamps.size, -1), channels=channels,
                   shaft_t=np.asarray((shaft_t[keep] - origin) * 1e-9, dtype=np.float64),
                   shaft_angle=np.asarray(np.unwrap(angle[keep]), dtype=np.float64))


@dataclasses.dataclass(frozen=True)
class OrderTrack:
    """The first shaft order of every channel against speed (the Bode plot).

    Attributes
    ----------
    speed_rad_s : numpy.ndarray
        Mean shaft speed over each window, shape (m,), rad/s (absolute value).
    time_s : numpy.ndarray
        Centre of each window, shape (m,), s.
    amplitudes : numpy.ndarray
        Complex, shape (m, n_channels), m/s^2: ``a_c ~ Re(A exp(i phi_d))`` over the window.
    channels : tuple of str
    """

    speed_rad_s: FloatArray
    time_s: FloatArray
    amplitudes: ComplexArray
    channels: tuple[str, ...]

    def peaks_hz(self) -> FloatArray:
        """Frequencies (Hz) of the peaks of the amplitudes' compliance-like shape
        ``sum_c |A_c|^2 / speed^8`` (the acceleration of an unbalance response grows as
        speed^4 with the force), largest first."""
        speed = self.speed_rad_s
        top = float(np.max(speed)) if speed.size else 0.0
        chosen = speed > LOW_SPEED_FRACTION * top
        if chosen.sum() < 5:
            return np.array([])
        order = np.argsort(speed[chosen])
        speeds = speed[chosen][order]
        shape = np.log(np.sum(np.abs(self.amplitudes[chosen][order]) ** 2, axis=1) / speeds ** 8)
        found, properties = find_peaks(shape, prominence=PEAK_PROMINENCE)
        ranked = found[np.argsort(properties["prominences"])[::-1]]
        return np.asarray(speeds[ranked] / (2 * math.pi))


@dataclasses.dataclass(frozen=True)
class Mode:
    """One identified mode.

    Attributes
    ----------
    frequency_hz, frequency_hz_std : float
        Undamped natural frequency ``|lambda| / 2 pi`` and its standard deviation, Hz.
    damping_ratio, damping_ratio_std : float
        Dimensionless.
    """

    frequency_hz: float
    frequency_hz_std: float
    damping_ratio: float
    damping_ratio_std: float

    def as_dict(self) -> dict[str, float]:
        """The JSON form (``vibsep identify --json``'s ``modes`` entries)."""
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class Identification:
    """What :func:`identify` found.

    Attributes
    ----------
    modes : tuple of Mode
        Ascending frequency.
    track : OrderTrack
    residual : float
        ``||a_meas - a_model|| / ||a_meas - mean||`` over every channel (dimensionless).
    speed_range_rad_s : tuple of float
        Slowest and fastest shaft speed of the recording, rad/s.
    """

    modes: tuple[Mode, ...]
    track: OrderTrack
    residual: float
    speed_range_rad_s: tuple[float, float]

    def as_dict(self) -> dict[str, object]:
        """The JSON form of ``vibsep identify --json``."""
        return {"modes": [mode.as_dict() for mode in self.modes], "residual": self.residual,
                "speed_range_rad_s": list(self.speed_range_rad_s),
                "bode": {"channels": list(self.track.channels), "speed_rad_s": self.track.speed_rad_s.tolist(),
                         "amplitude": np.abs(self.track.amplitudes).tolist(),
                         "phase_rad": np.angle(self.track.amplitudes).tolist()}}


@dataclasses.dataclass(frozen=True)
class ShaftMotion:
    """Shaft angle, speed and acceleration on a uniform grid, and the forcing ``w``.

    Attributes
    ----------
    t : numpy.ndarray
        Grid times, shape (k,), s; every ``step``-th point is a sample of the passage.
    angle, speed, acceleration : numpy.ndarray
        rad, rad/s, rad/s^2 (k,).
    step : int
        Grid points per sample.
    forcing : numpy.ndarray
        Complex (k,), rad^2/s^2: :meth:`unbalance_forcing` on the grid.
    """

    t: FloatArray
    angle: FloatArray
    speed: FloatArray
    acceleration: FloatArray
    step: int

    forcing: ComplexArray

    @staticmethod
    def unbalance_forcing(angle: FloatArray, speed: FloatArray, acceleration: FloatArray) -> ComplexArray:
        """``w = (phi'^2 - i phi'') exp(i phi)`` (k,), rad^2/s^2: ``Re(F w)`` is every unbalance force."""
        forcing: ComplexArray = (speed ** 2 - 1j * acceleration) * np.exp(1j * angle)
        return forcing


def shaft_motion(passage: Passage) -> ShaftMotion:
    """The shaft's motion on a grid through the samples, :data:`GRID_PER_CYCLE` points a cycle or more.

    Raises
    ------
    IdentificationError
        If the shaft angle does not cover the samples.
    """
    slack = 0.5 / passage.rate
    if passage.shaft_t[0] > passage.t[0] + slack or passage.shaft_t[-1] < passage.t[-1] - slack:
        raise IdentificationError(f"shaft angle: covers {passage.shaft_t[0]:.3f} to {passage.shaft_t[-1]:.3f} s, "
                                  f"the sensors {passage.t[0]:.3f} to {passage.t[-1]:.3f} s: it must cover them")
    top_hz = float(np.max(np.abs(np.diff(passage.shaft_angle)) / np.diff(passage.shaft_t))) / (2 * math.pi)
    step = max(1, math.ceil(GRID_PER_CYCLE * top_hz / passage.rate))
    grid = passage.t[0] + np.arange((passage.t.size - 1) * step + 1) * (passage.t[-1] - passage.t[0]) / (
        (passage.t.size - 1) * step)
    spline = CubicSpline(passage.shaft_t, passage.shaft_angle)
    angle, speed, acceleration = spline(grid), spline(grid, 1), spline(grid, 2)
    return ShaftMotion(t=grid, angle=angle, speed=speed, acceleration=acceleration, step=step,
                       forcing=ShaftMotion.unbalance_forcing(angle, speed, acceleration))


def order_track(passage: Passage, motion: ShaftMotion | None = None,
                revolutions: float = TRACK_REVOLUTIONS) -> OrderTrack:
    """First shaft order of every channel over windows of ``revolutions`` turns.

    Returns
    -------
    OrderTrack
        One point per window; windows at standstill (under a turn in 10 s) are left out.
    """
    motion = shaft_motion(passage) if motion is None else motion
    angle = motion.angle[::motion.step]
    turns = (angle - angle[0]) / (2 * math.pi)
    direction = 1.0 if turns[-1] >= 0 else -1.0
    turns = direction * turns
    edges = np.searchsorted(np.maximum.accumulate(turns), np.arange(0.0, turns.max(), revolutions))
    speeds, times, amplitudes = [], [], []
    for start, stop in itertools.pairwise(edges):
        if stop - start < 8 or passage.t[stop] - passage.t[start] > 10.0 * revolutions:
            continue
        window = slice(start, stop)
        row = []
        for column in passage.acceleration.T:
            amplitude, phase = harmonic_amplitude(direction * angle[window], column[window])
            row.append(amplitude * np.exp(1j * phase))
        speeds.append(float(np.mean(np.abs(motion.speed[start * motion.step:stop * motion.step + 1]))))
        times.append(0.5 * (passage.t[start] + passage.t[stop]))
        amplitudes.append(row)
    table = np.array(amplitudes, dtype=complex).reshape(len(speeds), passage.acceleration.shape[1])
    return OrderTrack(speed_rad_s=np.array(speeds), time_s=np.array(times), amplitudes=table,
                      channels=passage.channels)


def first_order_response(forcing: ComplexArray, pole: complex, h: float, speed: float) -> ComplexArray:
    """``z' = pole z + u`` on a grid of step ``h`` with ``u`` linear between the points (exact),
    from the steady response at shaft speed ``speed`` before the first point."""
    decay = np.exp(pole * h)
    ramp = (decay - 1 - pole * h) / (pole ** 2 * h)  # weight of the step's end value
    numerator = np.array([ramp, (decay - 1) / pole - ramp])
    denominator = np.array([1.0, -decay])
    # Before the first point the forcing turned at the first point's speed: its steady response.
    previous = forcing[0] * np.exp(-1j * speed * h)
    back = np.exp(-1j * speed * h)
    gain = (numerator[0] + numerator[1] * back) / (1 - decay * back)
    initial = lfiltic(numerator, denominator, [gain * previous], [previous])
    response: ComplexArray = lfilter(numerator, denominator, forcing, zi=initial)[0]
    return response


def mode_response(motion: ShaftMotion, frequency_hz: float, damping_ratio: float,
                  stride: int = 1) -> tuple[ComplexArray, ComplexArray]:
    """``eta`` and ``eta'`` of ``eta'' + 2 zeta w_n eta' + w_n^2 eta = w(t)`` at every
    ``stride``-th grid point, complex (ceil(k / stride),).

    Exact for a forcing linear between grid points (first-order hold), through the partial
    fractions of the two poles ``lambda`` (``1 / ((s - lambda)(s - lambda_2))``); starts from
    the steady response at the first point's speed.
    """
    natural = 2 * math.pi * frequency_hz
    root = np.sqrt(complex(damping_ratio ** 2 - 1.0))
    first, second = natural * (-damping_ratio + root), natural * (-damping_ratio - root)
    h = float(motion.t[1] - motion.t[0])
    speed = float(motion.speed[0])
    one = first_order_response(motion.forcing, complex(first), h, speed)[::stride]
    two = first_order_response(motion.forcing, complex(second), h, speed)[::stride]
    split = first - second
    return (one - two) / split, (first * one - second * two) / split


class ModalFit:
    """The projected residual of the modal model for given frequencies and damping ratios.

    Fitted at every ``stride``-th grid point: ``samples`` (n_fit, n_channels), m/s^2, the
    passage low-passed and decimated to about :data:`FIT_RATE_HZ`; ``weights`` (n_channels,),
    1 / (m/s^2), each channel's inverse noise std (:mod:`vibsep_core.calibrate` fits the same).
    """

    def __init__(self, passage: Passage, motion: ShaftMotion) -> None:
        self.motion = motion
        self.decimation = max(1, int(passage.rate // FIT_RATE_HZ))
        data = passage.acceleration
        if self.decimation > 1:
            data = decimate(data, self.decimation, ftype="fir", axis=0, zero_phase=True)
        self.stride = motion.step * self.decimation
        forcing = motion.forcing[::self.stride]
        speed_squared = motion.speed[::self.stride] ** 2
        unit = np.exp(1j * motion.angle[::self.stride])
        fixed: list[FloatArray] = [np.ones(forcing.size)]
        for signal in (forcing, speed_squared * forcing, unit):
            fixed += [np.asarray(signal.real, dtype=np.float64), np.asarray(signal.imag, dtype=np.float64)]
        columns = np.column_stack(fixed)
        self.fixed: FloatArray = np.linalg.qr(columns / np.linalg.norm(columns, axis=0))[0]
        self.samples = data
        self.weights = 1.0 / self._noise(data)
        self.data = self._without_fixed(data * self.weights)

    def _without_fixed(self, columns: FloatArray) -> FloatArray:
        without: FloatArray = columns - self.fixed @ (self.fixed.T @ columns)
        return without

    def _noise(self, data: FloatArray) -> FloatArray:
        """Each channel's noise std (n_channels,), m/s^2, from what the fixed terms leave:
        differences of consecutive samples carry the white noise (sqrt 2) and little signal."""
        left = np.diff(self._without_fixed(data), axis=0)
        noise: FloatArray = np.std(left, axis=0) / math.sqrt(2)
        floored: FloatArray = np.maximum(noise, 1e-9 * max(float(np.max(noise)), 1e-30))
        return floored

    def modes(self, nonlinear: FloatArray) -> FloatArray:
        """The mode columns (n_fit, 4 R), weighted by nothing, the fixed terms projected out."""
        columns = []
        for frequency, damping in nonlinear.reshape(-1, 2):
            eta, rate = mode_response(self.motion, frequency, damping, self.stride)
            columns += [eta.real, eta.imag, rate.real, rate.imag]
        design = np.column_stack(columns)
        return self._without_fixed(design / np.linalg.norm(design, axis=0))

    def residual(self, nonlinear: FloatArray) -> FloatArray:
        """Weighted residual, flattened (n_fit * n_channels,)."""
        if nonlinear.size == 0:
            return self.data.ravel()
        orthonormal, _ = np.linalg.qr(self.modes(nonlinear))
        left: FloatArray = self.data - orthonormal @ (orthonormal.T @ self.data)
        return left.ravel()

    @property
    def linear_parameters(self) -> int:
        """Linear parameters per channel besides the modes' four each."""
        return int(self.fixed.shape[1])


def _fit_modes(fit: ModalFit, start: FloatArray, low_hz: float, high_hz: float) -> OptimizeResult:
    count = start.size // 2
    lower = np.tile([0.5 * low_hz, 1e-4], count)
    upper = np.tile([2.0 * high_hz, 0.9], count)
    return least_squares(fit.residual, np.clip(start, lower * 1.0001, upper * 0.9999), bounds=(lower, upper),
                         x_scale=np.tile([0.01, 0.01], count) * np.maximum(start, 1e-3), xtol=1e-8, ftol=1e-8,
                         diff_step=1e-6)


def identify(passage: Passage, *, max_modes: int = MAX_MODES) -> Identification:
    """Natural frequencies and damping ratios of the modes a speed passage excites.

    Modes are added one at a time: each new one starts from the best of a scan of
    :data:`SCAN_POINTS` frequencies over the speeds the shafts passed (damping
    :data:`START_DAMPING`), then all are fitted together; a mode is kept if it lowers the
    residual's sum of squares by at least :data:`MIN_IMPROVEMENT` and lies in the passed range.

    Parameters
    ----------
    passage : Passage
        Accelerometers and the shaft angle over a run-up, coast-down or braked stop.
    max_modes : int
        Most modes fitted.

    Returns
    -------
    Identification

    Raises
    ------
    IdentificationError
        The shafts do not pass through a range of speeds, or no mode explains the data.
    """
    with single_threaded():
        return _identify(passage, max_modes)


def _identify(passage: Passage, max_modes: int) -> Identification:
    motion = shaft_motion(passage)
    speeds = np.abs(motion.speed[::motion.step])
    turns = abs(float(motion.angle[-1] - motion.angle[0])) / (2 * math.pi)
    low, high = float(speeds.min()), float(speeds.max())
    if turns < MIN_REVOLUTIONS or high < 1.5 * max(low, 1e-9):
        raise IdentificationError(f"no speed passage: the shafts turn {turns:.1f} revolutions between {low:.3g} and "
                                  f"{high:.3g} rad/s; a run-up or coast-down through the resonances is needed")
    track = order_track(passage, motion)
    fit = ModalFit(passage, motion)
    low_hz = max(low, LOW_SPEED_FRACTION * high) / (2 * math.pi)
    high_hz = high / (2 * math.pi)
    grid = np.geomspace(low_hz, high_hz, SCAN_POINTS)
    nonlinear = np.empty(0)
    cost = float(np.sum(fit.residual(nonlinear) ** 2))
    solution = None
    while nonlinear.size < 2 * max_modes:
        costs = [float(np.sum(fit.residual(np.append(nonlinear, [trial, START_DAMPING])) ** 2)) for trial in grid]
        trial = _fit_modes(fit, np.append(nonlinear, [grid[int(np.argmin(costs))], START_DAMPING]), low_hz, high_hz)
        trial_cost = float(np.sum(trial.fun ** 2))
        frequencies = trial.x[0::2]
        if trial_cost > (1 - MIN_IMPROVEMENT) * cost or not np.all((frequencies >= low_hz) & (frequencies <= high_hz)):
            break
        nonlinear, cost, solution = trial.x, trial_cost, trial
    if solution is None:
        raise IdentificationError(f"no mode between {low_hz:.3g} and {high_hz:.3g} Hz explains the data")
    channels = fit.data.shape[1]
    degrees = max(solution.fun.size - (fit.linear_parameters + 2 * nonlinear.size) * channels - nonlinear.size, 1)
    variance = cost / degrees
    covariance = np.linalg.pinv(solution.jac.T @ solution.jac) * variance
    stds = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
    modes = sorted((Mode(frequency_hz=float(nonlinear[2 * r]), frequency_hz_std=float(stds[2 * r]),
                         damping_ratio=float(nonlinear[2 * r + 1]), damping_ratio_std=float(stds[2 * r + 1]))
                    for r in range(nonlinear.size // 2)), key=lambda mode: mode.frequency_hz)
    return Identification(modes=tuple(modes), track=track,
                          residual=math.sqrt(cost / float(np.sum(fit.data ** 2))),
                          speed_range_rad_s=(low, high))
