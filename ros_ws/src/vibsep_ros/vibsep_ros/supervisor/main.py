"""Start the twin's nodes as one supervised group (what ``launch_scripts/twin.sh`` runs).

Ctrl-C, SIGTERM, SIGHUP or the end of ``--duration`` stops every node (SIGINT, then SIGTERM, then
SIGKILL after a grace period each) and exits 0. A node that dies on its own is reported with
its exit code, the others are stopped, and the supervisor exits with that code (1 if it was 0);
with ``--respawn`` (or ``respawn: true`` in the parameter file's ``supervisor`` section) it is
restarted instead, with exponential backoff (:mod:`vibsep_ros.supervisor.respawn`), and reported on
``/diagnostics`` (:mod:`vibsep_ros.supervisor.group`); a node that exits 2 (bad configuration)
still stops the twin, as a restart cannot fix it.
With a process per node (``--process-per-node``, below) the simulator, drive and logger start
first; the visualizer, monitor and diagnosis once every twin's simulator has published its
first pose (at most ``LATE_START_WAIT_S``): on two cores,
all nodes importing at once delayed the first pose by seconds. The logger starts with the
simulator so that the recording begins at its first pose; the Rerun recording begins about a
second later, and the monitor and diagnosis, which need seconds of samples for a window, lose
nothing that matters.
Nodes run in their own sessions, so the terminal's Ctrl-C reaches only the supervisor, which
stops them in order: the recorders last, so they see the end of the run.

Several twins in one DDS domain: their topics are namespaced, but ``/clock`` is global, and
the ROS convention is one ``/clock`` per domain. So the first twin publishes it (the default),
every further one is started with ``--no-clock``; ``--fleet N`` starts N twins (namespaces
``NS_1`` .. ``NS_N``, each with its own recorders and recordings under ``DIR/<name>``) of
which only the first publishes ``/clock``.

By default each whole twin runs as nodes of one process (:mod:`vibsep_ros.supervisor.host`,
reported as ``host`` or ``host_<i>`` with the nodes it holds): no message between the twin's
nodes crosses a process (DDS still carries every topic to outside subscribers); on 2 cores of
an AMD EPYC that takes about 0.6 times the CPU of a process per node
(launch_scripts/bench/RESULTS.md). A node that dies ends that process, and so the twin; with
``--respawn`` the whole twin restarts (the simulator from rest, the drive with its commands and
switches, the bag continued). ``--process-per-node`` runs each node in a process of its own, as
``ros2 run`` would, and a node that dies or is restarted takes only itself down. ``--shared``
is between the two: each twin's logger, visualizer, monitor and diagnosis as nodes of one host,
started with the simulator and stopped last with the recorders (a host that dies takes its four
nodes with it), the simulator and drive in a process each.

Before starting a fleet (``--fleet N``, or any run with ``--strict``) it estimates the CPU the
twins need against the cores (:mod:`vibsep_ros.supervisor.budget`) and says whether they fit;
with ``--strict`` a fleet that will not fit is refused with one line (exit 2).

This is not a ROS node and needs neither ros2cli nor launch; with a full ROS 2 install the
nodes can equally be started by ``ros2 run vibsep_ros simulator`` and ``ros2 run vibsep_ros motor``.
"""

import argparse
import dataclasses
import datetime
import functools
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from types import FrameType

import rclpy
from ament_index_python.packages import get_package_prefix, get_package_share_directory
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from vibsep_core.exit_codes import EXIT_USAGE
from vibsep_core.params import load_params, read_parameter_file
from vibsep_core.processes import stop_with_parent
from vibsep_ros import interface
from vibsep_ros.common import realtime
from vibsep_ros.interface import profiles
from vibsep_ros.supervisor import budget
from vibsep_ros.supervisor.group import STANDBY_NODES, Respawner, SupervisorReporter, restart_command
from vibsep_ros.supervisor.host import NODE_FLAG, NODES as HOSTED_NODES, READERS as HOST_READERS
from vibsep_ros.supervisor.identity import NodeIdentity, Started, Twin
from vibsep_ros.supervisor.respawn import RespawnSettings, settings_from_params_file

#: A node to start: who it is and its command line.
NodeCommand = tuple[NodeIdentity, list[str]]

PACKAGE = 'vibsep_ros'
REPORT_PERIOD_S = 1.0  # wall-clock s between the supervisor's /diagnostics with --respawn
STOP_GRACE_S = 10.0
POLL_S = 0.1


def report(text: str) -> None:
    """Tell the user what the supervisor does (stderr, one line)."""
    print(f'twin: {text}', file=sys.stderr, flush=True)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the command line of ``twin.sh``."""
    parser = argparse.ArgumentParser(
        prog='twin.sh', description='Run the vibsep live twin (simulator, motor drive and, when '
        'installed, the MCAP logger and the Rerun recorder) until Ctrl-C or --duration.')
    parser.add_argument('--duration', type=float, default=None, metavar='S',
                        help='stop after S wall-clock seconds (default: run until Ctrl-C)')
    parser.add_argument('--namespace', default=interface.DEFAULT_NAMESPACE, metavar='NS',
                        help='ROS namespace of the twin (default %(default)s)')
    parser.add_argument('--rtf', type=float, default=1.0, metavar='F',
                        help='real-time factor: 1 real time, 2 twice as fast, 0 as fast as '
                        'possible (default %(default)s)')
    parser.add_argument('--speed', type=float, default=104.72, metavar='RAD_S',
                        help='initial speed command of the drive, rad/s (default %(default)s, '
                        'the paper\'s 1000 rpm; 0 leaves the machine at rest)')
    parser.add_argument('--variant', choices=('exact', 'paper'), default='exact',
                        help='model variant (default %(default)s)')
    parser.add_argument('--params-file', default=None, metavar='YAML',
                        help='ROS parameter file for the nodes (default: the package\'s '
                        'config/twin.yaml), or a machine file (vibsep_core.params.load_params\'s, '
                        'what `vibsep calibrate --out` writes): the package\'s file then, with '
                        'params_file:=YAML for every node that models the machine')
    parser.add_argument('--out', default=None, metavar='DIR',
                        help='directory for the recordings (default out/twin-<time>)')
    parser.add_argument('--no-log', action='store_true', help='do not start the MCAP logger')
    parser.add_argument('--no-rerun', action='store_true',
                        help='do not start the Rerun recorder')
    parser.add_argument('--no-monitor', action='store_true',
                        help='do not start the monitor (operating figures on monitor/metrics)')
    parser.add_argument('--follow', default=None, metavar='NS',
                        help='twin beside a machine: the drive follows the shaft speed on '
                        'NS/shafts/joint_states and the monitor compares NS\'s sensors with this '
                        'twin\'s (monitor/deviation); also implies --no-clock')
    parser.add_argument('--no-clock', action='store_true',
                        help='do not publish /clock (one /clock per DDS domain: pass this to '
                        'every twin but one in a domain)')
    parser.add_argument('--no-sensors', action='store_true',
                        help='do not publish the virtual IMUs (sensors/<name>/imu)')
    parser.add_argument('--fleet', type=int, default=1, metavar='N',
                        help='start N twins in namespaces NS_1 .. NS_N; only the first publishes '
                        '/clock (default %(default)s: one twin in NS)')
    layout = parser.add_mutually_exclusive_group()
    layout.add_argument('--one-process', action='store_true',
                        help='the default: run each twin (simulator, motor, logger, visualizer, '
                        'monitor, diagnosis) as nodes of one process ("host" or "host_<i>" here): '
                        'the messages between them do not cross processes; a node that dies stops '
                        'the whole twin\'s process (with --respawn the whole process restarts)')
    layout.add_argument('--shared', action='store_true',
                        help='run each twin\'s logger, visualizer, monitor and diagnosis as '
                        'nodes of one process, the simulator and motor in one each: a message is '
                        'then delivered once to the readers, not once each')
    layout.add_argument('--process-per-node', action='store_true',
                        help='run each node in a process of its own (the costliest layout): a '
                        'node that dies takes only itself down, and --respawn restarts only it')
    parser.add_argument('--network', action='store_true',
                        help='open DDS discovery to the network (ROS_AUTOMATIC_DISCOVERY_RANGE='
                        'SUBNET); by default it stays on this host')
    parser.add_argument('--respawn', action='store_true',
                        help='restart a node that dies, with exponential backoff, reported on '
                        '/diagnostics (<namespace>/supervisor) and here; also "respawn: true" '
                        'in the parameter file\'s supervisor section (without it a dying node '
                        'stops the twin)')
    parser.add_argument('--realtime-priority', type=int, default=0, metavar='P',
                        help='run each simulator\'s physics thread under SCHED_FIFO at priority P '
                        f'(1..{realtime.MAX_PRIORITY}; ros2_control uses {realtime.RECOMMENDED_PRIORITY}): '
                        'the physics keeps its schedule before every normal thread when the machine is busy (a '
                        'fleet on a small machine). Needs root, CAP_SYS_NICE or ulimit -r >= P; '
                        'refused, the twin runs at normal priority and says so (default 0: '
                        'normal scheduling)')
    parser.add_argument('--strict', action='store_true',
                        help='refuse to start (exit 2) when the CPU budget estimated for the '
                        'twins exceeds what this machine keeps real time with (checked for '
                        '--fleet N > 1 anyway, as a warning)')
    args = parser.parse_args(argv)
    if args.duration is not None and not args.duration > 0:
        parser.error(f'--duration: must be > 0 s (got {args.duration:g})')
    # One process per twin unless another layout was chosen (argparse keeps the three exclusive).
    args.one_process = not (args.shared or args.process_per_node)
    if args.fleet < 1:
        parser.error(f'--fleet: must be >= 1 twins (got {args.fleet})')
    if not args.rtf >= 0:
        parser.error(f'--rtf: must be >= 0 (got {args.rtf:g})')
    if not 0 <= args.realtime_priority <= realtime.MAX_PRIORITY:
        parser.error(f'--realtime-priority: must be in [0, {realtime.MAX_PRIORITY}] '
                     f'(got {args.realtime_priority})')
    if not args.namespace.startswith('/'):
        args.namespace = '/' + args.namespace
    args.machine_file = None
    if args.params_file is not None:
        try:
            args.machine_file = machine_file(args.params_file)
        except (OSError, ValueError) as error:
            parser.exit(EXIT_USAGE, f'twin.sh: --params-file: {error}\n')
        if args.machine_file is not None:
            args.params_file = None
    if args.follow is not None:
        args.follow = '/' + args.follow.strip('/')
        if args.follow == '/' or args.follow == args.namespace.rstrip('/') or args.fleet != 1:
            parser.error(f'--follow: must name another machine\'s namespace than --namespace '
                         f'{args.namespace}, with one twin (got {args.follow})')
        # The followed machine (a twin or a measured one) owns the domain's /clock.
        args.no_clock = True
    return args


#: The nodes whose ``params_file`` parameter names the machine they model.
MACHINE_NODES = ('simulator', 'monitor', 'diagnosis', 'visualizer')


def machine_file(path: str) -> str | None:
    """The absolute path of ``path`` if it is a machine file, None if a ROS parameter file.

    A ROS parameter file maps node names to sections holding ``ros__parameters``; a machine
    file maps the model's keys to values (and an optional ``spec:`` section), as
    :func:`vibsep_core.params.load_params` reads it, which validates it here.

    Raises
    ------
    OSError
        The file cannot be read.
    ValueError
        Not YAML, or a machine file with a bad value (the message names the field and its rule).
    """
    document = read_parameter_file(path)
    if any(isinstance(section, dict) and 'ros__parameters' in section for section in document.values()):
        return None
    load_params(path)
    return str(Path(path).resolve())


#: The nodes that write recordings.
RECORDING_NODES = ('logger', 'visualizer')
#: Processes stopped last, so that they see the end of the run: the recording nodes, and a host,
#: which holds them when they run.
RECORDERS = (*RECORDING_NODES, 'host')
#: Nodes started once the simulators publish (see the module docstring).
LATE_NODES = ('visualizer', 'monitor', 'diagnosis')
#: Wall-clock s the late nodes wait at most for the first poses (a numba compile on a fresh
#: clone takes about ten).
LATE_START_WAIT_S = 30.0


def is_late(identity: NodeIdentity) -> bool:
    """True for a node started after the first poses."""
    return identity.kind in LATE_NODES


def wait_for_first_poses(namespaces: Iterable[str], timeout_s: float,
                         keep_waiting: Callable[[], bool]) -> set[str]:
    """Wait until each twin's ``frame/pose`` has carried a message.

    Parameters
    ----------
    namespaces : sequence of str
        The twins' namespaces.
    timeout_s : float
        Wall-clock s at most.
    keep_waiting : callable
        Returns False to end the wait early (a node exited, a stop was requested).

    Returns
    -------
    set of str
        The namespaces without a pose yet (empty when every simulator publishes).
    """
    waiting = set(namespaces)
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    executor = SingleThreadedExecutor(context=context)
    node = Node('supervisor_start', context=context, use_global_arguments=False,
                start_parameter_services=False, enable_rosout=False)
    try:
        message_type, qos = profiles.TOPICS[interface.FRAME_POSE]
        for namespace in tuple(waiting):
            node.create_subscription(message_type, interface.resolve(namespace, interface.FRAME_POSE),
                                     functools.partial(_pose_seen, waiting, namespace), qos)
        executor.add_node(node)
        deadline = time.monotonic() + timeout_s
        while waiting and keep_waiting() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=POLL_S)
        return waiting
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def _pose_seen(waiting: set[str], namespace: str, _message: object) -> None:
    waiting.discard(namespace)


def fleet(args: argparse.Namespace, out_dir: Path) -> list[Twin]:
    """The twins of the command line: one, or ``--fleet N`` numbered 1 .. N."""
    if args.fleet == 1:
        return [Twin(None, args.namespace, out_dir, not args.no_clock)]
    return [Twin(index, f'{args.namespace.rstrip("/")}_{index}',
                 out_dir / f'{args.namespace.strip("/").replace("/", "_")}_{index}',
                 index == 1 and not args.no_clock) for index in range(1, args.fleet + 1)]


def node_commands(args: argparse.Namespace, executables_dir: Path, out_dir: Path) -> list[NodeCommand]:
    """The command line of each node to start, in start order (recorders first).

    Returns
    -------
    list of (NodeIdentity, list of str)
        ``(identity, argv)`` for the nodes whose executables are installed; with ``--fleet``
        each twin's nodes carry its number.
    """
    return [(twin.node(kind), argv) for twin in fleet(args, out_dir)
            for kind, argv in _twin_commands(args, executables_dir, twin)]


def _params_file(args: argparse.Namespace) -> str:
    return args.params_file or str(
        Path(get_package_share_directory(PACKAGE)) / 'config' / 'twin.yaml')


def _twin_commands(args: argparse.Namespace, executables_dir: Path,
                   twin: Twin) -> list[tuple[str, list[str]]]:
    """``(node kind, argv)`` of one twin's nodes, in start order."""
    namespace, out_dir, clock = twin.namespace, twin.out_dir, twin.publishes_clock
    params_file = _params_file(args)
    common = ['--ros-args', '-r', f'__ns:={namespace}', '--params-file', params_file]
    nodes: list[tuple[str, list[str]]] = []
    # A machine file: every node that models the machine reads it (its -p beats the file's).
    machine = [] if args.machine_file is None else ['-p', f'params_file:={args.machine_file}']
    # Recorders (the logger helper's executables), started when installed and not disabled.
    recorders = [
        ('logger', args.no_log, [f'output:={out_dir / "bag"}']),
        ('visualizer', args.no_rerun, [f'output:={out_dir / "twin.rrd"}']),
    ]
    for name, disabled, parameters in recorders:
        executable = executables_dir / name
        if not disabled and executable.exists():
            settings = [item for parameter in [*parameters, f'record_namespace:={namespace}']
                        for item in ('-p', parameter)]
            nodes.append((name, [str(executable), *common, *settings]))
    nodes.append(('simulator', [str(executables_dir / 'simulator'), *common,
                                '-p', f'real_time_factor:={args.rtf!r}',
                                '-p', f'variant:={args.variant}',
                                '-p', f'publish_clock:={"true" if clock else "false"}',
                                '-p', f'sensors_enabled:={"false" if args.no_sensors else "true"}',
                                *(['-p', f'realtime_priority:={args.realtime_priority}']
                                  if args.realtime_priority else [])]))
    follow = [] if args.follow is None else [
        '-p', f'follow_topic:={interface.resolve(args.follow, interface.JOINT_STATES)}',
        '-p', 'pi_enabled:=true']
    nodes.append(('motor', [str(executables_dir / 'motor'), *common,
                            '-p', f'initial_speed:={args.speed!r}', *follow]))
    if not args.no_monitor and (executables_dir / 'monitor').exists():
        source = [] if args.follow is None else ['-p', f'source_namespace:={args.follow}']
        nodes.append(('monitor', [str(executables_dir / 'monitor'), *common, *source]))
    if not args.no_sensors and (executables_dir / 'diagnosis').exists():
        nodes.append(('diagnosis', [str(executables_dir / 'diagnosis'), *common]))
    nodes = [(name, [*argv, *machine] if name in MACHINE_NODES else argv) for name, argv in nodes]
    if args.one_process:
        return _hosted(executables_dir, nodes, tuple(HOSTED_NODES))
    return _hosted(executables_dir, nodes) if args.shared else nodes


def fleet_budget(args: argparse.Namespace, nodes: Sequence[NodeCommand], scale: float,
                 cores: int | None = None) -> budget.Budget:
    """The CPU budget of the fleet of ``nodes`` (one twin's processes times ``--fleet``)."""
    first = nodes[0][0].twin
    processes = [(identity.kind, held_nodes(argv)) for identity, argv in nodes if identity.twin == first]
    return budget.estimate(args.fleet, processes, sensors=not args.no_sensors, scale=scale,
                           cores=cores)


def one_process_advice(args: argparse.Namespace, executables_dir: Path, scale: float,
                       cores: int | None = None) -> str:
    """What ``--one-process`` would change for a fleet that does not fit ('' if it is that layout)."""
    if args.one_process:
        return ''
    cheapest = argparse.Namespace(**{**vars(args), 'one_process': True, 'shared': False,
                                     'process_per_node': False})
    estimate = fleet_budget(cheapest, node_commands(cheapest, executables_dir, Path('/out')), scale, cores)
    if estimate.fits:
        return f'; with --one-process they fit ({estimate.needed:.0f} % of {estimate.cores} cores)'
    return f'; with --one-process at most {estimate.most_twins} fit'


def realtime_advice(args: argparse.Namespace) -> str:
    """What ``--realtime-priority`` would change for a fleet run without it ('' otherwise): the
    same CPU, but the physics first when the machine is busy (doc/operations.md)."""
    if args.fleet < 2 or args.realtime_priority:
        return ''
    return (f'; --realtime-priority {realtime.RECOMMENDED_PRIORITY} keeps each physics on time when the '
            'machine is busy (root or CAP_SYS_NICE)')


def held_nodes(argv: Sequence[str]) -> list[str]:
    """The nodes a host's command ``argv`` holds, in order ([] for a node's own process)."""
    return [argv[i + 1] for i, token in enumerate(argv) if token == NODE_FLAG]


def records(identity: NodeIdentity, argv: Sequence[str]) -> bool:
    """Whether process ``identity`` (command ``argv``) writes recordings: a recording node, or
    a host that holds one."""
    return identity.kind in RECORDING_NODES or any(name in RECORDING_NODES for name in held_nodes(argv))


def _hosted(executables_dir: Path, nodes: list[tuple[str, list[str]]],
            kinds: Sequence[str] = HOST_READERS) -> list[tuple[str, list[str]]]:
    """``nodes`` with those of ``kinds`` merged into one ``host`` process, started first."""
    hosted = [(name, argv) for name, argv in nodes if name in kinds]
    if len(hosted) < 2:
        return nodes
    host = [str(executables_dir / 'host')]
    for name, argv in hosted:
        host += [NODE_FLAG, name, *argv[1:]]
    return [('host', host), *[(name, argv) for name, argv in nodes if name not in kinds]]


class Group:
    """Child processes started, watched and stopped together."""

    def __init__(self) -> None:
        self.children: list[tuple[NodeIdentity, subprocess.Popen[bytes]]] = []  # in start order
        self.stop_requested: str | None = None

    def start(self, identity: NodeIdentity, argv: list[str], env: dict[str, str]) -> None:
        """Start node ``identity`` as ``argv`` in a session of its own."""
        self.children.append((identity, subprocess.Popen(
            argv, env=env, start_new_session=True, preexec_fn=stop_with_parent)))
        report(Started(identity.name, self.children[-1][1].pid, tuple(held_nodes(argv))).report())

    def request_stop(self, reason: str) -> None:
        """Ask the supervisor to stop the group, for ``reason`` (the first one asked wins)."""
        if self.stop_requested is None:
            self.stop_requested = reason

    def adopt(self, identity: NodeIdentity, process: subprocess.Popen[bytes]) -> None:
        """Supervise the already running ``process`` as node ``identity`` (a standby taking over)."""
        self.children.append((identity, process))
        report(f'{Started(identity.name, process.pid).report()} from its standby')

    def remove(self, identity: NodeIdentity) -> None:
        """Forget the (exited) child ``identity``."""
        self.children = [child for child in self.children if child[0] != identity]

    def pid(self, identity: NodeIdentity) -> int | None:
        """Pid of the running child ``identity``, None if it is not running."""
        return next((p.pid for n, p in self.children if n == identity and p.poll() is None), None)

    def first_exited(self) -> tuple[NodeIdentity, int] | None:
        """``(identity, returncode)`` of a child that has exited, else ``None``."""
        for identity, process in self.children:
            if process.poll() is not None:
                return identity, process.returncode
        return None

    def stop(self) -> bool:
        """Stop the nodes before the recorders; return True if all stopped cleanly."""
        clean = True
        order = [c for c in self.children if c[0].kind not in RECORDERS]
        order += [c for c in self.children if c[0].kind in RECORDERS]
        for identity, process in order:
            if process.poll() is None:
                clean &= self._stop_one(identity.name, process)
        return clean

    @staticmethod
    def _stop_one(name: str, process: subprocess.Popen[bytes]) -> bool:
        for sig, grace in ((signal.SIGINT, STOP_GRACE_S), (signal.SIGTERM, 3.0),
                           (signal.SIGKILL, 3.0)):
            try:
                os.killpg(process.pid, sig)
            except ProcessLookupError:
                break
            try:
                process.wait(timeout=grace)
                break
            except subprocess.TimeoutExpired:
                report(f'{name} did not stop after {signal.Signals(sig).name}')
        code = process.wait()
        clean = code in (0, -signal.SIGINT)
        if not clean:
            report(f'{name} stopped with exit code {code}')
        return clean


class _Respawning:
    """``--respawn``: restart dead nodes (:mod:`vibsep_ros.supervisor.group`), report them."""

    def __init__(self, twins: Sequence[Twin], settings: RespawnSettings,
                 commands: dict[NodeIdentity, list[str]], group: Group, env: dict[str, str]) -> None:
        self.commands, self.group, self.env = commands, group, env
        self.namespaces = {twin.number: twin.namespace for twin in twins}
        self.respawner = Respawner(settings, commands)
        now = time.monotonic()
        for identity in commands:
            self.respawner.started(identity, now)
        self.reporter = SupervisorReporter(self.namespaces.values())
        # Processes waiting to become their node (vibsep_ros.supervisor.standby).
        self.standbys: dict[NodeIdentity, subprocess.Popen[bytes]] = {}
        for identity in commands:
            self.start_standby(identity)
        self.next_report = now
        report(f'respawn on: a node that dies is restarted after {settings.initial_delay:g} s, '
               f'doubling to at most {settings.max_delay:g} s while it keeps dying within '
               f'{settings.stable_period:g} s of its start')

    def start_standby(self, identity: NodeIdentity) -> None:
        """Start the standby of node ``identity`` if it is one of :data:`STANDBY_NODES`."""
        if identity.kind in STANDBY_NODES:
            self.standbys[identity] = subprocess.Popen(
                [sys.executable, '-m', 'vibsep_ros.supervisor.standby', identity.kind],
                env=self.env, stdin=subprocess.PIPE, start_new_session=True,
                preexec_fn=stop_with_parent)

    def restart(self, identity: NodeIdentity, argv: list[str]) -> None:
        """Start node ``identity`` again: its standby takes over if it is ready, else a new process."""
        standby = self.standbys.pop(identity, None)
        if standby is not None and standby.poll() is None and standby.stdin is not None:
            try:
                standby.stdin.write((json.dumps(argv) + '\n').encode())
                standby.stdin.close()
            except OSError as error:
                report(f'standby of {identity.name} unusable ({error}); starting {identity.name} afresh')
            else:
                self.group.adopt(identity, standby)
                self.start_standby(identity)
                return
        self.group.start(identity, argv, self.env)
        self.start_standby(identity)

    def died(self, identity: NodeIdentity, code: int) -> None:
        """Node ``identity`` exited with ``code``: schedule its restart."""
        self.group.remove(identity)
        delay = self.respawner.died(identity, code, time.monotonic())
        report(f'{identity.name} exited with code {code}; restarting it in {delay:g} s '
               f'(consecutive failures: {self.respawner.backoff[identity].consecutive_failures})')
        self.next_report = time.monotonic()

    def step(self, seconds: float) -> None:
        """Restart what is due, report each second, take the drive topics for ``seconds``."""
        now = time.monotonic()
        for identity in self.respawner.ready(now):
            self._restart_due(identity, now)
        if now >= self.next_report:
            self.next_report = now + REPORT_PERIOD_S
            self._report(now)
        self.reporter.spin(seconds)

    def _restart_due(self, identity: NodeIdentity, now: float) -> None:
        watch = self.reporter.twins[self.namespaces[identity.twin]]
        argv, extra = restart_command(identity.kind, self.commands[identity], watch.in_force,
                                      watch.changed)
        self.restart(identity, argv)
        self.respawner.started(identity, now)
        report(f'restarted {identity.name} (restart {self.respawner.backoff[identity].restarts}'
               + (f'; {" ".join(extra[1::2])}' if extra else '') + ')')
        self.next_report = now

    def _report(self, now: float) -> None:
        """Each twin's supervised nodes on ``/diagnostics``."""
        by_twin: dict[str, dict[str, dict[str, str]]] = {}
        for identity in self.commands:
            by_twin.setdefault(self.namespaces[identity.twin], {})[identity.name] = \
                self.respawner.values(identity, now, self.group.pid(identity))
        for namespace, values in by_twin.items():
            self.reporter.twins[namespace].publish(values)

    def close(self) -> None:
        """Let the standbys go and shut the reporter down."""
        for standby in self.standbys.values():
            if standby.stdin is not None:
                standby.stdin.close()  # an empty line: not needed, it exits 0
        for standby in self.standbys.values():
            try:
                standby.wait(timeout=STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                standby.kill()
                standby.wait()
        self.reporter.close()


def _out_dir(args: argparse.Namespace) -> Path:
    """The recordings' directory: ``--out``, or ``out/twin-<time>`` here."""
    return Path(args.out or Path.cwd() / 'out' /
                datetime.datetime.now().strftime('twin-%Y%m%d-%H%M%S')).resolve()


def _environment(args: argparse.Namespace) -> dict[str, str]:
    """The nodes' environment: this one, discovery on this host unless ``--network``."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET' if args.network else env.get(
        'ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return env


def _respawn_settings(args: argparse.Namespace) -> RespawnSettings:
    """The parameter file's ``supervisor`` section, switched on by ``--respawn``.

    Raises
    ------
    OSError, ValueError
        As :func:`vibsep_ros.supervisor.respawn.settings_from_params_file`.
    """
    settings = settings_from_params_file(_params_file(args))
    return dataclasses.replace(settings, enabled=True) if args.respawn else settings


def _stop_on_signals(group: Group) -> None:
    """Ctrl-C, SIGTERM and SIGHUP ask the group to stop (the main loop does it)."""
    for number, reason in ((signal.SIGINT, 'interrupted'), (signal.SIGTERM, 'terminated'),
                           (signal.SIGHUP, 'hung up')):
        signal.signal(number, functools.partial(_request_stop, group, reason))


def _request_stop(group: Group, reason: str, _number: int, _frame: FrameType | None) -> None:
    group.request_stop(reason)


def _start_nodes(group: Group, nodes: Sequence[NodeCommand], twins: Sequence[Twin],
                 env: dict[str, str], respawn: bool) -> None:
    """Start the nodes: the late ones once every simulator has published (module docstring)."""
    for identity, argv in nodes:
        if not is_late(identity):
            group.start(identity, argv, env)
    late = [(identity, argv) for identity, argv in nodes if is_late(identity)]
    if not late:
        return
    waited_from = time.monotonic()
    silent = wait_for_first_poses(
        [twin.namespace for twin in twins], LATE_START_WAIT_S,
        lambda: group.stop_requested is None and group.first_exited() is None)
    if silent and group.stop_requested is None and group.first_exited() is None:
        report(f'no pose from {", ".join(sorted(silent))} within {LATE_START_WAIT_S:g} s; '
               'starting the other nodes anyway')
    elif not silent:
        report(f'first pose{"s" if len(twins) > 1 else ""} after {time.monotonic() - waited_from:.1f} s; '
               f'starting {", ".join(identity.name for identity, _ in late)}')
    # A node that exited ends the twin in _supervise, unless it is restarted.
    if group.stop_requested is None and (respawn or group.first_exited() is None):
        for identity, argv in late:
            group.start(identity, argv, env)


def _supervise(group: Group, respawning: _Respawning | None, deadline: float | None,
               duration: float | None) -> int:
    """Watch the nodes until a stop is asked for or one exits for good; the exit code so far."""
    while group.stop_requested is None:
        exited = group.first_exited()
        if exited is not None:
            identity, code = exited
            if respawning is None or code == EXIT_USAGE:
                report(f'{identity.name} exited with code {code}; stopping the others')
                return code if code > 0 else 1
            respawning.died(identity, code)
        if deadline is not None and time.monotonic() >= deadline:
            group.request_stop(f'duration of {duration:g} s reached')
        if respawning is not None:
            respawning.step(POLL_S)
        else:
            time.sleep(POLL_S)
    return 0


def _shut_down(group: Group, respawning: _Respawning | None, exit_code: int) -> int:
    """Stop the standbys, the reporter and every node; the exit code (1 if a node stopped badly)."""
    if respawning is not None:
        respawning.close()
    if group.stop_requested is not None:
        report(f'{group.stop_requested}; stopping')
    if not group.stop() and exit_code == 0:
        exit_code = 1
    return exit_code


def main(argv: Sequence[str] | None = None) -> int:
    """Run the twin; return the process exit code."""
    args = parse_args(argv)
    out_dir = _out_dir(args)
    env = _environment(args)
    executables_dir = Path(get_package_prefix(PACKAGE)) / 'lib' / PACKAGE
    nodes = node_commands(args, executables_dir, out_dir)
    try:
        respawn_settings = _respawn_settings(args)
    except (OSError, ValueError) as error:
        report(f'--params-file: {error}')
        return EXIT_USAGE
    if args.fleet > 1 or args.strict:
        scale = budget.calibrate()
        estimate = fleet_budget(args, nodes, scale)
        advice = '' if estimate.fits else one_process_advice(args, executables_dir, scale)
        if not estimate.fits and args.strict:
            print(f'twin.sh: --fleet {args.fleet}: will not fit: {estimate.text()}{advice}', file=sys.stderr)
            return EXIT_USAGE
        report(f'budget: {estimate.text()}{advice}' + ('' if estimate.fits else ' (--strict refuses to start)')
               + realtime_advice(args))
    if any(records(identity, argv) for identity, argv in nodes):
        out_dir.mkdir(parents=True, exist_ok=True)
        report(f'recordings go to {out_dir}')
    group = Group()
    _stop_on_signals(group)
    deadline = None if args.duration is None else time.monotonic() + args.duration
    twins = fleet(args, out_dir)
    exit_code = 0
    respawning = None
    try:
        _start_nodes(group, nodes, twins, env, respawn_settings.enabled)
        report(f'twin running in namespace{"s" if len(twins) > 1 else ""} '
               f'{", ".join(twin.namespace for twin in twins)} (discovery '
               f'{env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}; /clock from '
               f'{next((twin.namespace for twin in twins if twin.publishes_clock), "none")}); '
               'Ctrl-C stops it')
        if respawn_settings.enabled:
            respawning = _Respawning(twins, respawn_settings, dict(nodes), group, env)
        exit_code = _supervise(group, respawning, deadline, args.duration)
    finally:
        exit_code = _shut_down(group, respawning, exit_code)
    report('stopped' if exit_code == 0 else f'stopped with exit code {exit_code}')
    return exit_code


if __name__ == '__main__':
    sys.exit(main())
