"""What a recording lost: gaps in the publishers' sequence numbers and in their own counts.

The logger (:mod:`vibsep_ros.nodes.logger`) keeps one :class:`TopicStats` per recorded topic
and counts losses two independent ways: gaps in the publication sequence numbers rmw gives
each message (:class:`PublisherSequences`, one stream per publisher heard), and the difference
between what arrived and the per-topic counts the publishers report in ``/diagnostics``
(:meth:`TopicStats.check_counter`). Pure bookkeeping on numbers and times, without ROS.
"""

import bisect
import dataclasses

# Messages of a topic kept for the comparison with its publisher's count: 500 s at 200 Hz
# without a report means the publisher stopped reporting.
MAX_UNCOUNTED_ARRIVALS = 100_000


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

    def __init__(self) -> None:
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
    counter_reporters: set[str] = dataclasses.field(default_factory=set)
    # The publisher's count and its report's source time (ns) that the counting starts from.
    counter_base: tuple[int, int] | None = None
    # Later reports (count, source ns) not yet compared with what arrived.
    counter_reports: list[tuple[int, int]] = dataclasses.field(default_factory=list)
    # Source times (ns) of the messages received since the base's report, in order.
    arrivals: list[int] = dataclasses.field(default_factory=list)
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
    # Messages received but not written (the bag failed): counted, never silently dropped.
    not_written: int = 0
    # The publisher's last announcement that it publishes the topic at a shed rate
    # (:func:`vibsep_ros.common.shedding.shed_key`), and how many reports announced it: fewer
    # messages by the publisher's choice, not lost.
    shed_note: str = ''
    shed_reports: int = 0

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
            # Reports are queued only once there is a base (TopicStats is fed so), and a reset
            # drops both.
            assert self.counter_base is not None
            published, report_ns = self.counter_reports[0]
            if not final and (not self.arrivals or self.arrivals[-1] < report_ns):
                return
            got = bisect.bisect_left(self.arrivals, report_ns)
            self.counter_gap += max(0, published - self.counter_base[0] - got)
            del self.arrivals[:got]
            self.counter_base = (published, report_ns)
            del self.counter_reports[0]

    def add_message(self, source_ns: int, sequence: int, publishers: int) -> None:
        """Account for one recorded message.

        Parameters
        ----------
        source_ns : int
            Its source timestamp, ns of wall time.
        sequence : int
            Its publication sequence number (0: the middleware gives none).
        publishers : int
            Publishers of the topic matched when it was taken.
        """
        self.received += 1
        if source_ns < self.owed_from_ns:
            return  # sent before the subscription existed: recorded, but not owed
        self.count_arrival(source_ns)
        self.check_counter()
        if sequence:
            self.sequences.add(sequence, publishers)

    def add_report(self, reporter: str, published: int, report_ns: int) -> None:
        """Take a publisher's report of the messages it has published on this topic.

        Parameters
        ----------
        reporter : str
            Who reports (a ``/diagnostics`` status name): with several, the counts are not
            compared (the sequence numbers are counted per publisher instead).
        published : int
            Messages published before the report.
        report_ns : int
            The report's source timestamp, ns of wall time.
        """
        self.counter_reporters.add(reporter)
        if len(self.counter_reporters) > 1:
            self.reset_counter()
            return
        if self.counter_last is not None and published < self.counter_last:
            self.check_counter(final=True)
            self.counter_restarts += 1
            self.reset_counter()
        self.counter_last = published
        if self.counter_base is None:
            self.offer_base(published, report_ns)
            return
        self.counter_reports.append((published, report_ns))

    def count_afresh(self) -> None:
        """Forget the streams and the count: what is sent while a topic is not recorded is not lost."""
        self.sequences = PublisherSequences()
        self.reset_counter()

    def add_shed(self, note: str) -> None:
        """Take a publisher's report that it publishes this topic at a shed rate, ``note`` saying how."""
        self.shed_note = note
        self.shed_reports += 1

    @property
    def shed_by_publisher(self) -> str:
        """What the publisher announced it shed (empty: nothing), for the summary."""
        if not self.shed_reports:
            return ''
        return f'{self.shed_note} (announced in {self.shed_reports} reports)'

    @property
    def publisher_restarts(self) -> int:
        """Restarts of a publisher seen in its sequence numbers or in its published count."""
        return max(self.sequences.restarts, self.counter_restarts)

    @property
    def lost(self) -> int:
        """Best estimate of messages lost: the larger of the two independent counts."""
        return max(self.sequence_gaps, self.counter_gap)
