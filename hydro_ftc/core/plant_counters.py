"""The plant node's run bookkeeping (:class:`PlantCounters`): what it counts per sample, its
end-of-run summary and the windows of its ``/diagnostics`` task - pure, no ROS; the node
(:mod:`hydro_ftc.ros.plant_node`) feeds it and publishes what it returns."""
from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from .timing import Ring, latency_stats_ms

STATS_CAPACITY = 600_000
"""Latency / lateness samples kept for the statistics (a ring: 10 min at 1 kHz)."""
MISSES_KEPT = 10_000
"""realtime: skips kept (sample, periods skipped); the summary lists the first 200."""
PUB_TIMES = 4096
"""Publish times kept, by sample index modulo this (a command answers a recent state)."""


class Window(NamedTuple):
    """What changed since the previous :meth:`PlantCounters.window`."""

    latency_ms: dict      # latency_stats_ms of the commands received in the window
    ticks_missed: int     # realtime: periods skipped
    commands_late: int    # realtime: command k not there when sample k+1 was due
    rtf: float            # simulated over wall time (0.0 for an empty window)


class PlantCounters:
    """Counters, rings and marks of one run: ``published`` samples, ``stale_commands``,
    ``ticks_missed`` and ``commands_late`` (realtime), the state -> command ``latency`` and
    the timer's lateness ``tick_late`` (s, :class:`~hydro_ftc.core.timing.Ring`), the skips
    ``miss_at`` and the run's start ``t_start`` (a monotonic time, None before it).

    >>> c = PlantCounters(now=99.0, capacity=10)
    >>> c.start(now=100.0); c.published_at(0, now=100.0); c.command(0, now=100.002)
    >>> c.summary(k=1, T=0.001, now=101.0)['steps_per_s'], c.latency.count
    (1.0, 1)
    """

    def __init__(self, now: float, capacity: int = STATS_CAPACITY) -> None:
        self.published = 0
        self.stale_commands = 0
        self.ticks_missed = 0        # samples never published (timer ran late), realtime
        self.commands_late = 0       # command k not there when sample k+1 was due, realtime
        self.latency = Ring(capacity)
        self.tick_late = Ring(capacity)  # realtime: timer callback - due time, s
        self.pub_time = np.zeros(PUB_TIMES)  # publish time of sample k at k % PUB_TIMES
        self.miss_at: list[tuple[int, int]] = []  # realtime: (sample, periods skipped)
        self.t_start: float | None = None
        self._mark = (0, 0, 0, 0, now)  # latency count, missed, late, k, monotonic time

    def start(self, now: float) -> None:
        """The run starts at ``now`` (monotonic s): the summary's wall time from here."""
        self.t_start = now

    def published_at(self, k: int, now: float) -> None:
        """State ``k`` went out at ``now``."""
        self.pub_time[k % PUB_TIMES] = now
        self.published += 1

    def command(self, k: int, now: float) -> None:
        """A valid command of sample ``k`` came at ``now``: its round trip."""
        self.latency.add(now - self.pub_time[k % PUB_TIMES])

    def tick(self, k: int, due: int, late_s: float, answered: bool) -> None:
        """realtime: the timer found sample ``due`` due at sample ``k`` (``due > k``),
        ``late_s`` after its time; ``answered``: the command of sample ``k`` had come."""
        self.tick_late.add(late_s)
        if due - k > 1 and len(self.miss_at) < MISSES_KEPT:
            self.miss_at.append((k, due - k - 1))
        if not answered:
            self.commands_late += 1
        self.ticks_missed += due - k - 1

    def window(self, k: int, T: float, now: float) -> Window:
        """The counts since the previous call (or the construction) at sample ``k``, control period
        ``T``; the next window starts here."""
        count, missed0, late0, k0, w0 = self._mark
        rtf = (k - k0) * T / (now - w0) if now > w0 else 0.0
        out = Window(latency_stats_ms(self.latency.since(count)), self.ticks_missed - missed0,
                     self.commands_late - late0, rtf)
        self._mark = (self.latency.count, self.ticks_missed, self.commands_late, k, now)
        return out

    def summary(self, k: int, T: float, now: float) -> dict[str, Any]:
        """The run's timing summary at sample ``k`` (run.json's ``plant_summary`` takes these
        keys; the node adds the run's identity, traffic and watchdog)."""
        wall = (now - self.t_start) if self.t_start else 0.0
        sim = k * T
        return {'samples': k, 'published': self.published, 'sim_s': sim, 'wall_s': wall,
                'steps_per_s': k / wall if wall > 0 else None,
                'rtf': sim / wall if wall > 0 else None,
                'ticks_missed': self.ticks_missed, 'commands_late': self.commands_late,
                'commands_received': self.latency.count, 'stale_commands': self.stale_commands,
                'ticks_on_time_pct': (100.0 * self.published / k) if k else None,
                'latency_ms': latency_stats_ms(self.latency.values()),
                'tick_late_ms': latency_stats_ms(self.tick_late.values()),
                'skips': [list(m) for m in self.miss_at[:200]]}
