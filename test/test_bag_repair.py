"""Repair of cut-off MCAP files, info summary, reading unrepaired files (no DDS needed)."""
import os

import pytest
import yaml
from bag_helpers import rosbags_messages, state_msg
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from test_bag_writer import write_bag

from hydro_ftc.bag import reader, repair


def messages_in_complete_chunks(mcap_path, cut):
    """Messages of the chunks that end at or before byte ``cut`` (from the file's index)."""
    count = 0
    with open(mcap_path, 'rb') as stream:
        for index in make_reader(stream).get_summary().chunk_indexes:
            if index.chunk_start_offset + index.chunk_length <= cut:
                stream.seek(index.chunk_start_offset + 9)
                chunk = Chunk.read(ReadDataStream(stream))
                count += sum(isinstance(r, Message) for r in breakup_chunk(chunk))
    return count


def cut_copy(src_mcap, dst_dir, fraction):
    data = src_mcap.read_bytes()
    cut = int(len(data) * fraction)
    dst_dir.mkdir()
    (dst_dir / src_mcap.name).write_bytes(data[:cut])
    return cut


@pytest.fixture(scope='module')
def full_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('full') / 'bag'
    write_bag(path, n=3000, compression='zstd', chunk_size=32 * 1024)
    return path


@pytest.mark.parametrize('fraction', [0.7, 0.3, 0.97])
def test_truncated_bag_repaired(full_bag, tmp_path, fraction):
    mcap = full_bag / 'bag_0.mcap'
    broken = tmp_path / 'broken'
    cut = cut_copy(mcap, broken, fraction)
    expected = messages_in_complete_chunks(mcap, cut)
    assert expected > 0
    assert not (broken / 'metadata.yaml').exists()

    assert repair.repair_main([str(broken)]) == 0
    meta = yaml.safe_load((broken / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['message_count'] == expected
    assert (broken / ('bag_0.mcap' + repair.TRUNCATED_SUFFIX)).exists()

    messages, types = rosbags_messages(broken)
    assert sum(len(m) for m in messages.values()) == expected
    assert types['/hydro/state'] == 'std_msgs/msg/Float64MultiArray'
    states = messages['/hydro/state']
    assert [int(m.data[0]) for m in states] == list(range(len(states)))  # a gap-free prefix
    assert list(states[-1].data) == list(state_msg(len(states) - 1).data)
    with open(broken / 'bag_0.mcap', 'rb') as stream:  # rewritten file is properly closed
        summary = make_reader(stream).get_summary()
    assert summary.statistics.message_count == expected
    assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
    assert repair.repair_main([str(broken)]) == 0  # idempotent
    assert len(list(reader.read_messages(broken))) == expected


def test_reader_reads_unrepaired_truncated_file(full_bag, tmp_path):
    mcap = full_bag / 'bag_0.mcap'
    cut = cut_copy(mcap, tmp_path / 'raw', 0.5)
    items = list(reader.read_messages(tmp_path / 'raw'))
    assert len(items) == messages_in_complete_chunks(mcap, cut)
    times = [m.log_time_ns for m in items]
    assert times == sorted(times)


def test_metadata_only_repair_of_complete_bag(full_bag, tmp_path):
    bag = tmp_path / 'bag'
    bag.mkdir()
    (bag / 'bag_0.mcap').write_bytes((full_bag / 'bag_0.mcap').read_bytes())
    result = repair.repair(bag)
    assert result.scan.complete and not result.rewritten
    original = yaml.safe_load((full_bag / 'metadata.yaml').read_text())
    rebuilt = yaml.safe_load((bag / 'metadata.yaml').read_text())
    for info in (original, rebuilt):
        info['rosbag2_bagfile_information'].pop('custom_data')
    assert rebuilt == original
    assert sorted(os.listdir(bag)) == ['bag_0.mcap', 'metadata.yaml']


def test_no_rewrite_leaves_file(full_bag, tmp_path):
    mcap = full_bag / 'bag_0.mcap'
    cut = cut_copy(mcap, tmp_path / 'b', 0.6)
    assert repair.repair_main([str(tmp_path / 'b'), '--no-rewrite']) == 0
    assert os.path.getsize(tmp_path / 'b' / 'bag_0.mcap') == cut
    meta = yaml.safe_load((tmp_path / 'b' / 'metadata.yaml').read_text())
    assert meta['rosbag2_bagfile_information']['message_count'] == \
        messages_in_complete_chunks(mcap, cut)


def test_info_main(full_bag, tmp_path, capsys):
    assert repair.info_main([str(full_bag)]) == 0
    out = capsys.readouterr().out
    assert 'Messages:          6300' in out
    assert 'Topic: /hydro/state | Type: std_msgs/msg/Float64MultiArray | Count: 3000' in out
    cut_copy(full_bag / 'bag_0.mcap', tmp_path / 'raw', 0.5)
    assert repair.info_main([str(tmp_path / 'raw')]) == 0
    assert 'no metadata.yaml' in capsys.readouterr().out
    assert repair.repair_main([str(tmp_path / 'missing')]) == 1


def test_full_disk_bag_repairs_elsewhere_not_in_place(tmp_path, capsys):
    """A bag written until a 2 MiB tmpfs is full: the file is valid up to its last complete
    chunk; repair in place fails with a clear message and leaves no .repair-tmp; repair
    --out OTHER_DIR on another disk gives a readable bag."""
    from full_disk import small_tmpfs
    from rclpy.serialization import serialize_message

    from hydro_ftc.bag.writer import BagWriteError, BagWriter
    with small_tmpfs(tmp_path / 'small') as mnt:
        bag_dir = mnt / 'bag'
        bag = BagWriter(bag_dir, chunk_size=64 * 1024)
        bag.add_topic('/hydro/state', 'std_msgs/msg/Float64MultiArray')
        k = 0
        with pytest.raises(BagWriteError) as err:
            while k < 200_000:
                bag.write('/hydro/state', serialize_message(state_msg(k)), k * 1_000_000)
                k += 1
                if k % 1000 == 0:  # on disk now; once the writer failed, flush() raises
                    while not bag.flush(0.05):
                        pass
        assert err.value.disk_full
        with pytest.raises(BagWriteError):
            bag.close()
        before = sorted(os.listdir(bag_dir))
        size = os.path.getsize(bag_dir / 'bag_0.mcap')

        assert repair.repair_main([str(bag_dir)]) == 1
        text = capsys.readouterr().err
        assert 'No space left on device' in text and '--out' in text
        assert sorted(os.listdir(bag_dir)) == before  # no .repair-tmp, nothing changed
        assert os.path.getsize(bag_dir / 'bag_0.mcap') == size

        assert repair.repair_main([str(bag_dir), '--out', str(tmp_path / 'fixed')]) == 0
        messages, _ = rosbags_messages(tmp_path / 'fixed')
        states = messages['/hydro/state']
        assert len(states) > 1000
        assert [int(m.data[0]) for m in states] == list(range(len(states)))
        assert repair.repair_main([str(bag_dir), '--out', str(tmp_path / 'fixed')]) == 1
