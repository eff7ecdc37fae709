"""Logger node: records the twin's topics to a rosbag2 MCAP bag that survives a hard stop.

Every topic under the recorded namespace plus ``/clock`` and ``/diagnostics`` is recorded,
including topics that appear later (the graph is polled). Each subscription matches the
publishers' offered QoS, takes the serialized bytes as received (``raw=True``) and writes them
unchanged. Losses are counted three ways: the middleware's lost-message events, gaps in the
publisher's sequence numbers, and the per-topic published counters the simulator puts in
``/diagnostics`` (keys :func:`vibsep_ros.interface.published_count_key`).

A write error (disk full, unwritable path) stops the recording with one clear error; the bag
keeps what was flushed before, and the node (and so the rest of the twin) keeps running and
reports the failure in ``/diagnostics``.
"""

import dataclasses
import sys
import time
from pathlib import Path

import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message

from vibsep_ros import interface
from vibsep_ros.bag.qos import message_class, record_from_rclpy, subscription_qos
from vibsep_ros.bag.writer import BagWriteError, BagWriter, MessageDefinitionError
from vibsep_ros.runtime import run

NODE_NAME = 'logger'
# Parameters that may change while recording: name -> (default, min, max, description), s.
RUNTIME_PERIODS = {
    'discovery_period': (0.5, 0.05, 10.0, 's between polls of the ROS graph for new topics'),
    'diagnostics_period': (1.0, 0.1, 60.0, 's between /diagnostics reports'),
}


@dataclasses.dataclass
class TopicStats:
    """What the logger knows about one recorded topic."""

    type_name: str
    received: int = 0
    lost_events: int = 0
    sequence_gaps: int = 0
    first_sequence: int | None = None
    last_sequence: int | None = None
    publishers: int = 0
    # (publisher's count, logger's count) when the first publisher counter arrived.
    counter_baseline: tuple[int, int] | None = None
    # Latest publisher's count not yet compared with what arrived.
    counter_pending: int | None = None
    counter_gap: int = 0

    def check_counter(self) -> None:
        """Compare the pending publisher count with what arrived since the baseline."""
        if self.counter_pending is None:
            return
        expected = self.counter_pending - self.counter_baseline[0]
        got = self.received - self.counter_baseline[1]
        self.counter_gap = max(self.counter_gap, expected - got)
        self.counter_pending = None

    @property
    def lost(self) -> int:
        """Best estimate of messages lost: the largest of the three independent counts."""
        return max(self.lost_events, self.sequence_gaps, self.counter_gap)


def default_bag_path() -> str:
    """``vibsep_YYYY_MM_DD-HH_MM_SS`` in the working directory, as rosbag2 names bags."""
    return time.strftime('vibsep_%Y_%m_%d-%H_%M_%S')


class BagLogger(Node):
    """Record the twin's namespace, ``/clock`` and ``/diagnostics`` to an MCAP bag."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.declare_parameter('output', '', ParameterDescriptor(
            description='bag directory to create (empty: vibsep_<date-time> in the working '
                        'directory)', read_only=True))
        self.declare_parameter('record_namespace', '', ParameterDescriptor(
            description='namespace whose topics are all recorded (empty: the node\'s own, '
                        f'or {interface.DEFAULT_NAMESPACE} for a node in the root namespace)',
            read_only=True))
        self.declare_parameter(
            'extra_topics', [interface.CLOCK, interface.DIAGNOSTICS], ParameterDescriptor(
                description='absolute topics recorded besides the namespace', read_only=True))
        self.declare_parameter('summary_file', '', ParameterDescriptor(
            description='YAML file for the end-of-run summary (empty: <output>_summary.yaml)',
            read_only=True))
        self.declare_parameter('chunk_size', 1024 * 1024, ParameterDescriptor(
            description='uncompressed bytes per MCAP chunk', read_only=True,
            integer_range=[IntegerRange(from_value=1024, to_value=64 * 1024 * 1024, step=1)]))
        self.declare_parameter('flush_interval', 0.5, ParameterDescriptor(
            description='s; longest time data waits in memory (bounds the loss on a hard stop)',
            read_only=True,
            floating_point_range=[FloatingPointRange(from_value=0.01, to_value=1.0, step=0.0)]))
        self.declare_parameter('fsync', True, ParameterDescriptor(
            description='fsync each flush (survive power loss, not only a killed process)',
            read_only=True))
        self.declare_parameter('max_bagfile_size', 0, ParameterDescriptor(
            description='bytes after which a new .mcap file starts (0: never)', read_only=True,
            integer_range=[IntegerRange(from_value=0, to_value=2**62, step=1)]))
        # Files are split every 10 minutes by default: the end of file (with one index entry
        # per chunk) is rewritten at every flush, so its size is kept bounded.
        self.declare_parameter('max_bagfile_duration', 600.0, ParameterDescriptor(
            description='s of receive time after which a new .mcap file starts (0: never)',
            read_only=True,
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1e6, step=0.0)]))
        self.declare_parameter('queue_depth', 1000, ParameterDescriptor(
            description='subscription queue depth, messages', read_only=True,
            integer_range=[IntegerRange(from_value=1, to_value=100000, step=1)]))
        for name, (default, low, high, description) in RUNTIME_PERIODS.items():
            # Range checked by _on_set_parameters, which also refuses NaN.
            self.declare_parameter(name, default, ParameterDescriptor(
                description=f'{description}, in [{low}, {high}]'))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        namespace = self.get_parameter('record_namespace').value or (
            self.get_namespace() if self.get_namespace() != '/' else interface.DEFAULT_NAMESPACE)
        self._namespace = '/' + namespace.strip('/')
        self._extra_topics = set(self.get_parameter('extra_topics').value)
        self._queue_depth = self.get_parameter('queue_depth').value
        self._stats: dict[str, TopicStats] = {}
        self._recorded = {}
        # Topics whose subscription met an incompatible publisher, to subscribe again.
        self._incompatible: set[str] = set()
        self._error: str | None = None
        self._final_summary: dict | None = None
        # (first, last) receive time of a recorded message, ns.
        self._receive_span: tuple[int, int] | None = None
        self._started_ns = time.time_ns()
        self.bag_path = Path(self.get_parameter('output').value or default_bag_path())
        self._summary_file = Path(self.get_parameter('summary_file').value or
                                  self.bag_path.with_name(self.bag_path.name + '_summary.yaml'))
        self.writer: BagWriter | None = None
        try:
            self.writer = BagWriter(
                self.bag_path,
                chunk_size=self.get_parameter('chunk_size').value,
                flush_interval=self.get_parameter('flush_interval').value,
                fsync=self.get_parameter('fsync').value,
                max_bagfile_size=self.get_parameter('max_bagfile_size').value,
                max_bagfile_duration=self.get_parameter('max_bagfile_duration').value,
                custom_data={'recorder': 'vibsep logger', 'namespace': self._namespace})
        except (BagWriteError, ValueError) as error:
            self._fail(f'cannot record: {error}')
        else:
            self.get_logger().info(f'recording {self._namespace} and '
                                   f'{sorted(self._extra_topics)} to {self.bag_path}')

        self._diagnostics_pub = self.create_publisher(
            DiagnosticArray, interface.DIAGNOSTICS, interface.DIAGNOSTICS_QOS)
        self._flush_timer = self.create_timer(
            self.get_parameter('flush_interval').value / 2, self._flush_if_due)
        self._discovery_timer = self.create_timer(
            self.get_parameter('discovery_period').value, self._discover)
        self._diagnostics_timer = self.create_timer(
            self.get_parameter('diagnostics_period').value, self._publish_diagnostics)
        self._discover()

    # -- parameters --------------------------------------------------------------------------

    def _on_set_parameters(self, parameters):
        for parameter in parameters:
            if parameter.name in RUNTIME_PERIODS:
                _, low, high, _ = RUNTIME_PERIODS[parameter.name]
                if parameter.type_ != Parameter.Type.DOUBLE or \
                        not low <= parameter.value <= high:
                    return SetParametersResult(
                        successful=False, reason=f'{parameter.name}: must be in '
                        f'[{low}, {high}] s (got {parameter.value})')
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters):
        timers = {'discovery_period': self._discovery_timer,
                  'diagnostics_period': self._diagnostics_timer}
        for parameter in parameters:
            if parameter.name in timers:
                timers[parameter.name].timer_period_ns = int(parameter.value * 1e9)

    # -- recording ---------------------------------------------------------------------------

    def _wanted(self, topic: str) -> bool:
        return topic in self._extra_topics or topic.startswith(self._namespace + '/')

    def _discover(self) -> None:
        """Subscribe to wanted topics that have publishers and no subscription yet.

        A topic whose subscription met an incompatible publisher (say a best-effort one
        joining a reliable topic) is subscribed again with a QoS that matches all of them.
        """
        for topic, types in self.get_topic_names_and_types():
            if topic in self._incompatible and self._recorded.get(topic) is not None:
                self._incompatible.discard(topic)
                self.destroy_subscription(self._recorded[topic])
                self._create_subscription(topic, types[0], self._stats[topic],
                                          self.get_publishers_info_by_topic(topic))
            if topic in self._recorded:
                self._stats[topic].publishers = self.count_publishers(topic)
                continue
            if not self._wanted(topic) or len(types) != 1:
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if publishers:
                self._subscribe(topic, types[0], publishers)

    def _subscribe(self, topic: str, type_name: str, publishers) -> None:
        try:
            message_class(type_name)
            if self.writer is not None:
                self.writer.add_topic(
                    topic, type_name, [record_from_rclpy(p.qos_profile) for p in publishers],
                    str(publishers[0].topic_type_hash))
        except (ValueError, MessageDefinitionError) as error:
            self.get_logger().warning(f'not recording {topic}: {error}')
            self._recorded[topic] = None
            self._stats[topic] = TopicStats(type_name)
            return
        stats = TopicStats(type_name, publishers=len(publishers))
        self._stats[topic] = stats
        self._create_subscription(topic, type_name, stats, publishers)

    def _create_subscription(self, topic: str, type_name: str, stats: TopicStats,
                             publishers) -> None:
        qos = subscription_qos([p.qos_profile for p in publishers], self._queue_depth)
        events = SubscriptionEventCallbacks(
            message_lost=lambda info, s=stats: self._on_lost(s, info),
            incompatible_qos=lambda info, t=topic: self._on_incompatible(t, info))
        callback = self._diagnostics_callback if topic == interface.DIAGNOSTICS else \
            self._message_callback
        self._recorded[topic] = self.create_subscription(
            message_class(type_name), topic,
            lambda data, info, t=topic, s=stats: callback(t, s, data, info),
            qos, raw=True, event_callbacks=events)
        self.get_logger().info(
            f'recording {topic} [{type_name}] {qos.reliability.name.lower()} '
            f'{qos.durability.name.lower()} from {len(publishers)} publisher(s)')

    def _on_incompatible(self, topic: str, info) -> None:
        self.get_logger().warning(
            f'{topic}: a publisher offers a QoS the recording subscription cannot match '
            f'({info.last_policy_kind}); subscribing again to match every publisher')
        self._incompatible.add(topic)

    def _message_callback(self, topic, stats, data, info) -> None:
        stats.received += 1
        received_ns = info['received_timestamp']
        first = received_ns if self._receive_span is None else self._receive_span[0]
        self._receive_span = (first, received_ns)
        sequence = info.get('publication_sequence_number')
        if sequence:
            if stats.first_sequence is None or sequence <= (stats.last_sequence or 0):
                # First message, or the publisher restarted its numbering.
                stats.first_sequence = sequence
            elif stats.publishers == 1 and sequence > stats.last_sequence + 1:
                stats.sequence_gaps += sequence - stats.last_sequence - 1
            stats.last_sequence = sequence
        if self.writer is None:
            return
        try:
            self.writer.write(topic, data, received_ns,
                              info['source_timestamp'], sequence or stats.received)
        except BagWriteError as error:
            self._fail(str(error))

    def _diagnostics_callback(self, topic, stats, data, info) -> None:
        self._message_callback(topic, stats, data, info)
        message = deserialize_message(data, DiagnosticArray)
        for status in message.status:
            if status.name == self.get_fully_qualified_name():
                continue
            for value in status.values:
                stats = self._stats_by_counter_key().get(value.key)
                if stats is not None:
                    self._on_publisher_count(status.name, stats, value)

    def _stats_by_counter_key(self) -> dict:
        """Recorded topics by the diagnostics key of their publisher's count.

        A publisher names its topic relative to its namespace or absolute
        (:func:`interface.published_count_key`); both spellings map to the topic.
        """
        keys = {}
        for topic, stats in self._stats.items():
            keys[interface.published_count_key(topic)] = stats
            if topic.startswith(self._namespace + '/'):
                relative = topic[len(self._namespace) + 1:]
                keys[interface.published_count_key(relative)] = stats
        return keys

    def _on_publisher_count(self, status_name: str, stats: TopicStats, value: KeyValue) -> None:
        try:
            published = int(value.value)
        except ValueError:
            self.get_logger().warning(
                f'diagnostics {status_name}: {value.key} is not an integer ({value.value!r})')
            return
        if stats.received == 0:
            return
        if stats.counter_baseline is None:
            stats.counter_baseline = (published, stats.received)
            return
        # Messages sent just before this report may still be in flight on their own topic:
        # the previous report's count is checked now, one report period later.
        stats.check_counter()
        stats.counter_pending = published

    def _on_lost(self, stats: TopicStats, info) -> None:
        stats.lost_events += info.total_count_change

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

    def summary(self) -> dict:
        """Topics, counts, losses and duration of the recording."""
        topics = {
            name: {'type': s.type_name, 'received': s.received, 'lost': s.lost,
                   'lost_events': s.lost_events, 'sequence_gaps': s.sequence_gaps,
                   'publisher_counter_gap': s.counter_gap}
            for name, s in sorted(self._stats.items())}
        return {
            'bag': str(self.bag_path),
            'status': 'error' if self._error else 'ok',
            'error': self._error or '',
            'wall_duration_s': round((time.time_ns() - self._started_ns) * 1e-9, 3),
            'recorded_duration_s': round((self._receive_span[1] - self._receive_span[0]) * 1e-9, 3)
            if self._receive_span else 0.0,
            'messages': sum(s.received for s in self._stats.values()),
            'lost': sum(s.lost for s in self._stats.values()),
            'topics': topics,
        }

    def _publish_diagnostics(self) -> None:
        lost = sum(s.lost for s in self._stats.values())
        status = DiagnosticStatus(
            name=self.get_fully_qualified_name(), hardware_id=str(self.bag_path),
            level=DiagnosticStatus.ERROR if self._error else
            (DiagnosticStatus.WARN if lost else DiagnosticStatus.OK),
            message=self._error or (f'{lost} messages lost' if lost else 'recording'))
        status.values = [
            KeyValue(key='messages', value=str(sum(s.received for s in self._stats.values()))),
            KeyValue(key='lost', value=str(lost)),
            KeyValue(key='topics', value=str(len(self._stats)))]
        status.values += [KeyValue(key=f'received {t}', value=str(s.received))
                          for t, s in sorted(self._stats.items())]
        status.values += [KeyValue(key=f'lost {t}', value=str(s.lost))
                          for t, s in sorted(self._stats.items()) if s.lost]
        message = DiagnosticArray(status=[status])
        message.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(message)

    def destroy_node(self):
        """Finish the bag, then destroy the node."""
        self.finish()
        super().destroy_node()

    def finish(self) -> dict:
        """Close the bag properly, write and log the summary (once); returns the summary."""
        if self._final_summary is not None:
            return self._final_summary
        for stats in self._stats.values():
            stats.check_counter()
        if self.writer is not None:
            try:
                self.writer.close()
            except BagWriteError as error:
                self._fail(str(error))
            self.writer = None
        summary = self.summary()
        self.get_logger().info('recording finished: ' + ', '.join(
            f'{t} {v["received"]} (lost {v["lost"]})' for t, v in summary['topics'].items()))
        try:
            with open(self._summary_file, 'w', encoding='utf-8') as stream:
                yaml.safe_dump(summary, stream, sort_keys=False)
        except OSError as error:
            self.get_logger().error(f'cannot write summary {self._summary_file}: {error}')
        self._final_summary = summary
        return summary


def main(args=None):
    """Record until SIGINT/SIGTERM; the bag is finished when the node is destroyed."""
    return run(BagLogger, (), args)


if __name__ == '__main__':
    sys.exit(main())
