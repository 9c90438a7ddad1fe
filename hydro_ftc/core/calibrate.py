"""Thresholds from data: eps3 and the persistence from the detector's own margins on a
fault-free recording (no ROS import; issue 31 part 3, ``hydro-ftc design-threshold
--from-bag``).

The detector decides I_m from V3 (39) against Vr (42), Vr(t) = exp(-lambda (t - t0)) V3(t0) +
eps / lambda (1 - exp(-lambda (t - t0))) with eps = eps2 + eps3, restarted at every sample
outside the loop's envelope ("no decision", :func:`hydro_ftc.core.engine.outside_envelope`),
and the persistence rule of :mod:`hydro_ftc.core.detector`. V3 does not depend on eps3 nor on
the persistence; the restarts and the hold-off do not either. So one pass of the detector over
the recorded states (:func:`detector_margins`: the detector's own update, the envelope rule
of the detector stage; the isolation stage is not needed for I_m) gives V3, the restarts and
the no-decision samples, and :func:`vr_of` gives Vr for any eps exactly
(test_calibrate.py holds it to the detector's own Vr).

Choice (:func:`calibrate`): for each persistence candidate p the smallest eps3
(:func:`min_eps3`, bisection: the longest run of V3 > Vr among the decision samples must stay
shorter than p's sample count) with which the recording raises no alarm even with eps =
(eps2 + eps3) and p divided by ``margin`` (default 2: Vr's ultimate bound eps / lambda and the
persistence halved; the false-alarm margin the recording shows, not a noise model), at least
:data:`EPS3_FLOOR`.
The chosen p is the smallest whose eps3 is within
:data:`PERSISTENCE_GAIN` of the smallest over the candidates (a longer persistence delays
every detection by itself; it is worth it only where it buys sensitivity), eps3 rounded up to
two digits. ``delta_q`` is scaled with sqrt(eps3) so that the controller's k3s2 = delta_q^2 /
(4 eps3) (35) - and with it the recorded closed loop - stays what it was: the recording stays
valid evidence for the new setting. The exposure it was checked on is the recording's decision
time; with no alarm in it the one-sided 95 % upper bound of the false-alarm rate is 2.996 per
that time.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, Sequence

import numpy as np

DEFAULT_PERSISTENCE = (0.0, 0.002, 0.005, 0.01, 0.02)
DEFAULT_MARGIN = 2.0
PERSISTENCE_GAIN = 1.5
EPS3_FLOOR = 1.0e3
"""The smallest eps3 chosen (N^2/s; 1 % of Table 2's): where eps2 alone keeps the recording
free of alarms, eps3 is this and a note says that more sensitivity needs a smaller eps2 (a
controller change, k2s2 of (29): simulate it)."""
POISSON_95_ZERO = 2.996
"""One-sided 95 % upper bound of a Poisson mean when none was seen (-ln 0.05)."""


@dataclass
class Margins:
    """The detector over a recording: V3, Vr (at the recorded eps), the restart samples, the
    no-decision samples, times; lambda and the recorded eps2, eps3."""

    t_s: np.ndarray
    v3: np.ndarray
    vr: np.ndarray
    restart: np.ndarray
    no_decision: np.ndarray
    i_m: np.ndarray
    lam: float
    eps2: float
    eps3: float
    period_s: float


def detector_margins(trace: Mapping[str, np.ndarray], scenario: Any) -> Margins:
    """One pass of the detector stage (:class:`hydro_ftc.core.engine.DetectorStage`, the
    node's, with its envelope rule :func:`hydro_ftc.core.engine.outside_envelope` and its
    path, Python or compiled) over the recorded states of ``trace`` (sample order; fields
    ``sample``, ``t_s``, ``y_m``, ``v_mps``, ``p1_pa``, ``p2_pa``, ``held_command_sample``;
    ``xv_a`` if there, for the isolation the stage also runs)."""
    from .engine import DetectorStage, StateRecord
    T = scenario.sim.control_period_s
    stage = DetectorStage(scenario)
    n = len(trace['t_s'])
    v3, vr = np.empty(n), np.empty(n)
    restart, nd, im = np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, bool)
    xv = trace['xv_a'] if 'xv_a' in trace else np.zeros(n)
    cols = [np.asarray(c, dtype=float).tolist() for c in (
        trace['sample'], trace['t_s'], trace['y_m'], trace['v_mps'], trace['p1_pa'],
        trace['p2_pa'], xv, trace['held_command_sample'])]
    for i, (k, t, y, v, p1, p2, x, held) in enumerate(zip(*cols)):
        outside = stage.outside
        out = stage.update(StateRecord(k, t, y, v, 0.0, p1, p2, x, held))
        v3[i], vr[i], restart[i] = out.v3, out.vr, stage.outside > outside
        nd[i], im[i] = out.no_decision > 0.5, out.i_m > 0.5
    return Margins(np.asarray(trace['t_s'], dtype=float), v3, vr, restart, nd, im,
                   stage.config.detector.lam, scenario.design.eps2, scenario.design.eps3, T)


def vr_of(m: Margins, eps: float) -> np.ndarray:
    """Vr (42) at every sample for ``eps`` = eps2 + eps3, with the recording's restarts (the
    first bound starts at t0 = 0 from the first sample's V3, as the detector's)."""
    n = len(m.t_s)
    idx = np.where(m.restart, np.arange(n), 0)
    start = np.maximum.accumulate(idx)
    t0 = np.where(start == 0, 0.0, m.t_s[start])
    t0 = np.where((start == 0) & m.restart[0], m.t_s[0], t0)
    e = np.exp(-m.lam * (m.t_s - t0))
    return e * m.v3[start] + eps / m.lam * (1.0 - e)


def longest_run(m: Margins, eps: float) -> int:
    """The longest run of consecutive decision samples with V3 > Vr(eps) (a no-decision
    sample ends a run, as the detector's count)."""
    hit = (m.v3 > vr_of(m, eps)) & ~m.no_decision
    if not hit.any():
        return 0
    d = np.diff(np.concatenate([[0], hit.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return int((ends - starts).max())


def samples_of(persistence_s: float, period_s: float) -> int:
    """The violating samples in a row that raise I_m with this persistence (>= 1)."""
    return max(1, math.ceil((persistence_s - 1e-12) / period_s - 1e-9))


def min_eps3(m: Margins, persistence_s: float, margin: float, lo: float = EPS3_FLOOR,
             hi: float = 1e12) -> float:
    """The smallest eps3 in [lo, hi] with no alarm on the recording with eps = (eps2 + eps3)
    / ``margin`` and the persistence / ``margin`` (inf if none)."""
    need = samples_of(persistence_s / margin, m.period_s)

    def clean(eps3: float) -> bool:
        return longest_run(m, (m.eps2 + eps3) / margin) < need
    if not clean(hi):
        return math.inf
    if clean(lo):
        return lo
    a, b = math.log(lo), math.log(hi)
    for _ in range(60):
        c = 0.5 * (a + b)
        if clean(math.exp(c)):
            b = c
        else:
            a = c
    return math.exp(b)


def round_up(x: float, digits: int = 2) -> float:
    """``x`` rounded up to ``digits`` significant digits."""
    if not math.isfinite(x) or x <= 0:
        return x
    e = math.floor(math.log10(x)) - digits + 1
    return math.ceil(x / 10 ** e - 1e-9) * 10 ** e


@dataclass
class Calibration:
    """The chosen setting and its evidence."""

    choice: Dict[str, float]
    candidates: List[Dict[str, Any]]
    margin: float
    decision_s: float
    no_decision_s: float
    peak_ratio: float
    alarms_at_choice: int
    fa_per_h_upper95: float
    recorded: Dict[str, float] = field(default_factory=dict)


def calibrate(m: Margins, delta_q: float, persistence: Sequence[float] = DEFAULT_PERSISTENCE,
              margin: float = DEFAULT_MARGIN) -> Calibration:
    """The setting of the module docstring from the detector's margins ``m``."""
    cands = []
    for p in persistence:
        cands.append({'detector.persistence_s': float(p),
                      'eps3_min': min_eps3(m, p, margin)})
    finite = [c['eps3_min'] for c in cands if math.isfinite(c['eps3_min'])]
    if not finite:
        raise ValueError('no eps3 up to 1e12 keeps the recording free of alarms: is it '
                         'fault-free, and is the model the identified one?')
    best = min(finite)
    pick = next(c for c in cands if c['eps3_min'] <= PERSISTENCE_GAIN * best)
    eps3 = round_up(pick['eps3_min'])
    p = pick['detector.persistence_s']
    dq = delta_q * math.sqrt(eps3 / m.eps3)
    vr = vr_of(m, m.eps2 + eps3)
    ratio = np.where(~m.no_decision & (m.t_s >= 1.0), m.v3 / vr, 0.0)
    alarms = int(longest_run(m, m.eps2 + eps3) >= samples_of(p, m.period_s))
    decision_s = float(np.count_nonzero(~m.no_decision) * m.period_s)
    return Calibration({'design.delta_q': float(f'{dq:.4g}'), 'design.eps3': eps3,
                        'detector.persistence_s': p}, cands, margin, decision_s,
                       float(np.count_nonzero(m.no_decision) * m.period_s),
                       float(ratio.max()) if len(ratio) else 0.0, alarms,
                       POISSON_95_ZERO / (decision_s / 3600.0) if decision_s > 0 else math.inf,
                       {'design.delta_q': delta_q, 'design.eps3': m.eps3})
