"""Benchmark of the MCAP logger: throughput, CPU and loss, printed as figures and ratios.

A publisher in this process sends the twin's topics with messages of the twin's sizes at the
twin's default rates (200 Hz state, 10 Hz markers, 1 Hz diagnostics), then the same plus the
four virtual IMUs (``sensor_msgs/Imu`` at 500 Hz each, +2000 messages/s), and then the state
topics at 10 times their rates for a burst. Each load is received by two peers, one at a time,
as separate processes: a plain subscriber that only counts the serialized messages (spun by
rclpy's ``SingleThreadedExecutor``), and the logger that records them. Figures: messages/s and
MB/s written, CPU of one core (from /proc), the ratio to the counting subscriber, and messages
lost (per topic when any).

    python launch_scripts/bench/bench_logger.py [--window S] [--burst S]
"""

import argparse
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Pose, PoseArray, PoseStamped, TwistStamped
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from tqdm import tqdm
from visualization_msgs.msg import Marker, MarkerArray

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # launch_scripts/: machine.py
from machine import cpu_model

from vibsep_ros import interface
from vibsep_ros.interface import profiles

DOMAIN_ID = 202  # a benchmark's domain: 200-232 (tests/conftest.py)
NAMESPACE = '/benchlog'
STATE_HZ, MARKER_HZ, DIAGNOSTICS_HZ, IMU_HZ = 200.0, 10.0, 1.0, 500.0
BURST_FACTOR = 10
# A subscriber that only counts what arrives (the peer of the logger), as a process.
COUNTER = textwrap.dedent('''
    import sys
    import rclpy
    import yaml
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from vibsep_ros.bag.qos import message_class, subscription_qos
    rclpy.init()
    node = Node('counter')
    counts = {}
    def subscribe():
        for topic, types in node.get_topic_names_and_types():
            wanted = topic.startswith(sys.argv[1]) or topic in ('/clock', '/diagnostics')
            info = node.get_publishers_info_by_topic(topic)
            if wanted and info and topic not in counts:
                counts[topic] = 0
                node.create_subscription(
                    message_class(types[0]), topic,
                    lambda data, t=topic: counts.__setitem__(t, counts[t] + 1),
                    subscription_qos([p.qos_profile for p in info], 1000), raw=True)
    node.create_timer(0.1, subscribe)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        with open(sys.argv[2], 'w') as stream:
            yaml.safe_dump(counts, stream)
''')


VARIANTS = 500


def _randomized(message, rng):
    """A copy of ``message`` with every float field (nested, in lists too) drawn at random,
    so that the bag compresses like recorded motion, not like repeated bytes."""
    copy = deserialize_message(serialize_message(message), type(message))

    def is_message(value):
        return hasattr(value, 'get_fields_and_field_types')

    def fill(item):
        for name in item.get_fields_and_field_types():
            value = getattr(item, name)
            if isinstance(value, float):
                setattr(item, name, float(rng.normal()))
            elif is_message(value):
                fill(value)
            elif isinstance(value, (list, tuple)) and value and is_message(value[0]):
                for element in value:
                    fill(element)
            elif hasattr(value, '__len__') and len(value) and isinstance(value[0], float):
                setattr(item, name, [float(v) for v in rng.normal(size=len(value))])
    fill(copy)
    return copy


def imu_messages():
    """One ``Imu`` message per virtual sensor, with the rate the simulator will publish."""
    messages = []
    for name in interface.DEFAULT_SENSOR_NAMES:
        imu = Imu()
        imu.header.frame_id = interface.sensor_frame(name)
        imu.orientation_covariance[0] = -1.0
        messages.append((interface.sensor_topic(name), imu, IMU_HZ))
    return messages


def twin_messages():
    """One message of each twin topic, sized as the simulator's (9 sifting points, trails)."""
    pose = PoseStamped()
    pose.header.frame_id = interface.WORLD_FRAME
    twist = TwistStamped()
    twist.header.frame_id = interface.WORLD_FRAME
    joints = JointState(name=list(interface.SHAFT_JOINTS), position=[1.0, -1.0],
                        velocity=[104.7, -104.7], effort=[1.5, -1.5])
    points = PoseArray(poses=[Pose() for _ in range(9)])
    points.header.frame_id = interface.WORLD_FRAME
    trail = Marker(type=Marker.LINE_STRIP, points=[Pose().position for _ in range(100)])
    markers = MarkerArray(markers=[trail for _ in range(9)])
    status = DiagnosticStatus(name='/benchlog/simulator', values=[
        KeyValue(key=f'key_{i}', value='1.0') for i in range(16)])
    return [
        (interface.FRAME_POSE, pose, STATE_HZ), (interface.FRAME_TWIST, twist, STATE_HZ),
        (interface.JOINT_STATES, joints, STATE_HZ), (interface.SIFTING_POINTS, points, STATE_HZ),
        (interface.CLOCK, Clock(), STATE_HZ), (interface.SIFTING_MARKERS, markers, MARKER_HZ),
        (interface.DIAGNOSTICS, DiagnosticArray(status=[status]), DIAGNOSTICS_HZ),
    ]


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process, s (from /proc)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


class LoadPublisher(Node):
    """Publishes the twin's topics at a multiple of the default rates."""

    def __init__(self, imu: bool = False):
        super().__init__('load', namespace=NAMESPACE)
        self.streams = []
        rng = np.random.default_rng(0)
        topics = {**profiles.TOPICS, **profiles.SENSOR_TOPICS}
        for name, message, rate in twin_messages() + imu_messages():
            _, qos = topics[name]
            variants = [_randomized(message, rng) for _ in range(VARIANTS)]
            self.streams.append((self.create_publisher(type(message), name, qos), variants, rate))
        self.sent = {p.topic_name: 0 for p, _, _ in self.streams}
        self.imu_topics = {interface.resolve(NAMESPACE, n) for n, _, _ in imu_messages()}
        self.imu = imu

    def wait_for(self, subscribers: int, timeout: float = 20.0) -> None:
        deadline = time.monotonic() + timeout
        while any(p.get_subscription_count() < subscribers for p, _, _ in self.streams):
            if time.monotonic() > deadline:
                raise RuntimeError('the receiving process did not subscribe to every topic')
            time.sleep(0.05)

    def run(self, seconds: float, factor: float, label: str) -> float:
        """Publish for ``seconds`` at ``factor`` x the default rates; returns seconds taken."""
        start = time.monotonic()
        due = [start] * len(self.streams)
        with tqdm(total=int(seconds), desc=label, unit='s', leave=False) as bar:
            while (now := time.monotonic()) - start < seconds:
                for i, (publisher, variants, rate) in enumerate(self.streams):
                    if publisher.topic_name in self.imu_topics and not self.imu:
                        due[i] = now + 1.0
                        continue
                    while due[i] <= now:
                        count = self.sent[publisher.topic_name]
                        message = variants[count % VARIANTS]
                        if hasattr(message, 'header'):
                            # Simulation time on the stream's own grid, as the twin stamps.
                            stamp = message.header.stamp
                            stamp.sec, stamp.nanosec = divmod(int(count * 1e9 / rate), 10**9)
                        publisher.publish(message)
                        self.sent[publisher.topic_name] = count + 1
                        due[i] += 1.0 / (rate * factor)
                if int(now - start) > bar.n:
                    bar.update(int(now - start) - bar.n)
                time.sleep(max(0.0, min(due) - time.monotonic()))
        return time.monotonic() - start


def measure(load: LoadPublisher, receiver: str, seconds: float, factor: float, workdir: Path):
    """Run one receiver process under one load; returns its figures."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID))
    output = workdir / f'{receiver}_{factor:g}x_{"imu" if load.imu else "twin"}'
    if receiver == 'logger':
        argv = [sys.executable, '-m', 'vibsep_ros.nodes.logger', '--ros-args',
                '-p', f'output:={output}', '-p', f'record_namespace:={NAMESPACE}',
                '-p', 'discovery_period:=0.1']
    else:
        argv = [sys.executable, '-c', COUNTER, NAMESPACE + '/', str(output) + '.yaml']
    process = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    sent_before = dict(load.sent)
    load.wait_for(1)
    cpu_start = cpu_seconds(process.pid)
    elapsed = load.run(seconds, factor, f'{receiver} at {factor:g}x')
    cpu = cpu_seconds(process.pid) - cpu_start
    time.sleep(1.0)  # let the last messages arrive before the stop
    process.send_signal(2)
    process.wait(timeout=60)
    sent = {t: load.sent[t] - sent_before[t] for t in load.sent if load.sent[t] > sent_before[t]}
    if receiver == 'logger':
        summary = yaml.safe_load(output.with_name(output.name + '_summary.yaml').read_text())
        received = {t: v['received'] for t, v in summary['topics'].items()}
        written = sum(f.stat().st_size for f in output.glob('*.mcap'))
    else:
        received = yaml.safe_load(Path(str(output) + '.yaml').read_text())
        written = 0
    # The logger's /diagnostics count includes its own reports: a topic's loss is its shortfall.
    shortfall = {t: sent[t] - received.get(t, 0) for t in sent if sent[t] > received.get(t, 0)}
    lost = sum(shortfall.values())
    total = sum(sent.values())
    return {'offered_per_s': total / elapsed, 'received_per_s': (total - lost) / elapsed,
            'mb_per_s': written / elapsed / 1e6, 'cpu_percent': 100 * cpu / elapsed,
            'sent': total, 'lost': lost, 'lost_by_topic': shortfall}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--window', type=float, default=10.0, help='s at default rates')
    parser.add_argument('--burst', type=float, default=10.0, help=f's at {BURST_FACTOR}x rates')
    args = parser.parse_args(argv)
    rclpy.init(domain_id=DOMAIN_ID)
    load = LoadPublisher()
    loads = (('default rates', 1, False, args.window),
             ('default rates + 4 IMUs at 500 Hz', 1, True, args.window),
             (f'{BURST_FACTOR}x default rates', BURST_FACTOR, False, args.burst))
    results = {}
    try:
        with tempfile.TemporaryDirectory() as workdir:
            for label, factor, imu, seconds in loads:
                load.imu = imu
                for receiver in ('counter', 'logger'):
                    results[receiver, label] = measure(load, receiver, seconds, factor,
                                                       Path(workdir))
    finally:
        load.destroy_node()
        rclpy.try_shutdown()
    print(f'logger benchmark on {cpu_model()} (CPU in % of one core, from /proc)')
    for label, _, _, _ in loads:
        counter, logger = results['counter', label], results['logger', label]
        print(f'  {label} ({logger["offered_per_s"]:.0f} msg/s offered): '
              f'logger recorded {logger["received_per_s"]:.0f} msg/s, '
              f'{logger["mb_per_s"]:.3f} MB/s written, CPU {logger["cpu_percent"]:.1f} % '
              f'(counting subscriber {counter["cpu_percent"]:.1f} %, ratio '
              f'{logger["cpu_percent"] / max(counter["cpu_percent"], 1e-9):.2f}), '
              f'lost {logger["lost"]} of {logger["sent"]} '
              f'(counting subscriber lost {counter["lost"]})')
        if logger['lost']:
            print(f'    logger short of: {logger["lost_by_topic"]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
