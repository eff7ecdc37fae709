"""``vibsep replay BAG``: publish a rosbag2 MCAP bag back on its topics, like ``ros2 bag play``.

Messages go out with the recorded receive-time spacing (scaled by ``--rate``), each topic with
the QoS its publishers offered when recorded, as the serialized bytes stored in the bag. Works
on any rosbag2 MCAP bag: a bag directory with ``metadata.yaml`` or a single ``.mcap`` file.
"""

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock  # type: ignore[import-untyped]  # rosidl-generated: no py.typed

from vibsep_core.exit_codes import EXIT_USAGE
from vibsep_ros import interface
from vibsep_ros.bag.qos import message_class, publisher_qos
from vibsep_ros.bag.reader import bag_files, iter_messages, read_topics, recorded_namespace
from vibsep_ros.interface import profiles

WAIT_FOR_SUBSCRIBERS_TIMEOUT_S = 10.0


def remap(topic: str, old_namespace: str, new_namespace: str | None) -> str:
    """Move ``topic`` from ``old_namespace`` to ``new_namespace`` (others unchanged)."""
    if not new_namespace:
        return topic
    old = '/' + old_namespace.strip('/')
    if topic.startswith(old + '/'):
        return interface.resolve(new_namespace, topic[len(old) + 1:])
    return topic


class BagPlayer(Node):
    """Publish a bag's messages with their recorded timing and QoS.

    Parameters
    ----------
    bag : str or Path
        Bag directory or ``.mcap`` file.
    rate : float
        Playback speed factor (> 0); 2 plays twice as fast.
    start : float
        Seconds into the bag to start from (>= 0).
    topics : sequence of str, optional
        Recorded topic names to play (default all).
    clock_hz : float
        If > 0, publish ``/clock`` with the bag's time at this rate instead of the
        recorded ``/clock`` messages.
    namespace : str, optional
        Publish the recorded namespace's topics under this namespace instead.
    """

    def __init__(self, bag: str | Path, *, rate: float = 1.0, start: float = 0.0,
                 topics: Sequence[str] | None = None, clock_hz: float = 0.0,
                 namespace: str | None = None, **kwargs: Any) -> None:
        super().__init__('replay', **kwargs)
        if not rate > 0:
            raise ValueError(f'rate: must be > 0 (got {rate})')
        if not start >= 0:
            raise ValueError(f'start: must be >= 0 s (got {start})')
        if not clock_hz >= 0:
            raise ValueError(f'clock: must be >= 0 Hz (got {clock_hz})')
        self.files = bag_files(bag)
        recorded = read_topics(self.files)
        unknown = sorted(set(topics or ()) - set(recorded))
        if unknown:
            raise ValueError(f'topics: {unknown} not in the bag (it has {sorted(recorded)})')
        selected = [t for t in recorded if not topics or t in topics]
        if clock_hz > 0:
            selected = [t for t in selected if t != interface.CLOCK]
        self.topics = selected
        self.rate = rate
        self.start = start
        self.clock_hz = clock_hz
        old_namespace = recorded_namespace(bag)
        self.publishers_by_topic: dict[str, Publisher] = {}
        for name in selected:
            topic = recorded[name]
            self.publishers_by_topic[name] = self.create_publisher(
                message_class(topic.type_name), remap(name, old_namespace, namespace),
                publisher_qos(topic.qos_profiles))
        self.clock_publisher = self.create_publisher(
            Clock, interface.CLOCK, profiles.CLOCK_QOS) if clock_hz > 0 else None
        self.published = 0

    def wait_for_subscribers(self, timeout: float = WAIT_FOR_SUBSCRIBERS_TIMEOUT_S) -> bool:
        """Wait until every topic to play (and ``/clock`` if published) has a subscriber;
        False on timeout."""
        publishers = [*self.publishers_by_topic.values(),
                      *([self.clock_publisher] if self.clock_publisher else [])]
        deadline = time.monotonic() + timeout
        while any(p.get_subscription_count() == 0 for p in publishers):
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return True

    def play_once(self) -> int:
        """Play the bag once from ``start``; returns the number of messages published."""
        first_log_time = None
        wall_start = None
        clock = self.clock_publisher
        clock_period_ns = int(1e9 / self.clock_hz) if clock is not None else 0
        next_clock_ns = 0
        count = 0
        for topic, log_time, data in iter_messages(self.files, self.topics):
            if first_log_time is None:
                first_log_time = log_time + int(self.start * 1e9)
            if log_time < first_log_time:
                continue
            if wall_start is None:
                wall_start = time.monotonic_ns()
            due = wall_start + int((log_time - first_log_time) / self.rate)
            while True:
                now = time.monotonic_ns()
                if clock is not None and now >= wall_start + next_clock_ns:
                    self._publish_clock(clock, first_log_time + int(next_clock_ns * self.rate))
                    next_clock_ns += clock_period_ns
                    continue
                wake = min(due, wall_start + next_clock_ns) if clock is not None else due
                if now >= due:
                    break
                time.sleep((wake - now) * 1e-9)
            self.publishers_by_topic[topic].publish(bytes(data))
            count += 1
        self.published += count
        return count

    def wait_for_acknowledgements(self, timeout_s: float = 5.0) -> bool:
        """Wait until reliable subscribers acknowledged everything; False on timeout."""
        deadline = time.monotonic() + timeout_s
        return all(p.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))
                   for p in self.publishers_by_topic.values())

    @staticmethod
    def _publish_clock(publisher: Publisher, bag_time_ns: int) -> None:
        message = Clock()
        message.clock.sec, message.clock.nanosec = divmod(bag_time_ns, 1_000_000_000)
        publisher.publish(message)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``vibsep replay``."""
    parser.add_argument('bag', type=Path, help='bag directory (metadata.yaml) or .mcap file')
    parser.add_argument('--rate', type=float, default=1.0, help='playback speed factor (> 0)')
    parser.add_argument('--loop', action='store_true', help='play again and again')
    parser.add_argument('--start', type=float, default=0.0, metavar='S',
                        help='start S seconds into the bag')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC', help='only these topics')
    parser.add_argument('--clock', type=float, nargs='?', const=40.0, default=0.0,
                        metavar='HZ', help='publish /clock with the bag time (default 40 Hz) '
                        'instead of the recorded /clock')
    parser.add_argument('--remap-namespace', metavar='NS',
                        help='publish the recorded namespace\'s topics under NS')
    parser.add_argument('--wait-for-subscribers', action='store_true',
                        help=f'wait (up to {WAIT_FOR_SUBSCRIBERS_TIMEOUT_S:g} s) until every '
                        'topic has a subscriber before playing')


def run(args: argparse.Namespace) -> int:
    """Run ``vibsep replay`` with parsed ``args``; returns the exit code."""
    # No rclpy signal handlers: Ctrl-C raises KeyboardInterrupt in the timing loop, which does
    # not spin an executor that would notice a shut-down context.
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    player = None
    try:
        player = BagPlayer(args.bag, rate=args.rate, start=args.start, topics=args.topics,
                           clock_hz=args.clock, namespace=args.remap_namespace)
        if args.wait_for_subscribers and not player.wait_for_subscribers():
            player.get_logger().warning('not every topic has a subscriber; playing anyway')
        while True:
            count = player.play_once()
            player.get_logger().info(f'played {count} messages from {args.bag}')
            if not args.loop or count == 0:
                break
        if not player.wait_for_acknowledgements():
            player.get_logger().warning('some subscribers did not acknowledge every message')
    except (ValueError, OSError) as error:
        print(f'vibsep replay: {error}', file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        pass
    finally:
        if player is not None:
            player.destroy_node()
        rclpy.try_shutdown()
    return 0


def main(argv: list[str] | None = None) -> int:
    """``vibsep replay`` as a program: parse ``argv`` (default ``sys.argv[1:]``) and run it."""
    parser = argparse.ArgumentParser(prog='vibsep replay', description=__doc__)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
