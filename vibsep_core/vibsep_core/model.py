"""Numeric equations of motion of the separator and the frame's kinematics.

State vector ``s`` of shape (14,): ``q = s[:7] = (x, y, z, psi, theta, phi, phi_d)`` in m and
rad, then ``q_dot = s[7:]``. The paper frame has +x pointing down (gravity) and z along the
shaft axes. The equations come from :mod:`vibsep_core.derivation` via the generated module
:mod:`vibsep_core._generated`.

The ``self_synchronised`` drive (``params.drive``; no gear, a motor per shaft) has eight
coordinates, state (16,): ``q = s[:8] = (x, y, z, psi, theta, phi, phi_1, phi_2)`` with shaft 2
turning at ``-phi_2``, so that ``delta = phi_1 - phi_2`` is the phase difference the gear
holds at ``gear_phase_error``. The functions taking ``params`` pick the drive from it;
:func:`n_dof` and :func:`coordinates` give the sizes.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from . import _generated, lazy_numba as numba  # numba.njit, with numba imported at the first kernel call
from .arrays import FloatArray
from .motor import INDUCTION, LINEAR, motor_law
from .names import COORDINATE_NAMES, SYNC_COORDINATE_NAMES, VARIANTS as VARIANTS  # re-exported: the nodes import it
from .params import Params

COORDINATES = COORDINATE_NAMES
FRAME_COORDINATES = COORDINATES[:6]
N_DOF = 7
STATE_SIZE = 2 * N_DOF
#: Coordinates and state size of the ``self_synchronised`` drive.
SYNC_COORDINATES = SYNC_COORDINATE_NAMES
SYNC_N_DOF = 8
SYNC_STATE_SIZE = 2 * SYNC_N_DOF

#: Integer code of each variant for the compiled kernels. Kernels branch on it rather than
#: take the generated function as an argument: numba cannot cache a kernel compiled for a
#: function-typed argument, and recompiling costs seconds at every start.
VARIANT_CODE = {variant: code for code, variant in enumerate(VARIANTS)}
ENERGY = {variant: getattr(_generated, f"energy_{variant}") for variant in VARIANTS}
_PAPER = VARIANT_CODE["paper"]


ENERGY_SYNC = {variant: getattr(_generated, f"energy_{variant}_sync") for variant in VARIANTS}

#: Where the drive's block starts in the kernel parameter vector, after the generated constants:
#: motor law code, motor 1 ``(T_s, omega, T_k, s_k)``, motor 2 ``(T_s_2, omega_2, T_k_2, s_k_2)``,
#: the torsional coupling ``k_t`` and its relaxed twist ``gear_phase_error``, whether motor 1
#: and motor 2 are switched on (1.0 or 0.0; an off motor gives no torque), and each shaft's
#: bearing friction ``(bearing_friction_torque, bearing_viscous_friction)``.
DRIVE_OFFSET = _generated.KERNEL_PARAMETER_COUNT
_MOTOR_CODE, _MOTOR_1, _MOTOR_2, _K_T, _DELTA_0, _ON_1, _ON_2, _COULOMB, _VISCOUS = (
    DRIVE_OFFSET + i for i in (0, 1, 5, 9, 10, 11, 12, 13, 14))
_DRIVE_BLOCK_SIZE = 15
#: Speed (rad/s) over which the Coulomb bearing friction is smoothed, ``T_c tanh(speed / scale)``:
#: well below any running speed (the torque is within 1e-8 of ``T_c`` from 1 rad/s on), and wide
#: enough that its slope ``T_c / scale`` leaves the default RK4 step far inside its stability.
FRICTION_SPEED_SCALE = 0.1
#: Length of the parameter vector the compiled kernels read (:func:`kernel_parameters`).
KERNEL_PARAMETER_COUNT = DRIVE_OFFSET + _DRIVE_BLOCK_SIZE
_CONSTANTS = {name: getattr(_generated, f"constants_{name}") for name in _generated.CONSTANT_OFFSET}
_MOTOR_CODES = {"linear": LINEAR, "induction": INDUCTION}


def kernel_parameters(params: Params, motor_enabled: tuple[bool, bool] = (True, True)) -> FloatArray:
    """Parameter vector of the compiled kernels, shape (:data:`KERNEL_PARAMETER_COUNT`,).

    The 52 entries of :meth:`Params.as_vector`, then the terms of each variant's equations
    (both drives) that depend on the parameters only (``sin(beta)``, products of stiffnesses
    and fault factors, ...): computed here once per parameter set instead of at every
    evaluation; then the drive's block (:data:`DRIVE_OFFSET`): the motors, the coupling and
    ``motor_enabled`` (motor 1, motor 2): a switched-off motor gives no torque.
    """
    p = params.as_vector()
    vector = np.empty(KERNEL_PARAMETER_COUNT)
    vector[:p.size] = p
    for name, constants in _CONSTANTS.items():
        values = constants(p)
        offset = _generated.CONSTANT_OFFSET[name]
        vector[offset:offset + values.size] = values
    vector[DRIVE_OFFSET:] = (
        _MOTOR_CODES[params.motor_model], params.T_s, params.omega, params.T_k, params.s_k,
        params.T_s_2, params.omega_2, params.T_k_2, params.s_k_2, params.k_t, params.gear_phase_error,
        float(motor_enabled[0]), float(motor_enabled[1]), params.bearing_friction_torque,
        params.bearing_viscous_friction)
    return vector


def check_motor_enabled(params: Params, motor_enabled: bool | tuple[bool, bool]) -> tuple[bool, bool]:
    """``motor_enabled`` as (motor 1, motor 2); one bool switches every motor of the drive.

    The geared drive has motor 1 only: motor 2 is reported on (it has no torque to give).

    Raises
    ------
    TypeError
        If an entry is not a bool.
    ValueError
        If the geared drive is asked to switch off motor 2, or not two entries are given.
    """
    values = (motor_enabled, motor_enabled) if isinstance(motor_enabled, (bool, np.bool_)) else tuple(motor_enabled)
    if len(values) != 2:
        raise ValueError(f"motor_enabled must be a bool or (motor 1, motor 2), got {motor_enabled!r}")
    if not all(isinstance(value, (bool, np.bool_)) for value in values):
        raise TypeError(f"motor_enabled must hold bools (True: on), got {motor_enabled!r}")
    first, second = bool(values[0]), bool(values[1])
    if not is_self_synchronised(params):
        if not second and not isinstance(motor_enabled, (bool, np.bool_)):
            raise ValueError("motor_enabled: motor 2 exists in the self_synchronised drive only; "
                             "the geared drive has motor 1")
        second = True
    return first, second


def is_self_synchronised(params: Params) -> bool:
    """Whether ``params`` describe the ungeared machine (eight coordinates)."""
    return params.drive == "self_synchronised"


def n_dof(params: Params) -> int:
    """Number of generalised coordinates of ``params``' drive: 7 geared, 8 self-synchronised."""
    return SYNC_N_DOF if is_self_synchronised(params) else N_DOF


def coordinates(params: Params) -> tuple[str, ...]:
    """Names of the generalised coordinates of ``params``' drive, in state order."""
    return SYNC_COORDINATES if is_self_synchronised(params) else COORDINATES


@numba.njit(cache=True, inline="always")
def motor_1_torque(p: FloatArray, speed: float, setpoint: float) -> float:
    """Torque (N m) of motor 1 (the geared drive's only motor) at shaft speed ``speed``."""
    return float(p[_ON_1]) * motor_law(int(p[_MOTOR_CODE]), speed, setpoint, p[_MOTOR_1], p[_MOTOR_1 + 1],
                                       p[_MOTOR_1 + 2], p[_MOTOR_1 + 3])


@numba.njit(cache=True, inline="always")
def motor_2_torque(p: FloatArray, speed: float, setpoint: float) -> float:
    """Torque (N m) of motor 2 of the self-synchronised drive on ``phi_2``."""
    return float(p[_ON_2]) * motor_law(int(p[_MOTOR_CODE]), speed, setpoint, p[_MOTOR_2], p[_MOTOR_2 + 1],
                                       p[_MOTOR_2 + 2], p[_MOTOR_2 + 3])


@numba.njit(cache=True, inline="always")
def bearing_friction(coulomb: float, viscous: float, speed: float) -> float:
    """Friction torque (N m) of one shaft's bearings at its speed relative to the frame (rad/s).

    ``coulomb tanh(speed / FRICTION_SPEED_SCALE) + viscous speed``, with ``coulomb`` in N m and
    ``viscous`` in N m s; it opposes the rotation (the generalised force is minus this).
    """
    ratio = speed / FRICTION_SPEED_SCALE
    # tanh is 1.0 to the last bit from 19.1 on: the running machine skips its cost (5 % of a step).
    smooth = math.tanh(ratio) if abs(ratio) < 20.0 else math.copysign(1.0, ratio)
    return coulomb * smooth + viscous * speed


def motor_torques(params: Params, speed: ArrayLike, setpoint: ArrayLike, motor: int = 1,
                  enabled: bool = True) -> FloatArray:
    """Torque (N m) of motor ``motor`` (1 or 2) at shaft speeds and setpoints (arrays, rad/s).

    The law of :func:`vibsep_core.motor.motor_law`, evaluated with numpy (the same arithmetic);
    zeros for a switched-off motor (``enabled`` False).
    """
    speeds = np.asarray(speed, dtype=float)
    setpoints = np.asarray(setpoint, dtype=float)
    if not enabled:
        off: FloatArray = np.zeros(np.broadcast(speeds, setpoints).shape)
        return off
    if motor == 1:
        stall, no_load, breakdown, slip = params.T_s, params.omega, params.T_k, params.s_k
    else:
        stall, no_load, breakdown, slip = params.T_s_2, params.omega_2, params.T_k_2, params.s_k_2
    if params.motor_model == "induction":
        slip_speed = setpoints - speeds
        breakdown_speed = slip * no_load
        torque: FloatArray = 2.0 * breakdown * slip_speed * breakdown_speed / (
            slip_speed * slip_speed + breakdown_speed * breakdown_speed)
        return torque
    linear: FloatArray = stall / no_load * (setpoints - speeds)
    return linear


# Inlined into their callers (numba IR): a call level passes every array as seven machine words
# and takes references to the slices; the two levels cost ~1000 of ~12700 instructions per
# RK4 step (callgrind). The generated kernels stay calls: inlining four copies is code bloat.
@numba.njit(cache=True, inline="always")
def dynamics(variant_code: int, q: FloatArray, q_dot: FloatArray, p: FloatArray, mass: FloatArray,
             force: FloatArray) -> None:
    """Fill ``mass`` (7, 7) and ``force`` (7,) from the generated code of one variant.

    ``force`` includes the bearing friction of both shafts on ``phi_d`` (shaft 2 turns at
    ``-phi_d``: its friction opposes ``phi_d_dot`` alike); not the motor. ``p`` is the vector
    of :func:`kernel_parameters`; another length raises ``ValueError`` (the generated code would
    read past the end of a bare :meth:`Params.as_vector`).
    """
    if p.shape[0] != KERNEL_PARAMETER_COUNT:
        raise ValueError("p must be the kernel parameter vector of model.kernel_parameters")
    if variant_code == _PAPER:
        _generated.dynamics_paper(q, q_dot, p, mass, force)
    else:
        _generated.dynamics_exact(q, q_dot, p, mass, force)
    force[6] -= 2.0 * bearing_friction(p[_COULOMB], p[_VISCOUS], q_dot[6])


@numba.njit(cache=True, inline="always")  # see dynamics
def dynamics_sync(variant_code: int, q: FloatArray, q_dot: FloatArray, p: FloatArray, mass: FloatArray,
                  force: FloatArray) -> None:
    """:func:`dynamics` of the self-synchronised drive: ``mass`` (8, 8), ``force`` (8,).

    ``force`` includes the torsional coupling ``-k_t (phi_1 - phi_2 - gear_phase_error)`` on
    ``phi_1`` and its reaction on ``phi_2``, and each shaft's bearing friction on its own
    coordinate; not the motors.
    """
    if p.shape[0] != KERNEL_PARAMETER_COUNT:
        raise ValueError("p must be the kernel parameter vector of model.kernel_parameters")
    if variant_code == _PAPER:
        _generated.dynamics_paper_sync(q, q_dot, p, mass, force)
    else:
        _generated.dynamics_exact_sync(q, q_dot, p, mass, force)
    coupling = p[_K_T] * (q[6] - q[7] - p[_DELTA_0])
    force[6] -= coupling + bearing_friction(p[_COULOMB], p[_VISCOUS], q_dot[6])
    force[7] += coupling - bearing_friction(p[_COULOMB], p[_VISCOUS], q_dot[7])


def check_variant(variant: str) -> str:
    """Return ``variant`` if it is a known kinematic variant, else raise ``ValueError``."""
    if variant not in VARIANTS:
        raise ValueError(f"model variant must be one of {', '.join(VARIANTS)}, got {variant!r}")
    return variant


@numba.njit(cache=True, fastmath=True)
def solve_mass_matrix(mass: FloatArray, rhs: FloatArray, out: FloatArray, work: FloatArray) -> None:
    """Solve ``mass @ out = rhs`` for the separator's mass matrix (7, 7).

    The translational block of the mass matrix is ``m I`` with ``m = M + 2 M_d`` (every
    body translates with the frame), so the translations are eliminated first and the
    remaining 4 x 4 Schur complement is solved by Cholesky: a third of the work of a full
    7 x 7 factorisation. ``work`` is a (4, 5) scratch array. A Schur complement that is not
    positive definite (an impossible mass matrix) gives NaN accelerations.
    """
    inverse_mass = 1.0 / mass[0, 0]
    for i in range(4):
        value = rhs[3 + i]
        for k in range(3):
            value -= mass[3 + i, k] * rhs[k] * inverse_mass
        work[i, 4] = value
        for j in range(i + 1):
            value = mass[3 + i, 3 + j]
            for k in range(3):
                value -= mass[3 + i, k] * mass[k, 3 + j] * inverse_mass
            work[i, j] = value
    for j in range(4):
        diagonal = work[j, j]
        for k in range(j):
            diagonal -= work[j, k] * work[j, k]
        diagonal = math.sqrt(diagonal) if diagonal > 0.0 else math.nan
        work[j, j] = diagonal
        for i in range(j + 1, 4):
            value = work[i, j]
            for k in range(j):
                value -= work[i, k] * work[j, k]
            work[i, j] = value / diagonal
    for i in range(4):
        value = work[i, 4]
        for k in range(i):
            value -= work[i, k] * work[k, 4]
        work[i, 4] = value / work[i, i]
    for i in range(3, -1, -1):
        value = work[i, 4]
        for k in range(i + 1, 4):
            value -= work[k, i] * out[3 + k]
        out[3 + i] = value / work[i, i]
    for k in range(3):
        value = rhs[k]
        for j in range(4):
            value -= mass[k, 3 + j] * out[3 + j]
        out[k] = value * inverse_mass


@numba.njit(cache=True, fastmath=True)
def solve_mass_matrix_sync(mass: FloatArray, rhs: FloatArray, out: FloatArray, work: FloatArray) -> None:
    """:func:`solve_mass_matrix` for the self-synchronised drive's (8, 8) mass matrix: the same
    structure, its Schur complement 5 x 5 (``work`` (5, 6)). A copy with the sizes as constants:
    numba unrolls the fixed loops (a size read from ``work`` costs the geared RK4 step 30 %).
    """
    inverse_mass = 1.0 / mass[0, 0]
    for i in range(5):
        value = rhs[3 + i]
        for k in range(3):
            value -= mass[3 + i, k] * rhs[k] * inverse_mass
        work[i, 5] = value
        for j in range(i + 1):
            value = mass[3 + i, 3 + j]
            for k in range(3):
                value -= mass[3 + i, k] * mass[k, 3 + j] * inverse_mass
            work[i, j] = value
    for j in range(5):
        diagonal = work[j, j]
        for k in range(j):
            diagonal -= work[j, k] * work[j, k]
        diagonal = math.sqrt(diagonal) if diagonal > 0.0 else math.nan
        work[j, j] = diagonal
        for i in range(j + 1, 5):
            value = work[i, j]
            for k in range(j):
                value -= work[i, k] * work[j, k]
            work[i, j] = value / diagonal
    for i in range(5):
        value = work[i, 5]
        for k in range(i):
            value -= work[i, k] * work[k, 5]
        work[i, 5] = value / work[i, i]
    for i in range(4, -1, -1):
        value = work[i, 5]
        for k in range(i + 1, 5):
            value -= work[k, i] * out[3 + k]
        out[3 + i] = value / work[i, i]
    for k in range(3):
        value = rhs[k]
        for j in range(5):
            value -= mass[k, 3 + j] * out[3 + j]
        out[k] = value * inverse_mass


@numba.njit(cache=True, inline="always")  # see dynamics
def state_derivative(variant_code: int, state: FloatArray, p: FloatArray, setpoint: float, work: Work,
                     out: FloatArray) -> float:
    """Write ``d(state)/dt`` into ``out`` (14,); return the motor torque in N m.

    ``work`` is the scratch space of :func:`new_work`.
    """
    mass, force, scratch = work
    dynamics(variant_code, state[:7], state[7:], p, mass, force)
    torque = motor_1_torque(p, state[13], setpoint)
    force[6] += torque
    for i in range(7):
        out[i] = state[7 + i]
    solve_mass_matrix(mass, force, out[7:], scratch)
    return torque


@numba.njit(cache=True, inline="always")  # see dynamics
def state_derivative_sync(variant_code: int, state: FloatArray, p: FloatArray, setpoint: float,
                          setpoint_2: float, work: Work, out: FloatArray) -> float:
    """:func:`state_derivative` of the self-synchronised drive: ``state``, ``out`` (16,).

    Motor 1 drives ``phi_1`` at ``setpoint``, motor 2 ``phi_2`` at ``setpoint_2`` (rad/s);
    ``work`` is :func:`new_work_sync`'s. Returns motor 1's torque, N m.
    """
    mass, force, scratch = work
    dynamics_sync(variant_code, state[:8], state[8:], p, mass, force)
    torque = motor_1_torque(p, state[14], setpoint)
    force[6] += torque
    force[7] += motor_2_torque(p, state[15], setpoint_2)
    for i in range(8):
        out[i] = state[8 + i]
    solve_mass_matrix_sync(mass, force, out[8:], scratch)
    return torque


#: Scratch space of :func:`state_derivative`: mass (7, 7), force (7,) and solver (4, 5) arrays.
Work = tuple[FloatArray, FloatArray, FloatArray]


@numba.njit(cache=True)
def new_work() -> Work:
    """Scratch arrays for :func:`state_derivative`: mass (7, 7), force (7,), solver (4, 5)."""
    return np.empty((7, 7)), np.empty(7), np.empty((4, 5))


@numba.njit(cache=True)
def new_work_sync() -> Work:
    """Scratch arrays for :func:`state_derivative_sync`: mass (8, 8), force (8,), solver (5, 6)."""
    return np.empty((8, 8)), np.empty(8), np.empty((5, 6))


def accelerations(variant: str, state: ArrayLike, params: Params, setpoint: float,
                  setpoint_2: float | None = None) -> FloatArray:
    """Generalised accelerations ``q_ddot`` (7,) in m/s^2 and rad/s^2; (8,) self-synchronised.

    Parameters
    ----------
    variant : {'paper', 'exact'}
    state : array_like, shape (14,) or, for the self-synchronised drive, (16,)
    params : Params
    setpoint : float
        Motor no-load speed in rad/s.
    setpoint_2 : float, optional
        Motor 2's (self-synchronised drive), rad/s; default ``setpoint * omega_2 / omega``
        (both motors on one supply).
    """
    code = VARIANT_CODE[check_variant(variant)]
    values = _state(state, params)
    p = kernel_parameters(params)
    out = np.empty(values.size)
    if is_self_synchronised(params):
        second = default_setpoint_2(params, setpoint) if setpoint_2 is None else float(setpoint_2)
        state_derivative_sync(code, values, p, float(setpoint), second, new_work_sync(), out)
    else:
        state_derivative(code, values, p, float(setpoint), new_work(), out)
    return out[values.size // 2:]


def default_setpoint_2(params: Params, setpoint: float) -> float:
    """Motor 2's setpoint when only motor 1's is given: both motors on one supply, rad/s.

    A supply voltage (DC) or frequency (induction) scales each motor's no-load speed alike:
    motor 2 runs at ``setpoint * omega_2 / omega``; at ``setpoint = omega`` that is ``omega_2``.
    """
    return float(setpoint) * params.omega_2 / params.omega


def _state(state: ArrayLike, params: Params) -> FloatArray:
    """``state`` as a float array of the size of ``params``' drive; ValueError otherwise."""
    values = np.asarray(state, dtype=float)
    size = 2 * n_dof(params)
    if values.shape != (size,):
        raise ValueError(f"state must have shape ({size},) for drive {params.drive}, got {values.shape}")
    return values


def mass_matrix(variant: str, q: ArrayLike, params: Params) -> FloatArray:
    """Mass matrix ``M(q)`` of shape (7, 7) (geared) or (8, 8) in kg, kg m and kg m^2."""
    code = VARIANT_CODE[check_variant(variant)]
    n = n_dof(params)
    mass = np.empty((n, n))
    kernel = dynamics_sync if n == SYNC_N_DOF else dynamics
    kernel(code, np.asarray(q, dtype=float), np.zeros(n), kernel_parameters(params), mass, np.empty(n))
    return mass


def generalized_forces(variant: str, state: ArrayLike, params: Params) -> FloatArray:
    """Forces ``-h - dPi/dq - dPhi/dq_dot`` (7,) or (8,) with the bearing friction, without the
    motor torques, N and N m."""
    return _forces(VARIANT_CODE[check_variant(variant)], _state(state, params), kernel_parameters(params))


def _forces(variant_code: int, state: FloatArray, p: FloatArray) -> FloatArray:
    """:func:`generalized_forces` for a parameter vector ``p`` (built once by the callers).

    The drive follows from the size of ``state``: 14 geared, 16 self-synchronised.
    """
    n = state.shape[0] // 2
    force = np.empty(n)
    kernel = dynamics_sync if n == SYNC_N_DOF else dynamics
    kernel(variant_code, state[:n], state[n:], p, np.empty((n, n)), force)
    return force


def total_energy(variant: str, state: ArrayLike, params: Params) -> float:
    """Kinetic energy plus spring and unbalance-gravity potential, J.

    For the self-synchronised drive with the torsional coupling plus its
    ``1/2 k_t (phi_1 - phi_2 - gear_phase_error)^2``.
    """
    values = _state(state, params)
    n = values.size // 2
    if n == SYNC_N_DOF:
        twist = values[6] - values[7] - params.gear_phase_error
        return float(ENERGY_SYNC[check_variant(variant)](values[:n], values[n:], params.as_vector())
                     + 0.5 * params.k_t * twist**2)
    return float(ENERGY[check_variant(variant)](values[:n], values[n:], params.as_vector()))


def static_equilibrium(variant: str, params: Params, phi_d: float = 0.0) -> FloatArray:
    """State (14,) at rest where the springs balance the unbalances' weight.

    The shafts are held at angle ``phi_d`` (rad); the six frame coordinates are solved for.
    Self-synchronised drive: state (16,), shaft 1 at ``phi_1 = phi_d`` and shaft 2 at
    ``phi_2 = phi_d - initial_phase_difference``.
    """
    variant_code = VARIANT_CODE[check_variant(variant)]
    p = kernel_parameters(params)
    n = n_dof(params)
    state = np.zeros(2 * n)
    state[6] = phi_d
    if n == SYNC_N_DOF:
        state[7] = phi_d - params.initial_phase_difference
    # Newton's method on the frame's static forces with the stiffness of the start kept (chord
    # method): the spring forces are nearly linear, so each iteration still gains digits, and
    # one finite-difference stiffness (14 force evaluations) instead of one per iteration
    # halves the cost of a short run's start.
    stiffness = _force_jacobian(variant_code, state, p, 0, _STIFFNESS_STEP)[:6, :6]
    for _ in range(50):
        residual = _forces(variant_code, state, p)[:6]
        correction = np.linalg.solve(stiffness, residual)
        state[:6] += correction
        if np.max(np.abs(correction)) < 1e-15:
            return state
    raise ValueError("no static equilibrium found: Newton's method did not converge")


_STIFFNESS_STEP = 1e-7  # m and rad
_DAMPING_STEP = 1e-6  # m/s and rad/s


def _force_jacobian(variant_code: int, state: ArrayLike, p: FloatArray, offset: int, step: float) -> FloatArray:
    """``-d(force)/d(state[offset:offset + n])`` (n, n) by central differences (n = size / 2)."""
    state = np.asarray(state, dtype=float)
    n = state.shape[0] // 2
    columns = []
    for k in range(offset, offset + n):
        ahead, behind = state.copy(), state.copy()
        ahead[k] += step
        behind[k] -= step
        columns.append((_forces(variant_code, behind, p) - _forces(variant_code, ahead, p)) / (2 * step))
    return np.column_stack(columns)


def stiffness_matrix(variant: str, state: ArrayLike, params: Params) -> FloatArray:
    """Tangent stiffness ``-d(force)/dq`` (n, n) at ``state``, N/m, N and N m/rad."""
    return _force_jacobian(VARIANT_CODE[check_variant(variant)], _state(state, params),
                           kernel_parameters(params), 0, _STIFFNESS_STEP)


def damping_matrix(variant: str, state: ArrayLike, params: Params) -> FloatArray:
    """Tangent damping ``-d(force)/dq_dot`` (n, n) at ``state``, N s/m, N s and N m s."""
    return _force_jacobian(VARIANT_CODE[check_variant(variant)], _state(state, params),
                           kernel_parameters(params), n_dof(params), _DAMPING_STEP)


def frame_rotation(variant: str, angles: ArrayLike) -> FloatArray:
    """Rotation matrices of the frame, local to fixed, for ``angles = (psi, theta, phi)``.

    Parameters
    ----------
    variant : {'paper', 'exact'}
        ``paper`` is the small-angle matrix of Eq. 9 (not orthogonal), ``exact`` is
        ``Rx(psi) Ry(theta) Rz(phi)``.
    angles : array_like, shape (..., 3)
        rad.

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    angles = np.asarray(angles, dtype=float)
    psi, theta, phi = angles[..., 0], angles[..., 1], angles[..., 2]
    rotation = np.empty((*angles.shape[:-1], 3, 3))
    if check_variant(variant) == "paper":
        rotation[...] = np.eye(3)
        rotation[..., 0, 1], rotation[..., 0, 2] = -phi, theta
        rotation[..., 1, 0], rotation[..., 1, 2] = phi, -psi
        rotation[..., 2, 0], rotation[..., 2, 1] = -theta, psi
        return rotation
    cx, sx, cy, sy = np.cos(psi), np.sin(psi), np.cos(theta), np.sin(theta)
    cz, sz = np.cos(phi), np.sin(phi)
    rotation[..., 0, 0], rotation[..., 0, 1], rotation[..., 0, 2] = cy * cz, -cy * sz, sy
    rotation[..., 1, 0] = cx * sz + sx * sy * cz
    rotation[..., 1, 1] = cx * cz - sx * sy * sz
    rotation[..., 1, 2] = -sx * cy
    rotation[..., 2, 0] = sx * sz - cx * sy * cz
    rotation[..., 2, 1] = sx * cz + cx * sy * sz
    rotation[..., 2, 2] = cx * cy
    return rotation


def body_points(variant: str, q: ArrayLike, local_points: ArrayLike) -> FloatArray:
    """Positions in the fixed paper frame, m, of frame-fixed points.

    A point's position at rest is its local position: the frame's centre of mass is the
    origin at static equilibrium.

    Parameters
    ----------
    q : array_like, shape (..., 7) or (..., 6)
        Coordinates, one set per sample.
    local_points : array_like, shape (n, 3)
        Points in frame coordinates, m.

    Returns
    -------
    ndarray, shape (..., n, 3)
    """
    q = np.asarray(q, dtype=float)
    rotation = frame_rotation(variant, q[..., 3:6])
    local = np.asarray(local_points, dtype=float)
    positions: FloatArray = q[..., None, :3] + np.einsum("...ij,nj->...ni", rotation, local)
    return positions


def body_point_velocities(variant: str, state: ArrayLike, local_points: ArrayLike) -> FloatArray:
    """Velocities (n, 3) in m/s of frame-fixed points, by differentiating :func:`body_points`.

    The rotation rate is a central difference of the rotation along ``q_dot``: exact for the
    linear ``paper`` matrix, about 1e-14 relative error for ``exact``.
    """
    state = np.asarray(state, dtype=float)
    q, q_dot = state[:7], state[7:]
    step = 1e-7
    ahead = frame_rotation(variant, q[3:6] + step * q_dot[3:6])
    behind = frame_rotation(variant, q[3:6] - step * q_dot[3:6])
    rotation_rate = (ahead - behind) / (2 * step)
    return q_dot[:3] + np.asarray(local_points, dtype=float) @ rotation_rate.T


def default_sifting_grid(params: Params, x_s: float | None = None) -> FloatArray:
    """The default sifting-surface points (9, 3) in frame coordinates, m.

    A 3 x 3 grid over the spring footprint, ``y`` in ``(-y_1, 0, y_1)`` and ``z`` in
    ``(-z_1, 0, z_1)``, in the plane ``x = x_s`` (default ``x_1``, the springs' plane).
    """
    plane = params.x_1 if x_s is None else float(x_s)
    return np.array([[plane, y, z] for y in (-params.y_1, 0.0, params.y_1)
                     for z in (-params.z_1, 0.0, params.z_1)])
