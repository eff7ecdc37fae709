"""The supervisor's respawning (``twin.sh --respawn``): restarts and their ROS side.

The supervisor itself stays a plain process manager; with ``--respawn`` it also runs
:class:`SupervisorReporter`, one small ROS node per twin (``<namespace>/supervisor``) in the
supervisor's process, because only a process that outlives the node can say on
``/diagnostics`` that the node is down, when it comes back and how often it was restarted (a
restarted node could report its own restart count, but not the gap). The same node keeps, from
the drive's latched topics, each motor's speed command in force, its setpoint applied and its
switch, and the whole drive's switch, which the restarted drive is given back
(:data:`RESTORED_DRIVE_STATE`): the commands survive the drive, a tripped motor stays off, and
the drive takes over the turning shafts without braking them. It also keeps,
from ``/parameter_events``, every parameter a user changed at run time on any node of the twin
(a raised ``max_speed``, a fault factor of the simulator's model ...): the restarted node is
started with them, so a restart does not undo them (nor refuse a command in force above a
default limit).

A restarted logger continues its bag (``append:=true``: a new split file of the same bag).
A restarted simulator starts from rest at simulation time 0, as after ``simulator/reset``: the
drive ramps up again from rest to the command in force (its ramp restarts when the stamps go
back), the recorders see the stamps go back and the logger reports the silence.
A host that holds the simulator too (``twin.sh --one-process``) restarts the whole twin: its
drive gets back the commands in force and the switches, not the setpoints, since the restarted
simulator's shafts are at rest (it ramps up from rest, as a drive does at a first start).
"""

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray  # type: ignore[import-untyped]  # rosidl-generated: no py.typed
from rcl_interfaces.msg import ParameterEvent  # type: ignore[import-untyped]  # no py.typed
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import qos_profile_parameter_events
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64  # type: ignore[import-untyped]  # rosidl-generated: no py.typed

from vibsep_ros import interface
from vibsep_ros.common import status
from vibsep_ros.interface import profiles
from vibsep_ros.supervisor.host import parse, with_node_arguments
from vibsep_ros.supervisor.identity import NodeIdentity
from vibsep_ros.supervisor.respawn import Backoff, RespawnSettings

# Nodes kept as a pre-imported standby process with its DDS participant discovered already
# (vibsep_ros.supervisor.standby): the simulator, whose absence stops every stream of the twin, and the
# logger, whose absence is a hole in the bag. Their restart then takes a fraction of a second
# of node set-up instead of 1 to 4 s of imports on a loaded 2-core machine and up to ~5 s of
# discovery. The others restart afresh (the simulator keeps the drive's last setpoint; the
# visualizer's gap is in a view, the monitor's and diagnosis' in figures a window long).
STANDBY_NODES = ('simulator', 'logger')

#: What a restarted drive is given back: its parameter <- the drive's latched topic in force.
#: (:data:`RESTORED_SETPOINTS` are left out when the simulator restarts with it.)
RESTORED_DRIVE_STATE = (
    ('initial_speed', interface.SPEED_CMD_IN_FORCE),
    ('initial_speed_2', interface.SPEED_CMD_2_IN_FORCE),
    ('initial_setpoint', interface.SETPOINT),
    ('initial_setpoint_2', interface.SETPOINT_2),
    *zip(('initial_enabled', 'initial_enabled_1', 'initial_enabled_2'), interface.ENABLE_IN_FORCE,
         strict=True),
)
RESTORED_SETPOINTS = ('initial_setpoint', 'initial_setpoint_2')


class Respawner:
    """Which dead nodes to restart when, and what each one's restart looks like.

    Parameters
    ----------
    settings : vibsep_ros.supervisor.respawn.RespawnSettings
    names : iterable of NodeIdentity
        The supervised nodes.
    """

    def __init__(self, settings: RespawnSettings, names: Iterable[NodeIdentity]) -> None:
        self.backoff = {name: Backoff(settings) for name in names}
        self.due: dict[NodeIdentity, float] = {}  # wall time of each pending restart
        self.last_exit: dict[NodeIdentity, int] = {}  # exit code of each node's last death

    def started(self, name: NodeIdentity, now: float) -> None:
        """Node ``name`` was (re)started at wall-clock time ``now`` (s)."""
        self.due.pop(name, None)
        self.backoff[name].started(now)

    def died(self, name: NodeIdentity, code: int, now: float) -> float:
        """Schedule the restart of ``name``; returns its delay, s."""
        self.last_exit[name] = code
        delay = self.backoff[name].died(now)
        self.due[name] = now + delay
        return delay

    def ready(self, now: float) -> list[NodeIdentity]:
        """The nodes whose restart is due at ``now``."""
        return [name for name, at in self.due.items() if at <= now]

    def values(self, name: NodeIdentity, now: float, pid: int | None) -> dict[str, str]:
        """Diagnostics key-values of node ``name`` (``pid`` None while it is down)."""
        backoff = self.backoff[name]
        values = {'state': 'running' if pid is not None else 'restarting',
                  'pid': str(pid) if pid is not None else 'none',
                  'restarts': str(backoff.restarts),
                  'consecutive_failures': str(backoff.consecutive_failures),
                  'last_exit_code': str(self.last_exit.get(name, 'none'))}
        if name in self.due:
            values['restart_in_s'] = f'{max(0.0, self.due[name] - now):.3g}'
        return values


def _argument_value(value: object) -> str:
    """``value`` as a ``-p name:=value`` argument reads it back (YAML, one line)."""
    return yaml.safe_dump(value, default_flow_style=True, width=math.inf).removesuffix(
        '\n...\n').strip()


def restart_arguments(base_name: str, in_force: Mapping[str, float | bool],
                      changed: Mapping[str, object] | None = None, *,
                      shafts_at_rest: bool = False) -> list[str]:
    """Extra ``--ros-args`` of the restart of a node (its base name, no fleet suffix).

    Parameters
    ----------
    base_name : str
        ``logger``, ``motor``, ...
    in_force : dict
        The newest value of each topic of :data:`RESTORED_DRIVE_STATE`
        (:attr:`TwinWatch.in_force`); a topic not there (never heard) is not given back.
    changed : dict, optional
        The node's parameters changed at run time, ``{name: Python value}``
        (:attr:`TwinWatch.changed`); given back first, so the values restored after them win.
    shafts_at_rest : bool
        The simulator restarts with the drive (from rest): the setpoints are not given back.
    """
    extra = [argument for name, value in (changed or {}).items()
             for argument in ('-p', f'{name}:={_argument_value(value)}')]
    if base_name == 'logger':
        return [*extra, '-p', 'append:=true']
    if base_name == interface.MOTOR_NODE:
        for parameter, topic in RESTORED_DRIVE_STATE:
            if shafts_at_rest and parameter in RESTORED_SETPOINTS:
                continue
            value = in_force.get(topic)
            if value is not None and math.isfinite(value):
                extra += ['-p', f'{parameter}:={_argument_value(value)}']
    return extra


def restart_command(base_name: str, command: Sequence[str], in_force: Mapping[str, float | bool],
                    changed: Mapping[str, Mapping[str, object]]) -> tuple[list[str], list[str]]:
    """The command that restarts node ``base_name`` (``host`` for a host of ``--shared`` or
    ``--one-process``).

    Parameters
    ----------
    base_name : str
        Node base name, no fleet suffix.
    command : list of str
        The command it was first started with.
    in_force : dict
        As for :func:`restart_arguments`.
    changed : dict
        ``{node base name: {parameter: value}}`` changed at run time (:attr:`TwinWatch.changed`).

    Returns
    -------
    argv : list of str
        The command with the restart's ``-p`` arguments; a host's go to each node it holds
        (its logger continues its bag like a logger of its own process; its drive, with the
        simulator in the same host, gets no setpoints: the shafts restart from rest).
    extra : list of str
        Those arguments, for the report.
    """
    if base_name != 'host':
        extra = restart_arguments(base_name, in_force, changed.get(base_name))
        return [*command, *extra], extra
    hosted = [name for name, _ in parse(command[1:])]
    extra_by_node = {name: restart_arguments(name, in_force, changed.get(name),
                                             shafts_at_rest=interface.SIMULATOR_NODE in hosted)
                     for name in hosted}
    return (with_node_arguments(command, extra_by_node),
            [argument for arguments in extra_by_node.values() for argument in arguments])


class TwinWatch:
    """The supervisor's node in one twin's namespace."""

    def __init__(self, namespace: str, context: Context) -> None:
        self.namespace = namespace
        self.node = Node(interface.SUPERVISOR_NODE, namespace=namespace, context=context,
                         start_parameter_services=False)
        self.in_force: dict[str, float | bool] = {}  # topic -> newest value
        self.changed: dict[str, dict[str, Any]] = {}  # node base name -> {parameter: value} set at run time
        self.diagnostics = self.node.create_publisher(
            DiagnosticArray, interface.DIAGNOSTICS, profiles.DIAGNOSTICS_QOS)
        for _, topic in RESTORED_DRIVE_STATE:
            message_type = profiles.TOPICS[topic][0]
            self.node.create_subscription(message_type, topic, self._keeper(topic),
                                          profiles.LATEST_SETPOINT_QOS if message_type is Float64
                                          else profiles.LATEST_ENABLED_QOS)
        self.node.create_subscription(ParameterEvent, '/parameter_events',
                                      self._on_parameter_event, qos_profile_parameter_events)

    def _on_parameter_event(self, event: ParameterEvent) -> None:
        prefix = self.namespace.rstrip('/') + '/'
        base_name = event.node.removeprefix(prefix)
        if event.node.startswith(prefix) and '/' not in base_name and event.changed_parameters:
            kept = self.changed.setdefault(base_name, {})
            for parameter in event.changed_parameters:
                kept[parameter.name] = parameter_value_to_python(parameter.value)

    def _keeper(self, topic: str) -> Callable[[Any], None]:
        def keep(message: Any) -> None:
            self.in_force[topic] = message.data
        return keep

    def publish(self, nodes: Mapping[str, Mapping[str, str]]) -> None:
        """Publish the status of this twin's supervised nodes: ``{name: key-values}``."""
        down = sorted(name for name, values in nodes.items() if values['state'] != 'running')
        restarts = {name: int(values['restarts']) for name, values in nodes.items()}
        message = (f'restarting {", ".join(down)}' if down else 'all nodes running') + (
            '; restarts: ' + ', '.join(f'{n} {c}' for n, c in restarts.items() if c)
            if any(restarts.values()) else '')
        self.diagnostics.publish(status.status_array([status.status(
            self.node.get_fully_qualified_name(), status.WARN if down else status.OK, message,
            {f'{name} {key}': value for name, values in nodes.items() for key, value in values.items()})]))


class SupervisorReporter:
    """The supervisor's ROS participant: one :class:`TwinWatch` per twin namespace."""

    def __init__(self, namespaces: Iterable[str]) -> None:
        self.context = rclpy.Context()
        # The supervisor handles its signals itself.
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.twins = {namespace: TwinWatch(namespace, self.context) for namespace in namespaces}
        for twin in self.twins.values():
            self.executor.add_node(twin.node)

    def spin(self, seconds: float) -> None:
        """Take the drive topics' messages for up to ``seconds``."""
        self.executor.spin_once(timeout_sec=seconds)

    def close(self) -> None:
        """Destroy the twins' nodes and shut this participant's context down."""
        for twin in self.twins.values():
            self.executor.remove_node(twin.node)
            twin.node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)
