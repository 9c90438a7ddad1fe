"""Performance-oriented fault detector: V3 (39), Vr(t) (42), I_m (45), residual r (46).

The detector needs only the measured state, the reference trajectory and the shared design
parameters - not the controller's internals: z2 and z3 come from the same
:func:`~hydro_ftc.core.controller.backstepping_errors` the controller uses.

Decision rule. (45) as written is instantaneous. The paper defines a severe fault as a
violation of (41) "for a period time" (Sec. 3.4); ``persistence_s`` makes that period
explicit: I_m rises once V3 > Vr has held for at least ``persistence_s`` without a break
(0 = the instantaneous test (45)). With ``latch`` I_m stays 1 until acknowledged
(:meth:`hydro_ftc.core.engine.DetectorStage.clear`; the FTC then keeps adapting); without it
I_m follows the persistent violation.

No decision. The bound (42) holds for the closed loop of the design: the law's command of
every sample held over the next period. A sample whose preceding period was outside that
envelope (the caller passes ``outside_envelope``: a data gap, the watchdog's fail-safe, a
late command - the rule that decides it is :func:`hydro_ftc.core.engine.detector_step`) is
"no decision", not a violation: the bound is restarted from it (t0 := t_k, V3(0) := V3(t_k):
Theorem 5 holds from any initial time), I_m keeps its value, the persistence count is reset,
and for ``gap_holdoff_s`` after it violations are not counted (``no_decision`` is reported).
Every sample outside the envelope restarts the hold-off, so it ends only once the loop has
run ``gap_holdoff_s`` inside its envelope - however long a stall or an overload lasts.

Acknowledge and repair (the paper has neither: its I_m of (45) never falls once the fault is
there). An *acknowledgement* (:meth:`hydro_ftc.core.engine.DetectorStage.clear`) is I_m := 0,
nothing else - the bound (42) goes on, so while V3 > Vr holds I_m rises again at once.
:func:`repaired_memory` is the detector's part of a *repair* (the leak removed,
:meth:`hydro_ftc.core.engine.ClosedLoop.repair`): I_m := 0 and the bound restarted at the next
sample from the state there (t0 := t_k, V3(0) := V3(t_k), so Vr(t_k) = V3(t_k)) with the
hold-off of a gap - the same restart as "no decision", for the same reason: the loop was changed
from outside (plant, law and detector by three calls, milliseconds apart in a live graph), and
Theorem 5 holds from any initial time.
No ROS import.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple, Tuple

if TYPE_CHECKING:
    from .controller import DesignModel, MeasuredFields, Reference
    from .params import DesignParams, DetectorParams

from .controller import backstepping_errors, lyapunov_v3
from .plant import EXP_ZERO_BELOW


def decay_rate(design: DesignParams, m_kg: float) -> float:
    """lambda = 2 min(k2s1 / m, k3s1) of Theorem 5 (1/s)."""
    return 2.0 * min(design.k2s1 / m_kg, design.k3s1)


def threshold_vr(t_s: float, v3_0: float, lam: float, eps: float) -> float:
    """Prescribed performance index Vr(t) = exp(-lam t) V3(0) + eps/lam (1 - exp(-lam t)) (42).

    exp(-lam t) is exactly 0.0 once -lam t < :data:`hydro_ftc.core.plant.EXP_ZERO_BELOW`; it
    is then not called (the same value; with lam = 100/s every sample from t = 7.5 s on, where
    libm's underflow path - errno, the SVID wrapper - cost ~25-32 ns a call against ~10)."""
    x = -lam * t_s
    e = 0.0 if x < EXP_ZERO_BELOW else math.exp(x)
    return e * v3_0 + eps / lam * (1.0 - e)


class DetectorConfig(NamedTuple):
    """The detector's constants (``persistence_s``, ``latch``, ``gap_holdoff_s`` may change
    live: a new config from the next sample)."""

    lam: float            # decay rate lambda of (42), 1/s
    eps: float            # eps = eps2 + eps3 of (42)
    persistence_s: float
    latch: bool
    gap_holdoff_s: float
    period_s: float


def detector_config(dm: DesignModel, design: DesignParams, detector_params: DetectorParams,
                    period_s: float) -> DetectorConfig:
    """The :class:`DetectorConfig` of the design and detector parameters (lambda: Theorem 5,
    eps = eps2 + eps3: the only place these two are formed)."""
    return DetectorConfig(decay_rate(design, dm.m), design.eps2 + design.eps3,
                          detector_params.persistence_s, detector_params.latch,
                          detector_params.gap_holdoff_s, period_s)


class DetectorMemory(NamedTuple):
    """What the detector carries from one sample to the next."""

    v3_0: float             # V3 at the start t0 of the bound (42); NaN before the first sample
    t0_s: float             # start of the bound (42)
    flag: bool              # I_m
    violation_samples: int  # consecutive samples with V3 > Vr (persistence count)
    holdoff_until_s: float  # no decision before this time (-inf: none)


class DetectorOutput(NamedTuple):
    """One sample of the detector."""

    v3: float
    vr: float
    i_m: bool            # fault flag I_m (45) after the persistence/latch rule
    residual: float      # r (46): V3 while I_m = 1, else 0
    raw_violation: bool  # V3 > Vr at this sample (the bare test (45))
    no_decision: bool    # outside the envelope or inside the hold-off after it (I_m held)


def initial_detector_state(t0_s: float = 0.0) -> DetectorMemory:
    """The memory :func:`detector_update` starts from: V3(0) not yet seen (NaN), no alarm, no
    hold-off."""
    return DetectorMemory(math.nan, t0_s, False, 0, -math.inf)


def repaired_memory(cfg: DetectorConfig, t_next_s: float) -> DetectorMemory:
    """The memory after a repair before the sample at ``t_next_s``: no alarm, no violation
    counted, the bound (42) restarted there from the state of that sample (V3(0) not yet seen:
    NaN, t0 = ``t_next_s``, so Vr = V3 at that sample) and no decision until ``t_next_s +
    gap_holdoff_s`` (module docstring, "Acknowledge and repair")."""
    return DetectorMemory(math.nan, t_next_s, False, 0, t_next_s + cfg.gap_holdoff_s)


def detector_update(dm: DesignModel, cfg: DetectorConfig, memory: DetectorMemory,
                    ref: Reference, t_s: float, state: MeasuredFields, outside_envelope: bool
                    ) -> Tuple[DetectorOutput, DetectorMemory]:
    """One sample of (39), (42), (45), (46) with persistence, latch and the no-decision rule,
    for the measured ``state`` at ``t_s`` (fields ``y_m``, ``v_mps``, ``p1_pa``, ``p2_pa``: a
    state record or a :class:`~hydro_ftc.core.controller.MeasuredState`).

    Returns ``(DetectorOutput, DetectorMemory)`` (the memory for the next sample).
    """
    v3_0, t0_s, flag = memory.v3_0, memory.t0_s, memory.flag
    violations, holdoff_until = memory.violation_samples, memory.holdoff_until_s
    _, z2, z3, _, _, _ = backstepping_errors(dm, ref, state.y_m, state.v_mps, state.p1_pa,
                                             state.p2_pa)
    v3 = lyapunov_v3(dm, z2, z3)
    if v3_0 != v3_0:  # NaN: first sample
        v3_0 = v3
    vr = threshold_vr(t_s - t0_s, v3_0, cfg.lam, cfg.eps)
    if outside_envelope:
        # the loop ran outside its design envelope: restart the prescribed performance bound
        # (42) from the state of this sample (Theorem 5 holds from any initial time)
        holdoff_until = t_s + cfg.gap_holdoff_s
        t0_s, v3_0 = t_s, v3
        vr = v3
    raw = v3 > vr
    if outside_envelope or t_s < holdoff_until - 1e-12:
        return (DetectorOutput(v3, vr, flag, v3 if flag else 0.0, raw, True),
                DetectorMemory(v3_0, t0_s, flag, 0, holdoff_until))
    violations = violations + 1 if raw else 0
    persistent = raw and (violations * cfg.period_s >= cfg.persistence_s - 1e-12)
    new_flag = (flag or persistent) if cfg.latch else persistent
    return (DetectorOutput(v3, vr, new_flag, v3 if new_flag else 0.0, raw, False),
            DetectorMemory(v3_0, t0_s, new_flag, violations, holdoff_until))
