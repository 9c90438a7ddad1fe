"""Confidence bounds behind the numbers a campaign states (no ROS, no scipy).

* :func:`binomial_interval` - exact (Clopper-Pearson) two-sided interval of a proportion k/n,
  e.g. P_D of a leak level; :func:`binomial_upper` the one-sided upper bound (P_FA).
* :func:`poisson_rate_upper` - exact one-sided upper bound of an event rate from k events in an
  exposure (false alarms per hour: 0 events in T hours gives 2.996 / T).
* :func:`crossing` - where a curve over leak sizes reaches a probability and stays there,
  interpolated linearly in log(leak) between the two levels that bracket it (the smallest
  detectable leak; its confidence interval is the crossing of the interval's bounds).

All bounds are found by bisection on the exact distribution functions (math.lgamma), to 1e-12.
"""
from __future__ import annotations

import math
from typing import Callable

CONFIDENCE = 0.95
"""Confidence level of every bound a campaign states."""


def _binom_cdf(k: int, n: int, p: float) -> float:
    """P(X <= k), X ~ Binomial(n, p)."""
    if k < 0:
        return 0.0
    if k >= n:
        return 1.0
    if p <= 0.0:
        return 1.0
    if p >= 1.0:
        return 0.0
    lp, lq = math.log(p), math.log1p(-p)
    lg = math.lgamma(n + 1)
    return min(1.0, sum(math.exp(lg - math.lgamma(i + 1) - math.lgamma(n - i + 1) + i * lp
                                 + (n - i) * lq) for i in range(k + 1)))


def _poisson_cdf(k: int, lam: float) -> float:
    """P(X <= k), X ~ Poisson(lam)."""
    if lam <= 0.0:
        return 1.0
    return min(1.0, sum(math.exp(i * math.log(lam) - lam - math.lgamma(i + 1))
                        for i in range(k + 1)))


def _bisect(f: Callable[[float], float], lo: float, hi: float, target: float,
            decreasing: bool = True, iters: int = 200) -> float:
    """x in [lo, hi] with f(x) = target for a monotone f."""
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        above = f(mid) > target
        if above == decreasing:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-12 * max(1.0, abs(hi)):
            break
    return 0.5 * (lo + hi)


def binomial_upper(k: int, n: int, conf: float = CONFIDENCE) -> float | None:
    """One-sided upper bound of p from k successes in n trials (None for n = 0)."""
    if not n:
        return None
    if k >= n:
        return 1.0
    return _bisect(lambda p: _binom_cdf(k, n, p), 0.0, 1.0, 1.0 - conf)


def binomial_interval(k: int, n: int, conf: float = CONFIDENCE) -> tuple[float, float] | None:
    """Two-sided exact (Clopper-Pearson) interval (lo, hi) of p from k of n (None for n = 0)."""
    if not n:
        return None
    a = (1.0 - conf) / 2.0
    lo = 0.0 if k <= 0 else _bisect(lambda p: 1.0 - _binom_cdf(k - 1, n, p), 0.0, 1.0, a,
                                    decreasing=False)
    hi = 1.0 if k >= n else _bisect(lambda p: _binom_cdf(k, n, p), 0.0, 1.0, a)
    return lo, hi


def poisson_rate_upper(k: int, exposure: float, conf: float = CONFIDENCE) -> float | None:
    """One-sided upper bound of an event rate from k events in ``exposure`` (None if 0)."""
    if not exposure or exposure <= 0:
        return None
    hi = max(10.0, 3.0 * (k + 1) + 10.0 * math.sqrt(k + 1))
    return _bisect(lambda lam: _poisson_cdf(k, lam), 0.0, hi, 1.0 - conf) / exposure


def crossing(xs: list[float], ys: list[float], level: float) -> tuple[float | None, str]:
    """Smallest x at which the curve (xs ascending, > 0) reaches ``level`` and stays at or above
    it for every larger x, interpolated in log(x) between the bracketing points.

    Returns ``(x, where)``: where = 'interpolated', 'at_or_below_grid' (the smallest x already
    reaches it; x is that point) or 'above_grid' (the largest x does not; x None)."""
    pts = [(x, y) for x, y in zip(xs, ys) if x is not None and x > 0 and y is not None]
    if not pts or pts[-1][1] + 1e-12 < level:
        return None, 'above_grid'
    i = len(pts) - 1
    while i > 0 and pts[i - 1][1] + 1e-12 >= level:
        i -= 1
    if i == 0:
        return pts[0][0], 'at_or_below_grid'
    (x0, y0), (x1, y1) = pts[i - 1], pts[i]
    f = (level - y0) / (y1 - y0) if y1 != y0 else 1.0
    return math.exp(math.log(x0) + f * (math.log(x1) - math.log(x0))), 'interpolated'
