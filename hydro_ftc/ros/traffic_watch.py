"""Who publishes on a loop node's input topics: :class:`TrafficWatch` names the strays."""
from __future__ import annotations

import time
from typing import Any, Callable, Collection, Mapping

from ..core import topics
from . import qos
from .peers import steady_clock

UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'  # rmw's name for an endpoint whose node is not known yet


class TrafficWatch:
    """Who publishes on a node's input topics: any publisher whose node name is not one of the
    graph's for that topic (``expected``: {topic: {node names}}) is a stray, reported by name.

    The names come from the ROS graph (``get_publishers_info_by_topic``: node name and GID per
    writer; ~0.14 ms a query here): polled every ``period_s`` on the steady clock and, at most
    every 0.2 s per topic, right after an input on that topic was rejected (the writer of a
    delivered message has been discovered by then, so a one-shot publisher is caught too).
    An endpoint whose node name is not known yet is skipped (the next poll names it).
    ``strays``: {topic: set of '/ns/name'} ever seen.
    """

    RECHECK_S = 0.2

    def __init__(self, node: Any, expected: Mapping[str, Collection[str]], period_s: float = 1.0,
                 wrap: Callable | None = None) -> None:
        self.node = node
        self.expected = {t: set(names) for t, names in expected.items()}
        self.strays = {}
        self._last_poll = {}
        callback = self.poll if wrap is None else wrap('traffic', self.poll)
        self.timer = node.create_timer(period_s, callback, clock=steady_clock())

    def poll_topic(self, topic: str) -> None:
        names = self.expected.get(topic)
        if names is None:
            return
        now = time.monotonic()
        if now - self._last_poll.get(topic, -1e9) < self.RECHECK_S:
            return
        self._last_poll[topic] = now
        for info in self.node.get_publishers_info_by_topic(topic):
            if info.node_name in names or info.node_name == UNKNOWN_NODE:
                continue
            name = (info.node_namespace.rstrip('/') + '/' + info.node_name)
            known = self.strays.setdefault(topic, set())
            if name not in known:
                known.add(name)
                if (topic not in topics.PER_SAMPLE_TOPICS
                        or qos.offers_graph_lease(info.qos_profile)):
                    reach = 'its messages are not trusted'
                else:
                    reach = ('its QoS offers no finite liveliness lease, so DDS never matches it '
                             'with this graph (hydro_ftc.ros.qos) and none of its messages '
                             'reaches this node')
                self.node.get_logger().warning(
                    f'{name} publishes {topic}, which only {"/".join(sorted(names))} of this '
                    f'graph should: {reach}; the run is reported as contaminated')

    def poll(self) -> None:
        for topic in self.expected:
            self.poll_topic(topic)

    def only_expected(self, topic: str) -> bool:
        """True if every publisher of ``topic`` visible now is one of the graph's."""
        names = self.expected.get(topic, set())
        return all(i.node_name in names for i in self.node.get_publishers_info_by_topic(topic))

    def as_dict(self) -> dict[str, list[str]]:
        return {t: sorted(n) for t, n in sorted(self.strays.items()) if n}

    def as_text(self) -> str:
        return '; '.join(f'{t}: {", ".join(n)}' for t, n in self.as_dict().items())

