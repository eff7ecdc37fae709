"""Motor node: the drive. Validates speed commands, ramps them, optionally closes a PI loop.

It publishes the no-load speed the drive applies (``motor/setpoint``); the motor's
torque-speed law itself is plant physics inside the simulator. The control loop steps on a
steady timer (``control_period``) over the newest ``shafts/joint_states`` message of its own
twin, across the simulation time between the stamps of the joint states it stepped on. Ramps
and the PI loop so act in simulation time at any real-time factor, stop while the simulator is
paused, and are not disturbed by the ``/clock`` of another twin in the same DDS domain. Only
the newest message counts: a step per message (200 a second) cost more than the rest of the
node. The joint states are not taken one executor wake-up each either: they wait in an
:class:`vibsep_ros.common.intake.Intake` queue that each control step drains, deserializing
only the newest (50 wake-ups a second instead of 250).

Twin beside a machine (``follow_topic``, what ``twin.sh --follow NS`` sets): the measured shaft
speed of another machine's joint states replaces ``motor/speed_cmd`` as the command, and with
the PI loop on the twin turns at the machine's speed, not at the no-load speed less its slip.
"""

import math
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray  # type: ignore[import-untyped]  # rosidl-generated
from rcl_interfaces.msg import SetParametersResult  # type: ignore[import-untyped]  # rosidl-generated
from rclpy.clock import Clock, ClockType
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState  # type: ignore[import-untyped]  # rosidl-generated: no py.typed
from std_msgs.msg import Float64  # type: ignore[import-untyped]  # rosidl-generated: no py.typed

from vibsep_ros import interface
from vibsep_ros.common.intake import Intake, drain
from vibsep_ros.common.ratelimit import LineBudget
from vibsep_ros.common.runtime import ParameterSpec, declare_parameters, run
from vibsep_ros.common.status import OK, status, status_array
from vibsep_ros.interface import profiles
from vibsep_ros.interface.conversions import ns_from_stamp

#: Every parameter of the drive.
PARAMETERS = (
    ParameterSpec('max_speed', 160.0, 'Largest accepted speed command, rad/s.',
                  floating=(0.0, 1000.0)),
    ParameterSpec('initial_speed', 0.0, 'Speed command in force at start, rad/s (at most '
                  'max_speed).', floating=(0.0, 1000.0)),
    ParameterSpec('initial_setpoint', 0.0, 'No-load speed the drive applies at start and ramps '
                  'on from, rad/s (at most max_setpoint): a restarted drive takes over a turning '
                  'machine without a dip.', floating=(0.0, 1000.0)),
    ParameterSpec('acceleration', 50.0, 'Ramp limit of the speed reference, rad/s^2.',
                  floating=(0.01, 1e5)),
    ParameterSpec('pi_enabled', False, 'Close a PI loop on the measured shaft speed '
                  '(shafts/joint_states).'),
    ParameterSpec('kp', 0.5, 'PI proportional gain, (rad/s of setpoint) per (rad/s of speed '
                  'error).', floating=(0.0, 100.0)),
    ParameterSpec('ki', 5.0, 'PI integral gain, 1/s.', floating=(0.0, 1000.0)),
    ParameterSpec('max_setpoint', 200.0, 'Largest no-load speed the drive applies, rad/s (PI '
                  'output limit).', floating=(0.0, 1000.0)),
    ParameterSpec('diagnostics_period', 1.0, 'Period of /diagnostics, wall-clock s.',
                  floating=(0.1, 60.0)),
    ParameterSpec('follow_topic', '', 'Twin beside a machine: absolute sensor_msgs/JointState '
                  'topic (e.g. /machine/shafts/joint_states) whose shaft_1 speed is the speed '
                  'command, instead of motor/speed_cmd (empty: not following).', read_only=True),
    ParameterSpec('control_period', 0.02, 'Wall-clock s between control steps over the newest '
                  'joint state (the command to setpoint latency is at most this plus a state '
                  'period).', floating=(0.001, 1.0)),
)


def speed_command_error(value: float, max_speed: float) -> str | None:
    """Why ``value`` is not an acceptable speed command, or ``None`` if it is.

    Parameters
    ----------
    value : float
        Commanded shaft speed, rad/s.
    max_speed : float
        Largest allowed command, rad/s.

    Returns
    -------
    str or None
        A sentence naming the value and the allowed range.
    """
    if not math.isfinite(value) or not 0.0 <= value <= max_speed:
        return (f'speed command {value!r} rad/s rejected: must be a finite number in '
                f'[0, {max_speed:g}] rad/s')
    return None


def ramp_toward(current: float, target: float, max_change: float) -> float:
    """Move ``current`` toward ``target`` by at most ``max_change`` (>= 0), all in one unit."""
    return current + max(-max_change, min(max_change, target - current))


class MotorNode(Node):
    """Speed-command validation, acceleration ramp and optional PI loop of the drive."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(interface.MOTOR_NODE, **kwargs)
        declare_parameters(self, PARAMETERS)
        self._command = self._initial_command()
        self._reference = self._setpoint = self._initial_setpoint()
        self._integral = 0.0
        self._measured: float | None = None
        self._command_in_force: float | None = None  # the command last published on speed_cmd_in_force
        # A flood of commands (10 000 a second) would otherwise log 10 000 lines a second.
        self._log_budget = LineBudget()
        self._last_stamp_ns: int | None = None  # stamp of the joint state of the last control step
        self._newest: tuple[int, float] | None = None  # (stamp ns, measured speed) of the newest joint state
        self._followed: float | None = None  # newest shaft speed of the followed machine, rad/s
        self._accepted = 0
        self._rejected = 0
        self._published = 0
        self._create_endpoints()
        self._start_timers()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self._publish_setpoint()
        self._publish_command_in_force()
        self.get_logger().info(f'drive ready, speed command {self._command:g} rad/s')

    def _initial_command(self) -> float:
        """``initial_speed``, checked as a speed command; ValueError naming it if refused."""
        initial: float = self.get_parameter('initial_speed').value
        error = speed_command_error(initial, self.get_parameter('max_speed').value)
        if error is not None:
            raise ValueError('initial_speed: ' + error)
        return initial

    def _initial_setpoint(self) -> float:
        """``initial_setpoint``, at most ``max_setpoint``; ValueError naming it if above."""
        initial: float = self.get_parameter('initial_setpoint').value
        limit = self.get_parameter('max_setpoint').value
        if initial > limit:
            raise ValueError(f'initial_setpoint: must be <= max_setpoint {limit:g} rad/s '
                             f'(got {initial:g})')
        return initial

    def _create_endpoints(self) -> None:
        message_type, qos = profiles.TOPICS[interface.SETPOINT]
        self._setpoint_pub = self.create_publisher(message_type, interface.SETPOINT, qos)
        message_type, qos = profiles.TOPICS[interface.SPEED_CMD_IN_FORCE]
        self._command_in_force_pub = self.create_publisher(
            message_type, interface.SPEED_CMD_IN_FORCE, qos)
        self._diag_pub = self.create_publisher(
            DiagnosticArray, interface.DIAGNOSTICS, profiles.DIAGNOSTICS_QOS)
        self._command_sub = self.create_subscription(
            Float64, interface.SPEED_CMD, self._on_speed_cmd, profiles.COMMAND_QOS)
        self._intake = Intake(self)
        self._joint_sub = self._intake.subscribe(
            JointState, interface.JOINT_STATES, profiles.STATE_QOS, raw=True)
        follow_topic = self.get_parameter('follow_topic').value
        if follow_topic and not follow_topic.startswith('/'):
            raise ValueError(f'follow_topic: must be an absolute topic such as '
                             f'/machine/{interface.JOINT_STATES} (got {follow_topic!r})')
        self._follow_sub = self.create_subscription(
            JointState, follow_topic, self._on_followed_joint_states,
            profiles.STATE_QOS) if follow_topic else None

    def _start_timers(self) -> None:
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._diag_timer = self.create_timer(
            self.get_parameter('diagnostics_period').value, self._publish_diagnostics,
            clock=steady)
        self._control_timer = self.create_timer(
            self.get_parameter('control_period').value, self._on_control_tick, clock=steady)

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        values = {p.name: p.value for p in parameters}
        max_speed = values.get('max_speed', self.get_parameter('max_speed').value)
        if max_speed < self._command:
            return SetParametersResult(
                successful=False,
                reason=f'max_speed: must be >= the current speed command {self._command:g} rad/s '
                       f'(got {max_speed:g})')
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, parameters: list[Parameter]) -> None:
        if any(p.name == 'pi_enabled' for p in parameters):
            self._integral = 0.0
        if any(p.name == 'control_period' for p in parameters):
            self._control_timer.timer_period_ns = round(
                self.get_parameter('control_period').value * 1e9)

    def _on_speed_cmd(self, message: Float64) -> None:
        error = speed_command_error(message.data, self.get_parameter('max_speed').value)
        if error is not None:
            self._rejected += 1
            if self._log_budget.allow():
                self.get_logger().warn(f'{error}; keeping {self._command:g} rad/s'
                                       + self._log_budget.suffix())
            return
        self._accepted += 1
        self._command = message.data
        if self._log_budget.allow():
            self.get_logger().info(f'speed command {self._command:g} rad/s'
                                   + self._log_budget.suffix())

    def _take_joint_states(self) -> None:
        """Take the queued joint states; the newest one with a velocity becomes ``_newest``."""
        taken = [data for data, _ in drain(self._joint_sub)]
        for data in reversed(taken):
            message = deserialize_message(data, JointState)
            if message.velocity:
                self._newest = (ns_from_stamp(message.header.stamp), message.velocity[0])
                return

    def destroy_node(self) -> None:
        """Destroy the intake's node, then this one."""
        self._intake.destroy()
        super().destroy_node()

    def _on_followed_joint_states(self, message: JointState) -> None:
        if message.velocity:
            self._followed = message.velocity[0]

    def _on_control_tick(self) -> None:
        self._take_joint_states()
        if self._newest is None or self._newest[0] == self._last_stamp_ns:
            return
        stamp_ns, measured = self._newest
        self._measured = measured
        previous, self._last_stamp_ns = self._last_stamp_ns, stamp_ns
        if previous is not None and stamp_ns < previous:
            # Simulation time went back (the simulator was reset): the shafts are at rest.
            self._reference, self._integral = 0.0, 0.0
        # The first joint state and the one after a reset start the clock (no time has passed).
        dt = 0.0 if previous is None or stamp_ns < previous else (stamp_ns - previous) * 1e-9
        self._control_step(dt, measured)

    def _control_step(self, dt: float, measured: float) -> None:
        """Ramp the reference and apply the optional PI loop over ``dt`` s of simulation time.

        ``measured`` is the shaft speed of the joint state stepped on, rad/s.
        """
        if self._followed is not None:
            # Following: the machine's speed, within the accepted commands, is the command.
            self._command = min(max(self._followed, 0.0), self.get_parameter('max_speed').value)
        self._reference = ramp_toward(
            self._reference, self._command, self.get_parameter('acceleration').value * dt)
        limit = self.get_parameter('max_setpoint').value
        setpoint = self._reference
        if self.get_parameter('pi_enabled').value:
            error = self._reference - measured
            proportional = self.get_parameter('kp').value * error
            # Conditional integration: the integral stops growing while the output saturates.
            integral = self._integral + self.get_parameter('ki').value * error * dt
            unclamped = self._reference + proportional + integral
            if 0.0 <= unclamped <= limit:
                self._integral = integral
            setpoint = self._reference + proportional + self._integral
        setpoint = min(max(setpoint, 0.0), limit)
        # The setpoint topic is latched, so an unchanged value is not sent again: at a steady
        # command the simulator is not woken 200 times a second for nothing.
        if setpoint != self._setpoint:
            self._setpoint = setpoint
            self._publish_setpoint()
        self._publish_command_in_force()

    def _publish_setpoint(self) -> None:
        self._setpoint_pub.publish(Float64(data=self._setpoint))
        self._published += 1

    def _publish_command_in_force(self) -> None:
        # Latched, and sent at most once a control step: a flood of commands is not echoed.
        if self._command != self._command_in_force:
            self._command_in_force = self._command
            self._command_in_force_pub.publish(Float64(data=self._command))

    def _publish_diagnostics(self) -> None:
        values = {
            'speed_command_rad_s': f'{self._command:.6g}',
            'reference_rad_s': f'{self._reference:.6g}',
            'setpoint_rad_s': f'{self._setpoint:.6g}',
            'measured_speed_rad_s': 'none' if self._measured is None else f'{self._measured:.6g}',
            'pi_enabled': str(self.get_parameter('pi_enabled').value),
            'commands_accepted': str(self._accepted),
            'commands_rejected': str(self._rejected),
            interface.published_count_key(interface.SETPOINT): str(self._published),
        }
        # Stamped with the simulation time of the last control step, once there is one.
        self._diag_pub.publish(status_array(
            [status(self.get_fully_qualified_name(), OK, 'running', values)], self._last_stamp_ns))


def main(args: list[str] | None = None) -> int:
    """Run the motor node until interrupted; exit code 2 (usage) for a bad configuration."""
    return run(MotorNode, (ValueError,), args, logger_name=interface.MOTOR_NODE,
               executor_class=EventsExecutor)
