"""The floor of the twin's cost: bare rclpy processes moving the twin's messages, no physics.

Measured in the same window as a full ``twin.sh --process-per-node`` (bench_ros.run_full_twins),
on another DDS domain so the two graphs do not meet:

- a floor publisher: the simulator's message set (pose, twist, joint states, sifting points,
  /clock at 200 Hz, the markers at 10 Hz, four 500 Hz ``Imu`` streams, /diagnostics at 1 Hz)
  with the simulator's types, serialized sizes, QoS and batching (one steady timer at the
  simulator's tick: its ``states_per_tick`` state instants and the IMU samples between them per
  wake-up), the bytes serialized once and published as they are, on the simulator's executor
  (``EventsExecutor``) and spin loop (``vibsep_ros.common.runtime.run``);
- one bare reader per reading node, each with that node's topics, intake
  (``vibsep_ros.common.intake``: raw or deserialized takes), drain period and executor,
  throwing away what it takes: logger (every topic, raw, 0.05 s, ``SingleThreadedExecutor``),
  visualizer (pose, joint states, sifting points, raw, 0.1 s, single-threaded),
  monitor and diagnosis (four IMUs and the joint states, raw, 0.05 s, ``EventsExecutor``),
  motor (the joint states raw on an intake drained by its 20 ms steady timer, the newest
  deserialized, ``EventsExecutor``).

So the floor publisher sends every message to as many reading processes as the simulator
does. Prints each twin process's CPU % of one core (from /proc over the window), its floor's,
the ratio and its target, the whole twin against the whole floor, the CPU and the load
average. Figures are printed, never asserted.

By default (or with ``--one-process``) the twin is ``twin.sh``'s default, each whole twin in one
process, and its floor the same roles as nodes of one process, laid out as the twin's host lays
out its nodes (:mod:`vibsep_ros.supervisor.host`): the publisher and the motor in a second executor in a
thread of their own, the readers in the main thread's ``EventsExecutor``
(:func:`vibsep_ros.common.runtime.run_nodes`); one participant, so Fast DDS delivers inside
the process, as it does for the twin.

With ``--process-per-node`` the twin is six processes and its floor the bare processes above.

    python launch_scripts/bench/bench_floor.py [--window S] [--quick] [--process-per-node]
"""

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rclpy.clock import Clock, ClockType
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile
from rclpy.serialization import deserialize_message, serialize_message

from vibsep_ros import interface
from vibsep_ros.common.intake import Intake, drain
from vibsep_ros.common.runtime import default_value, run
from vibsep_ros.interface import profiles
from vibsep_ros.nodes.simulator import PARAMETERS as SIMULATOR_PARAMETERS

FLOOR_DOMAIN_ID = 201  # bench_ros's twin runs on 200
NAMESPACE = '/bench'  # as bench_ros's twin: the same topic name lengths
STATE_RATE = 200.0
#: The simulator's batching: state instants per timer wake-up (its parameter's default).
STATES_PER_TICK = default_value(SIMULATOR_PARAMETERS, 'states_per_tick')
IMU_RATE = 500.0
MARKER_RATE = 10.0
SIFTING_POINTS = 9  # vibsep_core.model.default_sifting_grid of the shipped machine
TRAIL_POINTS = 50  # vibsep_ros.nodes.simulator.TRAIL_MAX_SAMPLES (0.5 s trails at 200 Hz)
DIAGNOSTIC_VALUES = 25  # the simulator's status: 13 figures and 12 published counters
#: The logger's queue depth.
LOGGER_DEPTH = 2500  # vibsep_ros.nodes.logger.WRITER_HISTORY_DEPTH
#: Reader roles: (topics relative to the namespace or absolute, those taken raw, drain period s,
#: EventsExecutor).
SENSOR_TOPICS = [interface.sensor_topic(name) for name in interface.DEFAULT_SENSOR_NAMES]
STATE_TOPICS = [interface.FRAME_POSE, interface.FRAME_TWIST, interface.JOINT_STATES,
                interface.SIFTING_POINTS]
LOGGER_TOPICS = [*STATE_TOPICS, interface.SIFTING_MARKERS, *SENSOR_TOPICS, interface.CLOCK,
                 interface.DIAGNOSTICS]
VISUALIZER_TOPICS = [interface.FRAME_POSE, interface.JOINT_STATES, interface.SIFTING_POINTS]
SOURCE_TOPICS = [*SENSOR_TOPICS, interface.JOINT_STATES]  # vibsep_ros.common.sources.Source
READERS = {
    'logger': (LOGGER_TOPICS, LOGGER_TOPICS, 0.05, False),
    'visualizer': (VISUALIZER_TOPICS, VISUALIZER_TOPICS, 0.1, False),
    'monitor': (SOURCE_TOPICS, SOURCE_TOPICS, 0.05, True),
    'diagnosis': (SOURCE_TOPICS, SOURCE_TOPICS, 0.05, True),
}
ROLES = ('simulator', *READERS, 'motor')
#: The floor of a ``twin.sh --one-process`` twin: every role in one process (``--role``).
ONE_PROCESS = 'one_process'
#: The twin's process that holds every node with --one-process (vibsep_ros.supervisor).
TWIN_HOST = 'host'

#: Targets as ratios to the floor (issue 12); the whole twin's in % of one core by CPU.
RATIO_TARGETS = {'simulator': 1.3, 'logger': 1.5, 'visualizer': 1.5, 'monitor': 1.5,
                 'diagnosis': 1.5}
WHOLE_TWIN_TARGETS = {'AMD EPYC': 45.0, 'Xeon': 20.0}


def topic_type_and_qos(topic):
    """``(message type, QoS)`` the twin gives ``topic``."""
    from sensor_msgs.msg import Imu
    return (Imu, profiles.SENSOR_QOS) if topic in SENSOR_TOPICS else profiles.TOPICS[topic]


def serialized_messages():
    """``{topic: bytes}`` of one message of each topic the simulator publishes, its sizes."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import Point, Pose, PoseArray, PoseStamped, TwistStamped
    from rosgraph_msgs.msg import Clock as ClockMsg
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import Marker, MarkerArray

    world = interface.WORLD_FRAME
    pose = PoseStamped()
    pose.header.frame_id = world
    twist = TwistStamped()
    twist.header.frame_id = world
    joints = JointState(name=list(interface.SHAFT_JOINTS), position=[0.0] * 2, velocity=[0.0] * 2,
                        effort=[0.0] * 2)
    points = PoseArray(poses=[Pose() for _ in range(SIFTING_POINTS)])
    points.header.frame_id = world
    markers = MarkerArray()
    surface = Marker(type=Marker.SPHERE_LIST, action=Marker.ADD, ns='sifting_points', id=0)
    surface.color = ColorRGBA(r=0.9, g=0.6, b=0.1, a=1.0)
    surface.points = [Point() for _ in range(SIFTING_POINTS)]
    markers.markers.append(surface)
    for index in range(SIFTING_POINTS):
        trail = Marker(type=Marker.LINE_STRIP, action=Marker.ADD, ns='sifting_trails', id=index)
        trail.points = [Point() for _ in range(TRAIL_POINTS)]
        markers.markers.append(trail)
    for marker in markers.markers:
        marker.header.frame_id = world
    diagnostics = DiagnosticArray(status=[DiagnosticStatus(
        name=f'{NAMESPACE}/{interface.SIMULATOR_NODE}', message='running',
        values=[KeyValue(key=f'published {NAMESPACE}/sensors/corner_{i}/imu', value='123456')
                for i in range(DIAGNOSTIC_VALUES)])])
    messages = {interface.FRAME_POSE: pose, interface.FRAME_TWIST: twist,
                interface.JOINT_STATES: joints, interface.SIFTING_POINTS: points,
                interface.SIFTING_MARKERS: markers, interface.CLOCK: ClockMsg(),
                interface.DIAGNOSTICS: diagnostics}
    for name, topic in zip(interface.DEFAULT_SENSOR_NAMES, SENSOR_TOPICS, strict=True):
        imu = Imu()
        imu.header.frame_id = interface.sensor_frame(name)
        messages[topic] = imu
    return {topic: serialize_message(message) for topic, message in messages.items()}


class FloorNode(Node):
    """Base of the floor roles: counts what it moves and prints it when destroyed."""

    def __init__(self, role, **kwargs):
        super().__init__(role, namespace=NAMESPACE, **kwargs)
        self.role = role
        self.count = 0
        self.started = time.monotonic()

    def destroy_node(self):
        elapsed = time.monotonic() - self.started
        print(f'FLOOR {self.role} {self.count} messages in {elapsed:.1f} s '
              f'({self.count / elapsed:.0f}/s)', flush=True)
        super().destroy_node()


class FloorPublisher(FloorNode):
    """The simulator's publishing without its physics (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('simulator', **kwargs)
        data = serialized_messages()
        self.publishers_ = {}
        for topic, message in data.items():
            message_type, qos = topic_type_and_qos(topic)
            self.publishers_[topic] = (self.create_publisher(message_type, topic, qos), message)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.tick = 0
        self.create_timer(STATES_PER_TICK / STATE_RATE, self.on_tick, clock=steady)
        self.create_timer(1.0, self.on_diagnostics, clock=steady)
        self.samples_per_tick = round(IMU_RATE * STATES_PER_TICK / STATE_RATE)
        self.ticks_per_marker = round(STATE_RATE / MARKER_RATE / STATES_PER_TICK)
        p = self.publishers_
        self.sensors = [p[topic] for topic in SENSOR_TOPICS]
        self.states = [p[topic] for topic in (*STATE_TOPICS, interface.CLOCK)]

    def on_tick(self):
        for _ in range(self.samples_per_tick):
            for publisher, data in self.sensors:
                publisher.publish(data)
        for _ in range(STATES_PER_TICK):
            for publisher, data in self.states:
                publisher.publish(data)
        self.count += self.samples_per_tick * len(self.sensors) + STATES_PER_TICK * len(self.states)
        if self.tick % self.ticks_per_marker == 0:
            self.publish_one(interface.SIFTING_MARKERS)
        self.tick += 1

    def on_diagnostics(self):
        self.publish_one(interface.DIAGNOSTICS)

    def publish_one(self, topic):
        publisher, data = self.publishers_[topic]
        publisher.publish(data)
        self.count += 1


class FloorReader(FloorNode):
    """A reading node's intake and drain timer, throwing the messages away."""

    def __init__(self, role, **kwargs):
        super().__init__(role, **kwargs)
        topics, raw_topics, period, _ = READERS[role]
        self.intake = Intake(self)
        self.subscriptions_ = []
        for topic in topics:
            message_type, qos = topic_type_and_qos(topic)
            if role == 'logger':  # as bag.qos.subscription_qos chooses it
                qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LOGGER_DEPTH,
                                 reliability=qos.reliability, durability=qos.durability)
            self.subscriptions_.append(self.intake.subscribe(message_type, topic, qos,
                                                             raw=topic in raw_topics))
        clock = Clock(clock_type=ClockType.STEADY_TIME) if READERS[role][3] else None
        self.create_timer(period, self.on_drain, **({'clock': clock} if clock else {}))

    def on_drain(self):
        for subscription in self.subscriptions_:
            for _ in drain(subscription):
                self.count += 1

    def destroy_node(self):
        super().destroy_node()
        self.intake.destroy()


class FloorMotor(FloorNode):
    """The motor's joint-state intake (raw), drained by its 20 ms steady timer, the newest
    deserialized."""

    def __init__(self, **kwargs):
        super().__init__('motor', **kwargs)
        message_type, qos = profiles.TOPICS[interface.JOINT_STATES]
        self.message_type = message_type
        self.intake = Intake(self)
        self.subscription = self.intake.subscribe(message_type, interface.JOINT_STATES, qos,
                                                  raw=True)
        self.create_timer(0.02, self.on_tick, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def on_tick(self):
        taken = [data for data, _ in drain(self.subscription)]
        self.count += len(taken)
        if taken:
            deserialize_message(taken[-1], self.message_type)

    def destroy_node(self):
        super().destroy_node()
        self.intake.destroy()


def reader_class(role):
    """A :class:`FloorReader` class of one reading role, constructed as a node class is."""
    return type(f'Floor_{role}', (FloorReader,), {
        '__init__': lambda self, **kwargs: FloorReader.__init__(self, role, **kwargs)})


def run_one_process():
    """Every floor role as a node of this process, in the twin's host's layout."""
    from vibsep_ros.common.runtime import run_nodes
    from vibsep_ros.supervisor.host import OWN_THREAD
    nodes = [(FloorPublisher, {}, 'simulator'), (FloorMotor, {}, 'motor'),
             *((reader_class(role), {}, role) for role in READERS)]
    return run_nodes(nodes, (), [], executor_class=EventsExecutor, own_thread=OWN_THREAD)


def run_role(role):
    if role == ONE_PROCESS:
        return run_one_process()
    if role == 'simulator':
        return run(FloorPublisher, (), [], executor_class=EventsExecutor)
    if role == 'motor':
        return run(FloorMotor, (), [], executor_class=EventsExecutor)
    return run(reader_class(role), (), [],
               executor_class=EventsExecutor if READERS[role][3] else SingleThreadedExecutor)


def twin_dds_environment():
    """The environment twin.sh gives its nodes' DDS: its Fast DDS profile unless the user's."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(FLOOR_DOMAIN_ID))
    profile = Path(__file__).resolve().parents[2] / 'ros_ws/src/vibsep_ros/config/fastdds_twin.xml'
    twin_sh = (Path(__file__).resolve().parents[1] / 'twin.sh').read_text()
    if profile.name in twin_sh and profile.exists() and not (
            env.get('FASTRTPS_DEFAULT_PROFILES_FILE') or env.get('FASTDDS_DEFAULT_PROFILES_FILE')):
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = env['FASTDDS_DEFAULT_PROFILES_FILE'] = str(profile)
    return env


def start_floor(log_dir, one_process=False):
    """Start every floor role as its own process, or all in one (``one_process``): ``{role:
    Popen}``."""
    env = twin_dds_environment()
    processes = {}
    for role in (ONE_PROCESS,) if one_process else ROLES:
        log = open(Path(log_dir) / f'floor_{role}.log', 'wb')
        processes[role] = subprocess.Popen(
            [sys.executable, __file__, '--role', role], env=env, stdout=log,
            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
    return processes


def stop_floor(processes, log_dir):
    """Stop the floor processes (SIGINT) and return ``{process: its roles' count lines}``."""
    for process in processes.values():
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGINT)
    lines = {}
    for role, process in processes.items():
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
        text = (Path(log_dir) / f'floor_{role}.log').read_text(errors='replace')
        found = [line[len('FLOOR '):] for line in text.splitlines() if line.startswith('FLOOR ')]
        lines[role] = ', '.join(found) if found else f'{role}: no count (exit {process.returncode})'
    return lines


def whole_twin_target(cpu_name):
    return next((target for key, target in WHOLE_TWIN_TARGETS.items() if key in cpu_name), None)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--window', type=float, default=30.0, help='s of the window (default 30)')
    parser.add_argument('--quick', action='store_true', help='a 10 s window')
    layout = parser.add_mutually_exclusive_group()
    layout.add_argument('--one-process', action='store_true',
                        help='the default: twin.sh (one process) against the floor roles in one process')
    layout.add_argument('--process-per-node', action='store_true',
                        help='twin.sh --process-per-node against one floor process per role')
    parser.add_argument('--role', choices=(*ROLES, ONE_PROCESS), help=argparse.SUPPRESS)  # a floor process
    args = parser.parse_args()
    if args.role:
        return run_role(args.role)

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import bench_ros
    from machine import cpu_model

    window = 10.0 if args.quick else args.window
    log_dir = tempfile.mkdtemp(prefix='vibsep_floor_')
    os.environ['ROS_DOMAIN_ID'] = str(bench_ros.DOMAIN_ID)
    load_start = os.getloadavg()
    one_process = not args.process_per_node
    floor = start_floor(log_dir, one_process)
    try:
        # The twin takes longer than the floor to run: the floor is matched by its window.
        measured = bench_ros.run_full_twins(1, window, log_dir, alongside={
            f'floor {TWIN_HOST if role == ONE_PROCESS else role}': process.pid for role, process in floor.items()},
            flags=bench_ros.LAYOUTS['one process' if one_process else 'six processes'])
    finally:
        counts = stop_floor(floor, log_dir)
    load_end = os.getloadavg()
    cpu = cpu_model()
    layout = '' if one_process else ' --process-per-node'
    floor_layout = 'one process' if one_process else 'processes'
    print(f'vibsep cost floor ({cpu}): a full twin.sh{layout} (default configuration) and bare rclpy '
          f'{floor_layout} moving its messages (no physics, domain {FLOOR_DOMAIN_ID}), CPU from /proc '
          f'over the same {window:.0f} s; load average {load_start[0]:.1f} at the start, '
          f'{load_end[0]:.1f} at the end (2 cores)')
    if measured is None:
        print(f'  the twin did not reach steady running (logs in {log_dir})')
        return 1
    rows, measured_cpu, stolen = measured
    twin = {name: value for name, value in measured_cpu.items() if not name.startswith('floor ')}
    floors = {name[len('floor '):]: value for name, value in measured_cpu.items()
              if name.startswith('floor ')}
    print(f'  {bench_ros.row_line(rows)}{bench_ros.steal_line(stolen)}')
    print(f'  {"process":<12} {"CPU %":>6} {"floor %":>8} {"ratio":>6}  target')
    for name in (*ROLES, TWIN_HOST, *sorted(set(twin) - {*ROLES, TWIN_HOST})):
        percent, bare = twin.get(name), floors.get(name)
        if percent is None:
            continue
        ratio = f'{percent / bare:6.2f}' if bare else f'{"-":>6}'
        target = f'<= {RATIO_TARGETS[name]:g}x the floor' if name in RATIO_TARGETS else ''
        floor_text = f'{bare:8.1f}' if bare is not None else f'{"-":>8}'
        print(f'  {name:<12} {percent:6.1f} {floor_text} {ratio}  {target}')
    total, total_floor = sum(twin.values()), sum(floors.values())
    target = whole_twin_target(cpu)
    print(f'  {"whole twin":<12} {total:6.1f} {total_floor:8.1f} {total / total_floor:6.2f}  '
          + (f'<= {target:g} % of one core on this CPU' if target else ''))
    print('  floor roles moved: ' + '; '.join(counts.values()))
    print(f'  logs: {log_dir}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
