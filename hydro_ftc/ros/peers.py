"""Questions a loop node asks the ROS graph about its peers: who subscribes or publishes a topic
(by node name *and* DDS match count, so a monitor started early cannot stand in for the
detector), whether ``/plant`` announces a run, whether another node has this node's name; and
the one wait for a node's last samples to be acknowledged."""
from __future__ import annotations

import time
from typing import Any, Collection, Sequence

from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration

from ..core import topics


def steady_clock() -> Clock:
    """A monotonic clock for wall-time timers (independent of use_sim_time)."""
    return Clock(clock_type=ClockType.STEADY_TIME)


ACK_WAIT_S = 2.0
"""The longest a node waits, in all, for its last samples to be acknowledged before it exits
(s). The supervisor's early-exit grace (``app.supervisor.EARLY_EXIT_GRACE_S``, 3 s) must
outlast the plant's wait: a controller that ended on the plant's 'done' is not "exited before
the end" while the plant still waits."""


def wait_all_acked(publishers: Sequence[Any], total_s: float = ACK_WAIT_S) -> bool:
    """``wait_for_all_acked`` on each of ``publishers`` within one deadline of ``total_s`` (each
    gets what is left, at least a 1 ms check). True if every one was acknowledged."""
    deadline = time.monotonic() + total_s
    acked = True
    for pub in publishers:
        left = max(1e-3, deadline - time.monotonic())
        acked = bool(pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))) and acked
    return acked


def missing_subscribers(node: Any, publisher: Any, topic: str, required: Collection[str]
                        ) -> list[str]:
    """Names in ``required`` not yet subscribed to ``topic`` (or ['<matching>']):
    :func:`missing_observers` of one output."""
    return missing_observers(node, [(publisher, topic)], required)


def missing_observers(node: Any, outputs: Sequence[tuple[Any, str]],
                      required: Collection[str]) -> list[str]:
    """Names in ``required`` subscribed to none of ``outputs`` (``[(publisher, topic), ...]``,
    e.g. a record topic and its lockstep log copy, :data:`hydro_ftc.core.topics.LOG_TOPICS`:
    an observer may take either), or ['<matching>'] while fewer DDS matches than names."""
    names: set[str] = set()
    for _, topic in outputs:
        names |= {i.node_name for i in node.get_subscriptions_info_by_topic(topic)}
    either = ' or '.join(topic for _, topic in outputs)
    missing = [f'{n} on {either}' for n in required if n not in names]
    if not missing and sum(p.get_subscription_count() for p, _ in outputs) < len(required):
        missing = [f'DDS match on {either}']
    return missing


def missing_publishers(node: Any, subscription: Any, topic: str, required: Collection[str]
                       ) -> list[str]:
    """Names in ``required`` not yet publishing ``topic`` (or ['<matching>'])."""
    names = {i.node_name for i in node.get_publishers_info_by_topic(topic)}
    missing = [f'{n} publishing {topic}' for n in required if n not in names]
    if not missing and subscription.get_publisher_count() < len(required):
        missing = [f'DDS match on {topic}']
    return missing


def announced_by_plant(node: Any, run_id: str) -> bool:
    """Whether the graph's ``/plant`` announces run ``run_id`` by name: it has a publisher on
    :data:`hydro_ftc.core.topics.RUN_ID_TOPIC_PREFIX` + ``run_id`` (the ROS graph names the
    node of every endpoint; a message names nobody)."""
    if not (0 < len(run_id) <= 64 and all(c in '0123456789abcdef' for c in run_id)):
        return False
    try:
        infos = node.get_publishers_info_by_topic(topics.RUN_ID_TOPIC_PREFIX + run_id)
    except Exception:  # noqa: BLE001 - an unusable name vouches for nothing
        return False
    return any(i.node_name == 'plant' for i in infos)


def duplicate_nodes(node: Any) -> int:
    """Other nodes with this node's name on the domain (two graphs on one ROS_DOMAIN_ID)."""
    me, ns = node.get_name(), node.get_namespace()
    same = [n for n, s in node.get_node_names_and_namespaces() if n == me and s == ns]
    return max(0, len(same) - 1)
