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
* :class:`LocalPublisher` - a topic's publisher on the bus: DDS (``send``) only while the
  topic's matched subscriptions (``count``) outnumber the bus's local ones; the count is asked
  again every :data:`COUNT_REFRESH` publications (a subscriber that joins outside the process
  gets data from at most that many publications after it matched).
* :class:`LocalSubscription` - a handler on the bus and the own-copy filter of its DDS
  subscription: a publication that also went to DDS comes back to every local DDS
  subscription of its topic; :meth:`LocalSubscription.from_dds` drops exactly those copies
  (bytes equal to one of the last :data:`OWN_COPIES_KEPT` publications sent, one drop per
  publication) and hands everything else (other processes' messages) to the handler. An
  identical copy from another publisher is not told apart: one copy per publication sent is
  taken as the process's own (as :class:`hydro_ftc.core.traffic.OwnCopies` does).
"""
from __future__ import annotations

from collections import deque
from typing import Any, Callable, Deque, Dict, List, Optional, Tuple

DRAIN_BATCH = 256
"""Deliveries of one drain before it yields to the executor (about 64 lockstep samples)."""
COUNT_REFRESH = 100
"""A :class:`LocalPublisher` asks the DDS match count again every this many publications."""
OWN_COPIES_KEPT = 5000
"""Publications sent to DDS a local subscription still expects back (the writers' history
depth, ``qos.SAMPLE_PUB``); an older one whose copy never came is forgotten."""


class LocalSubscription:
    """``handler`` of a ``topic`` on the bus; its counters: ``delivered`` (by the bus),
    ``dds_handled`` (DDS messages handed on: other processes'), ``own_copies`` (dropped)."""

    __slots__ = ('topic', 'handler', 'delivered', 'dds_handled', 'own_copies', '_expected',
                 '_order')

    def __init__(self, topic: str, handler: Callable[[bytes], Any]) -> None:
        self.topic, self.handler = topic, handler
        self.delivered = self.dds_handled = self.own_copies = 0
        self._expected: Dict[bytes, int] = {}
        self._order: Deque[bytes] = deque()

    def expect(self, data: bytes) -> None:
        """A publication of the topic went to DDS: its copy will come back once."""
        self._expected[data] = self._expected.get(data, 0) + 1
        self._order.append(data)
        if len(self._order) > OWN_COPIES_KEPT:
            old = self._order.popleft()
            left = self._expected.get(old, 0)
            if left > 1:
                self._expected[old] = left - 1
            elif left:
                del self._expected[old]

    def from_dds(self, data: bytes) -> Any:
        """The DDS subscription's callback: an own copy dropped, anything else handled."""
        if self._expected:
            left = self._expected.get(bytes(data), 0)
            if left:
                if left > 1:
                    self._expected[bytes(data)] = left - 1
                else:
                    del self._expected[bytes(data)]
                self.own_copies += 1
                return None
        self.dds_handled += 1
        return self.handler(data)

    def counts(self) -> Dict[str, int]:
        return {'delivered': self.delivered, 'from_dds': self.dds_handled,
                'own_copies_dropped': self.own_copies}


class LocalPublisher:
    """A publisher of ``topic`` on ``bus``: :meth:`publish` sends to DDS (``send``) while
    ``count()`` (the topic's matched subscriptions) exceeds the bus's local ones, then delivers
    to the local ones. Counters: ``published``, ``sent`` (to DDS)."""

    def __init__(self, bus: 'IntraProcessBus', topic: str, count: Callable[[], int],
                 send: Callable[[Any], Any]) -> None:
        self.bus, self.topic, self.count, self.send = bus, topic, count, send
        self.published = self.sent = 0
        self._external = False
        self._until_refresh = 0  # the first publication asks

    def external(self) -> bool:
        """Whether a subscriber outside the bus is matched (cached, see :data:`COUNT_REFRESH`)."""
        self._until_refresh -= 1
        if self._until_refresh <= 0:
            self._until_refresh = COUNT_REFRESH
            self._external = self.count() > len(self.bus.local(self.topic))
        return self._external

    def publish(self, data: Any, encode: Optional[Callable[[Any], bytes]] = None) -> None:
        """``data`` (bytes; else ``encode(data)`` gives the local subscriptions their bytes):
        first to DDS if needed (a publication made while delivering must not reach DDS before
        this one), then queued for the local subscriptions and drained."""
        self.published += 1
        subs = self.bus.local(self.topic)
        if self.external():
            if subs:
                if not isinstance(data, bytes):
                    data = encode(data) if encode is not None else bytes(data)
                for sub in subs:
                    sub.expect(data)
            self.send(data)
            self.sent += 1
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
        """Per topic: deliveries, DDS sends and dropped own copies (summaries)."""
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
