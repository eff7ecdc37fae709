"""The names of the vibsep twin's ROS 2 interface, in one place (no rclpy, no numerics).

Topic and service names are relative, so they resolve under the node namespace
(``/vibsep`` by default; several twins run side by side in different namespaces).
``/clock`` and ``/diagnostics`` are absolute, as ROS tools expect them. The QoS profile and
message type of every topic are in :mod:`vibsep_ros.interface.profiles`, the mapping of the
paper frame to the REP-103 world frame in :mod:`vibsep_ros.interface.conversions`: the
offline tools (bags, figures, Rerun) import these names without loading rclpy.
"""

from vibsep_core.names import DEFAULT_SENSOR_NAMES as DEFAULT_SENSOR_NAMES  # the corners of the core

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
# Speed commands (std_msgs/Float64, rad/s): both motors at once, or one motor of the
# self-synchronised drive (motor 1 is the geared drive's only motor).
SPEED_CMD = 'motor/speed_cmd'
SPEED_CMD_1 = 'motor/speed_cmd_1'
SPEED_CMD_2 = 'motor/speed_cmd_2'
# No-load speeds the drive applies (latched): motor 1's (the geared drive's), motor 2's.
SETPOINT = 'motor/setpoint'
SETPOINT_2 = 'motor/setpoint_2'
# Whether each motor is powered (std_msgs/Bool, latched): the drive's enable and the motor's own,
# as the drive applies them; a switched-off motor gives no torque.
MOTOR_ENABLED_1 = 'motor/enabled_1'
MOTOR_ENABLED_2 = 'motor/enabled_2'
# The speed command the drive accepted last for motor 1 (from motor/speed_cmd or _1), and for
# motor 2 (latched): a restarted drive is given them back.
SPEED_CMD_IN_FORCE = 'motor/speed_cmd_in_force'
SPEED_CMD_2_IN_FORCE = 'motor/speed_cmd_2_in_force'
CLOCK = '/clock'
DIAGNOSTICS = '/diagnostics'
# Virtual IMUs: one topic per sensor name (see sensor_topic); the twin's default sensors.
SENSOR_TOPIC = 'sensors/{name}/imu'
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
# The drive's switches (std_srvs/SetBool, true on, false off): the whole drive (a coast-down),
# and each motor alone (a tripped motor).
ENABLE_SERVICE = 'motor/enable'
ENABLE_1_SERVICE = 'motor/enable_1'
ENABLE_2_SERVICE = 'motor/enable_2'
# Each switch as last set (std_msgs/Bool, latched): the drive's own (motor/enable), motor 1's own,
# motor 2's own; unlike motor/enabled_1, _2 not combined, so a restarted drive is given them back.
ENABLE_IN_FORCE = ('motor/enable_in_force', 'motor/enable_1_in_force', 'motor/enable_2_in_force')

# Frames.
WORLD_FRAME = 'vibsep/world'
FRAME_LINK = 'vibsep/frame'
SENSOR_FRAME = 'vibsep/{name}'
SHAFT_JOINTS = ('shaft_1', 'shaft_2')
#: Per motor (1, 2): its speed command, setpoint and enabled-state topics and its switch.
MOTOR_SPEED_CMDS = (SPEED_CMD_1, SPEED_CMD_2)
MOTOR_SETPOINTS = (SETPOINT, SETPOINT_2)
MOTOR_ENABLED = (MOTOR_ENABLED_1, MOTOR_ENABLED_2)
MOTOR_ENABLE_SERVICES = (ENABLE_1_SERVICE, ENABLE_2_SERVICE)


def resolve(namespace: str, name: str) -> str:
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


def sensor_topic(name: str) -> str:
    """Relative topic of the ``sensor_msgs/Imu`` stream of sensor ``name``."""
    return SENSOR_TOPIC.format(name=name)


def sensor_frame(name: str) -> str:
    """``header.frame_id`` of sensor ``name``'s readings."""
    return SENSOR_FRAME.format(name=name)


def published_count_key(name: str) -> str:
    """Diagnostics key of the count of messages a node published on topic ``name``.

    Recorders compare it with what they received to detect gaps.
    """
    return 'published/' + name.lstrip('/')
