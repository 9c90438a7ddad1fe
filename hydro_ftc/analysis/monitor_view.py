"""What ``hydro-ftc monitor`` shows, pure Python: :class:`MonitorState` (filled by the node,
``hydro_ftc/ros/monitor_node.py``) and its renderings, the ANSI screen (:func:`render`) and the
one line of ``--plain`` (:func:`plain_line`): the sample k and its simulated t_k (from the
data, never the wall clock), I_m, V3, Vr, V3/Vr (with the bare-test violation), theta_hat, the
estimated leak in L/min, every I_m transition dated by the data (a change between two
detector_status samples, or the detector's ``last_transition_t_s`` on /diagnostics: a monitor
opened after the fault still shows when it was detected), message rates and every diagnostic
status, the plant's deadline-miss / skipped-tick counters highlighted; after
:data:`SILENCE_S` without a message it says so, with the domain and how to pick another."""
from __future__ import annotations

import collections
from typing import Any, Mapping

from ..core.topics import CONTROLLER_STATUS, DETECTOR_STATUS, DIAGNOSTICS, FAULT_FLAG

CLEAR = '\x1b[H\x1b[2J'
BOLD, RED, GREEN, YELLOW, RESET = '\x1b[1m', '\x1b[31m', '\x1b[32m', '\x1b[33m', '\x1b[0m'
LEVELS = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}
DEADLINE_WORDS = ('deadline', 'miss', 'skip', 'overrun', 'late', 'latency')
"""Diagnostic keys shown as timing (the plant's ticks_missed_total, commands_late_total,
latency_ms_*)."""
MAX_TRANSITIONS = 8
SILENCE_S = 3.0
"""Seconds without any message after which the monitor says that nothing arrives."""


class MonitorState:
    """What the monitor knows; pure Python (filled by the node, rendered by :func:`render`).

    ``transitions`` is a list of ``(sample or None, t_s, value, source)`` dated by the data:
    source ``'data'`` when two consecutive detector_status samples (k-1, k) differ (sample k is
    the change), ``'data, after a gap'`` when samples in between were not received (the change
    lies in (k_prev, k]), ``'detector'`` when the detector's /diagnostics reported it
    (``last_transition_t_s``: exact, also for a change before the monitor joined)."""

    def __init__(self, period_s: float | None = None) -> None:
        self.detector: Mapping[str, float] | None = None      # {field: value}
        self.controller: Mapping[str, float] | None = None
        self.flag: bool | None = None          # latest /hydro/fault_flag
        self.transitions = []     # [(sample or None, t_s, value, source)]
        self.diagnostics = {}     # name -> (level, message, {key: value}, hardware_id)
        self.counts = collections.Counter()
        self.period_s = period_s  # control period (from the samples if None)
        self.joined_with: bool | None = None   # I_m of the first detector sample seen
        self.last_rx: float | None = None  # steady time of the last message (set by the node)
        self._rate_window = collections.deque()  # (wall time, counts snapshot)

    def on_detector(self, values: Mapping[str, float]) -> None:
        """A detector_status sample (dict of DETECTOR_STATUS_FIELDS)."""
        prev = self.detector
        self.detector = values
        self.counts[DETECTOR_STATUS] += 1
        value = bool(values.get('i_m', 0.0) > 0.5)
        if prev is None:
            self.joined_with = value
            return
        if self.period_s is None and values.get('sample') != prev.get('sample'):
            try:
                self.period_s = (values['t_s'] - prev['t_s']) / (values['sample'] -
                                                                 prev['sample'])
            except (KeyError, TypeError, ZeroDivisionError):
                pass
        if value != bool(prev.get('i_m', 0.0) > 0.5):
            gap = values.get('sample', 0) - prev.get('sample', 0) > 1
            self._add(values.get('sample'), values.get('t_s'), value,
                      'data, after a gap' if gap else 'data')

    def on_controller(self, values: Mapping[str, float]) -> None:
        """A controller_status sample (dict of CONTROLLER_STATUS_FIELDS)."""
        self.controller = values
        self.counts[CONTROLLER_STATUS] += 1

    def on_flag(self, value: bool, clock_s: float | None = None) -> None:
        """A fault_flag message (carries no time: the transitions come from the data)."""
        self.counts[FAULT_FLAG] += 1
        self.flag = bool(value)

    def on_detector_diagnostics(self, values: Mapping[str, str]) -> None:
        """The detector's /diagnostics key values: the last transition as the data dated it."""
        t_text = values.get('last_transition_t_s', 'none')   # missing: as 'none'
        v_text = values.get('last_transition_i_m', 'none')
        if t_text in (None, 'none') or v_text in (None, 'none'):
            return
        try:
            t, v = float(t_text), bool(int(v_text))
        except ValueError:
            return
        sample = round(t / self.period_s) if self.period_s else None
        self._add(sample, t, v, 'detector')

    def _add(self, sample: Any, t_s: Any, value: bool, source: str) -> None:
        tol = 0.5 * (self.period_s or 1e-3)
        for i, (k, t, v, src) in enumerate(self.transitions):
            if v == value and t is not None and t_s is not None and (
                    abs(t - t_s) <= tol or (src == 'data, after a gap' and source == 'detector'
                                            and t_s <= t)):
                if source == 'detector' and src != 'data':   # the exact date wins
                    self.transitions[i] = (sample if sample is not None else k, t_s, value,
                                           source)
                return
        self.transitions.append((sample, t_s, value, source))
        self.transitions.sort(key=lambda tr: (tr[1] is None, tr[1] or 0.0))

    def silent(self) -> bool:
        """True while no message of any topic has arrived."""
        return not any(self.counts.values())

    def on_diagnostics(self, statuses: list) -> None:
        """A DiagnosticArray's statuses as (name, level, message, hardware_id, {key: value})."""
        self.counts[DIAGNOSTICS] += 1
        for name, level, message, hw, values in statuses:
            self.diagnostics[name] = (level, message, values, hw)
            if name == 'hydro_ftc/detector':
                self.on_detector_diagnostics(values)

    def rates(self, now: float, window_s: float = 2.0) -> dict[str, float]:
        """Messages per second per topic over the last ``window_s``."""
        self._rate_window.append((now, dict(self.counts)))
        while len(self._rate_window) > 1 and now - self._rate_window[0][0] > window_s:
            self._rate_window.popleft()
        t0, c0 = self._rate_window[0]
        dt = now - t0
        if dt <= 0.0:
            return {}
        return {k: (v - c0.get(k, 0)) / dt for k, v in self.counts.items()}

    def deadline_items(self) -> list:
        """[(status name, key, value)] of diagnostic values about deadlines / skipped ticks."""
        out = []
        for name, (_, _, values, _) in sorted(self.diagnostics.items()):
            for key, value in values.items():
                if any(w in key.lower() for w in DEADLINE_WORDS):
                    out.append((name, key, value))
        return out


def _num(v: Any, fmt: str = '.4g') -> str:
    return '-' if v is None else format(v, fmt)


def _silence_text(state: MonitorState, domain: Any, uptime_s: float, now: float | None = None
                  ) -> str:
    """'nothing received ...' when nothing ever arrived (or nothing for SILENCE_S), else ''."""
    where = f'ROS_DOMAIN_ID {domain}' if domain is not None else 'this domain'
    if state.silent():
        if uptime_s < SILENCE_S:
            return ''
        return (f'nothing received on {where} for {uptime_s:.0f} s: is a hydro_ftc graph '
                'running there? (hydro-ftc run reserves a domain of its own: start the monitor '
                'without --domain-id/ROS_DOMAIN_ID to find it, or pass --domain-id N / --run '
                'DIR)')
    if now is not None and state.last_rx is not None and now - state.last_rx > SILENCE_S:
        return f'no message on {where} for {now - state.last_rx:.0f} s (the graph stopped?)'
    return ''


def _stale_s(state: MonitorState, now: float | None) -> float | None:
    """Seconds since the last message when that is more than SILENCE_S (the graph ended or
    stalled: what is shown is the last received, not the present), else None."""
    if now is None or state.last_rx is None or now - state.last_rx <= SILENCE_S:
        return None
    return now - state.last_rx


def _transition_lines(state: MonitorState) -> list[str]:
    out = []
    for k, t, value, source in state.transitions[-MAX_TRANSITIONS:]:
        out.append(f'    t = {_num(t, ".4f")} s (sample {_num(k, ".0f")}) -> I_m = {int(value)}'
                   f'   [{source}]')
    if not state.transitions and state.joined_with:
        out.append('    I_m was already 1 when the monitor joined (the time follows from the '
                   "detector's /diagnostics)")
    return out


def render(state: MonitorState, uptime_s: float = 0.0, rates: Mapping[str, float] | None = None,
           color: bool = True, domain: Any = None, now: float | None = None) -> list[str]:
    """The screen (list of lines) for the current state; times are the data's simulated
    t_s (``uptime_s``: seconds since the monitor started, steady clock)."""
    def c(code: str, text: str) -> str:
        return f'{code}{text}{RESET}' if color else text

    det, ctl = state.detector or {}, state.controller or {}
    i_m = state.flag if state.flag is not None else (
        bool(det.get('i_m', 0.0) > 0.5) if det else None)
    stale = _stale_s(state, now)
    flag = '-' if i_m is None else (c(RED + BOLD, 'I_m = 1  FAULT') if i_m
                                    else c(GREEN, 'I_m = 0  ok'))
    if stale is not None and i_m is not None:  # never a live-looking FAULT after the end
        flag = c(YELLOW, f'STALE: last I_m = {int(i_m)}, no data for {stale:.0f} s (the values '
                         'below are the last received, not the present)')
    v3, vr = det.get('v3'), det.get('vr')
    ratio = v3 / vr if (v3 is not None and vr) else None
    raw = det.get('raw_violation')
    where = f'ROS_DOMAIN_ID {domain}   ' if domain is not None else ''
    lines = [c(BOLD, 'hydro_ftc monitor') + f'   {where}sample '
             f'{_num(det.get("sample"), ".0f")}   t = {_num(det.get("t_s"), ".3f")} s '
             f'(simulated)   up {uptime_s:.0f} s']
    quiet = _silence_text(state, domain, uptime_s, now)
    if quiet:
        lines.append('  ' + c(YELLOW, quiet))
    lines += [f'  {flag}',
              f'  V3 {_num(v3, ".4g")}   Vr {_num(vr, ".4g")}   V3/Vr {_num(ratio, ".3g")}'
              + (c(YELLOW, '   V3 > Vr') if raw and raw > 0.5 else ''),
              f'  theta_hat {_num(ctl.get("theta_hat"), ".4g")} m^3/(s sqrt(Pa))   '
              f'leak est {_num(ctl.get("leak_lpm_est"), ".3f")} L/min   '
              f'z1 {_num(None if ctl.get("z1_m") is None else ctl["z1_m"] * 1e3, ".3f")} mm   '
              f'FTC active {_num(ctl.get("ftc_active"), ".0f")}']
    trans = _transition_lines(state)
    lines.append('  flag transitions (simulated time):' + ('' if trans else ' none'))
    lines += trans
    items = state.deadline_items()
    lines.append('  deadline misses / latency:' + ('' if items else ' (no diagnostics yet)'))
    for name, key, value in items:
        lines.append(f'    {name}: {key} = {value}')
    if state.diagnostics:
        lines.append('  diagnostics:')
        for name, (level, message, _, _) in sorted(state.diagnostics.items()):
            text = f'{LEVELS.get(level, level)}'
            code = GREEN if level == 0 else (YELLOW if level == 1 else RED)
            lines.append(f'    [{c(code, text)}] {name}: {message}')
    if rates:
        lines.append('  rates: ' + ', '.join(f'{k} {v:.0f}/s' for k, v in sorted(rates.items())))
    return lines


def plain_line(state: MonitorState, uptime_s: float = 0.0, domain: Any = None,
               now: float | None = None) -> str:
    """The one-line summary of ``--plain`` mode (``t=`` is the data's simulated time)."""
    det, ctl = state.detector or {}, state.controller or {}
    i_m = state.flag if state.flag is not None else (
        int(det['i_m'] > 0.5) if det else None)
    v3, vr = det.get('v3'), det.get('vr')
    ratio = v3 / vr if (v3 is not None and vr) else None
    misses = ' '.join(f'{k}={v}' for _, k, v in state.deadline_items())
    last = state.transitions[-1] if state.transitions else None
    trans = (f' last_transition t={_num(last[1], ".4f")} k={_num(last[0], ".0f")}'
             f'->{int(last[2])}' if last else '')
    quiet = _silence_text(state, domain, uptime_s, now)
    stale = '(stale)' if _stale_s(state, now) is not None and i_m is not None else ''
    return (f't={_num(det.get("t_s"), ".3f")} k={_num(det.get("sample"), ".0f")} '
            f'I_m={"-" if i_m is None else int(i_m)}{stale} '
            f'V3={_num(v3)} Vr={_num(vr)} V3/Vr={_num(ratio, ".3g")} '
            f'theta_hat={_num(ctl.get("theta_hat"))} '
            f'leak_est_lpm={_num(ctl.get("leak_lpm_est"), ".3f")}'
            f'{trans}' + (f' {misses}' if misses else '') + (f' ({quiet})' if quiet else ''))
