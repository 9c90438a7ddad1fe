"""The live adapter's rule, pure (no ROS import; issue 31): the node is
:mod:`hydro_ftc.ros.adapter_node`, the contract docs/identification.md section 5.

:class:`LiveMapper` turns a driver's messages (decoded: :mod:`hydro_ftc.bag.cdr` objects or
rclpy messages, the same attribute names) into the graph's state record of each *driver
sample*, and the graph's valve command back into the driver's raw command value, through a
mapping file (:mod:`hydro_ftc.core.mapping`). The node calls :meth:`LiveMapper.on_message` from
its driver subscriptions and publishes the record it returns, :meth:`LiveMapper.on_command`
(through :meth:`LiveMapper.command_window`) from its ``/hydro/command`` subscription, and
:meth:`LiveMapper.due` from its 1/T tick (the run's length and the command deadline).

**A state per complete driver sample.** A driver publishes a sample as several messages
(JointState, two FluidPressure) stamped with the sample's time. A sample is complete when every
mapped topic has its message of that stamp (topics without a header - Float64, Float64MultiArray
- or with a zero stamp: a message received since the last state); it is published then, once,
with every value taken from that sample's messages - never a mix of an old and a new signal,
never one driver sample twice. Its index is k = round((stamp - stamp_0) / T) from the first
state of the run (without stamps: the adapter's clock since the run started); a k not after
the last state's is dropped (counted ``out_of_order``). **No state** (a gap: the detector's
"no decision", never a fault) for a sample whose age exceeds ``max_age_s``: the age is the
larger of the spread of its messages' arrivals and how much later than the quickest sample it
arrived (arrival - stamp above the least seen so far, which rises by :data:`DRIFT` per sample
so that two clocks' drift does not age every sample): a driver's burst of late samples is not
passed on as fresh. At most :data:`PENDING_MAX` incomplete samples are kept (a stray
publisher cannot grow the buffer).

``held_command_sample`` is the sample of the last command when it is at most ``max_age_s``
old, else -1 (no command); ``xv_a`` is k_i u of that command (the design model's static
valve). Without a velocity signal v is the position's backward difference through a
first-order low-pass at :data:`CUTOFF_HZ` (the acceleration always is v's), restarted after a
gap. A message that does not fit its mapping (an absent joint, an empty field, an index out of
range, a non-finite value) is rejected and counted by signal (:attr:`LiveMapper.rejected`),
never a crash of the node.
"""
from __future__ import annotations

import math
from typing import Any, Callable, Dict, Optional, Tuple

from .engine import InvalidRecord
from .mapping import (FLOAT64, MappingError, SignalMap, SignalMapping, check_plausible,
                      check_topics, extract, load_mapping)
from .timing import Ring, latency_stats_ms
from .topics import STATE_RECORD

CUTOFF_HZ = 50.0
AGES_KEPT = 600_000
"""States whose age :class:`LiveMapper` keeps for :meth:`LiveMapper.stats` (10 min at 1 kHz)."""
PENDING_MAX = 64
"""Incomplete driver samples kept (the oldest is dropped beyond)."""
DRIFT = 1e-3
"""The least arrival - stamp rises by this fraction of T per state (1000 ppm of drift between
the driver's clock and the adapter's)."""


def stamp_ns(msg: Any) -> Optional[int]:
    """The header stamp of ``msg`` in ns (rclpy ``header.stamp``, cdr ``stamp``); None without
    one or when it is zero (a driver that does not stamp)."""
    header = getattr(msg, 'header', None)
    st = getattr(header if header is not None else msg, 'stamp', None)
    if st is None:
        return None
    ns = int(st.sec) * 1_000_000_000 + int(st.nanosec)
    return ns or None


class LiveMapper:
    """A driver's messages in, one state record per complete driver sample out (module
    docstring)."""

    def __init__(self, mapping: SignalMapping, ki_apv: float,
                 max_age_s: Optional[float] = None, n_samples: Optional[int] = None) -> None:
        self.mapping, self.n = mapping, n_samples  # no state for a sample k >= n_samples
        self.ki = ki_apv
        self.T = mapping.period_s
        self.max_age_s = mapping.max_age_s if max_age_s is None else max_age_s
        self.max_age_ns = int(round(self.max_age_s * 1e9))
        self.ages = Ring(AGES_KEPT)  # the age of each complete sample (s)
        self.missing = 0             # samples without a state (gaps in k, stale samples)
        self.command_late = 0        # states whose command was not the previous sample's
        self.by_topic: Dict[str, list] = {}
        for sig in mapping.signals.values():
            if sig.signal != 'u':
                self.by_topic.setdefault(sig.topic, []).append(sig)
        self.names = ('y', 'v', 'p1', 'p2') if 'v' in mapping.signals else ('y', 'p1', 'p2')
        self.last: Dict[str, Tuple[float, int]] = {}  # signal: (value, arrival ns)
        self.rejected: Dict[str, int] = {}
        self.pending: Dict[int, Tuple[int, Dict[str, float], set]] = {}  # stamp: (first ns, ..)
        self.unstamped: Dict[str, Tuple[Dict[str, float], int]] = {}  # topic: (values, ns)
        self.stamped: set = set()    # topics seen with a stamp
        self.t0: Optional[int] = None  # the run's start (ns); states only after it
        self.stamp0: Optional[int] = None
        self.k = -1                  # the last state's sample
        self.last_state_ns = 0
        self.floor: Optional[float] = None  # the least arrival - stamp (ns)
        self.command: Optional[Tuple[int, float, int]] = None  # (sample, u_v, time ns)
        self.overdue_since: Optional[int] = None  # the command time a timeout was reported for
        self.estimate: Optional[Tuple[float, float, float, int]] = None  # y, v, a, k
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * CUTOFF_HZ * self.T)

    def start(self, now_ns: int) -> None:
        """The run starts: the next complete sample is sample 0."""
        self.t0, self.k, self.last_state_ns = now_ns, -1, now_ns

    def _values(self, topic: str, msg: Any) -> Optional[Dict[str, float]]:
        out = {}
        for sig in self.by_topic.get(topic, ()):
            try:
                value = extract(sig, msg, self.mapping.source)
            except (MappingError, AttributeError, TypeError, ValueError):
                value = math.nan
            if not math.isfinite(value):
                self.rejected[sig.signal] = self.rejected.get(sig.signal, 0) + 1
                return None
            out[sig.signal] = value
        return out

    def on_message(self, topic: str, msg: Any, now_ns: int, heard: bool = True) -> Any:
        """A driver's message on ``topic`` received at ``now_ns``: the state record of the
        sample it completes, else None (incomplete, rejected, too old, before the run, after
        ``n_samples``). InvalidRecord ``stray`` when not ``heard`` (a second publisher is on
        the topic: its messages and the driver's cannot be told apart, none is taken)."""
        if not heard:
            raise InvalidRecord('stray', f'a publisher not the driver\'s is on {topic}: no '
                                'state while it is there')
        values = self._values(topic, msg)
        if values is None:
            return None
        for name, value in values.items():
            self.last[name] = (value, now_ns)
        stamp = stamp_ns(msg)
        if stamp is None:
            self.stamped.discard(topic)
            self.unstamped[topic] = (values, now_ns)
            keys = sorted(self.pending)[-1:] if self.stamped else [None]
        else:
            self.stamped.add(topic)
            self.unstamped.pop(topic, None)
            first, got, topics = self.pending.setdefault(stamp, (now_ns, {}, set()))
            got.update(values)
            topics.add(topic)
            while len(self.pending) > PENDING_MAX:
                del self.pending[min(self.pending)]
            keys = [stamp]
        return self._complete(keys[0] if keys else None, now_ns)

    def _complete(self, stamp: Optional[int], now_ns: int) -> Any:
        if self.t0 is None or len(self.stamped) + len(self.unstamped) < len(self.by_topic):
            return None
        first, got, topics = self.pending.get(stamp, (now_ns, {}, set())) \
            if stamp is not None else (now_ns, {}, set())
        if topics != self.stamped or any(ns <= self.last_state_ns
                                         for _, ns in self.unstamped.values()):
            return None
        if stamp is not None:
            for key in [key for key in self.pending if key <= stamp]:
                del self.pending[key]
        values = dict(got)
        for v, ns in self.unstamped.values():
            values.update(v)
            first = min(first, ns)
        if stamp is None:
            k = round((now_ns - self.t0) / (self.T * 1e9))
        else:
            if self.stamp0 is None:
                self.stamp0 = stamp
            k = round((stamp - self.stamp0) / (self.T * 1e9))
        if self.n is not None and k >= self.n:
            return None
        if k <= self.k:
            self.rejected['out_of_order'] = self.rejected.get('out_of_order', 0) + 1
            return None
        age: float = now_ns - first
        if stamp is not None:
            late = now_ns - stamp
            self.floor = late if self.floor is None else min(self.floor + DRIFT * self.T * 1e9,
                                                             late)
            age = max(age, late - self.floor)
        self.ages.add(age * 1e-9)
        self.missing += k - self.k - 1
        self.k, self.last_state_ns = k, now_ns
        if age > self.max_age_ns:
            self.missing += 1
            self.estimate = None
            return None
        return self._record(k, values, now_ns)

    def _record(self, k: int, values: Dict[str, float], now_ns: int) -> Any:
        T, y, prev = self.T, values['y'], self.estimate
        if prev is not None and prev[3] != k - 1:
            prev = None  # the difference estimate restarts after a gap
        if 'v' in values:
            v = values['v']
        else:
            v = 0.0 if prev is None else prev[1] + self.alpha * ((y - prev[0]) / T - prev[1])
        a = 0.0 if prev is None else prev[2] + self.alpha * ((v - prev[1]) / T - prev[2])
        self.estimate = (y, v, a, k)
        held, xv = -1.0, 0.0
        if self.command is not None and now_ns - self.command[2] <= self.max_age_ns:
            held, xv = float(self.command[0]), self.ki * self.command[1]
        self.command_late += held != k - 1
        return STATE_RECORD.record(float(k), k * T, y, v, a, values['p1'], values['p2'], xv,
                                   held)

    def due(self, now_ns: int) -> int:
        """Periods elapsed since the run started (the tick's clock; -1 before)."""
        return -1 if self.t0 is None else (now_ns - self.t0) // round(self.T * 1e9)

    def take_command(self, cmd: Any, heard: bool, now_ns: int) -> float:
        """The graph's validated command record ``cmd`` (:func:`hydro_ftc.core.engine.
        validate`) received at ``now_ns``: the driver's raw value, or InvalidRecord - ``stray``
        when not ``heard`` (another publisher than the graph's controller is on the topic: a
        message names no publisher, so none is taken), ``window`` (:meth:`command_window`)."""
        if not heard:
            raise InvalidRecord('stray', 'a publisher not the controller\'s is on the command '
                                'topic: no command goes to the driver')
        self.command_window(int(cmd.sample))
        return self.on_command(int(cmd.sample), cmd.u_v, now_ns) or 0.0

    def command_window(self, sample: int) -> None:
        """InvalidRecord ``window`` unless ``sample`` is a state's not yet answered."""
        last = -1 if self.command is None else self.command[0]
        if self.t0 is None or not last < sample <= self.k:
            raise InvalidRecord('window', f'command for sample {sample} (answered up to '
                                          f'{last}, last state {self.k})')

    def command_overdue(self, now_ns: int, timeout_ns: float) -> Optional[float]:
        """Seconds without a command (since the last one, or the start) the first time they
        exceed ``timeout_ns`` - the driver is to be sent 0 V - else None (again after the
        next command)."""
        if self.t0 is None:
            return None
        since = self.command[2] if self.command is not None else self.t0
        if self.overdue_since == since or now_ns - since <= timeout_ns:
            return None
        self.overdue_since = since
        return (now_ns - since) * 1e-9

    def stats(self, since: Optional[int] = None) -> Dict[str, Any]:
        """What decides between a state and "no decision" so far: ``signal_age_ms`` (median,
        p99, max of each complete sample's age: of the whole run - the last
        :data:`AGES_KEPT` -, or of those since ``ages.count`` was ``since``), ``max_age_ms``
        (the rule's bound), ``samples_missing`` and ``commands_late`` (states whose command
        was not k - 1's), both of the whole run.

        The node's periodic diagnostics pass ``since`` (their last call's ``ages.count``):
        percentiles of the whole ring, sorted in the node's thread four times a second, took
        ~0.1-0.9 s once the ring held 30,000-600,000 ages - a stall that grew with the run
        length (docs/identification.md, section 5)."""
        ages = self.ages.values() if since is None else self.ages.since(since)
        return {'signal_age_ms': latency_stats_ms(ages),
                'max_age_ms': self.max_age_s * 1e3, 'samples_missing': self.missing,
                'commands_late': self.command_late, 'rejected': dict(self.rejected)}

    def on_command(self, sample: int, u_v: float, now_ns: int) -> Optional[float]:
        """The graph's command of ``sample`` (V): remembered for ``held_command_sample``;
        returns the driver's raw value (V / the command's unit factor), None without a
        ``command:`` entry in the mapping."""
        self.command = (int(sample), float(u_v), now_ns)
        cmd = self.mapping.command
        return None if cmd is None else u_v / cmd.factor


def publishers_trusted(count: int, names: Any, allowed: Any) -> bool:
    """Whether a topic's ``count`` DDS-matched publishers are all of the run's: as many as the
    graph lists (``names``: their node names; an endpoint just matched is not listed yet), each
    named in ``allowed``."""
    names = list(names)
    return count == len(names) and all(n in allowed for n in names)


class PublisherTrust:
    """Whether only the run's publishers are on each topic: ``expected`` {topic: node names}
    (the node's TrafficWatch's, which names the strays); a topic not in it takes the
    publishers it has when first judged (the driver, once the run starts). :meth:`judge` asks
    the graph (``names()``) only when the topic's DDS match count moved, then calls
    ``moved(topic)``."""

    def __init__(self, expected: Dict[str, Any]) -> None:
        self.expected, self.judged = expected, {}  # judged: {topic: (count, trusted)}

    def judge(self, topic: str, count: int, names: Callable[[], list],
              moved: Callable[[str], None]) -> bool:
        if self.judged.get(topic, (None,))[0] != count:
            now = names()
            self.expected.setdefault(topic, set(now))
            self.judged[topic] = (count, publishers_trusted(count, now, self.expected[topic]))
            moved(topic)
        return self.judged[topic][1]


def command_data(cmd: SignalMap, raw: float) -> Any:
    """The ``data`` of the driver's command message: ``raw`` (std_msgs/Float64), or zeros up
    to the mapping's ``index`` and ``raw`` (std_msgs/Float64MultiArray)."""
    return raw if cmd.type_name == FLOAT64 else [0.0] * (cmd.index or 0) + [raw]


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


def live_mapping_of(values: Dict[str, Any]) -> SignalMapping:
    """:func:`live_mapping` of the adapter node's parameter values."""
    return live_mapping(values['adapter.mapping_file'], values['sim.control_period_s'],
                        values['mode'])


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
