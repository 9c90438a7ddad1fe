"""Offline closed-loop simulation of a scenario (no ROS import).

The per-sample protocol is :class:`hydro_ftc.core.engine.ClosedLoop` (the node graph runs the same
stages, one per process, sample for sample); :func:`simulate` steps it over the whole
scenario and returns the trace (:data:`hydro_ftc.core.topics.TRACE_FIELDS`) and its metrics.
"""
from __future__ import annotations

import time
from typing import TYPE_CHECKING, Callable, Optional, Tuple

import numpy as np

from .engine import ClosedLoop, trace_row
from .metrics import compute_metrics
from .topics import TRACE_FIELDS

if TYPE_CHECKING:
    from .params import Scenario


def scenario_info(scenario: Scenario) -> dict:
    """What :func:`~hydro_ftc.core.metrics.compute_metrics` needs besides the trace."""
    return {'t_f_s': scenario.fault.t_f_s, 'ct': scenario.fault.ct,
            'period_s': scenario.sim.control_period_s}


def simulate(scenario: Scenario, progress: Optional[Callable[[float, bool], None]] = None,
             compiled: Optional[bool] = None) -> Tuple[dict, dict]:
    """Run ``scenario``; return ``(trace, metrics)`` (trace: dict of numpy arrays).
    ``compiled``: the compiled steps or the Python ones (default: the nodes' path,
    :func:`hydro_ftc.core.engine.compiled_by_default`)."""
    loop = ClosedLoop(scenario, compiled)
    n = scenario.n_samples
    rows = np.empty((n, len(TRACE_FIELDS)))
    wall0 = time.perf_counter()
    for k in range(n):
        records = loop.step()
        rows[k] = trace_row(records)
        if progress is not None and k % 1000 == 0:
            progress(records[0].t_s, records[3].i_m > 0.5)
    wall = time.perf_counter() - wall0
    trace = {name: rows[:, i] for i, name in enumerate(TRACE_FIELDS)}
    metrics = compute_metrics(trace, scenario_info(scenario))
    metrics['wall_seconds'] = wall
    metrics['scenario'] = scenario.name
    metrics['controller'] = scenario.design.controller
    return trace, metrics

