"""A reliable sample lost on UDP loopback at the end of a writer's stream is repaired before the
writer leaves (the graph tests' "tail loss", docs/notes.md §4 "Tests").

The writer of ``benchmarks/bench_reliable_repair.py`` publishes 2000 states in bursts of 200 at
1 kHz into a reader whose UDP receive buffer is 16 KiB, so every burst, the last one included,
overflows it; then it waits for its acknowledgements for 1 s (half of what the nodes wait) and
exits. With Fast DDS's default 3 s heartbeat period the samples lost in the last burst were not
repaired in that second (ebe8f36: 2 of 2 runs lost the last 175 samples, ``acked`` false); with
the project profile's 100 ms heartbeat every sample arrives."""
import sys


from graph_support import ROOT


def test_a_sample_lost_in_the_last_burst_is_repaired_before_the_writer_leaves():
    sys.path.insert(0, str(ROOT / 'benchmarks'))
    try:
        import bench_reliable_repair as bench
    finally:
        sys.path.remove(str(ROOT / 'benchmarks'))
    r = bench.measure(samples=2000, rate_hz=1000.0, burst=200, reader_rcvbuf=16384,
                      ack_wait_s=1.0)
    assert r['rcvbuf_errors'] > 0, f'no datagram was lost, nothing was tested: {r}'
    assert r['acked'], f'the writer left with unacknowledged samples: {r}'
    assert r['received'] == r['samples'] and r['missing_tail'] == 0, r
