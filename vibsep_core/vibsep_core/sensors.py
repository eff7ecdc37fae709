"""Virtual tri-axial accelerometers and gyroscopes fixed to the vibrating frame.

Each sensor sits at a frame-fixed point ``r`` (paper frame, body coordinates, m) and reads, in
its own axes, what an IMU bolted to the frame would:

- ``linear_acceleration``: the specific force ``f = R^T (a_p - g_vec)``, with ``a_p`` the
  point's absolute acceleration and ``g_vec = (+g, 0, 0)`` (+x points down in the paper frame),
  so a sensor at rest reads ``(0, 0, +g)``;
- ``angular_velocity``: the frame's body angular rate ``omega_b``.

Sensor axes are the frame's body axes mapped like the poses, ``(X, Y, Z) = (y, -z, -x)``
(:data:`vibsep_core.axes.PAPER_TO_ROS`), so Z points up.

Kinematics follow the model variant exactly (no finite differences):

- ``exact``: ``R = Rx(psi) Ry(theta) Rz(phi)``, ``omega_b`` of Eq. 13 and its time derivative
  ``alpha_b``; ``R^T a_p = R^T x_ddot + alpha_b x r + omega_b x (omega_b x r)``;
- ``paper``: the small-angle ``R = I + [a]x`` of Eq. 9 (``a = (psi, theta, phi)``), linear in
  the angles, so ``a_p = x_ddot + a_ddot x r`` (no centripetal term) and ``omega_b = a_dot``
  (Eq. 14); ``R^T`` is the transpose of that matrix.

Noise (the Kalibr / Gazebo convention): a white-noise density ``sigma_c`` (m/s^2/sqrt(Hz) or
rad/s/sqrt(Hz)) gives independent samples of standard deviation ``sigma_d = sigma_c / sqrt(dt)
= sigma_c sqrt(rate)``; the covariance diagonal reported with each reading is ``sigma_d^2 =
sigma_c^2 rate``. Each accelerometer axis has a constant bias drawn uniformly in
``[-accel_bias, +accel_bias]``; the gyroscopes have none. The noise of sample ``k`` (time
``k / rate`` on the simulation clock) is a function of the seed and ``k`` alone, so a live run
and an offline run of the same motion read the same numbers.

Two paths: :class:`LiveSensors` reads the states of a simulator tick for the live simulator
(compiled, one pass for the tick's samples), :func:`read_trajectory` reads a whole
:class:`vibsep_core.integrate.Trajectory` at the sensor rate.
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import lazy_numba as numba, model  # numba.njit, with numba imported at the first kernel call
from .arrays import FloatArray
from .axes import PAPER_TO_ROS
from .names import CORNER_SIGNS, DEFAULT_SENSOR_NAMES
from .params import ParameterError, Params

if TYPE_CHECKING:
    from .integrate import Trajectory

#: Highest sensor rate, Hz.
MAX_RATE_HZ = 1000.0
#: Samples per block of pre-drawn white noise; the noise of sample k comes from block
#: ``k // NOISE_BLOCK_SAMPLES`` (its own random stream), so any sample is reproducible alone.
NOISE_BLOCK_SAMPLES = 512
#: Sensor names become topic and frame names (``sensors/<name>/imu``, ``vibsep/<name>``).
_NAME_PATTERN = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")
# Random streams of one seed: the biases and the white-noise blocks.
_BIAS_STREAM, _NOISE_STREAM = 0, 1
_EXACT = model.VARIANT_CODE["exact"]


def corner_positions(params: Params) -> FloatArray:
    """The four leaf-spring points (4, 3), m, paper body frame, in corner order.

    1 = ``(x_1, +y_1, +z_1)``, 2 = ``(x_1, +y_1, -z_1)``, 3 = ``(x_1, -y_1, +z_1)``,
    4 = ``(x_1, -y_1, -z_1)`` (the order of ``spring_stiffness_factors``).
    """
    return np.array([[params.x_1, y * params.y_1, z * params.z_1] for y, z in CORNER_SIGNS])


def _nonnegative(field: str, value: object, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterError(field, f"must be a number >= 0 {unit}, got {value!r}")
    number = float(value)
    if not (math.isfinite(number) and number >= 0):
        raise ParameterError(field, f"must be >= 0 {unit} (got {number!r})")
    return number


@dataclasses.dataclass(frozen=True)
class SensorSet:
    """A set of IMUs rigidly on the frame and their noise.

    Build the default set with :meth:`corners`. Fields are validated on construction
    (``ParameterError`` naming the field and its range). The ROS parameters of the issue map
    one to one: ``sensor_names``, ``sensor_positions`` (flattened), ``sensor_rate``,
    ``accel_noise_density``, ``accel_bias``, ``gyro_noise_density``, ``sensor_seed``.

    Attributes
    ----------
    names : tuple of str
        One per sensor: a letter, then letters, digits or ``_`` (they name topics and frames).
    positions : numpy.ndarray
        Shape (n_sensors, 3), m, paper body frame (read-only).
    rate : float
        Samples per second, Hz, in (0, 1000].
    accel_noise_density : float
        Accelerometer white-noise density, m/s^2/sqrt(Hz), >= 0.
    accel_bias : float
        Half-width of each accelerometer axis's constant bias, m/s^2, >= 0.
    gyro_noise_density : float
        Gyroscope white-noise density, rad/s/sqrt(Hz), >= 0.
    seed : int
        Seed of the biases and the noise, >= 0: same seed, same numbers.
    """

    names: tuple[str, ...]
    positions: FloatArray
    rate: float = 500.0
    accel_noise_density: float = 1.5e-3
    accel_bias: float = 0.05
    gyro_noise_density: float = 5e-5
    seed: int = 0

    def __post_init__(self) -> None:
        names = self.names
        if isinstance(names, str) or not hasattr(names, "__len__") or len(names) == 0:
            raise ParameterError("names", f"must be a non-empty list of sensor names, got {names!r}")
        names = tuple(names)
        for name in names:
            if not isinstance(name, str) or not _NAME_PATTERN.match(name):
                raise ParameterError("names", "each must be a letter followed by letters, digits or '_'"
                                              f" (got {name!r})")
        if len(set(names)) != len(names):
            raise ParameterError("names", f"must be unique (got {list(names)})")
        try:
            positions = np.array(self.positions, dtype=float)
        except (TypeError, ValueError):
            raise ParameterError("positions", f"must be numbers in m, got {self.positions!r}") from None
        if positions.ndim == 1 and positions.size == 3 * len(names):
            positions = positions.reshape(-1, 3)  # flattened triples, as a ROS parameter holds them
        if positions.shape != (len(names), 3):
            raise ParameterError("positions", f"must be {len(names)} (x, y, z) triples in m, one per name"
                                              f" (got shape {positions.shape})")
        if not np.all(np.isfinite(positions)):
            raise ParameterError("positions", "must be finite numbers of m")
        positions.setflags(write=False)
        rate = _nonnegative("rate", self.rate, "Hz")
        if not 0 < rate <= MAX_RATE_HZ:
            raise ParameterError("rate", f"must be in (0, {MAX_RATE_HZ:g}] Hz (got {rate!r})")
        seed = self.seed
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ParameterError("seed", f"must be an integer >= 0, got {seed!r}")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "rate", rate)
        object.__setattr__(self, "seed", int(seed))
        for field, unit in (("accel_noise_density", "m/s^2/sqrt(Hz)"), ("accel_bias", "m/s^2"),
                            ("gyro_noise_density", "rad/s/sqrt(Hz)")):
            object.__setattr__(self, field, _nonnegative(field, getattr(self, field), unit))

    @classmethod
    def corners(cls, params: Params, **fields: Any) -> SensorSet:
        """Sensors :data:`~vibsep_core.names.DEFAULT_SENSOR_NAMES` at the spring points (:func:`corner_positions`)."""
        return cls(names=DEFAULT_SENSOR_NAMES, positions=corner_positions(params), **fields)

    def replace(self, **changes: Any) -> SensorSet:
        """A validated copy with ``changes`` applied."""
        return dataclasses.replace(self, **changes)

    @property
    def period(self) -> float:
        """Time between samples, s."""
        return 1.0 / self.rate

    @property
    def accel_noise_std(self) -> float:
        """Per-sample standard deviation of the accelerometer noise, m/s^2."""
        return self.accel_noise_density * math.sqrt(self.rate)

    @property
    def gyro_noise_std(self) -> float:
        """Per-sample standard deviation of the gyroscope noise, rad/s."""
        return self.gyro_noise_density * math.sqrt(self.rate)

    @property
    def accel_covariance(self) -> float:
        """Diagonal of ``linear_acceleration_covariance``, (m/s^2)^2 (white noise only)."""
        return self.accel_noise_std ** 2

    @property
    def gyro_covariance(self) -> float:
        """Diagonal of ``angular_velocity_covariance``, (rad/s)^2."""
        return self.gyro_noise_std ** 2

    @property
    def noiseless(self) -> bool:
        """True if the readings are the exact values (all densities and the bias are 0)."""
        return self.accel_noise_density == 0 and self.accel_bias == 0 and self.gyro_noise_density == 0

    def steps_per_sample(self, dt: float) -> int:
        """Physics steps of ``dt`` seconds per sensor sample.

        Raises
        ------
        ParameterError
            (field ``rate``) if ``1 / (rate dt)`` is not a whole number >= 1.
        """
        steps = 1.0 / (self.rate * dt)
        whole = round(steps)
        if whole < 1 or abs(steps - whole) > 1e-9 * steps:
            raise ParameterError("rate", f"must be a whole number of physics steps: 1 / (rate dt) = {steps:.6g}"
                                         f" with rate = {self.rate:g} Hz and dt = {dt:g} s")
        return whole

    def accel_biases(self) -> FloatArray:
        """Constant accelerometer biases (n_sensors, 3), m/s^2, sensor axes, from the seed."""
        generator = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(_BIAS_STREAM,)))
        return generator.uniform(-self.accel_bias, self.accel_bias, size=(len(self.names), 3))

    def noise_block(self, block: int) -> FloatArray:
        """Standard-normal draws (NOISE_BLOCK_SAMPLES, n_sensors, 6) of samples
        ``block * NOISE_BLOCK_SAMPLES ...``: accelerometer X, Y, Z then gyroscope X, Y, Z."""
        generator = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(_NOISE_STREAM, block)))
        return generator.standard_normal((NOISE_BLOCK_SAMPLES, len(self.names), 6))

    def noise(self, indices: ArrayLike) -> FloatArray:
        """Noise and bias (n, n_sensors, 6) to add to the ideal readings of samples ``indices``.

        Units: m/s^2 for the three accelerometer axes, rad/s for the three gyroscope axes.
        """
        indices = np.asarray(indices, dtype=np.int64)
        out = np.empty((indices.size, len(self.names), 6))
        blocks = indices // NOISE_BLOCK_SAMPLES
        for block in np.unique(blocks):
            chosen = blocks == block
            out[chosen] = self.noise_block(int(block))[indices[chosen] % NOISE_BLOCK_SAMPLES]
        out[..., :3] *= self.accel_noise_std
        out[..., 3:] *= self.gyro_noise_std
        out[..., :3] += self.accel_biases()
        return out


@numba.njit(cache=True)
def _body_rates(variant_code: int, angles: FloatArray, rates: FloatArray, angle_accelerations: FloatArray,
                omega: FloatArray, alpha: FloatArray) -> None:
    """Body angular velocity ``omega`` (3,) and its derivative ``alpha`` (3,) of the frame."""
    if variant_code != _EXACT:
        for i in range(3):
            omega[i] = rates[i]
            alpha[i] = angle_accelerations[i]
        return
    theta, phi = angles[1], angles[2]
    psi_d, theta_d, phi_d = rates[0], rates[1], rates[2]
    psi_dd, theta_dd, phi_dd = angle_accelerations[0], angle_accelerations[1], angle_accelerations[2]
    ct, st, cp, sp = math.cos(theta), math.sin(theta), math.cos(phi), math.sin(phi)
    # Eq. 13 for R = Rx(psi) Ry(theta) Rz(phi), and its time derivative.
    omega[0] = psi_d * ct * cp + theta_d * sp
    omega[1] = theta_d * cp - psi_d * ct * sp
    omega[2] = phi_d + psi_d * st
    alpha[0] = (psi_dd * ct * cp - psi_d * theta_d * st * cp - psi_d * phi_d * ct * sp
                + theta_dd * sp + theta_d * phi_d * cp)
    alpha[1] = (theta_dd * cp - theta_d * phi_d * sp - psi_dd * ct * sp + psi_d * theta_d * st * sp
                - psi_d * phi_d * ct * cp)
    alpha[2] = phi_dd + psi_dd * st + psi_d * theta_d * ct


@numba.njit(cache=True)
def _cross(a: FloatArray, b: FloatArray, out: FloatArray) -> None:
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@numba.njit(cache=True)
def _read_sample(variant_code: int, rotation: FloatArray, q: FloatArray, q_dot: FloatArray, q_ddot: FloatArray,
                 positions: FloatArray, gravity: float, axes: FloatArray, out: FloatArray) -> None:
    """Ideal readings of one state into ``out`` (n_sensors, 6): specific force (m/s^2), then
    body rate (rad/s), sensor axes. ``rotation`` (3, 3) is the frame's R at ``q``."""
    omega, alpha = np.empty(3), np.empty(3)
    _body_rates(variant_code, q[3:6], q_dot[3:6], q_ddot[3:6], omega, alpha)
    # R^T (x_ddot - g_vec), the part every point shares.
    base = np.empty(3)
    for i in range(3):
        base[i] = rotation[1, i] * q_ddot[1] + rotation[2, i] * q_ddot[2] + rotation[0, i] * (q_ddot[0] - gravity)
    tangential, centripetal, swirl, body = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for s in range(positions.shape[0]):
        _cross(alpha, positions[s], tangential)
        if variant_code == _EXACT:
            _cross(omega, positions[s], swirl)
            _cross(omega, swirl, centripetal)
            for i in range(3):
                body[i] = base[i] + tangential[i] + centripetal[i]
        else:
            # The linear R has R_ddot r = a_ddot x r in the fixed frame.
            for i in range(3):
                body[i] = base[i] + (rotation[0, i] * tangential[0] + rotation[1, i] * tangential[1]
                                     + rotation[2, i] * tangential[2])
        for i in range(3):
            out[s, i] = axes[i, 0] * body[0] + axes[i, 1] * body[1] + axes[i, 2] * body[2]
            out[s, 3 + i] = axes[i, 0] * omega[0] + axes[i, 1] * omega[1] + axes[i, 2] * omega[2]


@numba.njit(cache=True)
def _read_states(variant_code: int, rotations: FloatArray, q: FloatArray, q_dot: FloatArray, q_ddot: FloatArray,
                 positions: FloatArray, gravity: float, axes: FloatArray, out: FloatArray) -> None:
    for k in range(q.shape[0]):
        _read_sample(variant_code, rotations[k], q[k], q_dot[k], q_ddot[k], positions, gravity, axes, out[k])


@numba.njit(cache=True)
def _trajectory_accelerations_sync(variant_code: int, states: FloatArray, p: FloatArray, setpoints: FloatArray,
                                   setpoints_2: FloatArray, out: FloatArray) -> None:
    """Generalised accelerations (n, 8) of the states (n, 16) of a self-synchronised run."""
    work = model.new_work_sync()
    derivative = np.empty(model.SYNC_STATE_SIZE)
    for k in range(states.shape[0]):
        model.state_derivative_sync(variant_code, states[k], p, setpoints[k], setpoints_2[k], work, derivative)
        out[k, :] = derivative[8:]


@numba.njit(cache=True)
def _trajectory_accelerations(variant_code: int, states: FloatArray, p: FloatArray, setpoints: FloatArray,
                              out: FloatArray) -> None:
    """Generalised accelerations (n, 7) of the states (n, 14) of a run."""
    work = model.new_work()
    derivative = np.empty(model.STATE_SIZE)
    for k in range(states.shape[0]):
        model.state_derivative(variant_code, states[k], p, setpoints[k], work, derivative)
        out[k, :] = derivative[7:]


def ideal_readings(variant: str, q: ArrayLike, q_dot: ArrayLike, q_ddot: ArrayLike, positions: ArrayLike,
                   gravity: float) -> tuple[FloatArray, FloatArray]:
    """Noise-free IMU readings of frame-fixed points, sensor axes.

    Parameters
    ----------
    variant : {'paper', 'exact'}
    q, q_dot, q_ddot : array_like, shape (7,) or (n, 7)
        Coordinates (m, rad), rates and accelerations (e.g. :func:`vibsep_core.model.accelerations`);
        (8,) or (n, 8) for the self-synchronised drive (the frame's six are read).
    positions : array_like, shape (n_sensors, 3)
        Points in the paper body frame, m.
    gravity : float
        ``g``, m/s^2 (``params.g``).

    Returns
    -------
    specific_force : numpy.ndarray
        Shape ([n,] n_sensors, 3), m/s^2: ``R^T (a_p - g_vec)`` in sensor axes.
    body_rate : numpy.ndarray
        Shape ([n,] n_sensors, 3), rad/s: the frame's body rate in sensor axes (equal rows).
    """
    code = model.VARIANT_CODE[model.check_variant(variant)]
    arrays = [np.asarray(a, dtype=float) for a in (q, q_dot, q_ddot)]
    single = arrays[0].ndim == 1
    q, q_dot, q_ddot = (np.ascontiguousarray(np.atleast_2d(a)) for a in arrays)
    if not (q.shape == q_dot.shape == q_ddot.shape and q.shape[1] in (model.N_DOF, model.SYNC_N_DOF)):
        raise ValueError(f"q, q_dot, q_ddot: must have equal shapes (n, 7) (got {q.shape}, {q_dot.shape},"
                         f" {q_ddot.shape})")
    points = np.ascontiguousarray(positions, dtype=float)
    out = np.empty((q.shape[0], len(points), 6))
    rotations = np.ascontiguousarray(model.frame_rotation(variant, q[:, 3:6]))
    _read_states(code, rotations, q, q_dot, q_ddot, points, float(gravity), np.ascontiguousarray(PAPER_TO_ROS),
                 out)
    if single:
        out = out[0]
    return out[..., :3], out[..., 3:]


@dataclasses.dataclass(frozen=True)
class SensorSamples:
    """IMU samples of a set of sensors at their rate.

    Attributes
    ----------
    names : tuple of str
    t : numpy.ndarray
        Sample times, shape (n,), s.
    index : numpy.ndarray
        Sample numbers ``round(t * rate)``, shape (n,), int.
    linear_acceleration : numpy.ndarray
        Specific force, shape (n, n_sensors, 3), m/s^2, sensor axes.
    angular_velocity : numpy.ndarray
        Body rate, shape (n, n_sensors, 3), rad/s, sensor axes.
    rate : float
        Hz.
    """

    names: tuple[str, ...]
    t: FloatArray
    index: NDArray[np.int64]
    linear_acceleration: FloatArray
    angular_velocity: FloatArray
    rate: float


def read_trajectory(sensors: SensorSet, trajectory: Trajectory, *, noise: bool = True) -> SensorSamples:
    """The sensors' readings over a simulated run, at the sensor rate.

    Parameters
    ----------
    sensors : SensorSet
    trajectory : vibsep_core.integrate.Trajectory
        Its sample spacing must divide the sensor period (e.g. 1 ms for 500 Hz); the samples at
        whole multiples of the period are read.
    noise : bool
        Add the sensors' noise and bias (False: the ideal readings).

    Returns
    -------
    SensorSamples
    """
    t = np.asarray(trajectory.t, dtype=float)
    ticks = t * sensors.rate
    index = np.round(ticks).astype(np.int64)
    on_tick = np.abs(ticks - index) < 1e-6
    if t.size > 1:
        spacing = float(np.mean(np.diff(t)))
        per_sample = sensors.period / spacing
        if per_sample < 1 - 1e-9 or abs(per_sample - round(per_sample)) > 1e-6 * per_sample:
            raise ParameterError("rate", f"the run's sample spacing {spacing:g} s must divide the sensor period"
                                         f" {sensors.period:g} s")
    if not on_tick.any():
        raise ValueError("trajectory: no sample falls on a sensor sampling time")
    code = model.VARIANT_CODE[model.check_variant(trajectory.variant)]
    q, q_dot = trajectory.q[on_tick], trajectory.qd[on_tick]
    q_ddot = np.empty_like(q)
    states = np.ascontiguousarray(np.hstack([q, q_dot]))
    setpoints = np.ascontiguousarray(trajectory.setpoint[on_tick], dtype=float)
    if trajectory.self_synchronised and trajectory.setpoint_2 is None:
        raise ValueError("trajectory: a self-synchronised run needs motor 2's setpoint_2")
    # The motors' switches (a coast-down: off) at each sample, one group of samples per setting.
    switches = (np.ones((t.size, 2), dtype=bool) if trajectory.motor_on is None else trajectory.motor_on)[on_tick]
    for switch in np.unique(switches, axis=0):
        rows = np.all(switches == switch, axis=1)
        p = model.kernel_parameters(trajectory.params, (bool(switch[0]), bool(switch[1])))
        part = np.empty((int(rows.sum()), q.shape[1]))
        if trajectory.self_synchronised:
            assert trajectory.setpoint_2 is not None
            _trajectory_accelerations_sync(code, np.ascontiguousarray(states[rows]), p,
                                           np.ascontiguousarray(setpoints[rows]),
                                           np.ascontiguousarray(trajectory.setpoint_2[on_tick][rows], dtype=float),
                                           part)
        else:
            _trajectory_accelerations(code, np.ascontiguousarray(states[rows]), p,
                                      np.ascontiguousarray(setpoints[rows]), part)
        q_ddot[rows] = part
    force, rate = ideal_readings(trajectory.variant, q, q_dot, q_ddot, sensors.positions, trajectory.params.g)
    if noise:
        added = sensors.noise(index[on_tick])
        force, rate = force + added[..., :3], rate + added[..., 3:]
    return SensorSamples(names=sensors.names, t=t[on_tick], index=index[on_tick], linear_acceleration=force,
                         angular_velocity=rate, rate=sensors.rate)


class LiveSensors:
    """Per-sample readings for the live simulator.

    Parameters
    ----------
    sensors : SensorSet
    variant : {'paper', 'exact'}
    params : Params
        The model the simulator integrates (its ``q_ddot`` is recomputed here).

    Examples
    --------
    Every ``sensors.steps_per_sample(dt)`` physics steps, with ``k = step_count //
    steps_per_sample``::

        accel, gyro = live.read(simulator.state, simulator.setpoint, k)
    """

    def __init__(self, sensors: SensorSet, variant: str, params: Params) -> None:
        self.sensors = sensors
        self._code = model.VARIANT_CODE[model.check_variant(variant)]
        self.variant = variant
        self._positions = np.ascontiguousarray(sensors.positions)
        self._axes = np.ascontiguousarray(PAPER_TO_ROS)
        self._biases = sensors.accel_biases()
        self._block_number = -1
        self._block = np.zeros((NOISE_BLOCK_SAMPLES, len(sensors.names), 6))
        self._std = np.array([sensors.accel_noise_std] * 3 + [sensors.gyro_noise_std] * 3)
        self.set_params(params)

    def set_params(self, params: Params, motor_enabled: tuple[bool, bool] = (True, True)) -> None:
        """Use ``params`` (e.g. a fault injected live) and the motors' switches
        (``FixedStepSimulator.motor_enabled``: an off motor gives no torque) from the next reading on."""
        self.params = params
        self._p = model.kernel_parameters(params, motor_enabled)
        self._gravity = float(params.g)
        self._sync = model.is_self_synchronised(params)

    def read(self, state: ArrayLike, setpoint: float, index: int | None = None,
             setpoint_2: float | None = None) -> tuple[FloatArray, FloatArray]:
        """Readings at one state.

        Parameters
        ----------
        state : numpy.ndarray, shape (14,), or (16,) for the self-synchronised drive
            Simulator state (``FixedStepSimulator.state``).
        setpoint : float
            Motor no-load speed in effect, rad/s (it sets ``q_ddot`` through the motor torque).
        index : int, optional
            Sample number (time ``index / rate``) choosing the noise; None: the ideal readings.
        setpoint_2 : float, optional
            Motor 2's (self-synchronised drive), rad/s; default both motors on one supply
            (``FixedStepSimulator.setpoint_2`` is what the simulator used).

        Returns
        -------
        linear_acceleration, angular_velocity : numpy.ndarray
            Shape (n_sensors, 3) each, m/s^2 and rad/s, sensor axes (new arrays).
        """
        force, rate = self.read_many(np.asarray(state, dtype=float)[np.newaxis], setpoint,
                                     None if index is None else [index], setpoint_2)
        return force[0], rate[0]

    def read_many(self, states: ArrayLike, setpoint: float, indices: ArrayLike | None = None,
                  setpoint_2: float | None = None) -> tuple[FloatArray, FloatArray]:
        """Readings at several states of one setting (a simulator tick's samples), in one
        compiled pass.

        Parameters
        ----------
        states : numpy.ndarray, shape (n, 14), or (n, 16) for the self-synchronised drive
        setpoint, setpoint_2 : float
            As :meth:`read`, in effect at every state.
        indices : array_like of int, shape (n,), optional
            Sample numbers choosing the noise; None: the ideal readings.

        Returns
        -------
        linear_acceleration, angular_velocity : numpy.ndarray
            Shape (n, n_sensors, 3) each, m/s^2 and rad/s, sensor axes; row ``k`` is
            :meth:`read` of ``states[k]``, ``indices[k]``.
        """
        states = np.ascontiguousarray(states, dtype=float)
        n_dof = states.shape[1] // 2
        q_ddot = np.empty((states.shape[0], n_dof))
        setpoints = np.full(states.shape[0], float(setpoint))
        if self._sync:
            second = model.default_setpoint_2(self.params, setpoint) if setpoint_2 is None else float(setpoint_2)
            _trajectory_accelerations_sync(self._code, states, self._p, setpoints,
                                           np.full(states.shape[0], second), q_ddot)
        else:
            _trajectory_accelerations(self._code, states, self._p, setpoints, q_ddot)
        rotations = np.ascontiguousarray(model.frame_rotation(self.variant, states[:, 3:6]))
        out = np.empty((states.shape[0], len(self._positions), 6))
        _read_states(self._code, rotations, np.ascontiguousarray(states[:, :n_dof]),
                     np.ascontiguousarray(states[:, n_dof:]), q_ddot, self._positions, self._gravity, self._axes,
                     out)
        if indices is not None and not self.sensors.noiseless:
            for row, index in enumerate(np.asarray(indices, dtype=np.int64).tolist()):
                block, within = divmod(index, NOISE_BLOCK_SAMPLES)
                if block != self._block_number:
                    self._block = self.sensors.noise_block(block) * self._std
                    self._block[..., :3] += self._biases
                    self._block_number = block
                out[row] += self._block[within]
        return out[..., :3], out[..., 3:]
