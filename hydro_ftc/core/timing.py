"""Loop-timing statistics of the realtime plant (no ROS import): a fixed-capacity ring of
samples and their median / p99 / max in milliseconds (:func:`latency_stats_ms`)."""
from __future__ import annotations

from typing import Dict, Optional, Sequence, Union

import numpy as np

NUMPY_FROM = 20_000
"""From this many values on :func:`latency_stats_ms` takes numpy's percentiles."""


def latency_stats_ms(values: Union[Sequence[float], np.ndarray]) -> Dict[str, Optional[float]]:
    """``{median, p99, max}`` in ms of an array of seconds (None when empty).

    Percentiles interpolate linearly between order statistics (numpy's default method). Plain
    Python on purpose: the plant computes this every diagnostics period inside the 1 kHz loop,
    where ``np.median`` + ``np.percentile`` of a 250-sample window took 0.5-1 ms of the loop's
    thread (a sorted list: ~20 us). From :data:`NUMPY_FROM` values on, numpy's (the same
    interpolation): sorting a list of a whole run (600,000 floats, the end line of the live
    adapter) took 0.3-0.9 s, numpy's 35-60 ms.
    """
    n = len(values)
    if n == 0:
        return {'median': None, 'p99': None, 'max': None}
    if n >= NUMPY_FROM:
        arr = np.asarray(values, dtype=float)
        med, p99 = np.percentile(arr, [50.0, 99.0])
        return {'median': float(med) * 1e3, 'p99': float(p99) * 1e3,
                'max': float(arr.max()) * 1e3}
    xs = sorted(values.tolist() if hasattr(values, 'tolist') else values)

    def quantile(q: float) -> float:
        pos = q * (n - 1)
        lo = int(pos)
        hi = min(lo + 1, n - 1)
        return xs[lo] + (xs[hi] - xs[lo]) * (pos - lo)
    return {'median': quantile(0.5) * 1e3, 'p99': quantile(0.99) * 1e3, 'max': xs[-1] * 1e3}


class Ring:
    """Fixed-capacity float ring: ``add``; ``count`` ever added; ``since(i)`` values added
    since count ``i`` (at most the capacity); ``values()`` all kept, oldest first."""

    def __init__(self, capacity: int) -> None:
        # written once here (not np.empty): the pages are resident from the start, so RSS
        # does not creep while the ring fills (+9.6 MB over the first 10 min in the soak)
        self.buf = np.full(max(int(capacity), 1), np.nan)
        self.count = 0

    def add(self, x: float) -> None:
        self.buf[self.count % len(self.buf)] = x
        self.count += 1

    def since(self, i: int) -> np.ndarray:
        cap = len(self.buf)
        i = max(i, self.count - cap)
        if i >= self.count:
            return self.buf[:0]
        a, b = i % cap, self.count % cap
        return self.buf[a:b] if a < b else np.concatenate((self.buf[a:], self.buf[:b]))

    def values(self) -> np.ndarray:
        return self.since(0)
