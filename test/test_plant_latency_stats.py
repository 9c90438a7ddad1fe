"""The plant's latency statistics (pure Python for the 1 kHz loop) equal numpy's."""
import numpy as np
import pytest

from hydro_ftc.graph_env import apply_to_current_process

apply_to_current_process()
from hydro_ftc.ros.plant_node import latency_stats_ms  # noqa: E402


@pytest.mark.parametrize('n', [1, 2, 3, 10, 250, 1001])
def test_latency_stats_equal_numpy(n):
    x = np.random.default_rng(n).exponential(3e-4, n)
    got = latency_stats_ms(x)
    assert got['median'] == pytest.approx(np.median(x) * 1e3, rel=1e-12)
    assert got['p99'] == pytest.approx(np.percentile(x, 99) * 1e3, rel=1e-12)
    assert got['max'] == x.max() * 1e3


def test_latency_stats_of_nothing():
    assert latency_stats_ms(np.empty(0)) == {'median': None, 'p99': None, 'max': None}
