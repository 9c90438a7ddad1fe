"""Which per-sample input a node may use: windows that follow the receiver's own progress, one
copy per sample, and the run's traffic report (no ROS import; the nodes wire it, issue 14).

Every message on a topic of the graph carries its sample index k and t_s = k T, but nothing
says *who* sent it: in this rclpy (7.1.6) a subscription's message info has timestamps and
sequence numbers but no publisher GID, and the EventsExecutor every node uses cannot even
deliver message info (``SystemError: null argument to internal routine``, measured). Any other
publisher on the domain (a second tool, ``ros2 bag play``, a buggy node) can therefore send a
valid-looking sample. The rules here bound what such a message can do:

* **The run token** (:func:`run_token`): every per-sample message of the graph carries 32 bits
  of the plant's random ``run_id`` in ``layout.data_offset``
  (:mod:`hydro_ftc.core.topics`); each receiver (plant for commands, controller, detector)
  learns the run it follows from the latched run status and uses only messages with that
  run's token - checked before anything else, at no cost on the hot path (it is part of the
  constant CDR prefix the receivers compare, :class:`hydro_ftc.bag.cdr.RawCodec`). Anything
  else is rejected as ``foreign``: a bag played back (its old run's token), a second graph, a
  plain node or tool that leaves ``data_offset`` 0. Inputs that arrive before the run status
  are held (at most :data:`HELD_MAX`) and judged once the run is known. The token keeps out
  accidents, not an adversary: a process that reads the live topic can copy it (then the
  windows and the ledger below still apply; SROS2 is the real fix, docs/security.md).

* **Windows follow the receiver's progress** (:func:`window`), not a fixed 60 s span:

  - lockstep: exactly the next sample (the plant publishes state k only after command k-1, the
    controller needs the detector status of k-1 or k, the plant the command of the sample in
    progress) - anything else cannot come from the graph;
  - realtime: from the next sample up to the sample the plant can have published by the
    receiver's own wall clock (:class:`WallClockSample`), plus a small slack.

* **One copy per sample** (:class:`SampleLedger`): a second copy of an accepted sample is a
  ``duplicate`` if its values are identical (a replay of the same run) and a ``conflict`` if they
  differ (two sources for one sample) - counted and reported, never used, never "first wins"
  silently.

Rejections raise :class:`hydro_ftc.core.engine.InvalidRecord` (kinds ``window``, ``duplicate``,
``conflict``, ``stale``) or :class:`hydro_ftc.bag.cdr.ForeignRunToken` (counted as
``foreign``). :func:`traffic_report` turns the nodes' summaries into the run's verdict: any
rejected input or stray publisher means the run's inputs were contaminated.
"""
from __future__ import annotations

import math
from collections import Counter, deque
from typing import Callable, Deque, Dict, List, Optional, Sequence, Tuple

from .engine import InvalidRecord

REALTIME_SLACK_S = 0.01
"""realtime: how far (s) a sample may be ahead of the receiver's estimate of the plant's clock
once that estimate has settled (it errs late by the smallest delivery latency plus timer phase
seen, ~0.1-1 ms here)."""
SETTLING_SAMPLES = 1000
"""realtime: for the first this many accepted samples the slack is :data:`SETTLING_SLACK_S` (the
first sample may have been delivered late, which makes the estimate late by that much)."""
SETTLING_SLACK_S = 1.0
STATUS_SLACK_S = 2.0
"""realtime: the loose bound - at most this far (s) ahead of the run status's ``sample``
extrapolated by the receiver's clock (the status is published once a second, so a latched one
is up to 1 s old). Used before any sample was accepted, and to re-anchor (see
:meth:`WallClockSample.bound`)."""
REANCHOR_WITHIN_S = 0.1
LEDGER_CAPACITY = 1024
"""Accepted samples remembered per topic (for duplicate/conflict; older copies are ``stale``)."""
MAX_MESSAGE_BYTES = 64 * 1024
"""A per-sample message larger than this is rejected (``oversize``) before it is decoded; the
graph's own are < 200 bytes."""
HELD_MAX = 10_000
"""Per-sample inputs a receiver holds while it does not know its run yet (see the module
docstring); more are rejected (``no_run``)."""
NO_TOKEN = 0
"""The token of messages not made by a graph (offline tools, bags recorded before tokens)."""


def run_token(run_id: str) -> int:
    """The run token of the plant's ``run_id`` (hex, 128 bit): its first 32 bits as an
    unsigned integer (what ``layout.data_offset``, a uint32, carries), never :data:`NO_TOKEN`.

    >>> run_token('0000000a' + '0' * 24), run_token('0' * 32)
    (10, 1)
    """
    try:
        token = int(str(run_id)[:8], 16)
    except ValueError:
        raise ValueError(f'run_id {run_id!r} is not hexadecimal') from None
    return token or 1


class WallClockSample:
    """realtime: the highest sample the plant can have published by now, from the receiver's
    own clock.

    The plant publishes sample k at or after t0 + k T (its due time), so each accepted sample
    received at ``now`` bounds the plant's t0 from above: t0 <= now - k T. The smallest such
    bound (``t0_s``) is late by the smallest delivery latency seen; :meth:`latest` is
    floor((now - t0_s) / T) plus the slack. Host-independent: only the receiver's clock and k
    are used. Before any sample: the loose bound of the run status (:meth:`observe_status`),
    else unbounded (None).

    Re-anchoring (:meth:`bound`): had every early sample been delivered late (a receiver busy
    for its whole first second), the estimate would be late and the window too tight, and
    rejected samples could never correct it. So a sample above :meth:`latest` but within the
    loose status bound that directly follows another such sample (higher index, within
    :data:`REANCHOR_WITHIN_S`) is accepted and moves the estimate: the first of the two was
    rejected, one stray message alone never moves the window.
    """

    def __init__(self, period_s: float) -> None:
        self.T = period_s
        self.t0_s: Optional[float] = None
        self.accepted = 0
        self.reanchored = 0
        self.status: Optional[Tuple[int, float]] = None  # (sample, arrival time)
        self._above: Optional[Tuple[int, float]] = None  # the last sample rejected above

    def observe(self, k: int, now: float) -> None:
        """An accepted sample k received at ``now`` (s, the receiver's monotonic clock)."""
        bound = now - k * self.T
        if self.t0_s is None or bound < self.t0_s:
            self.t0_s = bound
        self.accepted += 1

    def observe_status(self, sample: int, now: float) -> None:
        """The graph's run status said ``sample`` at ``now``."""
        self.status = (int(sample), now)

    def loose(self, now: float) -> Optional[int]:
        """The run status's bound (None without a status)."""
        if self.status is None:
            return None
        sample, at = self.status
        return sample + math.floor((now - at + STATUS_SLACK_S) / self.T)

    def latest(self, now: float) -> Optional[int]:
        """The highest acceptable sample index at ``now`` (None: no bound yet)."""
        if self.t0_s is None:
            return self.loose(now)
        slack = SETTLING_SLACK_S if self.accepted < SETTLING_SAMPLES else REALTIME_SLACK_S
        return math.floor((now - self.t0_s + slack) / self.T)

    def bound(self, k: int, now: float) -> Optional[int]:
        """The upper end of the window for sample k arriving at ``now``: :meth:`latest`, or k
        itself when k re-anchors the estimate (see the class docstring)."""
        hi = self.latest(now)
        if hi is None or k <= hi:
            self._above = None
            return hi
        loose = self.loose(now)
        above, self._above = self._above, None
        if loose is None or k > loose:
            return hi
        if above is not None and above[0] < k and now - above[1] <= REANCHOR_WITHIN_S:
            self.reanchored += 1
            return k
        self._above = (k, now)
        return hi


class SampleLedger:
    """The values of the last :data:`LEDGER_CAPACITY` accepted samples of one topic."""

    def __init__(self, name: str, capacity: int = LEDGER_CAPACITY) -> None:
        self.name = name
        self.capacity = capacity
        self._slots: List[Optional[Tuple[int, tuple]]] = [None] * capacity
        self.newest = -1

    def accept(self, k: int, values: Sequence[float]) -> None:
        self._slots[k % self.capacity] = (k, tuple(values))
        self.newest = max(self.newest, k)

    def copy_of(self, k: int) -> Optional[tuple]:
        slot = self._slots[k % self.capacity]
        return slot[1] if slot is not None and slot[0] == k else None

    def check_new(self, k: int, values: Sequence[float]) -> None:
        """Raise 'duplicate'/'conflict' if sample k was accepted already."""
        prior = self.copy_of(k)
        if prior is None:
            return
        if prior == tuple(values):
            raise InvalidRecord('duplicate', f'{self.name}: a second, identical copy of sample '
                                             f'{k}')
        raise InvalidRecord('conflict', f'{self.name}: a second copy of sample {k} with other '
                                        'values (two sources for one sample); the first was used')


def window(ledger: SampleLedger, k: int, values: Sequence[float], lo: int,
           hi: Optional[int]) -> None:
    """The input rule: k not accepted before (:meth:`SampleLedger.check_new`) and
    lo <= k <= hi (``hi`` None: no upper bound); raises :class:`InvalidRecord` otherwise
    (``stale`` below lo when its copy is no longer remembered, ``window`` above hi)."""
    ledger.check_new(k, values)
    if k < lo:
        raise InvalidRecord('stale', f'{ledger.name}: sample {k} after {lo - 1}')
    if hi is not None and k > hi:
        raise InvalidRecord('window', f'{ledger.name}: sample {k} is ahead of the sample '
                                      f'window [{lo}, {hi}] of this node')


RUN_SILENT_S = 3.0
"""A follower takes a new run id only after the run it follows - once seen ``running`` - sent no
status for this long (the plant publishes one every second): a plant restarted by hand."""


class RunAnnouncements:
    """Which run a follower follows, from the run statuses it receives (issue 14 case 3, issue 27
    case 7): the controller, the detector and the launcher's watcher use this one rule.

    A message does not say who sent it, so a latched status of a leftover tool (a ``waiting`` of
    a run that never exists) reaches a follower before the graph's plant says anything. Hence:

    * a run is *announced* by its ``waiting`` and *started* by its ``running``; the first run
      announced is followed, but only **tentatively** until it is seen running: the
      ``waiting``/``running`` of another run replaces it (the replaced one is returned, to be
      counted as a stray - a run announced that never ran);
    * once the followed run was seen running, another run's status is a stray, unless the
      followed one has been silent for :data:`RUN_SILENT_S` and the other is ``running`` (a
      plant restarted by hand);
    * a run that ``vouched(run_id)`` - the graph's ``/plant`` announces it by name
      (:data:`hydro_ftc.core.topics.RUN_ID_TOPIC_PREFIX`) - replaces a followed run that is not
      vouched for, started or not (a bag of an old run played back into the domain), and a
      vouched run is replaced only by another vouched one's ``running`` once it has been silent
      (a /plant restarted by hand);
    * ``done``/``aborted`` count only with the followed run's id; a status without a run id is
      a stray, except a ``waiting``/``done``/``aborted`` before any run is known while
      ``anonymous_ok()`` (the graph's plant is the only publisher): ignored.

    A node acts only on a vouched run (:attr:`vouched`; a follower ``LoopNode`` of
    ``hydro_ftc/ros/loop_node.py`` holds its inputs until then), so a replayed run it
    followed first leaves nothing behind.

    :meth:`judge` returns ``(action, replaced)``: action ``'adopt'`` (follow :attr:`run_id`
    from now on - a new run), ``'same'`` (a status of the followed run) or ``'ignore'``;
    ``replaced`` the run id left for a new one before it ran (else None). Strays raise
    :class:`InvalidRecord` (kind ``stray``).
    """

    def __init__(self, silent_s: float = RUN_SILENT_S) -> None:
        self.silent_s = silent_s
        self.run_id: Optional[str] = None
        self.started = False   # the followed run was seen running
        self.seen: Optional[float] = None  # time of the followed run's last status
        self.vouched = False   # the graph's plant announces the followed run by name

    def judge(self, state: str, run_id: object, now: float,
              anonymous_ok: Callable[[], bool] = lambda: False,
              vouched: Callable[[str], bool] = lambda run_id: False
              ) -> Tuple[str, Optional[str]]:
        if not isinstance(run_id, str) or not run_id:
            if self.run_id is None and state != 'running' and anonymous_ok():
                return 'ignore', None
            raise InvalidRecord('stray', f'run status {state!r} without a run id')
        if run_id == self.run_id:
            self.seen = now
            self.started = self.started or state == 'running'
            self.vouched = self.vouched or vouched(run_id)  # (discovery of the name may lag)
            return 'same', None
        why = f'run status {state!r} of run {run_id[:8]} while following run ' \
              f'{str(self.run_id)[:8]}'
        if state not in ('waiting', 'running'):
            raise InvalidRecord('stray', why)
        silent = self.seen is None or now - self.seen > self.silent_s
        by_plant = vouched(run_id)
        if self.vouched:  # the graph's plant's run: only a /plant restarted by hand replaces it
            if by_plant and state == 'waiting':
                return 'ignore', None
            if not (by_plant and state == 'running' and silent):
                raise InvalidRecord('stray', why + ', the run of the graph\'s plant')
            replaced = None
        elif by_plant:
            replaced = self.run_id
        else:
            if self.run_id is not None and self.started and not (state == 'running' and silent):
                raise InvalidRecord('stray', why)
            replaced = self.run_id if not self.started else None
        self.vouched = by_plant
        self.run_id, self.seen, self.started = run_id, now, state == 'running'
        return 'adopt', replaced


def choose_run(statuses: Sequence[Tuple[str, object]]) -> Tuple[Optional[str], Dict[str, int]]:
    """The run a recording is of, from its recorded run statuses ``[(state, run_id), ...]``:
    ``(run id, {run id: statuses})``. The graph's plant announces its run once a second while it
    runs, so the run with the most ``running``/``done``/``aborted`` statuses is chosen (a latched
    forgery or an announcement that never ran has none); ties go to the first seen. None without
    any run id. The caller says so whenever more than one run id is there.

    >>> choose_run([('waiting', 'dead'), ('waiting', 'a1'), ('running', 'a1')])
    ('a1', {'dead': 1, 'a1': 2})
    """
    counts: Dict[str, int] = {}
    started: Dict[str, int] = {}
    for state, run_id in statuses:
        if isinstance(run_id, str) and run_id:
            counts[run_id] = counts.get(run_id, 0) + 1
            started[run_id] = started.get(run_id, 0) + (state != 'waiting')
    if not counts:
        return None, counts
    return max(counts, key=lambda r: started[r]), counts


def traffic_report(plant_summary: Optional[dict],
                   node_summaries: Dict[str, Optional[dict]]) -> dict:
    """The run's inputs: ``{'contaminated': bool, 'rejected_inputs': {node: {'topic kind':
    n}}, 'stray_publishers': {node: {topic: [names]}}, 'text': str}``.

    Contaminated: any node rejected any input or saw a publisher on one of its input topics
    that is not the graph's (names from the ROS graph, ``hydro_ftc/ros/traffic_watch.py``).
    """
    summaries = dict(node_summaries or {})
    summaries['plant'] = plant_summary
    rejected, strays = {}, {}
    for node, summary in sorted(summaries.items()):
        if not isinstance(summary, dict):
            continue
        r = {k: int(v) for k, v in (summary.get('rejected_inputs') or {}).items() if v}
        s = {t: list(n) for t, n in (summary.get('stray_publishers') or {}).items() if n}
        if r:
            rejected[node] = r
        if s:
            strays[node] = s
    parts = []
    for node, r in rejected.items():
        parts.append(f'{node} rejected ' + ', '.join(f'{k}={n}' for k, n in sorted(r.items())))
    names = sorted({f'{t}: {n}' for s in strays.values() for t, ns in s.items() for n in ns})
    if names:
        parts.append('publishers not of this graph: ' + '; '.join(names))
    return {'contaminated': bool(rejected or strays), 'rejected_inputs': rejected,
            'stray_publishers': strays, 'text': '; '.join(parts)}


class OwnCopies:
    """Which direct messages of a logged topic whose messages carry no run token
    (``/hydro/residual``, recorded from the detector status log) are the graph's own, already
    written from the log: a direct message equal (bytes) to a value of the last two log
    messages not matched yet is one; a direct message still unmatched after two log messages
    is another publisher's (:meth:`on_log` returns it, to be written). An equal value from
    another publisher is not told apart: one copy per logged value is taken as the graph's.
    Every lookup is a dict one (a log message of n values against h held: O(n), not O(n h))."""

    def __init__(self) -> None:
        self.logged: List[Counter] = [Counter(), Counter()]  # this / the last log message
        # held direct messages, since / before the last log: bytes -> [(arrival, log time)]
        self.direct: List[Dict[bytes, Deque[Tuple[int, int]]]] = [{}, {}]
        self._arrivals = 0

    def on_direct(self, data: bytes, t_ns: int) -> None:
        """A direct message: consumed by a logged copy, else held."""
        for logged in self.logged:
            if logged[data] > 0:
                logged[data] -= 1
                return
        self.direct[0].setdefault(data, deque()).append((self._arrivals, t_ns))
        self._arrivals += 1

    def on_log(self, payloads: Sequence[bytes]) -> List[Tuple[bytes, int]]:
        """The values of one log message; returns the held messages now known to be foreign
        (in arrival order)."""
        new: Counter = Counter()
        older, newer = self.direct[1], self.direct[0]
        for data in payloads:
            for held in (older, newer):
                copies = held.get(data)
                if copies:
                    copies.popleft()
                    if not copies:
                        del held[data]
                    break
            else:
                new[data] += 1
        foreign = _in_arrival_order(older)
        self.direct = [{}, newer]
        self.logged = [new, self.logged[0]]
        return foreign

    def close(self) -> List[Tuple[bytes, int]]:
        """Every held message (the log has ended): foreign, in arrival order."""
        out = _in_arrival_order(self.direct[1]) + _in_arrival_order(self.direct[0])
        self.direct = [{}, {}]
        return out


def _in_arrival_order(held: Dict[bytes, Deque[Tuple[int, int]]]) -> List[Tuple[bytes, int]]:
    return [(data, t) for _, data, t in sorted((n, data, t) for data, copies in held.items()
                                                for n, t in copies)]
