"""Intra-process delivery for the nodes of one executor: what rclcpp's intra-process manager does,
for rclpy, which has none.

A message a node publishes as serialized bytes, from the spinning thread, to a topic whose every
reader is a subscription of this executor's nodes, is handed to those subscriptions in memory:
no DDS write, no take. Every other publish goes through DDS as before, and so do the readers of
other processes, the messages of outside publishers, services, ``/parameter_events`` and
``/rosout`` (rcl publishes those itself).

The rule, per publish: the publisher's matched-reader count (DDS's, which counts local and
outside readers, and which local (un)matching updates synchronously) must equal the number of
local subscriptions routed to it. Equal: memory. Not equal (an outside reader, or a local
subscription created or destroyed since the routes were built): DDS, and if the count changed
since the routes were built the executor is asked to rebuild them. A publish thus takes
exactly one path, so nothing is delivered twice, and a reader the routes do not know still
gets every message.

Delivery: :meth:`IntraProcessRouter.deliver` is one pass over what was queued before it, to the
subscriptions in the executor's order, after the messages DDS brought in; the executor calls it
again while callbacks keep publishing, a bounded number of times (``LeanExecutor.intra_passes``
and ``intra_budget``), so a publish from inside a callback cannot starve timers and services.
KEEP_LAST readers keep at most ``depth`` messages, as DDS would.
"""
from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import HistoryPolicy
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription

#: Topics rcl publishes itself, or rclpy as message objects: they stay on DDS.
DDS_ONLY_TOPICS = frozenset({'/rosout', '/parameter_events'})

#: (queue, callback, message type, raw, with_info) of one routed subscription.
_Route = tuple[deque, Callable[..., None], Any, bool, bool]
#: (handle, (topic, type), routed local publishers or -1) of one subscription of the executor.
_WaitEntry = tuple[Any, tuple[str, Any], int]


class IntraProcessRouter:
    """The routes of one executor's publishers to its own subscriptions (module docstring)."""

    def __init__(self, on_stale: Callable[[], None]) -> None:
        self._on_stale = on_stale
        self._routes: list[_Route] = []
        self._patched: list[Publisher] = []
        self.pending = False
        self.delivered = 0
        #: Publishes of routed publishers that went through DDS / stayed in memory.
        self.dds_publications = 0
        self.memory_publications = 0
        self._thread: int | None = None
        # Per (topic, type) with routes: the local publishers; and the topics DDS has ever
        # carried to a local reader (kept across re-routing, see subscriptions_to_wait).
        self._local_publishers: dict[tuple[str, Any], int] = {}
        self._dds_topics: set[tuple[str, Any]] = set()
        #: A topic has just been added to those DDS carries: the wait set must be redone.
        self.waits_changed = True

    def spinning_in(self, thread: int) -> None:
        """Memory delivery only for publishes of ``thread`` (the one that drains)."""
        self._thread = thread

    def route(self, nodes: Iterable[Node], subscriptions: Iterable[Subscription],
              drains: dict[int, tuple[Any, ...]]) -> None:
        """Route every bytes publisher of ``nodes`` to the ``subscriptions`` of its topic and
        type (``drains``: the executor's per-subscription callback entries, by handle
        pointer). Messages queued for a subscription that is still there are kept."""
        old = {r[1]: r[0] for r in self._routes}  # by callback, held until rerouted
        self.unroute()
        by_topic: dict[tuple[str, Any], list[_Route]] = {}
        local: dict[tuple[str, Any], int] = {}
        for s in subscriptions:
            entry = drains.get(s.handle.pointer)
            if entry is None or s.topic_name in DDS_ONLY_TOPICS:
                continue
            _take, callback, msg_type, raw, with_info = entry
            qos = s.qos_profile
            depth = qos.depth if qos.history == HistoryPolicy.KEEP_LAST and qos.depth > 0 \
                else None
            queue: deque = old.get(callback, deque())
            route = (deque(queue, maxlen=depth), callback, msg_type, raw, with_info)
            by_topic.setdefault((s.topic_name, msg_type), []).append(route)
            self._routes.append(route)
        for node in nodes:
            for pub in node.publishers:
                if pub.topic_name in DDS_ONLY_TOPICS:
                    continue
                key = (pub.topic_name, pub.msg_type)
                routes = by_topic.get(key, [])
                local[key] = local.get(key, 0) + 1
                # an instance attribute, ahead of the class's method (unroute pops it)
                pub.__dict__['publish'] = self._publisher(pub, key, [r[0] for r in routes])
                self._patched.append(pub)
        self._local_publishers = local
        self.pending = any(r[0] for r in self._routes)

    def unroute(self) -> None:
        """Give every publisher its own ``publish`` back."""
        for pub in self._patched:
            pub.__dict__.pop('publish', None)
        self._patched = []
        self._routes = []
        self._local_publishers = {}
        self.pending = False

    def wait_entries(self, subscriptions: Iterable[Subscription]) -> list[_WaitEntry]:
        """Per subscription (as routed now): its handle, its (topic, type) and how many local
        publishers are routed to it (-1: not routed, always waited on); see
        :meth:`subscriptions_to_wait`."""
        entries = []
        for s in subscriptions:
            key = (s.topic_name, s.msg_type)
            entries.append((s.handle, key, self._local_publishers.get(key, -1)))
        return entries

    def subscriptions_to_wait(self, entries: list[_WaitEntry]) -> Iterator[Any]:
        """The handles the executor's DDS wait set must hold: those DDS can bring anything,
        a subscription having ever matched a publisher that is not one of the routed local
        ones (another process's, one created since the routes were built), or on a topic a
        routed publisher has ever published on through DDS (an outside reader of its topic, a
        message object, another thread, a reader the routes did not know yet). What
        everything else gets comes through memory, and leaving it out of the wait set saves
        a few microseconds of DDS per entity and poll. "Ever": what DDS queued for a reader
        must still be taken after its publisher left."""
        dds = self._dds_topics
        for handle, key, local in entries:
            if local < 0 or key in dds:
                yield handle
                continue
            try:
                matched = handle.get_publisher_count()
            except InvalidHandle:  # destroyed, still held by the executor until it rebuilds
                yield handle
                continue
            if matched != local:
                dds.add(key)
                self.waits_changed = True
                yield handle

    def _publisher(self, pub: Publisher, key: tuple[str, Any],
                   queues: list[deque]) -> Callable[[Any], None]:
        handle = pub.handle
        dds = Publisher.publish.__get__(pub)
        local = len(queues)
        matched = handle.get_subscription_count()  # when routed: local + outside readers

        def publish(msg: Any) -> None:
            if type(msg) is not bytes or threading.get_ident() != self._thread:
                self._through_dds(key)
                dds(msg)
                return
            count = handle.get_subscription_count()
            if count != local:
                if count != matched:
                    self._on_stale()  # readers came or went since the routes were built
                self._through_dds(key)
                dds(msg)
                return
            self.memory_publications += 1
            for q in queues:
                q.append(msg)
            if queues:
                self.pending = True
        return publish

    def _through_dds(self, key: tuple[str, Any]) -> None:
        self.dds_publications += 1
        if key not in self._dds_topics:
            self._dds_topics.add(key)
            self.waits_changed = True

    def deliver(self) -> None:
        """One pass: every message queued before it, in subscription order."""
        if not self.pending:
            return
        self.pending = False
        routes = self._routes
        try:
            for (queue, callback, msg_type, raw, with_info), n in zip(
                    routes, [len(r[0]) for r in routes], strict=True):
                for _ in range(n):
                    data = queue.popleft()
                    msg = data if raw else deserialize_message(data, msg_type)
                    if with_info:
                        now = time.time_ns()
                        callback(msg, {'source_timestamp': now, 'received_timestamp': now,
                                       'publication_sequence_number': None,
                                       'reception_sequence_number': None})
                    else:
                        callback(msg)
                    self.delivered += 1
        finally:  # a callback that raised leaves the rest queued, for the next pass
            self.pending = self.pending or any(r[0] for r in routes)
