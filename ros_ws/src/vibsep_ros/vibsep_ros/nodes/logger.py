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

Losses are counted two ways: gaps in the publishers' sequence numbers (each publisher's own
numbering, see :class:`PublisherSequences`; a message the middleware drops, from a full queue
or a best-effort link, leaves one), and the per-topic published counters the simulator puts in ``/diagnostics`` (keys
:func:`vibsep_ros.interface.published_count_key`, compared when one node reports the topic).

A write error (disk full, unwritable path) stops the recording with one clear error; the bag
keeps what was flushed before, and the node (and so the rest of the twin) keeps running and
reports the failure in ``/diagnostics``.
"""

import bisect
import dataclasses
import sys
import time
from pathlib import Path

import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.serialization import deserialize_message

from vibsep_ros import interface
from vibsep_ros.bag.qos import message_class, record_from_rclpy, subscription_qos
from vibsep_ros.bag.writer import BagWriteError, BagWriter, MessageDefinitionError, open_recording_file
from vibsep_ros.common.intake import Intake, drain
from vibsep_ros.common.runtime import run
from vibsep_ros.interface import profiles

NODE_NAME = 'logger'
# Messages of a topic kept for the comparison with its publisher's count: 500 s at 200 Hz
# without a report means the publisher stopped reporting.
MAX_UNCOUNTED_ARRIVALS = 100_000
#: Messages the twin's deepest writer history keeps (the IMUs' 5 s).
WRITER_HISTORY_DEPTH = max(profiles.SENSOR_QOS.depth,
                           *(qos.depth for _, qos in profiles.TOPICS.values()))
# Parameters that may change while recording: name -> (default, min, max, description), s.
RUNTIME_PERIODS = {
    'drain_period': (0.05, 0.005, 0.5, 's between drains of the subscription queues'),
    'discovery_period': (0.5, 0.05, 10.0, 's between polls of the ROS graph for new topics'),
    'diagnostics_period': (1.0, 0.1, 60.0, 's between /diagnostics reports'),
}


class PublisherSequences:
    """Gaps in the publication sequence numbers of the publishers of one topic.

    rmw numbers each publisher's messages 1, 2, 3 ... but rclpy's message info does not say
    which publisher sent a message (no publisher gid in Jazzy). Each publisher heard is a
    stream of numbers: a message continues the stream whose last number is one below its own;
    failing that, while fewer streams are known than publishers are matched, it starts a new
    stream (a publisher heard for the first time, at whatever number it has reached); else it
    continues the stream whose last number is the largest one below its own, and the numbers
    skipped are counted as lost (a number at or below every last one is a restarted publisher).
    Without loss every publisher's next number is its last plus one, so no gap is ever counted,
    however the publishers' messages interleave; a publisher that skips ``k`` numbers adds at
    most ``k`` (exactly ``k`` unless another publisher's last number lies inside the skipped
    range).

    The jump after a stream's first message is not counted: a reader in a process whose other
    readers of the topic already match the publisher (``twin.sh --shared``) can be handed one
    message sent to them before the publisher matched it (Fast DDS delivers to the process, then
    to its readers), and its own stream then starts at the publisher's current number: 477, then
    494 on a logger's joint states. Messages really lost there are still counted by the
    comparison with the publisher's counter, whose base report follows the first message.
    """

    def __init__(self):
        # Last number of each stream, the most recently heard last.
        self._last: list[int] = []
        # Last numbers of the streams heard once (see the class docstring).
        self._first: set[int] = set()
        # Most publishers matched at once: streams are kept up to that many, as a publisher
        # that has gone (a node stopped before the logger) may still have messages queued.
        self._most_publishers = 1
        self.gaps = 0
        # Numbers at or below every last one: a publisher that started again (a restarted
        # node), whose silence meanwhile is no transport loss but is worth knowing.
        self.restarts = 0

    @property
    def publishers(self) -> int:
        """Publishers heard (streams kept)."""
        return len(self._last)

    def add(self, sequence: int, publishers: int) -> None:
        """Account for one message numbered ``sequence`` (> 0) from one of ``publishers``."""
        last = self._last
        if sequence - 1 in last:
            last.remove(sequence - 1)
            self._first.discard(sequence - 1)
        elif len(last) < publishers:
            self._first.add(sequence)
        else:
            below = [previous for previous in last if previous < sequence]
            if below:
                previous = max(below)
                if previous not in self._first:
                    self.gaps += sequence - previous - 1
                last.remove(previous)
                self._first.discard(previous)
            else:
                self.restarts += 1
        last.append(sequence)
        self._most_publishers = max(self._most_publishers, publishers)
        while len(last) > self._most_publishers:
            # A publisher gone (or restarted): the one heard least recently.
            self._first.discard(last.pop(0))


@dataclasses.dataclass
class TopicStats:
    """What the logger knows about one recorded topic."""

    type_name: str
    received: int = 0
    sequences: PublisherSequences = dataclasses.field(default_factory=PublisherSequences)
    publishers: int = 0
    # Why the topic is not recorded (empty while it is).
    skipped: str = ''
    # Diagnostics status names that reported a published count of this topic.
    counter_reporters: set = dataclasses.field(default_factory=set)
    # The publisher's count and its report's source time (ns) that the counting starts from.
    counter_base: tuple[int, int] | None = None
    # Later reports (count, source ns) not yet compared with what arrived.
    counter_reports: list = dataclasses.field(default_factory=list)
    # Source times (ns) of the messages received since the base's report, in order.
    arrivals: list = dataclasses.field(default_factory=list)
    # Source time of the first message received (ns): a base report before it would count
    # what was sent before this logger subscribed.
    first_source_ns: int | None = None
    # Wall time (ns) the volatile subscription was created: messages sent before it are not owed
    # to it, and their numbers and the jump after them are not counted (0: all are owed).
    owed_from_ns: int = 0
    counter_gap: int = 0
    # The publisher's count went down: its node was restarted (the count starts again).
    counter_restarts: int = 0
    counter_last: int | None = None

    @property
    def sequence_gaps(self) -> int:
        """Messages missing from the publishers' sequence numbers."""
        return self.sequences.gaps

    def reset_counter(self) -> None:
        """Stop comparing with the publisher's count (until a new base report)."""
        self.counter_base, self.counter_reports, self.arrivals = None, [], []

    def count_arrival(self, source_ns: int) -> None:
        """Note a received message for the comparison with the publisher's count.

        Messages are kept before there is a base report too: one published just after the
        base report is often taken before the report is (another topic, drained in another
        order), and it belongs to the count the next report compares.
        """
        if self.first_source_ns is None:
            self.first_source_ns = source_ns
        if self.counter_base is not None and source_ns < self.counter_base[1]:
            return
        self.arrivals.append(source_ns)
        if len(self.arrivals) > MAX_UNCOUNTED_ARRIVALS:
            self.reset_counter()  # the publisher stopped reporting: nothing to compare with

    def offer_base(self, published: int, report_ns: int) -> None:
        """Start counting from a report of ``published`` messages sent before ``report_ns``.

        Taken only once a message sent before it has been received (one before would count
        what was sent before this logger subscribed); messages already received that were
        sent after it are counted from it.
        """
        if self.first_source_ns is None or report_ns <= self.first_source_ns:
            return
        self.counter_base = (published, report_ns)
        del self.arrivals[:bisect.bisect_left(self.arrivals, report_ns)]

    def check_counter(self, final: bool = False) -> None:
        """Compare each report's count with the messages its publisher had sent before it.

        A report counts the messages published before it, so it is compared with the
        messages whose source time is earlier than its own; it waits (unless ``final``) until a
        later message has arrived, because reliable delivery keeps each publisher's order: the
        earlier ones that are still missing then are lost.
        """
        while self.counter_reports:
            published, report_ns = self.counter_reports[0]
            if not final and (not self.arrivals or self.arrivals[-1] < report_ns):
                return
            got = bisect.bisect_left(self.arrivals, report_ns)
            self.counter_gap += max(0, published - self.counter_base[0] - got)
            del self.arrivals[:got]
            self.counter_base = (published, report_ns)
            del self.counter_reports[0]

    @property
    def publisher_restarts(self) -> int:
        """Restarts of a publisher seen in its sequence numbers or in its published count."""
        return max(self.sequences.restarts, self.counter_restarts)

    @property
    def lost(self) -> int:
        """Best estimate of messages lost: the larger of the two independent counts."""
        return max(self.sequence_gaps, self.counter_gap)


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
        self.declare_parameter('append', False, ParameterDescriptor(
            description='continue the bag already in output with a new split file (a '
                        'restarted logger, twin.sh --respawn) instead of refusing it',
            read_only=True))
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
        self.declare_parameter('retain_bytes', 0, ParameterDescriptor(
            description='bytes the bag may hold: the oldest split files beyond are deleted '
                        '(0: keep everything)', read_only=True,
            integer_range=[IntegerRange(from_value=0, to_value=2**62, step=1)]))
        self.declare_parameter('retain_duration', 0.0, ParameterDescriptor(
            description='s of receive time kept: older split files are deleted (0: keep '
                        'everything)', read_only=True,
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1e9, step=0.0)]))
        # As deep as the deepest writer history (5 s of the 500 Hz IMUs): a reader queue
        # holds what a starved logger has not taken yet, and at 1000 it dropped the IMU samples
        # after 2 s that their writers would still have sent again for 3 s more.
        self.declare_parameter('queue_depth', WRITER_HISTORY_DEPTH, ParameterDescriptor(
            description='subscription queue depth, messages (default: the deepest writer '
                        'history of the twin, 5 s of IMU samples)', read_only=True,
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
        # Topic -> its subscription on the intake node (None: not recorded).
        self._recorded = {}
        self._intake = Intake(self)
        self._error: str | None = None
        self._final_summary: dict | None = None
        # First and last receive time of a recorded message, ns (0: none yet).
        self._first_receive_ns = 0
        self._last_receive_ns = 0
        self._started_ns = time.time_ns()
        self.bag_path = Path(self.get_parameter('output').value or default_bag_path())
        self._summary_file = Path(self.get_parameter('summary_file').value or
                                  self.bag_path.with_name(self.bag_path.name + '_summary.yaml'))
        self.writer: BagWriter | None = None
        # The writer, kept after it is closed, for its retention counts.
        self._retention: BagWriter | None = None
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

    def _own(self, publisher) -> bool:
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
                self._unsubscribe(topic)
                self._create_subscription(topic, types[0], stats, publishers)

    def _skip_foreign(self, topic: str, type_name: str, foreign: list[str]) -> None:
        """Stop (or do not start) recording a global topic another twin publishes too."""
        stats = self._stats.setdefault(topic, TopicStats(type_name))
        if self._recorded.get(topic) is not None:
            self._drain_topic(topic, self._recorded[topic], stats)
            self._unsubscribe(topic)
        reason = f'published outside {self._namespace} by {", ".join(foreign)}'
        # What is sent while the topic is not recorded is not lost: count afresh if it is
        # recorded again.
        stats.sequences = PublisherSequences()
        stats.reset_counter()
        if stats.skipped != reason:
            self.get_logger().warning(f'not recording {topic}: {reason}')
            stats.skipped = reason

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
            self._stats[topic] = TopicStats(type_name, skipped=str(error))
            return
        stats = self._stats.setdefault(topic, TopicStats(type_name))
        stats.publishers, stats.skipped = len(publishers), ''
        self._create_subscription(topic, type_name, stats, publishers)

    def _create_subscription(self, topic: str, type_name: str, stats: TopicStats,
                             publishers) -> None:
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

    def _unsubscribe(self, topic: str) -> None:
        self._intake.unsubscribe(self._recorded.pop(topic))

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

    def _drain_topic(self, topic: str, subscription, stats: TopicStats) -> None:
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

    def _record(self, topic, stats, data, info, publishers) -> None:
        stats.received += 1
        owed = info['source_timestamp'] >= stats.owed_from_ns
        if owed:
            stats.count_arrival(info['source_timestamp'])
            stats.check_counter()
        received_ns = info['received_timestamp']
        if not self._first_receive_ns:
            self._first_receive_ns = received_ns
        self._last_receive_ns = received_ns
        sequence = info['publication_sequence_number']
        if sequence and owed:
            stats.sequences.add(sequence, publishers)
        if self.writer is None:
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
        for status in own:
            if status.name == self.get_fully_qualified_name():
                continue
            for value in status.values:
                if keys is None:
                    keys = self._stats_by_counter_key()
                stats = keys.get(value.key)
                if stats is not None:
                    self._on_publisher_count(status.name, stats, value, source_ns)
        return True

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

    def _on_publisher_count(self, status_name: str, stats: TopicStats, value: KeyValue,
                            source_ns: int) -> None:
        try:
            published = int(value.value)
        except ValueError:
            self.get_logger().warning(
                f'diagnostics {status_name}: {value.key} is not an integer ({value.value!r})')
            return
        stats.counter_reporters.add(status_name)
        if len(stats.counter_reporters) > 1:
            # Several nodes publish the topic: their counts cannot be compared with the one
            # received count (the sequence numbers are counted per publisher instead).
            stats.reset_counter()
            return
        if stats.counter_last is not None and published < stats.counter_last:
            stats.check_counter(final=True)
            stats.counter_restarts += 1
            stats.reset_counter()
        stats.counter_last = published
        if stats.counter_base is None:
            stats.offer_base(published, source_ns)
            return
        stats.counter_reports.append((published, source_ns))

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
                   'sequence_gaps': s.sequence_gaps,
                   'publisher_restarts': s.publisher_restarts,
                   'publisher_counter_gap': s.counter_gap,
                   'publishers': max(s.publishers, s.sequences.publishers),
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
            'deleted_files': self._retention.deleted_files if self._retention else 0,
            'deleted_messages': self._retention.deleted_messages if self._retention else 0,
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
        status.values += [KeyValue(key=f'publisher restarts {t}', value=str(s.publisher_restarts))
                          for t, s in sorted(self._stats.items()) if s.publisher_restarts]
        message = DiagnosticArray(status=[status])
        message.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(message)

    def destroy_node(self):
        """Record what is still queued, finish the bag, then destroy both nodes."""
        self.finish()
        self._intake.destroy()
        super().destroy_node()

    def finish(self) -> dict:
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
            f'{t} {v["received"]} (lost {v["lost"]})' for t, v in summary['topics'].items()))
        try:
            with open_recording_file(self._summary_file, 'w', encoding='utf-8') as stream:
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
