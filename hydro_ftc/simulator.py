"""Offline closed-loop simulation of a scenario (no ROS import).

The per-sample protocol is :class:`hydro_ftc.engine.ClosedLoop` (the node graph runs the same
stages, one per process, sample for sample); :func:`simulate` steps it over the whole
scenario and returns the trace (:data:`hydro_ftc.topics.TRACE_FIELDS`) and its metrics.
"""
from __future__ import annotations

import time

import numpy as np

from .engine import ClosedLoop, cached_trajectory, trace_row  # noqa: F401 (re-export)
from .metrics import compute_metrics
from .topics import TRACE_FIELDS


def scenario_info(scenario):
    """What :func:`~hydro_ftc.metrics.compute_metrics` needs besides the trace."""
    return {'t_f_s': scenario.fault.t_f_s, 'ct': scenario.fault.ct,
            'period_s': scenario.sim.control_period_s}


def simulate(scenario, progress=None):
    """Run ``scenario``; return ``(trace, metrics)`` (trace: dict of numpy arrays)."""
    loop = ClosedLoop(scenario)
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


def build_components(scenario):
    """(plant, controller, detector, trajectory) of the stages of a :class:`ClosedLoop`
    (for benchmarks that time one component)."""
    loop = ClosedLoop(scenario)
    return (loop.plant.plant, loop.controller.controller, loop.detector.detector,
            loop.controller.trajectory)


def plant_truth(plant):
    """(q_leak_lpm, fault_leak_lpm, ct_true, eta) of a plant at its current time
    (transitional: analysis is moving to the recorded truth)."""
    from .plant import M3PS_TO_LPM, fault_profile, signed_sqrt
    y, v, p1, p2, _, _ = plant.x
    eta = fault_profile(plant.t_s, plant.fault)
    flow = eta * plant.fault.ct * signed_sqrt(p1 - p2, plant.params.orifice_reg_pa)
    return plant.leak_flow_m3ps() * M3PS_TO_LPM, flow * M3PS_TO_LPM, plant.fault.ct, eta
