"""The labelled Float64MultiArray layouts of hydro_ftc.ros.messages: 1-row, batched, raw CDR."""
import pytest

from hydro_ftc.core import topics
from hydro_ftc.bag.cdr import CdrError
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from hydro_ftc.ros.messages import (BatchPacker, LayoutError, RawCodec, parse_layout, row_msg,
                                    rows, unpack)

FIELDS = topics.CONTROLLER_STATUS_FIELDS
F = len(FIELDS)


def _row(k):
    return tuple(float(k * 10 + i) for i in range(F))


def test_one_row_layout_round_trip():
    msg = deserialize_message(serialize_message(row_msg(FIELDS, _row(3))),
                              Float64MultiArray)
    assert parse_layout(msg) == (FIELDS, 1)
    assert rows(msg, FIELDS) == (FIELDS, [_row(3)])
    assert unpack(msg) == dict(zip(FIELDS, _row(3)))


def test_batched_layout_and_final_partial_batch():
    b = BatchPacker(FIELDS, 4)
    out = []
    for k in range(10):
        m = b.add(*_row(k))
        if m is not None:
            out.append(deserialize_message(serialize_message(m), Float64MultiArray))
    out.append(deserialize_message(serialize_message(b.flush()), Float64MultiArray))
    assert b.flush() is None
    assert [parse_layout(m)[1] for m in out] == [4, 4, 2]
    d0, d1 = out[0].layout.dim
    assert (d0.label, d0.size, d0.stride) == ('sample', 4, 4 * F)
    assert (d1.label, d1.size, d1.stride) == (','.join(FIELDS), F, F)
    assert [r for m in out for r in rows(m, FIELDS)[1]] == [_row(k) for k in range(10)]
    assert unpack(out[-1]) == dict(zip(FIELDS, _row(9)))       # the last row
    assert rows(out[-1])[1][0] == _row(8)


def test_layout_errors():
    msg = row_msg(FIELDS, _row(0))
    with pytest.raises(LayoutError):
        parse_layout(msg, topics.STATE_FIELDS)
    bad = Float64MultiArray()
    bad.layout.dim = [MultiArrayDimension(label='sample', size=3, stride=3 * F),
                      MultiArrayDimension(label=','.join(FIELDS), size=F, stride=F)]
    bad.data = [0.0] * (2 * F)
    with pytest.raises(LayoutError):
        parse_layout(bad)
    bare = Float64MultiArray(data=list(_row(1)))
    assert rows(bare, FIELDS)[1] == [_row(1)]   # no dim: the given fields, one row


@pytest.mark.parametrize('fields', [topics.STATE_FIELDS, topics.COMMAND_FIELDS,
                                    topics.DETECTOR_STATUS_FIELDS])
def test_raw_codec_matches_rclpy_serialization(fields):
    codec = RawCodec(fields)
    values = tuple(float(i) * 1.5 - 2.0 for i in range(len(fields)))
    data = codec.encode(*values)
    ref = serialize_message(row_msg(fields, values))
    assert len(data) == len(ref) == codec.size
    # the meaningful bytes are rclpy's own; the padding (left uninitialised by rclpy) is zero
    for a, b in codec.segments:
        assert data[a:b] == ref[a:b]
    covered = set()
    for a, b in codec.segments:
        covered.update(range(a, b))
    padding = [i for i in range(len(codec.prefix)) if i not in covered]
    # (a label whose length makes the doubles 8-aligned leaves no padding at all)
    assert all(data[i] == 0 for i in padding)
    back = deserialize_message(data, Float64MultiArray)
    assert tuple(back.data) == values and back.layout.dim[0].label == ','.join(fields)
    assert codec.decode(ref) == values and codec.fallbacks == 0
    # another writer's padding bytes (garbage) must not force the slow path
    noisy = bytearray(data)
    for i in padding:
        noisy[i] = 0xAA
    assert codec.decode(bytes(noisy)) == values and codec.fallbacks == 0
    # a changed meaningful byte (the label) does
    wrong = bytearray(data)
    wrong[12] ^= 0x20
    with pytest.raises(CdrError):  # the pure decoder's LayoutError
        codec.decode(bytes(wrong))
    assert codec.fallbacks == 1


def test_raw_codec_slow_path_for_foreign_publishers():
    codec = RawCodec(topics.STATE_FIELDS)
    values = (7.0, 0.007, 0.1, -0.2, 3.5, 2.1e7, 1.9e6, 1e-4, 6.0)
    # a foreign publisher: same fields, another spelling of the label (other CDR bytes)
    foreign = row_msg(topics.STATE_FIELDS, values)
    foreign.layout.dim[0].label = ', '.join(topics.STATE_FIELDS)
    assert codec.decode(serialize_message(foreign)) == values and codec.fallbacks == 1
    with pytest.raises(CdrError):
        codec.decode(serialize_message(row_msg(topics.COMMAND_FIELDS, (1.0, 0.001, 2.0))))


def test_recorder_reads_the_sim_time_of_a_serialized_clock():
    from rosgraph_msgs.msg import Clock

    from hydro_ftc.bag.log_time import clock_ns_of
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = 12, 345_000_000
    assert clock_ns_of(serialize_message(msg)) == 12_345_000_000
    assert clock_ns_of(b'\x00\x00') is None


def test_recorder_dates_each_sample_record_by_its_own_sample_time():
    """The lockstep recorder's log time (sim_time_from_clock): a per-sample record carries its
    own t_s, /clock its time; anything else (or bytes of another layout) carries none - then
    the recorder uses the latest time recorded (issue 15: /clock only every batch samples)."""
    from rosgraph_msgs.msg import Clock

    from hydro_ftc.bag.log_time import sim_time_reader
    state = RawCodec(topics.STATE_FIELDS).encode(1234, 1.234, *[0.5] * 7)
    assert sim_time_reader(topics.STATE)(state) == 1_234_000_000
    det = RawCodec(topics.DETECTOR_STATUS_FIELDS).encode(7, 0.007, *[1.0] * 7)
    assert sim_time_reader(topics.DETECTOR_STATUS)(det) == 7_000_000
    cmd = RawCodec(topics.COMMAND_FIELDS).encode(3, 0.003, -2.0)
    assert sim_time_reader(topics.COMMAND)(cmd) == 3_000_000
    clock = Clock()
    clock.clock.sec, clock.clock.nanosec = 2, 5_000_000
    assert sim_time_reader(topics.CLOCK)(serialize_message(clock)) == 2_005_000_000
    # another layout (a foreign label spelling), a command on the state topic, a bad time
    foreign = row_msg(topics.STATE_FIELDS, (1.0, 0.001) + (0.0,) * 7)
    foreign.layout.dim[0].label = ', '.join(topics.STATE_FIELDS)
    assert sim_time_reader(topics.STATE)(serialize_message(foreign)) is None
    assert sim_time_reader(topics.STATE)(cmd) is None
    nan = RawCodec(topics.COMMAND_FIELDS).encode(3, float('nan'), 0.0)
    assert sim_time_reader(topics.COMMAND)(nan) is None
    # topics without a sample time of their own
    assert sim_time_reader(topics.RESIDUAL) is None
    assert sim_time_reader(topics.PLANT_TRUTH) is None  # batched: a batch of rows


def test_recorder_dates_log_rows_by_their_own_time_or_the_latest():
    """A row of a lockstep log is dated its t_k; a row without a valid one (negative, NaN,
    past 2^63 ns) the latest time so far, which only ever advances."""
    from hydro_ftc.bag.log_time import log_times_ns
    latest = [5_000_000]
    assert log_times_ns([0.006, float('nan'), 0.0071, -1.0, 1e10, 0.007],
                        latest) == [6_000_000, 6_000_000, 7_100_000, 7_100_000, 7_100_000,
                                    7_000_000]
    assert latest == [7_100_000]
    assert log_times_ns([0.001], latest) == [1_000_000] and latest == [7_100_000]
    assert log_times_ns([], latest) == [] and latest == [7_100_000]


def test_record_log_publishes_log_rows_per_message_and_the_rest_on_flush():
    """A lockstep log message holds record_log.LOG_MIN_ROWS rows (100; ``batch`` if larger), not
    ``batch`` (10): three cross-process deliveries to the recorder per 100 samples instead of
    per 10; flush_batches (end of run, a stop by a signal) publishes the rest."""
    from hydro_ftc.ros.record_log import LOG_MIN_ROWS, RecordLog, flush_batches, log_rows

    class Publisher:
        def __init__(self):
            self.sent = []

        def publish(self, msg):
            self.sent.append(deserialize_message(serialize_message(msg), Float64MultiArray))

    class Node:
        def create_publisher(self, msg_type, topic, profile):
            self.topic, self.publisher = topic, Publisher()
            return self.publisher

    node = Node()
    log = RecordLog(node, topics.STATE_RECORD, batch=10, token=7)
    fields = topics.STATE_RECORD.fields
    for k in range(2 * LOG_MIN_ROWS + 5):
        log.add([float(k)] + [0.0] * (len(fields) - 1))
    assert node.topic == topics.LOG_TOPIC_OF[topics.STATE]
    assert [parse_layout(m)[1] for m in node.publisher.sent] == [LOG_MIN_ROWS, LOG_MIN_ROWS]
    assert flush_batches([], log) == [node.publisher]
    sent = node.publisher.sent
    assert [parse_layout(m)[1] for m in sent] == [LOG_MIN_ROWS, LOG_MIN_ROWS, 5]
    assert [r[0] for m in sent for r in rows(m, fields)[1]] == list(range(2 * LOG_MIN_ROWS + 5))
    assert {m.layout.data_offset for m in sent} == {7}
    assert LOG_MIN_ROWS == 100 and log_rows(10) == 100 and log_rows(500) == 500


def test_lockstep_batches_follow_the_log_rule_realtime_keeps_batch():
    """record_log.batch_rows, the one rule: in lockstep plant truth and controller status take
    the log's 100 rows (``batch`` if larger), in realtime ``batch``."""
    from hydro_ftc.ros.record_log import batch_rows
    assert [batch_rows('lockstep', b) for b in (1, 10, 100, 500)] == [100, 100, 100, 500]
    assert [batch_rows('realtime', b) for b in (1, 10, 500)] == [1, 10, 500]
