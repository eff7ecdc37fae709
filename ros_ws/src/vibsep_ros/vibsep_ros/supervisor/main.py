"""Start the twin's nodes as one supervised group (what ``launch_scripts/twin.sh`` runs).

Ctrl-C, SIGTERM, SIGHUP or the end of ``--duration`` stops every node (SIGINT, then SIGTERM, then
SIGKILL after a grace period each) and exits 0. A node that dies on its own is reported with
its exit code, the others are stopped, and the supervisor exits with that code (1 if it was 0);
with ``--respawn`` (or ``respawn: true`` in the parameter file's ``supervisor`` section) it is
restarted instead, with exponential backoff (:mod:`vibsep_ros.supervisor.respawn`), and reported on
``/diagnostics`` (:mod:`vibsep_ros.supervisor.group`); a node that exits 2 (bad configuration)
still stops the twin, as a restart cannot fix it.
The simulator, drive and logger start first; the visualizer, monitor and diagnosis once every
twin's simulator has published its first pose (at most ``LATE_START_WAIT_S``): on two cores,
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

``--shared`` runs each twin's logger, visualizer, monitor and diagnosis as nodes of one process
(:mod:`vibsep_ros.supervisor.host`, reported as ``host`` or ``host_<i>``): the simulator's messages are then
delivered once to that process instead of once to each of them. The host starts with the
simulator (its visualizer, monitor and diagnosis are not held back for the first pose) and is
stopped last, with the recorders; a host that dies takes its four nodes with it.

This is not a ROS node and needs neither ros2cli nor launch; with a full ROS 2 install the
nodes can equally be started by ``ros2 run vibsep_ros simulator`` and ``ros2 run vibsep_ros motor``.
"""

import argparse
import dataclasses
import datetime
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import rclpy
from ament_index_python.packages import get_package_prefix, get_package_share_directory
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from vibsep_core.processes import stop_with_parent
from vibsep_ros import interface
from vibsep_ros.interface import profiles
from vibsep_ros.supervisor.group import (
    EXIT_BAD_CONFIGURATION,
    STANDBY_NODES,
    Respawner,
    SupervisorReporter,
    restart_command,
)
from vibsep_ros.supervisor.host import NODE_FLAG, NODES as HOSTED_NODES
from vibsep_ros.supervisor.respawn import settings_from_params_file

PACKAGE = 'vibsep_ros'
REPORT_PERIOD_S = 1.0  # wall-clock s between the supervisor's /diagnostics with --respawn
STOP_GRACE_S = 10.0
POLL_S = 0.1


def report(text):
    """Tell the user what the supervisor does (stderr, one line)."""
    print(f'twin: {text}', file=sys.stderr, flush=True)


def parse_args(argv=None):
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
                        'config/twin.yaml)')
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
    parser.add_argument('--shared', action='store_true',
                        help='run each twin\'s logger, visualizer, monitor and diagnosis as '
                        'nodes of one process (vibsep_ros.supervisor.host; "host" or "host_<i>" here): a '
                        'message is then delivered once to them, not once each')
    parser.add_argument('--network', action='store_true',
                        help='open DDS discovery to the network (ROS_AUTOMATIC_DISCOVERY_RANGE='
                        'SUBNET); by default it stays on this host')
    parser.add_argument('--respawn', action='store_true',
                        help='restart a node that dies, with exponential backoff, reported on '
                        '/diagnostics (<namespace>/supervisor) and here; also "respawn: true" '
                        'in the parameter file\'s supervisor section (without it a dying node '
                        'stops the twin)')
    args = parser.parse_args(argv)
    if args.duration is not None and not args.duration > 0:
        parser.error(f'--duration: must be > 0 s (got {args.duration:g})')
    if args.fleet < 1:
        parser.error(f'--fleet: must be >= 1 twins (got {args.fleet})')
    if not args.rtf >= 0:
        parser.error(f'--rtf: must be >= 0 (got {args.rtf:g})')
    if not args.namespace.startswith('/'):
        args.namespace = '/' + args.namespace
    if args.follow is not None:
        args.follow = '/' + args.follow.strip('/')
        if args.follow == '/' or args.follow == args.namespace.rstrip('/') or args.fleet != 1:
            parser.error(f'--follow: must name another machine\'s namespace than --namespace '
                         f'{args.namespace}, with one twin (got {args.follow})')
        # The followed machine (a twin or a measured one) owns the domain's /clock.
        args.no_clock = True
    return args


#: A host (--shared) holds the recorders, so it is one too.
RECORDERS = ('logger', 'visualizer', 'host')
#: Nodes started once the simulators publish (see the module docstring).
LATE_NODES = ('visualizer', 'monitor', 'diagnosis')
#: Wall-clock s the late nodes wait at most for the first poses (a numba compile on a fresh
#: clone takes about ten).
LATE_START_WAIT_S = 30.0


def is_late(name):
    """True for a node (``name`` or ``name_<twin number>``) started after the first poses."""
    return name in LATE_NODES or name.rsplit('_', 1)[0] in LATE_NODES


def wait_for_first_poses(namespaces, timeout_s, keep_waiting):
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
        for namespace in namespaces:
            node.create_subscription(message_type, interface.resolve(namespace, interface.FRAME_POSE),
                                     lambda _, namespace=namespace: waiting.discard(namespace), qos)
        executor.add_node(node)
        deadline = time.monotonic() + timeout_s
        while waiting and keep_waiting() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=POLL_S)
        return waiting
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def fleet(args, out_dir):
    """``(name suffix, namespace, recordings directory, publishes /clock)`` of each twin."""
    if args.fleet == 1:
        return [('', args.namespace, out_dir, not args.no_clock)]
    return [(f'_{index}', f'{args.namespace.rstrip("/")}_{index}',
             out_dir / f'{args.namespace.strip("/").replace("/", "_")}_{index}',
             index == 1 and not args.no_clock) for index in range(1, args.fleet + 1)]


def node_commands(args, executables_dir, out_dir):
    """The command line of each node to start, in start order (recorders first).

    Returns
    -------
    list of (str, list of str)
        ``(name, argv)`` for the nodes whose executables are installed; with ``--fleet`` the
        names end in ``_<twin number>``.
    """
    nodes = []
    for suffix, namespace, twin_dir, clock in fleet(args, out_dir):
        nodes += [(name + suffix, argv) for name, argv in
                  _twin_commands(args, executables_dir, namespace, twin_dir, clock)]
    return nodes


def _params_file(args):
    return args.params_file or str(
        Path(get_package_share_directory(PACKAGE)) / 'config' / 'twin.yaml')


def _twin_commands(args, executables_dir, namespace, out_dir, clock):
    params_file = _params_file(args)
    common = ['--ros-args', '-r', f'__ns:={namespace}', '--params-file', params_file]
    nodes = []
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
                                '-p', f'sensors_enabled:={"false" if args.no_sensors else "true"}']))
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
    return _hosted(executables_dir, nodes) if args.shared else nodes


def _hosted(executables_dir, nodes):
    """``nodes`` with those a host can hold merged into one ``host`` process, started first."""
    hosted = [(name, argv) for name, argv in nodes if name in HOSTED_NODES]
    if len(hosted) < 2:
        return nodes
    host = [str(executables_dir / 'host')]
    for name, argv in hosted:
        host += [NODE_FLAG, name, *argv[1:]]
    return [('host', host), *[(name, argv) for name, argv in nodes if name not in HOSTED_NODES]]


class Group:
    """Child processes started, watched and stopped together."""

    def __init__(self):
        self.children = []  # (name, Popen) in start order
        self.stop_requested = None

    def start(self, name, argv, env):
        self.children.append((name, subprocess.Popen(
            argv, env=env, start_new_session=True, preexec_fn=stop_with_parent)))
        report(f'started {name} (pid {self.children[-1][1].pid})')

    def request_stop(self, reason):
        if self.stop_requested is None:
            self.stop_requested = reason

    def adopt(self, name, process):
        """Supervise the already running ``process`` as child ``name`` (a standby taking over)."""
        self.children.append((name, process))
        report(f'started {name} (pid {process.pid}) from its standby')

    def remove(self, name):
        """Forget the (exited) child ``name``."""
        self.children = [child for child in self.children if child[0] != name]

    def pid(self, name):
        """Pid of the running child ``name``, None if it is not running."""
        return next((p.pid for n, p in self.children if n == name and p.poll() is None), None)

    def first_exited(self):
        """``(name, returncode)`` of a child that has exited, else ``None``."""
        for name, process in self.children:
            if process.poll() is not None:
                return name, process.returncode
        return None

    def stop(self):
        """Stop the nodes before the recorders; return True if all stopped cleanly."""
        clean = True
        def recorder(child):
            return child[0].rsplit('_', 1)[0] in RECORDERS or child[0] in RECORDERS

        order = [c for c in self.children if not recorder(c)]
        order += [c for c in self.children if recorder(c)]
        for name, process in order:
            if process.poll() is None:
                clean &= self._stop_one(name, process)
        return clean

    @staticmethod
    def _stop_one(name, process):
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

    def __init__(self, args, settings, commands, group, env):
        self.args, self.commands, self.group, self.env = args, commands, group, env
        self.respawner = Respawner(settings, commands)
        now = time.monotonic()
        for name in commands:
            self.respawner.started(name, now)
        self.reporter = SupervisorReporter([twin[1] for twin in fleet(args, Path())])
        self.standbys = {}  # name -> process waiting to become that node (vibsep_ros.supervisor.standby)
        for name in commands:
            self.start_standby(name)
        self.next_report = now
        report(f'respawn on: a node that dies is restarted after {settings.initial_delay:g} s, '
               f'doubling to at most {settings.max_delay:g} s while it keeps dying within '
               f'{settings.stable_period:g} s of its start')

    def twin_of(self, name):
        """``(base name, namespace)`` of node ``name``."""
        if self.args.fleet == 1:
            return name, self.args.namespace
        base, index = name.rsplit('_', 1)
        return base, f'{self.args.namespace.rstrip("/")}_{index}'

    def start_standby(self, name):
        if self.twin_of(name)[0] in STANDBY_NODES:
            self.standbys[name] = subprocess.Popen(
                [sys.executable, '-m', 'vibsep_ros.supervisor.standby', self.twin_of(name)[0]],
                env=self.env, stdin=subprocess.PIPE, start_new_session=True,
                preexec_fn=stop_with_parent)

    def restart(self, name, argv):
        """Start node ``name`` again: its standby takes over if it is ready, else a new process."""
        standby = self.standbys.pop(name, None)
        if standby is not None and standby.poll() is None:
            try:
                standby.stdin.write((json.dumps(argv) + '\n').encode())
                standby.stdin.close()
            except OSError as error:
                report(f'standby of {name} unusable ({error}); starting {name} afresh')
            else:
                self.group.adopt(name, standby)
                self.start_standby(name)
                return
        self.group.start(name, argv, self.env)
        self.start_standby(name)

    def died(self, name, code):
        self.group.remove(name)
        delay = self.respawner.died(name, code, time.monotonic())
        report(f'{name} exited with code {code}; restarting it in {delay:g} s '
               f'(consecutive failures: {self.respawner.backoff[name].consecutive_failures})')
        self.next_report = time.monotonic()

    def step(self, seconds):
        """Restart what is due, report each second, take the drive topics for ``seconds``."""
        now = time.monotonic()
        for name in self.respawner.ready(now):
            base, namespace = self.twin_of(name)
            watch = self.reporter.twins[namespace]
            argv, extra = restart_command(base, self.commands[name], watch.in_force, watch.changed)
            self.restart(name, argv)
            self.respawner.started(name, now)
            report(f'restarted {name} (restart {self.respawner.backoff[name].restarts}'
                   + (f'; {" ".join(extra[1::2])}' if extra else '') + ')')
            self.next_report = now
        if now >= self.next_report:
            self.next_report = now + REPORT_PERIOD_S
            by_twin = {}
            for name in self.commands:
                _, namespace = self.twin_of(name)
                by_twin.setdefault(namespace, {})[name] = self.respawner.values(
                    name, now, self.group.pid(name))
            for namespace, values in by_twin.items():
                self.reporter.twins[namespace].publish(values)
        self.reporter.spin(seconds)

    def close(self):
        for standby in self.standbys.values():
            standby.stdin.close()  # an empty line: not needed, it exits 0
        for standby in self.standbys.values():
            try:
                standby.wait(timeout=STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                standby.kill()
                standby.wait()
        self.reporter.close()


def main(argv=None):
    """Run the twin; return the process exit code."""
    args = parse_args(argv)
    executables_dir = Path(get_package_prefix(PACKAGE)) / 'lib' / PACKAGE
    out_dir = Path(args.out or Path.cwd() / 'out' /
                   datetime.datetime.now().strftime('twin-%Y%m%d-%H%M%S')).resolve()
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET' if args.network else env.get(
        'ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    nodes = node_commands(args, executables_dir, out_dir)
    try:
        respawn_settings = settings_from_params_file(_params_file(args))
    except (OSError, ValueError) as error:
        report(f'--params-file: {error}')
        return EXIT_BAD_CONFIGURATION
    if args.respawn:
        respawn_settings = dataclasses.replace(respawn_settings, enabled=True)
    respawning = None
    if any(name.rsplit('_', 1)[0] in RECORDERS or name in RECORDERS for name, _ in nodes):
        out_dir.mkdir(parents=True, exist_ok=True)
        report(f'recordings go to {out_dir}')

    group = Group()
    signal.signal(signal.SIGINT, lambda *_: group.request_stop('interrupted'))
    signal.signal(signal.SIGTERM, lambda *_: group.request_stop('terminated'))
    signal.signal(signal.SIGHUP, lambda *_: group.request_stop('hung up'))
    deadline = None if args.duration is None else time.monotonic() + args.duration
    exit_code = 0
    try:
        for name, node_argv in nodes:
            if not is_late(name):
                group.start(name, node_argv, env)
        twins = fleet(args, out_dir)
        late = [(name, node_argv) for name, node_argv in nodes if is_late(name)]
        if late:
            waited_from = time.monotonic()
            silent = wait_for_first_poses(
                [twin[1] for twin in twins], LATE_START_WAIT_S,
                lambda: group.stop_requested is None and group.first_exited() is None)
            if silent and group.stop_requested is None and group.first_exited() is None:
                report(f'no pose from {", ".join(sorted(silent))} within {LATE_START_WAIT_S:g} s; '
                       'starting the other nodes anyway')
            elif not silent:
                report(f'first pose{"s" if len(twins) > 1 else ""} after {time.monotonic() - waited_from:.1f} s; '
                       f'starting {", ".join(name for name, _ in late)}')
            # A node that exited ends the twin below, unless it is restarted.
            if group.stop_requested is None and (respawn_settings.enabled or group.first_exited() is None):
                for name, node_argv in late:
                    group.start(name, node_argv, env)
        report(f'twin running in namespace{"s" if len(twins) > 1 else ""} {", ".join(t[1] for t in twins)} (discovery '
               f'{env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}; /clock from '
               f'{next((t[1] for t in twins if t[3]), "none")}); Ctrl-C stops it')
        respawning = respawn_settings.enabled and _Respawning(
            args, respawn_settings, dict(nodes), group, env)
        while group.stop_requested is None:
            exited = group.first_exited()
            if exited is not None:
                name, code = exited
                if not respawning or code == EXIT_BAD_CONFIGURATION:
                    report(f'{name} exited with code {code}; stopping the others')
                    exit_code = code if code > 0 else 1
                    break
                respawning.died(name, code)
            if deadline is not None and time.monotonic() >= deadline:
                group.request_stop(f'duration of {args.duration:g} s reached')
            if respawning:
                respawning.step(POLL_S)
            else:
                time.sleep(POLL_S)
    finally:
        if respawning:
            respawning.close()
        if group.stop_requested is not None:
            report(f'{group.stop_requested}; stopping')
        if not group.stop() and exit_code == 0:
            exit_code = 1
    report('stopped' if exit_code == 0 else f'stopped with exit code {exit_code}')
    return exit_code


if __name__ == '__main__':
    sys.exit(main())
