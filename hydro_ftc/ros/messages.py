"""Pack/unpack the labelled ``std_msgs/Float64MultiArray`` of :mod:`hydro_ftc.topics`.

Two layouts, both self-describing, one implementation (:func:`parse_layout`, :func:`rows`):

* **1-row** (per-sample topics: state, command, detector_status): ``layout.dim[0].label`` =
  the comma-separated field names, ``size`` = ``stride`` = F (the number of fields),
  ``data_offset`` = 0, ``data`` = the F values.
* **batched** (:data:`hydro_ftc.topics.BATCHED_TOPICS`: plant_truth, controller_status):
  ``dim[0]`` = label ``sample``, ``size`` = rows in this message, ``stride`` = rows*F;
  ``dim[1]`` = label the comma-separated field names, ``size`` = ``stride`` = F;
  ``data_offset`` = 0, ``data`` row-major (row i = sample ``data[i*F]``). Every row still
  carries its own ``sample`` and ``t_s``, so a gap is visible in a bag as in a 1-row topic.

A :class:`Packer` owns one message object whose layout is built once and whose ``data`` array is
overwritten in place for every sample, so the per-sample path allocates nothing on the Python
side (rclpy still converts the message to its C form in ``publish``). A :class:`BatchPacker`
collects rows and hands out a message every ``batch`` rows (:meth:`BatchPacker.flush` gives
the final partial batch). A :class:`RawCodec` encodes/decodes the 1-row layout as serialized
CDR bytes for ``publish(bytes)`` / ``create_subscription(..., raw=True)`` (see its docstring).

Also the end-of-run signal: :data:`RUN_STATUS` (``std_msgs/String``, JSON text, latched).
"""
import json
import struct
from array import array

from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

RUN_STATUS = '/hydro/run_status'
"""Run state published by the plant (std_msgs/String with a JSON object, transient local).

``{"state": "waiting"|"running"|"done"|"aborted", "sample": k, "n_samples": n, "t_s": t,
"mode": ...}``; ``done`` also carries ``last_sample`` (n - 1) and the plant's run summary.
Controller and detector exit on ``done``/``aborted`` once they have processed ``last_sample``
(or after a short grace period); the launcher stops when the plant has exited.
"""

BATCH_LABEL = 'sample'
"""``dim[0].label`` of the batched layout (its rows are samples)."""


def layout_label(fields):
    """The field-name label (``dim[0]`` of the 1-row layout, ``dim[1]`` of the batched one)."""
    return ','.join(fields)


class LayoutError(ValueError):
    """A received Float64MultiArray does not have the expected labelled layout."""


def _split(label):
    return tuple(s.strip() for s in label.split(',')) if label else ()


def parse_layout(msg, fields=None):
    """``(fields, n_rows)`` of a 1-row or batched labelled message.

    ``fields`` given: the label must name exactly these fields (else :class:`LayoutError`);
    a message without any ``dim`` is then read as one row of ``fields``. Raises
    :class:`LayoutError` when sizes, strides and the data length disagree.
    """
    dims = msg.layout.dim
    n_data = len(msg.data)
    if len(dims) == 2 and dims[0].label == BATCH_LABEL:
        got, row_dim = _split(dims[1].label), dims[1]
        n_rows = dims[0].size
        nf = len(got)
        ok = (row_dim.size == nf and row_dim.stride == nf and dims[0].stride == n_rows * nf
              and n_data == n_rows * nf)
    elif len(dims) == 1:
        got, n_rows = _split(dims[0].label), 1
        nf = len(got)
        ok = dims[0].size == nf and n_data == nf
    elif not dims and fields is not None:
        got, n_rows, nf = tuple(fields), 1, len(fields)
        ok = n_data == nf
    else:
        raise LayoutError(f'unknown layout: {len(dims)} dims '
                          f'{[d.label for d in dims]}, {n_data} values')
    label = layout_label(got)
    if fields is not None and tuple(fields) != got:
        raise LayoutError(f'layout {label!r} does not match {layout_label(fields)!r}')
    if not ok or nf == 0:
        raise LayoutError(f'layout {label!r}: sizes/strides do not match {n_data} values')
    return got, n_rows


def rows(msg, fields=None):
    """``(fields, [row tuple, ...])`` of a 1-row or batched message (see :func:`parse_layout`)."""
    got, n_rows = parse_layout(msg, fields)
    data = msg.data
    nf = len(got)
    if n_rows == 1:
        return got, [tuple(data)]
    return got, [tuple(data[i * nf:(i + 1) * nf]) for i in range(n_rows)]


def check_layout(msg, fields):
    """Raise :class:`LayoutError` unless ``msg`` has a labelled layout of ``fields``."""
    parse_layout(msg, fields)


def unpack(msg, fields=None):
    """The values of the message's last row as a dict ``{field: value}``.

    Fields from its label by default (either layout); with ``fields``, the label must match.
    """
    got, rs = rows(msg, fields)
    return dict(zip(got, rs[-1]))


def unpack_rows(msg, fields=None):
    """Every row of the message as a list of dicts ``{field: value}``, in order."""
    got, rs = rows(msg, fields)
    return [dict(zip(got, r)) for r in rs]


class Packer:
    """One reusable 1-row labelled Float64MultiArray for a field tuple.

    >>> p = Packer(('sample', 't_s', 'u_v'))
    >>> m = p.pack(3, 0.003, 1.5)
    >>> list(m.data), m.layout.dim[0].label, m.layout.dim[0].size
    ([3.0, 0.003, 1.5], 'sample,t_s,u_v', 3)
    """

    def __init__(self, fields):
        self.fields = tuple(fields)
        self.n = len(self.fields)
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=layout_label(self.fields), size=self.n,
                                              stride=self.n)]
        msg.layout.data_offset = 0
        msg.data = array('d', [0.0] * self.n)
        self.msg = msg
        self._data = msg.data  # the array object itself: written in place

    def pack(self, *values):
        """Write ``values`` (one per field, in order) into the message and return it."""
        if len(values) != self.n:
            raise ValueError(f'expected {self.n} values ({layout_label(self.fields)}), '
                             f'got {len(values)}')
        data = self._data
        for i, v in enumerate(values):
            data[i] = v
        return self.msg


def batch_msg(fields, data):
    """A batched-layout message of ``fields`` holding ``data`` (flat, row-major)."""
    nf = len(fields)
    n_rows, rem = divmod(len(data), nf)
    if rem or not n_rows:
        raise ValueError(f'{len(data)} values are not whole rows of {nf} fields')
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=BATCH_LABEL, size=n_rows, stride=n_rows * nf),
                      MultiArrayDimension(label=layout_label(fields), size=nf, stride=nf)]
    msg.layout.data_offset = 0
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

    def __init__(self, fields, batch):
        self.fields = tuple(fields)
        self.n = len(self.fields)
        self.batch = int(batch)
        if self.batch < 1:
            raise ValueError(f'batch must be >= 1, not {batch}')
        self.msg = batch_msg(self.fields, [0.0] * (self.batch * self.n))  # full batches
        self._data = self.msg.data
        self.rows = 0  # rows waiting in the current batch

    def add(self, *values):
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

    def flush(self):
        """The partial batch as a message of its own (None if no row is waiting)."""
        if not self.rows:
            return None
        msg = batch_msg(self.fields, self._data[:self.rows * self.n])
        self.rows = 0
        return msg


class RawCodec:
    """1-row layout as serialized CDR bytes, for the per-sample hot path.

    The CDR (XCDR1, little endian) of a Float64MultiArray is the 4-byte encapsulation header,
    the layout (dims, offset), the ``data`` length and then the doubles; for a fixed labelled
    1-row layout everything up to the doubles is constant. :attr:`prefix` is those bytes, built
    here field by field with **zero** alignment padding (``serialize_message`` leaves its
    padding bytes uninitialised - seen as ``00 62 62 37`` after a label - which made the bytes
    of two identical runs differ and a byte-wise prefix check fail at random).
    :meth:`encode` appends the packed doubles. :meth:`decode` compares only the meaningful
    bytes (:attr:`segments`, padding excluded: another writer may fill it with anything) and
    unpacks the doubles; bytes of any other form (a foreign publisher with a different layout,
    big-endian CDR, ...) fall back to full deserialization and :func:`parse_layout` (raises
    :class:`LayoutError` if they are not this layout; :attr:`fallbacks` counts them).
    """

    HEADER = b'\x00\x01\x00\x00'  # CDR_LE, options 0

    def __init__(self, fields):
        self.fields = tuple(fields)
        self.n = len(self.fields)
        body = bytearray()
        segments = []

        def put(raw):
            start = len(body)
            body.extend(raw)
            if segments and segments[-1][1] == start:
                segments[-1] = (segments[-1][0], len(body))
            else:
                segments.append((start, len(body)))

        def align(n):
            body.extend(b'\x00' * (-len(body) % n))

        label = layout_label(self.fields).encode()
        put(struct.pack('<I', 1))                                  # dim: sequence length 1
        put(struct.pack('<I', len(label) + 1) + label + b'\x00')   # dim[0].label
        align(4)
        put(struct.pack('<II', self.n, self.n))                    # dim[0].size, stride
        put(struct.pack('<I', 0))                                  # data_offset
        put(struct.pack('<I', self.n))                             # data: sequence length
        align(8)                                                   # doubles align to 8
        h = len(self.HEADER)
        self.prefix = self.HEADER + bytes(body)
        self.segments = [(0, h)] + [(a + h, b + h) for a, b in segments]
        self.size = len(self.prefix) + 8 * self.n
        self._struct = struct.Struct('<%dd' % self.n)
        self.fallbacks = 0  # messages decoded the slow way

    def encode(self, *values):
        """Serialized CDR bytes of the 1-row message holding ``values``."""
        return self.prefix + self._struct.pack(*values)

    def decode(self, data):
        """The values (tuple) of serialized bytes of a 1-row message of these fields."""
        if len(data) == self.size:
            prefix = self.prefix
            for a, b in self.segments:
                if data[a:b] != prefix[a:b]:
                    break
            else:
                return self._struct.unpack_from(data, len(prefix))
        from rclpy.serialization import deserialize_message
        self.fallbacks += 1
        msg = deserialize_message(bytes(data), Float64MultiArray)
        _, rs = rows(msg, self.fields)
        if len(rs) != 1:
            raise LayoutError(f'{len(rs)} rows where one sample was expected')
        return rs[0]


def run_status_msg(state, **fields):
    """A ``std_msgs/String`` holding the run-status JSON."""
    return String(data=json.dumps({'state': state, **fields}, sort_keys=True))


def parse_run_status(msg):
    """The dict of a run-status message (``{'state': 'invalid'}`` if it is not JSON)."""
    try:
        out = json.loads(msg.data)
    except ValueError:
        return {'state': 'invalid', 'text': msg.data}
    return out if isinstance(out, dict) else {'state': 'invalid', 'text': msg.data}
