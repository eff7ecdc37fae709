"""QoS profiles and the message type of every topic of the twin (needs the ROS message packages).

Names are :mod:`vibsep_ros.interface`'s; recorders and tests iterate :data:`TOPICS`.
"""

# The message packages are rosidl-generated and ship no py.typed: their classes are Any here.
from diagnostic_msgs.msg import DiagnosticArray  # type: ignore[import-untyped]
from geometry_msgs.msg import PoseArray, PoseStamped, TwistStamped  # type: ignore[import-untyped]
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock  # type: ignore[import-untyped]
from sensor_msgs.msg import Imu, JointState  # type: ignore[import-untyped]
from std_msgs.msg import Bool, Float64  # type: ignore[import-untyped]
from visualization_msgs.msg import MarkerArray  # type: ignore[import-untyped]

from vibsep_ros.interface import (
    CLOCK,
    DEFAULT_SENSOR_NAMES,
    DIAGNOSTICS,
    ENABLE_IN_FORCE,
    FRAME_POSE,
    FRAME_TWIST,
    JOINT_STATES,
    MONITOR_DEVIATION,
    MONITOR_METRICS,
    MONITOR_TWIN_METRICS,
    MOTOR_ENABLED_1,
    MOTOR_ENABLED_2,
    SENSOR_TOPIC,
    SETPOINT,
    SETPOINT_2,
    SIFTING_MARKERS,
    SIFTING_POINTS,
    SPEED_CMD,
    SPEED_CMD_1,
    SPEED_CMD_2,
    SPEED_CMD_2_IN_FORCE,
    SPEED_CMD_IN_FORCE,
)


def _keep_last(depth: int, reliability: ReliabilityPolicy = ReliabilityPolicy.RELIABLE,
               durability: DurabilityPolicy = DurabilityPolicy.VOLATILE) -> QoSProfile:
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
# A motor's enabled state is latched like its setpoint: a simulator started later, or a
# recorder, gets the state in force; it changes only when a motor is switched.
ENABLED_QOS = _keep_last(10, durability=DurabilityPolicy.TRANSIENT_LOCAL)
LATEST_ENABLED_QOS = _keep_last(1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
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
    SPEED_CMD_1: (Float64, COMMAND_QOS),
    SPEED_CMD_2: (Float64, COMMAND_QOS),
    SETPOINT_2: (Float64, SETPOINT_QOS),
    MOTOR_ENABLED_1: (Bool, ENABLED_QOS),
    MOTOR_ENABLED_2: (Bool, ENABLED_QOS),
    SPEED_CMD_2_IN_FORCE: (Float64, SETPOINT_QOS),
    **{name: (Bool, ENABLED_QOS) for name in ENABLE_IN_FORCE},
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



