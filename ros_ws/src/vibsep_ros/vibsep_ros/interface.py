"""The ROS 2 interface of the vibsep twin, in one place.

Topic and service names are relative, so they resolve under the node namespace
(``/vibsep`` by default; several twins run side by side in different namespaces).
``/clock`` and ``/diagnostics`` are absolute, as ROS tools expect them.

Poses are published in the REP-103 frame :data:`WORLD_FRAME` (z up). The paper's fixed
frame has +x pointing down (gravity); the one mapping between the two is the proper rotation
:data:`PAPER_TO_ROS`, ``(X, Y, Z) = (y, -z, -x)``. Every conversion below goes through it.
"""

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseStamped, TwistStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64
from visualization_msgs.msg import MarkerArray

from vibsep_core.axes import PAPER_TO_ROS

DEFAULT_NAMESPACE = '/vibsep'

SIMULATOR_NODE = 'simulator'
MOTOR_NODE = 'motor'
MONITOR_NODE = 'monitor'
# twin.sh --respawn: the supervisor's own node in each twin's namespace (its /diagnostics).
SUPERVISOR_NODE = 'supervisor'
DIAGNOSIS_NODE = 'diagnosis'

# Topics (relative names unless a leading slash says otherwise).
FRAME_POSE = 'frame/pose'
FRAME_TWIST = 'frame/twist'
JOINT_STATES = 'shafts/joint_states'
SIFTING_POINTS = 'sifting/points'
SIFTING_MARKERS = 'sifting/markers'
SPEED_CMD = 'motor/speed_cmd'
SETPOINT = 'motor/setpoint'
# The speed command the drive accepted last (latched): a restarted drive is given it back.
SPEED_CMD_IN_FORCE = 'motor/speed_cmd_in_force'
CLOCK = '/clock'
DIAGNOSTICS = '/diagnostics'
# Virtual IMUs: one topic per sensor name (see sensor_topic); the twin's default sensors.
SENSOR_TOPIC = 'sensors/{name}/imu'
DEFAULT_SENSOR_NAMES = ('corner_1', 'corner_2', 'corner_3', 'corner_4')
# Operating figures of the monitor node (diagnostic_msgs/DiagnosticArray at 1 Hz, one status
# per sensor plus one of the spreads): of the machine it watches, of its own twin when it
# watches another one (follow mode), and their difference (measured minus twin).
MONITOR_METRICS = 'monitor/metrics'
MONITOR_TWIN_METRICS = 'monitor/twin_metrics'
MONITOR_DEVIATION = 'monitor/deviation'
# Fault factors of the diagnosis node (diagnostic_msgs/DiagnosticArray every 10 s: one status per
# spring and shaft with factor, std, observable, and one of the findings).
MONITOR_HEALTH = 'monitor/health'

# Services (relative names; std_srvs/Trigger for reset and step, std_srvs/SetBool for pause).
RESET_SERVICE = 'simulator/reset'
PAUSE_SERVICE = 'simulator/pause'
STEP_SERVICE = 'simulator/step'

# Frames.
WORLD_FRAME = 'vibsep/world'
FRAME_LINK = 'vibsep/frame'
SENSOR_FRAME = 'vibsep/{name}'
SHAFT_JOINTS = ('shaft_1', 'shaft_2')


def _keep_last(depth, reliability=ReliabilityPolicy.RELIABLE,
               durability=DurabilityPolicy.VOLATILE):
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability)


# QoS. Every reliable stream's writer keeps five seconds of its history: a recorder starved
# for a moment (a flood of commands, a busy core) is sent again what it missed instead of
# losing it. Half a second of history lost poses in the flood test; the 10 Hz markers with 2
# and the 50 Hz ramp of the setpoint with 1 each lost a message in a soak with a core busy.
STATE_QOS = _keep_last(1000)
MARKER_QOS = _keep_last(50)
COMMAND_QOS = _keep_last(10)
# The setpoint is latched (transient local) so a simulator started after the motor node still
# gets it; readers that want only the newest value subscribe with LATEST_SETPOINT_QOS (the
# writer's history then reaches them as one message).
SETPOINT_QOS = _keep_last(250, durability=DurabilityPolicy.TRANSIENT_LOCAL)
LATEST_SETPOINT_QOS = _keep_last(1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
# As rclcpp's ClockQoS and rclpy's TimeSource subscription: best effort, newest only.
CLOCK_QOS = _keep_last(1, reliability=ReliabilityPolicy.BEST_EFFORT)
DIAGNOSTICS_QOS = _keep_last(10)
# Five seconds of history at the default 500 Hz, as the state streams have at 200 Hz.
SENSOR_QOS = _keep_last(2500)
# Figures are a slow stream (1 Hz); ten of them cover a late subscriber's discovery.
METRICS_QOS = _keep_last(10)

# Every topic of the twin: name -> (message type, QoS). Recorders and tests iterate this.
TOPICS = {
    FRAME_POSE: (PoseStamped, STATE_QOS),
    FRAME_TWIST: (TwistStamped, STATE_QOS),
    JOINT_STATES: (JointState, STATE_QOS),
    SIFTING_POINTS: (PoseArray, STATE_QOS),
    SIFTING_MARKERS: (MarkerArray, MARKER_QOS),
    SPEED_CMD: (Float64, COMMAND_QOS),
    SETPOINT: (Float64, SETPOINT_QOS),
    SPEED_CMD_IN_FORCE: (Float64, SETPOINT_QOS),
    CLOCK: (Clock, CLOCK_QOS),
    DIAGNOSTICS: (DiagnosticArray, DIAGNOSTICS_QOS),
}
# The sensor topics are per sensor name (parameter ``sensor_names``), so they are not in
# TOPICS: name -> (message type, QoS) of the default sensors.
SENSOR_TOPICS = {SENSOR_TOPIC.format(name=name): (Imu, SENSOR_QOS)
                 for name in DEFAULT_SENSOR_NAMES}
# The monitor's topics (name -> (message type, QoS)); deviation and twin metrics only in
# follow mode.
MONITOR_TOPICS = {name: (DiagnosticArray, METRICS_QOS)
                  for name in (MONITOR_METRICS, MONITOR_TWIN_METRICS, MONITOR_DEVIATION)}



def resolve(namespace, name):
    """Return the absolute name of a relative topic or service in ``namespace``.

    Parameters
    ----------
    namespace : str
        Node namespace, e.g. ``'/vibsep'`` (``''`` or ``'/'`` for the root).
    name : str
        Relative or absolute name from this module.

    Returns
    -------
    str
        Absolute name; absolute ``name`` is returned unchanged.
    """
    if name.startswith('/'):
        return name
    prefix = '/' + namespace.strip('/')
    return (prefix.rstrip('/') + '/' + name) if prefix != '/' else '/' + name


def sensor_topic(name):
    """Relative topic of the ``sensor_msgs/Imu`` stream of sensor ``name``."""
    return SENSOR_TOPIC.format(name=name)


def sensor_frame(name):
    """``header.frame_id`` of sensor ``name``'s readings."""
    return SENSOR_FRAME.format(name=name)


def vector_to_ros(vectors):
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


def rotation_to_ros(rotation):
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


def quaternion_from_rotation(rotation):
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


def frame_quaternions(variant, angles):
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


def frame_angular_velocity(variant, state):
    """Angular velocity (..., 3) of the frame in the paper's fixed frame, rad/s.

    The ``paper`` model defines it as the angle rates (Eq. 14). For ``exact``,
    ``R = Rx(psi) Ry(theta) Rz(phi)`` turns at
    ``psi_dot e_x + theta_dot Rx e_y + phi_dot Rx Ry e_z`` (Eq. 13 in the fixed frame).

    Parameters
    ----------
    variant : {'exact', 'paper'}
    state : array_like, shape (..., 14)
        Simulator states ``(q, q_dot)``.
    """
    state = np.asarray(state, dtype=float)
    rates = state[..., 10:13]
    if variant == 'paper':
        return rates.copy()
    psi, theta = state[..., 3], state[..., 4]
    psi_d, theta_d, phi_d = rates[..., 0], rates[..., 1], rates[..., 2]
    cos_psi, sin_psi, cos_theta = np.cos(psi), np.sin(psi), np.cos(theta)
    return np.stack([psi_d + phi_d * np.sin(theta),
                     theta_d * cos_psi - phi_d * sin_psi * cos_theta,
                     theta_d * sin_psi + phi_d * cos_psi * cos_theta], axis=-1)


def shaft_joint_values(angle, speed, torque):
    """Per-shaft values of the shared shaft coordinate ``phi_d``.

    The spur gearing makes shaft 2 turn opposite to shaft 1 (``phi_d = phi_d1 = -phi_d2``,
    Eq. 10), so angle, speed and the motor torque on ``phi_d`` are reported in each shaft's
    own sense of rotation, in the order of :data:`SHAFT_JOINTS`.

    Parameters
    ----------
    angle : float
        ``phi_d`` (rad).
    speed : float
        ``phi_d`` rate (rad/s).
    torque : float
        Motor torque on ``phi_d`` (N m).

    Returns
    -------
    tuple of three lists of two floats
        positions, velocities, efforts.
    """
    return [angle, -angle], [speed, -speed], [torque, -torque]


def published_count_key(name):
    """Diagnostics key of the count of messages a node published on topic ``name``.

    Recorders compare it with what they received to detect gaps.
    """
    return 'published/' + name.lstrip('/')


def stamp_from_ns(nanoseconds):
    """``builtin_interfaces/Time`` of ``nanoseconds`` (int) of simulation time."""
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def ns_from_stamp(stamp):
    """Integer nanoseconds of a ``builtin_interfaces/Time``."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec
