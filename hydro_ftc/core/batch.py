"""Batched simulation core: the metrics of many scenarios, compiled (no ROS import).

One implementation of each equation: the functions of :mod:`hydro_ftc.core.plant`,
:mod:`~hydro_ftc.core.controller`, :mod:`~hydro_ftc.core.detector`,
:mod:`~hydro_ftc.core.trajectory` and
:mod:`~hydro_ftc.core.sensors` are compiled here *from their own code objects* with numba
(:func:`compiled_core`: each function is re-created with a globals table in which the names it
calls resolve to the compiled versions, then ``numba.njit``-ed). Nothing is rewritten; the
scalar Python path (the nodes, :func:`hydro_ftc.core.simulator.simulate`) and this path run the same
source. The parameter dataclasses are passed as NamedTuples with the same field names.

:func:`run_compiled` steps the one per-sample step :func:`hydro_ftc.core.engine.loop_step` - the
function :class:`hydro_ftc.core.engine.ClosedLoop` calls, compiled from its own code - over a
whole run from :func:`~hydro_ftc.core.engine.initial_loop_state`, and writes each sample's
records as a trace row with :func:`~hydro_ftc.core.engine.trace_row`
(:data:`hydro_ftc.core.topics.TRACE_FIELDS`). Nothing of the protocol is written twice. The
equality of the two paths is a test (``test/test_batch.py``: every trace field and every metric
of simulate() to 1e-9, noise on and off, every fault case; a small case in the quick run).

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
from dataclasses import fields
from pathlib import Path
from typing import Any, Dict, List, Sequence, Tuple

import numpy as np

from . import controller, detector, engine, isolation, plant, sensors, topics, trajectory
from .controller import DesignModel
from .metrics import compute_metrics
from .params import (SPECS, FaultParams, PlantParams, Scenario, SensorParams,
                     TrajectoryParams)
from .sensors import NOISE_CHANNELS

SOURCE_FUNCTIONS = (
    plant.signed_sqrt, plant.stribeck_factor, plant.stribeck_friction_n, plant.friction_n,
    plant.fault_profile, plant.fault_active, plant.fault_eta, plant.friction_factor,
    plant.valve_gain_factor,
    plant.supply_pressure_pa, plant.pressure_bias_pa, plant.external_leak_flows_m3ps,
    plant.fault_leak_flow_m3ps, plant.leakage_flow_m3ps, plant.valve_flows_m3ps,
    plant.external_force_n, plant.derivative, plant.rk4_step, plant.saturate,
    controller.projection, controller.friction_shape, controller.backstepping_errors,
    controller.model_terms, controller.input_gain, controller.lyapunov_v3,
    controller.control_law, detector.threshold_vr, detector.initial_detector_state,
    detector.detector_update,
    trajectory.paper_trajectory, trajectory.ramp_hold_reference, trajectory.reference,
    sensors.quantise, sensors.initial_estimator_state, sensors.measure,
    isolation._sqrt_pos, isolation.flow_regressors, isolation.friction_regressor_n,
    isolation.flow_statistics, isolation.force_statistics, isolation.pair_statistics,
    isolation.best_pair, isolation.flow_candidate,
    isolation.bias_sensor, isolation.offset_source, isolation.classify,
    isolation.initial_isolation_state, isolation._mark_outside_model,
    isolation._start_filters, isolation._filter_sample, isolation._held_out,
    isolation._change_point, isolation._restart_sums, isolation._accumulate, isolation._persist,
    isolation.isolation_update, isolation.adaptation_flag,
    engine.outside_envelope, engine.detector_step, engine.controller_step, engine.plant_sample,
    engine.initial_detector_stage_memory, engine.initial_loop_state, engine.loop_step,
    engine.trace_row,
)
"""The core functions the compiled loop uses, compiled from their own code."""

RECORD_CLASSES = (
    topics.StateRecord, topics.CommandRecord, topics.ControllerStatusRecord,
    topics.DetectorStatusRecord, topics.PlantTruthRecord, controller.ControlOutput,
    controller.ControllerMemory, detector.DetectorOutput, detector.DetectorMemory,
    engine.DetectorStageMemory, engine.LoopState, engine.SampleRecords,
)
"""The typed records (NamedTuples) those functions build, by the names they use."""

CHOICE_CONSTANTS = (
    (plant, 'VALVE_STATIC', 'plant.valve_model'),
    (plant, 'VALVE_FIRST_ORDER', 'plant.valve_model'),
    (plant, 'VALVE_SECOND_ORDER', 'plant.valve_model'),
    (plant, 'FRICTION_KARNOPP', 'plant.friction_model'),
    (sensors, 'VELOCITY_ESTIMATED', 'sensor.velocity'),
    (trajectory, 'KIND_RAMP_HOLD', 'trajectory.kind'),
)
"""(module, name, parameter key) of the choice strings the compiled functions compare a record
field against. A string in a record costs a reference count at every call that passes the
record (~25 ns a call, measured; the plant's derivative alone is called 9 times a sample), so
the compiled core never sees one: a record's string field is passed as the index of its value in
the parameter's choices (:func:`_record`) and, in the compiled functions' globals, each of these
names is that index of its own value (:func:`choice_codes`)."""

RECORD_PREFIXES = {'PlantRec': 'plant', 'SensorRec': 'sensor', 'TrajRec': 'trajectory'}
"""Parameter-key prefix of the records that have string fields (the key is prefix.field)."""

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
                                'COMMAND_AGE_LIMIT_SAMPLES': engine.COMMAND_AGE_LIMIT_SAMPLES,
                                'THETA_HAT0': engine.THETA_HAT0,
                                'EXP_ZERO_BELOW': plant.EXP_ZERO_BELOW,
                                '__name__': __name__, **isolation.COMPILED_CONSTANTS,
                                **choice_codes()}
    for cls in RECORD_CLASSES:
        table[cls.__name__] = cls
    table.update(loop_intrinsics())
    for f in SOURCE_FUNCTIONS + (run_compiled,):
        clone = types.FunctionType(f.__code__, table, f.__name__, f.__defaults__)
        if takes_array(f):
            table[f.__name__] = numba.njit(cache=True, nogil=True, inline='always')(clone)
        else:
            table[f.__name__] = numba.njit(cache=True, nogil=True)(clone)
    _CORE.update(table)
    return _CORE


def takes_array(f: Any) -> bool:
    """Whether ``f`` takes an array (the isolation state, also inside a
    :class:`~hydro_ftc.core.engine.DetectorStageMemory` or an
    :class:`~hydro_ftc.core.engine.LoopState`): such a function is inlined into its callers by
    numba (``inline='always'``). Every call that passes an array counts a reference to it (an
    atomic increment and decrement in numba's runtime); the isolation stage's ~30 calls a sample
    spent ~20 % of the loop there, and ``loop_step``'s own call from :func:`run_compiled` ~9 %
    after that (measured: docs/campaigns.md). Inlined, numba's reference-count pruning removes
    most of the pairs; the arithmetic is the same (no fast-math, no reordering: the trace is
    bit-identical)."""
    return any(t in str(a) for t in ('ndarray', 'DetectorStageMemory', 'LoopState')
               for name, a in f.__annotations__.items() if name != 'return')


def loop_intrinsics() -> Dict[str, object]:
    """``borrowed`` and ``held``, the two numba intrinsics of :func:`run_compiled` (numba is
    imported here, not with this module: the scalar core runs without it).

    ``borrowed(a)`` is the array ``a`` (the same data, shape and strides) without its reference
    count: numba's meminfo pointer NULL, so that the reference counts numba keeps for it (an
    atomic increment or decrement in its runtime: the loop state rebuilt every sample carries
    the isolation state, and the isolation stage's inlined calls pass it on; 7.3 % of the
    loop's samples, docs/campaigns.md) do nothing. The owner ``a`` must outlive every use of
    the borrowed array: ``held(a)`` (0) after the last one is a use of ``a`` that keeps numba
    from releasing it before. The borrowed array must never leave :func:`run_compiled` (returned,
    stored, handed to a method): it would outlive its owner, a use-after-free.
    ``test_batch.py::test_the_borrowed_isolation_state_does_not_escape_run_compiled`` holds
    run_compiled's source to that (and fails on broken copies of it)."""
    from numba import types
    from numba.extending import intrinsic

    @intrinsic
    def borrowed(typingctx: Any, a: Any) -> Any:
        if not isinstance(a, types.Array):
            return None

        def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
            # field 0 of numba's array struct is the meminfo pointer: a null constant of its type
            return builder.insert_value(args[0], args[0].type.elements[0](None), 0)
        return a(a), codegen

    @intrinsic
    def held(typingctx: Any, a: Any) -> Any:
        if not isinstance(a, types.Array):
            return None

        def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
            return context.get_constant(types.intp, 0)
        return types.intp(a), codegen

    return {'borrowed': borrowed, 'held': held}


def cache_dir() -> Path:
    """numba's on-disk cache for this exact source: a directory named by a hash of every
    compiled function's source and the numba version (numba keys its cache on each function's
    own file only, so a change in a callee in another module would otherwise load a stale
    compiled caller)."""
    import numba

    h = hashlib.sha256(numba.__version__.encode())
    for f in SOURCE_FUNCTIONS + (run_compiled, loop_intrinsics):
        h.update(inspect.getsource(f).encode())
    h.update(repr((plant.M3PS_TO_LPM, engine.COMMAND_AGE_LIMIT_SAMPLES,
                   plant.EXP_ZERO_BELOW)).encode())
    h.update(repr(sorted(choice_codes().items())).encode())
    h.update(repr(sorted((k, v) for k, v in isolation.COMPILED_CONSTANTS.items()
                         if k != 'np')).encode())
    for cls in RECORD_CLASSES:
        h.update(repr((cls.__name__, cls._fields)).encode())
    h.update(repr([f.__name__ for f in SOURCE_FUNCTIONS if takes_array(f)]).encode())
    base = Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache')
    return base / 'hydro_ftc' / f'numba-{h.hexdigest()[:16]}'


def _fields_of(cls: type) -> List[str]:
    return [f.name for f in fields(cls)]


# NamedTuples with the fields of the parameter dataclasses - what numba compiles against.
# Module-level classes (not made on the fly), so that numba's on-disk cache recognises them.
PlantRec = namedtuple('PlantRec', _fields_of(PlantParams))
FaultRec = namedtuple('FaultRec', _fields_of(FaultParams))
DesignRec = namedtuple('DesignRec', _fields_of(DesignModel))
TrajRec = namedtuple('TrajRec', _fields_of(TrajectoryParams))
SensorRec = namedtuple('SensorRec', _fields_of(SensorParams))


def choice_codes() -> Dict[str, int]:
    """``{name: index}`` of :data:`CHOICE_CONSTANTS`: each name's value as the index of that value
    in its parameter's choices (what the compiled functions compare the record field with)."""
    return {name: SPECS[key].choices.index(getattr(module, name))
            for module, name, key in CHOICE_CONSTANTS}


def _record(obj: Any, cls: Any) -> Any:
    """``obj`` (a parameter dataclass) as the NamedTuple ``cls``; a string field as the index of
    its value in the parameter's choices (:data:`CHOICE_CONSTANTS`)."""
    values = {name: getattr(obj, name) for name in cls._fields}   # (asdict deep-copies)
    for name, value in values.items():
        if isinstance(value, str):
            key = f'{RECORD_PREFIXES[cls.__name__]}.{name}'
            values[name] = SPECS[key].choices.index(value)
    return cls(**values)


def run_compiled(cfg: engine.LoopConfig, noise: np.ndarray, out: np.ndarray) -> int:
    """The closed loop over ``len(out)`` samples; row k of ``out`` = the trace row of sample k.

    :func:`~hydro_ftc.core.engine.loop_step` from
    :func:`~hydro_ftc.core.engine.initial_loop_state` (compiled by :func:`compiled_core`);
    ``noise``: row k = the normals of sample k (one row of zeros when the sensors are off).
    """
    n = out.shape[0]
    # the stage functions are names of the compiled table (compiled_core), not of this module
    st0 = initial_loop_state(cfg.plant)  # type: ignore[name-defined]  # noqa: F821
    # the loop carries the isolation state borrowed (no reference count, loop_intrinsics);
    # its owner is held to the end
    owner = st0.detector.isolation
    d = st0.detector
    st = LoopState(st0.x, st0.u_applied_v, st0.held_command_sample,  # type: ignore[name-defined]  # noqa: F821,E501
                   st0.estimator, st0.controller,
                   DetectorStageMemory(d.detector, d.last_k, d.missing,  # type: ignore[name-defined]  # noqa: F821,E501
                                       borrowed(owner)),  # type: ignore[name-defined]  # noqa: F821
                   st0.flag_prev)
    for k in range(n):
        j = k if cfg.sensors_on else 0
        # the 5 normals as a tuple, not a row view: a view is an array (a reference counted at
        # every call that passes it); the values are the same
        records, st = loop_step(  # type: ignore[name-defined]  # noqa: F821
            cfg, st, k, (noise[j, 0], noise[j, 1], noise[j, 2], noise[j, 3], noise[j, 4]))
        row = trace_row(records)  # type: ignore[name-defined]  # noqa: F821
        for i in range(len(row)):
            out[k, i] = row[i]
    return n + held(owner)  # type: ignore[name-defined]  # noqa: F821


def compiled_arguments(scenario: Scenario) -> Tuple[engine.LoopConfig, np.ndarray]:
    """The arguments of :func:`run_compiled` for ``scenario`` (without ``out``): the
    :func:`~hydro_ftc.core.engine.loop_config` of the scenario as NamedTuples, and the noise."""
    cfg = engine.loop_config(scenario)
    n = scenario.n_samples
    if cfg.sensors_on:
        rng = np.random.Generator(np.random.PCG64(scenario.sensor.seed))
        noise = rng.standard_normal((n, NOISE_CHANNELS))
    else:
        noise = np.zeros((1, NOISE_CHANNELS))
    return compiled_config(cfg), noise


def compiled_config(cfg: engine.LoopConfig) -> engine.LoopConfig:
    """``cfg`` as the compiled core takes it: each parameter record as its NamedTuple
    (:func:`_record`, choices as indices). The one conversion: :func:`compiled_arguments`
    (campaigns) and the compiled stage steps of the nodes
    (:func:`hydro_ftc.core.engine.step_functions`) both call it."""
    return cfg._replace(plant=_record(cfg.plant, PlantRec), fault=compiled_fault(cfg.fault),
                        design=_record(cfg.design, DesignRec),
                        trajectory=_record(cfg.trajectory, TrajRec),
                        sensors=_record(cfg.sensors, SensorRec))


def compiled_fault(fault: FaultParams) -> Any:
    """A fault as the compiled core takes it (:func:`compiled_config`'s, and a live fault change
    of the plant stage's)."""
    return _record(fault, FaultRec)


def simulate_compiled(scenario: Scenario) -> Tuple[Dict[str, np.ndarray], Dict[str, Any]]:
    """``(trace, metrics)`` of ``scenario`` through the compiled loop (like ``simulate``)."""
    core = compiled_core()
    # column-major: each trace field is one contiguous array (the metrics read whole fields)
    out = np.empty((scenario.n_samples, N_FIELDS), order='F')
    core['run_compiled'](*compiled_arguments(scenario), out)
    trace = {name: out[:, i] for i, name in enumerate(topics.TRACE_FIELDS)}
    metrics = compute_metrics(trace, {'t_f_s': scenario.fault.t_f_s, 'ct': scenario.fault.ct,
                                      'period_s': scenario.sim.control_period_s})
    metrics['scenario'] = scenario.name
    metrics['controller'] = scenario.design.controller
    return trace, metrics


def load_compiled() -> None:
    """Compile, or load from numba's on-disk cache, :func:`run_compiled` for the argument types
    every scenario passes (the defaults' two-sample run - with one row the trace array would
    also be C-contiguous and typed so, another signature; nothing is kept): what each worker
    of a campaign's process pool does before its first task (``hydro_ftc/campaign/preload.py``;
    at once when the process that forked it had done it)."""
    from .params import scenario_from_values, DEFAULTS
    s = scenario_from_values({**DEFAULTS,
                              'sim.duration_s': 2.0 * DEFAULTS['sim.control_period_s']})
    simulate_compiled(s)


def simulate_batch(scenarios: Sequence[Scenario]) -> List[dict]:
    """Metrics dict per scenario (same keys as :func:`hydro_ftc.core.simulator.simulate`'s
    metrics, equal to 1e-9), in input order, through the compiled loop."""
    return [simulate_compiled(s)[1] for s in scenarios]
