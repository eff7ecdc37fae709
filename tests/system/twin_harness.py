"""Run ``launch_scripts/twin.sh`` as a process group and talk to it over DDS from the test."""

import contextlib
import math
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rcl_interfaces.msg import Log
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosbags.highlevel import AnyReader

from vibsep_ros import interface
from vibsep_ros.interface import profiles
from vibsep_ros.interface.conversions import ns_from_stamp as stamp_ns
from vibsep_ros.supervisor.identity import started

REPO = Path(__file__).resolve().parents[2]
TWIN_SH = REPO / 'launch_scripts' / 'twin.sh'
START_TIMEOUT_S = 90.0
STATE_PERIOD_NS = 5_000_000  # the simulator's default 200 Hz state grid


class Twin:
    """One ``twin.sh`` process group; ``stop()`` is Ctrl-C."""

    def __init__(self, log_path, *args, domain_id, env=None, prefix=(), logger=False,
                 rerun=False):
        self.log_path = Path(log_path)
        environment = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), **(env or {}))
        recorders = [*([] if logger else ['--no-log']), *([] if rerun else ['--no-rerun'])]
        with open(self.log_path, 'wb') as log:
            self.process = subprocess.Popen(
                [*prefix, 'bash', str(TWIN_SH), *recorders, *args],
                env=environment, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                start_new_session=True)

    def log(self):
        return self.log_path.read_text(errors='replace')

    def started_pid(self, name):
        """Pid of the process of node ``name`` if the supervisor reported it started (its own,
        or that of the host holding it), else None."""
        return next((start.pid for start in started(self.log()) if start.runs(name)), None)

    def child_pid(self, name):
        """:meth:`started_pid` of node ``name``, waiting for the report."""
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            pid = self.started_pid(name)
            if pid is not None:
                return pid
            assert self.process.poll() is None, f'twin exited early:\n{self.log()}'
            time.sleep(0.1)
        raise AssertionError(f'{name} not started within {START_TIMEOUT_S} s:\n{self.log()}')

    def newest_pid(self, name, after=None):
        """Pid of the newest start of node ``name`` (other than pid ``after``), waiting for it."""
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            pids = [start.pid for start in started(self.log()) if start.name == name]
            if pids and pids[-1] != after:
                return pids[-1]
            assert self.process.poll() is None, f'twin exited early:\n{self.log()}'
            time.sleep(0.05)
        raise AssertionError(f'{name} not (re)started within {START_TIMEOUT_S} s:\n{self.log()}')

    def wait(self, timeout):
        try:
            return self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f'twin still running after {timeout} s:\n{self.log()}') from None

    def stop(self, timeout=40.0):
        """Ctrl-C the group (as a terminal does) and return the exit code."""
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGINT)
        return self.wait(timeout)

    def kill(self):
        """Last-resort cleanup for a failed test: nothing of the twin may outlive it."""
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGINT)
            try:
                self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait()
        for start in started(self.log()):
            try:
                os.killpg(start.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def assert_bag_continued_losing_at_most(bag, topic, killed_stamp, loss_s):
    """A bag whose logger was killed (at pose stamp ``killed_stamp``, ns) and restarted:
    readable whole, two split files, every pose of ``topic`` on the state grid up to
    ``loss_s`` before the kill, and poses after it in the new file. Returns the longest
    stretch of missing poses, s."""
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        stamps = np.array([stamp_ns(reader.deserialize(raw, c.msgtype).header.stamp)
                           for c, _, raw in reader.messages(connections=connections)])
        counted = sum(1 for _ in reader.messages())
        assert counted == reader.message_count
    files = sorted(p.name for p in bag.glob('*.mcap'))
    assert files == ['bag_0.mcap', 'bag_1.mcap'], files
    # A simulator restarted before (the stamps went back): the run the logger was killed in.
    back = np.flatnonzero(np.diff(stamps) < 0)
    run = stamps[back[-1] + 1:] if len(back) else stamps
    kept = run[run <= killed_stamp - int(loss_s * 1e9)]
    grid = np.arange(kept[0], kept[-1] + 1, STATE_PERIOD_NS)
    missing = np.setdiff1d(grid, kept)
    assert missing.size == 0, f'{missing.size} poses missing before the kill'
    assert kept[-1] >= killed_stamp - int(loss_s * 1e9) - STATE_PERIOD_NS
    assert run[-1] > killed_stamp + 1_000_000_000  # and the new split file goes on after it
    # The hole: what the killed logger had not flushed, and what was sent until the restarted
    # one's subscriptions matched.
    hole_ns = int(np.diff(run).max())
    print(f'the bag misses {hole_ns * 1e-9:.2f} s of poses around the kill')
    return hole_ns * 1e-9


class Probe:
    """A DDS participant of the test: subscribes to a twin's topics and calls its services."""

    def __init__(self, domain_id, namespace):
        self.namespace = namespace
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.node = Node('system_probe', namespace=namespace, context=self.context)
        self.executor.add_node(self.node)
        self.received = {}
        self.receive_times = {}
        for name, (message_type, qos) in profiles.TOPICS.items():
            if name in (interface.SPEED_CMD,):
                continue
            self.received[name], self.receive_times[name] = [], []
            if name == interface.DIAGNOSTICS:
                # Every node of a twin reports each second, and this probe takes one message
                # per spin: behind by a second on a loaded machine, a queue of the writers'
                # depth (10) dropped the one report a test waited for.
                qos = QoSProfile(depth=1000, reliability=qos.reliability)
            self.node.create_subscription(message_type, name, self._keeper(name), qos)
        self.logs = []
        self.node.create_subscription(Log, '/rosout', self.logs.append, QoSProfile(depth=200))
        self.speed = self.node.create_publisher(
            profiles.TOPICS[interface.SPEED_CMD][0], interface.SPEED_CMD, profiles.COMMAND_QOS)

    def _keeper(self, name):
        def keep(message):
            self.received[name].append(message)
            self.receive_times[name].append(time.monotonic())
        return keep

    def close(self):
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)

    def spin_until(self, predicate, timeout, what):
        deadline = time.monotonic() + timeout
        while not predicate():
            assert time.monotonic() < deadline, f'timed out after {timeout} s waiting for {what}'
            self.executor.spin_once(timeout_sec=0.01)

    def spin_for(self, seconds):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def clear(self):
        for name in self.received:
            self.received[name].clear()
            self.receive_times[name].clear()
        self.logs.clear()

    def wait_for_twin(self, timeout=START_TIMEOUT_S):
        # The drive itself must have subscribed to speed commands: the logger records the topic
        # too, and a command sent when only the logger listens never reaches the drive.
        self.spin_until(lambda: self.received[interface.FRAME_POSE] and self.drive_listens(),
                        timeout, 'the twin')

    def drive_listens(self):
        """Whether the drive (the ``motor`` node) has subscribed to ``motor/speed_cmd``."""
        topic = interface.resolve(self.namespace, interface.SPEED_CMD)
        return any(info.node_name == interface.MOTOR_NODE
                   for info in self.node.get_subscriptions_info_by_topic(topic))

    def command_speed(self, value):
        self.speed.publish(profiles.TOPICS[interface.SPEED_CMD][0](data=value))

    def call(self, service_type, name, request, timeout=15.0):
        client = self.node.create_client(service_type, name)
        try:
            assert client.wait_for_service(timeout_sec=timeout), f'no service {name}'
            future = client.call_async(request)
            self.spin_until(future.done, timeout, f'answer of {name}')
            return future.result()
        finally:
            self.node.destroy_client(client)

    def status(self, node_name):
        """Key-value dict of the newest diagnostics of ``node_name`` (None if none yet)."""
        wanted = interface.resolve(self.namespace, node_name)
        for array in reversed(self.received[interface.DIAGNOSTICS]):
            for status in array.status:
                if status.name == wanted:
                    return {kv.key: kv.value for kv in status.values}
        return None

    def count(self, node_name, key):
        """Newest integer value ``key`` of the diagnostics of ``node_name`` (0 before any)."""
        return int((self.status(node_name) or {}).get(key, '0'))

    def count_since_restart(self, node_name, key, before):
        """Newest count ``key`` of ``node_name`` once a report has counted from below ``before``.

        0 until a restarted node has reported. A report of the killed node still queued here
        carries its old count (at least ``before``) and is passed over: it would otherwise
        look like the restarted node's progress.
        """
        wanted = interface.resolve(self.namespace, node_name)
        counts = [int(value.value) for array in self.received[interface.DIAGNOSTICS]
                  for status in array.status if status.name == wanted
                  for value in status.values if value.key == key]
        restarted = next((index for index, count in enumerate(counts) if count < before), None)
        return 0 if restarted is None else counts[-1]

    def fresh_status(self, node_name, timeout=10.0):
        """Diagnostics of ``node_name`` published after this call."""
        self.received[interface.DIAGNOSTICS].clear()
        self.spin_until(lambda: self.status(node_name) is not None, timeout,
                        f'diagnostics of {node_name}')
        return self.status(node_name)

    def shaft_speed(self):
        """Newest measured speed of shaft 1, rad/s (NaN before the first joint state)."""
        joints = self.received[interface.JOINT_STATES]
        return joints[-1].velocity[0] if joints else math.nan


def ip(*args):
    """Run ``ip ARGS`` (iproute2), failing on an error."""
    subprocess.run(['ip', *args], check=True, capture_output=True, text=True, timeout=30)


@contextlib.contextmanager
def two_hosts(tag, subnet_prefix):
    """Two network namespaces joined by a veth pair: ``((namespace, namespace), (link, link))``.

    Each gets ``<subnet_prefix>1`` or ``2`` on its end of the pair, loopback up and a multicast
    route (DDS discovery); the namespaces (and the pair with them) are removed afterwards.
    ``tag`` (letters) keeps two modules' namespaces apart. Skips without root or iproute2.
    """
    if os.geteuid() != 0:
        pytest.skip('needs root to create network namespaces (CI runs as root)')
    if shutil.which('ip') is None:
        pytest.skip('needs iproute2 (apt-get install iproute2)')
    number = os.getpid() % 100000
    names = tuple(f'vibsep_{letter}{number}' for letter in tag)
    links = tuple(f'vs{letter}{number}' for letter in tag)
    created = []
    try:
        for name in names:
            ip('netns', 'add', name)
            created.append(name)
        ip('link', 'add', links[0], 'type', 'veth', 'peer', 'name', links[1])
        for index, (name, link) in enumerate(zip(names, links, strict=True)):
            ip('link', 'set', link, 'netns', name)
            ip('-n', name, 'addr', 'add', f'{subnet_prefix}{index + 1}/24', 'dev', link)
            ip('-n', name, 'link', 'set', 'lo', 'up')
            ip('-n', name, 'link', 'set', link, 'up')
            ip('-n', name, 'route', 'add', '224.0.0.0/4', 'dev', link)
        yield names, links
    finally:
        for name in created:
            ip('netns', 'del', name)  # removes the veth pair with it


def wait_for(predicate, timeout, what):
    """Poll ``predicate`` (no ROS spinning: for files and processes) until true, at most
    ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f'timed out after {timeout} s waiting for {what}'
        time.sleep(0.05)
