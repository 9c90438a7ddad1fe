"""The closed-loop engine: the per-sample protocol in one place (no ROS import).

Sample semantics, used by :func:`hydro_ftc.core.simulator.simulate` (all three stages in one
process, :class:`ClosedLoop`), by the compiled core (:func:`hydro_ftc.core.batch.run_compiled`
compiles :func:`loop_step` from its own code), by ``hydro-ftc replay`` (:func:`detector_step`)
and by the plant, controller and detector nodes (one stage each, wired to topics):

* sample k at t_k = k T: :func:`plant_sample` gives the measured state x_k
  (:data:`~hydro_ftc.core.topics.STATE_RECORD`) and the plant truth
  (:data:`~hydro_ftc.core.topics.PLANT_TRUTH_RECORD`);
* :func:`detector_step` turns x_k into V3_k (39), Vr_k (42), I_m(k) (45), r_k (46), and owns
  "no decision" (:func:`outside_envelope`);
* :func:`controller_step` turns x_k and I_m(k-1) (the flag of the previous sample; 0 for
  k = 0) into u_k (34) and advances theta_hat (47) (never a non-finite command);
* the plant holds u_k over [t_k, t_k+1) (zero-order hold, :func:`~hydro_ftc.core.plant.rk4_step`)
  and integrates to x_k+1.

:func:`loop_step` is these four, once, as a pure function of typed records (NamedTuples:
:class:`LoopConfig`, :class:`LoopState`, :class:`SampleRecords`); the stage classes
(:class:`PlantStage`, :class:`ControllerStage`, :class:`DetectorStage`) hold the memory of one
stage for a node and call the same stage functions. Nothing is read by position.

Inputs that cross a process boundary are checked by :func:`validate` first: a record with a
non-finite value, a non-integral or out-of-window sample index, or a time that is not k T is
rejected (:class:`InvalidRecord`), never integrated or published.

Live fault changes (:meth:`PlantStage.set_fault`) follow one documented onset rule; the truth
record carries the fault actually in force (C_t, mu, onset T_f), so analysis reads what the
plant did, not what a file said. A *repair* (:meth:`ClosedLoop.repair`; in the graph ``hydro-ftc
fault clear``) is three changes: the plant's leak removed (C_t := 0), the FTC's adaptation
restarted (theta_hat := :data:`THETA_HAT0`, :meth:`ControllerStage.reset_adaptation`) and the
detector's bound restarted with I_m := 0 (:meth:`DetectorStage.repair`); an *acknowledgement*
(``/detector/clear``, :meth:`ClosedLoop.clear_alarm`) is the last one's I_m := 0 alone.

The command watchdog (:class:`CommandWatchdog`, with :class:`FailSafe`, the law it holds) is
core too: what the plant holds once no valid command arrived for its timeout, counted in the
periods the plant integrates - the controller fell silent or the plant itself stalled (``zero``:
0 V, valve centred; ``hold``: a damped position hold at the position where it tripped).
"""
from __future__ import annotations

import importlib.util
import math
import os
from dataclasses import fields as dataclass_fields, replace
from functools import lru_cache, partial
from typing import (TYPE_CHECKING, Any, Callable, Dict, Iterable, Iterator, List, NamedTuple,
                    Optional, Sequence, Tuple)

import numpy as np

from . import topics
from .controller import ControllerMemory, DesignModel, control_law
from .detector import (DetectorConfig, DetectorMemory, detector_config, detector_update,
                       initial_detector_state, repaired_memory)
from .params import FaultParams, Scenario
from .isolation import (IsolationModel, adaptation_flag, initial_isolation_state,
                        isolation_update, model_for_design)
from .plant import (M3PS_TO_LPM, derivative, external_leak_flows_m3ps, fault_active,
                    fault_eta, fault_leak_flow_m3ps, leakage_flow_m3ps, pressure_bias_pa,
                    rk4_step, saturate)
from .sensors import (NOISE_CHANNELS, EstimatorState, initial_estimator_state, measure,
                      sensors_enabled)
from .trajectory import Reference, reference

if TYPE_CHECKING:
    from .params import PlantParams, SensorParams, TrajectoryParams
    from .plant import State

StateRecord = topics.StateRecord
CommandRecord = topics.CommandRecord
ControllerStatusRecord = topics.ControllerStatusRecord
DetectorStatusRecord = topics.DetectorStatusRecord
PlantTruthRecord = topics.PlantTruthRecord

FAULT_CLASS_FIELDS = tuple(f.name for f in dataclass_fields(FaultParams)
                           if f.name not in ('ct', 'mu', 't_f_s'))
"""The fault classes besides C_t (``fault.<name>``, issue 17), settable live: the fields of
:class:`~hydro_ftc.core.params.FaultParams` after C_t and its onset profile (mu, T_f)."""

THETA_HAT0 = 0.0
"""theta_hat at the start of a run and after a repair (m^3/(s sqrt(Pa))): no leak compensated."""

MAX_SAMPLE_INDEX = 2 ** 53
"""Largest sample index a float64 holds exactly."""


def cached_trajectory(traj: Callable[[float], Reference]) -> Callable[[float], Reference]:
    """``traj`` with a one-entry cache: controller, detector and recording ask for the same t."""
    last: List[Any] = [None, None]

    def cached(t_s: float) -> Reference:
        if last[0] != t_s:
            last[0], last[1] = t_s, traj(t_s)
        return last[1]

    return cached


# --- validation at the process boundary -----------------------------------------------------
class InvalidRecord(ValueError):
    """A received record is unusable; ``kind`` says why (a short word used for counting)."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


def validate(rtype: topics.RecordType, values: Sequence[float], period_s: float) -> Any:
    """The typed record of ``values`` (a sequence of floats of ``rtype.fields``), or raise.

    Checks: the number of values; every value finite; ``sample`` an integer in
    [0, 2**53); ``t_s`` = sample * period within 1 us. (The window of acceptable sample indices
    depends on the receiver's progress: see :func:`check_window`.)
    """
    n = len(rtype.fields)
    if len(values) != n:
        raise InvalidRecord('length', f'{rtype.name}: {len(values)} values, expected {n} '
                                      f'({", ".join(rtype.fields)})')
    for name, x in zip(rtype.fields, values):
        if not math.isfinite(x):
            raise InvalidRecord('non_finite', f'{rtype.name}: {name} = {x!r} is not finite')
    k = values[0]
    if k < 0 or k >= MAX_SAMPLE_INDEX or k != int(k):
        raise InvalidRecord('index', f'{rtype.name}: sample = {k!r} is not an index')
    if abs(values[1] - k * period_s) > 1e-6:
        raise InvalidRecord('time', f'{rtype.name}: t_s = {values[1]!r} is not sample * T = '
                                    f'{k * period_s!r}')
    return rtype.record._make(values)


def check_window(rtype: topics.RecordType, k: int, lo: int, hi: int) -> None:
    """Raise :class:`InvalidRecord` ('window') unless lo <= k <= hi."""
    if not lo <= k <= hi:
        raise InvalidRecord('window', f'{rtype.name}: sample {k} outside the expected window '
                                      f'[{lo}, {hi}]')


# --- the command watchdog's fail-safe law ---------------------------------------------------
class FailSafe:
    """The valve command the plant holds while no valid command arrives (``mode``: zero | hold).

    ``zero``: u = 0 V (spool centred). ``hold``: u = -k_p (y - y_trip) - k_d v, a damped
    position hold at the position of the last :meth:`trip` (k_p = ``gain_vpm`` V/m, k_d =
    ``damping_vspm`` V s/m; the plant saturates it like any command); 0 V before any trip.
    ValueError for a ``mode`` outside :attr:`MODES`. Why the hold is damped: docs/notes.md §4
    ("Hardening").
    """

    MODES = ('zero', 'hold')

    def __init__(self, mode: str = 'zero', gain_vpm: float = 500.0,
                 damping_vspm: float = 20.0) -> None:
        if mode not in self.MODES:
            raise ValueError(f'fail-safe mode {mode!r} not in {self.MODES}')
        self.mode = mode
        self.gain_vpm = gain_vpm
        self.damping_vspm = damping_vspm
        self.y_trip_m: Optional[float] = None

    def trip(self, y_m: float) -> None:
        """Start holding (records the position)."""
        self.y_trip_m = y_m

    def command_v(self, y_m: float, v_mps: float = 0.0) -> float:
        """The fail-safe valve command at position ``y_m`` and velocity ``v_mps``."""
        if self.mode == 'zero' or self.y_trip_m is None:
            return 0.0
        return -self.gain_vpm * (y_m - self.y_trip_m) - self.damping_vspm * v_mps


class CommandWatchdog:
    """The plant's command watchdog (realtime): once ``timeout_samples`` control periods in a
    row were integrated without a valid command arriving, the plant holds the fail-safe command
    (:class:`FailSafe`) instead of the last command; the next valid command releases it.

    It runs on the plant's own clock - the periods it integrates - as a valve driver's watchdog
    does: a tick that integrates many periods at once (the plant process itself stalled) holds
    the last command for the periods left before the timeout and the fail-safe for the rest
    (why: docs/notes.md §4, "Hardening"). In a tick of one period this is the count of
    unanswered published samples.
    Per tick: :meth:`advance` integrates the elapsed periods (True: it tripped in them);
    :meth:`answered` on each valid command (True: that released the fail-safe).
    """

    def __init__(self, timeout_samples: int, failsafe: FailSafe) -> None:
        if timeout_samples < 1:
            raise ValueError(f'watchdog timeout {timeout_samples} samples: must be >= 1')
        self.timeout_samples = int(timeout_samples)
        self.failsafe = failsafe
        self.unanswered = 0    # periods integrated since the last valid command
        self.active = False    # the fail-safe command is held
        self.trips = 0
        self.stall_trips = 0   # trips inside a tick of several periods (the plant was late)
        self.samples = 0       # periods integrated with the fail-safe command

    def answered(self) -> bool:
        """A valid command arrived; True if it released the fail-safe."""
        self.unanswered = 0
        if self.active:
            self.active = False
            return True
        return False

    def advance(self, stage: PlantStage, until_k: int, u_held_v: float,
                command_sample: int) -> bool:
        """Integrate ``stage`` up to sample ``until_k``, period by period: the held command (of
        sample ``command_sample``) while fewer than ``timeout_samples`` periods went unanswered,
        then the fail-safe (tripped at the position of that period). True if it tripped;
        a trip in a tick of more than one period (the plant itself was late) also counts in
        ``stall_trips``."""
        tripped = False
        stalled = until_k - stage.k > 1
        while stage.k < until_k:
            if not self.active and self.unanswered >= self.timeout_samples:
                self.active = tripped = True
                self.trips += 1
                self.stall_trips += stalled
                self.failsafe.trip(stage.x[0])
            self.apply_period(stage, u_held_v, command_sample)
            self.unanswered += 1
        return tripped

    def apply_period(self, stage: PlantStage, u_held_v: float, command_sample: int) -> None:
        """Integrate one period of ``stage``: the fail-safe command while it is active, else the
        held command (of sample ``command_sample``)."""
        if self.active:
            x = stage.x
            stage.apply(self.failsafe.command_v(x[0], x[1]), failsafe=True)
            self.samples += 1
        else:
            stage.apply(u_held_v, False, command_sample)


# --- the pure per-sample step ---------------------------------------------------------------
COMMAND_AGE_LIMIT_SAMPLES = 1
"""Largest command age (samples) inside the loop's design envelope: the plant may hold the
command of sample k-2 over [t_k-1, t_k) (one period late, ordinary realtime jitter); an older
command, the fail-safe's or a gap in the samples is outside (:func:`outside_envelope`)."""


class DetectorStageMemory(NamedTuple):
    """What the detector stage carries from one sample to the next."""

    detector: DetectorMemory
    last_k: int    # the last sample seen (-1: none yet)
    missing: int   # samples never received (sum of the gaps)
    isolation: np.ndarray   # the isolation stage's state (updated in place)


def initial_detector_stage_memory() -> DetectorStageMemory:
    """The detector stage before its first sample."""
    return DetectorStageMemory(initial_detector_state(0.0), -1, 0, initial_isolation_state())


def outside_envelope(k: int, last_k: int, held_command_sample: float) -> Tuple[bool, int]:
    """(whether the period before sample ``k`` was outside the loop's design envelope, the
    samples missing just before ``k``).

    The envelope of the bound (42) is the closed loop of the design: every sample seen, and over
    [t_k-1, t_k) the plant held a controller command at most :data:`COMMAND_AGE_LIMIT_SAMPLES`
    samples older than the one computed from x_k-1. Outside: a gap in the received samples (lost
    states, a stalled plant or receiver), no controller command (``held_command_sample`` = -1:
    the watchdog's fail-safe, or no command received yet), or an older command (a controller
    that answers late: overload). Sample 0 is inside.
    The evidence is the receiver's own and travels in the state record, so a replay of a
    recording decides exactly as the run did.
    """
    gap = k - last_k - 1 if last_k >= 0 else 0
    if gap < 0:
        gap = 0
    no_command = held_command_sample < 0.0
    too_old = (k - 1) - held_command_sample > COMMAND_AGE_LIMIT_SAMPLES
    return gap > 0 or (k > 0 and (no_command or too_old)), gap


def detector_step(dm: DesignModel, cfg: DetectorConfig, im: IsolationModel,
                  memory: DetectorStageMemory, ref: Reference, state: StateRecord
                  ) -> Tuple[DetectorStatusRecord, DetectorStageMemory, bool]:
    """The detector stage on the state record of sample k: ``(DetectorStatusRecord,
    DetectorStageMemory, outside_envelope)``. A sample outside the envelope
    (:func:`outside_envelope`) is "no decision" and restarts the bound (42)
    (:func:`~hydro_ftc.core.detector.detector_update`). The isolation stage
    (:func:`~hydro_ftc.core.isolation.isolation_update`, constants ``im``) runs on every
    sample, whatever I_m says: its class is the record's ``fault_class``."""
    k = int(state.sample)
    outside, gap = outside_envelope(k, memory.last_k, state.held_command_sample)
    out, det = detector_update(dm, cfg, memory.detector, ref, state.t_s, state, outside)
    fault_class = isolation_update(im, memory.isolation, state.t_s, state.y_m, state.v_mps,
                                   state.p1_pa, state.p2_pa, state.xv_a)
    record = DetectorStatusRecord(state.sample, state.t_s, out.v3, out.vr,
                                  1.0 if out.i_m else 0.0, out.residual,
                                  1.0 if out.raw_violation else 0.0,
                                  1.0 if out.no_decision else 0.0, float(fault_class))
    return record, DetectorStageMemory(det, k, memory.missing + gap, memory.isolation), outside


def controller_step(dm: DesignModel, ref: Reference, state: StateRecord,
                    memory: ControllerMemory, flag_prev: bool, period_s: float
                    ) -> Tuple[CommandRecord, ControllerStatusRecord, ControllerMemory]:
    """The controller stage on the state record of sample k and I_m(k-1):
    ``(CommandRecord, ControllerStatusRecord, ControllerMemory)``.

    The command is always finite: if the law yields a non-finite u or theta_hat (it cannot for
    a validated state, but the guard is cheap), theta_hat is kept, 0 V is commanded and
    ``non_finite`` counts it (u_unsat too: saturation turns a NaN law into +u_max).
    """
    out, new = control_law(dm, ref, state, memory, flag_prev, period_s)
    u = out.u_v
    if not (math.isfinite(out.u_unsat_v) and math.isfinite(u)
            and math.isfinite(new.theta_hat)):
        u = 0.0
        new = ControllerMemory(memory.theta_hat, memory.non_finite + 1)
    command = CommandRecord(state.sample, state.t_s, u)
    status = ControllerStatusRecord(state.sample, state.t_s, ref[0], out.theta_hat,
                                    out.leak_lpm_est, out.z1_m, out.z2_mps, out.z3_n,
                                    out.u_unsat_v, 1.0 if out.ftc_active else 0.0)
    return command, status, new


def plant_sample(p: PlantParams, fault: FaultParams, sp: SensorParams, sensors_on: bool,
                 period_s: float, k: int, x: State, u_applied_v: float,
                 held_command_sample: float, failsafe: bool, noise: Sequence[float],
                 est: EstimatorState) -> Tuple[StateRecord, PlantTruthRecord, EstimatorState]:
    """The plant stage at sample k (the plant at x = x(t_k)): ``(StateRecord, PlantTruthRecord,
    estimator state)``.

    ``u_applied_v``: the (saturated) input held over the preceding period, the command of
    sample ``held_command_sample`` (-1: none - k = 0 or the watchdog's fail-safe,
    ``failsafe``); ``noise``: the 5 standard normals of sample k (used when ``sensors_on``,
    :func:`~hydro_ftc.core.sensors.measure`); ``est``: the velocity estimator's state.
    """
    t = k * period_s
    y, v, p1, p2, xv, _ = x
    a = derivative(t, x, u_applied_v, p, fault)[1]
    b1, b2 = pressure_bias_pa(t, fault)   # sensor-bias faults: the measurement, not the plant
    ym, vm, am, p1m, p2m = y, v, a, p1 + b1, p2 + b2
    if sensors_on:
        ym, vm, am, p1m, p2m, est = measure(sp, period_s, y, v, a, p1 + b1, p2 + b2, noise,
                                            est)
    eta = fault_eta(t, fault)
    qa, qb = external_leak_flows_m3ps(p1, p2, t, p, fault)
    state = StateRecord(float(k), t, ym, vm, am, p1m, p2m, xv, held_command_sample)
    truth = PlantTruthRecord(float(k), t, leakage_flow_m3ps(p1, p2, t, p, fault) * M3PS_TO_LPM,
                             fault_leak_flow_m3ps(p1, p2, t, p, fault) * M3PS_TO_LPM,
                             fault.ct, fault.mu, fault.t_f_s, eta, u_applied_v,
                             1.0 if failsafe else 0.0, y, v, p1, p2, qa * M3PS_TO_LPM,
                             qb * M3PS_TO_LPM, fault.ext_leak_a_ct, fault.ext_leak_b_ct,
                             fault.supply_drop_pa, fault.p1_bias_pa, fault.p2_bias_pa,
                             fault.friction_scale, fault.valve_gain_scale)
    return state, truth, est


class LoopConfig(NamedTuple):
    """The constants of a closed-loop run (parameter records with the fields of
    :mod:`hydro_ftc.core.params`' dataclasses; the compiled core passes NamedTuples)."""

    plant: PlantParams
    fault: FaultParams
    design: DesignModel
    detector: DetectorConfig
    trajectory: TrajectoryParams
    sensors: SensorParams
    sensors_on: bool
    period_s: float
    isolation: IsolationModel


class LoopState(NamedTuple):
    """What the closed loop carries from sample k to k+1."""

    x: State                     # plant state (y, v, P1, P2, x_v, x_v') at t_k
    u_applied_v: float           # input held over the preceding period
    held_command_sample: float   # its command's sample (-1: none)
    estimator: EstimatorState    # velocity estimator (sensors)
    controller: ControllerMemory
    detector: DetectorStageMemory
    flag_prev: bool              # I_m(k-1) as the adaptation sees it (adaptation_flag)


class SampleRecords(NamedTuple):
    """The five records of one sample, in :data:`hydro_ftc.core.topics.RECORDS` order."""

    state: StateRecord
    command: CommandRecord
    controller_status: ControllerStatusRecord
    detector_status: DetectorStatusRecord
    plant_truth: PlantTruthRecord


def loop_config(scenario: Scenario) -> LoopConfig:
    """The :class:`LoopConfig` of ``scenario``: where the design model (13)-(19) of a run is
    built (once; the detector's constants and the isolation's are derived from that object)."""
    dm = DesignModel.for_scenario(scenario)
    T = scenario.sim.control_period_s
    return LoopConfig(scenario.plant, scenario.fault, dm,
                      detector_config(dm, scenario.design, scenario.detector, T),
                      scenario.trajectory, scenario.sensor, sensors_enabled(scenario.sensor), T,
                      model_for_design(dm, scenario))


@lru_cache(maxsize=8)
def shared_loop_config(scenario: Scenario, compiled: bool = False) -> LoopConfig:
    """:func:`loop_config` of ``scenario``, built once per process and scenario (the stage
    holders of one run share it: three nodes composed in one process, the closed loop of
    ``simulate()``, build one design model; the configs are immutable). ``compiled``: as the
    compiled steps take it (the same design model, as a record: :func:`step_functions`)."""
    if compiled:
        return step_functions(True).config(shared_loop_config(scenario, False))
    return loop_config(scenario)


def initial_loop_state(p: PlantParams) -> LoopState:
    """The loop before sample 0: the plant at its initial state, no input held yet."""
    return LoopState((p.y0_m, p.v0_mps, p.p1_0_pa, p.p2_0_pa, 0.0, 0.0), 0.0, -1.0,
                     initial_estimator_state(), ControllerMemory(THETA_HAT0, 0),
                     initial_detector_stage_memory(), False)


def loop_step(cfg: LoopConfig, st: LoopState, k: int,
              noise: Sequence[float]) -> Tuple[SampleRecords, LoopState]:
    """Sample k of the closed loop (Fig. 2): measure x_k, detector on x_k, controller on x_k
    and I_m(k-1), hold u_k over [t_k, t_k+1). ``(SampleRecords, LoopState)``.

    The one per-sample step: :class:`ClosedLoop` calls it, the compiled core compiles it."""
    state, truth, est = plant_sample(cfg.plant, cfg.fault, cfg.sensors, cfg.sensors_on,
                                     cfg.period_s, k, st.x, st.u_applied_v,
                                     st.held_command_sample, False, noise, st.estimator)
    ref = reference(cfg.trajectory, state.t_s)
    det, det_memory, _ = detector_step(cfg.design, cfg.detector, cfg.isolation, st.detector,
                                       ref, state)
    command, status, ctl_memory = controller_step(cfg.design, ref, state, st.controller,
                                                  st.flag_prev, cfg.period_s)
    u = saturate(command.u_v, cfg.plant.u_max_v)
    x = rk4_step(state.t_s, st.x, u, cfg.period_s, cfg.plant, cfg.fault)
    return (SampleRecords(state, command, status, det, truth),
            LoopState(x, u, float(k), est, ctl_memory, det_memory,
                      adaptation_flag(det.i_m > 0.5, int(det.fault_class),
                                      cfg.design.adapt_isolated)))


def trace_row(records: SampleRecords) -> Tuple[float, ...]:
    """One trace row (:data:`topics.TRACE_FIELDS` order) of the five records of a sample."""
    return (records[0][0:] + records[1][2:] + records[2][2:] + records[3][2:]
            + records[4][2:])


# --- the step functions: Python or compiled, one switch -------------------------------------
COMPILED_ENV = 'HYDRO_FTC_COMPILED'
"""The one switch between the Python stage steps and the numba-compiled ones (the same code
objects, :func:`hydro_ftc.core.batch.compiled_core`): ``0`` Python, ``1`` compiled (numba
needed), unset: compiled where numba is installed. :func:`~hydro_ftc.core.simulator.simulate`,
the stage holders (the nodes) and the replay read it (:func:`compiled_by_default`): the
lockstep graph equals ``simulate()`` sample for sample only when both take the same path (the
two paths differ at ~1e-9, ``test/test_batch.py``)."""


def compiled_by_default() -> bool:
    """Whether the stage holders and ``simulate()`` use the compiled steps (:data:`COMPILED_ENV`);
    ValueError naming the variable for a value other than 0, 1 or unset."""
    value = os.environ.get(COMPILED_ENV, '')
    if value not in ('', '0', '1'):
        raise ValueError(f'{COMPILED_ENV}={value!r}: allowed 0 (Python stage steps), 1 '
                         f'(compiled, needs numba) or unset (compiled where numba is installed)')
    if value:
        return value == '1'
    return importlib.util.find_spec('numba') is not None


class StepFunctions(NamedTuple):
    """The pure steps a holder calls, Python or compiled (:func:`step_functions`), and how a
    :class:`LoopConfig` and a fault are passed to them."""

    compiled: bool
    plant_sample: Callable[..., Any]
    rk4_step: Callable[..., Any]
    reference: Callable[..., Any]
    controller_step: Callable[..., Any]
    detector_step: Callable[..., Any]
    loop_step: Callable[..., Any]
    config: Callable[[LoopConfig], LoopConfig]   # the config as these steps take it
    fault: Callable[[FaultParams], Any]          # a fault as these steps take it


class _EntryPoint:
    """A compiled core function, called through the entry point of the argument types of its
    first call. numba's dispatcher types every argument again on every call (3-10 us for the
    big parameter records, more than a stage's arithmetic); the entry point only unboxes. The
    holders pass the same types on every call (scalars as float/int/bool; a record of
    :mod:`~hydro_ftc.core.topics` is typed as all floats, as declared)."""

    __slots__ = ('dispatcher', 'entry')

    def __init__(self, dispatcher: Any) -> None:
        self.dispatcher = dispatcher
        self.entry: Optional[Callable[..., Any]] = None

    def resolve(self, *args: Any) -> Callable[..., Any]:
        """The entry point for the types of ``args`` (compiled, or loaded from numba's on-disk
        cache, now; nothing is run): the holders resolve theirs when they are built, so that
        a node pays it before its first sample."""
        if self.entry is None:
            typed = [type(a)._make(map(float, a)) if type(a) in _FLOAT_RECORDS else a
                     for a in args]
            self.entry = self.dispatcher.compile(
                tuple(self.dispatcher.typeof_pyval(a) for a in typed))
        return self.entry

    def __call__(self, *args: Any) -> Any:
        entry = self.entry
        if entry is None:
            entry = self.resolve(*args)
        return entry(*args)


_FLOAT_RECORDS = frozenset(r.record for r in topics.RECORDS)


def _identity(x: Any) -> Any:
    return x


PYTHON_STEPS = StepFunctions(False, plant_sample, rk4_step, reference, controller_step,
                             detector_step, loop_step, _identity, _identity)
"""The Python steps (where numba is absent, and the reference of ``test/test_batch.py``)."""


@lru_cache(maxsize=2)
def step_functions(compiled: bool) -> StepFunctions:
    """The Python steps, or the compiled ones (numba's on-disk cache bounds their start-up:
    docs/notes.md, "Compiled stage steps")."""
    if not compiled:
        return PYTHON_STEPS
    from . import batch
    core = batch.compiled_core()

    def entry(name: str) -> _EntryPoint:
        return _EntryPoint(core[name])

    return StepFunctions(True, entry('plant_sample'), entry('rk4_step'), entry('reference'),
                         entry('controller_step'), entry('detector_step'), entry('loop_step'),
                         batch.compiled_config, batch.compiled_fault)


def _compiled(compiled: Optional[bool]) -> bool:
    return compiled_by_default() if compiled is None else bool(compiled)


def _resolve(steps: StepFunctions, name: str, *args: Any) -> None:
    """Resolve the compiled step ``name`` for the types of ``args`` (:meth:`_EntryPoint.resolve`;
    nothing for the Python steps)."""
    if steps.compiled:
        getattr(steps, name).resolve(*args)


def reference_positions(scenario: Scenario, t_s: Iterable[float]) -> np.ndarray:
    """x_1d (m) at each time of ``t_s`` (s) as the stage holders compute it (the reference of
    the default path, :func:`compiled_by_default`), for offline tools that rebuild the tracking
    error z1 = y - x_1d (24) of a recorded state."""
    steps = step_functions(compiled_by_default())
    trajectory = shared_loop_config(scenario, steps.compiled).trajectory
    ts = np.asarray(t_s, dtype=float)
    return np.fromiter((steps.reference(trajectory, float(t))[0] for t in ts), dtype=float,
                       count=len(ts))


_STATE0 = StateRecord(*([0.0] * len(StateRecord._fields)))
"""A state record of the declared types (what the holders resolve their steps with)."""


# --- the three stages: Config (built once), Memory, pure step, one holder each --------------
class PlantConfig(NamedTuple):
    """The plant stage's constants (:func:`stage_configs`); ``fault`` is replaced by a live
    change (:meth:`PlantStage.set_fault`) from the next integration step."""

    plant: PlantParams
    fault: FaultParams
    sensors: SensorParams
    sensors_on: bool
    period_s: float


class PlantMemory(NamedTuple):
    """What the plant stage carries from one sample to the next."""

    x: State                     # (y, v, P1, P2, x_v, x_v') at t_k
    u_applied_v: float           # the (saturated) input held over the preceding period
    held_command_sample: float   # its command's sample (-1: none - k = 0 or the fail-safe)
    failsafe: bool               # that input was the watchdog's fail-safe command
    estimator: EstimatorState    # velocity estimator (sensors) after the latest measurement


class ControllerConfig(NamedTuple):
    """The controller stage's constants: the design model (13)-(19) with the gains of
    (29), (35), the reference (Sec. 4) and the control period."""

    design: DesignModel
    trajectory: TrajectoryParams
    period_s: float


class DetectorStageConfig(NamedTuple):
    """The detector stage's constants: the design model (V3 (39)), the bound and decision rule
    (42), (45) (``detector`` may change live: a new config from the next sample), the isolation
    constants and the reference."""

    design: DesignModel
    detector: DetectorConfig
    isolation: IsolationModel
    trajectory: TrajectoryParams


def stage_configs(cfg: LoopConfig) -> Tuple[PlantConfig, ControllerConfig, DetectorStageConfig]:
    """The three stages' configs of one closed loop (the same design model object in both
    controller and detector: built once, by :func:`loop_config`)."""
    return (PlantConfig(cfg.plant, cfg.fault, cfg.sensors, cfg.sensors_on, cfg.period_s),
            ControllerConfig(cfg.design, cfg.trajectory, cfg.period_s),
            DetectorStageConfig(cfg.design, cfg.detector, cfg.isolation, cfg.trajectory))


def initial_plant_memory(p: PlantParams) -> PlantMemory:
    """The plant stage before sample 0: the plant's initial state, no input held yet."""
    return PlantMemory((p.y0_m, p.v0_mps, p.p1_0_pa, p.p2_0_pa, 0.0, 0.0), 0.0, -1.0, False,
                       initial_estimator_state())


class SensorNoise:
    """The measurement noise of a run: 5 standard normals per sample (sensor.seed, PCG64,
    drawn in blocks of 1000 rows; the same stream as the compiled core's noise array)."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.Generator(np.random.PCG64(seed))
        self._block = np.empty((0, NOISE_CHANNELS))
        self._i = 0

    def next(self) -> Tuple[float, ...]:
        """The normals of the next sample."""
        if self._i >= len(self._block):
            self._block = self.rng.standard_normal((1000, NOISE_CHANNELS))
            self._i = 0
        row = self._block[self._i]
        self._i += 1
        return tuple(row.tolist())


def _config_of(scenario: Scenario, config: Optional[LoopConfig],
               steps: StepFunctions) -> LoopConfig:
    if config is None:
        return shared_loop_config(scenario, steps.compiled)
    return steps.config(config)


class PlantStage:
    """The plant stage's holder (the plant node's): :class:`PlantConfig`, :class:`PlantMemory`
    and the pure steps :func:`plant_sample` (measurement and truth of sample k) and
    :func:`~hydro_ftc.core.plant.rk4_step` (ZOH integration to k+1), the fault in force and its
    live changes.

    Onset rule of a live change (:meth:`set_fault`): if the change gives ``t_f_s``, that is the
    onset. Otherwise, a change of C_t or mu while no fault is active (C_t was 0, or the onset
    is still ahead) starts the fault *now*: T_f = the time of the latest sample, t_k, so the
    profile eta (12) is 0 at t_k and grows over the next period - exactly what
    :func:`~hydro_ftc.core.simulator.simulate` gives with ``fault.t_f_s = t_k``. A change of C_t or
    mu while the fault is active keeps its onset (eta goes on); C_t = 0 ends the fault.
    ``config``: the run's :class:`LoopConfig` (default :func:`shared_loop_config`);
    ``compiled``: the compiled steps or the Python ones (default :func:`compiled_by_default`).
    """

    def __init__(self, scenario: Scenario, config: Optional[LoopConfig] = None,
                 compiled: Optional[bool] = None) -> None:
        self.steps = step_functions(_compiled(compiled))
        self.config = stage_configs(_config_of(scenario, config, self.steps))[0]
        self._fault = scenario.fault if config is None else config.fault
        self.period_s = self.config.period_s
        self.memory = initial_plant_memory(scenario.plant)
        self.k = 0
        self.noise = SensorNoise(scenario.sensor.seed)
        self._row: Tuple[float, ...] = (0.0,) * NOISE_CHANNELS  # the normals of measured_k
        self._est_before = self.memory.estimator  # the estimator before measured_k
        self.measured_k = -1  # the last sample measured (the noise of each sample drawn once)
        cfg, mem = self.config, self.memory
        _resolve(self.steps, 'plant_sample', cfg.plant, cfg.fault, cfg.sensors, cfg.sensors_on,
                 cfg.period_s, 0, mem.x, mem.u_applied_v, mem.held_command_sample,
                 mem.failsafe, self._row, mem.estimator)
        _resolve(self.steps, 'rk4_step', 0.0, mem.x, 0.0, cfg.period_s, cfg.plant, cfg.fault)

    @property
    def fault(self) -> FaultParams:
        """The fault in force."""
        return self._fault

    @property
    def x(self) -> State:
        """The plant state at t_k."""
        return self.memory.x

    @property
    def failsafe(self) -> bool:
        """The input held over the last period was the fail-safe's."""
        return self.memory.failsafe

    @property
    def held_command_sample(self) -> float:
        """The sample of the command held over the last period (-1: none)."""
        return self.memory.held_command_sample

    def sample(self, k: int) -> Tuple[StateRecord, PlantTruthRecord]:
        """(state record, truth record) of sample ``k`` (the plant must be at t_k)."""
        cfg, mem = self.config, self.memory
        self.k = k
        if cfg.sensors_on and k != self.measured_k:
            while self.measured_k + 1 < k:  # skipped samples (realtime): row k is sample k
                self.noise.next()
                self.measured_k += 1
            self.measured_k = k
            self._row = self.noise.next()
            self._est_before = mem.estimator
        state, truth, est = self.steps.plant_sample(
            cfg.plant, cfg.fault, cfg.sensors, cfg.sensors_on, cfg.period_s, int(k), mem.x,
            mem.u_applied_v, mem.held_command_sample, mem.failsafe, self._row, self._est_before)
        self.memory = mem._replace(estimator=est)
        return state, truth

    def apply(self, u_v: float, failsafe: bool = False, command_sample: int = -1) -> None:
        """Hold ``u_v`` (saturated; the command of sample ``command_sample``; -1 with
        ``failsafe``) over [t_k, t_k+1) and integrate to the next sample."""
        cfg, mem = self.config, self.memory
        u = float(saturate(u_v, cfg.plant.u_max_v))
        x = self.steps.rk4_step(self.k * cfg.period_s, mem.x, u, cfg.period_s, cfg.plant,
                                cfg.fault)
        self.memory = mem._replace(x=x, u_applied_v=u, failsafe=bool(failsafe),
                                   held_command_sample=-1.0 if failsafe
                                   else float(command_sample))
        self.k += 1

    def set_fault(self, ct: Optional[float] = None, mu: Optional[float] = None,
                  t_f_s: Optional[float] = None, **classes: Optional[float]) -> FaultParams:
        """Change the fault from the next integration step (onset rule above); the new fault.
        ``classes``: the other fault classes by field name (:data:`FAULT_CLASS_FIELDS`)."""
        fault = live_fault_change(self._fault, self.k * self.period_s, ct, mu, t_f_s, **classes)
        self._fault = fault
        self.config = self.config._replace(fault=self.steps.fault(fault))
        return fault


class ControllerStage:
    """The controller stage's holder (the controller node's): :class:`ControllerConfig`,
    :class:`~hydro_ftc.core.controller.ControllerMemory` and the pure step
    :func:`controller_step` - u_k and its status from x_k and I_m(k-1) (34), (47).
    ``config``: the run's :class:`LoopConfig` (default :func:`shared_loop_config`);
    ``compiled``: the compiled steps or the Python ones (default :func:`compiled_by_default`).
    """

    def __init__(self, scenario: Scenario, config: Optional[LoopConfig] = None,
                 compiled: Optional[bool] = None) -> None:
        self.steps = step_functions(_compiled(compiled))
        self.config = stage_configs(_config_of(scenario, config, self.steps))[1]
        self.period_s = self.config.period_s
        self.trajectory = cached_trajectory(partial(self.steps.reference,
                                                    self.config.trajectory))
        self.memory = ControllerMemory(THETA_HAT0, 0)
        _resolve(self.steps, 'reference', self.config.trajectory, 0.0)
        _resolve(self.steps, 'controller_step', self.config.design, (0.0,) * 4, _STATE0,
                 self.memory, False, self.period_s)

    @property
    def dm(self) -> DesignModel:
        """The design model (13)-(19)."""
        return self.config.design

    @property
    def theta_hat(self) -> float:
        """The estimate of C_t (47) the next sample uses."""
        return self.memory.theta_hat

    @property
    def non_finite(self) -> int:
        """Samples whose law gave a non-finite output (0 V commanded instead)."""
        return self.memory.non_finite

    def reset_adaptation(self) -> float:
        """A repair's part in the controller: theta_hat := :data:`THETA_HAT0` from the next
        sample (the leak it compensated is gone; kept, it would be a fault of its own: the law
        would drive the valve against a leak that no longer exists). Returns the theta_hat it
        replaced."""
        old = self.memory.theta_hat
        self.memory = self.memory._replace(theta_hat=THETA_HAT0)
        return old

    def compute(self, state: StateRecord,
                flag_prev: bool) -> Tuple[CommandRecord, ControllerStatusRecord]:
        """(command record, controller-status record) for the state record of sample k."""
        command, status, self.memory = self.steps.controller_step(
            self.config.design, self.trajectory(float(state.t_s)), state, self.memory,
            bool(flag_prev), self.period_s)
        return command, status


class DetectorStage:
    """The detector stage's holder (the detector node's and the replay's):
    :class:`DetectorStageConfig`, :class:`DetectorStageMemory` and the pure step
    :func:`detector_step` - V3, Vr, I_m, r of sample k from x_k (39), (42), (45), (46) - and
    the one owner of "no decision": a sample outside the loop's design envelope
    (:func:`outside_envelope`: a gap in the samples it received, the plant's fail-safe, a late
    command - read from the state record) restarts the bound and holds I_m for
    ``detector.gap_holdoff_s`` after the last such sample.
    Book-keeping: ``transitions`` ((t_s, new I_m) of every change), ``gaps`` (gaps in the
    received samples), ``outside`` (samples outside the envelope), ``missing``.
    ``config``: the run's :class:`LoopConfig` (default :func:`shared_loop_config`);
    ``compiled``: the compiled steps or the Python ones (default :func:`compiled_by_default`).
    """

    def __init__(self, scenario: Scenario, config: Optional[LoopConfig] = None,
                 compiled: Optional[bool] = None) -> None:
        self.steps = step_functions(_compiled(compiled))
        self.config = stage_configs(_config_of(scenario, config, self.steps))[2]
        self.trajectory = cached_trajectory(partial(self.steps.reference,
                                                    self.config.trajectory))
        self.memory = initial_detector_stage_memory()
        cfg = self.config
        _resolve(self.steps, 'reference', cfg.trajectory, 0.0)
        _resolve(self.steps, 'detector_step', cfg.design, cfg.detector, cfg.isolation,
                 self.memory, (0.0,) * 4, _STATE0)
        self.gaps = 0           # gaps in the received samples
        self.outside = 0        # samples outside the envelope (each restarted the bound)
        self.i_m = False        # I_m of the last sample
        self.transitions: List[Tuple[float, bool]] = []  # (t_s, new I_m)

    def _set(self, **changes: Any) -> None:
        self.config = self.config._replace(detector=self.config.detector._replace(**changes))

    persistence_s = property(lambda self: self.config.detector.persistence_s,
                             lambda self, x: self._set(persistence_s=float(x)),
                             doc='The persistence of (45) (s); set: from the next sample.')
    latch = property(lambda self: self.config.detector.latch,
                     lambda self, x: self._set(latch=bool(x)),
                     doc='I_m latched until :meth:`clear`; set: from the next sample.')
    gap_holdoff_s = property(lambda self: self.config.detector.gap_holdoff_s,
                             lambda self, x: self._set(gap_holdoff_s=float(x)),
                             doc='No decision for this long after a sample outside the '
                                 'envelope (s); set: from the next sample.')

    @property
    def last_k(self) -> int:
        """The last sample seen (-1: none yet)."""
        return self.memory.last_k

    @property
    def missing(self) -> int:
        """Samples never received (the sum of the gaps)."""
        return self.memory.missing

    @property
    def flag(self) -> bool:
        """I_m as the next sample starts from (a :meth:`clear` shows here at once)."""
        return self.memory.detector.flag

    @property
    def isolation_model(self) -> IsolationModel:
        return self.config.isolation

    @property
    def isolation_state(self) -> np.ndarray:
        return self.memory.isolation

    def clear(self) -> None:
        """Acknowledge (``/detector/clear``): I_m := 0, persistence count reset; the bound (42)
        goes on."""
        det = self.memory.detector._replace(flag=False, violation_samples=0)
        self.memory = self.memory._replace(detector=det)

    def repair(self, t_next_s: Optional[float] = None) -> bool:
        """A repair's part in the detector, before the sample at ``t_next_s`` (default: the one
        after the last seen): I_m := 0 and the bound (42) restarted from the state of that
        sample, with the gap's hold-off (:func:`~hydro_ftc.core.detector.repaired_memory`; a
        gap before it restarts it there, as any gap does). Returns I_m before."""
        cfg = self.config.detector
        was = self.memory.detector.flag
        t = (self.last_k + 1) * cfg.period_s if t_next_s is None else t_next_s
        self.memory = self.memory._replace(detector=repaired_memory(cfg, t))
        return was

    def update(self, state: StateRecord) -> DetectorStatusRecord:
        """The detector-status record of the state record of sample k."""
        cfg = self.config
        was = self.i_m  # the last output (a clear in between shows as a fall at this sample)
        missing = self.memory.missing
        record, self.memory, outside = self.steps.detector_step(
            cfg.design, cfg.detector, cfg.isolation, self.memory,
            self.trajectory(float(state.t_s)), state)
        if self.memory.missing > missing:
            self.gaps += 1
        if outside:
            self.outside += 1
        flag = record.i_m > 0.5
        if flag != was:
            self.transitions.append((state.t_s, flag))
        self.i_m = flag
        return record


def live_fault_change(old: FaultParams, now_s: float, ct: Optional[float] = None,
                      mu: Optional[float] = None, t_f_s: Optional[float] = None,
                      **classes: Optional[float]) -> FaultParams:
    """The fault after a live change at the latest sample time ``now_s`` (the onset rule of
    :class:`PlantStage`). ``classes``: the other fault classes by their :class:`FaultParams`
    field name (``supply_drop_pa=1.5e6``; None = unchanged); the onset rule treats them like
    C_t (a fault is active while any class is set, :func:`~hydro_ftc.core.plant.fault_active`).
    """
    changes = {name: float(v) for name, v in classes.items() if v is not None}
    unknown = set(changes) - set(FAULT_CLASS_FIELDS)
    if unknown:
        raise ValueError(f'set_fault: unknown fault fields {sorted(unknown)}; allowed: '
                         f'{", ".join(FAULT_CLASS_FIELDS)}')
    active = fault_active(old) and old.t_f_s <= now_s
    if ct is not None:
        changes['ct'] = float(ct)
    if mu is not None:
        changes['mu'] = float(mu)
    candidate = replace(old, **changes)
    if t_f_s is not None:
        onset = float(t_f_s)
    elif changes and not active and fault_active(candidate):
        onset = now_s
    else:
        onset = old.t_f_s
    return replace(candidate, t_f_s=onset)


class LockstepInputs:
    """The controller's input rule in lockstep: sample k is computed once its state and the
    detector status of sample k-1 are both there, in order (k = 0 needs the state only, with
    I_m(-1) = 0). ``add_state`` / ``add_flag`` buffer by sample index; ``ready()`` yields the
    (state, flag_prev) pairs that can be computed now. Records outside the window
    [next, next + ``window``] are rejected (:class:`InvalidRecord` 'window'), so a bogus index
    cannot grow the buffers or stall the loop.
    """

    def __init__(self, window: int = 1000) -> None:
        self.window = window
        self.next_k = 0
        self.states: Dict[int, StateRecord] = {}
        self.flags: Dict[int, bool] = {}

    def add_state(self, state: StateRecord) -> None:
        k = int(state.sample)
        if k < self.next_k:
            raise InvalidRecord('duplicate', f'state of sample {k} already computed')
        check_window(topics.STATE_RECORD, k, self.next_k, self.next_k + self.window)
        self.states.setdefault(k, state)

    def add_flag(self, k: int, flag: bool) -> None:
        if k < self.next_k - 1:
            return  # old: already used
        check_window(topics.DETECTOR_STATUS_RECORD, k, self.next_k - 1,
                     self.next_k + self.window)
        self.flags.setdefault(k, flag)

    def ready(self) -> Iterator[Tuple[StateRecord, bool]]:
        """Yield ``(state, flag_prev)`` for every sample that can be computed now, in order."""
        while True:
            k = self.next_k
            state = self.states.get(k)
            if state is None:
                return
            if k == 0:
                flag = False
            elif (k - 1) in self.flags:
                flag = self.flags.pop(k - 1)
            else:
                return
            del self.states[k]
            self.next_k = k + 1
            yield state, flag


class ClosedLoop:
    """Plant, controller and detector of one scenario, stepped together: :func:`loop_step`.

    :meth:`step` runs sample k exactly as the lockstep graph does and returns its five records
    (state, command, controller status, detector status, truth) in :data:`topics.RECORDS`
    order. ``compiled``: the compiled :func:`loop_step` or the Python one (default
    :func:`compiled_by_default`, as the stage holders: the graph's path).
    """

    def __init__(self, scenario: Scenario, compiled: Optional[bool] = None) -> None:
        self.scenario = scenario
        self.steps = step_functions(_compiled(compiled))
        self.config = shared_loop_config(scenario, self.steps.compiled)
        self.fault = scenario.fault  # the fault in force (config.fault: as the steps take it)
        self.state = initial_loop_state(scenario.plant)
        self.noise = SensorNoise(scenario.sensor.seed) if self.config.sensors_on else None
        self._no_noise = (0.0,) * NOISE_CHANNELS
        self.k = 0
        _resolve(self.steps, 'loop_step', self.config, self.state, 0, self._no_noise)

    def set_fault(self, ct: Optional[float] = None, mu: Optional[float] = None,
                  t_f_s: Optional[float] = None, **classes: Optional[float]) -> FaultParams:
        """A live fault change before sample k (the plant at t_k; the onset rule of
        :class:`PlantStage`, "now" = t_k); the new fault."""
        now = self.k * self.config.period_s
        self.fault = live_fault_change(self.fault, now, ct, mu, t_f_s, **classes)
        self.config = self.config._replace(fault=self.steps.fault(self.fault))
        return self.fault

    def clear_alarm(self) -> None:
        """Acknowledge a latched alarm (``/detector/clear``) before sample k: I_m := 0,
        persistence count reset (the controller still gets the I_m(k-1) already computed)."""
        st = self.state
        det = st.detector.detector._replace(flag=False, violation_samples=0)
        self.state = st._replace(detector=st.detector._replace(detector=det))

    def repair(self) -> FaultParams:
        """Repair before sample k (``hydro-ftc fault clear``): the leak removed (C_t := 0, the
        onset rule of :class:`PlantStage`), theta_hat := :data:`THETA_HAT0`, I_m := 0 and the
        bound (42) restarted from the state of sample k with the gap's hold-off
        (:func:`~hydro_ftc.core.detector.repaired_memory`; the controller still gets the I_m(k-1)
        already computed, as after :meth:`clear_alarm`); the new fault. The graph makes the
        same three changes by three calls (:meth:`PlantStage.set_fault`,
        :meth:`ControllerStage.reset_adaptation`, :meth:`DetectorStage.repair`)."""
        fault = self.set_fault(ct=0.0)
        st = self.state
        det = repaired_memory(self.config.detector, self.k * self.config.period_s)
        self.state = st._replace(controller=st.controller._replace(theta_hat=THETA_HAT0),
                                 detector=st.detector._replace(detector=det))
        return fault

    def step(self) -> SampleRecords:
        """Sample k: measure, detect, control, hold u_k to k+1; the records of sample k."""
        noise = self.noise.next() if self.noise is not None else self._no_noise
        records, self.state = self.steps.loop_step(self.config, self.state, self.k, noise)
        self.k += 1
        return records
