"""Numeric equations of motion of the separator and the frame's kinematics.

State vector ``s`` of shape (14,): ``q = s[:7] = (x, y, z, psi, theta, phi, phi_d)`` in m and
rad, then ``q_dot = s[7:]``. The paper frame has +x pointing down (gravity) and z along the
shaft axes. The equations come from :mod:`vibsep_core.derivation` via the generated module
:mod:`vibsep_core._generated`.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike

from . import _generated
from .arrays import FloatArray
from .motor import motor_torque
from .names import COORDINATE_NAMES, VARIANTS as VARIANTS  # re-exported: the nodes import it from here
from .params import PARAM_INDEX, Params

COORDINATES = COORDINATE_NAMES
FRAME_COORDINATES = COORDINATES[:6]
N_DOF = 7
STATE_SIZE = 2 * N_DOF

_T_S = PARAM_INDEX["T_s"]
_OMEGA = PARAM_INDEX["omega"]

#: Integer code of each variant for the compiled kernels. Kernels branch on it rather than
#: take the generated function as an argument: numba cannot cache a kernel compiled for a
#: function-typed argument, and recompiling costs seconds at every start.
VARIANT_CODE = {variant: code for code, variant in enumerate(VARIANTS)}
ENERGY = {variant: getattr(_generated, f"energy_{variant}") for variant in VARIANTS}
_PAPER = VARIANT_CODE["paper"]


#: Length of the parameter vector the compiled kernels read (:func:`kernel_parameters`).
KERNEL_PARAMETER_COUNT = _generated.KERNEL_PARAMETER_COUNT
_CONSTANTS = {variant: getattr(_generated, f"constants_{variant}") for variant in VARIANTS}


def kernel_parameters(params: Params) -> FloatArray:
    """Parameter vector of the compiled kernels, shape (:data:`KERNEL_PARAMETER_COUNT`,).

    The 47 entries of :meth:`Params.as_vector`, then the terms of each variant's equations
    that depend on the parameters only (``sin(beta)``, products of stiffnesses and fault
    factors, ...): computed here once per parameter set instead of at every evaluation.
    """
    p = params.as_vector()
    vector = np.empty(KERNEL_PARAMETER_COUNT)
    vector[:p.size] = p
    for variant, constants in _CONSTANTS.items():
        values = constants(p)
        offset = _generated.CONSTANT_OFFSET[variant]
        vector[offset:offset + values.size] = values
    return vector


# Inlined into their callers (numba IR): a call level passes every array as seven machine words
# and takes references to the slices; the two levels cost ~1000 of ~12700 instructions per
# RK4 step (callgrind). The generated kernels stay calls: inlining four copies is code bloat.
@numba.njit(cache=True, inline="always")
def dynamics(variant_code: int, q: FloatArray, q_dot: FloatArray, p: FloatArray, mass: FloatArray,
             force: FloatArray) -> None:
    """Fill ``mass`` (7, 7) and ``force`` (7,) from the generated code of one variant.

    ``p`` is the vector of :func:`kernel_parameters`; another length raises ``ValueError``
    (the generated code would read past the end of a bare :meth:`Params.as_vector`).
    """
    if p.shape[0] != KERNEL_PARAMETER_COUNT:
        raise ValueError("p must be the kernel parameter vector of model.kernel_parameters")
    if variant_code == _PAPER:
        _generated.dynamics_paper(q, q_dot, p, mass, force)
    else:
        _generated.dynamics_exact(q, q_dot, p, mass, force)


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


@numba.njit(cache=True, inline="always")  # see dynamics
def state_derivative(variant_code: int, state: FloatArray, p: FloatArray, setpoint: float, work: Work,
                     out: FloatArray) -> float:
    """Write ``d(state)/dt`` into ``out`` (14,); return the motor torque in N m.

    ``work`` is the scratch space of :func:`new_work`.
    """
    mass, force, scratch = work
    dynamics(variant_code, state[:7], state[7:], p, mass, force)
    torque = motor_torque(state[13], setpoint, p[_T_S], p[_OMEGA])
    force[6] += torque
    for i in range(7):
        out[i] = state[7 + i]
    solve_mass_matrix(mass, force, out[7:], scratch)
    return torque  # type: ignore[no-any-return]  # numpy types an array's element as Any


#: Scratch space of :func:`state_derivative`: mass (7, 7), force (7,) and solver (4, 5) arrays.
Work = tuple[FloatArray, FloatArray, FloatArray]


@numba.njit(cache=True)
def new_work() -> Work:
    """Scratch arrays for :func:`state_derivative`: mass (7, 7), force (7,), solver (4, 5)."""
    return np.empty((7, 7)), np.empty(7), np.empty((4, 5))


def accelerations(variant: str, state: ArrayLike, params: Params, setpoint: float) -> FloatArray:
    """Generalised accelerations ``q_ddot`` (7,) in m/s^2 and rad/s^2.

    Parameters
    ----------
    variant : {'paper', 'exact'}
    state : array_like, shape (14,)
    params : Params
    setpoint : float
        Motor no-load speed in rad/s.
    """
    out = np.empty(STATE_SIZE)
    state_derivative(VARIANT_CODE[check_variant(variant)], np.asarray(state, dtype=float),
                     kernel_parameters(params), float(setpoint), new_work(), out)
    return out[7:]


def mass_matrix(variant: str, q: ArrayLike, params: Params) -> FloatArray:
    """Mass matrix ``M(q)`` of shape (7, 7) in kg, kg m and kg m^2."""
    mass = np.empty((7, 7))
    dynamics(VARIANT_CODE[check_variant(variant)], np.asarray(q, dtype=float), np.zeros(7),
             kernel_parameters(params), mass, np.empty(7))
    return mass


def generalized_forces(variant: str, state: ArrayLike, params: Params) -> FloatArray:
    """Forces ``-h - dPi/dq - dPhi/dq_dot`` (7,) without the motor torque, N and N m."""
    return _forces(VARIANT_CODE[check_variant(variant)], np.asarray(state, dtype=float),
                   kernel_parameters(params))


def _forces(variant_code: int, state: FloatArray, p: FloatArray) -> FloatArray:
    """:func:`generalized_forces` for a parameter vector ``p`` (built once by the callers)."""
    force = np.empty(7)
    dynamics(variant_code, state[:7], state[7:], p, np.empty((7, 7)), force)
    return force


def total_energy(variant: str, state: ArrayLike, params: Params) -> float:
    """Kinetic energy plus spring and unbalance-gravity potential, J."""
    state = np.asarray(state, dtype=float)
    return float(ENERGY[check_variant(variant)](state[:7], state[7:], params.as_vector()))


def static_equilibrium(variant: str, params: Params, phi_d: float = 0.0) -> FloatArray:
    """State (14,) at rest where the springs balance the unbalances' weight.

    The shafts are held at angle ``phi_d`` (rad); the six frame coordinates are solved for.
    """
    variant_code = VARIANT_CODE[check_variant(variant)]
    p = kernel_parameters(params)
    state = np.zeros(STATE_SIZE)
    state[6] = phi_d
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
    """``-d(force)/d(state[offset:offset + 7])`` (7, 7) by central differences."""
    state = np.asarray(state, dtype=float)
    columns = []
    for k in range(offset, offset + N_DOF):
        ahead, behind = state.copy(), state.copy()
        ahead[k] += step
        behind[k] -= step
        columns.append((_forces(variant_code, behind, p) - _forces(variant_code, ahead, p)) / (2 * step))
    return np.column_stack(columns)


def stiffness_matrix(variant: str, state: ArrayLike, params: Params) -> FloatArray:
    """Tangent stiffness ``-d(force)/dq`` (7, 7) at ``state``, N/m, N and N m/rad."""
    return _force_jacobian(VARIANT_CODE[check_variant(variant)], state, kernel_parameters(params), 0,
                           _STIFFNESS_STEP)


def damping_matrix(variant: str, state: ArrayLike, params: Params) -> FloatArray:
    """Tangent damping ``-d(force)/dq_dot`` (7, 7) at ``state``, N s/m, N s and N m s."""
    return _force_jacobian(VARIANT_CODE[check_variant(variant)], state, kernel_parameters(params), N_DOF,
                           _DAMPING_STEP)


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
