"""Metrics of a run, computed from its trace (no ROS import).

A *trace* is a dict of equal-length numpy arrays, one entry per control sample k, with the
field names of :data:`hydro_ftc.core.topics.TRACE_FIELDS`. The offline simulator builds it whole,
``hydro-ftc analyze`` streams it from a bag in chunks; both go through
:class:`MetricsAccumulator` (:func:`compute_metrics` is the accumulator over one chunk), so
their numbers agree, and a campaign's table takes its indices from the same dict.

**Fault episodes.** A fault is *in force* at sample k when the recorded truth
(/hydro/plant_truth: ``t_f_s`` and the class values of
:data:`~hydro_ftc.core.isolation.TRUTH_CLASS_FIELDS`) says a fault class is set (C_t > 0, an
external leak, a supply drop, a pressure-sensor bias, a friction or valve-gain scale other than
1) and t_k > T_f (at t_k = T_f the profile eta (12) is 0: the fault does nothing yet, and a live
injection's onset row predates the set, so the graph and ``simulate`` agree on it). An *episode*
is a maximal run of samples with a fault in force and one onset T_f (a live change of a class
value or mu keeps the onset and the episode; every class off ends it; a new injection starts the
next one). ``metrics['episodes']`` lists them (:data:`EPISODE_KEYS`):

* ``onset_s`` the recorded onset T_f; ``end_s`` the first sample without the fault (None while
  it is in force at the end of the run); ``ct_true``, ``mu_true`` in force at its last sample;
* ``fault_class`` the class in force (a name of :data:`~hydro_ftc.core.isolation.CLASSES`, or
  ``multiple`` when more than one class was in force during the episode), ``fault_size`` its
  value at the episode's last sample in ``fault_size_unit`` (the unit of its ``fault.*`` key:
  C_t, C_a, C_b in m^3/(s*sqrt(Pa)), a supply drop or bias in Pa, a scale without unit; None
  for ``multiple``);
* ``isolated_class`` the isolation's decision (``fault_class`` of /hydro/detector_status) at the
  episode's last sample and ``isolation_time_s`` since when it held (None while ``none``);
  ``isolation_verdict`` ``right`` (the episode's class; for ``multiple`` one of its classes),
  ``undecided`` (``none`` or ``unknown``) or ``wrong``; all three None without a recorded
  decision;
* ``first_detection_s`` the first sample of the episode at which I_m *rises* (0 at the sample
  before, 1 now) - an alarm already on at the onset (latched from a false alarm or from an
  earlier episode) is no detection: ``alarm_latched_at_onset`` is then true and the episode
  counts as detected only if I_m drops and rises again while the fault is in force;
  ``detection_delay_s`` = first_detection_s - onset_s;
* ``fault_leak_at_detection_lpm`` |fault leak flow| eta C_t sqrt|P_L| (a magnitude, L/min) at
  the detection; ``max_fault_leak_flow_lpm`` its maximum over the episode;
* ``theta_hat_end`` theta_hat at the episode's last sample; ``theta_hat_rel_error`` =
  |theta_hat_end - C_t| / C_t, None when the FTC adaptation (47) never ran up to then
  (``ftc_active`` never 1: NRC, or an FTC that never raised I_m);
* ``recovery_time_s`` the time from the detection to the first instant after which |z1| stays
  at or below its pre-fault maximum (max |z1| over [1 s, first onset)) for
  :data:`RECOVERY_HOLD_S` (one period of the paper's 1 Hz reference); None with
  ``recovery_censored`` true when the episode or the run ends before such a hold window.

**Run-level keys** describe the *first* episode (``detection_delay_s``, ``ct_true``,
``fault_leak_at_detection_lpm``, ``theta_hat_rel_error``, ``recovery_time_s``) or the whole run
(``first_detection_s`` = first I_m = 1 of any cause, ``theta_hat_final``, the maxima). The rates
count time as "fault" time only while a fault (of any class) is in force:
``true_detection_rate`` = alarm time in an episode from its detection on / fault time
(``fault_time_s``); ``false_detection_rate`` = false alarm time / fault-free time
(``fault_free_time_s``), where an alarm with no fault in force is false unless it is a detection
still held after its fault ended (until I_m drops): a detection of a real fault is a detection
whatever its class. Without the truth fields the ``scenario_info`` fault (C_t, T_f, mu: an
internal leak) stands in for it; with neither, the metrics that need the truth are None. Only
finite values enter a metric; the non-finite ones are counted
(:attr:`MetricsAccumulator.nonfinite`) and
:func:`compute_metrics` warns about them (RuntimeWarning).
"""
from __future__ import annotations

import math
import warnings
from collections import deque
from typing import Any, Deque, Dict, List, Mapping, Optional, Tuple, cast

import numpy as np

from .topics import TRACE_FIELDS  # noqa: F401 (re-export: the trace's fields)
from .isolation import CLASSES, IsolationSummary, TRUTH_CLASS_FIELDS
from .params import SPECS

METRIC_KEYS = ('first_detection_s', 'detection_delay_s', 'alarm_time_before_fault_s',
               'alarm_time_total_s', 'raw_violation_time_s', 'max_v3_over_vr',
               'theta_hat_final', 'ct_true', 'theta_hat_rel_error', 'max_leak_flow_lpm',
               'max_fault_leak_flow_lpm', 'max_abs_u_v', 'rms_z1_m_1_to_tf',
               'max_abs_z1_m_1_to_tf', 'rms_z1_m_last5', 'max_abs_z1_m_last5', 'sim_seconds',
               'samples', 'false_detection_rate', 'true_detection_rate', 'first_false_alarm_s',
               'fault_leak_at_detection_lpm', 'recovery_time_s', 'recovery_censored',
               'fault_time_s', 'fault_free_time_s', 'true_fault_class', 'isolated_class',
               'isolation_time_s', 'first_isolation_s', 'detection_to_isolation_s',
               'isolation_verdict')
"""The scalar metric keys (the dict also has ``episodes``, a list of dicts with the keys of
:data:`EPISODE_KEYS`; ``true_fault_class`` .. ``detection_to_isolation_s`` are those of
:class:`~hydro_ftc.core.isolation.IsolationSummary`; ``isolation_verdict`` is the first
episode's). ``false_detection_rate`` ..
``recovery_time_s`` are the FDI benchmark indices (as used by the DAMADICS actuator
benchmark), defined in the module docstring;
``max_v3_over_vr`` is the maximum of V3/Vr over t >= :data:`V3_RATIO_START_S` (V3/Vr = 1 at
t = 0 by construction (42) and the first milliseconds are the start-up transient, not a
margin)."""
ONSET_TOL_S = 1e-9   # t_k > T_f with sample times rounded to the microsecond grid
EPISODE_KEYS = ('onset_s', 'end_s', 'ct_true', 'mu_true', 'alarm_latched_at_onset',
                'first_detection_s', 'detection_delay_s', 'fault_leak_at_detection_lpm',
                'max_fault_leak_flow_lpm', 'theta_hat_end', 'theta_hat_rel_error',
                'recovery_time_s', 'recovery_censored', 'fault_class', 'fault_size',
                'fault_size_unit', 'isolated_class', 'isolation_time_s', 'isolation_verdict')
"""The keys of each entry of ``metrics['episodes']``."""
CLASS_FIELDS = tuple(f for f, _, _ in TRUTH_CLASS_FIELDS)
"""The truth fields of the fault classes, in :data:`~hydro_ftc.core.isolation.TRUTH_CLASS_FIELDS`
order (bit i of a row's class mask: field i is set)."""
CLASS_UNITS = tuple(SPECS['fault.ct' if f == 'ct_true' else f'fault.{f}'].unit
                    for f in CLASS_FIELDS)
"""The unit of each class's size: that of its ``fault.*`` key."""
WINDOW_START_S = 1.0     # the "1 s .. T_f" tracking window starts here
LAST_WINDOW_S = 5.0      # the "last 5 s" tracking window
V3_RATIO_START_S = WINDOW_START_S   # max_v3_over_vr leaves out the start-up [0, 1 s)
RECOVERY_HOLD_S = 1.0    # |z1| must stay below its pre-fault max this long to count as recovered
PENDING_ROWS = 200_000   # rows kept while the onset is not yet known (see _Window)
_COUNTED = ('t_s', 'i_m', 'raw_violation', 'z1_m', 'v3', 'vr', 'theta_hat', 'q_leak_lpm',
            'fault_leak_lpm', 'u_v', 'ct_true', 't_f_s')


def _f(x: Optional[float]) -> Optional[float]:
    return None if x is None else float(x)


class _MaxAbs:
    def __init__(self) -> None:
        self.value: Optional[float] = None

    def add(self, x: np.ndarray) -> None:
        x = x[np.isfinite(x)]
        if len(x):
            m = float(np.max(np.abs(x)))
            self.value = m if self.value is None else max(self.value, m)


def _ffill(values: np.ndarray, known: np.ndarray,
           carry: float) -> Tuple[np.ndarray, float]:
    """``values`` with the non-``known`` entries replaced by the last known one before them
    (``carry`` before the first); returns (filled, carry after). Every entry known (a
    compiled or simulated trace: the truth and the decision recorded at every sample): a copy
    of ``values``, the same numbers without the index arithmetic."""
    n = len(values)
    if n and values.dtype == np.float64 and known.all():
        out = values.copy()
        return out, out[-1]
    idx = np.where(known, np.arange(n), -1)
    np.maximum.accumulate(idx, out=idx)
    out = np.where(idx >= 0, values[np.maximum(idx, 0)], carry)
    return out, (out[-1] if n else carry)


class _Episodes:
    """The fault episodes of a trace and the time-based rates, fed chunk by chunk.

    Per chunk the work is vectorised over segments of constant fault state (a handful per
    run), so a long bag costs no per-sample Python. Definitions: module docstring."""

    def __init__(self, period_s: float) -> None:
        self.dt = period_s
        self.known = False         # any row with a known fault state
        self.state: Optional[Tuple[bool, float]] = None  # (in_force, onset) of the last known row
        self.prev_im = False       # I_m of the last row
        self.held = False          # the alarm on now is a detection held after its fault
        self.adapted = False       # the FTC adaptation ran at some row so far
        self.pre_max: Optional[float] = None   # max |z1| over [1 s, first onset)
        self.episodes: List[Dict[str, Any]] = []  # closed and open episodes (internal keys)
        self.open: Optional[Dict[str, Any]] = None  # the episode in force at the last row
        self.fault_rows = 0
        self.free_rows = 0
        self.true_rows = 0         # alarm rows in an episode from its detection on
        self.false_rows = 0
        self.first_false: Optional[float] = None
        self.code = np.nan         # the isolation decision of the last row (NaN: none recorded)
        self.code_since = np.nan   # the time it was reached

    def add(self, t: np.ndarray, im: np.ndarray, known: np.ndarray, mask: np.ndarray,
            sizes: np.ndarray, tfs: np.ndarray, ct: np.ndarray, mu: np.ndarray,
            codes: np.ndarray, leak: np.ndarray, theta: np.ndarray, ftc: np.ndarray,
            z1: np.ndarray) -> None:
        """Rows with finite t: I_m (bool), whether the truth was recorded (``known``; else the
        previous row's state holds), the class mask (bit i: class field i set), the class
        values (rows x :data:`CLASS_FIELDS`), T_f, C_t, mu, the isolation decision codes,
        fault leak, theta_hat, ftc_active, z1 (arrays, NaN where missing)."""
        n = len(t)
        if not n:
            return
        force = known & (mask != 0) & (t - tfs > ONSET_TOL_S)
        # the isolation decision of each row and since when it holds (across chunks)
        have_c = np.isfinite(codes)
        cfill, _ = _ffill(codes, have_c, self.code)
        prev = np.concatenate(([self.code], cfill[:-1]))
        change = have_c & ~(cfill == prev)
        since, _ = _ffill(np.where(change, t, np.nan), change, self.code_since)
        self.code, self.code_since = float(cfill[-1]), float(since[-1])
        iso = (cfill, since)
        c_force, c_onset = self.state if self.state is not None else (False, np.nan)
        have = np.logical_or.accumulate(known) | (self.state is not None)
        force, _ = _ffill(force.astype(float), known, 1.0 if c_force else 0.0)
        force = force > 0.5
        onset, _ = _ffill(np.where(force, tfs, np.nan), known, c_onset)
        if have.any():
            self.known = True
        # segments of constant (have, force, onset)
        key_change = np.zeros(n, dtype=bool)
        key_change[1:] = (have[1:] != have[:-1]) | (force[1:] != force[:-1]) | (
            force[1:] & (onset[1:] != onset[:-1]))
        starts = np.flatnonzero(key_change).tolist()
        bounds = [0] + starts + [n]
        for a, b in zip(bounds[:-1], bounds[1:]):
            if not have[a]:
                self._prev(im, b)
                continue
            if force[a]:
                self._fault(a, b, t, im, ct, mu, leak, theta, ftc, z1, float(onset[a]))
                self._classes(self.episodes[-1], a, b, mask, sizes, iso)
            else:
                self._free(a, b, t, im, ftc, z1)
            self._prev(im, b)
        last = n - 1
        if have[last]:
            self.state = (bool(force[last]), float(onset[last]) if force[last] else np.nan)

    def _prev(self, im: np.ndarray, b: int) -> None:
        self.prev_im = bool(im[b - 1])

    def _free(self, a: int, b: int, t: np.ndarray, im: np.ndarray, ftc: np.ndarray,
              z1: np.ndarray) -> None:
        if self.open is not None:
            self.open['end_s'] = float(t[a])
            self.open = None
        seg = im[a:b]
        self.free_rows += b - a
        if np.any(ftc[a:b] > 0.5):
            self.adapted = True
        if not self.episodes:      # before the first fault: the pre-fault tracking level
            w = (t[a:b] >= WINDOW_START_S) & np.isfinite(z1[a:b])
            if w.any():
                m = float(np.max(np.abs(z1[a:b][w])))
                self.pre_max = m if self.pre_max is None else max(self.pre_max, m)
        skip = 0
        if self.held and self.prev_im:
            off = np.flatnonzero(~seg)
            skip = int(off[0]) if len(off) else len(seg)
            if skip == len(seg):
                return          # the held detection goes on
        self.held = False
        rest = seg[skip:]
        self.false_rows += int(np.count_nonzero(rest))
        if self.first_false is None and rest.any():
            self.first_false = float(t[a + skip + int(np.argmax(rest))])

    def _fault(self, a: int, b: int, t: np.ndarray, im: np.ndarray, ct: np.ndarray,
               mu: np.ndarray, leak: np.ndarray, theta: np.ndarray, ftc: np.ndarray,
               z1: np.ndarray, onset: float) -> None:
        e = self.open
        if e is None or e['onset_s'] != onset:
            if e is not None:
                e['end_s'] = float(t[a])
            e = {'onset_s': onset, 'end_s': None, 'ct_true': None, 'mu_true': None,
                 'alarm_latched_at_onset': bool(self.prev_im), 'first_detection_s': None,
                 'fault_leak_at_detection_lpm': None, 'max_fault_leak_flow_lpm': None,
                 'theta_hat_end': None, 'adapted': False, 'below_since': None,
                 'recovered_at': None, 'pre_max': self.pre_max, 'mask': 0,
                 'sizes': [None] * len(CLASS_FIELDS), 'code': np.nan, 'code_since': np.nan}
            self.episodes.append(e)
            self.open = e
            self.held = False
        self.fault_rows += b - a
        seg = im[a:b]
        fin = np.isfinite(ct[a:b])
        if fin.any():
            i = int(np.flatnonzero(fin)[-1])
            e['ct_true'] = float(ct[a + i])
            m = mu[a + i]
            e['mu_true'] = float(m) if np.isfinite(m) else e['mu_true']
        lk = np.abs(leak[a:b])
        lk = lk[np.isfinite(lk)]
        if len(lk):
            m = float(np.max(lk))
            prev = e['max_fault_leak_flow_lpm']
            e['max_fault_leak_flow_lpm'] = m if prev is None else max(prev, m)
        th = theta[a:b][np.isfinite(theta[a:b])]
        if len(th):
            e['theta_hat_end'] = float(th[-1])
        if np.any(ftc[a:b] > 0.5):
            self.adapted = True
        e['adapted'] = self.adapted
        det = a if e['first_detection_s'] is not None else None
        if det is None:
            before = np.concatenate(([self.prev_im], seg[:-1]))
            rise = np.flatnonzero(seg & ~before)
            if len(rise):
                det = a + int(rise[0])
                e['first_detection_s'] = float(t[det])
                if np.isfinite(leak[det]):
                    e['fault_leak_at_detection_lpm'] = float(abs(leak[det]))
        if det is not None:
            self.true_rows += int(np.count_nonzero(im[det:b]))
            self.held = bool(im[b - 1])
            self._recovery(e, t[det:b], z1[det:b])
        else:
            self.held = False

    @staticmethod
    def _classes(e: Dict[str, Any], a: int, b: int, mask: np.ndarray, sizes: np.ndarray,
                 iso: Tuple[np.ndarray, np.ndarray]) -> None:
        """The classes in force over rows [a, b) of episode ``e``, their values at the last
        row each was set, and the isolation decision at row b - 1."""
        seg = mask[a:b]
        union = int(np.bitwise_or.reduce(seg)) if len(seg) else 0
        e['mask'] |= union
        for i in range(len(CLASS_FIELDS)):
            if union >> i & 1:
                rows = np.flatnonzero(seg >> i & 1)
                e['sizes'][i] = float(sizes[a + int(rows[-1]), i])
        e['code'], e['code_since'] = float(iso[0][b - 1]), float(iso[1][b - 1])

    def _recovery(self, e: Dict[str, Any], t: np.ndarray, z1: np.ndarray) -> None:
        """Advance the recovery clock of episode ``e`` over rows from its detection on."""
        thr = e['pre_max']
        if thr is None or e['recovered_at'] is not None:
            return
        ok = np.isfinite(z1)
        t, z = t[ok], z1[ok]
        if not len(t):
            return
        bad = np.flatnonzero(np.abs(z) > thr)
        # runs of rows at or below the threshold: [start, end) between the bad rows
        starts = np.concatenate(([0], bad + 1))
        ends = np.concatenate((bad, [len(t)]))
        keep = ends > starts
        starts, ends = starts[keep], ends[keep]
        if not len(starts):
            e['below_since'] = None
            return
        t0 = t[starts]
        if starts[0] == 0 and e['below_since'] is not None:
            t0[0] = e['below_since']        # the run goes on from the previous rows
        held = np.flatnonzero(t[ends - 1] - t0 >= RECOVERY_HOLD_S - 1e-9)
        if len(held):
            e['recovered_at'] = float(t0[held[0]])
            e['below_since'] = None
        else:
            e['below_since'] = float(t0[-1]) if ends[-1] == len(t) else None

    def result(self) -> Optional[List[Dict[str, Any]]]:
        """The public episode dicts (:data:`EPISODE_KEYS`), None if the fault is unknown."""
        if not self.known:
            return None
        out = []
        for e in self.episodes:
            first, ct, onset = e['first_detection_s'], e['ct_true'], e['onset_s']
            th = e['theta_hat_end']
            rec, censored = None, None
            if first is not None and e['pre_max'] is not None:
                rec = None if e['recovered_at'] is None else e['recovered_at'] - first
                censored = rec is None
            out.append({
                'onset_s': onset, 'end_s': e['end_s'], 'ct_true': ct, 'mu_true': e['mu_true'],
                'alarm_latched_at_onset': e['alarm_latched_at_onset'],
                'first_detection_s': first,
                'detection_delay_s': None if first is None else first - onset,
                'fault_leak_at_detection_lpm': e['fault_leak_at_detection_lpm'],
                'max_fault_leak_flow_lpm': e['max_fault_leak_flow_lpm'],
                'theta_hat_end': th,
                'theta_hat_rel_error': (abs(th - ct) / ct if (ct and th is not None
                                                               and e['adapted']) else None),
                'recovery_time_s': rec, 'recovery_censored': censored,
                **_class_keys(e)})
        return out


def _class_keys(e: Dict[str, Any]) -> Dict[str, Any]:
    """``fault_class`` .. ``isolation_verdict`` of an episode (module docstring)."""
    bits = [i for i in range(len(CLASS_FIELDS)) if e['mask'] >> i & 1]
    names = [TRUTH_CLASS_FIELDS[i][1] for i in bits]
    one = len(bits) == 1
    code = e['code']
    out: Dict[str, Any] = {
        'fault_class': names[0] if one else ('multiple' if names else None),
        'fault_size': e['sizes'][bits[0]] if one else None,
        'fault_size_unit': CLASS_UNITS[bits[0]] if one else None,
        'isolated_class': None, 'isolation_time_s': None, 'isolation_verdict': None}
    if math.isfinite(code) and 0 <= int(code) < len(CLASSES):
        name = CLASSES[int(code)]
        out['isolated_class'] = name
        out['isolation_time_s'] = None if name == 'none' else e['code_since']
        out['isolation_verdict'] = ('undecided' if name in ('none', 'unknown') else
                                    'right' if name in names else 'wrong')
    return out


class MetricsAccumulator:
    """The metrics of a trace fed in chunks (dicts of arrays, in sample order).

    ``period_s`` is the control period; ``t_f_s`` / ``ct`` the scenario's fault (used only if
    the chunks carry no ``ct_true`` / ``t_f_s``). :meth:`add` a chunk, :meth:`result` the
    metrics dict (the keys of :data:`METRIC_KEYS` and ``episodes``; ``mu`` only fills
    ``mu_true`` of an episode taken from the scenario). Memory is bounded: the z1 windows keep
    the rows of the last 5 s and, until the onset is known, at most :data:`PENDING_ROWS` rows
    (an onset recorded earlier than that before its first faulty sample is flagged in
    :attr:`notes`).
    """

    def __init__(self, period_s: float, t_f_s: Optional[float] = None,
                 ct: Optional[float] = None, mu: Optional[float] = None) -> None:
        self.dt = float(period_s)
        self.isolation = IsolationSummary()
        self.info_t_f = None if t_f_s is None else float(t_f_s)
        self.info_ct = None if ct is None else float(ct)
        self.info_mu = None if mu is None else float(mu)
        self.ep = _Episodes(self.dt)
        self.rows = 0
        self.nonfinite: Dict[str, int] = {}
        self.notes: List[str] = []
        self.have_truth = False
        self.onset: Optional[float] = None      # from the truth
        self.last_ct: Optional[float] = None    # ct_true of the last sample (truth)
        self.last_t_f: Optional[float] = None   # t_f_s of the last sample (truth)
        self.first_detection: Optional[float] = None
        self.alarm_total = 0
        self.raw_total = 0
        self.alarm_before = 0      # alarm rows with t < onset (onset known)
        self.pending_alarm_t: Deque[float] = deque()   # alarm times before the onset is known
        self.pending_alarm_dropped = 0
        self.max_ratio: Optional[float] = None
        self.theta_last: Optional[float] = None
        self.max_leak, self.max_fault_leak, self.max_u = _MaxAbs(), _MaxAbs(), _MaxAbs()
        self.win_sum = 0.0         # z1 window [1, T_f): settled part
        self.win_n = 0
        self.win_max: Optional[float] = None
        # (t, z1) with t >= 1 while the onset is not known
        self.pending_z1: Deque[Tuple[float, float]] = deque()
        # (t, z1) arrays of the last 5 s (for the last window)
        self.tail: Deque[Tuple[np.ndarray, np.ndarray]] = deque()
        self.t_last: Optional[float] = None

    # -- feeding ---------------------------------------------------------------------------
    def add(self, chunk: Mapping[str, np.ndarray]) -> None:
        """Feed the next rows (dict of equal-length arrays with the trace's field names)."""
        t = np.asarray(chunk['t_s'], dtype=float)
        n = len(t)
        if not n:
            return
        self.isolation.add(chunk)
        for name in _COUNTED:
            if name in chunk:
                bad = int(np.count_nonzero(~np.isfinite(np.asarray(chunk[name], dtype=float))))
                if bad:
                    self.nonfinite[name] = self.nonfinite.get(name, 0) + bad
        col = {k: np.asarray(chunk[k], dtype=float) for k in chunk}
        tf_ok = np.isfinite(t)
        i_m = (col['i_m'] > 0.5) & tf_ok
        raw = (col['raw_violation'] > 0.5) & tf_ok
        start = self.rows
        self.rows += n
        if self.first_detection is None and i_m.any():
            first = int(np.argmax(i_m))
            self.first_detection = float(t[first])
        self.alarm_total += int(np.count_nonzero(i_m))
        self.raw_total += int(np.count_nonzero(raw))
        v3, vr = col['v3'], col['vr']
        ok = (vr > 0.0) & np.isfinite(v3) & np.isfinite(vr) & (t >= V3_RATIO_START_S)
        if ok.any():
            r = float(np.max(v3[ok] / vr[ok]))
            self.max_ratio = r if self.max_ratio is None else max(self.max_ratio, r)
        th = col['theta_hat'][np.isfinite(col['theta_hat'])]
        if len(th):
            self.theta_last = float(th[-1])
        for acc, name in ((self.max_leak, 'q_leak_lpm'), (self.max_fault_leak, 'fault_leak_lpm'),
                          (self.max_u, 'u_v')):
            if name in col:
                acc.add(col[name])
        # the truth: onset and C_t
        known_before = self.onset is not None
        onset_row = None
        classes = None   # the truth's class mask and sizes, made once per chunk (_class_mask)
        if 'ct_true' in col and 't_f_s' in col:
            classes = _class_mask(col, n)
            ct, tfs = col['ct_true'], col['t_f_s']
            fin = np.isfinite(ct) & np.isfinite(tfs)
            if fin.any():
                self.have_truth = True
                last = np.flatnonzero(fin)[-1]
                self.last_ct, self.last_t_f = float(ct[last]), float(tfs[last])
                if not known_before:
                    faulty = np.flatnonzero(fin & (classes[0] != 0))
                    if len(faulty):
                        onset_row = int(faulty[0])
                        self.onset = float(tfs[onset_row])
        elif not self.have_truth and not known_before and start == 0 and self.info_ct \
                and self.info_t_f is not None:
            self.onset, onset_row, known_before = self.info_t_f, 0, True
        z1 = col['z1_m']
        self._episodes(col, t, tf_ok, i_m, z1, classes)
        if known_before:
            self._settled_rows(t, i_m, z1)
        elif onset_row is None:
            self._pend(t, i_m, z1)
        else:
            self._pend(t[:onset_row], i_m[:onset_row], z1[:onset_row])
            self._settle()
            self._settled_rows(t[onset_row:], i_m[onset_row:], z1[onset_row:])
        # last-5-s window: keep rows with t >= (rows so far) T - 5 s
        fin = np.isfinite(t) & np.isfinite(z1)
        self.tail.append((t[fin], z1[fin]))
        lo = round(self.rows * self.dt, 9) - LAST_WINDOW_S
        while self.tail and (not len(self.tail[0][0]) or self.tail[0][0][-1] < lo):
            self.tail.popleft()
        self.t_last = float(t[-1])

    def _episodes(self, col: Dict[str, np.ndarray], t: np.ndarray, tf_ok: np.ndarray,
                  i_m: np.ndarray, z1: np.ndarray,
                  classes: Optional[Tuple[np.ndarray, np.ndarray]]) -> None:
        n = len(t)
        nan = np.full(n, np.nan)
        if classes is not None:   # the recorded truth (ct_true and t_f_s)
            ct, tfs = col['ct_true'], col['t_f_s']
            mu = col.get('mu_true', nan)
            mask, sizes = classes
        elif self.info_ct is not None and self.info_t_f is not None:
            ct, tfs = np.full(n, self.info_ct), np.full(n, self.info_t_f)
            mu = np.full(n, np.nan if self.info_mu is None else self.info_mu)
            mask, sizes = _class_mask({'ct_true': ct}, n)
        else:
            ct = tfs = mu = nan
            mask, sizes = _class_mask({}, n)
        known = np.isfinite(ct) & np.isfinite(tfs)
        sel = tf_ok if not tf_ok.all() else slice(None)
        self.ep.add(t[sel], i_m[sel], known[sel], mask[sel], sizes[sel], tfs[sel], ct[sel],
                    mu[sel], col.get('fault_class', nan)[sel],
                    col.get('fault_leak_lpm', nan)[sel], col['theta_hat'][sel],
                    col.get('ftc_active', nan)[sel], z1[sel])

    def _pend(self, t: np.ndarray, i_m: np.ndarray, z1: np.ndarray) -> None:
        for x in t[i_m]:
            self.pending_alarm_t.append(float(x))
        while len(self.pending_alarm_t) > PENDING_ROWS:
            self.pending_alarm_t.popleft()
            self.pending_alarm_dropped += 1
        w = (t >= WINDOW_START_S) & np.isfinite(z1)
        for pair in zip(t[w].tolist(), z1[w].tolist()):
            self.pending_z1.append(pair)
        bound = self.last_t_f if self.have_truth else self.info_t_f
        while len(self.pending_z1) > PENDING_ROWS:   # oldest rows: against the onset in force
            tt, z = self.pending_z1.popleft()
            if bound is not None and tt < bound:
                self._win_add(z)

    def _win_add(self, z: float) -> None:
        self.win_sum += z * z
        self.win_n += 1
        a = abs(z)
        self.win_max = a if self.win_max is None else max(self.win_max, a)

    def _settle(self) -> None:
        """The onset is known: resolve the pending rows against it."""
        t_f = cast(float, self.onset)   # known: called once the onset is set
        oldest = self.pending_alarm_t[0] if self.pending_alarm_t else None
        if self.pending_alarm_dropped and oldest is not None and t_f < oldest:
            self.notes.append('alarm_time_before_fault_s: the onset lies before the oldest '
                              'kept pending alarm sample; the count may be high')
        self.alarm_before += self.pending_alarm_dropped + sum(
            1 for x in self.pending_alarm_t if x < t_f)
        self.pending_alarm_t.clear()
        self.pending_alarm_dropped = 0
        for tt, z in self.pending_z1:
            if tt < t_f:
                self._win_add(z)
        self.pending_z1.clear()

    def _settled_rows(self, t: np.ndarray, i_m: np.ndarray, z1: np.ndarray) -> None:
        t_f = cast(float, self.onset)   # known: called once the onset is set
        self.alarm_before += int(np.count_nonzero(i_m & (t < t_f)))
        w = (t >= WINDOW_START_S) & (t < t_f) & np.isfinite(z1)
        if w.any():
            seg = z1[w]
            self.win_sum += float(np.dot(seg, seg))
            self.win_n += int(len(seg))
            m = float(np.max(np.abs(seg)))
            self.win_max = m if self.win_max is None else max(self.win_max, m)

    # -- result ----------------------------------------------------------------------------
    def fault(self) -> Tuple[Optional[float], Optional[float], str]:
        """(onset T_f or None, C_t or None, source) of the run: the first fault episode's
        onset and C_t (C_t of the last sample if no fault was ever in force)."""
        eps = self.ep.result()
        source = 'truth' if self.have_truth else 'scenario'
        if eps:
            return eps[0]['onset_s'], eps[0]['ct_true'], source
        if self.have_truth:
            return self.onset, (self.last_ct if self.last_ct else None), source
        return self.info_t_f, (self.info_ct if self.info_ct else None), source

    def result(self) -> Dict[str, Any]:
        """The metrics dict (same keys as the simulator's)."""
        episodes = self.ep.result()
        first_ep = episodes[0] if episodes else None
        faulty = first_ep is not None
        if first_ep is not None:
            t_f, ct_metric = first_ep['onset_s'], first_ep['ct_true']
            if self.onset is not None:
                t_f = self.onset   # = the first episode's onset (the z1 window was cut there)
            window_end = t_f
        elif self.have_truth:
            t_f, ct_metric = None, self.last_ct
            # no fault applied: the z1 window runs to the configured onset in force
            window_end = self.onset if self.onset is not None else self.last_t_f
        else:
            t_f, ct_metric = None, self.info_ct
            window_end = self.info_t_f
        if self.onset is None and (self.pending_alarm_t or self.pending_alarm_dropped):
            # never resolved: a fault-free run counts every alarm as before the fault
            pending_alarms = self.pending_alarm_dropped + (
                sum(1 for x in self.pending_alarm_t if not faulty or x < t_f))
        else:
            pending_alarms = 0
        win_sum, win_n, win_max = self.win_sum, self.win_n, self.win_max
        if self.onset is None:
            for tt, z in self.pending_z1:
                if window_end is not None and tt < window_end:
                    win_sum += z * z
                    win_n += 1
                    win_max = abs(z) if win_max is None else max(win_max, abs(z))
        rms_a = math.sqrt(win_sum / win_n) if win_n and window_end is not None else None
        max_a = win_max if win_n and window_end is not None else None
        t_end = round(self.rows * self.dt, 9)
        lo = t_end - LAST_WINDOW_S
        parts = [z[(t >= lo) & (t < t_end)] for t, z in self.tail]
        seg = np.concatenate(parts) if parts else np.zeros(0)
        rms_b = float(np.sqrt(np.mean(seg * seg))) if len(seg) else None
        max_b = float(np.max(np.abs(seg))) if len(seg) else None
        alarm_before: Optional[int] = self.alarm_before + pending_alarms
        if not faulty:
            alarm_before = self.alarm_total
        elif t_f is None:
            alarm_before = None
        known = episodes is not None
        ep = first_ep or {}
        dt = self.dt
        return {
            **self.isolation.result(),
            'first_detection_s': self.first_detection,
            'detection_delay_s': ep.get('detection_delay_s'),
            'alarm_time_before_fault_s': (None if alarm_before is None or not known
                                          else float(alarm_before) * dt),
            'alarm_time_total_s': float(self.alarm_total) * dt,
            'raw_violation_time_s': float(self.raw_total) * dt,
            'max_v3_over_vr': self.max_ratio,
            'theta_hat_final': self.theta_last,
            'ct_true': _f(ct_metric),
            'theta_hat_rel_error': ep.get('theta_hat_rel_error'),
            'max_leak_flow_lpm': self.max_leak.value,
            'max_fault_leak_flow_lpm': self.max_fault_leak.value,
            'max_abs_u_v': self.max_u.value,
            'rms_z1_m_1_to_tf': _f(rms_a),
            'max_abs_z1_m_1_to_tf': _f(max_a),
            'rms_z1_m_last5': rms_b,
            'max_abs_z1_m_last5': max_b,
            'sim_seconds': t_end,
            'samples': int(self.rows),
            'false_detection_rate': (self.ep.false_rows / self.ep.free_rows
                                     if known and self.ep.free_rows else None),
            'true_detection_rate': (self.ep.true_rows / self.ep.fault_rows
                                    if known and self.ep.fault_rows else None),
            'first_false_alarm_s': self.ep.first_false if known else None,
            'fault_leak_at_detection_lpm': ep.get('fault_leak_at_detection_lpm'),
            'recovery_time_s': ep.get('recovery_time_s'),
            'recovery_censored': ep.get('recovery_censored'),
            'fault_time_s': float(self.ep.fault_rows) * dt if known else None,
            'fault_free_time_s': float(self.ep.free_rows) * dt if known else None,
            'isolation_verdict': ep.get('isolation_verdict'),
            'episodes': episodes,
        }

    def warnings(self) -> List[str]:
        """Texts about non-finite values skipped and inexact windows (empty if none)."""
        out = [f'{n} non-finite value(s) of {name} left out of the metrics'
               for name, n in sorted(self.nonfinite.items())]
        return out + list(self.notes)


def _class_mask(col: Mapping[str, np.ndarray], n: int) -> Tuple[np.ndarray, np.ndarray]:
    """(class mask per row: bit i set when :data:`CLASS_FIELDS` [i] is recorded and not off,
    the class values: rows x fields, NaN where not recorded) of a chunk's truth columns."""
    mask = np.zeros(n, dtype=np.int64)
    sizes = np.full((n, len(CLASS_FIELDS)), np.nan, order='F')   # a column per field
    for i, (name, _, off) in enumerate(TRUTH_CLASS_FIELDS):
        if name in col:
            v = np.asarray(col[name], dtype=float)
            mask |= (np.isfinite(v) & (v != off)).astype(np.int64) << i
            sizes[:, i] = v
    return mask, sizes


def fault_set(trace: Mapping[str, Any]) -> np.ndarray:
    """Per sample: a fault class is set in the recorded truth (its onset may lie ahead;
    False where the truth was not recorded)."""
    n = len(trace['t_s'])
    return _class_mask(trace, n)[0] != 0


def fault_in_force(trace: Mapping[str, Any]) -> np.ndarray:
    """Per sample: a fault of any class is in force (a class set and t > T_f, the module
    docstring's definition; False where the truth was not recorded)."""
    if 't_f_s' not in trace:
        return np.zeros(len(trace['t_s']), dtype=bool)
    t = np.asarray(trace['t_s'], dtype=float)
    tfs = np.asarray(trace['t_f_s'], dtype=float)
    return fault_set(trace) & np.isfinite(tfs) & (t - tfs > ONSET_TOL_S)


def compute_metrics(trace: Mapping[str, np.ndarray],
                    scenario_info: Mapping[str, Any]) -> Dict[str, Any]:
    """Metrics dict of a whole in-memory trace: :class:`MetricsAccumulator` over one chunk.

    ``scenario_info`` holds ``period_s`` and (used only when the trace has no recorded truth
    ``ct_true`` / ``t_f_s``) ``t_f_s`` (fault time), ``ct`` (true C_t) and optionally ``mu``.
    ``alarm_time_before_fault_s`` is the total time with I_m = 1 before T_f (for a run with
    no fault, C_t = 0, over the whole run: then every alarm is false).
    """
    acc = MetricsAccumulator(scenario_info['period_s'], scenario_info.get('t_f_s'),
                             scenario_info.get('ct'), scenario_info.get('mu'))
    acc.add(trace)
    for text in acc.warnings():
        warnings.warn(text, RuntimeWarning, stacklevel=2)
    return acc.result()
