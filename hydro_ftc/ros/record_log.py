"""The lockstep log copy of a 1-row record (:data:`hydro_ftc.core.topics.LOG_TOPICS`).

In lockstep a node publishes each 1-row record (state, command, detector status) twice: per
sample on the record's topic, for the loop's nodes, and as batched rows on the record's log
topic, for the recorder. Every (message, reader) pair costs a DDS delivery - on the 2-vCPU
machine a wake-up of the reader and most of a publish - so the recorder costs the loop one
delivery per :func:`log_rows` samples per record instead of one per sample (issue 15); a log
message holds :data:`LOG_MIN_ROWS` rows (or ``batch``, if larger): each cross-process publish
to the recorder cost the loop ~5 times an in-process per-sample one (docs/notes.md §4). The
recorder writes the rows back into the bag as the record's own 1-row messages
(:mod:`hydro_ftc.ros.recorder_node`); realtime keeps the per-sample topics only (there the
receive time of each sample is the timing record). The batches carry the run token of the
per-sample messages (``data_offset``), and the recorder writes each row with it. The same rule
(:func:`batch_rows`) sizes the loop nodes' other batched outputs, plant truth and controller
status: in lockstep their one reader is the recorder too.
"""
from __future__ import annotations

from typing import Iterable, Optional, Sequence

from rclpy.node import Node
from rclpy.publisher import Publisher
from std_msgs.msg import Float64MultiArray

from ..core import topics
from . import qos
from .messages import BatchPacker

LOG_MIN_ROWS = 100
"""Rows of a lockstep batched message (at least; ``batch`` if larger, :func:`batch_rows`): 100
rows of the largest record (plant truth, 23 fields) are ~18 KB, under a third of
:data:`hydro_ftc.core.traffic.MAX_MESSAGE_BYTES`."""


def log_rows(batch: int) -> int:
    """Rows per log message for the graph parameter ``batch``."""
    return max(int(batch), LOG_MIN_ROWS)


def batch_rows(mode: str, batch: int) -> int:
    """Rows per message of a loop node's batched outputs (``/hydro/plant_truth``,
    ``/hydro/controller_status``, the logs) for the graph parameter ``batch``: in lockstep
    :func:`log_rows` (their one reader in the run is the recorder, in another process; nothing
    in the loop waits for them), in realtime ``batch`` (an observer sees the rows as they
    happen). Not ``/clock``: the recorder dates the messages that carry no time of their own
    (the fault flag, ...) by the latest ``/clock``, so it stays every ``batch`` samples."""
    return log_rows(batch) if mode == 'lockstep' else int(batch)


class RecordLog:
    """Rows of ``record`` collected into batched messages of :func:`log_rows` rows on its log
    topic."""

    def __init__(self, node: Node, record: topics.RecordType, batch: int, token: int = 0
                 ) -> None:
        self.topic = topics.LOG_TOPIC_OF[record.topic]
        self.publisher = node.create_publisher(Float64MultiArray, self.topic, qos.SAMPLE_PUB)
        self.packer = BatchPacker(record.fields, log_rows(batch), token)

    def set_token(self, token: int) -> None:
        """The run token (``data_offset``) of the batches from now on, as on the record's own
        topic (:func:`hydro_ftc.core.traffic.run_token`)."""
        self.packer.set_token(token)

    def add(self, values: Sequence[float]) -> None:
        """Append the row of one sample; publish the batch when full."""
        msg = self.packer.add(*values)
        if msg is not None:
            self.publisher.publish(msg)

    def flush(self) -> None:
        """Publish the rows waiting (end of run, stop)."""
        msg = self.packer.flush()
        if msg is not None:
            self.publisher.publish(msg)


def flush_batches(batches: Iterable[tuple[BatchPacker, Publisher]],
                  log: Optional[RecordLog]) -> list[Publisher]:
    """Publish the rows waiting in each ``(packer, publisher)`` batch and in the record's
    ``log`` (end of run, or a stop by a signal: nothing a node collected is lost); the
    publishers used, for the caller to wait until each one's messages are acknowledged
    (:class:`hydro_ftc.ros.host.Hosted`)."""
    used = []
    for packer, publisher in batches:
        msg = packer.flush()
        if msg is not None:
            publisher.publish(msg)
        used.append(publisher)
    if log is not None:
        log.flush()
        used.append(log.publisher)
    return used
