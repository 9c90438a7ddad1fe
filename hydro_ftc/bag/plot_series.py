"""Named per-sample series for Foxglove and PlotJuggler (no ROS import).

The graph's per-sample topics are ``std_msgs/Float64MultiArray`` (two of them batched, 10 rows
per message): both tools show them as ``data[0..n]`` and cannot plot a batch at all. This
module gives every record type of :mod:`hydro_ftc.core.topics` a second, plottable form: one
``sensor_msgs/JointState`` per sample on ``/hydro/plot/<record>`` (common_interfaces, no own
interface package), with

* ``header.stamp`` = the sample time t_k (simulated seconds; tools that plot against the
  header stamp get simulated time), ``header.frame_id`` = '',
* ``name`` = the record's field names (the one schema, ``sample`` and ``t_s`` included),
* ``position`` = the row's values; ``velocity`` and ``effort`` empty.

PlotJuggler's JointState parser names each series ``<topic>/<field>/position``
(:meth:`PlotSeries.plotjuggler_path`); Foxglove addresses it ``<topic>.position[<i>]``
(:meth:`PlotSeries.foxglove_path`) - the shipped layouts (:mod:`hydro_ftc.analysis.layouts`)
give each such series its name. ``hydro-ftc bag export BAG --format mcap`` writes these topics
into a copy of a bag; the optional live node ``plot_bridge`` publishes them from a running
graph. The existing topics keep their types.
"""
from __future__ import annotations

import struct
from typing import Callable, Dict, Sequence

import numpy as np

from ..core.topics import RECORDS, RecordType
from . import cdr

PLOT_PREFIX = '/hydro/plot'
JOINT_STATE = 'sensor_msgs/msg/JointState'
_HEADER_LE = b'\x00\x01\x00\x00'   # CDR little endian encapsulation


def _string(out: bytearray, s: str) -> None:
    _align(out, 4)
    raw = s.encode('utf-8') + b'\x00'
    out.extend(struct.pack('<I', len(raw)))
    out.extend(raw)


def _align(out: bytearray, n: int) -> None:
    out.extend(b'\x00' * (-(len(out) - 4) % n))


class PlotSeries:
    """The JointState form of one record type: ``topic``, ``fields``, :meth:`encode`."""

    def __init__(self, record: RecordType) -> None:
        self.record = record
        self.topic = f'{PLOT_PREFIX}/{record.name}'
        self.fields = record.fields
        # constant part after the stamp: frame_id '', name[], position length (+ padding)
        body = bytearray(_HEADER_LE + b'\x00' * 8)
        _string(body, '')
        _align(body, 4)
        body.extend(struct.pack('<I', len(self.fields)))
        for name in self.fields:
            _string(body, name)
        _align(body, 4)
        body.extend(struct.pack('<I', len(self.fields)))
        _align(body, 8)
        self._prefix = bytes(body[12:])       # after encapsulation + stamp
        tail = bytearray(body)
        tail.extend(b'\x00' * (8 * len(self.fields)))
        start = len(tail)
        _align(tail, 4)
        tail.extend(struct.pack('<II', 0, 0))  # velocity[], effort[]: empty
        self._suffix = bytes(tail[start:])

    def encode(self, t_s: float, values: Sequence[float] | np.ndarray) -> bytes:
        """CDR bytes of the JointState of one row (``values`` in :attr:`fields` order)."""
        sec = int(np.floor(t_s))
        nsec = min(int(round((t_s - sec) * 1e9)), 999_999_999)
        return b''.join((_HEADER_LE, struct.pack('<iI', sec, nsec), self._prefix,
                         np.ascontiguousarray(values, dtype='<f8').tobytes(), self._suffix))

    def encode_rows(self, rows: np.ndarray) -> list:
        """One message per row of a 2-D array (field order; ``t_s`` is column 1)."""
        rows = np.ascontiguousarray(rows, dtype='<f8').reshape(-1, len(self.fields))
        return [self.encode(float(r[1]), r) for r in rows]

    def index(self, field: str) -> int:
        """Position of ``field`` in ``name`` / ``position`` (KeyError naming the fields)."""
        return self.record.index(field)

    def foxglove_path(self, field: str) -> str:
        """Foxglove message path of a field: ``/hydro/plot/state.position[5]``."""
        return f'{self.topic}.position[{self.index(field)}]'

    def plotjuggler_path(self, field: str) -> str:
        """PlotJuggler series name of a field: ``/hydro/plot/state/p1_pa/position``."""
        self.index(field)
        return f'{self.topic}/{field}/position'


PLOT_SERIES: Dict[str, PlotSeries] = {r.topic: PlotSeries(r) for r in RECORDS}
"""source topic -> its plottable series."""
SERIES_BY_RECORD: Dict[str, PlotSeries] = {s.record.name: s for s in PLOT_SERIES.values()}
"""record name ('state', 'plant_truth', ...) -> its plottable series."""


def decode_joint_state(data: bytes) -> tuple[float, list[str], np.ndarray]:
    """``(stamp_s, names, positions)`` of JointState CDR bytes (for tests and tools)."""
    pos = 4

    def u32() -> int:
        nonlocal pos
        pos += -(pos - 4) % 4
        v = struct.unpack_from('<I', data, pos)[0]
        pos += 4
        return v

    def string() -> str:
        nonlocal pos
        n = u32()
        s = data[pos:pos + n - 1].decode('utf-8')
        pos += n
        return s

    sec, nsec = struct.unpack_from('<iI', data, pos)
    pos += 8
    string()
    names = [string() for _ in range(u32())]
    n = u32()
    pos += -(pos - 4) % 8
    values = np.frombuffer(data, '<f8', n, pos).copy()
    return sec + nsec * 1e-9, names, values


class Bridge:
    """The per-topic republishing rule, pure (``publish(topic, bytes)`` is injected)."""

    def __init__(self, publish: Callable[[str, bytes], None], every: int = 1) -> None:
        self.publish = publish
        self.every = max(1, int(every))
        self.received = {t: 0 for t in PLOT_SERIES}
        self.published = {s.topic: 0 for s in PLOT_SERIES.values()}
        self.rejected = 0

    def on_message(self, topic: str, data: bytes) -> None:
        """A serialized message of a per-sample topic: publish its (every N-th) rows."""
        series = PLOT_SERIES[topic]
        self.received[topic] += 1
        try:
            fields, rows = cdr.decode_rows(bytes(data))
        except (cdr.CdrError, ValueError):
            self.rejected += 1
            return
        if tuple(fields) != series.fields:
            self.rejected += 1
            return
        if self.every > 1:
            rows = rows[(rows[:, 0].astype('int64') % self.every) == 0]
        for msg in series.encode_rows(rows):
            self.publish(series.topic, msg)
            self.published[series.topic] += 1
