"""Pure-Python CDR for the message types of the project's bags (no ROS import).

Plain CDR (XCDR1, what rmw_fastrtps writes for these types): a 4-byte encapsulation header
(``00 01`` = little endian, ``00 00`` = big endian, then 2 option bytes), then the fields in
order, each primitive aligned to its own size (max 8) *relative to the end of the header*;
strings are ``uint32`` length (including the terminating NUL), the bytes, NUL; sequences are a
``uint32`` count followed by the elements. Padding bytes are never read (rclpy leaves them
uninitialised), encoders write zeros. Bytes after the last field (rmw pads messages to 4) are
ignored.

Types: ``std_msgs/msg/Float64MultiArray`` (both labelled layouts of :mod:`hydro_ftc.core.topics`),
``std_msgs/msg/Bool``, ``std_msgs/msg/Float64``, ``std_msgs/msg/String``,
``rosgraph_msgs/msg/Clock``, ``diagnostic_msgs/msg/DiagnosticArray``, and for a driver's bag read
through a mapping file (:mod:`hydro_ftc.core.mapping`) ``sensor_msgs/msg/JointState`` and
``sensor_msgs/msg/FluidPressure``. Every decoding problem
(short buffer, unknown encapsulation, bad string, a count larger than the data, a layout that
does not fit) raises :class:`CdrError` (a ValueError) - nothing else.

Decoded objects mimic the rclpy ones where the analysis reads them (``msg.layout.dim[i].label``,
``msg.data``), so layout code works on either. The doubles of a Float64MultiArray are one
``numpy.frombuffer`` (no per-value Python object).

:class:`RawCodec` is the per-sample hot path of the nodes (the 1-row layout as constant CDR
prefix + packed doubles); :func:`decode_rows_bulk` applies the same prefix check to many
messages at once with numpy (the bag analysis).

Choice (measured, ``benchmarks/bench_analysis.py --decode-only``, /hydro/state message, shared
2-vCPU VM): this decoder 6.2 us/msg one by one, 0.97 us/msg through :func:`decode_rows_bulk`;
rclpy ``deserialize_message`` 8.0 us; ``mcap_ros2.decoder`` (mcap-ros2-support 0.6, built from
the schema text) 8.1 us. Chosen: this module - no dependency beyond numpy, the doubles as one
``numpy.frombuffer``, a bulk path, and one error class for corrupted bytes.
"""
from __future__ import annotations

import struct
from typing import Any, List, NamedTuple, Optional, Sequence, Tuple

import numpy as np

HEADER_LE = b'\x00\x01\x00\x00'
HEADER_BE = b'\x00\x00\x00\x00'
BATCH_LABEL = 'sample'
"""``dim[0].label`` of the batched layout (see :mod:`hydro_ftc.core.topics`)."""

FLOAT64_MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'
BOOL = 'std_msgs/msg/Bool'
FLOAT64 = 'std_msgs/msg/Float64'
STRING = 'std_msgs/msg/String'
CLOCK = 'rosgraph_msgs/msg/Clock'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
JOINT_STATE = 'sensor_msgs/msg/JointState'
FLUID_PRESSURE = 'sensor_msgs/msg/FluidPressure'


class CdrError(ValueError):
    """Bytes that are not a valid CDR message of the expected type."""


class LayoutError(CdrError):
    """A Float64MultiArray that does not have the expected labelled layout."""


class ForeignRunToken(CdrError):
    """A valid message of the labelled layout whose run token (``layout.data_offset``, see
    :func:`parse_layout`) is not the one expected: a message of another run (an old bag played
    back, a second graph, a buggy node). ``token`` is the token it carried, ``values`` its
    values."""

    def __init__(self, token: int, expected: int, values: tuple) -> None:
        super().__init__(f'run token {token:#010x}, not this run\'s {expected:#010x} (a message '
                         'of another run or of a publisher that is not of this graph)')
        self.token = token
        self.values = values


# --- decoded message objects (duck-typed like rclpy's) ------------------------------------

class Dim(NamedTuple):
    label: str
    size: int
    stride: int


class Layout(NamedTuple):
    dim: Tuple[Dim, ...]
    data_offset: int


class MultiArray(NamedTuple):
    """A decoded std_msgs/Float64MultiArray; ``data`` is a read-only float64 array."""

    layout: Layout
    data: np.ndarray


class Time(NamedTuple):
    sec: int
    nanosec: int

    @property
    def ns(self) -> int:
        return self.sec * 1_000_000_000 + self.nanosec


class KeyValue(NamedTuple):
    key: str
    value: str


class DiagnosticStatus(NamedTuple):
    level: int
    name: str
    message: str
    hardware_id: str
    values: Tuple[KeyValue, ...]


class JointState(NamedTuple):
    """sensor_msgs/JointState: header, then per joint its name, position, velocity, effort
    (each array may be empty: the driver does not publish it)."""

    stamp: 'Time'
    frame_id: str
    name: Tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


class FluidPressure(NamedTuple):
    """sensor_msgs/FluidPressure: header, fluid_pressure (Pa), variance (Pa^2; 0 = unknown)."""

    stamp: 'Time'
    frame_id: str
    fluid_pressure: float
    variance: float


class DiagnosticArray(NamedTuple):
    stamp: Time
    frame_id: str
    status: Tuple[DiagnosticStatus, ...]


# --- reading ------------------------------------------------------------------------------

_U32 = {'<': struct.Struct('<I'), '>': struct.Struct('>I')}
_I32 = {'<': struct.Struct('<i'), '>': struct.Struct('>i')}
_F64 = {'<': struct.Struct('<d'), '>': struct.Struct('>d')}
_DOUBLE = struct.Struct('<d')
_SEC_NSEC = {'<': struct.Struct('<iI'), '>': struct.Struct('>iI')}
_SIZE_STRIDE = {'<': struct.Struct('<II'), '>': struct.Struct('>II')}


def _endian(data: bytes) -> str:
    if len(data) < 4:
        raise CdrError(f'{len(data)} bytes: shorter than the CDR header')
    if data[0] != 0 or data[1] not in (0, 1):
        raise CdrError(f'unsupported encapsulation {bytes(data[:2]).hex()} '
                       '(only plain CDR, little or big endian)')
    return '<' if data[1] == 1 else '>'


class _Buf:
    """A cursor over the bytes after the header (offsets relative to the header's end)."""

    __slots__ = ('data', 'pos', 'end', 'e')

    def __init__(self, data: bytes) -> None:
        self.data = memoryview(data).cast('B') if not isinstance(data, bytes) else data
        self.e = _endian(data)
        self.pos = 4
        self.end = len(data)

    def align(self, n: int) -> None:
        self.pos += -(self.pos - 4) % n

    def need(self, n: int, what: str) -> None:
        if n < 0 or self.pos + n > self.end:
            raise CdrError(f'truncated: {what} needs {n} bytes at offset {self.pos - 4}, '
                           f'{self.end - self.pos} left')

    def u32(self, what: str = 'uint32') -> int:
        self.align(4)
        self.need(4, what)
        v = _U32[self.e].unpack_from(self.data, self.pos)[0]
        self.pos += 4
        return v

    def u8(self, what: str = 'byte') -> int:
        self.need(1, what)
        v = self.data[self.pos]
        self.pos += 1
        return v

    def f64(self, what: str = 'float64') -> float:
        self.align(8)
        self.need(8, what)
        v = _F64[self.e].unpack_from(self.data, self.pos)[0]
        self.pos += 8
        return v

    def time(self) -> Time:
        self.align(4)
        self.need(8, 'time')
        sec, nsec = _SEC_NSEC[self.e].unpack_from(self.data, self.pos)
        self.pos += 8
        return Time(sec, nsec)

    def string(self, what: str = 'string') -> str:
        n = self.u32(what + ' length')
        if n == 0:
            return ''
        self.need(n, what)
        raw = bytes(self.data[self.pos:self.pos + n])
        self.pos += n
        if raw[-1] != 0:
            raise CdrError(f'{what}: not NUL-terminated')
        try:
            return raw[:-1].decode('utf-8')
        except UnicodeDecodeError as exc:
            raise CdrError(f'{what}: not UTF-8 ({exc})') from None

    def count(self, min_element_size: int, what: str) -> int:
        n = self.u32(what + ' count')
        if n * min_element_size > self.end - self.pos:
            raise CdrError(f'{what}: count {n} exceeds the {self.end - self.pos} bytes left')
        return n


def decode_float64_multi_array(data: bytes) -> MultiArray:
    """std_msgs/Float64MultiArray from CDR bytes (``data`` a float64 numpy array)."""
    b = _Buf(data)
    dims = []
    for i in range(b.count(12, 'layout.dim')):
        label = b.string(f'dim[{i}].label')
        b.align(4)
        b.need(8, f'dim[{i}] size/stride')
        size, stride = _SIZE_STRIDE[b.e].unpack_from(b.data, b.pos)
        b.pos += 8
        dims.append(Dim(label, size, stride))
    offset = b.u32('data_offset')
    n = b.count(8, 'data')
    if n:
        b.align(8)
        b.need(8 * n, 'data')
    values = np.frombuffer(b.data, dtype=b.e + 'f8', count=n, offset=b.pos) if n \
        else np.zeros(0)
    if b.e == '>':
        values = values.astype(np.float64)
    return MultiArray(Layout(tuple(dims), offset), values)


def decode_bool(data: bytes) -> bool:
    b = _Buf(data)
    v = b.u8('bool')
    if v > 1:
        raise CdrError(f'bool byte {v} is neither 0 nor 1')
    return bool(v)


def decode_float64(data: bytes) -> float:
    return _Buf(data).f64()


def decode_string(data: bytes) -> str:
    return _Buf(data).string('data')


def decode_clock(data: bytes) -> Time:
    return _Buf(data).time()


def decode_diagnostic_array(data: bytes) -> DiagnosticArray:
    b = _Buf(data)
    stamp = b.time()
    frame = b.string('header.frame_id')
    status = []
    for i in range(b.count(17, 'status')):
        level = b.u8(f'status[{i}].level')
        name = b.string(f'status[{i}].name')
        message = b.string(f'status[{i}].message')
        hw = b.string(f'status[{i}].hardware_id')
        values = tuple(KeyValue(b.string('key'), b.string('value'))
                       for _ in range(b.count(8, f'status[{i}].values')))
        status.append(DiagnosticStatus(level, name, message, hw, values))
    return DiagnosticArray(stamp, frame, tuple(status))


def _doubles(b: _Buf, what: str) -> np.ndarray:
    n = b.count(8, what)
    if not n:
        return np.zeros(0)
    b.align(8)
    b.need(8 * n, what)
    values = np.frombuffer(b.data, dtype=b.e + 'f8', count=n, offset=b.pos).astype(np.float64)
    b.pos += 8 * n
    return values


def decode_joint_state(data: bytes) -> JointState:
    """sensor_msgs/JointState from CDR bytes."""
    b = _Buf(data)
    stamp = b.time()
    frame = b.string('header.frame_id')
    names = tuple(b.string(f'name[{i}]') for i in range(b.count(4, 'name')))
    return JointState(stamp, frame, names, _doubles(b, 'position'), _doubles(b, 'velocity'),
                      _doubles(b, 'effort'))


def decode_fluid_pressure(data: bytes) -> FluidPressure:
    """sensor_msgs/FluidPressure from CDR bytes."""
    b = _Buf(data)
    stamp = b.time()
    frame = b.string('header.frame_id')
    return FluidPressure(stamp, frame, b.f64('fluid_pressure'), b.f64('variance'))


DECODERS = {FLOAT64_MULTI_ARRAY: decode_float64_multi_array, BOOL: decode_bool,
            FLOAT64: decode_float64, STRING: decode_string, CLOCK: decode_clock,
            DIAGNOSTIC_ARRAY: decode_diagnostic_array, JOINT_STATE: decode_joint_state,
            FLUID_PRESSURE: decode_fluid_pressure}
"""Full type name -> decoder."""


def full_type_name(type_name: str) -> str:
    """``pkg/msg/Type`` of ``pkg/Type`` or ``pkg/msg/Type``."""
    parts = type_name.split('/')
    return f'{parts[0]}/msg/{parts[-1]}' if len(parts) == 2 else type_name


def decode(type_name: str, data: bytes) -> object:
    """Decode ``data`` as ``type_name`` (CdrError if the type is not supported)."""
    try:
        fn = DECODERS[full_type_name(type_name)]
    except KeyError:
        raise CdrError(f'no CDR decoder for {type_name!r}') from None
    return fn(data)


# --- writing (little endian, zero padding) ------------------------------------------------

class _Out:
    def __init__(self) -> None:
        self.b = bytearray(HEADER_LE)

    def align(self, n: int) -> None:
        self.b.extend(b'\x00' * (-(len(self.b) - 4) % n))

    def u32(self, v: int) -> None:
        self.align(4)
        self.b.extend(struct.pack('<I', v))

    def string(self, s: str) -> None:
        raw = s.encode('utf-8') + b'\x00'
        self.u32(len(raw))
        self.b.extend(raw)

    def bytes(self) -> bytes:
        return bytes(self.b)


def encode_float64_multi_array(values: object, dims: Sequence[Tuple[str, int, int]] = (),
                               data_offset: int = 0) -> bytes:
    """CDR bytes of a Float64MultiArray; ``dims`` = [(label, size, stride), ...]."""
    o = _Out()
    o.u32(len(dims))
    for label, size, stride in dims:
        o.string(label)
        o.u32(size)
        o.u32(stride)
    o.u32(data_offset)
    values = np.ascontiguousarray(values, dtype='<f8').ravel()
    o.u32(len(values))
    if len(values):
        o.align(8)
        o.b.extend(values.tobytes())
    return o.bytes()


def layout_dims(fields: Sequence[str], n_rows: Optional[int] = None) -> List[Tuple[str, int, int]]:
    """``dims`` of the labelled layout: 1-row (``n_rows`` None) or batched of ``n_rows``."""
    nf = len(fields)
    label = ','.join(fields)
    if n_rows is None:
        return [(label, nf, nf)]
    return [(BATCH_LABEL, n_rows, n_rows * nf), (label, nf, nf)]


def encode_rows(fields: Sequence[str], rows: object, batched: Optional[bool] = None,
                token: int = 0) -> bytes:
    """CDR bytes of labelled rows (2-D, one row per sample); batched if several rows;
    ``token``: the run token (``data_offset``)."""
    arr = np.asarray(rows, dtype=float).reshape(-1, len(fields))
    batched = len(arr) != 1 if batched is None else batched
    return encode_float64_multi_array(arr, layout_dims(fields, len(arr) if batched else None),
                                      data_offset=token)


def _put_header(o: _Out, stamp_ns: int, frame_id: str) -> None:
    o.align(4)
    o.b.extend(struct.pack('<iI', stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000))
    o.string(frame_id)


def _put_doubles(o: _Out, values: Sequence[float]) -> None:
    arr = np.ascontiguousarray(values, dtype='<f8').ravel()
    o.u32(len(arr))
    if len(arr):
        o.align(8)
        o.b.extend(arr.tobytes())


def encode_joint_state(stamp_ns: int, names: Sequence[str], position: Sequence[float] = (),
                       velocity: Sequence[float] = (), effort: Sequence[float] = (),
                       frame_id: str = '') -> bytes:
    """CDR bytes of a sensor_msgs/JointState (header stamp ``stamp_ns``)."""
    o = _Out()
    _put_header(o, stamp_ns, frame_id)
    o.u32(len(names))
    for n in names:
        o.string(n)
    for arr in (position, velocity, effort):
        _put_doubles(o, arr)
    return o.bytes()


def encode_fluid_pressure(stamp_ns: int, pressure_pa: float, variance: float = 0.0,
                          frame_id: str = '') -> bytes:
    """CDR bytes of a sensor_msgs/FluidPressure (header stamp ``stamp_ns``)."""
    o = _Out()
    _put_header(o, stamp_ns, frame_id)
    o.align(8)
    o.b.extend(struct.pack('<dd', pressure_pa, variance))
    return o.bytes()


def encode_bool(value: bool) -> bytes:
    return HEADER_LE + (b'\x01' if value else b'\x00')


def encode_float64(value: float) -> bytes:
    return HEADER_LE + struct.pack('<d', value)


def encode_float64_many(values: object) -> List[bytes]:
    """:func:`encode_float64` of each value (1-D), with one numpy copy instead of a Python float
    per value (the recorder's ``/hydro/residual`` from the detector status log)."""
    blob = np.ascontiguousarray(values, dtype='<f8').ravel().tobytes()
    return [HEADER_LE + blob[i:i + 8] for i in range(0, len(blob), 8)]


def encode_string(text: str) -> bytes:
    o = _Out()
    o.string(text)
    return o.bytes()


def encode_clock(sec: int, nanosec: int) -> bytes:
    return HEADER_LE + struct.pack('<iI', sec, nanosec)


def encode_diagnostic_array(stamp: Tuple[int, int], frame_id: str, status: Sequence) -> bytes:
    """``status`` = [(level, name, message, hardware_id, [(key, value), ...]), ...]."""
    o = _Out()
    o.b.extend(struct.pack('<iI', *stamp))
    o.string(frame_id)
    o.u32(len(status))
    for level, name, message, hw, values in status:
        o.b.append(level)
        o.string(name)
        o.string(message)
        o.string(hw)
        o.u32(len(values))
        for k, v in values:
            o.string(k)
            o.string(v)
    return o.bytes()


# --- the labelled layouts -----------------------------------------------------------------

def _split(label: str) -> Tuple[str, ...]:
    return tuple(s.strip() for s in label.split(',')) if label else ()


def parse_layout(msg: MultiArray, fields: Optional[Sequence[str]] = None
                 ) -> Tuple[Tuple[str, ...], int]:
    """``(fields, n_rows)`` of a 1-row or batched labelled message (LayoutError otherwise).

    Same rules as :func:`hydro_ftc.ros.messages.parse_layout`: with ``fields`` the label must
    name exactly these; a message without any ``dim`` is then one row of ``fields``.
    ``layout.data_offset`` is the run token (:func:`hydro_ftc.core.traffic.run_token`; 0 = none:
    offline tools, bags recorded before it existed), any value is accepted here - the data
    always start at ``data[0]``; whether the token is the expected one is the receiver's
    check (:class:`RawCodec`, :func:`hydro_ftc.core.traffic.check_token`).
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
    label = ','.join(got)
    if fields is not None and tuple(fields) != got:
        raise LayoutError(f'layout {label!r} does not match {",".join(fields)!r}')
    if not ok or nf == 0:
        raise LayoutError(f'layout {label!r}: sizes/strides/offset do not match '
                          f'{n_data} values')
    return got, n_rows


def decode_rows(data: bytes, fields: Optional[Sequence[str]] = None
                ) -> Tuple[Tuple[str, ...], np.ndarray]:
    """``(fields, rows)`` of a labelled Float64MultiArray in CDR (rows: (n, F) array)."""
    msg = decode_float64_multi_array(data)
    got, n_rows = parse_layout(msg, fields)
    return got, msg.data.reshape(n_rows, len(got))


def rows(msg: Any, fields: Sequence[str] | None = None) -> tuple[tuple[str, ...], list[tuple]]:
    """``(fields, [row tuple, ...])`` of a 1-row or batched message (see :func:`parse_layout`; a
    decoded :class:`MultiArray` or an rclpy message)."""
    got, n_rows = parse_layout(msg, fields)
    data = msg.data
    nf = len(got)
    if n_rows == 1:
        return got, [tuple(data)]
    return got, [tuple(data[i * nf:(i + 1) * nf]) for i in range(n_rows)]


def unpack(msg: Any, fields: Sequence[str] | None = None) -> dict[str, float]:
    """The values of the message's last row as a dict ``{field: value}``.

    Fields from its label by default (either layout); with ``fields``, the label must match.
    """
    got, rs = rows(msg, fields)
    return dict(zip(got, rs[-1]))


def _prefix(fields: Sequence[str], n_rows: Optional[int] = None, token: int = 0
            ) -> Tuple[bytes, List[Tuple[int, int]], int]:
    """(prefix bytes, meaningful segments, position of the 4 token bytes) of the layout up to
    the first double (``token``: the run token in ``data_offset``)."""
    body = bytearray()
    segments: List[Tuple[int, int]] = []

    def put(raw: bytes) -> None:
        start = len(body)
        body.extend(raw)
        if segments and segments[-1][1] == start:
            segments[-1] = (segments[-1][0], len(body))
        else:
            segments.append((start, len(body)))

    def align(n: int) -> None:
        body.extend(b'\x00' * (-len(body) % n))

    dims = layout_dims(fields, n_rows)
    put(struct.pack('<I', len(dims)))
    for label, size, stride in dims:
        raw = label.encode()
        align(4)
        put(struct.pack('<I', len(raw) + 1) + raw + b'\x00')
        align(4)
        put(struct.pack('<II', size, stride))
    align(4)
    token_at = len(body)
    put(struct.pack('<I', token))                              # data_offset: the run token
    put(struct.pack('<I', len(fields) * (n_rows or 1)))        # data: sequence length
    align(8)                                                   # doubles align to 8
    h = len(HEADER_LE)
    return (HEADER_LE + bytes(body), [(0, h)] + [(a + h, b + h) for a, b in segments],
            token_at + h)


def _without(segments: List[Tuple[int, int]], a: int, b: int) -> List[Tuple[int, int]]:
    """``segments`` with the bytes [a, b) left out."""
    out = []
    for s, e in segments:
        if e <= a or s >= b:
            out.append((s, e))
            continue
        if s < a:
            out.append((s, a))
        if e > b:
            out.append((b, e))
    return out


def decode_rows_bulk(payloads: List[bytes], fields: Sequence[str], n_rows: Optional[int] = None,
                     tokens: bool = False) -> Tuple[np.ndarray, ...]:
    """Values of many messages of one fixed layout at once.

    Returns ``(values, ok)``: ``values`` (len(payloads), rows*F) float64 (garbage where not
    ok), ``ok`` a bool mask of the messages that have exactly the layout's size and
    meaningful prefix bytes (any run token); the others need :func:`decode_rows`. With
    ``tokens``: ``(values, ok, tokens)``, the run token of each message (uint32; 0 where not
    ok).
    """
    prefix, segments, token_at = _prefix(fields, n_rows)
    segments = _without(segments, token_at, token_at + 4)
    nv = len(fields) * (n_rows or 1)
    size = len(prefix) + 8 * nv
    n = len(payloads)
    ok = np.fromiter((len(p) == size for p in payloads), dtype=bool, count=n)
    values = np.zeros((n, nv))
    toks = np.zeros(n, dtype=np.uint32)
    if not ok.any():
        return (values, ok, toks) if tokens else (values, ok)
    idx = np.flatnonzero(ok)
    good = payloads if len(idx) == n else [payloads[i] for i in idx]
    arr = np.frombuffer(b''.join(good), dtype=np.uint8).reshape(len(good), size)
    cols = np.concatenate([np.arange(a, b) for a, b in segments])
    ref = np.frombuffer(prefix, dtype=np.uint8)[cols]
    match = (arr[:, cols] == ref).all(axis=1)
    values[idx] = np.ascontiguousarray(arr[:, len(prefix):]).view('<f8')
    ok[idx] = match
    if not tokens:
        return values, ok
    toks[idx] = np.ascontiguousarray(arr[:, token_at:token_at + 4]).view('<u4').ravel()
    toks[~ok] = 0
    return values, ok, toks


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
    big-endian CDR, ...) fall back to the full pure-Python decoder
    (:func:`decode_float64_multi_array`, :func:`parse_layout`; raises :class:`LayoutError` /
    :class:`CdrError` if they are not this layout; :attr:`fallbacks` counts them).

    Run token (``token``, :func:`hydro_ftc.core.traffic.run_token`): :meth:`encode` writes it
    into ``data_offset``; :meth:`decode` accepts only messages carrying it (it is part of the
    compared prefix, so the check costs nothing on the fast path) and raises
    :class:`ForeignRunToken` for a valid message of another token. ``token`` None (the
    default: tools, a receiver that does not know its run yet) encodes 0 and accepts any token;
    :meth:`set_token` changes it.
    """

    HEADER = HEADER_LE  # CDR_LE, options 0

    def __init__(self, fields: Sequence[str], token: Optional[int] = None) -> None:
        self.fields = tuple(fields)
        self.n = len(self.fields)
        self._struct = struct.Struct('<%dd' % self.n)
        self.fallbacks = 0  # messages decoded the slow way
        self.set_token(token)

    def set_token(self, token: Optional[int]) -> None:
        """Encode with and accept only ``token`` (None: encode 0, accept any)."""
        self.token = token
        self.prefix, segments, token_at = _prefix(self.fields, token=token or 0)
        self.segments = (segments if token is not None
                         else _without(segments, token_at, token_at + 4))
        self.size = len(self.prefix) + 8 * self.n

    def encode(self, *values: float) -> bytes:
        """Serialized CDR bytes of the 1-row message holding ``values``."""
        return self.prefix + self._struct.pack(*values)

    def encode_rows(self, rows: np.ndarray) -> List[bytes]:
        """The 1-row messages of the rows of ``rows`` (n x F doubles), as :meth:`encode` of
        each row gives them (the same bytes), built with one numpy copy instead of a Python
        float per value (the recorder's lockstep logs)."""
        n = rows.shape[0]
        if rows.ndim != 2 or rows.shape[1] != self.n:
            raise ValueError(f'rows of shape {rows.shape}, not (n, {self.n})')
        p = len(self.prefix)
        out = np.empty((n, self.size), dtype=np.uint8)
        out[:, :p] = np.frombuffer(self.prefix, dtype=np.uint8)
        out[:, p:] = np.ascontiguousarray(rows, dtype='<f8').view(np.uint8)
        blob = out.tobytes()
        size = self.size
        return [blob[i:i + size] for i in range(0, n * size, size)]

    def sample_time_ns(self, data: bytes) -> Optional[int]:
        """``t_s`` in ns of bytes in exactly this layout (the fast-path check of
        :meth:`decode`), else None - never the slow path (the recorder's log time,
        :mod:`hydro_ftc.ros.recorder_node`)."""
        if len(data) != self.size:
            return None
        prefix = self.prefix
        for a, b in self.segments:
            if data[a:b] != prefix[a:b]:
                return None
        t_s = _DOUBLE.unpack_from(data, len(prefix) + 8)[0]
        return round(t_s * 1e9) if 0.0 <= t_s < 9.2e9 else None

    def decode(self, data: bytes) -> Tuple[float, ...]:
        """The values (tuple) of serialized bytes of a 1-row message of these fields and
        token (:class:`ForeignRunToken` for another token)."""
        if len(data) == self.size:
            prefix = self.prefix
            for a, b in self.segments:
                if data[a:b] != prefix[a:b]:
                    break
            else:
                return self._struct.unpack_from(data, len(prefix))
        self.fallbacks += 1
        msg = decode_float64_multi_array(bytes(data))
        _, n_rows = parse_layout(msg, self.fields)
        if n_rows != 1:
            raise LayoutError(f'{n_rows} rows where one sample was expected')
        values = tuple(float(v) for v in msg.data)
        if self.token is not None and msg.layout.data_offset != self.token:
            raise ForeignRunToken(int(msg.layout.data_offset), self.token, values)
        return values
