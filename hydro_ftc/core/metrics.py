"""Metrics of a run, computed from its trace (no ROS import).

A *trace* is a dict of equal-length numpy arrays, one entry per control sample k, with the
field names of :data:`hydro_ftc.core.topics.TRACE_FIELDS`. The offline simulator builds it whole,
``hydro-ftc analyze`` streams it from a bag in chunks; both go through
:class:`MetricsAccumulator` (:func:`compute_metrics` is the accumulator over one chunk), so
their numbers agree.

The fault's onset and C_t come from the recorded truth when the trace has it (fields
``ct_true``, ``t_f_s`` of /hydro/plant_truth): onset T_f = ``t_f_s`` of the first sample with
``ct_true > 0`` (a live injection records the onset the plant applied), C_t = ``ct_true`` of
the last sample. Without those fields the ``scenario_info`` values are used; with neither,
the metrics that need the truth are None. Only finite values enter a metric; the non-finite
ones are counted (:attr:`MetricsAccumulator.nonfinite`) and :func:`compute_metrics` warns
about them (RuntimeWarning).
"""
from __future__ import annotations

import math
import warnings
from collections import deque

import numpy as np

from .topics import TRACE_FIELDS  # noqa: F401 (re-export: the trace's fields)

METRIC_KEYS = ('first_detection_s', 'detection_delay_s', 'alarm_time_before_fault_s',
               'alarm_time_total_s', 'raw_violation_time_s', 'max_v3_over_vr',
               'theta_hat_final', 'ct_true', 'theta_hat_rel_error', 'max_leak_flow_lpm',
               'max_fault_leak_flow_lpm', 'max_abs_u_v', 'rms_z1_m_1_to_tf',
               'max_abs_z1_m_1_to_tf', 'rms_z1_m_last5', 'max_abs_z1_m_last5', 'sim_seconds',
               'samples', 'false_detection_rate', 'true_detection_rate', 'first_false_alarm_s',
               'fault_leak_at_detection_lpm', 'recovery_time_s')
"""The metric keys. The last five are the FDI benchmark indices (as used by the DAMADICS
actuator benchmark): false_detection_rate = alarm time before T_f / T_f (fault-free: / run
length); true_detection_rate = alarm time after T_f / (T_end - T_f); first_false_alarm_s =
the first alarm if it came before T_f; fault_leak_at_detection_lpm = the fault leak
(recorded truth) at the first detection; recovery_time_s = time from the first detection until
|z1| stays below its pre-fault maximum (max |z1| over [1 s, T_f)), None if it never does."""
WINDOW_START_S = 1.0     # the "1 s .. T_f" tracking window starts here
LAST_WINDOW_S = 5.0      # the "last 5 s" tracking window
PENDING_ROWS = 200_000   # rows kept while the onset is not yet known (see _Window)
_COUNTED = ('t_s', 'i_m', 'raw_violation', 'z1_m', 'v3', 'vr', 'theta_hat', 'q_leak_lpm',
            'fault_leak_lpm', 'u_v', 'ct_true', 't_f_s')


def _f(x):
    return None if x is None else float(x)


class _MaxAbs:
    def __init__(self):
        self.value = None

    def add(self, x):
        x = x[np.isfinite(x)]
        if len(x):
            m = float(np.max(np.abs(x)))
            self.value = m if self.value is None else max(self.value, m)


class MetricsAccumulator:
    """The metrics of a trace fed in chunks (dicts of arrays, in sample order).

    ``period_s`` is the control period; ``t_f_s`` / ``ct`` the scenario's fault (used only if
    the chunks carry no ``ct_true`` / ``t_f_s``). :meth:`add` a chunk, :meth:`result` the
    metrics dict (the keys of :data:`METRIC_KEYS`). Memory is bounded: the z1 windows keep
    the rows of the last 5 s and, until the onset is known, at most :data:`PENDING_ROWS` rows
    (an onset recorded earlier than that before its first faulty sample is flagged in
    :attr:`notes`).
    """

    def __init__(self, period_s, t_f_s=None, ct=None):
        self.dt = float(period_s)
        self.info_t_f = None if t_f_s is None else float(t_f_s)
        self.info_ct = None if ct is None else float(ct)
        self.rows = 0
        self.nonfinite = {}
        self.notes = []
        self.have_truth = False
        self.onset = None          # from the truth
        self.last_ct = None        # ct_true of the last sample (truth)
        self.last_t_f = None       # t_f_s of the last sample (truth)
        self.first_detection = None
        self.alarm_total = 0
        self.raw_total = 0
        self.alarm_before = 0      # alarm rows with t < onset (onset known)
        self.pending_alarm_t = deque()   # alarm times before the onset is known
        self.pending_alarm_dropped = 0
        self.max_ratio = None
        self.theta_last = None
        self.max_leak, self.max_fault_leak, self.max_u = _MaxAbs(), _MaxAbs(), _MaxAbs()
        self.win_sum = 0.0         # z1 window [1, T_f): settled part
        self.win_n = 0
        self.win_max = None
        self.pending_z1 = deque()  # (t, z1) with t >= 1 while the onset is not known
        self.tail = deque()        # (t, z1) arrays of the last 5 s (for the last window)
        self.t_last = None
        self.first_leak = None     # fault leak at the first detection
        self.last_exceed_t = None  # last t >= T_f with |z1| above the pre-fault maximum

    # -- feeding ---------------------------------------------------------------------------
    def add(self, chunk):
        """Feed the next rows (dict of equal-length arrays with the trace's field names)."""
        t = np.asarray(chunk['t_s'], dtype=float)
        n = len(t)
        if not n:
            return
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
            if 'fault_leak_lpm' in col and np.isfinite(col['fault_leak_lpm'][first]):
                self.first_leak = float(col['fault_leak_lpm'][first])
        self.alarm_total += int(np.count_nonzero(i_m))
        self.raw_total += int(np.count_nonzero(raw))
        v3, vr = col['v3'], col['vr']
        ok = (vr > 0.0) & np.isfinite(v3) & np.isfinite(vr)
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
        if 'ct_true' in col and 't_f_s' in col:
            ct, tfs = col['ct_true'], col['t_f_s']
            fin = np.isfinite(ct) & np.isfinite(tfs)
            if fin.any():
                self.have_truth = True
                last = np.flatnonzero(fin)[-1]
                self.last_ct, self.last_t_f = float(ct[last]), float(tfs[last])
                if not known_before:
                    faulty = np.flatnonzero(fin & (ct > 0.0))
                    if len(faulty):
                        onset_row = int(faulty[0])
                        self.onset = float(tfs[onset_row])
        elif not self.have_truth and not known_before and start == 0 and self.info_ct \
                and self.info_t_f is not None:
            self.onset, onset_row, known_before = self.info_t_f, 0, True
        z1 = col['z1_m']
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

    def _pend(self, t, i_m, z1):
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

    def _win_add(self, z):
        self.win_sum += z * z
        self.win_n += 1
        a = abs(z)
        self.win_max = a if self.win_max is None else max(self.win_max, a)

    def _settle(self):
        """The onset is known: resolve the pending rows against it."""
        t_f = self.onset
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

    def _settled_rows(self, t, i_m, z1):
        t_f = self.onset
        self.alarm_before += int(np.count_nonzero(i_m & (t < t_f)))
        w = (t >= WINDOW_START_S) & (t < t_f) & np.isfinite(z1)
        if w.any():
            seg = z1[w]
            self.win_sum += float(np.dot(seg, seg))
            self.win_n += int(len(seg))
            m = float(np.max(np.abs(seg)))
            self.win_max = m if self.win_max is None else max(self.win_max, m)
        if self.win_max is not None:   # the window [1 s, T_f) is complete for rows t >= T_f
            ex = (t >= t_f) & np.isfinite(z1) & (np.abs(z1) > self.win_max)
            if ex.any():
                self.last_exceed_t = float(t[ex][-1])

    # -- result ----------------------------------------------------------------------------
    def fault(self):
        """(onset T_f or None, C_t or None, source) of the run."""
        if self.have_truth:
            ct = self.last_ct if self.last_ct else None
            if self.onset is not None:
                return self.onset, ct, 'truth'
            return None, ct, 'truth'
        return self.info_t_f, (self.info_ct if self.info_ct else None), 'scenario'

    def result(self):
        """The metrics dict (same keys as the simulator's)."""
        t_f, ct, source = self.fault()
        if source == 'truth':
            ct_metric = self.last_ct
            # no fault applied: the z1 window runs to the configured onset in force
            window_end = t_f if t_f is not None else self.last_t_f
            faulty = ct is not None and t_f is not None
        else:
            ct_metric = self.info_ct
            window_end = t_f
            faulty = bool(ct) and t_f is not None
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
        seg = [z[(t >= lo) & (t < t_end)] for t, z in self.tail]
        seg = np.concatenate(seg) if seg else np.zeros(0)
        rms_b = float(np.sqrt(np.mean(seg * seg))) if len(seg) else None
        max_b = float(np.max(np.abs(seg))) if len(seg) else None
        alarm_before = self.alarm_before + pending_alarms
        if not faulty:
            alarm_before = self.alarm_total
        elif t_f is None:
            alarm_before = None
        first = self.first_detection
        known = self.have_truth or self.info_ct is not None
        fdi = self._fdi(first, t_f, faulty, alarm_before, t_end, known)
        return dict({
            'first_detection_s': first,
            'detection_delay_s': (first - t_f) if (first is not None and faulty) else None,
            'alarm_time_before_fault_s': (None if alarm_before is None or not known
                                          else float(alarm_before) * self.dt),
            'alarm_time_total_s': float(self.alarm_total) * self.dt,
            'raw_violation_time_s': float(self.raw_total) * self.dt,
            'max_v3_over_vr': self.max_ratio,
            'theta_hat_final': self.theta_last,
            'ct_true': _f(ct_metric),
            'theta_hat_rel_error': (abs(self.theta_last - ct) / ct
                                    if (ct and self.theta_last is not None) else None),
            'max_leak_flow_lpm': self.max_leak.value,
            'max_fault_leak_flow_lpm': self.max_fault_leak.value,
            'max_abs_u_v': self.max_u.value,
            'rms_z1_m_1_to_tf': _f(rms_a),
            'max_abs_z1_m_1_to_tf': _f(max_a),
            'rms_z1_m_last5': rms_b,
            'max_abs_z1_m_last5': max_b,
            'sim_seconds': t_end,
            'samples': int(self.rows),
        }, **fdi)

    def _fdi(self, first, t_f, faulty, alarm_before, t_end, known):
        """The FDI benchmark indices (see :data:`METRIC_KEYS`)."""
        out = dict.fromkeys(('false_detection_rate', 'true_detection_rate',
                             'first_false_alarm_s', 'fault_leak_at_detection_lpm',
                             'recovery_time_s'))
        if not known or alarm_before is None:
            return out
        if faulty:
            out['false_detection_rate'] = (alarm_before * self.dt / t_f) if t_f > 0 else 0.0
            after = t_end - t_f
            out['true_detection_rate'] = ((self.alarm_total - alarm_before) * self.dt / after
                                          if after > 0 else None)
            if first is not None and first < t_f:
                out['first_false_alarm_s'] = first
            if first is not None and first >= t_f:
                last = self.last_exceed_t
                if last is None or last < first:
                    out['recovery_time_s'] = 0.0
                elif last < t_end - 10 * self.dt:
                    out['recovery_time_s'] = last + self.dt - first
        else:
            out['false_detection_rate'] = alarm_before * self.dt / t_end if t_end > 0 else 0.0
            out['first_false_alarm_s'] = first
        if first is not None:
            out['fault_leak_at_detection_lpm'] = self.first_leak
        return out

    def warnings(self):
        """Texts about non-finite values skipped and inexact windows (empty if none)."""
        out = [f'{n} non-finite value(s) of {name} left out of the metrics'
               for name, n in sorted(self.nonfinite.items())]
        return out + list(self.notes)


def compute_metrics(trace, scenario_info):
    """Metrics dict of a whole in-memory trace: :class:`MetricsAccumulator` over one chunk.

    ``scenario_info`` holds ``period_s`` and (used only when the trace has no recorded truth
    ``ct_true`` / ``t_f_s``) ``t_f_s`` (fault time) and ``ct`` (true C_t).
    ``alarm_time_before_fault_s`` is the total time with I_m = 1 before T_f (for a run with
    no fault, C_t = 0, over the whole run: then every alarm is false).
    """
    acc = MetricsAccumulator(scenario_info['period_s'], scenario_info.get('t_f_s'),
                             scenario_info.get('ct'))
    acc.add(trace)
    for text in acc.warnings():
        warnings.warn(text, RuntimeWarning, stacklevel=2)
    return acc.result()
