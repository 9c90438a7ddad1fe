"""BagWriter round trips, checked with the independent rosbags reader (no DDS needed)."""
import shutil

import pytest
import yaml
from bag_helpers import rosbags_messages, state_msg
from mcap.reader import make_reader
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool

from hydro_ftc.bag import reader, repair
from hydro_ftc.bag.writer import BagWriter

N = 3000
T0_NS = 1_700_000_000_000_000_000
FLAG_QOS = {'history': 'keep_last', 'depth': 100, 'reliability': 'reliable',
            'durability': 'transient_local'}


def clock_msg(k):
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(k * 1_000_000, 1_000_000_000)
    return msg


def write_bag(path, n=N, **kwargs):
    """n samples of /hydro/state and /clock, n/10 of /hydro/fault_flag at 1 kHz log time."""
    with BagWriter(path, **kwargs) as bag:
        bag.add_topic('/hydro/state', 'std_msgs/msg/Float64MultiArray')
        bag.add_topic('/hydro/fault_flag', 'std_msgs/msg/Bool', [FLAG_QOS])
        bag.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        for k in range(n):
            t = T0_NS + k * 1_000_000
            bag.write('/clock', serialize_message(clock_msg(k)), t)
            bag.write('/hydro/state', serialize_message(state_msg(k)), t + 1000, t)
            if k % 10 == 0:
                bag.write('/hydro/fault_flag', serialize_message(Bool(data=k % 20 == 0)), t + 2000)
    return bag


def test_round_trip_with_rosbags(tmp_path):
    path = tmp_path / 'bag'
    write_bag(path, chunk_size=64 * 1024)
    messages, types = rosbags_messages(path)
    assert types == {'/hydro/state': 'std_msgs/msg/Float64MultiArray',
                     '/hydro/fault_flag': 'std_msgs/msg/Bool',
                     '/clock': 'rosgraph_msgs/msg/Clock'}
    assert {t: len(m) for t, m in messages.items()} == {
        '/hydro/state': N, '/hydro/fault_flag': N // 10, '/clock': N}
    for k, msg in enumerate(messages['/hydro/state']):
        assert list(msg.data) == list(state_msg(k).data)
        assert msg.layout.dim[0].label == state_msg(k).layout.dim[0].label
    assert [m.data for m in messages['/hydro/fault_flag']] == [
        k % 20 == 0 for k in range(0, N, 10)]
    assert [(m.clock.sec, m.clock.nanosec) for m in messages['/clock']] == [
        (c.clock.sec, c.clock.nanosec) for c in map(clock_msg, range(N))]

    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    assert meta['ros_distro'] == 'jazzy'
    assert meta['message_count'] == 2 * N + N // 10
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts == {'/hydro/state': N, '/hydro/fault_flag': N // 10, '/clock': N}
    assert sum(counts.values()) == meta['message_count'] == meta['files'][0]['message_count']
    assert meta['relative_file_paths'] == ['bag_0.mcap']
    assert meta['starting_time']['nanoseconds_since_epoch'] == T0_NS
    assert meta['duration']['nanoseconds'] == (N - 1) * 1_000_000 + 1000  # last state
    for entry in meta['topics_with_message_count']:
        assert entry['topic_metadata']['serialization_format'] == 'cdr'
        assert entry['topic_metadata']['type_description_hash'].startswith('RIHS01_')
    flag = next(t['topic_metadata'] for t in meta['topics_with_message_count']
                if t['topic_metadata']['name'] == '/hydro/fault_flag')
    assert flag['offered_qos_profiles'][0]['durability'] == 'transient_local'


def test_mcap_records_follow_ros2_profile(tmp_path):
    path = tmp_path / 'bag'
    write_bag(path, n=50)
    with open(path / 'bag_0.mcap', 'rb') as stream:
        mcap = make_reader(stream)
        assert mcap.get_header().profile == 'ros2'
        summary = mcap.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        for channel in summary.channels.values():
            assert channel.message_encoding == 'cdr'
            assert 'offered_qos_profiles' in channel.metadata
            assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
        flag = next(c for c in summary.channels.values() if c.topic == '/hydro/fault_flag')
        assert yaml.safe_load(flag.metadata['offered_qos_profiles'])[0]['durability'] == \
            'transient_local'
        records = {m.name: m.metadata for m in mcap.iter_metadata()}
        stored = yaml.safe_load(records['rosbag2']['serialized_metadata'])
        assert stored['version'] == 9 and stored['message_count'] == 105


def test_payload_is_stored_verbatim_and_publish_time_kept(tmp_path):
    path = tmp_path / 'bag'
    write_bag(path, n=100)
    items = list(reader.read_messages(path, topics=['/hydro/state']))
    assert [m.data for m in items] == [serialize_message(state_msg(k)) for k in range(100)]
    assert [m.publish_time_ns for m in items] == [T0_NS + k * 1_000_000 for k in range(100)]
    assert [m.log_time_ns - m.publish_time_ns for m in items] == [1000] * 100


def test_reader_is_in_log_time_order_and_decodes(tmp_path):
    path = tmp_path / 'bag'
    write_bag(path, n=300, chunk_size=4096)
    items = list(reader.read_messages(path))
    times = [m.log_time_ns for m in items]
    assert times == sorted(times) and len(items) == 630
    from hydro_ftc.bag import cdr
    decoded = [cdr.decode(m.type_name, m.data)
               for m in reader.read_messages(path, topics='/hydro/state')]
    assert [list(d.data) for d in decoded] == [list(state_msg(k).data) for k in range(300)]


@pytest.mark.parametrize('compression', ['none', 'zstd', 'lz4'])
def test_compressions_readable_by_rosbags(tmp_path, compression):
    path = tmp_path / compression
    write_bag(path, n=500, compression=compression, chunk_size=16 * 1024)
    messages, _ = rosbags_messages(path)
    assert len(messages['/hydro/state']) == 500
    assert list(messages['/hydro/state'][-1].data) == list(state_msg(499).data)
    with open(path / f'{compression}_0.mcap', 'rb') as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    assert len(chunks) > 1
    assert {c.compression for c in chunks} == {'' if compression == 'none' else compression}


def test_flushed_chunks_survive_without_close(tmp_path):
    """What flush() wrote is recoverable from a copy taken before close (as after SIGKILL)."""
    bag = BagWriter(tmp_path / 'live', compression='zstd')
    bag.add_topic('/hydro/state', 'std_msgs/msg/Float64MultiArray')
    for k in range(200):
        bag.write('/hydro/state', serialize_message(state_msg(k)), T0_NS + k)
    assert bag.flush(timeout_s=30)
    crashed = tmp_path / 'crashed'
    crashed.mkdir()
    shutil.copy(tmp_path / 'live' / 'live_0.mcap', crashed / 'crashed_0.mcap')
    bag.close()
    assert repair.repair_main([str(crashed)]) == 0
    messages, _ = rosbags_messages(crashed)
    assert len(messages['/hydro/state']) == 200


def test_writer_refuses_misuse(tmp_path):
    (tmp_path / 'full').mkdir()
    (tmp_path / 'full' / 'x').write_text('x')
    with pytest.raises(FileExistsError):
        BagWriter(tmp_path / 'full')
    with pytest.raises(ValueError):
        BagWriter(tmp_path / 'bad', compression='gzip')
    bag = BagWriter(tmp_path / 'ok')
    with pytest.raises(KeyError):
        bag.write('/nope', b'', 0)
    bag.close()
    with pytest.raises(RuntimeError):
        bag.write('/nope', b'', 0)
    assert bag.close()['message_count'] == 0
    messages, _ = rosbags_messages(tmp_path / 'ok')
    assert messages == {}


def test_disk_writer_thread_leaves_a_realtime_policy(tmp_path):
    """In a SCHED_FIFO recorder only the receiving thread keeps the real-time policy; the
    writer thread (compression, disk) runs SCHED_OTHER so it never competes with the loop."""
    import os
    import threading

    from hydro_ftc.bag import writer as writer_module
    seen = {}
    original = writer_module._normal_scheduling

    def spy():
        original()
        seen['policy'] = os.sched_getscheduler(0)

    result = {}

    def run_in_fifo_thread():
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        except PermissionError:
            result['skip'] = True
            return
        writer_module._normal_scheduling = spy
        try:
            w = BagWriter(tmp_path / 'bag')   # its thread is created by this FIFO thread
            w.close()
        finally:
            writer_module._normal_scheduling = original
        result['own'] = os.sched_getscheduler(0)

    t = threading.Thread(target=run_in_fifo_thread)
    t.start()
    t.join()
    if result.get('skip'):
        pytest.skip('SCHED_FIFO not permitted here')
    assert seen['policy'] == os.SCHED_OTHER        # the writer thread dropped it
    assert result['own'] == os.SCHED_FIFO          # the creating thread kept it


def _fill(bag, start, n):
    for k in range(start, start + n):
        t = T0_NS + k * 1_000_000
        bag.write('/clock', serialize_message(clock_msg(k)), t)
        bag.write('/hydro/state', serialize_message(state_msg(k)), t + 1000)


def test_write_error_cuts_the_file_at_the_last_complete_record(tmp_path, monkeypatch):
    """ENOSPC in the middle of a chunk write (injected): the file ends at a record boundary,
    nothing after it is half-written, every error path says so, and repair --out works."""
    import errno
    import os
    import threading

    from hydro_ftc.bag import writer as writer_module
    from hydro_ftc.bag.scan import ScanState, scan
    from hydro_ftc.bag.writer import BagWriteError

    real_write = os.write
    budget = {'left': 150_000, 'fd': None}

    def short_write(fd, data):
        if fd != budget['fd']:
            return real_write(fd, data)
        if len(data) > budget['left']:
            if budget['left'] > 0:  # a partial write first, as a filling disk does
                written = real_write(fd, bytes(data[:budget['left']]))
                budget['left'] = 0
                return written
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        budget['left'] -= len(data)
        return real_write(fd, data)

    failed = threading.Event()
    errors = []

    def on_error(exc):
        errors.append(exc)
        failed.set()

    monkeypatch.setattr(writer_module.os, 'write', short_write)
    bag = BagWriter(tmp_path / 'bag', chunk_size=32 * 1024, on_error=on_error)
    budget['fd'] = bag._file._fd
    bag.add_topic('/hydro/state', 'std_msgs/msg/Float64MultiArray')
    bag.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
    k = 0
    while not failed.wait(0) and k < 100_000:
        try:
            _fill(bag, k, 100)
        except BagWriteError:
            break
        k += 100
    assert failed.wait(10) and errors[0].errno == errno.ENOSPC
    with pytest.raises(BagWriteError) as err:
        bag.write('/clock', b'', 0)
    assert err.value.disk_full and 'No space left on device' in str(err.value)
    with pytest.raises(BagWriteError):
        bag.close()
    monkeypatch.undo()

    mcap = tmp_path / 'bag' / 'bag_0.mcap'
    assert not (tmp_path / 'bag' / 'metadata.yaml').exists()  # its counts would be wrong
    state = ScanState()
    kept = sum(1 for _ in scan(mcap, state))
    assert state.stop_reason == 'end of file'  # cut exactly at a record boundary
    assert state.valid_end == mcap.stat().st_size and state.chunks > 0 and kept > 0
    assert repair.repair_main([str(tmp_path / 'bag'), '--out', str(tmp_path / 'fixed')]) == 0
    meta = yaml.safe_load((tmp_path / 'fixed' / 'metadata.yaml').read_text())
    assert meta['rosbag2_bagfile_information']['message_count'] == state.messages
    messages, _ = rosbags_messages(tmp_path / 'fixed')
    states = messages['/hydro/state']
    assert [int(m.data[0]) for m in states] == list(range(len(states)))
    assert sorted(p.name for p in (tmp_path / 'bag').iterdir()) == ['bag_0.mcap']  # untouched


@pytest.mark.parametrize('gather_s', [0.0, 0.005])
def test_write_many_and_gather_give_the_bag_of_one_write_each(tmp_path, gather_s):
    """write_many (one queue item for a batch) and a gathering writer thread store the same
    MCAP messages - bytes, log and publish times, sequence numbers, order, counts - as one
    write() per message without gathering; chunks still split where the size says."""
    datas = [serialize_message(state_msg(k)) for k in range(700)]
    times = [T0_NS + k * 1_000_000 for k in range(700)]

    def messages(path):
        with open(path / f'{path.name}_0.mcap', 'rb') as stream:
            return [(c.topic, m.data, m.log_time, m.publish_time, m.sequence)
                    for _, c, m in make_reader(stream).iter_messages(log_time_order=False)]
    with BagWriter(tmp_path / 'one', chunk_size=8192) as bag:
        bag.add_topic('/hydro/state', 'std_msgs/msg/Float64MultiArray')
        for d, t in zip(datas, times):
            bag.write('/hydro/state', d, t)
    with BagWriter(tmp_path / 'many', chunk_size=8192, gather_s=gather_s) as bag:
        bag.add_topic('/hydro/state', 'std_msgs/msg/Float64MultiArray')
        for i in range(0, 700, 10):
            bag.write_many('/hydro/state', datas[i:i + 10], times[i:i + 10])
        assert bag.flush(timeout_s=30)
        assert bag.topic_counts() == {'/hydro/state': 700}
    assert messages(tmp_path / 'many') == messages(tmp_path / 'one')
    assert len(messages(tmp_path / 'one')) == 700
    meta = [yaml.safe_load((tmp_path / n / 'metadata.yaml').read_text())
            ['rosbag2_bagfile_information'] for n in ('one', 'many')]
    assert meta[0]['message_count'] == meta[1]['message_count'] == 700
    assert meta[0]['duration'] == meta[1]['duration']
    assert len(rosbags_messages(tmp_path / 'many')[0]['/hydro/state']) == 700


def test_write_many_and_gather_refuse_misuse(tmp_path):
    with pytest.raises(ValueError, match=r'gather_s must be in \[0, 1\] s'):
        BagWriter(tmp_path / 'bad', gather_s=2.0)
    with BagWriter(tmp_path / 'ok') as bag:
        bag.add_topic('/hydro/state', 'std_msgs/msg/Float64MultiArray')
        with pytest.raises(ValueError, match='2 messages but 1 log times'):
            bag.write_many('/hydro/state', [b'a', b'b'], [1])
        with pytest.raises(KeyError):
            bag.write_many('/nope', [b'a'], [1])


@pytest.mark.parametrize('compression', ['none', 'zstd'])
def test_write_many_writes_the_file_of_one_write_each_byte_for_byte(tmp_path, compression):
    """write_many's messages go into the open chunk as one block of records
    (writer._MessageBlocks): the .mcap file is byte for byte the one of a write() per message -
    records, chunk boundaries, message indexes, statistics, summary - with several topics
    interleaved, blocks that cross a chunk boundary, an empty block, and payloads of other
    sizes; the mcap library's reader and rosbags read it."""
    rows = [serialize_message(state_msg(k)) for k in range(900)]
    flags = [serialize_message(Bool(data=k % 3 == 0)) for k in range(90)]
    times = [T0_NS + k * 1_000_000 for k in range(900)]

    def bag(path, many):
        with BagWriter(path, chunk_size=4096, compression=compression) as bag:
            bag.add_topic('/hydro/state', 'std_msgs/msg/Float64MultiArray')
            bag.add_topic('/hydro/fault_flag', 'std_msgs/msg/Bool', [FLAG_QOS])
            for b in range(0, 900, 30):
                block = rows[b:b + 30], times[b:b + 30]
                flag = flags[b // 30 * 3:b // 30 * 3 + 3], times[b:b + 3]
                if many:
                    bag.write_many('/hydro/state', *block)
                    bag.write_many('/hydro/fault_flag', *flag)
                    bag.write_many('/hydro/state', [], [])
                else:
                    for d, t in zip(*block):
                        bag.write('/hydro/state', d, t)
                    for d, t in zip(*flag):
                        bag.write('/hydro/fault_flag', d, t)
        return bag.chunks_flushed  # (closed)
    chunks = [bag(tmp_path / name / 'bag', name == 'many') for name in ('one', 'many')]
    one, many = ((tmp_path / name / 'bag' / 'bag_0.mcap').read_bytes() for name in ('one', 'many'))
    assert chunks[0] == chunks[1] > 10
    assert many == one
    with open(tmp_path / 'many' / 'bag' / 'bag_0.mcap', 'rb') as stream:
        summary = make_reader(stream).get_summary()
    assert summary.statistics.message_count == 990
    assert summary.statistics.chunk_count == len(summary.chunk_indexes) == chunks[1] + 1
    assert {t: len(m) for t, m in rosbags_messages(tmp_path / 'many' / 'bag')[0].items()} == {
        '/hydro/state': 900, '/hydro/fault_flag': 90}
