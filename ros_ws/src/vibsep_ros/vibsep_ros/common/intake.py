"""Subscriptions taken in batches: one timer wake-up for many messages.

rclpy wakes its executor once per message, and at the twin's ~1000 (soon ~3000) messages a
second those wake-ups cost more than the work. An :class:`Intake` keeps its subscriptions on a
second node that no executor spins; the owning node drains the queues from a timer, so the
messages wait in the subscription queue (``depth`` messages) until then. Taking a message
keeps rmw's message info (receive time, publication sequence number), which rclpy's
``EventsExecutor`` does not pass to callbacks in Jazzy.

A subscription :meth:`Intake.subscribe_in_memory` makes is fed in memory by a node of its own
process that offers the topic on the process' :class:`~vibsep_ros.common.local_bus.LocalBus`
(the simulator of a whole twin in one process), over DDS otherwise.
"""

from collections.abc import Iterator
from typing import Any

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription

from vibsep_ros.common.local_bus import LocalReader, MessageInfo, bus_of, take_from_dds


def _never_called(_message: object) -> None:
    """Callback of the intake subscriptions, whose node no executor spins."""


class Intake:
    """Subscriptions of ``owner`` that are drained by it, not by an executor.

    Parameters
    ----------
    owner : rclpy.node.Node
        The node whose timer drains the queues; the intake node takes its name with
        ``_intake`` appended, its namespace and its context.
    """

    def __init__(self, owner: Node) -> None:
        # No global arguments: a command-line node-name remap would give both the same name.
        self.node = Node(f'{owner.get_name()}_intake', namespace=owner.get_namespace(),
                         context=owner.context, use_global_arguments=False,
                         start_parameter_services=False, enable_rosout=False)
        self._bus = bus_of(self.node.context)
        self._local_readers: list[LocalReader] = []

    def subscribe(self, msg_type: type, topic: str, qos: QoSProfile, *, raw: bool = False) -> Subscription:
        """A subscription whose messages wait in its queue until :func:`drain`."""
        # No event handlers: they are waitables, which would need an executor.
        return self.node.create_subscription(
            msg_type, topic, _never_called, qos, raw=raw,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))

    def subscribe_in_memory(self, msg_type: type, topic: str, qos: QoSProfile, *,
                            raw: bool = False) -> LocalReader:
        """As :meth:`subscribe`, fed in memory once a node of this process offers the topic."""
        reader = self._bus.subscribe(self.subscribe(msg_type, topic, qos, raw=raw),
                                     self.node.destroy_subscription)
        self._local_readers.append(reader)
        return reader

    def unsubscribe(self, subscription: Subscription | LocalReader) -> None:
        """Destroy one subscription (what is still queued is dropped)."""
        if isinstance(subscription, LocalReader):
            self._local_readers.remove(subscription)
            self._bus.unsubscribe(subscription)
        else:
            self.node.destroy_subscription(subscription)

    def destroy(self) -> None:
        """Destroy every subscription and the intake node."""
        for reader in self._local_readers:
            self._bus.unsubscribe(reader)
        self._local_readers.clear()
        self.node.destroy_node()


def drain(subscription: Subscription | LocalReader) -> Iterator[tuple[Any, MessageInfo]]:
    """Take every queued message: ``(message or serialized bytes, message info)`` each.

    The message info holds ``source_timestamp`` and ``received_timestamp`` (ns of wall time)
    and ``publication_sequence_number``: rmw's, or the local publisher's.
    """
    if isinstance(subscription, LocalReader):
        return iter(subscription.take())
    return take_from_dds(subscription)
