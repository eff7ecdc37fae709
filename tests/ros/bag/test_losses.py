"""The logger's loss accounting, without ROS: publisher sequence streams and counter reports."""

import pytest

from vibsep_ros.bag.losses import MAX_UNCOUNTED_ARRIVALS, PublisherSequences, TopicStats

POSE = 'geometry_msgs/msg/PoseStamped'


@pytest.mark.parametrize('order', ['alternating', 'in runs of 7'])
def test_publisher_sequences_count_no_gap_for_interleaved_publishers(order):
    """Two publishers, numbered 1.. and 500.., interleaved without loss: no gap at all."""
    first, second = list(range(1, 101)), list(range(500, 600))
    if order == 'alternating':
        merged = [s for pair in zip(first, second, strict=True) for s in pair]
    else:
        runs = [chunk for i in range(0, 100, 7) for chunk in (first[i:i + 7], second[i:i + 7])]
        merged = [s for run in runs for s in run]
    sequences = PublisherSequences()
    for sequence in merged:
        sequences.add(sequence, publishers=2)
    assert (sequences.gaps, sequences.publishers) == (0, 2)


@pytest.mark.parametrize('dropped', [[5], [5, 6, 7], [50, 51, 90]])
def test_publisher_sequences_count_each_dropped_message(dropped):
    first = [s for s in range(1, 101) if s not in dropped]
    second = list(range(1000, 1100))
    sequences = PublisherSequences()
    for pair in zip(first, second, strict=False):
        for sequence in pair:
            sequences.add(sequence, publishers=2)
    assert sequences.gaps == len(dropped)


def test_publisher_sequences_jump_after_a_first_stray_message_not_counted_later_ones_are():
    """One early message (477) before the stream proper (494 ...), as a reader sharing a
    process with matched readers gets: no gap; a later skip of 3 numbers: 3."""
    sequences = PublisherSequences()
    for sequence in [477, *range(494, 600), *range(603, 700)]:
        sequences.add(sequence, publishers=1)
    assert (sequences.gaps, sequences.publishers) == (3, 1)


def test_publisher_sequences_messages_of_publishers_gone_meanwhile_are_no_gap():
    """Three publishers; two stop, and their last messages are taken once the graph says one
    publisher is left (the twin's nodes stop before its logger): no gap, no restart."""
    sequences = PublisherSequences()
    for sequence in range(1, 51):
        for offset in (0, 100, 1000):
            sequences.add(offset + sequence, publishers=3)
    for sequence in (51, 151, 1051, 52, 152, 53):
        sequences.add(sequence, publishers=1)
    assert (sequences.gaps, sequences.restarts) == (0, 0)


@pytest.mark.parametrize('dropped', [[], [7], [6, 11]])
def test_counter_counts_messages_taken_before_the_base_report_was(dropped):
    """Messages sent at 1 .. 12 ns, all taken before the base report (4 sent before 5 ns) is
    seen, then a report of 12 sent before 12.5 ns: exactly the dropped ones are lost."""
    stats = TopicStats(POSE)
    for source_ns in range(1, 13):
        if source_ns not in dropped:
            stats.count_arrival(source_ns)
    stats.offer_base(4, 5)
    stats.count_arrival(13)  # a later message confirms the report below
    stats.counter_reports.append((12, 12.5))
    stats.check_counter()
    assert stats.counter_gap == len(dropped)


def test_counter_base_not_taken_before_the_first_message():
    stats = TopicStats(POSE)
    stats.offer_base(4, 5)  # nothing received yet: what it counts was sent before subscribing
    assert stats.counter_base is None
    stats.count_arrival(6)
    stats.offer_base(5, 6)
    assert stats.counter_base is None
    stats.offer_base(6, 7)
    assert (stats.counter_base, stats.arrivals) == ((6, 7), [])


def test_messages_sent_before_the_subscription_are_received_but_not_owed():
    """Numbers with holes before ``owed_from_ns``, then a whole stream: received, no loss; a
    later skip of 5 numbers is 5 lost."""
    stats = TopicStats(POSE, owed_from_ns=1000)
    for sequence in [*range(100, 140), 162, 193]:
        stats.add_message(source_ns=sequence, sequence=sequence, publishers=1)
    for sequence in range(400, 420):
        stats.add_message(source_ns=1000 + sequence, sequence=sequence, publishers=1)
    assert (stats.received, stats.lost, stats.arrivals[0]) == (62, 0, 1400)
    stats.add_message(source_ns=1425, sequence=425, publishers=1)
    assert (stats.sequence_gaps, stats.lost) == (5, 5)


def test_a_message_without_a_sequence_number_is_counted_for_the_counter_only():
    stats = TopicStats(POSE)
    stats.add_message(source_ns=5, sequence=0, publishers=1)
    assert (stats.received, stats.arrivals, stats.sequences.publishers) == (1, [5], 0)


def test_reports_compare_the_publishers_count_with_what_arrived():
    """Base report of 2 (sent before 2.5 ns), messages at 3 .. 10 ns less the one at 6, a report
    of 10 before 10.5 ns confirmed by the message at 11 ns: 1 lost."""
    stats = TopicStats(POSE)
    for source_ns in (1, 2):
        stats.add_message(source_ns, 0, publishers=1)
    stats.add_report('/vibsep/simulator', 2, 2.5)
    assert stats.counter_base == (2, 2.5)
    for source_ns in (3, 4, 5, 7, 8, 9, 10):
        stats.add_message(source_ns, 0, publishers=1)
    stats.add_report('/vibsep/simulator', 10, 10.5)
    assert stats.counter_gap == 0  # not confirmed yet: the message at 10 may be on its way
    stats.add_message(11, 0, publishers=1)
    assert (stats.counter_gap, stats.lost, stats.counter_base) == (1, 1, (10, 10.5))


def test_a_count_going_down_is_a_restart_and_counting_starts_again():
    stats = TopicStats(POSE)
    stats.add_message(1, 0, publishers=1)
    stats.add_report('/vibsep/simulator', 500, 2)
    stats.add_report('/vibsep/simulator', 3, 4)
    # The restarted count is the new base.
    assert (stats.counter_restarts, stats.publisher_restarts, stats.counter_base) == (1, 1, (3, 4))
    assert (stats.counter_gap, stats.lost) == (0, 0)


def test_a_second_reporter_stops_the_comparison():
    stats = TopicStats(POSE)
    stats.add_message(1, 0, publishers=2)
    stats.add_report('/vibsep/simulator', 5, 2)
    stats.add_report('/vibsep/other', 1, 3)
    assert (stats.counter_base, stats.counter_reports, stats.arrivals) == (None, [], [])
    stats.add_report('/vibsep/simulator', 7, 4)
    assert stats.counter_base is None  # two reporters: never compared again


def test_count_afresh_forgets_streams_and_counter():
    stats = TopicStats(POSE)
    for sequence in (1, 2, 3):
        stats.add_message(sequence, sequence, publishers=1)
    stats.add_report('/vibsep/simulator', 3, 3.5)
    stats.count_afresh()
    stats.add_message(100, 90, publishers=1)  # a jump while not recorded: no gap
    assert (stats.sequence_gaps, stats.counter_base, stats.arrivals) == (0, None, [100])


def test_arrivals_without_reports_are_bounded():
    stats = TopicStats(POSE)
    for source_ns in range(MAX_UNCOUNTED_ARRIVALS + 1):
        stats.count_arrival(source_ns)
    assert stats.arrivals == []
