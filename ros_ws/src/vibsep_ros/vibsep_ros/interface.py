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
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from visualization_msgs.msg import MarkerArray

DEFAULT_NAMESPACE = '/vibsep'

SIMULATOR_NODE = 'simulator'
MOTOR_NODE = 'motor'

# Topics (relative names unless a leading slash says otherwise).
FRAME_POSE = 'frame/pose'
FRAME_TWIST = 'frame/twist'
JOINT_STATES = 'shafts/joint_states'
SIFTING_POINTS = 'sifting/points'
SIFTING_MARKERS = 'sifting/markers'
SPEED_CMD = 'motor/speed_cmd'
SETPOINT = 'motor/setpoint'
CLOCK = '/clock'
DIAGNOSTICS = '/diagnostics'

# Services (relative names; std_srvs/Trigger for reset and step, std_srvs/SetBool for pause).
RESET_SERVICE = 'simulator/reset'
PAUSE_SERVICE = 'simulator/pause'
STEP_SERVICE = 'simulator/step'

# Frames.
WORLD_FRAME = 'vibsep/world'
FRAME_LINK = 'vibsep/frame'
SHAFT_JOINTS = ('shaft_1', 'shaft_2')


def _keep_last(depth, reliability=ReliabilityPolicy.RELIABLE,
               durability=DurabilityPolicy.VOLATILE):
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability)


# QoS. State streams are reliable so recorders see every sample, with half a second of
# history at 200 Hz to absorb the burst after a late wake-up; the setpoint is latched
# (transient local) so a simulator started after the motor node still gets the current value.
STATE_QOS = _keep_last(100)
MARKER_QOS = _keep_last(2)
COMMAND_QOS = _keep_last(10)
SETPOINT_QOS = _keep_last(1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
# As rclcpp's ClockQoS and rclpy's TimeSource subscription: best effort, newest only.
CLOCK_QOS = _keep_last(1, reliability=ReliabilityPolicy.BEST_EFFORT)
DIAGNOSTICS_QOS = _keep_last(10)

# Every topic of the twin: name -> (message type, QoS). Recorders and tests iterate this.
TOPICS = {
    FRAME_POSE: (PoseStamped, STATE_QOS),
    FRAME_TWIST: (TwistStamped, STATE_QOS),
    JOINT_STATES: (JointState, STATE_QOS),
    SIFTING_POINTS: (PoseArray, STATE_QOS),
    SIFTING_MARKERS: (MarkerArray, MARKER_QOS),
    SPEED_CMD: (Float64, COMMAND_QOS),
    SETPOINT: (Float64, SETPOINT_QOS),
    CLOCK: (Clock, CLOCK_QOS),
    DIAGNOSTICS: (DiagnosticArray, DIAGNOSTICS_QOS),
}

# Paper frame -> REP-103 world frame: (X, Y, Z) = (y, -z, -x). A proper rotation (det +1).
PAPER_TO_ROS = np.array([
    [0.0, 1.0, 0.0],
    [0.0, 0.0, -1.0],
    [-1.0, 0.0, 0.0],
])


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
