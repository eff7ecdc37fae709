"""Messages handed to the readers of their publisher's own process in memory.

With the whole twin in one process (``twin.sh --one-process``) the simulator's streams are read
by nodes beside it: the monitor and the diagnosis take every IMU sample, the visualizer the
pose and the sifting points, the visualizer, monitor, diagnosis and drive the joint states.
Over DDS each of those messages is copied into each reader's history by the publishing thread
and then taken by the reader (rmw ``take`` with its message info). A :class:`LocalBus` belongs to
one rclpy context, the process' DDS participant: a publisher that offers a topic on it puts each
of its serialized messages into the queue of every reader of that topic in the same context, and
those readers' DDS subscriptions are destroyed, so DDS carries the topic only to readers that
are not fed in memory (the logger, which counts what DDS delivers, and every participant
outside: ``ros2 topic echo``, another process, a remote peer). Readers in other processes and
topics no node of the process offers are untouched. A reader fed in memory hears the offering
node only: another publisher of the same topic no longer reaches it (a twin has none: its
simulator alone publishes its state streams).

A reader's queue keeps its subscription's depth, as DDS's ``KEEP_LAST`` history does: a reader
that falls that far behind loses the oldest messages, as it would over DDS.
"""

from __future__ import annotations

import threading
import time
import weakref
from collections import deque
from collections.abc import Callable, Iterator
from typing import Any

from rclpy.context import Context
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription

#: One bus per context; a context that is garbage collected takes its bus with it.
_BUSES: weakref.WeakKeyDictionary[Context, LocalBus] = weakref.WeakKeyDictionary()
_BUSES_LOCK = threading.Lock()

MessageInfo = dict[str, int]


def bus_of(context: Context) -> LocalBus:
    """The bus of the nodes of ``context`` (made at the first call)."""
    with _BUSES_LOCK:
        bus = _BUSES.get(context)
        if bus is None:
            bus = _BUSES[context] = LocalBus()
        return bus


def take_from_dds(subscription: Subscription) -> Iterator[tuple[Any, MessageInfo]]:
    """Take every message queued in ``subscription``: ``(message or bytes, message info)``.

    The message info holds rmw's ``source_timestamp`` and ``received_timestamp`` (ns of wall
    time) and ``publication_sequence_number``.
    """
    take = subscription.handle.take_message
    message_type, raw = subscription.msg_type, subscription.raw
    while (taken := take(message_type, raw)) is not None:
        yield taken


class LocalReader:
    """One reader's messages of one topic: those its DDS subscription took until a node of the
    process offered the topic, then those that node puts in.

    Parameters
    ----------
    subscription : rclpy.subscription.Subscription
        The reader's DDS subscription (its resolved topic name, type, ``raw`` and depth are the
        reader's).
    destroy : callable
        Destroys ``subscription`` once the topic is fed in memory.
    """

    def __init__(self, subscription: Subscription, destroy: Callable[[Subscription], object]) -> None:
        self.topic_name: str = subscription.topic_name
        self.msg_type: Any = subscription.msg_type
        self.raw: bool = subscription.raw
        self._subscription: Subscription | None = subscription
        self._destroy = destroy
        self._depth = max(1, subscription.qos_profile.depth)
        self._queue: deque[tuple[bytes, MessageInfo]] | None = None
        # Held while the DDS subscription is swapped for the queue, and by a take meanwhile.
        self._lock = threading.Lock()

    @property
    def in_memory(self) -> bool:
        """Whether the topic comes in memory (a node of the process offered it)."""
        return self._queue is not None

    def attach(self) -> None:
        """Swap the DDS subscription for an in-memory queue, keeping what DDS had queued."""
        with self._lock:
            if self._queue is not None:
                return
            queue: deque[tuple[bytes, MessageInfo]] = deque(maxlen=self._depth)
            if self._subscription is not None:
                # Taken as bytes whatever the reader wants: take() converts them as it does
                # the local publisher's.
                take = self._subscription.handle.take_message
                while (taken := take(self.msg_type, True)) is not None:
                    queue.append(taken)
                self._destroy(self._subscription)
                self._subscription = None
            self._queue = queue

    def put(self, data: bytes, info: MessageInfo) -> None:
        """Queue one serialized message (called by the publishing thread)."""
        queue = self._queue
        if queue is not None:
            queue.append((data, info))

    def take(self) -> list[tuple[Any, MessageInfo]]:
        """Every queued message, oldest first: ``(message or bytes, message info)``."""
        with self._lock:
            if self._subscription is not None:
                return list(take_from_dds(self._subscription))
            queue = self._queue
        if queue is None:
            return []
        popleft = queue.popleft
        # What the publishing thread queues meanwhile waits for the next take.
        taken = [popleft() for _ in range(len(queue))]
        if self.raw:
            return taken
        return [(deserialize_message(data, self.msg_type), info) for data, info in taken]

    def close(self) -> None:
        """Destroy the DDS subscription if it is still there; queued messages are dropped."""
        with self._lock:
            if self._subscription is not None:
                self._destroy(self._subscription)
                self._subscription = None
            self._queue = None


class LocalTopic:
    """A publisher's side of one topic on a :class:`LocalBus`: hands each message it is given
    to the readers of the process."""

    def __init__(self, bus: LocalBus, topic: str) -> None:
        self.topic_name = topic
        self._bus = bus
        self._sequence = 0

    def deliver(self, data: bytes) -> None:
        """Queue ``data`` (a serialized message) for every reader of the topic in the process."""
        readers = self._bus.readers(self.topic_name)
        if not readers:
            return
        self._sequence += 1
        now_ns = time.time_ns()
        info = {'source_timestamp': now_ns, 'received_timestamp': now_ns,
                'publication_sequence_number': self._sequence}
        for reader in readers:
            reader.put(data, info)


class LocalBus:
    """The topics offered in memory by the nodes of one context, and their readers there."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._offered: set[str] = set()
        # Replaced, never changed in place: the publishing thread reads it without the lock.
        self._readers: dict[str, tuple[LocalReader, ...]] = {}

    def readers(self, topic: str) -> tuple[LocalReader, ...]:
        """The readers of ``topic`` fed in memory."""
        readers = self._readers.get(topic, ())
        return readers if topic in self._offered else ()

    def offer(self, topic: str) -> LocalTopic:
        """Feed ``topic`` (resolved name) in memory from now on: its readers in this context
        drop their DDS subscriptions."""
        with self._lock:
            self._offered.add(topic)
            readers = self._readers.get(topic, ())
        for reader in readers:
            reader.attach()
        return LocalTopic(self, topic)

    def subscribe(self, subscription: Subscription,
                  destroy: Callable[[Subscription], object]) -> LocalReader:
        """A reader of ``subscription``'s topic, fed in memory once the topic is offered."""
        reader = LocalReader(subscription, destroy)
        with self._lock:
            topic = reader.topic_name
            self._readers = {**self._readers, topic: (*self._readers.get(topic, ()), reader)}
            offered = topic in self._offered
        if offered:
            reader.attach()
        return reader

    def unsubscribe(self, reader: LocalReader) -> None:
        """Stop feeding ``reader`` and destroy its DDS subscription if it still has one."""
        with self._lock:
            topic = reader.topic_name
            remaining = tuple(r for r in self._readers.get(topic, ()) if r is not reader)
            readers = dict(self._readers)
            if remaining:
                readers[topic] = remaining
            else:
                readers.pop(topic, None)
            self._readers = readers
        reader.close()
