"""The fault's life cycle in a recorded run: episodes, repairs, acknowledgements (no ROS).

The paper has neither a repair nor an acknowledgement (docs/architecture.md "Repair and
acknowledgement"); a live graph has both, and a report must say which happened when:

* an *episode* is a time with a fault in force (``metrics['episodes']``,
  :mod:`hydro_ftc.core.metrics`): its onset, its first detection, its end (the leak removed);
* a *repair* (``hydro-ftc fault clear``, ``/detector/repair``) is a row whose recorded detector
  status is the first sample of a restarted bound with I_m = 0 (recorded Vr == V3 exactly: (42)
  at t = t0) while the loop was inside its envelope there (no gap before it, a controller command
  held: :func:`~hydro_ftc.core.engine.outside_envelope`) - a restart the "no decision" rule did
  not make (:func:`repair_rows`; ``hydro-ftc replay`` re-applies these rows);
* an *acknowledgement* (``hydro-ftc fault ack``, ``/detector/clear``) is a fall of a latched I_m
  (``detector.latch``) at a row that is not a repair.

:class:`LifeCycle` finds repairs and acknowledgements over the analysis chunks (streaming,
bounded memory); :func:`life_cycle_events` merges them with the episodes into one time-ordered
list, :func:`life_cycle_sentence` says it in one sentence (the report's verdict).
"""
from __future__ import annotations

from typing import Any, Mapping, Optional, Sequence

import numpy as np

from ..core.engine import outside_envelope

SHORT = {'leak removed': 'removed', 'fault removed': 'removed'}
"""An episode's event as the sentence names it after 'leak N'."""

MAX_EVENTS = 1000
"""Repairs and acknowledgements kept (each kind); more are counted, not listed."""


def repair_rows(trace: Mapping[str, np.ndarray]) -> np.ndarray:
    """Rows whose recorded detector status is the first sample of a restarted bound with I_m =
    0 (recorded Vr == V3 exactly: (42) at t = t0): a repair (``/detector/repair``), or a restart
    by "no decision" (the callers tell them apart with the envelope rule). All False without
    recorded V3 and Vr."""
    n = len(trace['t_s'])
    if 'v3' not in trace or 'vr' not in trace or 'i_m' not in trace:
        return np.zeros(n, bool)
    v3 = np.asarray(trace['v3'], dtype=float)
    vr = np.asarray(trace['vr'], dtype=float)
    i_m = np.asarray(trace['i_m'], dtype=float)
    return np.isfinite(v3) & (v3 == vr) & (i_m < 0.5)


class LifeCycle:
    """Repairs and acknowledgements over the chunks of a run (``add`` is an ``on_chunk``
    consumer: dicts of arrays in sample order). ``latch``: the run's ``detector.latch`` (a fall
    of I_m without it is the rule's own, not an acknowledgement)."""

    def __init__(self, latch: bool) -> None:
        self.latch = latch
        self.last_k = -1
        self.prev_i_m = False
        self.repairs: list[float] = []
        self.acknowledgements: list[float] = []
        self.n_repairs = 0
        self.n_acknowledgements = 0

    def add(self, chunk: Mapping[str, np.ndarray]) -> None:
        n = len(chunk['t_s'])
        if not n:
            return
        k = np.asarray(chunk['sample'], dtype=float)
        t = np.asarray(chunk['t_s'], dtype=float)
        i_m = np.asarray(chunk.get('i_m', np.full(n, np.nan)), dtype=float)
        held = np.asarray(chunk.get('held_command_sample', k - 1.0), dtype=float)
        held = np.where(np.isfinite(held), held, k - 1.0)
        valid = np.isfinite(i_m)
        # I_m of the row before each row (a row without a recorded status keeps the last one)
        last_valid = np.maximum.accumulate(np.where(valid, np.arange(n), -1))
        flag = np.where(last_valid >= 0, i_m[np.maximum(last_valid, 0)] > 0.5, self.prev_i_m)
        before = np.concatenate([[self.prev_i_m], flag[:-1]])
        falls = valid & (i_m < 0.5) & before
        restart = repair_rows(chunk)
        for i in np.flatnonzero(restart | falls):   # rare rows: the envelope rule per row
            prev_k = int(k[i - 1]) if i > 0 else self.last_k
            if restart[i] and prev_k >= 0 and not outside_envelope(int(k[i]), prev_k,
                                                                    float(held[i]))[0]:
                self.n_repairs += 1
                if len(self.repairs) < MAX_EVENTS:
                    self.repairs.append(float(t[i]))
            elif self.latch and falls[i]:
                self.n_acknowledgements += 1
                if len(self.acknowledgements) < MAX_EVENTS:
                    self.acknowledgements.append(float(t[i]))
        self.last_k = int(k[-1])
        self.prev_i_m = bool(flag[-1])

    def result(self) -> dict[str, Any]:
        """``{'repairs_s': [...], 'acknowledgements_s': [...], 'n_repairs', 'n_acknowledgements'}``
        (times in simulated s, at most :data:`MAX_EVENTS` each)."""
        return {'repairs_s': list(self.repairs), 'acknowledgements_s': list(self.acknowledgements),
                'n_repairs': self.n_repairs, 'n_acknowledgements': self.n_acknowledgements}


def life_cycle_events(episodes: Sequence[Mapping[str, Any]], found: Mapping[str, Any]
                      ) -> list[dict[str, Any]]:
    """One time-ordered list of ``{'t_s', 'event', 'episode', 'detail', 'noun'}``: each
    episode's onset (with its fault class and size), first detection, isolation (its final
    decision and the verdict: right / wrong / undecided) and end (``metrics['episodes']``),
    each repair and acknowledgement (:meth:`LifeCycle.result`). ``episode``: the 1-based episode
    number, None for a repair or an acknowledgement; ``noun``: 'leak' for an internal leak,
    'fault' for another class, '' for a repair or an acknowledgement."""
    from .verdict import fault_phrase
    events: list[dict[str, Any]] = []
    for i, ep in enumerate(episodes, 1):
        leak = ep.get('fault_class') in (None, 'internal_leak')
        noun = 'leak' if leak else 'fault'
        if ep.get('onset_s') is not None:
            events.append({'t_s': ep['onset_s'], 'event': 'onset', 'episode': i, 'noun': noun,
                           'detail': fault_phrase(ep, ep.get('ct_true'))
                           if ep.get('ct_true') or not leak else ''})
        if ep.get('first_detection_s') is not None:
            events.append({'t_s': ep['first_detection_s'], 'event': 'detected', 'episode': i,
                           'noun': noun,
                           'detail': f'{ep["detection_delay_s"]:.3f} s after the onset'
                           if ep.get('detection_delay_s') is not None else ''})
        if ep.get('isolation_time_s') is not None:
            events.append({'t_s': ep['isolation_time_s'], 'event': 'isolated', 'episode': i,
                           'noun': noun, 'detail': f'as {ep.get("isolated_class")}: '
                           f'{ep.get("isolation_verdict")}'})
        if ep.get('end_s') is not None:
            events.append({'t_s': ep['end_s'], 'event': f'{noun} removed', 'episode': i,
                           'noun': noun, 'detail': 'C_t = 0 in the recorded truth' if leak
                           else 'every fault class off in the recorded truth'})
    for t in found.get('repairs_s') or ():
        events.append({'t_s': t, 'event': 'repair', 'episode': None, 'noun': '',
                       'detail': 'I_m := 0, theta_hat and the bound (42) restarted'})
    for t in found.get('acknowledgements_s') or ():
        events.append({'t_s': t, 'event': 'acknowledgement', 'episode': None, 'noun': '',
                       'detail': 'I_m := 0 only'})
    order = {'onset': 0, 'leak removed': 1, 'fault removed': 1, 'repair': 2, 'detected': 3,
             'isolated': 4, 'acknowledgement': 5}
    events.sort(key=lambda e: (e['t_s'], order[e['event']]))
    return events


def life_cycle_sentence(events: Sequence[Mapping[str, Any]], found: Mapping[str, Any]
                        ) -> Optional[str]:
    """The life cycle in one sentence, or None when there was neither a repair nor an
    acknowledgement (the other verdict sentences then say it all)."""
    if not (found.get('n_repairs') or found.get('n_acknowledgements')):
        return None
    parts = []
    for e in events:
        what = (f'{e.get("noun") or "leak"} {e["episode"]} {SHORT.get(e["event"], e["event"])}'
                if e['episode'] is not None else e['event'])
        parts.append(f'{what} {e["t_s"]:.3f} s')
    more = [f'{found[f"n_{kind}"] - len(found[f"{kind}_s"])} more {kind}'
            for kind in ('repairs', 'acknowledgements')
            if found.get(f'n_{kind}', 0) > len(found.get(f'{kind}_s') or ())]
    return ('Fault life cycle: ' + '; '.join(parts) + (f' ({", ".join(more)})' if more else '')
            + '. A repair restarts theta_hat (47) and the bound (42); an acknowledgement clears '
              'I_m only.')
