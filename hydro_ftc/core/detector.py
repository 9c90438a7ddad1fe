"""Performance-oriented fault detector: V3 (39), Vr(t) (42), I_m (45), residual r (46).

The detector needs only the measured state, the reference trajectory and the shared design
parameters - not the controller's internals: z2 and z3 come from the same
:func:`~hydro_ftc.core.controller.backstepping_errors` the controller uses.

Decision rule. (45) as written is instantaneous. The paper defines a severe fault as a
violation of (41) "for a period time" (Sec. 3.4); ``persistence_s`` makes that period
explicit: I_m rises once V3 > Vr has held for at least ``persistence_s`` without a break
(0 = the instantaneous test (45)). With ``latch`` I_m stays 1 until :meth:`Detector.clear`
(the FTC then keeps adapting); without it I_m follows the persistent violation.

Data gaps. A gap in the received samples (the caller passes ``gap_samples`` > 0: states were
lost or the loop stalled, so the plant ran open with a held command) is "no decision", not a
violation. The bound (42) assumed the closed loop since t = 0; after the gap it is restarted
from the sample that ends it (t0 := t_gap, V3(0) := V3(t_gap): Theorem 5 holds from any
initial time), and for ``gap_holdoff_s`` after that sample I_m keeps its value, the persistence
count is reset and violations are not counted (``no_decision`` is reported). Measured: after a
0.35 s stall of the plant, V3/Vr reached 2e4 against the bound from t = 0; against the
restarted bound there is no false alarm (test/test_graph_hardening.py). Offline runs have no
gaps. No ROS import.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

if TYPE_CHECKING:
    from .controller import DesignModel
    from .params import DesignParams, DetectorParams

from .controller import backstepping_errors, lyapunov_v3


def decay_rate(design: DesignParams, m_kg: float) -> float:
    """lambda = 2 min(k2s1 / m, k3s1) of Theorem 5 (1/s)."""
    return 2.0 * min(design.k2s1 / m_kg, design.k3s1)


def threshold_vr(t_s: float, v3_0: float, lam: float, eps: float) -> float:
    """Prescribed performance index Vr(t) = exp(-lam t) V3(0) + eps/lam (1 - exp(-lam t)) (42)."""
    e = math.exp(-lam * t_s)
    return e * v3_0 + eps / lam * (1.0 - e)


@dataclass
class DetectorOutput:
    """One sample of the detector."""

    v3: float
    vr: float
    i_m: bool          # fault flag I_m (45) after the persistence/latch rule
    residual: float    # r (46): V3 while I_m = 1, else 0
    raw_violation: bool  # V3 > Vr at this sample (the bare test (45))
    no_decision: bool = False  # inside the hold-off after a data gap (I_m held)


class Detector:
    """Evaluates (39), (42), (45), (46) once per sample from the measured state."""

    def __init__(self, dm: DesignModel, design: DesignParams, detector_params: DetectorParams,
                 trajectory: Callable, period_s: float, t0_s: float = 0.0) -> None:
        self.dm = dm
        self.trajectory = trajectory
        self.period_s = period_s
        self.lam = decay_rate(design, dm.m)
        self.eps = design.eps2 + design.eps3
        self.persistence_s = detector_params.persistence_s
        self.latch = detector_params.latch
        self.gap_holdoff_s = detector_params.gap_holdoff_s
        self.gaps = 0
        (self.v3_0, self.t0_s, self.flag, self.violation_samples,
         self.holdoff_until_s) = initial_detector_state(t0_s)
        self.transitions = []  # (t_s, new I_m)

    def clear(self) -> None:
        """Clear a latched alarm (I_m := 0, persistence count reset)."""
        self.flag = False
        self.violation_samples = 0

    def state(self) -> tuple:
        """The detector's memory as the tuple :func:`detector_update` takes."""
        return (self.v3_0, self.t0_s, self.flag, self.violation_samples, self.holdoff_until_s)

    def update(self, t_s: float, y: float, v: float, p1: float, p2: float,
               gap_samples: int = 0) -> DetectorOutput:
        """Detector output for the measured state of the sample at ``t_s``.

        ``gap_samples``: samples missing just before this one (0 = none; see the module
        docstring on data gaps).
        """
        was = self.flag
        v3, vr, flag, residual, raw, no_decision, st = detector_update(
            self.dm, self.lam, self.eps, self.persistence_s, self.latch, self.gap_holdoff_s,
            self.period_s, self.state(), self.trajectory(t_s), t_s, y, v, p1, p2, gap_samples)
        self.v3_0, self.t0_s, self.flag, self.violation_samples, self.holdoff_until_s = st
        if gap_samples > 0:
            self.gaps += 1
        if flag != was:
            self.transitions.append((t_s, flag))
        return DetectorOutput(v3, vr, flag, residual, raw, no_decision)


def initial_detector_state(t0_s: float = 0.0) -> tuple:
    """The memory :func:`detector_update` starts from: ``(v3_0, t0_s, flag, violation_samples,
    holdoff_until_s)`` with V3(0) not yet seen (NaN), no alarm, no hold-off."""
    return (math.nan, t0_s, False, 0, -math.inf)


def detector_update(dm: DesignModel, lam: float, eps: float, persistence_s: float,
                    latch: bool, gap_holdoff_s: float, period_s: float, state: tuple,
                    ref: tuple, t_s: float, y: float, v: float, p1: float, p2: float,
                    gap_samples: int) -> tuple:
    """One sample of (39), (42), (45), (46) with persistence, latch and the data-gap rule.

    ``state`` = ``(v3_0, t0_s, flag, violation_samples, holdoff_until_s)`` (v3_0 NaN before
    the first sample). Returns ``(v3, vr, i_m, residual, raw_violation, no_decision,
    new_state)``.
    """
    v3_0, t0_s, flag, violations, holdoff_until = state
    _, z2, z3, _, _, _ = backstepping_errors(dm, ref, y, v, p1, p2)
    v3 = lyapunov_v3(dm, z2, z3)
    if v3_0 != v3_0:  # NaN: first sample
        v3_0 = v3
    vr = threshold_vr(t_s - t0_s, v3_0, lam, eps)
    if gap_samples > 0:
        # the loop ran open during the gap: restart the prescribed performance bound (42)
        # from the state at the end of the gap (Theorem 5 holds from any initial time)
        holdoff_until = t_s + gap_holdoff_s
        t0_s, v3_0 = t_s, v3
        vr = v3
    raw = v3 > vr
    if gap_samples > 0 or t_s < holdoff_until - 1e-12:
        return (v3, vr, flag, v3 if flag else 0.0, raw, True,
                (v3_0, t0_s, flag, 0, holdoff_until))
    violations = violations + 1 if raw else 0
    persistent = raw and (violations * period_s >= persistence_s - 1e-12)
    new_flag = (flag or persistent) if latch else persistent
    return (v3, vr, new_flag, v3 if new_flag else 0.0, raw, False,
            (v3_0, t0_s, new_flag, violations, holdoff_until))
