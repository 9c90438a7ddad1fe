"""A driver's bag read through a mapping file: the project's trace of it (no ROS, issue 31).

:func:`load_mapped_trace` reads any rosbag2 MCAP bag ROS-free (:func:`hydro_ftc.bag.reader.
read_messages`, the decoders of :mod:`hydro_ftc.bag.cdr`) and returns the trace form of
:mod:`hydro_ftc.analysis.trace_from_bag` - a dict of numpy arrays named by
:data:`hydro_ftc.core.topics.TRACE_FIELDS` (``sample``, ``t_s``, ``y_m``, ``v_mps``,
``a_mps2``, ``p1_pa``, ``p2_pa``, ``xv_a``, ``held_command_sample``, ``u_v``) - of the
signals the mapping (:mod:`hydro_ftc.core.mapping`) names.

Samples. Every message of the position signal ``y`` is a sample: k = round((t - t_0) / T)
from its log time (the receive time; the first position message is t_0 = 0, T the mapping's
``period_s``); a second message in the same period is dropped (counted). At each sample every
other signal takes its nearest value within ``max_age_s`` (either side: a driver publishes
its topics one after another), except the command: ``u_v`` is the last command logged
*before* the sample's position message (what the valve held over the period that ended
there), and ``held_command_sample`` is k - 1 when it is at most ``max_age_s`` old, else -1
(no command: the detector's "no decision"). A sample where a pressure (or the velocity) is
older than ``max_age_s`` is missing - a gap in the samples, the detector's "no decision",
never a fault. Without a velocity signal v is the position's derivative through the
zero-phase low-pass of :func:`hydro_ftc.core.identify.filtered` at :data:`VELOCITY_CUTOFF_HZ`;
the acceleration always is v's.
``xv_a`` is the static valve k_i u (the design model's x_v, Section 3.1).

Errors (:class:`~hydro_ftc.core.mapping.MappingError`, one line naming the signal): a mapped
topic not in the bag, another type there, a joint not in the message, a field it does not
carry, an index out of range, undecodable messages only, values that cannot be the quantity
(:func:`hydro_ftc.core.mapping.check_plausible`: a unit off by 1e5).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, List, Tuple

import numpy as np

from ..bag import cdr
from ..bag.reader import read_messages
from ..core.identify import filtered
from ..core.mapping import MappingError, SignalMapping, check_plausible, check_topics, extract

VELOCITY_CUTOFF_HZ = 50.0
"""Low-pass cutoff of a velocity (and of every acceleration) estimated by differences."""


def derivative(x: np.ndarray, period_s: float, cutoff_hz: float = VELOCITY_CUTOFF_HZ
               ) -> np.ndarray:
    """The filtered derivative of ``x`` (:func:`hydro_ftc.core.identify.filtered`: zero
    phase, offline)."""
    return filtered(x, period_s, cutoff_hz, order=1)


def bag_types(bag_dir: Path) -> Dict[str, Any]:
    """{topic: type} of the bag (metadata.yaml; else the channels of its messages)."""
    from ..bag.metadata import read_metadata_file
    info = read_metadata_file(str(bag_dir)) or {}
    out: Dict[str, Any] = {}
    for entry in info.get('topics_with_message_count') or []:
        tm = entry.get('topic_metadata') or {}
        out[str(tm.get('name'))] = tm.get('type')
    if not out:
        damaged: List[str] = []
        for m in read_messages(bag_dir, notes=damaged):
            out.setdefault(m.topic, m.type_name)
        if damaged and not out:
            raise unreadable(damaged)
    return out


def unreadable(notes: List[str]) -> Exception:
    """The one-line error of a bag whose MCAP is damaged or truncated before any message
    (``notes`` of :func:`hydro_ftc.bag.reader.read_messages`, naming the file)."""
    from .trace_from_bag import BagContentError
    return BagContentError('damaged or truncated MCAP, nothing could be read: ' + notes[0])


def read_signals(bag_dir: Path, mapping: SignalMapping
                 ) -> Tuple[Dict[str, Tuple[np.ndarray, np.ndarray]], List[str]]:
    """{signal: (log times ns, SI values)} of every mapped signal, and notes."""
    check_topics(mapping, bag_types(bag_dir))
    by_topic: Dict[str, list] = {}
    for sig in mapping.signals.values():
        by_topic.setdefault(sig.topic, []).append(sig)
    times: Dict[str, list] = {s: [] for s in mapping.signals}
    values: Dict[str, list] = {s: [] for s in mapping.signals}
    bad: Dict[str, int] = {}
    damaged: List[str] = []  # a file not closed properly: read up to its last complete chunk
    for m in read_messages(bag_dir, topics=set(by_topic), notes=damaged):
        sigs = by_topic[m.topic]
        try:
            msg = cdr.decode(sigs[0].type_name, m.data)
        except cdr.CdrError:
            bad[m.topic] = bad.get(m.topic, 0) + 1
            continue
        for sig in sigs:
            times[sig.signal].append(m.log_time_ns)
            values[sig.signal].append(extract(sig, msg, mapping.source))
    notes = damaged + [f'{topic}: {n} message(s) could not be decoded, left out'
                       for topic, n in sorted(bad.items())]
    out = {}
    for name, sig in mapping.signals.items():
        if not times[name] and damaged:
            raise unreadable(damaged)
        if not times[name]:
            raise MappingError(f'{mapping.source}: signal {name!r} ({sig.topic}): no message '
                               f'in the bag could be read as {sig.type_name}')
        v = np.asarray(values[name], dtype=float)
        check_plausible(sig, v, mapping.source)
        out[name] = (np.asarray(times[name], dtype=np.int64), v)
    return out, notes


def _nearest(t_ns: np.ndarray, st: np.ndarray, sv: np.ndarray, max_age_ns: int
             ) -> Tuple[np.ndarray, np.ndarray]:
    """(value, ok) of the nearest sample of (st, sv) to each t within max_age."""
    i = np.clip(np.searchsorted(st, t_ns), 1, max(len(st) - 1, 1))
    if len(st) == 1:
        j = np.zeros(len(t_ns), dtype=int)
    else:
        left, right = st[i - 1], st[i]
        j = np.where(np.abs(t_ns - left) <= np.abs(right - t_ns), i - 1, i)
    return sv[j], np.abs(st[j] - t_ns) <= max_age_ns


def load_mapped_trace(bag_dir: str | Path, mapping: SignalMapping, ki_apv: float
                      ) -> Tuple[Dict[str, np.ndarray], List[str]]:
    """The trace of a driver's bag through ``mapping`` (module docstring) and notes."""
    from .trace_from_bag import resolve_bag
    bag = resolve_bag(bag_dir)
    sig, notes = read_signals(bag, mapping)
    T = mapping.period_s
    max_age = int(round(mapping.max_age_s * 1e9))
    ty, yv = sig['y']
    order = np.argsort(ty, kind='stable')
    ty, yv = ty[order], yv[order]
    t0 = int(ty[0])
    k = np.round((ty - t0) / (T * 1e9)).astype(np.int64)
    keep = np.concatenate([[True], np.diff(k) > 0])
    if not keep.all():
        notes.append(f'y ({mapping.signals["y"].topic}): {int((~keep).sum())} position '
                     f'message(s) in a period that already had one, left out')
    ty, yv, k = ty[keep], yv[keep], k[keep]
    ok = np.ones(len(k), dtype=bool)
    cols: Dict[str, np.ndarray] = {}
    for name in ('v', 'p1', 'p2', 'ps', 'pr'):
        if name in sig:
            st, sv = sig[name]
            o = np.argsort(st, kind='stable')
            val, fresh = _nearest(ty, st[o], sv[o], max_age)
            cols[name] = val
            ok &= fresh
    st, sv = sig['u']
    o = np.argsort(st, kind='stable')
    st, sv = st[o], sv[o]
    j = np.searchsorted(st, ty, side='left') - 1
    have = j >= 0
    u = np.where(have, sv[np.clip(j, 0, None)], 0.0)
    age = np.where(have, ty - st[np.clip(j, 0, None)], np.iinfo(np.int64).max)
    held = np.where(have & (age <= max_age), (k - 1).astype(float), -1.0)
    held[0] = -1.0 if not (have[0] and age[0] <= max_age) else held[0]
    n_missing = int((~ok).sum())
    if n_missing:
        notes.append(f'{n_missing} sample(s) without a fresh value of every signal (older '
                     f'than max_age_s = {mapping.max_age_s:g} s): left out (no decision)')
    t_s = k * T
    v = cols['v'] if 'v' in cols else derivative(yv, T)
    if 'v' not in cols:
        notes.append(f'no velocity signal: v estimated from y (derivative through a '
                     f'{VELOCITY_CUTOFF_HZ:g} Hz low-pass)')
    a = derivative(v, T)
    trace = {'sample': k.astype(float), 't_s': t_s, 'y_m': yv, 'v_mps': v, 'a_mps2': a,
             'p1_pa': cols['p1'], 'p2_pa': cols['p2'], 'xv_a': ki_apv * u,
             'held_command_sample': held, 'u_v': u}
    for name in ('ps', 'pr'):
        if name in cols:
            trace[f'{name}_pa'] = cols[name]
    trace = {f: np.asarray(c, dtype=float)[ok] for f, c in trace.items()}
    if not len(trace['sample']):
        raise MappingError(f'{mapping.source}: no sample has a fresh value of every signal '
                           f'(max_age_s = {mapping.max_age_s:g} s): are the topics of one '
                           f'recording and the period right?')
    return trace, notes
