"""What every reported number is called: one declaration per metric key (no ROS, no numpy).

Every report (``analyze``, ``simulate``, ``compare``) shows a metric through its
:class:`MetricName`: a readable ``name``, the ``unit`` it is shown in, the ``scale`` from the
stored SI value to that unit (``rms_z1_m_last5`` is stored in m and shown in mm: scale 1e3) and
a ``definition`` that says what the number is, including the edge cases (empty when ...).
The raw keys stay in ``metrics.json`` and in the collapsed "all metrics" section of a report.

:func:`describe` gives the declaration of a key (None if undeclared), :func:`display` the
value in the declared unit as text. Keys of one fault episode (``metrics['episodes']``) are
declared in :data:`EPISODE_METRICS`.
"""
from __future__ import annotations

import math
from typing import Dict, NamedTuple, Optional


class MetricName(NamedTuple):
    """Declaration of one metric key: readable name, display unit, scale SI -> unit,
    definition (edge cases included), the number format of the shown value, and which way is
    better (``'lower'``, ``'higher'``, or ``''`` when neither is: a time, a count, the truth)."""

    key: str
    name: str
    unit: str
    scale: float
    definition: str
    fmt: str = '.4g'
    better: str = ''

    def value(self, raw: object) -> Optional[float]:
        """The stored value in the display unit (None for None / non-numbers)."""
        if raw is None or isinstance(raw, bool) or not isinstance(raw, (int, float)):
            return None
        return raw * self.scale

    def text(self, raw: object) -> str:
        """The value as shown: number in ``unit`` ('-' when empty)."""
        if isinstance(raw, bool):
            return 'yes' if raw else 'no'
        v = self.value(raw)
        if v is None:
            return '-' if raw is None else str(raw)
        if not math.isfinite(v):
            return str(v)
        if self.fmt == 'd':
            return str(int(round(v)))
        return format(v, self.fmt)

    def difference(self, a: object, b: object, label_b: str = '') -> str:
        """``b - a`` in the display unit with its sign ('+0.312', '-9.821'; '0' when equal,
        '-' when either is empty), and for a declared direction whether ``label_b`` (the run
        ``b``) is better or worse: '-9.821 (FTC better)'."""
        va, vb = self.value(a), self.value(b)
        if va is None or vb is None or not (math.isfinite(va) and math.isfinite(vb)):
            return '-'
        if va == vb:
            return '0 (same)' if self.better else '0'
        text = format(vb - va, '+' + self.fmt.replace('d', '.0f'))
        if not self.better:
            return text
        wins = vb < va if self.better == 'lower' else vb > va
        who = f'{label_b} ' if label_b else ''
        return f'{text} ({who}{"better" if wins else "worse"})'

    @property
    def label(self) -> str:
        """``name (unit)``, or the name alone for dimensionless counts."""
        return f'{self.name} ({self.unit})' if self.unit else self.name


LOWER_IS_BETTER = frozenset((
    'detection_delay_s', 'alarm_time_before_fault_s', 'false_detection_rate',
    'fault_leak_at_detection_lpm', 'theta_hat_rel_error', 'rms_z1_m_1_to_tf',
    'max_abs_z1_m_1_to_tf', 'rms_z1_m_last5', 'max_abs_z1_m_last5', 'recovery_time_s'))
"""Keys where a smaller value is the better result (an earlier detection, fewer false alarms,
a detection at a smaller leak, a smaller tracking or estimate error, a faster recovery)."""
HIGHER_IS_BETTER = frozenset(('true_detection_rate',))
"""Keys where a larger value is the better result."""


def _m(key: str, name: str, unit: str, scale: float, definition: str,
       fmt: str = '.4g') -> MetricName:
    better = 'lower' if key in LOWER_IS_BETTER else 'higher' if key in HIGHER_IS_BETTER else ''
    return MetricName(key, name, unit, scale, definition, fmt, better)


CT_UNIT = 'm³/(s·√Pa)'
"""Unit of the leakage coefficients C_t and theta_hat (eq (11): q = C_t sqrt|P_L|)."""

RUN_METRICS = (
    _m('first_detection_s', 'first detection', 's', 1.0,
       'time of the first sample with the fault flag I_m = 1 (45); empty if I_m never rose',
       '.3f'),
    _m('detection_delay_s', 'detection delay', 's', 1.0,
       'first rise of I_m while the first fault episode is in force, minus its onset T_f; '
       'empty without a fault or a detection (an alarm already latched at the onset is no '
       'detection)', '.3f'),
    _m('alarm_time_before_fault_s', 'alarm time before the fault', 's', 1.0,
       'time with I_m = 1 before T_f (fault-free run: over the whole run) - false alarm time',
       '.3f'),
    _m('alarm_time_total_s', 'alarm time in total', 's', 1.0,
       'time with I_m = 1 over the whole run', '.3f'),
    _m('raw_violation_time_s', 'time with V3 > Vr (bare test)', 's', 1.0,
       'time in which the instantaneous test V3 > Vr (45) held, before any persistence rule',
       '.3f'),
    _m('max_v3_over_vr', 'peak V3/Vr', '', 1.0,
       'largest ratio of the detector function V3 (39) to its threshold Vr (42) over t >= 1 s '
       '(the start-up, where V3/Vr = 1 by construction, is left out); > 1 means the bare test '
       'was violated at least once'),
    _m('theta_hat_final', 'final estimate theta_hat of C_t', CT_UNIT, 1.0,
       'the adaptive estimate (47) at the last sample; 0 for NRC (no adaptation)'),
    _m('ct_true', 'true fault coefficient C_t', CT_UNIT, 1.0,
       'C_t of the first fault episode (recorded truth; each episode in the episode table); '
       '0 without a fault'),
    _m('theta_hat_rel_error', 'estimate error |theta_hat - C_t| / C_t', '%', 100.0,
       'relative error of the estimate at the end of the first fault episode; empty without '
       'a fault or when the adaptation (47) never ran (NRC, or FTC without an alarm)', '.3g'),
    _m('max_leak_flow_lpm', 'peak total internal leak flow', 'L/min', 1.0,
       'largest |q_leak| (11): normal leakage C_l P_L plus the fault part', '.3f'),
    _m('max_fault_leak_flow_lpm', 'peak fault leak flow', 'L/min', 1.0,
       'largest |eta C_t sqrt|P_L| sgn P_L| (11), (12) over the run', '.3f'),
    _m('max_abs_u_v', 'peak valve command |u|', 'V', 1.0,
       'largest |u| applied (the limit is 10 V, Table 1)', '.3f'),
    _m('rms_z1_m_1_to_tf', 'RMS tracking error, 1 s to T_f', 'mm', 1e3,
       'root mean square of z1 = y - y_ref over [1 s, T_f) (before the fault); empty if the '
       'fault starts before 1 s', '.3f'),
    _m('max_abs_z1_m_1_to_tf', 'max tracking error, 1 s to T_f', 'mm', 1e3,
       'largest |z1| over [1 s, T_f)', '.3f'),
    _m('rms_z1_m_last5', 'RMS tracking error, last 5 s', 'mm', 1e3,
       'root mean square of z1 over the last 5 s of the run', '.3f'),
    _m('max_abs_z1_m_last5', 'max tracking error, last 5 s', 'mm', 1e3,
       'largest |z1| over the last 5 s of the run', '.3f'),
    _m('sim_seconds', 'simulated time', 's', 1.0, 'samples x control period', '.3f'),
    _m('samples', 'control samples', '', 1.0,
       'samples k in the trace (one per control period)', 'd'),
    _m('false_detection_rate', 'false detection rate', '%', 100.0,
       'false alarm time / time without a fault in force (an alarm with no fault in force is '
       'false unless it is a detection still held after its fault ended)', '.3g'),
    _m('true_detection_rate', 'true detection rate', '%', 100.0,
       'alarm time from each episode\'s detection on / time with a fault in force (an alarm '
       'latched before the onset counts for nothing)', '.3g'),
    _m('first_false_alarm_s', 'first false alarm', 's', 1.0,
       'first time with I_m = 1 and no fault in force (not a held detection); empty if none',
       '.3f'),
    _m('fault_leak_at_detection_lpm', 'fault leak at detection', 'L/min', 1.0,
       '|fault leak flow| (a magnitude) at the detection of the first episode', '.3f'),
    _m('recovery_time_s', 'recovery time', 's', 1.0,
       'from the detection until |z1| stays at or below its pre-fault maximum (max |z1| over '
       '[1 s, T_f)) for a 1 s hold window (one period of the reference); empty, and censored, '
       'if the episode or the run ends first', '.3f'),
    _m('recovery_censored', 'recovery censored', '', 1.0,
       'detected, but the episode or the run ended before a 1 s hold window below the '
       'pre-fault maximum: the recovery time is unknown, not long'),
    _m('fault_time_s', 'time with a fault in force', 's', 1.0,
       'samples with a fault class set (C_t > 0, an external leak, a supply drop, a bias, a '
       'friction or valve-gain scale other than 1) and t > T_f (recorded truth) x control '
       'period: the exposure of the true detection rate', '.3f'),
    _m('fault_free_time_s', 'time without a fault in force', 's', 1.0,
       'the rest of the run: the exposure of the false detection rate', '.3f'),
    _m('true_fault_class', 'true fault class', '', 1.0,
       'the fault class in force at the last sample with eta > 0 (recorded truth: '
       'internal_leak, external_leak_a/b, supply_drop, p1_bias, p2_bias, friction, valve_gain; '
       'multiple if more than one is set; none without a fault in force)'),
    _m('isolated_class', 'isolated fault class', '', 1.0,
       'the isolation stage\'s decision at the last sample (hydro_ftc.core.isolation, '
       'docs/isolation.md); none if it never named a fault'),
    _m('isolation_time_s', 'isolation time', 's', 1.0,
       'the time the final decision was reached (held from then to the end); empty if the '
       'final decision is none', '.3f'),
    _m('first_isolation_s', 'first isolation', 's', 1.0,
       'first time the isolation named any class (possibly revised later); empty if never',
       '.3f'),
    _m('detection_to_isolation_s', 'detection to isolation', 's', 1.0,
       'isolation time minus the first detection (I_m = 1); negative when the isolation came '
       'first; empty unless both happened', '.3f'),
    _m('isolation_verdict', 'isolation of the first fault', '', 1.0,
       'the isolation decision at the end of the first fault episode against its class: '
       'right, wrong, or undecided (none or unknown); empty without a fault episode or a '
       'recorded decision (each episode in the episode table)'),
    _m('wall_seconds', 'wall-clock time of the simulation', 's', 1.0,
       'real time the offline simulation took on this machine', '.2f'),
)
"""The run-level metric keys of ``metrics.json`` (:data:`hydro_ftc.core.metrics.METRIC_KEYS`
and ``wall_seconds`` of ``simulate``), in report order."""

EPISODE_METRICS = (
    _m('onset_s', 'onset', 's', 1.0, 'first sample with this fault in force', '.3f'),
    _m('end_s', 'end', 's', 1.0, 'first sample without it; empty while in force at the end',
       '.3f'),
    _m('ct_true', 'C_t', CT_UNIT, 1.0, 'fault coefficient in force (11)'),
    _m('mu_true', 'mu', '1/s', 1.0, 'growth rate of eta (12)', '.3g'),
    _m('alarm_latched_at_onset', 'alarm latched at onset', '', 1.0,
       'I_m was already 1 at the onset (a false alarm or an earlier episode\'s alarm): not a '
       'detection of this episode'),
    _m('first_detection_s', 'detected at', 's', 1.0,
       'first rise of I_m within the episode; empty if not detected', '.3f'),
    _m('detection_delay_s', 'delay', 's', 1.0, 'detected at minus onset', '.3f'),
    _m('fault_leak_at_detection_lpm', 'leak at detection', 'L/min', 1.0,
       '|fault leak flow| at the detection', '.3f'),
    _m('max_fault_leak_flow_lpm', 'peak leak', 'L/min', 1.0,
       'largest fault leak flow within the episode', '.3f'),
    _m('theta_hat_end', 'theta_hat at the end', CT_UNIT, 1.0,
       'the estimate (47) at the episode\'s last sample'),
    _m('theta_hat_rel_error', 'estimate error', '%', 100.0,
       '|theta_hat at the end - C_t| / C_t; empty when the adaptation never ran', '.3g'),
    _m('recovery_time_s', 'recovery', 's', 1.0,
       'detection until |z1| stays below its pre-fault maximum for 1 s; empty if censored',
       '.3f'),
    _m('recovery_censored', 'recovery censored', '', 1.0,
       'the episode or the run ended before the 1 s hold window'),
    _m('fault_class', 'fault class', '', 1.0,
       'the class in force (recorded truth: internal_leak, external_leak_a/b, supply_drop, '
       'p1_bias, p2_bias, friction, valve_gain; multiple if more than one was in force)'),
    _m('fault_size', 'size', '', 1.0,
       'the value of its fault.* key at the episode\'s last sample, in the size unit; empty '
       'for multiple'),
    _m('fault_size_unit', 'size unit', '', 1.0,
       'the unit of that key (m^3/(s*sqrt(Pa)) for a leak coefficient, Pa for a supply drop '
       'or a bias, none for a friction or valve-gain scale)'),
    _m('isolated_class', 'isolated as', '', 1.0,
       'the isolation decision at the episode\'s last sample'),
    _m('isolation_time_s', 'isolated at', 's', 1.0,
       'since when that decision held; empty while none', '.3f'),
    _m('isolation_verdict', 'isolation', '', 1.0,
       'right (the episode\'s class; for multiple one of its classes), undecided (none or '
       'unknown) or wrong; empty without a recorded decision'),
)
"""Columns of one fault episode (``metrics['episodes']``, one entry per fault interval)."""

_BY_KEY: Dict[str, MetricName] = {m.key: m for m in RUN_METRICS}
_EPISODE_BY_KEY: Dict[str, MetricName] = {m.key: m for m in EPISODE_METRICS}


def describe(key: str, episode: bool = False) -> Optional[MetricName]:
    """The declaration of a run-level (or, ``episode=True``, an episode) key, or None."""
    return (_EPISODE_BY_KEY if episode else _BY_KEY).get(key)


def display(key: str, raw: object, episode: bool = False) -> str:
    """``raw`` shown in the declared unit, with the unit ('0.631 s', '1.34 mm'); the bare
    value for an undeclared key."""
    decl = describe(key, episode)
    if decl is None:
        return '-' if raw is None else str(raw)
    text = decl.text(raw)
    return text if text == '-' or not decl.unit else f'{text} {decl.unit}'
