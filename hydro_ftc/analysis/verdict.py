"""The result of a run in words: the verdict every report shows first (no ROS, no matplotlib).

:func:`run_verdict` turns a run's metrics (``metrics.json`` content; ``metrics['episodes']``
when present) into a few sentences: detected or not, when and how long after the onset, the
fault leak at the detection and at its peak in L/min, false alarms, what the controller did
to the tracking error (mm, before the fault and in the last 5 s), and - for the paper's three
cases, recognised by their fault parameters (:data:`PAPER_CASES`) - the published detection
time beside ours. :func:`compare_verdict` is the one line of ``hydro-ftc compare``. Numbers
are shown through :mod:`hydro_ftc.core.metric_names` (one declaration of name, unit, scale).
"""
from __future__ import annotations

import math
from typing import Any, List, Mapping, NamedTuple, Optional, Sequence

from ..core.metric_names import CT_UNIT


class PaperCase(NamedTuple):
    """One of the paper's simulated faults (Table 3) and its published detection time."""

    name: str
    ct: float
    mu: float
    t_f_s: float
    published_detection_s: Optional[float]   # None: the paper reports no detection
    figure: str


PAPER_CASES = (
    PaperCase('Case 1 (abrupt)', 4.5e-7, 10.0, 6.0, 6.00, 'Fig. 4'),
    PaperCase('Case 2 (incipient)', 1.0e-7, 0.5, 6.0, 6.33, 'Fig. 8'),
    PaperCase('Case 3 (slight)', 1.2e-8, 5.0, 6.0, None, 'Fig. 12'),
)
"""Yao et al. 2014, Table 3 and Figs 4, 8, 12: Case 1 detected at 6.00 s ("immediately"),
Case 2 at 6.33 s, Case 3 never (a slight fault the FTC tolerates without detection)."""


def paper_case(ct: float, mu: float, t_f_s: float) -> Optional[PaperCase]:
    """The :class:`PaperCase` with these fault parameters (relative 1e-6), else None."""
    if ct is None or mu is None or t_f_s is None:
        return None
    for case in PAPER_CASES:
        if (math.isclose(ct, case.ct, rel_tol=1e-6) and math.isclose(mu, case.mu, rel_tol=1e-6)
                and math.isclose(t_f_s, case.t_f_s, rel_tol=1e-6)):
            return case
    return None


def fault_episodes(m: dict) -> List[dict]:
    """The fault episodes of a run's metrics (``metrics['episodes']`` with an onset, of any
    fault class; none for a run without a fault)."""
    return [e for e in (m.get('episodes') or []) if e.get('onset_s') is not None]


CLASS_TEXT = {
    'external_leak_a': 'External leak of chamber 1, C_a = {size:.3g} ' + CT_UNIT,
    'external_leak_b': 'External leak of chamber 2, C_b = {size:.3g} ' + CT_UNIT,
    'supply_drop': 'Supply pressure drop of {mpa:.3g} MPa',
    'p1_bias': 'P1 sensor bias of {size:+.3g} Pa',
    'p2_bias': 'P2 sensor bias of {size:+.3g} Pa',
    'friction': 'Friction x{size:.3g}',
    'valve_gain': 'Valve gain x{size:.3g}',
}
"""How a verdict names a fault of a class other than the internal leak, from its episode's
``fault_size`` (in the unit of its ``fault.*`` key)."""


def fault_phrase(ep: Optional[Mapping[str, Any]], ct: Optional[float]) -> str:
    """'Leak C_t = 1e-07 m³/(s·√Pa)' for an internal leak (or an episode without a class: an
    older metrics.json), 'Supply pressure drop of 3 MPa', ... for the other classes,
    'Faults of several classes' for ``multiple``."""
    cls = (ep or {}).get('fault_class')
    if cls in (None, 'internal_leak'):
        return f'Leak C_t = {_ct(ct) if ct is not None else "?"}'
    size = (ep or {}).get('fault_size')
    if cls == 'multiple' or cls not in CLASS_TEXT or size is None:
        return 'Faults of several classes' if cls == 'multiple' else f'Fault {cls}'
    return CLASS_TEXT[cls].format(size=size, mpa=size / 1e6)


def _is_leak(ep: Optional[Mapping[str, Any]]) -> bool:
    return (ep or {}).get('fault_class') in (None, 'internal_leak')


def isolation_verdict_clause(ep: Mapping[str, Any]) -> Optional[str]:
    """'isolated as supply_drop at 6.616 s: right' of an episode (None without a recorded
    decision)."""
    verdict, cls = ep.get('isolation_verdict'), ep.get('isolated_class')
    if verdict is None:
        return None
    if cls == 'none':
        return 'not isolated (the class stayed none): undecided'
    t = ep.get('isolation_time_s')
    at = f' at {_s(t)}' if t is not None else ''
    return f'isolated as {cls}{at}: {verdict}'


def false_alarm_rises(times: Sequence[float], values: Sequence[bool],
                      episodes: Sequence[dict]) -> tuple[int, Optional[float]]:
    """Rises of I_m while no fault is in force - outside every episode's [onset, end) of
    :func:`fault_episodes` (``end_s`` None: to the end) - and the time of the first: the
    false alarms of a run with any number of fault episodes. A rise inside an episode is a
    detection; an alarm still up after its episode ended is not a new rise."""
    spans = [(float(e['onset_s']), math.inf if e.get('end_s') is None else float(e['end_s']))
             for e in episodes]
    n, first, last = 0, None, False
    for t, v in zip(times, values):
        v = bool(v)
        if v and not last and not any(a < t < b + 1e-9 for a, b in spans):
            n += 1
            first = t if first is None else first
        last = v
    return n, first


def _s(x: Any) -> str:  # a float (mypy cannot see that the callers checked for None)
    return f'{x:.3f} s'


def _lpm(x: float) -> str:
    return f'{abs(x):.2f} L/min'


def _mm(x: float) -> str:
    return f'{x * 1e3:.2f} mm'


def _ct(x: float) -> str:
    return f'{x:.3g} {CT_UNIT}'


def _get(m: dict, key: str) -> Optional[float]:
    v = m.get(key)
    return None if isinstance(v, bool) or not isinstance(v, (int, float)) else float(v)


def _detection_sentences(m: dict, duration: Optional[float]) -> List[str]:
    """Sentences about the fault and its detection from run-level metrics."""
    ct, det = _get(m, 'ct_true'), _get(m, 'first_detection_s')
    episodes = fault_episodes(m)
    first_ep = episodes[0] if episodes else None
    what = fault_phrase(first_ep, ct)
    onset = None
    delay = _get(m, 'detection_delay_s')
    if det is not None and delay is not None:
        onset = det - delay
    out = []
    peak = _get(m, 'max_fault_leak_flow_lpm') if _is_leak(first_ep) else None
    if not ct and first_ep is None:
        if det is None:
            out.append('No fault in this run, and the fault flag I_m never rose: no false '
                       'alarm.')
        else:
            out.append(f'No fault in this run, but the fault flag I_m rose at {_s(det)}: a '
                       'false alarm.')
        return out
    if _get(m, 'fault_time_s') == 0.0:       # scheduled, but the run ended before the onset
        out.append(f'{what}: never in force - the {duration:.1f} s run ended '
                   'before its onset, so there was nothing to detect'
                   + ('.' if det is None else f'; the fault flag rose at {_s(det)}: a false '
                      'alarm.'))
        return out
    if det is None:
        out.append(f'{what}: NOT detected in {duration:.1f} s of simulated time'
                   + (f' (the fault leak peaked at {_lpm(peak)}).' if peak is not None
                      else '.'))
        return out
    if delay is not None and delay < 0:
        out.append(f'{what}: the fault flag rose at {_s(det)}, {_s(-delay)} '
                   'BEFORE the onset - a false alarm, not a detection.')
        return out
    when = f'detected at {_s(det)}'
    if delay is not None:
        when += f', {_s(delay)} after the onset at {_s(onset)}'
    out.append(f'{what}: {when}.')
    leak = _get(m, 'fault_leak_at_detection_lpm') if _is_leak(first_ep) else None
    if leak is not None or peak is not None:
        parts = []
        if leak is not None:
            parts.append(f'{_lpm(leak)} at the detection')
        if peak is not None:
            parts.append(f'{_lpm(peak)} at its peak')
        out.append('The fault leak flow was ' + ' and '.join(parts) + '.')
    return out


def _false_alarm_sentence(m: dict, false_alarms: Any = None) -> Optional[str]:
    """False alarms as the metrics define them: I_m = 1 while no fault is in force (not a
    detection still held after its fault ended), over the run's fault-free time - before the
    onset, between and after episodes alike; ``false_alarms``: the number of such rises
    (:func:`false_alarm_rises`), when the caller counted them."""
    ct = _get(m, 'ct_true')
    before = _get(m, 'alarm_time_before_fault_s')
    first = _get(m, 'first_false_alarm_s')
    if not ct and not fault_episodes(m):
        if not before:
            return None        # said with the fault-free headline
        n = f'{false_alarms} false alarm(s)' if false_alarms else 'False alarms'
        return f'{n}: the flag was up for {_s(before)} of the run' + (
            f', first at {_s(first)}.' if first is not None else '.')
    free, rate = _get(m, 'fault_free_time_s'), _get(m, 'false_detection_rate')
    if free is None or rate is None:  # metrics without the rates: the time before the onset
        if before is None:
            return 'False alarms: unknown (no recorded fault onset).'
        if before == 0.0 and first is None:
            return 'False alarms: none before the onset.'
        return (f'False alarms before the onset: the flag was up for {_s(before)}'
                + (f', first at {_s(first)}.' if first is not None else '.'))
    episodes = fault_episodes(m)
    # all the fault-free time lies before the (only) onset: say it so
    only_before = len(episodes) == 1 and episodes[0].get('end_s') is None
    where = 'before the onset' if only_before else 'while no fault was in force'
    if first is None and rate == 0.0:
        return f'False alarms: none {where} ({_s(free)} without a fault).'
    count = f'{false_alarms}' if false_alarms else 'at least one'
    text = (f'False alarms {where}: {count}, the flag up for {_s(rate * free)} of the '
            f'{_s(free)} without a fault ({100 * rate:.1f} %)')
    if first is not None:
        text += f', first at {_s(first)}'
        ended = [e for e in episodes if e.get('end_s') is not None and e['end_s'] <= first]
        if episodes and first < episodes[0]['onset_s']:
            text += f', before the onset at {_s(episodes[0]["onset_s"])}'
        elif ended:
            e = ended[-1]
            text += f', after the fault from {_s(e["onset_s"])} to {_s(e["end_s"])} had ended'
    return text + '.'


def _controller_sentence(m: dict, controller: Optional[str]) -> Optional[str]:
    a, b = _get(m, 'rms_z1_m_1_to_tf'), _get(m, 'rms_z1_m_last5')
    ma, mb = _get(m, 'max_abs_z1_m_1_to_tf'), _get(m, 'max_abs_z1_m_last5')
    ctl = (controller or '').lower()
    who = {'ftc': 'FTC (adaptive, eq (47))', 'nrc': 'NRC (no adaptation, eq (34))'}.get(
        ctl, ctl.upper() or 'The controller')
    if a is None and b is None:
        return None
    parts = []
    if a is not None:
        parts.append(f'RMS tracking error {_mm(a)} before the fault (1 s to T_f)')
    if b is not None:
        parts.append(f'{_mm(b)} in the last 5 s' if a is not None
                     else f'RMS tracking error {_mm(b)} in the last 5 s')
    text = f'{who}: ' + ', '.join(parts)
    if ma is not None and mb is not None:
        text += f' (max |z1| {_mm(ma)} -> {_mm(mb)})'
    theta, ct = _get(m, 'theta_hat_final'), _get(m, 'ct_true')
    if ctl == 'ftc' and theta is not None and ct:
        text += _adaptation_clause(m, theta, ct)
    return text + '.'


def _adaptation_clause(m: dict, theta: float, ct: float) -> str:
    """What FTC's adaptation (eq (47): theta_hat estimates C_t once the flag is up) did: an
    estimate is compared with C_t only when the fault was in force and the flag rose."""
    in_force = _get(m, 'fault_time_s') != 0.0
    detected = _get(m, 'first_detection_s') is not None
    episodes = fault_episodes(m)
    last = episodes[-1] if episodes else None
    if in_force and detected and last is not None and last.get('end_s') is not None:
        # the run ended with no fault in force: compare the estimate at the fault's end
        end_theta, end_ct = last.get('theta_hat_end'), last.get('ct_true')
        at_end = (f'; theta_hat was {end_theta:.3g} at the end of the fault from '
                  f'{_s(last["onset_s"])} to {_s(last["end_s"])}, against its C_t = '
                  f'{end_ct:.3g} ({CT_UNIT})' if end_theta is not None and end_ct else '')
        return at_end + f'; it ends the run at {theta:.3g}, with no fault in force'
    if in_force and detected:
        return f'; theta_hat ends at {theta:.3g} against C_t = {ct:.3g} ({CT_UNIT})'
    why = ('the leak was never in force' if not in_force else 'the leak was never detected')
    if theta == 0.0 and not detected:
        return f'; {why}, so the adaptation never switched on (theta_hat stays 0)'
    return f'; {why}: theta_hat ends at {theta:.3g} ({CT_UNIT}), no estimate of a leak'


def _paper_sentence(m: dict, case: Optional[PaperCase]) -> Optional[str]:
    if case is None:
        return None
    det = _get(m, 'first_detection_s')
    if _get(m, 'fault_time_s') == 0.0:
        return (f'Paper ({case.name}, Yao et al. 2014 {case.figure}): no comparison - this run '
                'ended before the fault\'s onset.')
    ours = 'not detected' if det is None else f'{_s(det)}'
    if case.published_detection_s is None:
        agree = 'agrees' if det is None else 'differs'
        return (f'Paper ({case.name}, Yao et al. 2014 {case.figure}): never detected; ours: '
                f'{ours} ({agree}).')
    diff = '' if det is None else f', {det - case.published_detection_s:+.3f} s'
    return (f'Paper ({case.name}, Yao et al. 2014 {case.figure}): detected at '
            f'{case.published_detection_s:.2f} s; ours: {ours}{diff} '
            '(docs/reproduction.md explains the difference).')


def _episode_sentences(episodes: Any) -> List[str]:
    out = []
    for i, ep in enumerate(episodes, 1):
        onset, end = ep.get('onset_s'), ep.get('end_s')
        span = f'{onset:.3f} s to ' + ('the end' if end is None else f'{end:.3f} s') \
            if onset is not None else 'unknown time'
        head = f'Episode {i} ({fault_phrase(ep, ep.get("ct_true"))}, {span}): '
        det = ep.get('first_detection_s')
        if det is None and ep.get('alarm_latched_at_onset'):
            head += ('the alarm was already latched at its onset (an earlier alarm), so it '
                     'was not detected as such')
        elif det is None:
            peak = ep.get('max_fault_leak_flow_lpm') if _is_leak(ep) else None
            head += 'not detected' + (f' (peak leak {_lpm(peak)})' if peak is not None else '')
        else:
            head += f'detected at {_s(det)}'
            if ep.get('detection_delay_s') is not None:
                head += f', {_s(ep["detection_delay_s"])} after its onset'
            leak, peak = ep.get('fault_leak_at_detection_lpm'), ep.get('max_fault_leak_flow_lpm')
            if leak is not None and _is_leak(ep):
                head += f'; leak {_lpm(leak)} at detection'
            if peak is not None and _is_leak(ep):
                head += f', {_lpm(peak)} at its peak'
        iso = isolation_verdict_clause(ep)
        out.append(head + (f'; {iso}.' if iso else '.'))
    return out


def run_verdict(metrics: dict, controller: Optional[str] = None, fault: Optional[tuple] = None,
                false_alarms: Any = None) -> List[str]:
    """The verdict of one run as a list of sentences.

    ``metrics``: the run's metrics dict; ``controller``: 'ftc' / 'nrc' (default
    ``metrics['controller']``); ``fault``: ``(ct, mu, t_f_s)`` of the scenario, to recognise
    the paper's cases; ``false_alarms``: number of rises of I_m while no fault was in force,
    when the caller counted them (:func:`false_alarm_rises`; a fault-free run: every rise).
    """
    controller = controller or metrics.get('controller')
    duration = _get(metrics, 'sim_seconds') or 0.0
    episodes = metrics.get('episodes') or []
    if len(episodes) > 1:
        out = [f'{len(episodes)} fault episodes in {duration:.1f} s:'] + \
            _episode_sentences(episodes)
    else:
        out = _detection_sentences(metrics, duration)
    for s in (_false_alarm_sentence(metrics, false_alarms),
              _controller_sentence(metrics, controller)):
        if s:
            out.append(s)
    case = paper_case(*fault) if fault else None
    s = _paper_sentence(metrics, case)
    if s:
        out.append(s)
    iso = isolation_verdict_clause(episodes[0]) if len(episodes) == 1 else None
    if iso:        # (several episodes: each sentence above has its own)
        out.append(iso[0].upper() + iso[1:] + '.')
    return out


def _num(x: Any, fmt: str) -> Optional[str]:
    return format(x, fmt) if isinstance(x, (int, float)) and math.isfinite(x) else None


def _evidence(d: dict) -> str:
    """The evidence of one recorded class decision (a row of
    :func:`hydro_ftc.analysis.analyze.fault_class_decisions`) as a clause."""
    parts = []
    conf = _num(d.get('confidence'), '.2f')
    if conf is not None:
        parts.append(f'confidence {conf}')
    if d.get('size'):
        parts.append(f'size {d["size"]}')
    best, share = d.get('best flow hypothesis'), _num(d.get('its share of the continuity '
                                                            'residual'), '.0%')
    if best and share is not None:
        ratio = _num(d.get('RSS ratio to the runner-up'), '.3g')
        parts.append(f'the {best} flow explains {share} of the continuity residual'
                     + (f', RSS ratio {ratio} to the runner-up' if ratio is not None else ''))
    offset = _num(d.get('force offset (N)'), '.3g')
    friction = _num(d.get('friction change (relative)'), '+.1%')
    if offset is not None or friction is not None:
        parts.append('force balance: ' + ', '.join(
            ([f'offset {offset} N'] if offset is not None else [])
            + ([f'friction {friction}'] if friction is not None else [])))
    return '; '.join(parts)


def isolation_sentence(decisions: Optional[Sequence[dict]]) -> str:
    """One sentence on the isolated fault class of a recorded run: the first class the
    isolation stage published on ``/hydro/fault_class`` that names a fault (not ``none``, not
    ``unknown``), its time and its evidence, the time from which ``unknown`` (a fault that fits
    no class) preceded it, and the last decision when it is another one (e.g. ``none`` after a
    repair). Only ``unknown``: said with its evidence. ``decisions``: the rows of
    :func:`hydro_ftc.analysis.analyze.fault_class_decisions` (one per recorded decision, in time
    order; empty or None: the bag has none)."""
    rows = [d for d in (decisions or []) if d.get('class')]
    if not rows:
        return 'Fault isolation: no /hydro/fault_class decision in the bag (not recorded).'
    faults = [d for d in rows if d['class'] != 'none']
    if not faults:
        return 'Fault isolation: no fault class isolated (the class stayed none).'
    named = [d for d in faults if d['class'] != 'unknown']
    first = named[0] if named else faults[0]
    t = _num(first.get('decided at (s)'), '.3f')
    at = f' at {t} s' if t is not None else ''
    ev = _evidence(first)
    if named:
        text = f'Fault isolation: {first["class"]} isolated{at}' + (f' ({ev})' if ev else '')
        before = [d for d in faults[:faults.index(first)] if d['class'] == 'unknown']
        t_unknown = _num(before[0].get('decided at (s)'), '.3f') if before else None
        if t_unknown is not None:
            text += f', unknown (no class fits yet) from {t_unknown} s'
    else:
        text = (f'Fault isolation: a fault that fits no class (unknown){at}'
                + (f' ({ev})' if ev else ''))
    last = rows[-1]
    if last is not first:
        t_last = _num(last.get('decided at (s)'), '.3f')
        text += (f'; last {last["class"]}' + (f' at {t_last} s' if t_last is not None else '')
                 + f' ({len(rows) - 1} class changes in all)')
    return text + '.'


def compare_verdict(label_a: str, m_a: dict, label_b: str, m_b: dict) -> str:
    """One line: what the second run does to the last-5 s tracking error and the detection
    compared with the first."""
    a, b = _get(m_a, 'rms_z1_m_last5'), _get(m_b, 'rms_z1_m_last5')
    parts = []
    if a is not None and b is not None:
        if b < a:
            parts.append(f'{label_b} cuts the last-5 s RMS tracking error from {_mm(a)} '
                         f'({label_a}) to {_mm(b)}' + (f' ({100 * (1 - b / a):.0f} % less)'
                                                       if a > 0 else ''))
        elif b > a:
            parts.append(f'{label_b} raises the last-5 s RMS tracking error from {_mm(a)} '
                         f'({label_a}) to {_mm(b)}')
        else:
            parts.append(f'{label_a} and {label_b} track equally well in the last 5 s '
                         f'({_mm(a)} RMS)')
    da, db = _get(m_a, 'first_detection_s'), _get(m_b, 'first_detection_s')
    if da is None and db is None:
        parts.append('neither raised the fault flag')
    elif da is not None and db is not None:
        parts.append('both detect at the same time' if abs(da - db) < 5e-4 else
                     f'detection at {_s(da)} ({label_a}) and {_s(db)} ({label_b})')
    else:
        parts.append(f'only {label_a if da is not None else label_b} raised the fault flag '
                     f'(at {_s(da if da is not None else db)})')
    return '; '.join(parts) + '.' if parts else ''


def published_note(fault: Optional[tuple]) -> List[str]:
    """``['Paper: ...']`` for a paper case given as (ct, mu, t_f_s), else []."""
    case = paper_case(*fault) if fault else None
    if case is None:
        return []
    pub = ('never detected' if case.published_detection_s is None
           else f'detected at {case.published_detection_s:.2f} s')
    return [f'{case.name}: the paper ({case.figure}) reports {pub}']
