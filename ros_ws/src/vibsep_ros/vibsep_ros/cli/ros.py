"""``vibsep-ros``: command a running twin without ros2cli.

    vibsep-ros [--namespace NS] speed RAD_S | pause | resume | reset | step | status
    vibsep-ros [--namespace NS] motor off|on [1|2]
    vibsep-ros [--namespace NS] get NODE NAME | set NODE NAME VALUE

Exit code 0 on success, 1 when the twin refused or did not answer within ``--timeout``.
"""

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import rclpy
import yaml

# The message packages are rosidl-generated and ship no py.typed.
from diagnostic_msgs.msg import DiagnosticArray  # type: ignore[import-untyped]
from geometry_msgs.msg import PoseStamped  # type: ignore[import-untyped]
from rcl_interfaces.msg import ParameterType  # type: ignore[import-untyped]
from rcl_interfaces.srv import (  # type: ignore[import-untyped]
    GetParameters,
    GetParameterTypes,
    SetParameters,
)
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from sensor_msgs.msg import JointState  # type: ignore[import-untyped]
from std_msgs.msg import Float64  # type: ignore[import-untyped]
from std_srvs.srv import SetBool, Trigger  # type: ignore[import-untyped]

from vibsep_core.exit_codes import EXIT_INTERRUPTED
from vibsep_ros import interface
from vibsep_ros.interface import profiles

#: Received messages by relative topic name.
Received = dict[str, list[Any]]

PARAMETER_TYPES = {
    ParameterType.PARAMETER_BOOL: Parameter.Type.BOOL,
    ParameterType.PARAMETER_INTEGER: Parameter.Type.INTEGER,
    ParameterType.PARAMETER_DOUBLE: Parameter.Type.DOUBLE,
    ParameterType.PARAMETER_STRING: Parameter.Type.STRING,
    ParameterType.PARAMETER_DOUBLE_ARRAY: Parameter.Type.DOUBLE_ARRAY,
}


class CommandError(RuntimeError):
    """The twin refused a request or did not answer; the message says which."""


class TwinClient:
    """Requests to one twin (one namespace) from a short-lived node."""

    def __init__(self, namespace: str, timeout: float) -> None:
        self.namespace = '/' + namespace.strip('/')
        self.timeout = timeout
        self.node = Node('vibsep_ros_cli', namespace=self.namespace,
                         start_parameter_services=False)

    def name(self, relative: str) -> str:
        """The absolute name of ``relative`` in the twin's namespace."""
        return interface.resolve(self.namespace, relative)

    def call(self, service_type: type, name: str, request: Any) -> Any:
        """Call service ``name`` and return its response, bounded by the timeout."""
        client = self.node.create_client(service_type, name)
        try:
            if not client.wait_for_service(timeout_sec=self.timeout):
                raise CommandError(f'no service {self.name(name)} within {self.timeout:g} s '
                                   '(is the twin running in this namespace?)')
            future = client.call_async(request)
            rclpy.spin_until_future_complete(self.node, future, timeout_sec=self.timeout)
            if not future.done():
                raise CommandError(f'{self.name(name)} did not answer within {self.timeout:g} s')
            return future.result()
        finally:
            self.node.destroy_client(client)

    def trigger(self, name: str) -> str:
        """Call the ``std_srvs/Trigger`` service ``name``; its message."""
        response = self.call(Trigger, name, Trigger.Request())
        if not response.success:
            raise CommandError(response.message)
        return response.message

    def switch(self, name: str, data: bool) -> str:
        """Call the ``std_srvs/SetBool`` service ``name``; its message."""
        response = self.call(SetBool, name, SetBool.Request(data=data))
        if not response.success:
            raise CommandError(response.message)
        return response.message

    def pause(self, paused: bool) -> str:
        """Pause or resume the simulator; its message."""
        return self.switch(interface.PAUSE_SERVICE, paused)

    def enable(self, motor: int | None, on: bool) -> str:
        """Switch the drive (``motor`` None: off is a coast-down) or motor 1 or 2 (a trip) on or
        off; the drive's message (what it switched, at which simulation time)."""
        name = interface.ENABLE_SERVICE if motor is None else interface.MOTOR_ENABLE_SERVICES[motor - 1]
        return self.switch(name, on)

    def collect(self, topics: Mapping[str, type], duration: float,
                started: Callable[[Received], bool] | None = None) -> Received:
        """Messages received on ``{name: type}`` (relative names) during ``duration`` s.

        The window starts once every subscription has matched a publisher and, if given,
        ``started(received)`` is true (within the timeout): a reader that has matched a writer
        receives nothing until that writer has matched it too, which can take a second more.
        """
        received: Received = {name: [] for name in topics}
        subscriptions = [
            self.node.create_subscription(
                message_type, name, received[name].append, profiles.TOPICS[name][1])
            for name, message_type in topics.items()]
        # Discovery of a new participant can take a few seconds: start the window once matched.
        end = time.monotonic() + self.timeout
        while (any(s.get_publisher_count() == 0 for s in subscriptions)
               or (started is not None and not started(received))) and time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.05)
        end = time.monotonic() + duration
        while time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.05)
        for subscription in subscriptions:
            self.node.destroy_subscription(subscription)
        return received

    def latest_status(self, node_name: str, messages: list[Any]) -> dict[str, str] | None:
        """Key-value dict of the last diagnostics status of ``node_name`` in ``messages``."""
        wanted = interface.resolve(self.namespace, node_name)
        for array in reversed(messages):
            for status in array.status:
                if status.name == wanted:
                    return {item.key: item.value for item in status.values}
        return None

    def speed(self, value: float) -> str:
        """Send a speed command and report whether the motor node accepted it."""
        publisher = self.node.create_publisher(
            Float64, interface.SPEED_CMD, profiles.COMMAND_QOS)
        end = time.monotonic() + self.timeout
        while publisher.get_subscription_count() == 0:
            if time.monotonic() > end:
                raise CommandError(f'no subscriber on {self.name(interface.SPEED_CMD)} within '
                                   f'{self.timeout:g} s (is the motor node running?)')
            rclpy.spin_once(self.node, timeout_sec=0.05)
        before = self._motor_counts()
        publisher.publish(Float64(data=value))
        publisher.wait_for_all_acked(Duration(seconds=self.timeout))
        end = time.monotonic() + self.timeout + 2.0
        while time.monotonic() < end:
            after = self._motor_counts()
            if after is None or before is None:
                continue
            if after['commands_rejected'] > before['commands_rejected']:
                raise CommandError(f'the motor node rejected {value!r} rad/s and keeps '
                                   f'{after["speed_command_rad_s"]} rad/s (see its log)')
            if after['commands_accepted'] > before['commands_accepted']:
                return f'speed command {value:g} rad/s accepted'
        raise CommandError('no motor diagnostics confirmed the command within '
                           f'{self.timeout + 2.0:g} s')

    def _motor_counts(self) -> dict[str, Any] | None:
        status = self.latest_status(interface.MOTOR_NODE, self.collect(
            {interface.DIAGNOSTICS: DiagnosticArray}, 1.2)[interface.DIAGNOSTICS])
        if status is None:
            return None
        return {'commands_accepted': int(status['commands_accepted']),
                'commands_rejected': int(status['commands_rejected']),
                'speed_command_rad_s': status['speed_command_rad_s']}

    def _twin_data_arrives(self, received: Received) -> bool:
        """Whether the simulator's reports arrive, and its state streams unless it is paused."""
        simulator = self.latest_status(interface.SIMULATOR_NODE, received[interface.DIAGNOSTICS])
        return simulator is not None and (simulator['paused'] == 'True' or (
            bool(received[interface.FRAME_POSE]) and bool(received[interface.JOINT_STATES])))

    def status(self, window: float) -> dict[str, Any]:
        """Amplitude, speed and real-time factor over ``window`` s of wall time."""
        received = self.collect({interface.FRAME_POSE: PoseStamped,
                                 interface.JOINT_STATES: JointState,
                                 interface.DIAGNOSTICS: DiagnosticArray}, window,
                                started=self._twin_data_arrives)
        poses = received[interface.FRAME_POSE]
        simulator = self.latest_status(interface.SIMULATOR_NODE, received[interface.DIAGNOSTICS])
        if not poses and simulator is None:
            raise CommandError(f'no message on {self.name(interface.FRAME_POSE)} within '
                               f'{window:g} s (is the twin running in this namespace?)')
        positions = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                              for p in poses]).reshape(-1, 3)
        # Half the peak-to-peak excursion over the window; none while paused (nothing moves).
        amplitude_mm = (0.5 * (positions.max(axis=0) - positions.min(axis=0)) * 1e3
                        if poses else np.full(3, math.nan))
        joints = received[interface.JOINT_STATES]
        return {
            'namespace': self.namespace,
            'sim_time_s': float(simulator['sim_time_s']) if simulator else
            poses[-1].header.stamp.sec + poses[-1].header.stamp.nanosec * 1e-9,
            'pose_amplitude_mm': dict(zip('XYZ', amplitude_mm.round(4).tolist(), strict=True)),
            'shaft_speed_rad_s': joints[-1].velocity[0] if joints else math.nan,
            'real_time_factor': (float(simulator['real_time_factor_achieved'])
                                 if simulator else math.nan),
            'paused': simulator['paused'] == 'True' if simulator else None,
            'overruns': int(simulator['overruns']) if simulator else None,
        }

    def _parameter_service(self, service_type: type, node_name: str, suffix: str, request: Any) -> Any:
        return self.call(service_type, f'{node_name}/{suffix}', request)

    def get_parameter(self, node_name: str, name: str) -> Any:
        """The value of parameter ``name`` of node ``node_name``."""
        response = self._parameter_service(GetParameters, node_name, 'get_parameters',
                                           GetParameters.Request(names=[name]))
        value = parameter_value_to_python(response.values[0])
        if value is None:
            raise CommandError(f'{node_name} has no parameter {name}')
        return value

    def set_parameter(self, node_name: str, name: str, text: str) -> str:
        """Set parameter ``name`` of ``node_name`` from ``text``, typed as declared."""
        types = self._parameter_service(GetParameterTypes, node_name, 'get_parameter_types',
                                        GetParameterTypes.Request(names=[name])).types
        if not types or types[0] not in PARAMETER_TYPES:
            raise CommandError(f'{node_name} has no settable parameter {name}')
        kind = PARAMETER_TYPES[types[0]]
        value = yaml.safe_load(text)
        try:
            if kind is Parameter.Type.DOUBLE:
                value = float(value)
            elif kind is Parameter.Type.DOUBLE_ARRAY:
                value = [float(v) for v in (value if isinstance(value, list) else
                                            str(text).split(','))]
            elif kind is Parameter.Type.STRING:
                value = str(text)
            parameter = Parameter(name, kind, value)
        except (TypeError, ValueError) as error:
            raise CommandError(f'{name}: {text!r} is not a {kind.name.lower()} ({error})') from None
        result = self._parameter_service(
            SetParameters, node_name, 'set_parameters',
            SetParameters.Request(parameters=[parameter.to_parameter_msg()])).results[0]
        if not result.successful:
            raise CommandError(f'refused: {result.reason}')
        return f'{node_name} {name} = {value}'


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``vibsep-ros``."""
    parser = argparse.ArgumentParser(prog='vibsep-ros', description=__doc__.split('\n')[0])
    parser.add_argument('--namespace', default=interface.DEFAULT_NAMESPACE,
                        help='namespace of the twin (default %(default)s)')
    parser.add_argument('--timeout', type=float, default=10.0,
                        help='seconds to wait for the twin (default %(default)s)')
    commands = parser.add_subparsers(dest='command', required=True)
    speed = commands.add_parser('speed', help='command the drive speed, rad/s')
    speed.add_argument('value', type=float, metavar='RAD_S')
    commands.add_parser('pause', help='pause the simulation')
    commands.add_parser('resume', help='resume the simulation')
    commands.add_parser('reset', help='back to rest at static equilibrium, time zero')
    commands.add_parser('step', help='advance one publish period while paused')
    motor = commands.add_parser('motor', help='switch the drive off (a coast-down) or on, or one '
                                'motor of the ungeared machine (off: a trip)')
    motor.add_argument('state', choices=('off', 'on'))
    motor.add_argument('which', nargs='?', type=int, choices=(1, 2), default=None,
                       help='motor 1 or 2 alone (motor/enable_1, motor/enable_2; default the '
                       'whole drive, motor/enable)')
    status = commands.add_parser('status', help='pose amplitude, shaft speed, real-time factor')
    status.add_argument('--window', type=float, default=2.0,
                        help='seconds of messages to look at (default %(default)s)')
    status.add_argument('--json', action='store_true', help='print one JSON object')
    get = commands.add_parser('get', help='read a node parameter')
    get.add_argument('node', choices=(interface.SIMULATOR_NODE, interface.MOTOR_NODE))
    get.add_argument('name')
    set_ = commands.add_parser('set', help='change a node parameter (validated by the node)')
    set_.add_argument('node', choices=(interface.SIMULATOR_NODE, interface.MOTOR_NODE))
    set_.add_argument('name')
    set_.add_argument('value')
    return parser


def format_status(status: Mapping[str, Any]) -> str:
    """The result of :meth:`TwinClient.status` as one line."""
    amplitude = ', '.join(f'{axis} {value:.4f}' for axis, value in
                          status['pose_amplitude_mm'].items())
    return (f"{status['namespace']}: t = {status['sim_time_s']:.3f} s, "
            f"pose amplitude (mm) {amplitude}, shaft speed {status['shaft_speed_rad_s']:.3f} rad/s, "
            f"real-time factor {status['real_time_factor']:.3f}, paused {status['paused']}, "
            f"overruns {status['overruns']}")


def run_command(client: TwinClient, args: argparse.Namespace) -> str:
    """Execute the parsed command; return the text to print."""
    if args.command == 'speed':
        return client.speed(args.value)
    if args.command in ('pause', 'resume'):
        return client.pause(args.command == 'pause')
    if args.command == 'reset':
        return client.trigger(interface.RESET_SERVICE)
    if args.command == 'step':
        return client.trigger(interface.STEP_SERVICE)
    if args.command == 'motor':
        return client.enable(args.which, args.state == 'on')
    if args.command == 'status':
        status = client.status(args.window)
        return json.dumps(status) if args.json else format_status(status)
    if args.command == 'get':
        return json.dumps(client.get_parameter(args.node, args.name))
    return client.set_parameter(args.node, args.name, args.value)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``vibsep-ros``; returns the exit code."""
    args = build_parser().parse_args(argv)
    rclpy.init(args=['--ros-args', '--log-level', 'warn'])
    client = TwinClient(args.namespace, args.timeout)
    try:
        print(run_command(client, args))
        return 0
    except CommandError as error:
        print(f'vibsep-ros: {error}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    finally:
        client.node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
