"""Pack/unpack the labelled ``std_msgs/Float64MultiArray`` of :mod:`hydro_ftc.core.topics`
in its two self-describing layouts, 1-row and batched (docs/architecture.md, "Topics"; one
reader of both, shared with the ROS-free bag reader: :func:`hydro_ftc.bag.cdr.parse_layout`,
:func:`~hydro_ftc.bag.cdr.rows`, :func:`~hydro_ftc.bag.cdr.unpack`).
``data_offset`` carries the run token (:func:`hydro_ftc.core.traffic.run_token`; 0 = none),
never an offset. :func:`row_msg` builds a 1-row message (tests, tools), a
:class:`BatchPacker` hands out a message every ``batch`` rows; the hot path publishes
:class:`~hydro_ftc.bag.cdr.RawCodec` bytes. Also the run status (``std_msgs/String``, its JSON
in :mod:`hydro_ftc.core.topics`): :func:`run_status_msg`.
"""
from array import array
from typing import Any, Sequence

from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

from ..bag.cdr import (BATCH_LABEL, LayoutError, RawCodec, parse_layout,  # noqa: F401
                       rows, unpack)
from ..core import topics


def layout_label(fields: Sequence[str]) -> str:
    """The field-name label (``dim[0]`` of the 1-row layout, ``dim[1]`` of the batched one)."""
    return ','.join(fields)


def row_msg(fields: Sequence[str], values: Sequence[float], token: int = 0
            ) -> Float64MultiArray:
    """A 1-row-layout message of ``fields`` holding ``values`` (tests, tools; the nodes' hot path
    publishes :class:`RawCodec` bytes instead).

    >>> m = row_msg(('sample', 't_s', 'u_v'), (3, 0.003, 1.5))
    >>> list(m.data), m.layout.dim[0].label, m.layout.dim[0].size
    ([3.0, 0.003, 1.5], 'sample,t_s,u_v', 3)
    """
    fields = tuple(fields)
    if len(values) != len(fields):
        raise ValueError(f'expected {len(fields)} values ({layout_label(fields)}), '
                         f'got {len(values)}')
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=layout_label(fields), size=len(fields),
                                          stride=len(fields))]
    msg.layout.data_offset = int(token)
    msg.data = array('d', values)
    return msg


def batch_msg(fields: Sequence[str], data: Sequence[float], token: int = 0
              ) -> Float64MultiArray:
    """A batched-layout message of ``fields`` holding ``data`` (flat, row-major) and the run
    ``token``."""
    nf = len(fields)
    n_rows, rem = divmod(len(data), nf)
    if rem or not n_rows:
        raise ValueError(f'{len(data)} values are not whole rows of {nf} fields')
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=BATCH_LABEL, size=n_rows, stride=n_rows * nf),
                      MultiArrayDimension(label=layout_label(fields), size=nf, stride=nf)]
    msg.layout.data_offset = int(token)
    msg.data = array('d', data)
    return msg


class BatchPacker:
    """Rows of a field tuple collected into batched-layout messages of ``batch`` rows.

    >>> b = BatchPacker(('sample', 't_s', 'x'), 2)
    >>> b.add(0, 0.0, 1.0) is None
    True
    >>> m = b.add(1, 0.001, 2.0)
    >>> [d.label for d in m.layout.dim], m.layout.dim[0].size, list(m.data)
    (['sample', 'sample,t_s,x'], 2, [0.0, 0.0, 1.0, 1.0, 0.001, 2.0])
    >>> b.add(2, 0.002, 3.0) is None, b.flush().layout.dim[0].size, b.flush()
    (True, 1, None)
    """

    def __init__(self, fields: Sequence[str], batch: int, token: int = 0) -> None:
        self.fields = tuple(fields)
        self.n = len(self.fields)
        self.batch = int(batch)
        if self.batch < 1:
            raise ValueError(f'batch must be >= 1, not {batch}')
        self.token = int(token)
        self.msg = batch_msg(self.fields, [0.0] * (self.batch * self.n), self.token)  # full
        self._data = self.msg.data
        self.rows = 0  # rows waiting in the current batch

    def add(self, *values: float) -> Float64MultiArray | None:
        """Append a row; returns the full batch's message (reused), else None."""
        if len(values) != self.n:
            raise ValueError(f'expected {self.n} values ({layout_label(self.fields)}), '
                             f'got {len(values)}')
        i = self.rows * self.n
        self._data[i:i + self.n] = array('d', values)
        self.rows += 1
        if self.rows < self.batch:
            return None
        self.rows = 0
        return self.msg

    def flush(self) -> Float64MultiArray | None:
        """The partial batch as a message of its own (None if no row is waiting)."""
        if not self.rows:
            return None
        msg = batch_msg(self.fields, self._data[:self.rows * self.n], self.token)
        self.rows = 0
        return msg

    def set_token(self, token: int) -> None:
        """The run token of the messages from now on."""
        self.token = int(token)
        self.msg.layout.data_offset = self.token


def run_status_msg(state: str, **fields: Any) -> String:
    """A ``std_msgs/String`` holding the run-status JSON (:func:`hydro_ftc.core.topics.
    run_status_json`)."""
    return String(data=topics.run_status_json(state, **fields))

