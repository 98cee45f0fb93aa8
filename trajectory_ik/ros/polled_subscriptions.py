"""Subscriptions read when their owner asks, in batches, instead of a callback per message.

An rclpy executor wakes up, takes the GIL and calls Python once per message: tens of µs each
on a 2-core machine, so a 1 kHz topic costs a few per cent of a core, taken from the 1 kHz
loop next door. A recorder wants every message but not one at a time; a view wants only the
newest. These subscriptions live on a helper node of the owner's that no executor spins (DDS
keeps their messages in the reader's queue, ``depth`` deep) and are drained from the owner's
own timer with the call rclpy's executors make (``take_message``, serialized bytes and the
RMW's receive time). The helper node takes no command-line arguments; topic names are resolved
by the owner (its namespace and remappings) before they reach it.
"""
from __future__ import annotations

import itertools
from typing import List, Optional, Tuple

import rclpy

_helpers = itertools.count()


class PolledSubscriptions:
    """The polled subscriptions of one node.

    Args:
        owner: the node whose topics these are (names are resolved as it resolves them).
    """

    def __init__(self, owner):
        self._owner = owner
        self._node = rclpy.create_node(
            f'{owner.get_name()}_polled_{next(_helpers)}', context=owner.context,
            namespace=owner.get_namespace(), use_global_arguments=False, enable_rosout=False,
            start_parameter_services=False)

    def add(self, msg_type, topic: str, qos) -> 'PolledSubscription':
        """Subscribe to ``topic`` (relative to the owner) without a callback."""
        resolved = self._owner.resolve_topic_name(topic)
        subscription = self._node.create_subscription(msg_type, resolved, _never, qos, raw=True)
        return PolledSubscription(self._node, subscription, resolved)

    def destroy(self) -> None:
        """Drop the subscriptions and the helper node."""
        self._node.destroy_node()


def _never(_data) -> None:   # the callback rclpy requires; no executor ever calls it
    raise AssertionError('a polled subscription was spun by an executor')


class PolledSubscription:
    """One topic's queue, drained on request.

    Attributes:
        topic: the fully qualified topic name.
    """

    def __init__(self, node, subscription, topic: str):
        self._node = node
        self._subscription = subscription
        self.topic = topic

    def take_all(self) -> List[Tuple[bytes, int]]:
        """Every message waiting, oldest first: (CDR bytes, receive time [ns, system clock])."""
        taken = []
        handle = self._subscription.handle
        with handle:
            while True:
                message = handle.take_message(self._subscription.msg_type, True)
                if message is None:
                    return taken
                data, info = message
                taken.append((data, info['received_timestamp']))

    def take_latest(self) -> Optional[bytes]:
        """The newest message waiting (the older ones are dropped), or None."""
        taken = self.take_all()
        return taken[-1][0] if taken else None

    def publisher_qos(self) -> list:
        """The QoS profiles the topic's publishers offer (from the graph)."""
        return [info.qos_profile for info in self._node.get_publishers_info_by_topic(self.topic)]
