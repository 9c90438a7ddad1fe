"""The live adapter's rule, pure (no ROS import; issue 31 part 4, the node is not written yet).

:class:`LiveMapper` turns a driver's messages (decoded: :mod:`hydro_ftc.bag.cdr` objects or
rclpy messages, the same attribute names) into the graph's state record of each sample, and the
graph's valve command back into the driver's raw command value, through a mapping file
(:mod:`hydro_ftc.core.mapping`). A node only has to call :meth:`LiveMapper.on_message` from its
subscriptions, :meth:`LiveMapper.sample` from its 1/T timer (publishing the record on
``/hydro/state`` when there is one) and :meth:`LiveMapper.on_command` from its ``/hydro/command``
subscription - thin enough to sit on any node skeleton.

The rule is the offline one of :mod:`hydro_ftc.analysis.mapped_bag`, online: at a tick every
signal's last value must be at most ``max_age_s`` old, else there is no state for that sample -
a gap downstream, the detector's existing "no decision", never a fault; ``held_command_sample``
is the sample of the last command received when it is fresh, else -1 (no command); ``xv_a`` is
k_i u of that command (the design model's static valve). Without a velocity signal v is the
position's backward difference through a first-order low-pass (the acceleration always is
v's), at :data:`hydro_ftc.analysis.mapped_bag.VELOCITY_CUTOFF_HZ`-like cutoff
:data:`CUTOFF_HZ`. A message that does not fit its mapping (an absent joint, an empty field, an
index out of range) is rejected and counted by signal (:attr:`LiveMapper.rejected`), never a
crash of the node.
"""
from __future__ import annotations

import math
from typing import Any, Dict, Optional, Tuple

from .mapping import (MappingError, SignalMapping, check_plausible, check_topics, extract,
                      load_mapping)
from .timing import Ring, latency_stats_ms
from .topics import STATE_RECORD

CUTOFF_HZ = 50.0
AGES_KEPT = 600_000
"""Ticks whose signal age :class:`LiveMapper` keeps for :meth:`LiveMapper.stats` (10 min at
1 kHz)."""


class LiveMapper:
    """A driver's messages in, one state record per sample out (module docstring)."""

    def __init__(self, mapping: SignalMapping, ki_apv: float,
                 max_age_s: Optional[float] = None) -> None:
        self.mapping = mapping
        self.ki = ki_apv
        self.max_age_s = mapping.max_age_s if max_age_s is None else max_age_s
        self.max_age_ns = int(round(self.max_age_s * 1e9))
        # at each tick: the age of its oldest signal (s), the samples without a state and
        # those whose last command was not the previous sample's (both "no decision" later)
        self.ages = Ring(AGES_KEPT)
        self.missing = 0
        self.command_late = 0
        self.by_topic: Dict[str, list] = {}
        for sig in mapping.signals.values():
            if sig.signal != 'u':
                self.by_topic.setdefault(sig.topic, []).append(sig)
        self.last: Dict[str, Tuple[float, int]] = {}
        self.rejected: Dict[str, int] = {}
        self.command: Optional[Tuple[int, float, int]] = None  # (sample, u_v, time ns)
        self.estimate: Optional[Tuple[float, float, float, float]] = None  # y, v, a, t
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * CUTOFF_HZ * mapping.period_s)

    def on_message(self, topic: str, msg: Any, now_ns: int) -> bool:
        """A driver's message on ``topic`` received at ``now_ns``; False if rejected."""
        ok = True
        for sig in self.by_topic.get(topic, ()):
            try:
                value = extract(sig, msg, self.mapping.source)
            except (MappingError, AttributeError, TypeError, ValueError):
                self.rejected[sig.signal] = self.rejected.get(sig.signal, 0) + 1
                ok = False
                continue
            if math.isfinite(value):
                self.last[sig.signal] = (value, now_ns)
            else:
                self.rejected[sig.signal] = self.rejected.get(sig.signal, 0) + 1
                ok = False
        return ok

    def _fresh(self, name: str, now_ns: int) -> Optional[float]:
        got = self.last.get(name)
        if got is None or now_ns - got[1] > self.max_age_ns:
            return None
        return got[0]

    def sample(self, k: int, now_ns: int) -> Any:
        """The state record of sample ``k`` at ``now_ns``, or None (a signal too old)."""
        T = self.mapping.period_s
        names = ('y', 'v', 'p1', 'p2') if 'v' in self.mapping.signals else ('y', 'p1', 'p2')
        got = [self.last.get(n) for n in names]
        if all(g is not None for g in got):
            self.ages.add(max(now_ns - g[1] for g in got if g is not None) * 1e-9)
        values = {n: self._fresh(n, now_ns) for n in names}
        if any(v is None for v in values.values()):
            self.estimate = None   # the difference estimate restarts after a gap
            self.missing += 1
            return None
        y = values['y']
        assert y is not None
        prev = self.estimate
        if 'v' in values:
            v = values['v']
        elif prev is None:
            v = 0.0
        else:
            v = prev[1] + self.alpha * ((y - prev[0]) / T - prev[1])
        assert v is not None
        a = 0.0 if prev is None else prev[2] + self.alpha * ((v - prev[1]) / T - prev[2])
        self.estimate = (y, v, a, k * T)
        held, xv = -1.0, 0.0
        if self.command is not None and now_ns - self.command[2] <= self.max_age_ns:
            held, xv = float(self.command[0]), self.ki * self.command[1]
        self.command_late += held != k - 1
        return STATE_RECORD.record(float(k), k * T, y, v, a, values['p1'], values['p2'], xv,
                                   held)

    def stats(self) -> Dict[str, Any]:
        """What decides between a state and "no decision" so far: ``signal_age_ms`` (median,
        p99, max of the oldest signal's age at each tick), ``max_age_ms`` (the rule's bound),
        ``samples_missing`` and ``commands_late`` (states whose command was not k - 1's)."""
        return {'signal_age_ms': latency_stats_ms(self.ages.values()),
                'max_age_ms': self.max_age_s * 1e3, 'samples_missing': self.missing,
                'commands_late': self.command_late, 'rejected': dict(self.rejected)}

    def on_command(self, sample: int, u_v: float, now_ns: int) -> Optional[float]:
        """The graph's command of ``sample`` (V): remembered for ``held_command_sample``;
        returns the driver's raw value (V / the command's unit factor), None without a
        ``command:`` entry in the mapping."""
        self.command = (int(sample), float(u_v), now_ns)
        cmd = self.mapping.command
        return None if cmd is None else u_v / cmd.factor


RATE_MESSAGES = 50
"""Messages of each driver topic :class:`DriverCheck` waits for before the run starts."""


class DriverCheck:
    """Before the run: does the driver fit the mapping? (the adapter node's start-up check)

    :meth:`note` after each driver message (through :meth:`LiveMapper.on_message`) keeps the
    first :data:`RATE_MESSAGES` of each topic (arrival time, the values of its signals);
    :meth:`pending` is what is not shown yet and raises :class:`MappingError` naming the signal
    when what is shown is wrong: a topic of another type on the graph (``types``: {topic: type}
    of the topics seen there), fewer than half the messages per second that ``period_s`` needs,
    values that cannot be the quantity (:func:`hydro_ftc.core.mapping.check_plausible`: a unit
    off by 1e5)."""

    def __init__(self, live: LiveMapper, messages: int = RATE_MESSAGES) -> None:
        self.live, self.messages = live, messages
        self.seen: Dict[str, list] = {t: [] for t in live.by_topic}

    def note(self, topic: str, now_s: float) -> None:
        """The message just given to ``live`` on ``topic`` arrived at ``now_s``."""
        seen = self.seen.get(topic)
        if seen is not None and len(seen) < self.messages:
            last = self.live.last
            seen.append((now_s, {g.signal: last[g.signal][0] for g in self.live.by_topic[topic]
                                 if g.signal in last}))

    def pending(self, types: Dict[str, str]) -> list:
        """What the driver has not shown yet ([] = fits); MappingError when it does not fit."""
        m = self.live.mapping
        check_topics(m, {s.topic: types.get(s.topic) for s in m.signals.values()})
        waiting = [f'{len(s)}/{self.messages} messages on {t}' for t, s in self.seen.items()
                   if len(s) < self.messages]
        if waiting:
            return waiting
        for topic, seen in self.seen.items():
            rate = (len(seen) - 1) / max(seen[-1][0] - seen[0][0], 1e-9)
            for sig in self.live.by_topic[topic]:
                if rate < 0.5 / m.period_s:
                    raise MappingError(f'{m.source}: signal {sig.signal!r} ({topic}): {rate:.0f} '
                                       f'messages/s from the driver; period_s {m.period_s:g} s '
                                       f'needs {1 / m.period_s:.0f}')
                check_plausible(sig, [v[sig.signal] for _, v in seen if sig.signal in v],
                                m.source)
        return []


def live_mapping(path: str, period_s: float, mode: str = 'realtime') -> SignalMapping:
    """The mapping file ``path`` as the adapter node needs it, or MappingError (one line): a
    file given, valid (:func:`hydro_ftc.core.mapping.load_mapping`), with a ``command:`` entry
    (the graph's command goes back to the driver), ``period_s`` the graph's
    ``sim.control_period_s``, and the graph in realtime (hardware does not wait)."""
    if mode != 'realtime':
        raise MappingError(f'mode {mode!r}: the adapter runs realtime only (set mode:=realtime)')
    if not path:
        raise MappingError('adapter.mapping_file is empty: name the mapping file of the driver\'s '
                           'topics (config/mappings/example.yaml is one)')
    m = load_mapping(path)
    if m.command is None:
        raise MappingError(f'{path}: no \'command:\' entry: the adapter sends /hydro/command to '
                           'the driver on it (a topic, std_msgs/msg/Float64 or an index of '
                           'std_msgs/msg/Float64MultiArray)')
    if abs(m.period_s - period_s) > 1e-12:
        raise MappingError(f'{path}: key \'period_s\': {m.period_s:g} s, but the graph runs at '
                           f'sim.control_period_s = {period_s:g} s; they must be equal')
    return m
