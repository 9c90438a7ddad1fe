"""hydro_ftc/bag/reader.py: log-time order across overlapping chunks, memory of one chunk."""
import random

from hydro_ftc.bag import cdr
from hydro_ftc.bag.reader import read_messages
from hydro_ftc.bag.writer import BagWriter

QOS = {'history': 'keep_last', 'depth': 10, 'reliability': 'reliable', 'durability': 'volatile'}


def test_messages_come_in_log_time_order_across_overlapping_chunks(tmp_path):
    """Log times that go back a little (as a recorder's different topics do) overlap every
    chunk boundary, and now and then a message far behind: the reader sorts them all."""
    rng = random.Random(3)
    times = []
    with BagWriter(tmp_path / 'bag', chunk_size=4096) as bag:
        bag.add_topic('/a', 'std_msgs/msg/Float64', QOS)
        bag.add_topic('/b', 'std_msgs/msg/Float64', QOS)
        for k in range(20000):
            t = k * 1000 + rng.randint(-3000, 3000)
            if k % 997 == 0:
                t -= 200_000   # a message logged 200 samples late
            times.append(t)
            bag.write('/a' if k % 2 else '/b', cdr.encode_float64(float(k)), max(t, 0))
    got = [m.log_time_ns for m in read_messages(tmp_path / 'bag')]
    assert len(got) == len(times)
    assert got == sorted(max(t, 0) for t in times)
