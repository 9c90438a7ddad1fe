"""In-process delivery between the nodes one process hosts, as rclcpp's intra-process
communication does it (``use_intra_process_comms``): a publication goes straight to the
handlers of the subscriptions of the same process, and to DDS only when a subscriber outside
them is matched. Pure (no ROS); the wiring is :mod:`hydro_ftc.ros.loop_node`.

* :class:`IntraProcessBus` - one per host process: the local subscriptions of each topic and
  one delivery queue. A publication is queued for every local subscription of its topic and
  delivered in publish order, each handler run to its end before the next one starts (as an
  executor runs callbacks: no recursion, no node entered twice). The hosted nodes' callbacks
  are bracketed by :meth:`IntraProcessBus.enter` / :meth:`IntraProcessBus.leave` (their
  :class:`~hydro_ftc.ros.input_gate.InputGuard`); the outermost callback drains the queue when
  it ends. A publication outside any callback (start-up) is drained from ``schedule`` (the
  host queues :meth:`IntraProcessBus.drain` as a task of its executor, behind the events
  already waiting). After :data:`DRAIN_BATCH` deliveries a drain yields to ``schedule`` too,
  so the executor runs everything else in between (subscriptions, timers, services,
  signals).
* :class:`LocalPublisher` - a topic's publisher on the bus: the bus while no subscriber
  outside it is matched (``count()``, the topic's matched subscriptions, against the bus's
  local ones; asked again every :data:`COUNT_REFRESH` publications), and DDS (``send``) from
  the first publication that finds one on, for good: the local subscriptions then take the
  topic from their DDS subscriptions, as without the bus. (Both at once, the local DDS
  subscriptions' copies of what the bus delivered filling their reader queues, lost a third
  of them and with them most of another process's messages on the topic: docs/notes.md
  section 4. Back from DDS to the bus could deliver a newer sample before an older copy still
  queued.) A subscriber that joins outside the process gets the topic from at most
  :data:`COUNT_REFRESH` publications after it matched.
* :class:`LocalSubscription` - a handler on the bus and its counters; ``from_dds`` is its DDS
  subscription's callback.
"""
from __future__ import annotations

from collections import deque
from typing import Any, Callable, Deque, Dict, List, Optional, Tuple

DRAIN_BATCH = 64
"""Deliveries of one drain before it yields to the executor (16 lockstep samples)."""
COUNT_REFRESH = 100
"""A :class:`LocalPublisher` on the bus asks the DDS match count again every this many
publications."""


class LocalSubscription:
    """``handler`` of a ``topic`` on the bus; its counters: ``delivered`` (by the bus),
    ``dds_handled`` (by its DDS subscription)."""

    __slots__ = ('topic', 'handler', 'delivered', 'dds_handled')

    def __init__(self, topic: str, handler: Callable[[bytes], Any]) -> None:
        self.topic, self.handler = topic, handler
        self.delivered = self.dds_handled = 0

    def from_dds(self, data: bytes) -> Any:
        """The DDS subscription's callback (other processes' messages, and the topic once its
        publisher went to DDS)."""
        self.dds_handled += 1
        return self.handler(data)

    def counts(self) -> Dict[str, int]:
        return {'delivered': self.delivered, 'from_dds': self.dds_handled}


class LocalPublisher:
    """A publisher of ``topic`` on ``bus``: :meth:`publish` delivers to the local
    subscriptions until ``count()`` (the topic's matched subscriptions) exceeds their number,
    then sends to DDS (``send``) for good. Counters: ``published``, ``sent`` (to DDS)."""

    def __init__(self, bus: 'IntraProcessBus', topic: str, count: Callable[[], int],
                 send: Callable[[Any], Any]) -> None:
        self.bus, self.topic, self.count, self.send = bus, topic, count, send
        self.published = self.sent = 0
        self.dds = False  # DDS from now on (a subscriber outside the bus was matched)
        self._until_refresh = 0  # the first publication asks

    def publish(self, data: Any, encode: Optional[Callable[[Any], bytes]] = None) -> None:
        """``data`` (bytes; else ``encode(data)`` gives the local subscriptions their bytes)
        to the local subscriptions through the bus, or to DDS (see the class docstring)."""
        self.published += 1
        if not self.dds:
            self._until_refresh -= 1
            if self._until_refresh <= 0:
                self._until_refresh = COUNT_REFRESH
                self.dds = self.count() > len(self.bus.local(self.topic))
        if self.dds:
            self.send(data)
            self.sent += 1
            return
        subs = self.bus.local(self.topic)
        if subs:
            if not isinstance(data, bytes):
                data = encode(data) if encode is not None else bytes(data)
            self.bus.deliver(subs, data)

    def counts(self) -> Dict[str, int]:
        return {'published': self.published, 'sent_to_dds': self.sent}


class IntraProcessBus:
    """The local subscriptions of one process by topic and its one delivery queue.
    ``schedule``: called when a drain yields (after ``batch`` deliveries with more queued) or
    a publication is made outside any callback; whoever calls it must see that :meth:`drain`
    is called again soon. Without one the drain runs at once, until the queue is empty."""

    def __init__(self, batch: int = DRAIN_BATCH,
                 schedule: Optional[Callable[[], Any]] = None) -> None:
        if batch < 1:
            raise ValueError(f'IntraProcessBus batch {batch}: expected at least 1')
        self.batch, self.schedule = batch, schedule
        self._subs: Dict[str, List[LocalSubscription]] = {}
        self._queue: Deque[Tuple[LocalSubscription, bytes]] = deque()
        self._draining = False
        self._scheduled = False  # a drain asked of ``schedule`` and not yet begun
        self._depth = 0  # callbacks of hosted nodes in progress (enter / leave)
        self.yields = 0
        self.publishers: List[LocalPublisher] = []

    def subscribe(self, topic: str, handler: Callable[[bytes], Any]) -> LocalSubscription:
        sub = LocalSubscription(topic, handler)
        self._subs.setdefault(topic, []).append(sub)
        return sub

    def unsubscribe(self, sub: LocalSubscription) -> None:
        subs = self._subs.get(sub.topic, [])
        if sub in subs:
            subs.remove(sub)

    def local(self, topic: str) -> List[LocalSubscription]:
        """The local subscriptions of ``topic`` (the list itself: do not change it)."""
        return self._subs.get(topic, _NONE)

    def publisher(self, topic: str, count: Callable[[], int],
                  send: Callable[[Any], Any]) -> LocalPublisher:
        pub = LocalPublisher(self, topic, count, send)
        self.publishers.append(pub)
        return pub

    def unpublish(self, pub: LocalPublisher) -> None:
        if pub in self.publishers:
            self.publishers.remove(pub)

    def enter(self) -> None:
        """A hosted node's callback begins (publications in it are only queued)."""
        self._depth += 1

    def leave(self) -> None:
        """A hosted node's callback ended; the outermost one drains what was queued."""
        self._depth -= 1
        if not self._depth and self._queue:
            self.drain()

    def deliver(self, subs: List[LocalSubscription], data: bytes) -> None:
        """``data`` queued for each of ``subs``; outside any callback and drain, drained from
        ``schedule`` (or at once without one)."""
        for sub in subs:
            self._queue.append((sub, data))
        if not self._depth and not self._draining:
            if self.schedule is not None:
                self._ask()
            else:
                self.drain()

    def _ask(self) -> None:
        if not self._scheduled and self.schedule is not None:
            self._scheduled = True
            self.schedule()

    def pending(self) -> int:
        return len(self._queue)

    def drain(self) -> None:
        """Deliver what is queued, in order, unless a drain is already running further up the
        stack; after ``batch`` deliveries with more left, ``schedule()`` and return."""
        if self._draining:
            return
        self._draining = True
        self._scheduled = False
        queue, left = self._queue, self.batch
        try:
            while queue:
                if left <= 0 and self.schedule is not None:
                    self.yields += 1
                    self._ask()
                    return
                sub, data = queue.popleft()
                sub.delivered += 1
                left -= 1
                sub.handler(data)
        finally:
            self._draining = False

    def counts(self) -> Dict[str, Dict[str, int]]:
        """Per topic: deliveries by the bus and by DDS, publications and DDS sends."""
        out: Dict[str, Dict[str, int]] = {}
        for topic, subs in self._subs.items():
            row = out.setdefault(topic, {})
            for sub in subs:
                for key, n in sub.counts().items():
                    row[key] = row.get(key, 0) + n
        for pub in self.publishers:
            row = out.setdefault(pub.topic, {})
            for key, n in pub.counts().items():
                row[key] = row.get(key, 0) + n
        return out


_NONE: List[LocalSubscription] = []
