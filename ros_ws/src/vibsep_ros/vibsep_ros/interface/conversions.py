"""The one mapping from the paper frame to the REP-103 world frame, and stamps.

The paper's fixed frame has +x pointing down (gravity); poses are published in the world frame
:data:`vibsep_ros.interface.WORLD_FRAME` (z up). The mapping between the two is the proper
rotation :data:`PAPER_TO_ROS`, ``(X, Y, Z) = (y, -z, -x)``; every conversion below goes
through it. No rclpy: the Rerun scene of a bag uses these offline.
"""

import numpy as np
from builtin_interfaces.msg import Time  # type: ignore[import-untyped]  # rosidl-generated: no py.typed
from numpy.typing import ArrayLike, NDArray

from vibsep_core.axes import PAPER_TO_ROS

__all__ = ['PAPER_TO_ROS', 'frame_angular_velocity', 'frame_quaternions', 'ns_from_stamp', 'quaternion_from_rotation',
           'rotation_to_ros', 'shaft_joint_values', 'stamp_from_ns', 'vector_to_ros']


def vector_to_ros(vectors: ArrayLike) -> NDArray[np.float64]:
    """Map positions, linear or angular velocities from the paper frame to the world frame.

    Parameters
    ----------
    vectors : array_like, shape (3,) or (n, 3)
        Vectors in the paper frame (m, m/s or rad/s).

    Returns
    -------
    numpy.ndarray, shape like ``vectors``
        The same vectors in :data:`WORLD_FRAME`. Angular velocities map like positions
        because :data:`PAPER_TO_ROS` is a proper rotation.
    """
    return np.asarray(vectors, dtype=float) @ PAPER_TO_ROS.T


def rotation_to_ros(rotation: ArrayLike) -> NDArray[np.float64]:
    """Express a paper-frame rotation matrix in the world frame, ``R' = A R Aᵀ``.

    Parameters
    ----------
    rotation : array_like, shape (3, 3)
        Orientation of the vibrating frame in the paper frame.

    Returns
    -------
    numpy.ndarray, shape (3, 3)
    """
    return PAPER_TO_ROS @ np.asarray(rotation, dtype=float) @ PAPER_TO_ROS.T


def quaternion_from_rotation(rotation: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion ``(x, y, z, w)`` of the rotation nearest to ``rotation``.

    The paper model's small-angle matrix ``I + skew(angles)`` is not exactly orthogonal, so
    the matrix is first replaced by its nearest rotation (polar decomposition by SVD).

    Parameters
    ----------
    rotation : array_like, shape (3, 3)

    Returns
    -------
    numpy.ndarray, shape (4,)
        ``(x, y, z, w)`` with ``w >= 0``.
    """
    u, _, vt = np.linalg.svd(np.asarray(rotation, dtype=float))
    r = u @ vt
    if np.linalg.det(r) < 0.0:
        raise ValueError('rotation: matrix is a reflection (det < 0), not a rotation')
    # Shepperd's method: take the largest of the four squared components for stability.
    trace = np.trace(r)
    squares = np.array([1.0 + 2.0 * r[0, 0] - trace, 1.0 + 2.0 * r[1, 1] - trace,
                        1.0 + 2.0 * r[2, 2] - trace, 1.0 + trace])
    k = int(np.argmax(squares))
    q = np.empty(4)
    q[k] = 0.5 * np.sqrt(squares[k])
    s = 0.25 / q[k]
    if k == 3:
        q[0] = (r[2, 1] - r[1, 2]) * s
        q[1] = (r[0, 2] - r[2, 0]) * s
        q[2] = (r[1, 0] - r[0, 1]) * s
    elif k == 0:
        q[1] = (r[0, 1] + r[1, 0]) * s
        q[2] = (r[0, 2] + r[2, 0]) * s
        q[3] = (r[2, 1] - r[1, 2]) * s
    elif k == 1:
        q[0] = (r[0, 1] + r[1, 0]) * s
        q[2] = (r[1, 2] + r[2, 1]) * s
        q[3] = (r[0, 2] - r[2, 0]) * s
    else:
        q[0] = (r[0, 2] + r[2, 0]) * s
        q[1] = (r[1, 2] + r[2, 1]) * s
        q[3] = (r[1, 0] - r[0, 1]) * s
    return q if q[3] >= 0.0 else -q


def frame_quaternions(variant: str, angles: ArrayLike) -> NDArray[np.float64]:
    """World-frame orientation quaternions ``(x, y, z, w)`` of the frame, in closed form.

    The same quaternions as :func:`quaternion_from_rotation` of ``rotation_to_ros(R)`` without
    a matrix decomposition per sample. ``exact``: ``R = Rx(psi) Ry(theta) Rz(phi)`` is the
    product of the three axis quaternions. ``paper``: the small-angle matrix ``I + [a]x``
    (``a = (psi, theta, phi)``) is normal, so its nearest rotation (its polar factor) turns
    about ``a`` by ``atan(|a|)``. A rotation ``R' = A R Aᵀ`` has the quaternion of ``R`` with
    its vector part mapped by ``A`` (:data:`PAPER_TO_ROS`, a proper rotation).

    Parameters
    ----------
    variant : {'exact', 'paper'}
    angles : array_like, shape (..., 3)
        ``(psi, theta, phi)``, rad.

    Returns
    -------
    numpy.ndarray, shape (..., 4)
        ``(x, y, z, w)`` with ``w >= 0``.
    """
    angles = np.asarray(angles, dtype=float)
    paper_q = np.empty((*angles.shape[:-1], 4))
    if variant == 'paper':
        norm_squared = np.sum(angles * angles, axis=-1)
        cos_angle = 1.0 / np.sqrt(1.0 + norm_squared)  # cos(atan |a|)
        cos_half = np.sqrt(0.5 * (1.0 + cos_angle))
        # sin(half) / |a| = sin(atan |a|) / (2 cos(half) |a|), without dividing by |a|.
        paper_q[..., :3] = angles * (cos_angle / (2.0 * cos_half))[..., None]
        paper_q[..., 3] = cos_half
    elif variant == 'exact':
        half = 0.5 * angles
        cos_, sin_ = np.cos(half), np.sin(half)
        ca, cb, cc = cos_[..., 0], cos_[..., 1], cos_[..., 2]
        sa, sb, sc = sin_[..., 0], sin_[..., 1], sin_[..., 2]
        paper_q[..., 0] = sa * cb * cc + ca * sb * sc
        paper_q[..., 1] = ca * sb * cc - sa * cb * sc
        paper_q[..., 2] = ca * cb * sc + sa * sb * cc
        paper_q[..., 3] = ca * cb * cc - sa * sb * sc
    else:
        raise ValueError(f"variant: must be 'exact' or 'paper' (got {variant!r})")
    world_q = np.empty_like(paper_q)
    world_q[..., :3] = paper_q[..., :3] @ PAPER_TO_ROS.T
    world_q[..., 3] = paper_q[..., 3]
    return np.where(world_q[..., 3:] < 0.0, -world_q, world_q)


def frame_angular_velocity(variant: str, state: ArrayLike) -> NDArray[np.float64]:
    """Angular velocity (..., 3) of the frame in the paper's fixed frame, rad/s.

    The ``paper`` model defines it as the angle rates (Eq. 14). For ``exact``,
    ``R = Rx(psi) Ry(theta) Rz(phi)`` turns at
    ``psi_dot e_x + theta_dot Rx e_y + phi_dot Rx Ry e_z`` (Eq. 13 in the fixed frame).

    Parameters
    ----------
    variant : {'exact', 'paper'}
    state : array_like, shape (..., 14) or (..., 16)
        Simulator states ``(q, q_dot)`` of the geared (7 coordinates) or the
        self-synchronised drive (8): the frame's angle rates follow its six coordinates.
    """
    state = np.asarray(state, dtype=float)
    n_coordinates = state.shape[-1] // 2
    rates = state[..., n_coordinates + 3:n_coordinates + 6]
    if variant == 'paper':
        return rates.copy()
    psi, theta = state[..., 3], state[..., 4]
    psi_d, theta_d, phi_d = rates[..., 0], rates[..., 1], rates[..., 2]
    cos_psi, sin_psi, cos_theta = np.cos(psi), np.sin(psi), np.cos(theta)
    return np.stack([psi_d + phi_d * np.sin(theta),
                     theta_d * cos_psi - phi_d * sin_psi * cos_theta,
                     theta_d * sin_psi + phi_d * cos_psi * cos_theta], axis=-1)


def shaft_joint_values(angle: float, speed: float, torque: float, angle_2: float | None = None,
                       speed_2: float | None = None,
                       torque_2: float | None = None) -> tuple[list[float], list[float], list[float]]:
    """Per-shaft joint values, each shaft in its own sense of rotation.

    Geared drive (``angle_2`` etc. omitted): the spur gearing makes shaft 2 turn opposite to
    shaft 1 (``phi_d = phi_d1 = -phi_d2``, Eq. 10), so angle, speed and the motor torque on
    ``phi_d`` are reported for shaft 2 with the opposite sign. Self-synchronised drive: each
    shaft has its coordinate (``phi_1``; ``phi_2``, about which shaft 2 turns at ``-phi_2``) and
    its motor, and is reported the same way: ``[phi_1, -phi_2]``, ``[phi_1_dot, -phi_2_dot]``,
    ``[T_1, -T_2]``. In both, the phase difference ``phi_1 - phi_2`` is ``position[0] +
    position[1]`` (0 for the geared drive). Order of :data:`SHAFT_JOINTS`.

    Parameters
    ----------
    angle, speed, torque : float
        ``phi_d`` or ``phi_1`` (rad), its rate (rad/s), the motor torque on it (N m).
    angle_2, speed_2, torque_2 : float, optional
        ``phi_2`` (rad), its rate (rad/s), motor 2's torque on it (N m): all three or none.

    Returns
    -------
    tuple of three lists of two floats
        positions, velocities, efforts.
    """
    if angle_2 is None or speed_2 is None or torque_2 is None:
        if not (angle_2 is None and speed_2 is None and torque_2 is None):
            raise TypeError('angle_2, speed_2, torque_2: give all three (self-synchronised) or none')
        angle_2, speed_2, torque_2 = angle, speed, torque
    return [angle, -angle_2], [speed, -speed_2], [torque, -torque_2]


def stamp_from_ns(nanoseconds: int) -> Time:
    """``builtin_interfaces/Time`` of ``nanoseconds`` (int) of simulation time."""
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def ns_from_stamp(stamp: Time) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time``."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec
