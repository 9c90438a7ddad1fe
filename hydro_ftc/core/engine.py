"""The closed-loop engine: the per-sample protocol in one place (no ROS import).

Sample semantics, used by :func:`hydro_ftc.core.simulator.simulate` (all three stages in one
process, :class:`ClosedLoop`) and by the plant, controller and detector nodes (one stage each,
wired to topics):

* sample k at t_k = k T: :meth:`PlantStage.sample` gives the measured state x_k
  (:data:`~hydro_ftc.core.topics.STATE_RECORD`) and the plant truth
  (:data:`~hydro_ftc.core.topics.PLANT_TRUTH_RECORD`);
* :meth:`DetectorStage.update` turns x_k into V3_k (39), Vr_k (42), I_m(k) (45), r_k (46);
* :meth:`ControllerStage.compute` turns x_k and I_m(k-1) (the flag of the previous sample; 0 for
  k = 0) into u_k (34) and advances theta_hat (47);
* :meth:`PlantStage.apply` holds u_k over [t_k, t_k+1) (zero-order hold) and integrates to
  x_k+1 (:meth:`PlantStage.hold` holds the last input over elapsed periods in realtime).

Records are typed (NamedTuples of :mod:`hydro_ftc.core.topics`), so nothing is read by position.
Inputs that cross a process boundary are checked by :func:`validate` first: a record with a
non-finite value, a non-integral or out-of-window sample index, or a time that is not k T is
rejected (:class:`InvalidRecord`), never integrated or published.

Live fault changes (:meth:`PlantStage.set_fault`) follow one documented onset rule; the truth
record carries the fault actually in force (C_t, mu, onset T_f), so analysis reads what the
plant did, not what a file said.

The command watchdog (:class:`FailSafe`) is core too: what the plant holds when the controller
falls silent (``zero``: 0 V, valve centred; ``hold``: a proportional position hold at the
position where it tripped).
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from typing import Callable, Dict, Optional, Tuple

from . import topics
from .controller import Controller, DesignModel
from .detector import Detector
from .params import FaultParams, Scenario
from .plant import M3PS_TO_LPM, Plant, fault_leak_flow_m3ps, fault_profile
from .sensors import NOISE_CHANNELS, initial_estimator_state, measure, sensors_enabled
from .trajectory import make_trajectory

StateRecord = topics.STATE_RECORD.record
CommandRecord = topics.COMMAND_RECORD.record
ControllerStatusRecord = topics.CONTROLLER_STATUS_RECORD.record
DetectorStatusRecord = topics.DETECTOR_STATUS_RECORD.record
PlantTruthRecord = topics.PLANT_TRUTH_RECORD.record

MAX_SAMPLE_INDEX = 2 ** 53
"""Largest sample index a float64 holds exactly."""


def cached_trajectory(traj: Callable) -> Callable:
    """``traj`` with a one-entry cache: controller, detector and recording ask for the same t."""
    last = [None, None]

    def cached(t_s):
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


def validate(rtype: topics.RecordType, values, period_s: float):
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
    """What the plant applies while no valid command arrives (``mode``: zero | hold).

    ``zero``: u = 0 V, the spool centred (the actuator stops, drifting only with the leak and
    the load). ``hold``: u = sat(-k_p (y - y_trip)), a proportional position hold at the
    position where the watchdog tripped (``gain_vpm`` V/m), which also fights a leak.
    """

    MODES = ('zero', 'hold')

    def __init__(self, mode: str = 'zero', gain_vpm: float = 500.0) -> None:
        if mode not in self.MODES:
            raise ValueError(f'fail-safe mode {mode!r} not in {self.MODES}')
        self.mode = mode
        self.gain_vpm = gain_vpm
        self.y_trip_m: Optional[float] = None

    def trip(self, y_m: float) -> None:
        """Start holding (records the position)."""
        self.y_trip_m = y_m

    def command_v(self, y_m: float) -> float:
        """The fail-safe valve command at position ``y_m``."""
        if self.mode == 'zero' or self.y_trip_m is None:
            return 0.0
        return -self.gain_vpm * (y_m - self.y_trip_m)


# --- the three stages -----------------------------------------------------------------------
class PlantStage:
    """The plant's side of the loop: measurement and truth of sample k, ZOH integration, the
    fault in force and its live changes.

    Onset rule of a live change (:meth:`set_fault`): if the change gives ``t_f_s``, that is the
    onset. Otherwise, a change of C_t or mu while no fault is active (C_t was 0, or the onset
    is still ahead) starts the fault *now*: T_f = the time of the latest sample, t_k, so the
    profile eta (12) is 0 at t_k and grows over the next period - exactly what
    :func:`~hydro_ftc.core.simulator.simulate` gives with ``fault.t_f_s = t_k``. A change of C_t or
    mu while the fault is active keeps its onset (eta goes on); C_t = 0 ends the fault.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.period_s = scenario.sim.control_period_s
        self.plant = Plant(scenario.plant, scenario.fault)
        self.k = 0
        self.failsafe = False  # the input held over the last period was the fail-safe's
        self.sensors = scenario.sensor
        self.sensors_on = sensors_enabled(scenario.sensor)
        self.rng = np.random.Generator(np.random.PCG64(scenario.sensor.seed))
        self.estimator = initial_estimator_state()
        self._noise = np.empty((0, NOISE_CHANNELS))
        self._noise_i = 0
        self.measured_k = -1  # the last sample measured (the noise of each sample drawn once)

    def _normals(self):
        """The 5 standard normals of the next sample (drawn in blocks; same stream)."""
        if self._noise_i >= len(self._noise):
            self._noise = self.rng.standard_normal((1000, NOISE_CHANNELS))
            self._noise_i = 0
        row = self._noise[self._noise_i]
        self._noise_i += 1
        return row.tolist()

    @property
    def fault(self) -> FaultParams:
        return self.plant.fault

    def sample(self, k: int) -> Tuple[tuple, tuple]:
        """(state record, truth record) of sample ``k`` (the plant must be at t_k)."""
        plant = self.plant
        t = k * self.period_s
        plant.t_s = t  # exact sample time, no drift from repeated addition
        self.k = k
        y, v, a, p1, p2, xv = plant.measurement()
        fault = plant.fault
        eta = fault_profile(t, fault) if fault.ct > 0.0 else 0.0
        fault_flow = fault_leak_flow_m3ps(p1, p2, t, plant.params, fault)
        truth = PlantTruthRecord(k, t, plant.leak_flow_m3ps() * M3PS_TO_LPM,
                                 fault_flow * M3PS_TO_LPM, fault.ct, fault.mu, fault.t_f_s, eta,
                                 plant.u_applied_v, 1.0 if self.failsafe else 0.0, y, v, p1, p2)
        if self.sensors_on:
            if k != self.measured_k:
                while self.measured_k + 1 < k:  # skipped samples (realtime): row k is sample k
                    self._normals()
                    self.measured_k += 1
                self.measured_k = k
                self._measured = measure(self.sensors, self.period_s, y, v, a, p1, p2,
                                         self._normals(), self.estimator)
                self.estimator = self._measured[5]
            y, v, a, p1, p2 = self._measured[:5]
        return StateRecord(k, t, y, v, a, p1, p2, xv), truth

    def apply(self, u_v: float, failsafe: bool = False) -> None:
        """Hold ``u_v`` over [t_k, t_k+1) and integrate to the next sample."""
        plant = self.plant
        plant.t_s = self.k * self.period_s
        plant.step(u_v, self.period_s)
        self.failsafe = failsafe
        self.k += 1

    def hold(self, u_v: float, until_k: int, failsafe: bool = False) -> None:
        """Hold ``u_v`` from the current sample up to sample ``until_k`` (realtime catch-up)."""
        while self.k < until_k:
            self.apply(u_v, failsafe)

    def set_fault(self, ct: Optional[float] = None, mu: Optional[float] = None,
                  t_f_s: Optional[float] = None) -> FaultParams:
        """Change the fault from the next integration step (onset rule above); the new fault."""
        old = self.plant.fault
        now = self.k * self.period_s
        active = old.ct > 0.0 and old.t_f_s <= now
        new_ct = old.ct if ct is None else float(ct)
        new_mu = old.mu if mu is None else float(mu)
        if t_f_s is not None:
            onset = float(t_f_s)
        elif (ct is not None or mu is not None) and not active and new_ct > 0.0:
            onset = now
        else:
            onset = old.t_f_s
        fault = replace(old, ct=new_ct, mu=new_mu, t_f_s=onset)
        self.plant.set_fault(fault)
        return fault


class ControllerStage:
    """The controller's side: u_k and its status from x_k and I_m(k-1) (34), (47).

    The command is always finite: if the law yields a non-finite u or theta_hat (it cannot for a
    validated state, but the guard is cheap), theta_hat is restored, 0 V is commanded and
    ``non_finite`` counts it.
    """

    def __init__(self, scenario: Scenario, trajectory: Optional[Callable] = None) -> None:
        self.period_s = scenario.sim.control_period_s
        self.trajectory = trajectory or cached_trajectory(make_trajectory(scenario.trajectory))
        self.controller = Controller(DesignModel.for_scenario(scenario),
                                     self.trajectory, self.period_s)
        self.non_finite = 0

    def compute(self, state, flag_prev: bool) -> Tuple[tuple, tuple]:
        """(command record, controller-status record) for the state record of sample k."""
        ctl = self.controller
        theta_before = ctl.theta_hat
        out = ctl.compute(state.t_s, state.y_m, state.v_mps, state.a_mps2, state.p1_pa,
                          state.p2_pa, flag_prev)
        u = out.u_v
        # u_unsat too: min/max saturation turns a NaN law into +u_max, which looks finite
        if not (math.isfinite(out.u_unsat_v) and math.isfinite(u)
                and math.isfinite(ctl.theta_hat)):
            self.non_finite += 1
            ctl.theta_hat = theta_before
            u = 0.0
        k, t = state.sample, state.t_s
        command = CommandRecord(k, t, u)
        status = ControllerStatusRecord(k, t, self.trajectory(t)[0], out.theta_hat,
                                        out.leak_lpm_est, out.z1_m, out.z2_mps, out.z3_n,
                                        out.u_unsat_v, 1.0 if out.ftc_active else 0.0)
        return command, status


class DetectorStage:
    """The detector's side: V3, Vr, I_m, r of sample k from x_k (39), (42), (45), (46).

    Tracks the last sample index it saw and passes the gap to the detector (a gap is "no
    decision", :mod:`hydro_ftc.core.detector`).
    """

    def __init__(self, scenario: Scenario, trajectory: Optional[Callable] = None) -> None:
        T = scenario.sim.control_period_s
        self.trajectory = trajectory or cached_trajectory(make_trajectory(scenario.trajectory))
        dm = DesignModel.for_scenario(scenario)
        self.detector = Detector(dm, scenario.design, scenario.detector, self.trajectory, T)
        self.last_k = -1
        self.missing = 0  # samples never received (sum of the gaps)
        self.open_loop = False       # the plant holds its fail-safe command (not the law's)
        self._restart_pending = False

    def set_open_loop(self, active: bool) -> None:
        """The plant's command watchdog holds (True) or released (False) the fail-safe: the
        loop is open, like during a data gap, so each such sample - and the first after the
        release - is "no decision" and restarts the bound (42)."""
        if self.open_loop and not active:
            self._restart_pending = True
        self.open_loop = bool(active)

    def update(self, state) -> tuple:
        """The detector-status record of the state record of sample k."""
        k = int(state.sample)
        gap = k - self.last_k - 1 if self.last_k >= 0 else 0
        if gap > 0:
            self.missing += gap
        self.last_k = k
        gap = max(gap, 0)
        if self.open_loop or self._restart_pending:
            gap, self._restart_pending = max(gap, 1), False
        out = self.detector.update(state.t_s, state.y_m, state.v_mps, state.p1_pa,
                                   state.p2_pa, gap_samples=gap)
        return DetectorStatusRecord(k, state.t_s, out.v3, out.vr, 1.0 if out.i_m else 0.0,
                                    out.residual, 1.0 if out.raw_violation else 0.0,
                                    1.0 if out.no_decision else 0.0)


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
        self.states: Dict[int, tuple] = {}
        self.flags: Dict[int, bool] = {}

    def add_state(self, state) -> None:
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

    def ready(self):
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
    """Plant, controller and detector stages of one scenario, stepped together.

    :meth:`step` runs sample k exactly as the lockstep graph does and returns its five records
    (state, command, controller status, detector status, truth) in :data:`topics.RECORDS`
    order.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        traj = cached_trajectory(make_trajectory(scenario.trajectory))
        self.plant = PlantStage(scenario)
        self.controller = ControllerStage(scenario, traj)
        self.detector = DetectorStage(scenario, traj)
        self.flag_prev = False
        self.k = 0

    def step(self) -> Tuple[tuple, tuple, tuple, tuple, tuple]:
        """Sample k: measure, detect, control, hold u_k to k+1; the records of sample k."""
        state, truth = self.plant.sample(self.k)
        det = self.detector.update(state)
        command, status = self.controller.compute(state, self.flag_prev)
        self.plant.apply(command.u_v)
        self.flag_prev = det.i_m > 0.5
        self.k += 1
        return state, command, status, det, truth


def trace_row(records) -> tuple:
    """One trace row (:data:`topics.TRACE_FIELDS` order) of the five records of a sample."""
    state = records[0]
    row = tuple(state)
    for rec in records[1:]:
        row += rec[2:]
    return row
