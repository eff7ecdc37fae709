"""``vibsep replay`` as a process: every message, recorded timing, --rate, remap, QoS."""

import os
import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64
from twin_harness import Probe

from vibsep_ros.bag.writer import BagWriter, QosProfile
from vibsep_ros.interface import profiles

TOPIC = '/vibsep/frame/x'
LATCHED_TOPIC = '/vibsep/motor/setpoint'
N = 150
T0 = 1_700_000_000_000_000_000
# The replay schedules on the monotonic clock, DDS stamps on the system clock: NTP may slew the
# latter by up to 500 ppm, 1 ms over a replay of this bag.
CLOCK_SLEW_S = 1e-3


@pytest.fixture(scope='module')
def recorded_bag(tmp_path_factory):
    """N values with irregular receive-time spacing (4-16 ms), one latched setpoint."""
    spacing_ns = np.random.default_rng(5).integers(4_000_000, 16_000_000, N)
    log_times = T0 + np.concatenate([[0], np.cumsum(spacing_ns[1:])])
    bag = tmp_path_factory.mktemp('replay') / 'bag'
    with BagWriter(bag) as writer:
        writer.add_topic(TOPIC, 'std_msgs/msg/Float64', [QosProfile()])
        writer.add_topic(LATCHED_TOPIC, 'std_msgs/msg/Float64',
                         [QosProfile(history='unknown', depth=0, durability='transient_local')])
        writer.write(LATCHED_TOPIC, serialize_message(Float64(data=80.0)), T0 - 1_000_000)
        for i, t in enumerate(log_times):
            writer.write(TOPIC, serialize_message(Float64(data=float(i))), int(t))
    return bag, (log_times - log_times[0]) * 1e-9


@pytest.fixture
def ros(domain_id):
    """A DDS participant of the test: ``(node, executor, probe)``."""
    probe = Probe(domain_id, '/')
    yield probe.node, probe.executor, probe
    probe.close()


def replay(bag, *args, domain_id, wait=True):
    """Start ``vibsep replay BAG ARGS`` on DDS domain ``domain_id`` (the probe's)."""
    return subprocess.Popen(
        [sys.executable, '-m', 'vibsep_core.cli', 'replay', str(bag), *args]
        + (['--wait-for-subscribers'] if wait else []),
        env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id)),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def receive(node, executor, topic, args, bag, qos=1000, expected=N):
    """Run a replay and return [(value, publish time s, receive time s)] of ``topic``."""
    received = []
    node.create_subscription(
        Float64, topic, lambda m, info: received.append(
            (m.data, info['source_timestamp'] * 1e-9, info['received_timestamp'] * 1e-9)), qos)
    process = replay(bag, '--topics', TOPIC, *args, domain_id=node.context.get_domain_id())
    deadline = time.monotonic() + 30
    while process.poll() is None or len(received) < expected:
        assert time.monotonic() < deadline, f'received {len(received)} of {expected}'
        executor.spin_once(timeout_sec=0.01)
        if process.poll() not in (None, 0):
            break
    output, _ = process.communicate(timeout=10)
    assert process.returncode == 0, output
    return received


def receive_values(node, executor, bag, args, expected):
    """Values and receive times (s) of TOPIC from a replay with ``args``."""
    received = receive(node, executor, TOPIC, args, bag, expected=expected)
    return [v for v, _, _ in received], [t for _, _, t in received]


@pytest.mark.parametrize('rate', [1.0, 2.0])
def test_replay_keeps_every_message_and_the_timing(ros, recorded_bag, rate):
    node, executor, _probe = ros
    bag, recorded_s = recorded_bag
    received = receive(node, executor, TOPIC, ['--rate', str(rate)], bag)
    assert [v for v, _, _ in received] == [float(i) for i in range(N)]
    # The replay's timing is when it published (the writer's source timestamps). Receive times
    # are not: the replay starts when it sees this subscriber, which may not have matched the
    # replay's writer yet; the first messages then come as reliable repairs, in a burst.
    published = np.array([t for _, t, _ in received])
    # Each offset is the schedule's start plus that wake-up's lateness, which the machine sets
    # (0.02 ms idle here; 1.7 ms of drift between the quarters' medians with both cores busy).
    # What the schedule sets is how the offset changes from one message to the next. Absolute
    # (lateness does not accumulate, the span is the recorded one divided by the rate): by the
    # difference of two wake-ups' latenesses, as often down as up, whatever their size -- the
    # median step is about 0 against the median step size (-0.06 .. +0.14 measured, idle and
    # busy; at most 0.49 in simulations of a lateness ramping 5 ms over the run). Slept
    # spacing after each publish: every step is that wake-up's lateness, > 0, so the ratio is
    # 1; a rate not applied: every step carries the spacing's error, +-1. 0.75 lies between.
    offset = published - recorded_s / rate
    steps = np.diff(offset)
    trend = np.median(steps) / np.median(np.abs(steps))
    drift = np.median(offset[-N // 4:]) - np.median(offset[:N // 4])
    print(f'rate {rate:g}: median step {trend:+.3f} of the median step size '
          f'{np.median(np.abs(steps)) * 1e3:.3f} ms; {drift * 1e3:.2f} ms between the '
          f'quarters over {recorded_s[-1] / rate:.2f} s')
    assert abs(trend) < 0.75, (trend, drift)
    arrival = np.array([t for _, _, t in received])
    assert np.all(arrival >= published - CLOCK_SLEW_S)


def test_remapped_replay_runs_beside_the_namespace(ros, recorded_bag):
    node, executor, _probe = ros
    bag, _ = recorded_bag
    received = receive(node, executor, '/replayed/frame/x',
                       ['--remap-namespace', '/replayed', '--rate', '4'], bag)
    assert len(received) == N


def test_latched_topic_is_replayed_transient_local(ros, recorded_bag):
    """A subscriber that joins after the replay published the setpoint still gets it."""
    node, _executor, probe = ros
    playing, values = [], []
    node.create_subscription(Float64, TOPIC, playing.append, 10)
    bag, recorded_s = recorded_bag
    # Slow enough that the replay is still playing (and holding the latched value) a minute on.
    rate = recorded_s[-1] / 60.0
    process = replay(bag, '--topics', LATCHED_TOPIC, TOPIC, '--rate', str(rate),
                     domain_id=node.context.get_domain_id(), wait=False)
    probe.spin_until(lambda: playing, 20, 'replay to start')
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(Float64, LATCHED_TOPIC, lambda m: values.append(m.data), latched)
    probe.spin_until(lambda: values, 10, 'latched setpoint')
    process.kill()
    process.communicate(timeout=10)
    assert values == [80.0]


def test_cut_bag_names_the_repair_command(domain_id, tmp_path):
    """A file cut short (power loss during a write) is refused with the repair command."""
    bag = tmp_path / 'cut'
    with BagWriter(bag) as writer:
        writer.add_topic(TOPIC, 'std_msgs/msg/Float64')
        writer.write(TOPIC, serialize_message(Float64(data=1.0)), T0)
    path = bag / 'cut_0.mcap'
    os.truncate(path, path.stat().st_size - 20)
    result = subprocess.run([sys.executable, '-m', 'vibsep_core.cli', 'replay', str(bag)],
                            capture_output=True, text=True, timeout=30,
                            env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id)))
    assert result.returncode == 2
    assert f'vibsep bag repair {bag}' in result.stderr


def test_start_skips_the_first_seconds(ros, recorded_bag):
    node, executor, _probe = ros
    bag, recorded_s = recorded_bag
    received, _ = receive_values(node, executor, bag, ['--start', '0.5', '--rate', '4'],
                                 expected=int(np.sum(recorded_s >= 0.5)))
    assert received == [float(i) for i in range(N) if recorded_s[i] >= 0.5]


def test_clock_publishes_the_bag_time(ros, recorded_bag):
    node, executor, _probe = ros
    bag, recorded_s = recorded_bag
    ticks = []
    node.create_subscription(Clock, '/clock', lambda m: ticks.append(
        m.clock.sec * 1_000_000_000 + m.clock.nanosec), profiles.CLOCK_QOS)
    received, _ = receive_values(node, executor, bag, ['--clock', '50', '--rate', '2'],
                                 expected=N)
    assert len(received) == N
    # Best effort: some ticks may be lost, but those that come are 50 Hz of wall time, i.e.
    # whole multiples of 40 ms of bag time at rate 2, in order, within the bag.
    assert len(ticks) >= 2
    assert all((t - T0) % 40_000_000 == 0 for t in ticks)
    assert np.all(np.diff(ticks) > 0)
    assert T0 <= ticks[0] and ticks[-1] <= T0 + int(recorded_s[-1] * 1e9)


def test_bag_from_another_writer_replays(ros, tmp_path):
    """A rosbag2 MCAP bag written by rosbags (not by vibsep) replays as well."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    float64 = store.types['std_msgs/msg/Float64']
    with Writer(tmp_path / 'other', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection(TOPIC, float64.__msgtype__, typestore=store)
        for i in range(N):
            writer.write(connection, T0 + i * 2_000_000,
                         store.serialize_cdr(float64(data=float(i)), float64.__msgtype__))
    node, executor, _probe = ros
    received, _ = receive_values(node, executor, tmp_path / 'other', [], expected=N)
    assert received == [float(i) for i in range(N)]
