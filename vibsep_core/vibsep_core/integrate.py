"""Time integration: a fixed-step RK4 for real time and an adaptive Dormand-Prince 5(4).

Both run compiled (numba) over the generated equations of motion and accept a time-varying
motor setpoint, given as a constant or as a piecewise-linear schedule ``(times, values)``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import lazy_numba as numba  # numba.njit, with numba imported at the first kernel call
from .arrays import FloatArray
from .impacts import ImpactStream, apply_impulse, impact_schedule
from .model import (
    VARIANT_CODE,
    Work,
    check_motor_enabled,
    check_variant,
    default_setpoint_2,
    is_self_synchronised,
    kernel_parameters,
    motor_torques,
    n_dof,
    new_work,
    new_work_sync,
    state_derivative,
    state_derivative_sync,
    static_equilibrium,
)
from .params import Params, load_params, validate_params

DEFAULT_DT = 1e-3  # s; steady amplitudes within 1e-4 of a tight adaptive solution (tests)
#: A motor setpoint, rad/s: None (the rated no-load speed), a constant, or a piecewise-linear
#: schedule ``(times, values)`` in s and rad/s.
Setpoint = float | tuple[ArrayLike, ArrayLike] | None


@numba.njit(cache=True)
def setpoint_at(t: float, times: FloatArray, values: FloatArray) -> float:
    """Setpoint (rad/s) at time ``t`` of a piecewise-linear schedule; constant if one knot."""
    if times.shape[0] == 1:
        return values[0]  # type: ignore[no-any-return]  # numpy types an array's element as Any
    return np.interp(t, times, values)


@numba.njit(cache=True)
def _rk4_step(variant_code: int, state: FloatArray, t: float, dt: float, p: FloatArray, sp_times: FloatArray,
              sp_values: FloatArray, work: Work, slopes: FloatArray, stage: FloatArray) -> None:
    """Advance ``state`` (14,) in place by one classical RK4 step of ``dt`` seconds.

    ``slopes`` (4, 14) and ``stage`` (14,) are scratch; loops instead of array expressions
    keep the step free of temporary arrays.
    """
    setpoint_mid = setpoint_at(t + 0.5 * dt, sp_times, sp_values)
    state_derivative(variant_code, state, p, setpoint_at(t, sp_times, sp_values), work, slopes[0])
    for i in range(14):
        stage[i] = state[i] + 0.5 * dt * slopes[0, i]
    state_derivative(variant_code, stage, p, setpoint_mid, work, slopes[1])
    for i in range(14):
        stage[i] = state[i] + 0.5 * dt * slopes[1, i]
    state_derivative(variant_code, stage, p, setpoint_mid, work, slopes[2])
    for i in range(14):
        stage[i] = state[i] + dt * slopes[2, i]
    state_derivative(variant_code, stage, p, setpoint_at(t + dt, sp_times, sp_values), work, slopes[3])
    for i in range(14):
        state[i] += dt / 6.0 * (slopes[0, i] + 2.0 * (slopes[1, i] + slopes[2, i]) + slopes[3, i])


@numba.njit(cache=True)
def rk4_run(variant_code: int, state: FloatArray, t0: float, dt: float, n_steps: int, p: FloatArray,
            sp_times: FloatArray, sp_values: FloatArray, record_every: int, records: FloatArray) -> None:
    """Integrate ``n_steps`` RK4 steps from ``t0``; store every ``record_every``-th state.

    ``records`` has shape (n_steps // record_every, 14); ``state`` ends as the final state.
    """
    work = new_work()
    slopes = np.empty((4, 14))
    stage = np.empty(14)
    for step in range(n_steps):
        _rk4_step(variant_code, state, t0 + step * dt, dt, p, sp_times, sp_values, work, slopes, stage)
        if (step + 1) % record_every == 0:
            records[(step + 1) // record_every - 1, :] = state


@numba.njit(cache=True)
def _rk4_step_sync(variant_code: int, state: FloatArray, t: float, dt: float, p: FloatArray, sp_times: FloatArray,
                   sp_values: FloatArray, sp2_times: FloatArray, sp2_values: FloatArray, work: Work,
                   slopes: FloatArray, stage: FloatArray) -> None:
    """:func:`_rk4_step` of the self-synchronised drive: ``state`` (16,), two setpoints."""
    mid = t + 0.5 * dt
    setpoint_mid = setpoint_at(mid, sp_times, sp_values)
    setpoint_2_mid = setpoint_at(mid, sp2_times, sp2_values)
    state_derivative_sync(variant_code, state, p, setpoint_at(t, sp_times, sp_values),
                          setpoint_at(t, sp2_times, sp2_values), work, slopes[0])
    for i in range(16):
        stage[i] = state[i] + 0.5 * dt * slopes[0, i]
    state_derivative_sync(variant_code, stage, p, setpoint_mid, setpoint_2_mid, work, slopes[1])
    for i in range(16):
        stage[i] = state[i] + 0.5 * dt * slopes[1, i]
    state_derivative_sync(variant_code, stage, p, setpoint_mid, setpoint_2_mid, work, slopes[2])
    for i in range(16):
        stage[i] = state[i] + dt * slopes[2, i]
    state_derivative_sync(variant_code, stage, p, setpoint_at(t + dt, sp_times, sp_values),
                          setpoint_at(t + dt, sp2_times, sp2_values), work, slopes[3])
    for i in range(16):
        state[i] += dt / 6.0 * (slopes[0, i] + 2.0 * (slopes[1, i] + slopes[2, i]) + slopes[3, i])


@numba.njit(cache=True)
def rk4_run_sync(variant_code: int, state: FloatArray, t0: float, dt: float, n_steps: int, p: FloatArray,
                 sp_times: FloatArray, sp_values: FloatArray, sp2_times: FloatArray, sp2_values: FloatArray,
                 record_every: int, records: FloatArray) -> None:
    """:func:`rk4_run` of the self-synchronised drive: states (16,), motor 2's setpoint schedule."""
    work = new_work_sync()
    slopes = np.empty((4, 16))
    stage = np.empty(16)
    for step in range(n_steps):
        _rk4_step_sync(variant_code, state, t0 + step * dt, dt, p, sp_times, sp_values, sp2_times, sp2_values,
                       work, slopes, stage)
        if (step + 1) % record_every == 0:
            records[(step + 1) // record_every - 1, :] = state


# Dormand-Prince 5(4) tableau (Hairer, Norsett & Wanner, Solving ODEs I, table 5.2).
_DP_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0])
_DP_A = np.array([
    [0, 0, 0, 0, 0, 0],
    [1 / 5, 0, 0, 0, 0, 0],
    [3 / 40, 9 / 40, 0, 0, 0, 0],
    [44 / 45, -56 / 15, 32 / 9, 0, 0, 0],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0, 0],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656, 0],
    [35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84],
])
_DP_E = np.array([71 / 57600, 0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40])


@numba.njit(cache=True)
def dopri5_run(variant_code: int, state: FloatArray, t0: float, sample_dt: float, n_samples: int, p: FloatArray,
               sp_times: FloatArray, sp_values: FloatArray, rtol: float, atol: float, records: FloatArray,
               c: FloatArray, a: FloatArray, e: FloatArray) -> int:
    """Adaptive Dormand-Prince 5(4) from ``t0``, landing exactly on each sample time.

    Stores the state at ``t0 + (i + 1) * sample_dt`` in ``records[i]``; returns the number of
    accepted steps. ``state`` ends as the final state.
    """
    work = new_work()
    k = np.empty((7, 14))
    stage = np.empty(14)
    new_state = np.empty(14)
    error = np.empty(14)
    t = t0
    h = min(sample_dt, 1e-4)
    accepted = 0
    state_derivative(variant_code, state, p, setpoint_at(t, sp_times, sp_values), work, k[0])
    for sample in range(n_samples):
        target = t0 + (sample + 1) * sample_dt
        while t < target - 1e-15 * max(1.0, abs(target)):
            step = min(h, target - t)
            for s in range(1, 7):
                stage[:] = state
                for j in range(s):
                    stage += step * a[s, j] * k[j]
                state_derivative(variant_code, stage, p, setpoint_at(t + c[s] * step, sp_times, sp_values),
                                 work, k[s])
            new_state[:] = stage  # the 7th stage point is the 5th-order solution (FSAL)
            error[:] = 0.0
            for j in range(7):
                error += step * e[j] * k[j]
            norm = 0.0
            for i in range(14):
                scale = atol + rtol * max(abs(state[i]), abs(new_state[i]))
                norm += (error[i] / scale) ** 2
            norm = math.sqrt(norm / 14)
            if norm <= 1.0:
                t += step
                state[:] = new_state
                k[0, :] = k[6]
                accepted += 1
            factor = 0.9 * norm ** -0.2 if norm > 0 else 5.0
            h = step * min(5.0, max(0.2, factor))
        records[sample, :] = state
    return accepted


@numba.njit(cache=True)
def dopri5_run_sync(variant_code: int, state: FloatArray, t0: float, sample_dt: float, n_samples: int,
                    p: FloatArray, sp_times: FloatArray, sp_values: FloatArray, sp2_times: FloatArray,
                    sp2_values: FloatArray, rtol: float, atol: float, records: FloatArray, c: FloatArray,
                    a: FloatArray, e: FloatArray) -> int:
    """:func:`dopri5_run` of the self-synchronised drive: states (16,), motor 2's setpoint schedule."""
    work = new_work_sync()
    size = 16
    k = np.empty((7, size))
    stage = np.empty(size)
    new_state = np.empty(size)
    error = np.empty(size)
    t = t0
    h = min(sample_dt, 1e-4)
    accepted = 0
    state_derivative_sync(variant_code, state, p, setpoint_at(t, sp_times, sp_values),
                          setpoint_at(t, sp2_times, sp2_values), work, k[0])
    for sample in range(n_samples):
        target = t0 + (sample + 1) * sample_dt
        while t < target - 1e-15 * max(1.0, abs(target)):
            step = min(h, target - t)
            for s in range(1, 7):
                stage[:] = state
                for j in range(s):
                    stage += step * a[s, j] * k[j]
                at = t + c[s] * step
                state_derivative_sync(variant_code, stage, p, setpoint_at(at, sp_times, sp_values),
                                      setpoint_at(at, sp2_times, sp2_values), work, k[s])
            new_state[:] = stage
            error[:] = 0.0
            for j in range(7):
                error += step * e[j] * k[j]
            norm = 0.0
            for i in range(size):
                scale = atol + rtol * max(abs(state[i]), abs(new_state[i]))
                norm += (error[i] / scale) ** 2
            norm = math.sqrt(norm / size)
            if norm <= 1.0:
                t += step
                state[:] = new_state
                k[0, :] = k[6]
                accepted += 1
            factor = 0.9 * norm ** -0.2 if norm > 0 else 5.0
            h = step * min(5.0, max(0.2, factor))
        records[sample, :] = state
    return accepted


@dataclasses.dataclass
class Trajectory:
    """A simulated run sampled at fixed times.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Time in s.
    q, qd : ndarray, shape (n, 7)
        Coordinates (m, rad) and their rates (m/s, rad/s); (n, 8) for the self-synchronised
        drive (``phi_1``, ``phi_2`` last, :data:`vibsep_core.model.SYNC_COORDINATES`).
    torque : ndarray, shape (n,)
        Motor torque in N m (motor 1's for the self-synchronised drive).
    setpoint : ndarray, shape (n,)
        Motor no-load speed in rad/s (motor 1's).
    variant : str
    params : Params
    torque_2, setpoint_2 : ndarray, shape (n,), or None
        Motor 2's torque (N m) and setpoint (rad/s): self-synchronised drive only.
    motor_on : ndarray of bool, shape (n, 2), or None
        Whether motor 1 and motor 2 were switched on at each sample (the geared drive's motor 2
        stays True); None: always on.
    """

    t: FloatArray
    q: FloatArray
    qd: FloatArray
    torque: FloatArray
    setpoint: FloatArray
    variant: str
    params: Params
    torque_2: FloatArray | None = None
    setpoint_2: FloatArray | None = None
    motor_on: NDArray[np.bool_] | None = None

    @property
    def states(self) -> FloatArray:
        """States (n, 14), or (n, 16) self-synchronised."""
        return np.hstack([self.q, self.qd])

    @property
    def self_synchronised(self) -> bool:
        """Whether the run is of the ungeared drive (two shaft coordinates)."""
        return bool(self.q.shape[1] == 8)

    @property
    def phase_difference(self) -> FloatArray:
        """``delta = phi_1 - phi_2`` (n,), rad, unwrapped (self-synchronised drive only)."""
        if not self.self_synchronised:
            raise ValueError("a geared run has one shaft angle: its phase difference is gear_phase_error")
        difference: FloatArray = self.q[:, 6] - self.q[:, 7]
        return difference

    def save(self, path: str | Path) -> None:
        """Write the run to a ``.npz`` file (arrays plus the parameters as YAML text)."""
        import yaml

        arrays: dict[str, object] = {"t": self.t, "q": self.q, "qd": self.qd, "torque": self.torque,
                                     "setpoint": self.setpoint, "variant": self.variant,
                                     "params_yaml": yaml.safe_dump(self.params.as_dict())}
        if self.torque_2 is not None and self.setpoint_2 is not None:
            arrays |= {"torque_2": self.torque_2, "setpoint_2": self.setpoint_2}
        if self.motor_on is not None:
            arrays["motor_on"] = self.motor_on
        np.savez_compressed(path, **arrays)  # type: ignore[arg-type]  # numpy types **kwds as its flags

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        """Read a run written by :meth:`save`."""
        import yaml

        with np.load(path) as data:
            params = validate_params(yaml.safe_load(str(data["params_yaml"])))
            second = ({"torque_2": data["torque_2"], "setpoint_2": data["setpoint_2"]}
                      if "torque_2" in data.files else {})
            switches = data["motor_on"] if "motor_on" in data.files else None
            return cls(t=data["t"], q=data["q"], qd=data["qd"], torque=data["torque"],
                       setpoint=data["setpoint"], variant=str(data["variant"]), params=params, **second,
                       motor_on=switches)


def continue_run(first: Trajectory, second: Trajectory) -> Trajectory:
    """One run of ``first`` and then ``second``, which started from ``first``'s last state.

    ``second``'s times are shifted to follow on; its parameters (e.g. a motor tripped, a fault)
    are the result's. Both must sample alike and be of one drive.
    """
    if first.q.shape[1] != second.q.shape[1]:
        raise ValueError("runs of different drives cannot be joined")
    def join(a: FloatArray | None, b: FloatArray | None) -> FloatArray | None:
        return None if a is None or b is None else np.concatenate([a, b[1:]])

    def switches(run: Trajectory) -> NDArray[np.bool_]:
        return np.ones((run.t.size, 2), dtype=bool) if run.motor_on is None else run.motor_on
    motor_on = (None if first.motor_on is None and second.motor_on is None
                else np.concatenate([switches(first), switches(second)[1:]]))
    return Trajectory(t=np.concatenate([first.t, second.t[1:] + first.t[-1]]),
                      q=np.concatenate([first.q, second.q[1:]]), qd=np.concatenate([first.qd, second.qd[1:]]),
                      torque=np.concatenate([first.torque, second.torque[1:]]),
                      setpoint=np.concatenate([first.setpoint, second.setpoint[1:]]), variant=second.variant,
                      params=second.params, torque_2=join(first.torque_2, second.torque_2),
                      setpoint_2=join(first.setpoint_2, second.setpoint_2), motor_on=motor_on)


def setpoint_schedule(setpoint: Setpoint, params: Params, rated: float | None = None) -> tuple[FloatArray, FloatArray]:
    """Return ``(times, values)`` of a piecewise-linear setpoint in s and rad/s.

    ``None`` means the rated no-load speed ``rated`` (default ``params.omega``); a number is
    constant.
    """
    if setpoint is None:
        setpoint = params.omega if rated is None else rated
    if isinstance(setpoint, (int, float, np.floating, np.integer)):
        value = float(setpoint)
        if not math.isfinite(value) or value < 0:
            raise ValueError(f"setpoint must be a finite speed >= 0 rad/s, got {value!r}")
        return np.array([0.0]), np.array([value])
    times, values = (np.asarray(part, dtype=float) for part in setpoint)
    if times.ndim != 1 or times.shape != values.shape or times.size == 0:
        raise ValueError("setpoint schedule must be two 1-D arrays (times, values) of equal length")
    if np.any(np.diff(times) <= 0):
        raise ValueError("setpoint schedule times must increase strictly")
    if not (np.all(np.isfinite(values)) and np.all(values >= 0)):
        raise ValueError("setpoint schedule values must be finite speeds >= 0 rad/s")
    return times, values


def simulate(params: Params, duration: float, *, variant: str = "exact", method: str = "fixed",
             dt: float = DEFAULT_DT, sample_dt: float = 1e-3, setpoint: Setpoint = None,
             initial_state: ArrayLike | None = None, rtol: float = 1e-10, atol: float = 1e-12,
             progress: bool = False, setpoint_2: Setpoint = None,
             motor_enabled: bool | tuple[bool, bool] = True) -> Trajectory:
    """Simulate the separator from ``initial_state`` (default: rest at static equilibrium).

    Parameters
    ----------
    params : Params
    duration : float
        Simulated time in s (> 0).
    variant : {'exact', 'paper'}
    method : {'fixed', 'adaptive'}
        RK4 with step ``dt`` or Dormand-Prince 5(4) with tolerances ``rtol``/``atol``.
    dt : float
        RK4 step in s; ``sample_dt`` must be a whole multiple of it.
    sample_dt : float
        Output sampling interval in s.
    setpoint : None, float or (times, values)
        Motor no-load speed in rad/s; see :func:`setpoint_schedule`.
    initial_state : array_like, shape (14,), or (16,) for the self-synchronised drive, optional
    progress : bool
        Show a progress bar over simulated time.
    setpoint_2 : None, float or (times, values)
        Motor 2's no-load speed (``params.drive == 'self_synchronised'``), rad/s; ``None``:
        ``omega_2`` if ``setpoint`` is None, else motor 1's schedule scaled by
        ``omega_2 / omega`` (both motors on one supply). A tripped motor is ``T_s_2 = 0``
        (``T_k_2`` for induction motors), not a setpoint of 0, which brakes.
    motor_enabled : bool or (bool, bool)
        Whether the motors are switched on for the whole run: one bool for every motor, or
        (motor 1, motor 2) of the self-synchronised drive. A switched-off motor gives no
        torque (its shaft coasts against its bearings' friction); a coast-down from a run is
        ``continue_run(run, simulate(..., initial_state=run.states[-1], motor_enabled=False))``.

    The material's random impacts (``params.material_impact_rate``, :mod:`vibsep_core.impacts`)
    are applied at the end of the sample interval they fall in (within ``sample_dt``).

    Returns
    -------
    Trajectory
        ``n = round(duration / sample_dt) + 1`` samples including ``t = 0``.
    """
    check_variant(variant)
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be > 0 s, got {duration!r}")
    if method not in ("fixed", "adaptive"):
        raise ValueError(f"method must be 'fixed' or 'adaptive', got {method!r}")
    if not (dt > 0 and sample_dt > 0):
        raise ValueError("dt and sample_dt must be > 0 s")
    record_every = round(sample_dt / dt)
    if method == "fixed" and (record_every < 1 or abs(record_every * dt - sample_dt) > 1e-9 * sample_dt):
        raise ValueError(f"sample_dt ({sample_dt} s) must be a whole multiple of dt ({dt} s)")
    sp_times, sp_values = setpoint_schedule(setpoint, params)
    sync = is_self_synchronised(params)
    if setpoint_2 is None and setpoint is not None:
        sp2_times, sp2_values = sp_times, sp_values * (params.omega_2 / params.omega)
    else:
        sp2_times, sp2_values = setpoint_schedule(setpoint_2, params, params.omega_2)
    state = (static_equilibrium(variant, params) if initial_state is None
             else np.array(initial_state, dtype=float))
    state_size = 2 * n_dof(params)
    if state.shape != (state_size,):
        raise ValueError(f"initial_state must have shape ({state_size},), got {state.shape}")
    n_samples = round(duration / sample_dt)
    records = np.empty((n_samples + 1, state_size))
    records[0] = state
    variant_code = VARIANT_CODE[variant]
    enabled = check_motor_enabled(params, motor_enabled)
    p = kernel_parameters(params, enabled)
    chunk = max(1, round(1.0 / sample_dt)) if progress else n_samples
    # No bar object at all without progress: making a disabled one costs milliseconds, which
    # a sweep of short cases would pay per case.
    if progress:
        from tqdm import tqdm  # only with a bar: the import costs a few ms at every start
    bar_context = (tqdm(total=n_samples * sample_dt, unit="sim s",
                        bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]")
                   if progress else contextlib.nullcontext())
    impact_times, impact_sizes = impact_schedule(params, n_samples * sample_dt)
    impact_samples = np.ceil(impact_times / sample_dt - 1e-9).astype(int)
    starts = sorted({*range(0, n_samples, chunk), *(int(k) for k in impact_samples if k < n_samples)})
    with bar_context as bar:
        for start, end in zip(starts, [*starts[1:], n_samples], strict=True):
            for size in impact_sizes[impact_samples == start]:
                apply_impulse(variant, state, params, float(size))
            count = end - start
            t_start = start * sample_dt
            block = records[start + 1:start + 1 + count]
            if sync and method == "fixed":
                rk4_run_sync(variant_code, state, t_start, dt, count * record_every, p, sp_times, sp_values,
                             sp2_times, sp2_values, record_every, block)
            elif sync:
                dopri5_run_sync(variant_code, state, t_start, sample_dt, count, p, sp_times, sp_values,
                                sp2_times, sp2_values, rtol, atol, block, _DP_C, _DP_A, _DP_E)
            elif method == "fixed":
                rk4_run(variant_code, state, t_start, dt, count * record_every, p, sp_times, sp_values,
                        record_every, block)
            else:
                dopri5_run(variant_code, state, t_start, sample_dt, count, p, sp_times, sp_values,
                           rtol, atol, block, _DP_C, _DP_A, _DP_E)
            if bar is not None:
                bar.update(count * sample_dt)
    t = np.arange(n_samples + 1, dtype=np.float64) * sample_dt
    setpoints = np.interp(t, sp_times, sp_values)
    n = state_size // 2
    torque = motor_torques(params, records[:, n + 6], setpoints, 1, enabled[0])
    second: dict[str, FloatArray] = {}
    if sync:
        setpoints_2 = np.interp(t, sp2_times, sp2_values)
        second = {"setpoint_2": setpoints_2,
                  "torque_2": motor_torques(params, records[:, n + 7], setpoints_2, 2, enabled[1])}
    return Trajectory(t=t, q=records[:, :n].copy(), qd=records[:, n:].copy(), torque=torque,
                      setpoint=setpoints, variant=variant, params=params, **second,
                      motor_on=np.tile(np.array(enabled, dtype=bool), (t.size, 1)))


class DivergenceError(ArithmeticError):
    """The fixed-step integration blew up: the parameters make the step unstable."""


class FixedStepSimulator:
    """Stepwise RK4 integration for the live twin.

    Parameters
    ----------
    variant : {'exact', 'paper'}
    params : Params, optional
        The shipped defaults if omitted. ``params.drive`` chooses the machine: ``geared``
        (state (14,)) or ``self_synchronised`` (state (16,), a motor per shaft).
    dt : float
        Step in s.

    Attributes
    ----------
    t : float
        Simulation time in s.
    state : ndarray, shape (14,) or (16,)
    torque : float
        Motor torque at the current state and last setpoint, N m (motor 1's).
    torque_2 : float
        Motor 2's torque, N m (0 for the geared drive).
    setpoint, setpoint_2 : float
        The last setpoints of motor 1 and motor 2, rad/s.
    motor_enabled : tuple of bool
        Whether motor 1 and motor 2 are switched on (:meth:`set_motor_enabled`); the geared
        drive's motor 2 does not exist and stays True.
    step_count : int
    """

    def __init__(self, variant: str = "exact", params: Params | None = None, dt: float = DEFAULT_DT) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be > 0 s, got {dt!r}")
        self.variant = check_variant(variant)
        self.params = params if params is not None else load_params()
        self.dt = float(dt)
        self.motor_enabled: tuple[bool, bool] = (True, True)
        self._p = kernel_parameters(self.params, self.motor_enabled)
        self._times = np.array([0.0])
        self._record = np.empty((1, 2 * n_dof(self.params)))
        self.reset()

    @property
    def self_synchronised(self) -> bool:
        """Whether the machine has no gear (two shaft coordinates, two motors)."""
        return is_self_synchronised(self.params)

    def reset(self) -> None:
        """Return to rest at static equilibrium with the shafts at angle 0, ``t = 0``.

        Self-synchronised: shaft 2 at ``-initial_phase_difference``.
        """
        self.state = static_equilibrium(self.variant, self.params)
        self.t = 0.0
        self.step_count = 0
        self.setpoint = 0.0
        self.setpoint_2 = 0.0
        self.torque = 0.0
        self.torque_2 = 0.0
        self._impacts = ImpactStream(self.params)

    def continue_from(self, state: ArrayLike | None = None) -> None:
        """Go on from ``state`` (14,) or (16,) at the current time; default: at rest at static equilibrium."""
        self.state = (static_equilibrium(self.variant, self.params) if state is None
                      else np.array(state, dtype=float))
        self._update_torques()

    def set_params(self, params: Params) -> None:
        """Use ``params`` from the next step on (the state is kept).

        A change of ``drive`` changes the state's size: the machine then goes on from rest at
        static equilibrium at the current time (the shaft speeds cannot be carried over
        from one shaft coordinate to two).
        """
        resized = 2 * n_dof(params) != self.state.size
        self.params = params
        if not is_self_synchronised(params):
            self.motor_enabled = (self.motor_enabled[0], True)
        self._p = kernel_parameters(params, self.motor_enabled)
        self._impacts = ImpactStream(params, self.t)  # the seed's stream from now on
        if resized:
            self._record = np.empty((1, 2 * n_dof(params)))
            self.continue_from(None)

    def set_motor_enabled(self, motor: int, enabled: bool) -> None:
        """Switch motor ``motor`` (1, or 2 of the self-synchronised drive) on or off from the next step.

        A switched-off motor gives no torque whatever its setpoint: its shaft then feels only
        its bearings' friction and the frame, and coasts down.

        Raises
        ------
        ValueError
            ``motor`` is not 1 or 2, or 2 on the geared drive (one motor).
        TypeError
            ``enabled`` is not a bool.
        """
        if isinstance(motor, bool) or motor not in (1, 2):
            raise ValueError(f"motor must be 1 or 2, got {motor!r}")
        if motor == 2 and not self.self_synchronised:
            raise ValueError("motor: motor 2 exists in the self_synchronised drive only; the geared drive "
                             "has motor 1")
        if not isinstance(enabled, (bool, np.bool_)):
            raise TypeError(f"enabled must be a bool, got {enabled!r}")
        flags = list(self.motor_enabled)
        flags[motor - 1] = bool(enabled)
        self.motor_enabled = (flags[0], flags[1])
        self._p = kernel_parameters(self.params, self.motor_enabled)
        self._update_torques()

    def _run(self, t: float, n_steps: int, records: FloatArray | None) -> None:
        """``n_steps`` RK4 steps of the kernel from time ``t`` at the current setpoints; the state
        after each step into ``records`` (n_steps, state size) when given."""
        every, out = (1, records) if records is not None else (n_steps, self._record)
        if self.self_synchronised:
            rk4_run_sync(VARIANT_CODE[self.variant], self.state, t, self.dt, n_steps, self._p,
                         self._times, np.array([self.setpoint]), self._times, np.array([self.setpoint_2]),
                         every, out)
        else:
            rk4_run(VARIANT_CODE[self.variant], self.state, t, self.dt, n_steps, self._p, self._times,
                    np.array([self.setpoint]), every, out)

    def torques_at(self, states: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Motor 1's and motor 2's torques (N m), shape (n,) each, at states (n, 14) or (n, 16)
        and the last setpoints (motor 2's zeros for the geared drive)."""
        states = np.asarray(states, dtype=float)
        n = states.shape[1] // 2
        torque = motor_torques(self.params, states[:, n + 6], self.setpoint, 1, self.motor_enabled[0])
        torque_2 = (motor_torques(self.params, states[:, n + 7], self.setpoint_2, 2, self.motor_enabled[1])
                    if self.self_synchronised else np.zeros(states.shape[0]))
        return torque, torque_2

    def _update_torques(self) -> None:
        torque, torque_2 = self.torques_at(self.state[np.newaxis])
        self.torque, self.torque_2 = float(torque[0]), float(torque_2[0])

    def advance(self, n_steps: int, setpoint: float, setpoint_2: float | None = None,
                states_out: FloatArray | None = None) -> None:
        """Integrate ``n_steps`` steps with the motor no-load speed ``setpoint`` (rad/s).

        ``setpoint_2``: motor 2's of the self-synchronised drive (rad/s); ``None`` puts both
        motors on one supply, ``setpoint * omega_2 / omega`` (ignored by the geared drive).
        ``states_out``: C-contiguous (n_steps, state size) that receives the state after each
        step (so a simulator tick's instants come out of one call).

        Raises
        ------
        DivergenceError
            The fixed step is unstable for these parameters (a non-finite state or a division
            by zero); the state, time and step count are those before the call.

        The material's random impacts (:mod:`vibsep_core.impacts`) are applied at the first step
        boundary at or after their time.
        """
        if n_steps < 1:
            return
        if states_out is not None and (states_out.shape != (n_steps, self.state.size)
                                       or not states_out.flags.c_contiguous):
            raise ValueError(f"states_out: must be a C-contiguous ({n_steps}, {self.state.size}) array, got "
                             f"shape {states_out.shape}")
        second = default_setpoint_2(self.params, setpoint) if setpoint_2 is None else setpoint_2
        for value in (setpoint, second):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"setpoint must be a finite speed >= 0 rad/s, got {value!r}")
        self.setpoint = float(setpoint)
        self.setpoint_2 = float(second) if self.self_synchronised else 0.0
        before = self.state.copy()
        impacts = self._impacts
        try:
            done = 0
            while done < n_steps:
                now = (self.step_count + done) * self.dt
                until = math.ceil((impacts.next_time - now) / self.dt - 1e-9) if impacts.active else n_steps
                if until <= 0:
                    apply_impulse(self.variant, self.state, self.params, impacts.next_size)
                    impacts.advance()
                    continue
                count = min(until, n_steps - done)
                self._run(now, count, None if states_out is None else states_out[done:done + count])
                done += count
        except ArithmeticError as error:
            self.state[:] = before
            raise DivergenceError(f"the step diverged at t = {self.t:.6f} s ({error}); state kept") from None
        if not math.isfinite(float(self.state.sum())):
            self.state[:] = before
            raise DivergenceError(f"the step diverged at t = {self.t:.6f} s (a non-finite state); state kept")
        self.step_count += n_steps
        self.t = self.step_count * self.dt
        self._update_torques()
