"""Batched simulation core: the metrics of many scenarios, compiled (no ROS import).

One implementation of each equation: the functions of :mod:`hydro_ftc.core.plant`,
:mod:`~hydro_ftc.core.controller`, :mod:`~hydro_ftc.core.detector`,
:mod:`~hydro_ftc.core.trajectory` and
:mod:`~hydro_ftc.core.sensors` are compiled here *from their own code objects* with numba
(:func:`compiled_core`: each function is re-created with a globals table in which the names it
calls resolve to the compiled versions, then ``numba.njit``-ed). Nothing is rewritten; the
scalar Python path (the nodes, :func:`hydro_ftc.core.simulator.simulate`) and this path run the same
source. The parameter dataclasses are passed as NamedTuples with the same field names.

:func:`run_compiled` is the closed loop of :class:`hydro_ftc.core.engine.ClosedLoop` over a whole
run - sample k: measure x_k, detector on x_k, controller on x_k and I_m(k-1), hold u_k over
[t_k, t_k+1) - written as one compiled loop that fills the trace rows
(:data:`hydro_ftc.core.topics.TRACE_FIELDS`). The equality of the two paths is a test
(``test/test_batch.py``: every trace field and every metric of simulate() to 1e-9, noise on and
off, every fault case).

:func:`simulate_batch` runs a list of scenarios in this process (compiling once, ~10-20 s the
first time in a process; numba's on-disk cache makes later processes start in ~1 s) and
returns their metrics (:func:`hydro_ftc.core.metrics.compute_metrics`, the same function the
simulator and the bag analysis use). Parallelism across processes or hosts is the campaign
runner's (``hydro_ftc.campaign``).
"""
from __future__ import annotations

import hashlib
import inspect
import math
import os
import types
from collections import namedtuple
from dataclasses import asdict, fields
from pathlib import Path
from typing import Dict, List, Sequence

import numpy as np

from . import controller, detector, plant, sensors, topics, trajectory
from .controller import DesignModel
from .detector import decay_rate
from .metrics import compute_metrics
from .params import FaultParams, PlantParams, Scenario, SensorParams, TrajectoryParams
from .sensors import NOISE_CHANNELS, sensors_enabled

SOURCE_FUNCTIONS = (
    plant.signed_sqrt, plant.stribeck_friction_n, plant.friction_n, plant.fault_profile,
    plant.fault_leak_flow_m3ps, plant.leakage_flow_m3ps, plant.valve_flows_m3ps,
    plant.external_force_n, plant.derivative, plant.rk4_step, plant.saturate,
    controller.projection, controller.friction_shape, controller.backstepping_errors,
    controller.model_terms, controller.input_gain, controller.lyapunov_v3,
    controller.control_law, detector.threshold_vr, detector.initial_detector_state,
    detector.detector_update,
    trajectory.paper_trajectory, trajectory.ramp_hold_reference, trajectory.reference,
    sensors.quantise, sensors.initial_estimator_state, sensors.measure,
)
"""The core functions the compiled loop uses, compiled from their own code."""

TRACE_COLUMNS = namedtuple('TraceColumns', topics.TRACE_FIELDS)(*range(len(topics.TRACE_FIELDS)))
"""Column index of every trace field (passed to the compiled loop, not baked into it)."""
N_FIELDS = len(topics.TRACE_FIELDS)

_CORE: Dict[str, object] = {}


def compiled_core() -> Dict[str, object]:
    """``{name: numba dispatcher}`` of :data:`SOURCE_FUNCTIONS` and :func:`run_compiled`."""
    if _CORE:
        return _CORE
    import numba

    numba.config.CACHE_DIR = str(cache_dir())
    # __name__: numba's cache pickles a function's environment by module name
    table: Dict[str, object] = {'math': math, 'M3PS_TO_LPM': plant.M3PS_TO_LPM,
                                '__name__': __name__}
    for f in SOURCE_FUNCTIONS + (run_compiled,):
        clone = types.FunctionType(f.__code__, table, f.__name__, f.__defaults__)
        table[f.__name__] = numba.njit(cache=True, nogil=True)(clone)
    _CORE.update(table)
    return _CORE


def cache_dir() -> Path:
    """numba's on-disk cache for this exact source: a directory named by a hash of every
    compiled function's source and the numba version (numba keys its cache on each function's
    own file only, so a change in a callee in another module would otherwise load a stale
    compiled caller)."""
    import numba

    h = hashlib.sha256(numba.__version__.encode())
    for f in SOURCE_FUNCTIONS + (run_compiled,):
        h.update(inspect.getsource(f).encode())
    h.update(repr(plant.M3PS_TO_LPM).encode())
    base = Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache')
    return base / 'hydro_ftc' / f'numba-{h.hexdigest()[:16]}'


def _fields_of(cls):
    return [f.name for f in fields(cls)]


# NamedTuples with the fields of the parameter dataclasses - what numba compiles against.
# Module-level classes (not made on the fly), so that numba's on-disk cache recognises them.
PlantRec = namedtuple('PlantRec', _fields_of(PlantParams))
FaultRec = namedtuple('FaultRec', _fields_of(FaultParams))
DesignRec = namedtuple('DesignRec', _fields_of(DesignModel))
TrajRec = namedtuple('TrajRec', _fields_of(TrajectoryParams))
SensorRec = namedtuple('SensorRec', _fields_of(SensorParams))


def _record(obj, cls):
    """``obj`` (a parameter dataclass) as the NamedTuple ``cls``."""
    return cls(**asdict(obj))


def run_compiled(p, fault, dm, lam, eps, persistence_s, latch, gap_holdoff_s, tp, sp,
                 sensors_on, period_s, noise, c, out):
    """The closed loop over ``len(out)`` samples; row k of ``out`` = the trace row of sample k.

    Same order as :meth:`hydro_ftc.core.engine.ClosedLoop.step` (compiled by
    :func:`compiled_core`). ``c``: the column of each trace field (:data:`TRACE_COLUMNS`).
    """
    n = out.shape[0]
    x = (p.y0_m, p.v0_mps, p.p1_0_pa, p.p2_0_pa, 0.0, 0.0)
    u_applied = 0.0
    theta = 0.0
    flag_prev = False
    det_state = initial_detector_state(0.0)  # noqa: F821 (compiled table)
    est = initial_estimator_state()  # noqa: F821
    for k in range(n):
        t = k * period_s
        y, v, p1, p2, xv, _ = x
        a = derivative(t, x, u_applied, p, fault)[1]  # noqa: F821 (compiled table)
        ym, vm, am, p1m, p2m = y, v, a, p1, p2
        if sensors_on:
            ym, vm, am, p1m, p2m, est = measure(sp, period_s, y, v, a, p1, p2,  # noqa: F821
                                                noise[k], est)
        ref = reference(tp, t)  # noqa: F821
        v3, vr, i_m, residual, raw, no_dec, det_state = detector_update(  # noqa: F821
            dm, lam, eps, persistence_s, latch, gap_holdoff_s, period_s, det_state, ref, t,
            ym, vm, p1m, p2m, 0)
        u, u_unsat, z1, z2, z3, theta_used, active, leak, theta = control_law(  # noqa: F821
            dm, ref, ym, vm, am, p1m, p2m, theta, flag_prev, period_s)
        eta = fault_profile(t, fault) if fault.ct > 0.0 else 0.0  # noqa: F821
        row = out[k]
        row[c.sample] = k
        row[c.t_s] = t
        row[c.y_m] = ym
        row[c.v_mps] = vm
        row[c.a_mps2] = am
        row[c.p1_pa] = p1m
        row[c.p2_pa] = p2m
        row[c.xv_a] = xv
        row[c.u_v] = u
        row[c.y_ref_m] = ref[0]
        row[c.theta_hat] = theta_used
        row[c.leak_lpm_est] = leak
        row[c.z1_m] = z1
        row[c.z2_mps] = z2
        row[c.z3_n] = z3
        row[c.u_unsat_v] = u_unsat
        row[c.ftc_active] = 1.0 if active else 0.0
        row[c.v3] = v3
        row[c.vr] = vr
        row[c.i_m] = 1.0 if i_m else 0.0
        row[c.residual] = residual
        row[c.raw_violation] = 1.0 if raw else 0.0
        row[c.no_decision] = 1.0 if no_dec else 0.0
        row[c.q_leak_lpm] = (leakage_flow_m3ps(p1, p2, t, p, fault)  # noqa: F821
                             * M3PS_TO_LPM)  # noqa: F821
        row[c.fault_leak_lpm] = (fault_leak_flow_m3ps(p1, p2, t, p, fault)  # noqa: F821
                                * M3PS_TO_LPM)  # noqa: F821
        row[c.ct_true] = fault.ct
        row[c.mu_true] = fault.mu
        row[c.t_f_s] = fault.t_f_s
        row[c.eta] = eta
        row[c.u_applied_v] = u_applied
        row[c.failsafe] = 0.0
        row[c.y_true_m] = y
        row[c.v_true_mps] = v
        row[c.p1_true_pa] = p1
        row[c.p2_true_pa] = p2
        u_applied = saturate(u, p.u_max_v)  # noqa: F821
        x = rk4_step(t, x, u_applied, period_s, p, fault)  # noqa: F821
        flag_prev = i_m
    return n


def compiled_arguments(scenario: Scenario):
    """The arguments of :func:`run_compiled` for ``scenario`` (without ``out``)."""
    T = scenario.sim.control_period_s
    n = scenario.n_samples
    dm = DesignModel.for_scenario(scenario)
    sp = scenario.sensor
    on = sensors_enabled(sp)
    if on:
        rng = np.random.Generator(np.random.PCG64(sp.seed))
        noise = rng.standard_normal((n, NOISE_CHANNELS))
    else:
        noise = np.zeros((1, NOISE_CHANNELS))
    det = scenario.detector
    return (_record(scenario.plant, PlantRec), _record(scenario.fault, FaultRec),
            _record(dm, DesignRec), decay_rate(scenario.design, dm.m),
            scenario.design.eps2 + scenario.design.eps3, det.persistence_s, det.latch,
            det.gap_holdoff_s, _record(scenario.trajectory, TrajRec),
            _record(sp, SensorRec), on, T, noise)


def simulate_compiled(scenario: Scenario):
    """``(trace, metrics)`` of ``scenario`` through the compiled loop (like ``simulate``)."""
    core = compiled_core()
    out = np.empty((scenario.n_samples, N_FIELDS))
    core['run_compiled'](*compiled_arguments(scenario), TRACE_COLUMNS, out)
    trace = {name: out[:, i] for i, name in enumerate(topics.TRACE_FIELDS)}
    metrics = compute_metrics(trace, {'t_f_s': scenario.fault.t_f_s, 'ct': scenario.fault.ct,
                                      'period_s': scenario.sim.control_period_s})
    metrics['scenario'] = scenario.name
    metrics['controller'] = scenario.design.controller
    return trace, metrics


def simulate_batch(scenarios: Sequence[Scenario]) -> List[dict]:
    """Metrics dict per scenario (same keys as :func:`hydro_ftc.core.simulator.simulate`'s
    metrics, equal to 1e-9), in input order, through the compiled loop."""
    return [simulate_compiled(s)[1] for s in scenarios]
