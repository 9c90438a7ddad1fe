"""The bag player behind ``hydro-ftc replay --publish``: every recorded message republished
on its topic with its recorded timing.

:func:`publish_bag` publishes the serialized CDR bytes (``Publisher.publish(bytes)`` =
``publish_raw`` in rclpy >= Jazzy) with the recorded log-time spacing divided by ``rate``, with
publishers of the recorded types and the recorded offered QoS (:func:`topic_qos`: reliability,
durability; ``/hydro/fault_flag`` always transient local; the per-sample topics with the
graph's liveliness lease). The first message goes out once every topic has a subscriber (at
most ``wait_s``, default 3.5 s: Fast DDS announces a participant again every 3 s when its
first announcements were missed) and :data:`MATCH_SETTLE_S` after the last one was seen (a
writer sees a subscriber before that reader knows the writer, and a best-effort reader drops
samples of writers it does not know yet). Per-sample messages above
:data:`hydro_ftc.core.traffic.MAX_MESSAGE_BYTES` are left out and counted
(:func:`too_large_to_republish`). SIGINT, SIGTERM and SIGHUP end it, within
:data:`~hydro_ftc.ros.spin.SIGNAL_POLL_S`, as a KeyboardInterrupt raised to the caller
(rclpy runs as the host's, :func:`hydro_ftc.ros.host.rclpy_process`).

The command line (domain choice, progress lines, exit codes) is ``hydro_ftc/app/replay.py``;
what it shows while publishing is a :class:`Progress` (``hydro_ftc.app.progress.PublishProgress``).
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Protocol

from ..core.topics import FAULT_FLAG, PER_SAMPLE_TOPICS
from ..core.traffic import MAX_MESSAGE_BYTES

MATCH_SETTLE_S = 0.5
"""The first message goes out this long after the last topic's subscriber was seen (s)."""


class Progress(Protocol):
    """What :func:`publish_bag` tells its caller (``hydro_ftc.app.progress.PublishProgress``)."""

    def waiting(self, matched: int, topics: int, waited_s: float, wait_s: float) -> None:
        """Discovery: ``matched`` of ``topics`` have a subscriber after ``waited_s``."""

    def start(self, unmatched: list[str], topics: int, waited_s: float) -> None:
        """Publishing starts; ``unmatched``: the topics that have no subscriber."""

    def update(self, count: int, bag_s: float) -> None:
        """After each message: ``count`` published, ``bag_s`` of recorded time."""

    def finish(self, count: int, bag_s: float, interrupted: bool = False,
               left_out: int = 0) -> None:
        """The end: published, interrupted or not, oversize messages left out."""


def topic_qos(profiles: list[dict], topic: str) -> Any:
    """rclpy QoSProfile for republishing from the bag's offered profiles (list of dicts).

    The per-sample topics offer the graph's liveliness lease (:mod:`hydro_ftc.ros.qos`) whatever
    the bag recorded, so that a replay feeds hydro_ftc nodes as the graph did (a bag recorded
    before the lease offered the default, which the nodes never match); every other topic
    the rosbag2 default."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from ..ros.qos import with_graph_lease
    profiles = profiles or []
    reliability = ReliabilityPolicy.RELIABLE
    if profiles and all(p.get('reliability') == 'best_effort' for p in profiles):
        reliability = ReliabilityPolicy.BEST_EFFORT
    latched = topic == FAULT_FLAG or (profiles and all(
        p.get('durability') == 'transient_local' for p in profiles))
    depth = max([int(p.get('depth') or 0) for p in profiles] + [1])
    if latched:
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
    profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(depth, 1000),
                         reliability=reliability, durability=DurabilityPolicy.VOLATILE)
    if topic in PER_SAMPLE_TOPICS:
        return with_graph_lease(profile)
    return profile


def too_large_to_republish(topic: str, data: bytes) -> bool:
    """Whether ``publish_bag`` leaves a recorded message out: one on a per-sample topic of
    more than MAX_MESSAGE_BYTES serialized (a stray recorded from the wire - the recorder keeps
    what reached it, issue 14 case 5). Every hydro_ftc node rejects it as ``oversize``
    unread, but its transfer alone costs a realtime loop samples (docs/security.md)."""
    return topic in PER_SAMPLE_TOPICS and len(data) > MAX_MESSAGE_BYTES


def publish_bag(bag_dir: str | Path, progress: Progress, rate: float = 1.0,
                topics: list[str] | None = None, wait_s: float = 3.5,
                linger_s: float = 0.5) -> int:
    """Publish the bag's messages (all, or ``topics``) with their recorded timing / ``rate``;
    returns the count published.

    The first message goes out once every topic has a subscriber (at most ``wait_s``) and
    :data:`MATCH_SETTLE_S` after the last one was seen; ``progress`` is told about the wait
    and every message. ValueError for a ``rate`` that is not positive and finite; a stop
    signal raises KeyboardInterrupt through to the caller after cleaning up.
    """
    import rclpy

    from ..bag.metadata import bag_topics
    from ..bag.reader import message_class, read_messages
    from .host import rclpy_process
    from .spin import SIGNAL_POLL_S

    if not rate > 0.0 or not math.isfinite(rate):
        raise ValueError('--rate must be a positive finite number')
    meta = bag_topics(bag_dir)
    wanted = set(topics) if topics else None
    publishers: dict = {}
    nodes: list = []
    count = skipped = 0  # skipped: too_large_to_republish
    bag_s = 0.0
    finished = False
    with rclpy_process(None, nodes) as stop:
        def sleep(seconds: float) -> None:  # a stop signal (only a flag) ends it at once
            end = time.monotonic() + seconds
            while not stop and time.monotonic() < end:
                time.sleep(min(SIGNAL_POLL_S, max(0.0, end - time.monotonic())))
            if stop:
                raise KeyboardInterrupt

        def publisher(topic: str, type_name: Any) -> Any:
            pub = publishers.get(topic)
            if pub is None:
                t, profiles = meta.get(topic, (type_name, []))
                pub = publishers[topic] = nodes[0].create_publisher(
                    message_class(t or type_name), topic, topic_qos(profiles, topic))
            return pub

        def unmatched() -> list[str]:
            now = time.monotonic()
            for t, p in publishers.items():
                if t not in matched_at and p.get_subscription_count() > 0:
                    matched_at[t] = now
            return sorted(t for t in publishers if t not in matched_at)
        nodes.append(rclpy.create_node('hydro_replay'))
        try:
            for topic, (type_name, _) in meta.items():  # all first: discovery in parallel
                if wanted is None or topic in wanted:
                    publisher(topic, type_name)
            # DDS discovery runs in its own threads: let subscribers match - until every topic
            # has one, at most wait_s (a bag played to nobody is still published); say so
            t0 = next_say = time.monotonic()
            matched_at: dict[str, float] = {}
            while time.monotonic() < t0 + wait_s and unmatched():
                now = time.monotonic()
                if now >= next_say:
                    progress.waiting(len(publishers) - len(unmatched()), len(publishers),
                                     now - t0, wait_s)
                    next_say = now + 1.0
                sleep(0.02)
            # the writer sees a subscriber before that reader has matched the writer; a
            # best-effort reader drops what comes from a writer it does not know yet
            missing = unmatched()
            if matched_at:
                sleep(max(matched_at.values()) + MATCH_SETTLE_S - time.monotonic())
            progress.start(missing, len(publishers), time.monotonic() - t0)
            wall0, log0 = 0.0, None  # set at the first message
            for m in read_messages(bag_dir, topics=wanted):
                if log0 is None:
                    log0, wall0 = m.log_time_ns, time.monotonic()
                bag_s = (m.log_time_ns - log0) * 1e-9
                sleep(wall0 + bag_s / rate - time.monotonic())
                if too_large_to_republish(m.topic, m.data):
                    skipped += 1
                    continue
                publisher(m.topic, m.type_name).publish(m.data)
                count += 1
                progress.update(count, bag_s)
            sleep(linger_s)  # reliable writers: give late acknowledgements a moment
            finished = True
            return count
        finally:
            progress.finish(count, bag_s, interrupted=not finished, left_out=skipped)
