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

from .mapping import MappingError, SignalMapping, extract
from .topics import STATE_RECORD

CUTOFF_HZ = 50.0


class LiveMapper:
    """A driver's messages in, one state record per sample out (module docstring)."""

    def __init__(self, mapping: SignalMapping, ki_apv: float) -> None:
        self.mapping = mapping
        self.ki = ki_apv
        self.max_age_ns = int(round(mapping.max_age_s * 1e9))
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
        values = {n: self._fresh(n, now_ns) for n in ('y', 'p1', 'p2')}
        if 'v' in self.mapping.signals:
            values['v'] = self._fresh('v', now_ns)
        if any(v is None for v in values.values()):
            self.estimate = None   # the difference estimate restarts after a gap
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
        return STATE_RECORD.record(float(k), k * T, y, v, a, values['p1'], values['p2'], xv,
                                   held)

    def on_command(self, sample: int, u_v: float, now_ns: int) -> Optional[float]:
        """The graph's command of ``sample`` (V): remembered for ``held_command_sample``;
        returns the driver's raw value (V / the command's unit factor), None without a
        ``command:`` entry in the mapping."""
        self.command = (int(sample), float(u_v), now_ns)
        cmd = self.mapping.command
        return None if cmd is None else u_v / cmd.factor
