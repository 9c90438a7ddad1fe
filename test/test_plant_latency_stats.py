"""The plant's latency statistics (pure Python for the 1 kHz loop, hydro_ftc.core.timing) equal
numpy's; the ring keeps the newest values."""
import numpy as np
import pytest

from hydro_ftc.core.timing import Ring, latency_stats_ms


@pytest.mark.parametrize('n', [1, 2, 3, 10, 250, 1001, 30_000])  # 30,000: numpy's branch
def test_latency_stats_equal_numpy(n):
    x = np.random.default_rng(n).exponential(3e-4, n)
    got = latency_stats_ms(x)
    assert got['median'] == pytest.approx(np.median(x) * 1e3, rel=1e-12)
    assert got['p99'] == pytest.approx(np.percentile(x, 99) * 1e3, rel=1e-12)
    assert got['max'] == x.max() * 1e3


def test_latency_stats_of_nothing():
    assert latency_stats_ms(np.empty(0)) == {'median': None, 'p99': None, 'max': None}


def test_ring_keeps_the_newest_values_in_order():
    ring = Ring(4)
    for x in range(6):
        ring.add(float(x))
    assert ring.count == 6
    assert ring.values().tolist() == [2.0, 3.0, 4.0, 5.0]
    assert ring.since(4).tolist() == [4.0, 5.0]
    assert ring.since(0).tolist() == [2.0, 3.0, 4.0, 5.0]   # older ones are gone
    assert ring.since(6).tolist() == []
