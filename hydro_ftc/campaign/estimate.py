"""The time estimate ``hydro-ftc campaign SPEC --dry-run`` prints (no ROS import).

A campaign's work is its scenario-seconds (:func:`hydro_ftc.campaign.expand.scenario_seconds`);
its time here is that divided by the throughput measured on the project's 2-vCPU development
VM (docs/campaigns.md "Speed": the compiled core through the real campaign path, noise on),
given as a range from the loaded to the quiet machine, plus the compiled core's start (a cold
numba cache compiles for ~20 s first). It is an estimate from those figures, not a
measurement of this spec, and it says so; a machine with other cores or another load differs.
"""
from __future__ import annotations

import math
from typing import Optional, Tuple

MEASURED_SCENARIO_S_PER_S = {1: (277.0, 1014.0), 2: (301.0, 1930.0)}
"""Scenario-seconds per second by ``--workers`` (1; 2 and more), (slowest, fastest), measured
on the 2-vCPU development VM (docs/campaigns.md "Speed"): the slowest are of the loaded
machine before issue 32 (1 worker, batch 16-64: 277; 2 workers: 301, false_alarms.yaml), the
fastest the headline of its fourth pass on a quiet machine, isolation on (1 worker 1,014, 2
workers 1,930: ``bench_campaign.py``). More workers than the VM's 2 cores gain nothing there."""
START_S = (1.0, 4.0)
"""Seconds each worker needs to load the compiled core from a warm numba cache (fastest,
slowest seen)."""
COMPILE_S = 20.0
"""Seconds the first use compiles the core with a cold numba cache (~20 s on the VM)."""
SOURCE = 'measured on the 2-vCPU development VM, docs/campaigns.md "Speed"'


def _clock(seconds: float) -> str:
    """``57 s``, ``1 min 28 s``, ``2 h 05 min``."""
    s = int(math.ceil(seconds))
    if s < 60:
        return f'{s} s'
    if s < 3600:
        return f'{s // 60} min {s % 60:02d} s'
    return f'{s // 3600} h {s % 3600 // 60:02d} min'


def estimate_s(scenario_seconds: float, workers: int = 1, cold: bool = False
               ) -> Tuple[float, float]:
    """(shortest, longest) wall seconds for ``scenario_seconds`` of runs with ``workers``
    processes: the quiet and the loaded measured throughput, plus the core's start."""
    loaded, quiet = MEASURED_SCENARIO_S_PER_S[min(max(workers, 1), 2)]
    start = (COMPILE_S, COMPILE_S + START_S[1]) if cold else START_S
    return scenario_seconds / quiet + start[0], scenario_seconds / loaded + start[1]


def estimate_text(scenario_seconds: float, workers: int = 1, scheduler: Optional[str] = None,
                  core: Optional[str] = None, cold: bool = False) -> str:
    """The dry run's estimate line (after ``hydro-ftc campaign: NAME: ``)."""
    work = f'{scenario_seconds:,.0f} scenario-seconds'
    if scheduler or core == 'reference':
        why = 'a Dask cluster' if scheduler else '--core reference (simulate() per run)'
        return f'{work}; no time estimate for {why}: the measured figures are of the ' \
               f'compiled core on this kind of machine ({SOURCE})'
    lo, hi = estimate_s(scenario_seconds, workers, cold)
    loaded, quiet = MEASURED_SCENARIO_S_PER_S[min(max(workers, 1), 2)]
    n = f'{workers} worker{"" if workers == 1 else "s"}'
    extra = '; includes ~20 s to compile the core (cold numba cache)' if cold else ''
    more = ' (more workers than 2 cores gain nothing on it)' if workers > 2 else ''
    return (f'{work}; estimated time with {n}: {_clock(lo)} to {_clock(hi)} (an estimate, at '
            f'{loaded:.0f}-{quiet:.0f} scenario-seconds per second {SOURCE}{more}{extra})')
