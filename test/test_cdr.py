"""hydro_ftc.bag.cdr: round trips against rclpy's serialization; corrupted bytes raise CdrError
only."""
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hydro_ftc.bag import cdr
from hydro_ftc.core import topics
from rclpy.serialization import deserialize_message, serialize_message


def _f64array(fields, rows):
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    msg = Float64MultiArray()
    dims = cdr.layout_dims(fields, None if len(rows) == 1 else len(rows))
    msg.layout.dim = [MultiArrayDimension(label=lb, size=s, stride=st) for lb, s, st in dims]
    msg.data = [float(v) for r in rows for v in r]
    return msg


@pytest.mark.parametrize('rec', topics.RECORDS, ids=lambda r: r.name)
@pytest.mark.parametrize('n_rows', [1, 10, 3])
def test_float64_multi_array_round_trip(rec, n_rows):
    rows = np.arange(n_rows * len(rec.fields), dtype=float).reshape(n_rows, -1) * 1.25 - 3.0
    ref = serialize_message(_f64array(rec.fields, rows))
    got, values = cdr.decode_rows(ref, rec.fields)
    assert got == rec.fields and np.array_equal(values, rows)
    mine = cdr.encode_rows(rec.fields, rows, batched=n_rows != 1)
    back = deserialize_message(mine, type(_f64array(rec.fields, rows)))
    assert list(back.data) == list(rows.ravel())
    assert [d.label for d in back.layout.dim] == [d[0] for d in cdr.layout_dims(
        rec.fields, None if n_rows == 1 else n_rows)]
    bulk, ok = cdr.decode_rows_bulk([mine, ref], rec.fields, None if n_rows == 1 else n_rows)
    assert ok.all() and np.array_equal(bulk[0], rows.ravel()) and np.array_equal(bulk[1],
                                                                                 rows.ravel())


def test_small_types_round_trip():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Bool, Float64, String
    for v in (True, False):
        assert cdr.decode_bool(serialize_message(Bool(data=v))) is v
        assert deserialize_message(cdr.encode_bool(v), Bool).data is v
    assert cdr.decode_float64(serialize_message(Float64(data=-1.5e-7))) == -1.5e-7
    assert deserialize_message(cdr.encode_float64(2.5), Float64).data == 2.5
    text = '{"state": "done", "ü": 1}'
    assert cdr.decode_string(serialize_message(String(data=text))) == text
    assert deserialize_message(cdr.encode_string(text), String).data == text
    c = Clock()
    c.clock.sec, c.clock.nanosec = 12, 345_000_000
    assert cdr.decode_clock(serialize_message(c)).ns == 12_345_000_000
    back = deserialize_message(cdr.encode_clock(7, 9), Clock)
    assert (back.clock.sec, back.clock.nanosec) == (7, 9)
    arr = DiagnosticArray()
    arr.header.stamp.sec, arr.header.frame_id = 3, 'f'
    arr.status = [DiagnosticStatus(level=b'\x01', name='hydro_ftc/plant', message='late',
                                   hardware_id='hw', values=[KeyValue(key='misses', value='3')]),
                  DiagnosticStatus(level=b'\x00', name='d', message='', values=[])]
    got = cdr.decode_diagnostic_array(serialize_message(arr))
    assert got.stamp.sec == 3 and got.frame_id == 'f'
    assert [(s.level, s.name, s.message, s.values) for s in got.status] == [
        (1, 'hydro_ftc/plant', 'late', (cdr.KeyValue('misses', '3'),)), (0, 'd', '', ())]
    mine = cdr.encode_diagnostic_array((3, 0), 'f', [(2, 'x', 'err', '', [('a', 'b')])])
    back = deserialize_message(mine, DiagnosticArray)
    assert back.status[0].level == b'\x02' and back.status[0].values[0].value == 'b'
    assert cdr.decode('std_msgs/Bool', cdr.encode_bool(True)) is True


def test_big_endian_and_errors():
    rows = np.array([[1.0, 0.001, 2.0]])
    le = cdr.encode_rows(topics.COMMAND_FIELDS, rows)
    with pytest.raises(cdr.CdrError, match='encapsulation'):
        cdr.decode_float64_multi_array(b'\x00\x06\x00\x00' + le[4:])
    with pytest.raises(cdr.LayoutError):
        cdr.decode_rows(le, topics.STATE_FIELDS)
    with pytest.raises(cdr.CdrError, match='exceeds|truncated'):
        cdr.decode_float64_multi_array(le[:-3])
    with pytest.raises(cdr.CdrError):
        cdr.decode('std_msgs/msg/Int8', le)


_TYPES = [cdr.FLOAT64_MULTI_ARRAY, cdr.BOOL, cdr.FLOAT64, cdr.STRING, cdr.CLOCK,
          cdr.DIAGNOSTIC_ARRAY]
_VALID = [cdr.encode_rows(topics.STATE_FIELDS, np.ones((1, len(topics.STATE_FIELDS)))),
          cdr.encode_rows(topics.PLANT_TRUTH_FIELDS, np.ones((10, len(topics.PLANT_TRUTH_FIELDS)))),
          cdr.encode_bool(True), cdr.encode_float64(1.0), cdr.encode_string('abc'),
          cdr.encode_clock(1, 2), cdr.encode_diagnostic_array((1, 2), 'x', [(1, 'n', 'm', 'h',
                                                                            [('k', 'v')])])]


def _decode_all(data):
    for t in _TYPES:
        try:
            cdr.decode(t, data)
        except cdr.CdrError:
            pass
    try:
        cdr.decode_rows(data)
    except cdr.CdrError:
        pass
    codec = cdr.RawCodec(topics.STATE_FIELDS)
    try:
        codec.decode(data)
    except cdr.CdrError:
        pass
    cdr.decode_rows_bulk([data], topics.STATE_FIELDS)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=300))
def test_random_bytes_raise_only_cdr_error(data):
    _decode_all(data)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(_VALID), st.data())
def test_corrupted_messages_raise_only_cdr_error(valid, data):
    buf = bytearray(valid)
    for _ in range(data.draw(st.integers(1, 6))):
        i = data.draw(st.integers(0, len(buf) - 1))
        buf[i] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(buf)))
    _decode_all(bytes(buf[:cut]))
    _decode_all(bytes(buf))


@settings(max_examples=100, deadline=None)
@given(st.lists(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64),
                         min_size=9, max_size=9), min_size=1, max_size=12),
       st.sampled_from([None, 0, 0x5EED1234]), st.booleans())
def test_encode_rows_is_encode_of_each_row(rows, token, big_endian):
    """The recorder's bulk 1-row messages are byte for byte :meth:`RawCodec.encode` of each
    row (NaN, -0.0 and infinities included), also from a big-endian (decoded) array."""
    codec = cdr.RawCodec(topics.STATE_FIELDS, token)
    array = np.array(rows, dtype='>f8' if big_endian else '<f8')
    assert codec.encode_rows(array) == [codec.encode(*row) for row in array.tolist()]


def test_encode_rows_refuses_another_shape():
    codec = cdr.RawCodec(topics.COMMAND_FIELDS)
    with pytest.raises(ValueError, match=r'not \(n, 3\)'):
        codec.encode_rows(np.zeros((2, 4)))


def test_encode_float64_many_is_encode_float64_of_each_value():
    # the recorder's /hydro/residual from the detector status log: the detector's own bytes
    values = np.array([0.0, -1.5e-7, 3.25, np.inf, 1e300])
    assert cdr.encode_float64_many(values) == [cdr.encode_float64(float(v)) for v in values]
    assert cdr.encode_float64_many(values[::2]) == [cdr.encode_float64(float(v))
                                                    for v in values[::2]]
    assert cdr.encode_float64_many(np.empty(0)) == []
