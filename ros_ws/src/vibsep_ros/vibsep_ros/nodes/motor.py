"""Motor node: the drive. Validates speed commands, ramps them, optionally closes a PI loop.

It publishes the no-load speed the drive applies to each motor (``motor/setpoint``, and
``motor/setpoint_2`` for motor 2 of the self-synchronised drive) and whether each motor is
switched on (``motor/enabled_1``, ``motor/enabled_2``); the motors' torque-speed law itself is
plant physics inside the simulator. ``motor/speed_cmd`` commands both motors,
``motor/speed_cmd_1`` and ``motor/speed_cmd_2`` one each; the services ``motor/enable`` (the
whole drive: off is a coast-down), ``motor/enable_1`` and ``motor/enable_2`` (a tripped motor)
switch them. A motor switched on again ramps from its shaft's speed. ``/diagnostics`` says
ERROR while a motor is switched off (which one, since when in simulation time), WARN while the
whole drive is. What a restarted drive is given back is latched too: each motor's command in
force (``motor/speed_cmd_in_force``, ``motor/speed_cmd_2_in_force``) and each switch as last set
(``motor/enable_in_force``, ``motor/enable_1_in_force``, ``motor/enable_2_in_force``); the
``initial_*`` parameters start a drive from them.

The control loop steps on a steady timer (``control_period``) over the newest
``shafts/joint_states`` message of its own twin, across the simulation time between the stamps
of the joint states it stepped on. Ramps and the PI loop so act in simulation time at any
real-time factor, stop while the simulator is paused, and are not disturbed by the ``/clock``
of another twin in the same DDS domain. Only the newest message counts: a step per message (200
a second) cost more than the rest of the node. The joint states are not taken one executor
wake-up each either: they wait in an :class:`vibsep_ros.common.intake.Intake` queue that each
control step drains, deserializing only the newest (50 wake-ups a second instead of 250).

Twin beside a machine (``follow_topic``, what ``twin.sh --follow NS`` sets): the measured shaft
speed of another machine's joint states replaces ``motor/speed_cmd`` as the command, and with
the PI loop on the twin turns at the machine's speed, not at the no-load speed less its slip.
"""

import dataclasses
import functools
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
from std_msgs.msg import Bool, Float64  # type: ignore[import-untyped]  # rosidl-generated: no py.typed
from std_srvs.srv import SetBool  # type: ignore[import-untyped]  # rosidl-generated: no py.typed

from vibsep_ros import interface
from vibsep_ros.common.intake import Intake, drain
from vibsep_ros.common.ratelimit import LineBudget
from vibsep_ros.common.runtime import ParameterSpec, declare_parameters, run
from vibsep_ros.common.status import ERROR, OK, WARN, status, status_array
from vibsep_ros.interface import profiles
from vibsep_ros.interface.conversions import ns_from_stamp

#: Every parameter of the drive.
PARAMETERS = (
    ParameterSpec('max_speed', 160.0, 'Largest accepted speed command, rad/s.',
                  floating=(0.0, 1000.0)),
    ParameterSpec('initial_speed', 0.0, 'Speed command of both motors in force at start, rad/s '
                  '(at most max_speed).', floating=(0.0, 1000.0)),
    ParameterSpec('initial_setpoint', 0.0, 'No-load speed the drive applies at start and ramps '
                  'on from, rad/s (at most max_setpoint): a restarted drive takes over a turning '
                  'machine without a dip.', floating=(0.0, 1000.0)),
    ParameterSpec('initial_speed_2', -1.0, 'Motor 2\'s speed command at start, rad/s (at most '
                  'max_speed); -1: initial_speed, as motor 1\'s.', floating=(-1.0, 1000.0),
                  constraints='-1 or in [0, max_speed]'),
    ParameterSpec('initial_setpoint_2', -1.0, 'Motor 2\'s no-load speed at start, rad/s (at most '
                  'max_setpoint); -1: initial_setpoint, as motor 1\'s.', floating=(-1.0, 1000.0),
                  constraints='-1 or in [0, max_setpoint]'),
    ParameterSpec('initial_enabled', True, 'The whole drive switched on at start (motor/enable).'),
    ParameterSpec('initial_enabled_1', True, 'Motor 1 switched on at start (motor/enable_1).'),
    ParameterSpec('initial_enabled_2', True, 'Motor 2 switched on at start (motor/enable_2): a '
                  'restarted drive keeps a tripped motor off.'),
    ParameterSpec('acceleration', 50.0, 'Ramp limit of the speed reference, rad/s^2.',
                  floating=(0.01, 1e5)),
    ParameterSpec('pi_enabled', False, 'Close a PI loop on each motor\'s measured shaft speed '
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


@dataclasses.dataclass
class Motor:
    """The drive's state of one motor.

    Attributes
    ----------
    command : float
        Accepted speed command, rad/s.
    reference : float
        Ramped speed reference, rad/s.
    setpoint : float
        No-load speed applied, rad/s.
    integral : float
        PI integral, rad/s.
    on : bool
        Switched on (its own switch; the drive's is :attr:`MotorNode._drive_on`).
    off_since_ns : int or None
        Simulation time of the joint state newest when it was switched off, ns (None: on, or
        off before any joint state).
    measured : float or None
        Its shaft's newest measured speed, rad/s, in the motor's sense.
    """

    command: float
    reference: float
    setpoint: float
    integral: float = 0.0
    on: bool = True
    off_since_ns: int | None = None
    measured: float | None = None


def shaft_speeds(velocity: list[float]) -> tuple[float, float]:
    """Each motor's shaft speed, rad/s, from ``shafts/joint_states`` velocities.

    Shaft 2 is reported in its own sense of rotation (:func:`vibsep_ros.interface.conversions.
    shaft_joint_values`): motor 2 drives ``phi_2``, whose rate is ``-velocity[1]``.
    """
    return velocity[0], (-velocity[1] if len(velocity) > 1 else velocity[0])


class MotorNode(Node):
    """Speed-command validation, acceleration ramp, optional PI loop and switches of the drive."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(interface.MOTOR_NODE, **kwargs)
        declare_parameters(self, PARAMETERS)
        commands = [self._initial_command(suffix) for suffix in ('', '_2')]
        setpoints = [self._initial_setpoint(suffix) for suffix in ('', '_2')]
        self._motors = [Motor(command, setpoint, setpoint,
                              on=self.get_parameter(f'initial_enabled_{number}').value)
                        for number, command, setpoint in zip((1, 2), commands, setpoints, strict=True)]
        self._drive_on: bool = self.get_parameter('initial_enabled').value
        self._drive_off_since_ns: int | None = None  # simulation time it was switched off, ns
        self._was_powered = [self._powered(index) for index in range(2)]  # as last published
        # Each motor's command last published on speed_cmd_in_force, speed_cmd_2_in_force.
        self._command_in_force: list[float | None] = [None, None]
        # A flood of commands (10 000 a second) would otherwise log 10 000 lines a second.
        self._log_budget = LineBudget()
        self._last_stamp_ns: int | None = None  # stamp of the joint state of the last control step
        # (stamp ns, motor 1's and motor 2's shaft speeds) of the newest joint state
        self._newest: tuple[int, tuple[float, float]] | None = None
        self._followed: float | None = None  # newest shaft speed of the followed machine, rad/s
        self._accepted = 0
        self._rejected = 0
        self._published = [0 for _ in interface.MOTOR_SETPOINTS]  # per setpoint topic
        self._create_endpoints()
        self._start_timers()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        for number in (1, 2):
            self._publish_setpoint(number)
        for publisher, powered in zip(self._enabled_pubs, self._was_powered, strict=True):
            publisher.publish(Bool(data=powered))
        self._publish_switches_in_force()
        self._publish_command_in_force()
        self.get_logger().info('drive ready, speed command ' + ' and '.join(
            sorted({f'{command:g}' for command in commands})) + ' rad/s' + ''.join(
            f'; {name} switched off' for name, on in (
                ('drive', self._drive_on), ('motor 1', self._motors[0].on),
                ('motor 2', self._motors[1].on)) if not on))

    @property
    def _setpoint(self) -> float:
        """Motor 1's setpoint (the geared drive's only motor), rad/s."""
        return self._motors[0].setpoint

    def _initial_command(self, suffix: str) -> float:
        """``initial_speed`` (``suffix`` '') or ``initial_speed_2`` ('_2', -1: the former),
        checked as a speed command; ValueError naming it if refused."""
        name = 'initial_speed' + suffix
        initial: float = self.get_parameter(name).value
        if suffix and initial == -1.0:
            return self._initial_command('')
        error = speed_command_error(initial, self.get_parameter('max_speed').value)
        if error is not None:
            raise ValueError(f'{name}: {error}')
        return initial

    def _initial_setpoint(self, suffix: str) -> float:
        """``initial_setpoint`` (``suffix`` '') or ``initial_setpoint_2`` ('_2', -1: the former),
        in [0, ``max_setpoint``]; ValueError naming it if not."""
        name = 'initial_setpoint' + suffix
        initial: float = self.get_parameter(name).value
        if suffix and initial == -1.0:
            return self._initial_setpoint('')
        limit = self.get_parameter('max_setpoint').value
        if not 0.0 <= initial <= limit:
            raise ValueError(f'{name}: must be {"-1 or " if suffix else ""}in [0, max_setpoint '
                             f'{limit:g}] rad/s (got {initial:g})')
        return initial

    def _create_endpoints(self) -> None:
        def publisher(name: str) -> Any:
            message_type, qos = profiles.TOPICS[name]
            return self.create_publisher(message_type, name, qos)

        self._setpoint_pubs = [publisher(name) for name in interface.MOTOR_SETPOINTS]
        self._enabled_pubs = [publisher(name) for name in interface.MOTOR_ENABLED]
        self._command_in_force_pubs = [publisher(name) for name in (
            interface.SPEED_CMD_IN_FORCE, interface.SPEED_CMD_2_IN_FORCE)]
        self._switch_in_force_pubs = [publisher(name) for name in interface.ENABLE_IN_FORCE]
        self._diag_pub = self.create_publisher(
            DiagnosticArray, interface.DIAGNOSTICS, profiles.DIAGNOSTICS_QOS)
        self._command_subs = [
            self.create_subscription(Float64, topic, functools.partial(self._on_speed_cmd, motors),
                                     profiles.COMMAND_QOS)
            for topic, motors in ((interface.SPEED_CMD, (1, 2)), (interface.SPEED_CMD_1, (1,)),
                                  (interface.SPEED_CMD_2, (2,)))]
        self._enable_srvs = [
            self.create_service(SetBool, name, functools.partial(self._on_enable, motor))
            for name, motor in ((interface.ENABLE_SERVICE, None), (interface.ENABLE_1_SERVICE, 1),
                                (interface.ENABLE_2_SERVICE, 2))]
        self._intake = Intake(self)
        self._joint_sub = self._intake.subscribe_in_memory(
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
        command = max(motor.command for motor in self._motors)
        if max_speed < command:
            return SetParametersResult(
                successful=False,
                reason=f'max_speed: must be >= the current speed command {command:g} rad/s '
                       f'(got {max_speed:g})')
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, parameters: list[Parameter]) -> None:
        if any(p.name == 'pi_enabled' for p in parameters):
            for motor in self._motors:
                motor.integral = 0.0
        if any(p.name == 'control_period' for p in parameters):
            self._control_timer.timer_period_ns = round(
                self.get_parameter('control_period').value * 1e9)

    def _on_speed_cmd(self, motors: tuple[int, ...], message: Float64) -> None:
        which = 'speed command' if len(motors) > 1 else f'motor {motors[0]} speed command'
        commands = sorted({self._motors[m - 1].command for m in motors})
        kept = (f'{commands[0]:g}' if len(commands) == 1 else
                ' and '.join(f'{self._motors[m - 1].command:g}' for m in motors))
        error = speed_command_error(message.data, self.get_parameter('max_speed').value)
        if error is not None:
            self._rejected += 1
            if self._log_budget.allow():
                prefix = '' if len(motors) > 1 else f'motor {motors[0]}: '
                self.get_logger().warn(f'{prefix}{error}; keeping {kept} rad/s'
                                       + self._log_budget.suffix())
            return
        self._accepted += 1
        for motor in motors:
            self._motors[motor - 1].command = message.data
        if self._log_budget.allow():
            self.get_logger().info(f'{which} {message.data:g} rad/s' + self._log_budget.suffix())

    def _on_enable(self, motor: int | None, request: SetBool.Request,
                   response: SetBool.Response) -> SetBool.Response:
        """Switch the drive (``motor`` None) or one motor on (``request.data`` true) or off."""
        self._take_joint_states()  # the simulation time of the switch: the newest joint state's
        now_ns = self._newest[0] if self._newest is not None else None
        on = bool(request.data)
        name = 'drive' if motor is None else f'motor {motor}'
        changed = on != (self._drive_on if motor is None else self._motors[motor - 1].on)
        if motor is None:
            self._drive_on = on
            if changed:
                self._drive_off_since_ns = None if on else now_ns
        else:
            self._motors[motor - 1].on = on
            if changed:
                self._motors[motor - 1].off_since_ns = None if on else now_ns
        self._apply_switches()
        if changed:
            self._publish_switches_in_force()
        at = 'before the first joint state' if now_ns is None else f'at t = {now_ns * 1e-9:.3f} s'
        response.success = True
        response.message = (f'{name} switched {"on" if on else "off"} {at}' if changed
                            else f'{name} already {"on" if on else "off"}')
        if changed and on:
            self.get_logger().info(response.message)
        elif changed:
            self.get_logger().warn(response.message)
        return response

    def _powered(self, index: int) -> bool:
        """Whether motor ``index + 1`` is switched on, and so is the drive."""
        return self._drive_on and self._motors[index].on

    def _apply_switches(self) -> None:
        """Publish each motor's power (its own switch and the drive's) where it changed.

        A motor powered again ramps from its shaft's speed with its PI integral cleared, as a
        drive taking over a turning machine does.
        """
        for index, motor in enumerate(self._motors):
            powered = self._powered(index)
            if powered == self._was_powered[index]:
                continue
            self._was_powered[index] = powered
            if powered and motor.measured is not None:
                motor.reference = min(max(motor.measured, 0.0), self.get_parameter('max_setpoint').value)
                motor.integral = 0.0
            self._enabled_pubs[index].publish(Bool(data=powered))

    def _take_joint_states(self) -> None:
        """Take the queued joint states; the newest one with a velocity becomes ``_newest``."""
        taken = [data for data, _ in drain(self._joint_sub)]
        for data in reversed(taken):
            message = deserialize_message(data, JointState)
            if message.velocity:
                self._newest = (ns_from_stamp(message.header.stamp), shaft_speeds(message.velocity))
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
        previous, self._last_stamp_ns = self._last_stamp_ns, stamp_ns
        went_back = previous is not None and stamp_ns < previous
        for motor, speed in zip(self._motors, measured, strict=True):
            motor.measured = speed
            if went_back:
                # Simulation time went back (the simulator was reset): the shafts are at rest.
                motor.reference, motor.integral = 0.0, 0.0
        # The first joint state and the one after a reset start the clock (no time has passed).
        dt = 0.0 if previous is None or went_back else (stamp_ns - previous) * 1e-9
        if self._followed is not None:
            # Following: the machine's speed, within the accepted commands, is the command.
            followed = min(max(self._followed, 0.0), self.get_parameter('max_speed').value)
            for motor in self._motors:
                motor.command = followed
        for index, motor in enumerate(self._motors):
            # A switched-off motor gives no torque: its setpoint stays as it was.
            if self._powered(index):
                self._control_step(index + 1, motor, dt)
        self._publish_command_in_force()

    def _control_step(self, number: int, motor: Motor, dt: float) -> None:
        """Ramp motor ``number``'s reference and apply the optional PI loop over ``dt`` s of
        simulation time, on its shaft's measured speed (rad/s)."""
        motor.reference = ramp_toward(
            motor.reference, motor.command, self.get_parameter('acceleration').value * dt)
        limit = self.get_parameter('max_setpoint').value
        setpoint = motor.reference
        if self.get_parameter('pi_enabled').value and motor.measured is not None:
            error = motor.reference - motor.measured
            proportional = self.get_parameter('kp').value * error
            # Conditional integration: the integral stops growing while the output saturates.
            integral = motor.integral + self.get_parameter('ki').value * error * dt
            unclamped = motor.reference + proportional + integral
            if 0.0 <= unclamped <= limit:
                motor.integral = integral
            setpoint = motor.reference + proportional + motor.integral
        setpoint = min(max(setpoint, 0.0), limit)
        # The setpoint topics are latched, so an unchanged value is not sent again: at a steady
        # command the simulator is not woken 200 times a second for nothing.
        if setpoint != motor.setpoint:
            motor.setpoint = setpoint
            self._publish_setpoint(number)

    def _publish_setpoint(self, number: int) -> None:
        self._setpoint_pubs[number - 1].publish(Float64(data=self._motors[number - 1].setpoint))
        self._published[number - 1] += 1

    def _publish_command_in_force(self) -> None:
        # Latched, and sent at most once a control step: a flood of commands is not echoed.
        for index, (motor, publisher) in enumerate(zip(self._motors, self._command_in_force_pubs,
                                                       strict=True)):
            if motor.command != self._command_in_force[index]:
                self._command_in_force[index] = motor.command
                publisher.publish(Float64(data=motor.command))

    def _publish_switches_in_force(self) -> None:
        """Publish the drive's, motor 1's and motor 2's own switches (latched)."""
        for publisher, on in zip(self._switch_in_force_pubs,
                                 (self._drive_on, *(motor.on for motor in self._motors)), strict=True):
            publisher.publish(Bool(data=on))

    def _switch_report(self) -> tuple[bytes, str]:
        """Level and message of the switches: ERROR for a motor off, WARN for the drive off."""
        def since(stamp_ns: int | None) -> str:
            return 'before the first joint state' if stamp_ns is None else f'since t = {stamp_ns * 1e-9:.3f} s'
        off = [f'motor {number} switched off {since(motor.off_since_ns)}'
               for number, motor in enumerate(self._motors, start=1) if not motor.on]
        if off:
            return ERROR, '; '.join(off + ([] if self._drive_on else ['drive switched off']))
        if not self._drive_on:
            return WARN, f'drive switched off {since(self._drive_off_since_ns)} (coasting)'
        return OK, 'running'

    def _publish_diagnostics(self) -> None:
        first, second = self._motors

        def speed(value: float | None) -> str:
            return 'none' if value is None else f'{value:.6g}'
        values = {
            'speed_command_rad_s': f'{first.command:.6g}',
            'reference_rad_s': f'{first.reference:.6g}',
            'setpoint_rad_s': f'{first.setpoint:.6g}',
            'measured_speed_rad_s': speed(first.measured),
            'speed_command_2_rad_s': f'{second.command:.6g}',
            'reference_2_rad_s': f'{second.reference:.6g}',
            'setpoint_2_rad_s': f'{second.setpoint:.6g}',
            'measured_speed_2_rad_s': speed(second.measured),
            'drive_enabled': str(self._drive_on),
            'motor_1_enabled': str(first.on),
            'motor_2_enabled': str(second.on),
            'pi_enabled': str(self.get_parameter('pi_enabled').value),
            'commands_accepted': str(self._accepted),
            'commands_rejected': str(self._rejected),
        }
        # One count per topic: the logger compares each topic's count with what it received.
        values.update({interface.published_count_key(name): str(count)
                       for name, count in zip(interface.MOTOR_SETPOINTS, self._published, strict=True)})
        level, message = self._switch_report()
        # Stamped with the simulation time of the last control step, once there is one.
        self._diag_pub.publish(status_array(
            [status(self.get_fully_qualified_name(), level, message, values)], self._last_stamp_ns))


def main(args: list[str] | None = None) -> int:
    """Run the motor node until interrupted; exit code 2 (usage) for a bad configuration."""
    return run(MotorNode, (ValueError,), args, logger_name=interface.MOTOR_NODE,
               executor_class=EventsExecutor)
