"""Logger node: records the twin's topics to a rosbag2 MCAP bag that survives a hard stop.

Every topic under the recorded namespace plus ``/clock`` and ``/diagnostics`` is recorded,
including topics that appear later (the graph is polled). Each subscription matches the
publishers' offered QoS, takes the serialized bytes as received (``raw=True``) and writes them
unchanged.

Messages are not taken one executor wake-up each: the subscriptions are an
:class:`vibsep_ros.common.intake.Intake`, and a timer drains every queue each ``drain_period`` (the
queue of ``queue_depth`` messages holds them meanwhile). At the twin's ~1000 messages a second
that replaces ~1000 wake-ups by 20 and keeps rmw's message info (receive time, publication
sequence number).

The global topics belong to the twin whose nodes publish them: a global topic (``/clock``) is
recorded only while its publishers are all nodes of the recorded namespace (or this logger);
``/diagnostics``, which every twin shares, is filtered per message by the status names (a fully
qualified name outside the namespace is another twin's).

Losses are counted two ways (:mod:`vibsep_ros.bag.losses`): gaps in the publishers' sequence
numbers (each publisher's own numbering; a message the middleware drops, from a full queue or
a best-effort link, leaves one), and the per-topic published counters the simulator puts in
``/diagnostics`` (keys :func:`vibsep_ros.interface.published_count_key`, compared when one
node reports the topic). What a publisher sheds under overload (:mod:`vibsep_ros.common.shedding`:
the IMUs at a lower rate, announced under :func:`vibsep_ros.common.shedding.shed_key`) it
never published, so it is not lost: the summary says ``shed by the publisher`` for that topic
instead. Messages received after the bag failed are counted as ``not_written``; nothing this
recorder could not keep goes uncounted, in ``bag_summary.yaml`` and its final line alike.

A write error (disk full, unwritable path) stops the recording with one clear error; the bag
keeps what was flushed before, and the node (and so the rest of the twin) keeps running and
reports the failure in ``/diagnostics``.
"""

import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml
from diagnostic_msgs.msg import (  # type: ignore[import-untyped]  # rosidl-generated: no py.typed
    DiagnosticArray,
    KeyValue,
)
from rcl_interfaces.msg import SetParametersResult  # type: ignore[import-untyped]  # rosidl-generated
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription
from rclpy.topic_endpoint_info import TopicEndpointInfo

from vibsep_ros import interface
from vibsep_ros.bag.losses import TopicStats
from vibsep_ros.bag.qos import message_class, record_from_rclpy, subscription_qos
from vibsep_ros.bag.writer import BagWriteError, BagWriter, MessageDefinitionError, open_recording_file
from vibsep_ros.common.intake import Intake, drain
from vibsep_ros.common.runtime import ParameterSpec, declare_parameters, run
from vibsep_ros.common.shedding import SHED_KEY_PREFIX
from vibsep_ros.common.status import ERROR, OK, WARN, status, status_array
from vibsep_ros.interface import profiles

NODE_NAME = 'logger'
#: Messages the twin's deepest writer history keeps (the IMUs' 5 s).
WRITER_HISTORY_DEPTH = max(profiles.SENSOR_QOS.depth,
                           *(qos.depth for _, qos in profiles.TOPICS.values()))
# Parameters that may change while recording: name -> (default, min, max, description), s.
RUNTIME_PERIODS = {
    'drain_period': (0.05, 0.005, 0.5, 's between drains of the subscription queues'),
    'discovery_period': (0.5, 0.05, 10.0, 's between polls of the ROS graph for new topics'),
    'diagnostics_period': (1.0, 0.1, 60.0, 's between /diagnostics reports'),
}
#: Every parameter of the logger. All but the periods are read once, at start.
PARAMETERS = (
    ParameterSpec('output', '', 'bag directory to create (empty: vibsep_<date-time> in the working '
                  'directory)', read_only=True),
    ParameterSpec('record_namespace', '', 'namespace whose topics are all recorded (empty: the '
                  f'node\'s own, or {interface.DEFAULT_NAMESPACE} for a node in the root namespace)',
                  read_only=True),
    ParameterSpec('extra_topics', [interface.CLOCK, interface.DIAGNOSTICS],
                  'absolute topics recorded besides the namespace', read_only=True),
    ParameterSpec('append', False, 'continue the bag already in output with a new split file (a '
                  'restarted logger, twin.sh --respawn) instead of refusing it', read_only=True),
    ParameterSpec('summary_file', '', 'YAML file for the end-of-run summary (empty: '
                  '<output>_summary.yaml)', read_only=True),
    ParameterSpec('chunk_size', 1024 * 1024, 'uncompressed bytes per MCAP chunk',
                  integer=(1024, 64 * 1024 * 1024), read_only=True),
    ParameterSpec('flush_interval', 0.5, 's; longest time data waits in memory (bounds the loss '
                  'on a hard stop)', floating=(0.01, 1.0), read_only=True),
    ParameterSpec('fsync', True, 'fsync each flush (survive power loss, not only a killed '
                  'process)', read_only=True),
    ParameterSpec('max_bagfile_size', 0, 'bytes after which a new .mcap file starts (0: never)',
                  integer=(0, 2**62), read_only=True),
    # Files are split every 10 minutes by default: the end of file (with one index entry per
    # chunk) is rewritten at every flush, so its size is kept bounded.
    ParameterSpec('max_bagfile_duration', 600.0, 's of receive time after which a new .mcap '
                  'file starts (0: never)', floating=(0.0, 1e6), read_only=True),
    ParameterSpec('retain_bytes', 0, 'bytes the bag may hold: the oldest split files beyond are '
                  'deleted (0: keep everything)', integer=(0, 2**62), read_only=True),
    ParameterSpec('retain_duration', 0.0, 's of receive time kept: older split files are deleted '
                  '(0: keep everything)', floating=(0.0, 1e9), read_only=True),
    # As deep as the deepest writer history (5 s of the 500 Hz IMUs): a reader queue holds what
    # a starved logger has not taken yet, and at 1000 it dropped the IMU samples after 2 s that
    # their writers would still have sent again for 3 s more.
    ParameterSpec('queue_depth', WRITER_HISTORY_DEPTH, 'subscription queue depth, messages '
                  '(default: the deepest writer history of the twin, 5 s of IMU samples)',
                  integer=(1, 100000), read_only=True),
    # No range in the descriptor: _on_set_parameters checks it, and also refuses NaN.
    *(ParameterSpec(name, default, f'{description}, in [{low}, {high}]')
      for name, (default, low, high, description) in RUNTIME_PERIODS.items()),
)


def default_bag_path() -> str:
    """``vibsep_YYYY_MM_DD-HH_MM_SS`` in the working directory, as rosbag2 names bags."""
    return time.strftime('vibsep_%Y_%m_%d-%H_%M_%S')


class BagLogger(Node):
    """Record the twin's namespace, ``/clock`` and ``/diagnostics`` to an MCAP bag."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        declare_parameters(self, PARAMETERS)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._read_configuration()
        self._stats: dict[str, TopicStats] = {}
        # Topic -> its subscription on the intake node (None: not recorded).
        self._recorded: dict[str, Subscription | None] = {}
        self._intake = Intake(self)
        self._error: str | None = None
        self._final_summary: dict[str, Any] | None = None
        # First and last receive time of a recorded message, ns (0: none yet).
        self._first_receive_ns = 0
        self._last_receive_ns = 0
        self._started_ns = time.time_ns()
        self.writer: BagWriter | None = None
        # The writer, kept after it is closed, for its retention counts.
        self._retention: BagWriter | None = None
        self._open_writer()
        self._start_timers()
        self._discover()

    def _read_configuration(self) -> None:
        """What to record and where, from the read-only parameters."""
        namespace = self.get_parameter('record_namespace').value or (
            self.get_namespace() if self.get_namespace() != '/' else interface.DEFAULT_NAMESPACE)
        self._namespace = '/' + namespace.strip('/')
        self._extra_topics = set(self.get_parameter('extra_topics').value)
        self._queue_depth = self.get_parameter('queue_depth').value
        self.bag_path = Path(self.get_parameter('output').value or default_bag_path())
        self._summary_file = Path(self.get_parameter('summary_file').value or
                                  self.bag_path.with_name(self.bag_path.name + '_summary.yaml'))

    def _open_writer(self) -> None:
        """Create the bag; a failure is reported (the node runs on without recording)."""
        try:
            self.writer = BagWriter(
                self.bag_path,
                chunk_size=self.get_parameter('chunk_size').value,
                flush_interval=self.get_parameter('flush_interval').value,
                fsync=self.get_parameter('fsync').value,
                max_bagfile_size=self.get_parameter('max_bagfile_size').value,
                max_bagfile_duration=self.get_parameter('max_bagfile_duration').value,
                retain_bytes=self.get_parameter('retain_bytes').value,
                retain_duration=self.get_parameter('retain_duration').value,
                custom_data={'recorder': 'vibsep logger', 'namespace': self._namespace},
                append=self.get_parameter('append').value)
        except (BagWriteError, ValueError) as error:
            self._fail(f'cannot record: {error}')
        else:
            self._retention = self.writer
            self.get_logger().info(f'recording {self._namespace} and '
                                   f'{sorted(self._extra_topics)} to {self.bag_path}')

    def _start_timers(self) -> None:
        self._diagnostics_pub = self.create_publisher(
            DiagnosticArray, interface.DIAGNOSTICS, profiles.DIAGNOSTICS_QOS)
        self._flush_timer = self.create_timer(
            self.get_parameter('flush_interval').value / 2, self._flush_if_due)
        self._drain_timer = self.create_timer(
            self.get_parameter('drain_period').value, self._drain)
        self._discovery_timer = self.create_timer(
            self.get_parameter('discovery_period').value, self._discover)
        self._diagnostics_timer = self.create_timer(
            self.get_parameter('diagnostics_period').value, self._publish_diagnostics)

    # -- parameters --------------------------------------------------------------------------

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name in RUNTIME_PERIODS:
                _, low, high, _ = RUNTIME_PERIODS[parameter.name]
                if parameter.type_ != Parameter.Type.DOUBLE or \
                        not low <= parameter.value <= high:
                    return SetParametersResult(
                        successful=False, reason=f'{parameter.name}: must be in '
                        f'[{low}, {high}] s (got {parameter.value})')
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        timers = {'drain_period': self._drain_timer,
                  'discovery_period': self._discovery_timer,
                  'diagnostics_period': self._diagnostics_timer}
        for parameter in parameters:
            if parameter.name in timers:
                timers[parameter.name].timer_period_ns = int(parameter.value * 1e9)

    # -- recording ---------------------------------------------------------------------------

    def _wanted(self, topic: str) -> bool:
        return topic in self._extra_topics or self._in_namespace(topic)

    def _in_namespace(self, name: str) -> bool:
        return name.startswith(self._namespace + '/')

    def _own(self, publisher: TopicEndpointInfo) -> bool:
        """Whether a publisher (``get_publishers_info_by_topic``) is a node of this twin."""
        namespace = publisher.node_namespace.rstrip('/')
        return namespace == self._namespace or self._in_namespace(namespace) or (
            publisher.node_name == self.get_name() and
            publisher.node_namespace == self.get_namespace())

    def _discover(self) -> None:
        """Subscribe to wanted topics that have publishers and no subscription yet.

        A recorded topic whose publishers now need another subscription QoS (say a
        best-effort one joining a reliable topic) is subscribed again with a QoS that matches
        all of them. A global topic other than ``/diagnostics`` is recorded only while no node
        outside the twin publishes it: the messages of two publishers cannot be told apart.
        """
        for topic, types in self.get_topic_names_and_types():
            if not self._wanted(topic) or len(types) != 1:
                continue
            if topic in self._recorded and self._recorded[topic] is None:
                continue  # cannot be recorded (unknown type)
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            if topic != interface.DIAGNOSTICS and not self._in_namespace(topic):
                foreign = sorted({f'{p.node_namespace.rstrip("/")}/{p.node_name}'
                                  for p in publishers if not self._own(p)})
                if foreign:
                    self._skip_foreign(topic, types[0], foreign)
                    continue
            if topic not in self._recorded:
                self._subscribe(topic, types[0], publishers)
                continue
            subscription = self._recorded[topic]
            assert subscription is not None  # the topics that cannot be recorded went above
            stats = self._stats[topic]
            stats.publishers = len(publishers)
            wanted = subscription_qos([p.qos_profile for p in publishers], self._queue_depth)
            current = subscription.qos_profile
            if (wanted.reliability, wanted.durability) != \
                    (current.reliability, current.durability):
                self.get_logger().warning(
                    f'{topic}: a publisher offers a QoS the recording subscription cannot '
                    f'match; subscribing again to match every publisher')
                self._drain_topic(topic, subscription, stats)
                self._unsubscribe(topic, subscription)
                self._create_subscription(topic, types[0], stats, publishers)

    def _skip_foreign(self, topic: str, type_name: str, foreign: list[str]) -> None:
        """Stop (or do not start) recording a global topic another twin publishes too."""
        stats = self._stats.setdefault(topic, TopicStats(type_name))
        subscription = self._recorded.get(topic)
        if subscription is not None:
            self._drain_topic(topic, subscription, stats)
            self._unsubscribe(topic, subscription)
        reason = f'published outside {self._namespace} by {", ".join(foreign)}'
        stats.count_afresh()  # for when it is recorded again
        if stats.skipped != reason:
            self.get_logger().warning(f'not recording {topic}: {reason}')
            stats.skipped = reason

    def _subscribe(self, topic: str, type_name: str, publishers: Sequence[TopicEndpointInfo]) -> None:
        try:
            message_class(type_name)
            if self.writer is not None:
                self.writer.add_topic(
                    topic, type_name, [record_from_rclpy(p.qos_profile) for p in publishers],
                    str(publishers[0].topic_type_hash))
        except (ValueError, MessageDefinitionError) as error:
            self.get_logger().warning(f'not recording {topic}: {error}')
            self._recorded[topic] = None
            self._stats[topic] = TopicStats(type_name, skipped=str(error))
            return
        stats = self._stats.setdefault(topic, TopicStats(type_name))
        stats.publishers, stats.skipped = len(publishers), ''
        self._create_subscription(topic, type_name, stats, publishers)

    def _create_subscription(self, topic: str, type_name: str, stats: TopicStats,
                             publishers: Sequence[TopicEndpointInfo]) -> None:
        qos = subscription_qos([p.qos_profile for p in publishers], self._queue_depth)
        # A volatile reader can still be handed messages sent before it existed: in a process
        # whose other readers of the topic repair their history (twin.sh --shared), the repairs
        # reach every reader of the process. A logger of a shared host took 230 IMU samples
        # published 0.37-0.81 s before it subscribed, with 279 numbers missing among them, and
        # then the stream whole from the first sample sent after it subscribed.
        stats.owed_from_ns = time.time_ns() if qos.durability == DurabilityPolicy.VOLATILE else 0
        subscription = self._intake.subscribe(message_class(type_name), topic, qos, raw=True)
        self._recorded[topic] = subscription
        self.get_logger().info(
            f'recording {topic} [{type_name}] {qos.reliability.name.lower()} '
            f'{qos.durability.name.lower()} from {len(publishers)} publisher(s)')

    def _unsubscribe(self, topic: str, subscription: Subscription) -> None:
        del self._recorded[topic]
        self._intake.unsubscribe(subscription)

    def _drain(self) -> None:
        """Record every message waiting in the subscription queues."""
        for topic, subscription in list(self._recorded.items()):
            if subscription is None:
                continue
            if not self._in_namespace(topic) and topic != interface.DIAGNOSTICS and \
                    subscription.get_publisher_count() > self._stats[topic].publishers:
                # A new publisher of a global topic: its messages wait in the queue until the
                # graph says whether it is this twin's node.
                self._discover()
                if self._recorded.get(topic) is not subscription or \
                        subscription.get_publisher_count() > self._stats[topic].publishers:
                    continue
            self._drain_topic(topic, subscription, self._stats[topic])

    def _drain_topic(self, topic: str, subscription: Subscription, stats: TopicStats) -> None:
        diagnostics = topic == interface.DIAGNOSTICS
        taken = list(drain(subscription))
        # Counted after the take, so it includes every publisher whose message was taken (a
        # message arrives only once its publisher matched): counted before, a publisher
        # matched meanwhile looked like a known one skipping numbers (8 /diagnostics 'lost'
        # when the visualizer started, staged, in a fresh-clone run).
        publishers = subscription.get_publisher_count()
        for data, info in taken:
            if diagnostics and not self._on_diagnostics(data, info['source_timestamp']):
                continue
            self._record(topic, stats, data, info, publishers)

    def _record(self, topic: str, stats: TopicStats, data: bytes, info: dict[str, int],
                publishers: int) -> None:
        sequence = info['publication_sequence_number']
        stats.add_message(info['source_timestamp'], sequence, publishers)
        received_ns = info['received_timestamp']
        if not self._first_receive_ns:
            self._first_receive_ns = received_ns
        self._last_receive_ns = received_ns
        if self.writer is None:
            stats.not_written += 1
            return
        try:
            self.writer.write(topic, data, received_ns,
                              info['source_timestamp'], sequence or stats.received)
        except BagWriteError as error:
            self._fail(str(error))

    def _on_diagnostics(self, data: bytes, source_ns: int) -> bool:
        """Take the publisher counters of a ``/diagnostics`` message; False if not this twin's.

        A status named by a fully qualified node name outside the namespace is another
        twin's; an array of only such statuses is not recorded.
        """
        message = deserialize_message(data, DiagnosticArray)
        own = [s for s in message.status
               if not s.name.startswith('/') or self._in_namespace(s.name)
               or s.name == self.get_fully_qualified_name()]
        if message.status and not own:
            return False
        keys = None
        for reported in own:
            if reported.name == self.get_fully_qualified_name():
                continue
            for value in reported.values:
                if keys is None:
                    keys = self._stats_by_counter_key()
                stats = keys.get(value.key)
                if stats is not None:
                    self._on_publisher_count(reported.name, stats, value, source_ns)
                elif value.key.startswith(SHED_KEY_PREFIX):
                    self._on_shed(reported.name, keys, value)
        return True

    def _on_shed(self, status_name: str, keys: dict[str, TopicStats], value: KeyValue) -> None:
        """A publisher announces a topic at a shed rate: fewer messages, none lost."""
        stats = keys.get(interface.published_count_key(value.key[len(SHED_KEY_PREFIX):]))
        if stats is None:
            return
        if not stats.shed_reports or stats.shed_note != value.value:
            topic = next(t for t, s in self._stats.items() if s is stats)
            self.get_logger().warning(f'{topic}: {status_name} sheds it ({value.value}); '
                                      'recording what it publishes, not counting it lost')
        stats.add_shed(value.value)

    def _stats_by_counter_key(self) -> dict[str, TopicStats]:
        """Recorded topics by the diagnostics key of their publisher's count.

        A publisher names its topic relative to its namespace or absolute
        (:func:`interface.published_count_key`); both spellings map to the topic.
        """
        keys: dict[str, TopicStats] = {}
        for topic, stats in self._stats.items():
            keys[interface.published_count_key(topic)] = stats
            if topic.startswith(self._namespace + '/'):
                relative = topic[len(self._namespace) + 1:]
                keys[interface.published_count_key(relative)] = stats
        return keys

    def _on_publisher_count(self, status_name: str, stats: TopicStats, value: KeyValue,
                            source_ns: int) -> None:
        try:
            published = int(value.value)
        except ValueError:
            self.get_logger().warning(
                f'diagnostics {status_name}: {value.key} is not an integer ({value.value!r})')
            return
        stats.add_report(status_name, published, source_ns)

    def _flush_if_due(self) -> None:
        if self.writer is None:
            return
        try:
            self.writer.flush_if_due()
        except BagWriteError as error:
            self._fail(str(error))

    def _fail(self, message: str) -> None:
        """Stop recording after an error; the node keeps running and reports it."""
        self._error = message
        self.writer = None
        self.get_logger().error(f'{message}; recording stopped, the twin keeps running')

    # -- reporting ---------------------------------------------------------------------------

    def summary(self) -> dict[str, Any]:
        """Topics, counts, losses and duration of the recording."""
        topics = {
            name: {'type': s.type_name, 'received': s.received, 'lost': s.lost,
                   'sequence_gaps': s.sequence_gaps,
                   'publisher_restarts': s.publisher_restarts,
                   'publisher_counter_gap': s.counter_gap,
                   'not_written': s.not_written,
                   'publishers': max(s.publishers, s.sequences.publishers),
                   **({'shed_by_publisher': s.shed_by_publisher} if s.shed_reports else {}),
                   **({'skipped': s.skipped} if s.skipped else {})}
            for name, s in sorted(self._stats.items())}
        return {
            'bag': str(self.bag_path),
            'status': 'error' if self._error else 'ok',
            'error': self._error or '',
            'wall_duration_s': round((time.time_ns() - self._started_ns) * 1e-9, 3),
            'recorded_duration_s': round(
                (self._last_receive_ns - self._first_receive_ns) * 1e-9, 3),
            'messages': sum(s.received for s in self._stats.values()),
            'lost': sum(s.lost for s in self._stats.values()),
            'not_written': sum(s.not_written for s in self._stats.values()),
            'deleted_files': self._retention.deleted_files if self._retention else 0,
            'deleted_messages': self._retention.deleted_messages if self._retention else 0,
            'topics': topics,
        }

    def _publish_diagnostics(self) -> None:
        lost = sum(s.lost for s in self._stats.values())
        level = ERROR if self._error else (WARN if lost else OK)
        topics = sorted(self._stats.items())
        values = {'messages': str(sum(s.received for s in self._stats.values())),
                  'lost': str(lost), 'topics': str(len(self._stats)),
                  **{f'received {t}': str(s.received) for t, s in topics},
                  **{f'lost {t}': str(s.lost) for t, s in topics if s.lost},
                  **{f'not written {t}': str(s.not_written) for t, s in topics if s.not_written},
                  **{f'shed by the publisher {t}': s.shed_note for t, s in topics if s.shed_reports},
                  **{f'publisher restarts {t}': str(s.publisher_restarts)
                     for t, s in topics if s.publisher_restarts}}
        report = status(self.get_fully_qualified_name(), level,
                        self._error or (f'{lost} messages lost' if lost else 'recording'), values,
                        hardware_id=str(self.bag_path))
        self._diagnostics_pub.publish(status_array([report], self.get_clock().now().nanoseconds))

    def destroy_node(self) -> None:
        """Record what is still queued, finish the bag, then destroy both nodes."""
        self.finish()
        self._intake.destroy()
        super().destroy_node()

    def finish(self) -> dict[str, Any]:
        """Close the bag properly, write and log the summary (once); returns the summary."""
        if self._final_summary is not None:
            return self._final_summary
        self._drain()
        for stats in self._stats.values():
            # Only reports a later message has confirmed: what was sent just before the last
            # one may still have been on its way when the twin stopped.
            stats.check_counter()
        if self.writer is not None:
            try:
                self.writer.close()
            except BagWriteError as error:
                self._fail(str(error))
            self.writer = None
        summary = self.summary()
        self.get_logger().info('recording finished: ' + ', '.join(
            f'{t} {v["received"]} (lost {v["lost"]}'
            + (f', not written {v["not_written"]}' if v['not_written'] else '')
            + (f', shed by the publisher: {v["shed_by_publisher"]}' if 'shed_by_publisher' in v else '')
            + ')' for t, v in summary['topics'].items()))
        try:
            with open_recording_file(self._summary_file, 'w', encoding='utf-8') as stream:
                yaml.safe_dump(summary, stream, sort_keys=False)
        except OSError as error:
            self.get_logger().error(f'cannot write summary {self._summary_file}: {error}')
        self._final_summary = summary
        return summary


def main(args: list[str] | None = None) -> int:
    """Record until SIGINT/SIGTERM; the bag is finished when the node is destroyed."""
    return run(BagLogger, (), args)


if __name__ == '__main__':
    sys.exit(main())
