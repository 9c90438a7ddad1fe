"""Helpers shared by the plant, controller and detector nodes (start-up, wiring); the process
that hosts them is :mod:`hydro_ftc.ros.host`.

* :func:`missing_subscribers` / :func:`missing_publishers` - the start-up handshake: a node
  only starts its part of the run once every node that must hear it is subscribed (by node
  name, not by count, so a monitor started early cannot stand in for the detector) *and* the
  DDS writer has matched that many readers.
"""
from __future__ import annotations

import json
import os
import time
from typing import Any, Callable, Collection, Mapping, Sequence

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.task import Future
from std_msgs.msg import String

from ..bag.cdr import ForeignRunToken
from ..core import topics
from ..core.engine import InvalidRecord
from ..core.traffic import HELD_MAX, MAX_MESSAGE_BYTES, RunAnnouncements, \
    WallClockSample, run_token
from . import qos
from .diagnostics import Status, Updater
from .messages import parse_run_status


def steady_clock() -> Clock:
    """A monotonic clock for wall-time timers (independent of use_sim_time)."""
    return Clock(clock_type=ClockType.STEADY_TIME)


ACK_WAIT_S = 2.0
"""The longest a node waits, in all, for its last samples to be acknowledged before it exits
(s). The supervisor's early-exit grace (``app.supervisor.EARLY_EXIT_GRACE_S``, 3 s) must
outlast the plant's wait: a controller that ended on the plant's 'done' is not "exited before
the end" while the plant still waits."""


def wait_all_acked(publishers: Sequence[Any], total_s: float = ACK_WAIT_S) -> bool:
    """``wait_for_all_acked`` on each of ``publishers`` within one deadline of ``total_s``
    (each publisher gets what is left, not ``total_s`` of its own: 2 s apiece made a plant with
    one unanswering reader wait 8 s for its four writers). True if every one was acknowledged."""
    deadline = time.monotonic() + total_s
    acked = True
    for pub in publishers:
        left = max(1e-3, deadline - time.monotonic())  # past the deadline: a 1 ms check
        acked = bool(pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))) and acked
    return acked


def missing_subscribers(node: Any, publisher: Any, topic: str, required: Collection[str]
                        ) -> list[str]:
    """Names in ``required`` not yet subscribed to ``topic`` (or ['<matching>']):
    :func:`missing_observers` of one output."""
    return missing_observers(node, [(publisher, topic)], required)


def missing_observers(node: Any, outputs: Sequence[tuple[Any, str]],
                      required: Collection[str]) -> list[str]:
    """Names in ``required`` subscribed to none of ``outputs`` (``[(publisher, topic), ...]``,
    e.g. a record topic and its lockstep log copy, :data:`hydro_ftc.core.topics.LOG_TOPICS`:
    an observer may take either), or ['<matching>'] while fewer DDS matches than names."""
    names: set[str] = set()
    for _, topic in outputs:
        names |= {i.node_name for i in node.get_subscriptions_info_by_topic(topic)}
    either = ' or '.join(topic for _, topic in outputs)
    missing = [f'{n} on {either}' for n in required if n not in names]
    if not missing and sum(p.get_subscription_count() for p, _ in outputs) < len(required):
        missing = [f'DDS match on {either}']
    return missing


def missing_publishers(node: Any, subscription: Any, topic: str, required: Collection[str]
                       ) -> list[str]:
    """Names in ``required`` not yet publishing ``topic`` (or ['<matching>'])."""
    names = {i.node_name for i in node.get_publishers_info_by_topic(topic)}
    missing = [f'{n} publishing {topic}' for n in required if n not in names]
    if not missing and subscription.get_publisher_count() < len(required):
        missing = [f'DDS match on {topic}']
    return missing


def announced_by_plant(node: Any, run_id: str) -> bool:
    """Whether the graph's ``/plant`` announces run ``run_id`` by name: it has a publisher on
    :data:`hydro_ftc.core.topics.RUN_ID_TOPIC_PREFIX` + ``run_id`` (the ROS graph names the
    node of every endpoint; a message names nobody)."""
    if not (0 < len(run_id) <= 64 and all(c in '0123456789abcdef' for c in run_id)):
        return False
    try:
        infos = node.get_publishers_info_by_topic(topics.RUN_ID_TOPIC_PREFIX + run_id)
    except Exception:  # noqa: BLE001 - an unusable name vouches for nothing
        return False
    return any(i.node_name == 'plant' for i in infos)


class InputGuard:
    """The node boundary: every subscription (and timer) callback runs through :meth:`wrap`.

    A rejected input (:class:`hydro_ftc.core.engine.InvalidRecord`, a message of another run -
    :class:`hydro_ftc.bag.cdr.ForeignRunToken`, kind ``foreign`` -, a layout or decoding error - any
    ``ValueError``, an ``oversize`` raw message) is counted by ``(topic, kind)`` and logged once
    per kind; any other
    exception in a handler is caught, counted as ``exception`` and logged once with its
    traceback: no message can end the node. After shutdown (Ctrl-C) errors from publishing on a
    dead context are ignored. ``counts`` feeds /diagnostics and the end-of-run summary.
    """

    def __init__(self, node: Any) -> None:
        self.node = node
        self.counts: dict[tuple[str, str], int] = {}
        self._logged: set = set()
        self.closed = False  # set by the host once it stops the node: every callback dropped
        # called with the topic after each reject (TrafficWatch.poll_topic)
        self.on_reject: Callable[[str], None] | None = None

    def total(self) -> int:
        return sum(self.counts.values())

    def reject(self, topic: str, kind: str, text: str) -> None:
        key = (topic, kind)
        self.counts[key] = self.counts.get(key, 0) + 1
        if key not in self._logged:
            self._logged.add(key)
            self.node.get_logger().warning(
                f'rejected input on {topic} ({kind}): {text} (further {kind} rejects on this '
                'topic are counted, not logged)')
        if self.on_reject is not None:
            self.on_reject(topic)

    def wrap(self, topic: str, handler: Callable, max_bytes: int | None = None) -> Callable:
        """``handler`` guarded (see the class docstring). ``max_bytes``: a serialized (raw)
        message longer than this is rejected as ``oversize`` before anything decodes it."""
        import traceback

        def guarded(*args):
            if self.closed:  # stopped by its host (e.g. composed: the others still spin)
                return None
            try:
                if max_bytes is not None and len(args[0]) > max_bytes:
                    raise InvalidRecord('oversize', f'{len(args[0])} bytes (at most '
                                                    f'{max_bytes} expected)')
                return handler(*args)
            except InvalidRecord as exc:
                self.reject(topic, exc.kind, str(exc))
            except ForeignRunToken as exc:
                self.reject(topic, 'foreign', str(exc))
            except ValueError as exc:
                self.reject(topic, 'layout', f'{type(exc).__name__}: {exc}')
            except Exception as exc:  # noqa: BLE001 - the boundary: nothing may end the node
                if not rclpy.ok():
                    return None  # shutting down: publishers' context is gone
                key = (topic, 'exception')
                first = key not in self._logged
                self.reject(topic, 'exception', f'{type(exc).__name__}: {exc}')
                if first:
                    self.node.get_logger().error(traceback.format_exc())
            return None
        return guarded

    def as_text(self) -> str:
        """``topic kind=count, ...`` of the rejects so far ('' if none)."""
        return ', '.join(f'{t} {k}={n}' for (t, k), n in sorted(self.counts.items()))


def duplicate_nodes(node: Any) -> int:
    """Other nodes with this node's name on the domain (two graphs on one ROS_DOMAIN_ID)."""
    me = node.get_name()
    ns = node.get_namespace()
    same = [n for n, s in node.get_node_names_and_namespaces() if n == me and s == ns]
    return max(0, len(same) - 1)


UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'  # rmw's name for an endpoint whose node is not known yet


class TrafficWatch:
    """Who publishes on a node's input topics: any publisher whose node name is not one of the
    graph's for that topic (``expected``: {topic: {node names}}) is a stray, reported by name.

    The names come from the ROS graph (``get_publishers_info_by_topic``: node name and GID per
    writer; ~0.14 ms a query here): polled every ``period_s`` on the steady clock and, at most
    every 0.2 s per topic, right after an input on that topic was rejected (the writer of a
    delivered message has been discovered by then, so a one-shot publisher is caught too).
    An endpoint whose node name is not known yet is skipped (the next poll names it).
    ``strays``: {topic: set of '/ns/name'} ever seen.
    """

    RECHECK_S = 0.2

    def __init__(self, node: Any, expected: Mapping[str, Collection[str]], period_s: float = 1.0,
                 wrap: Callable | None = None) -> None:
        self.node = node
        self.expected = {t: set(names) for t, names in expected.items()}
        self.strays = {}
        self._last_poll = {}
        callback = self.poll if wrap is None else wrap('traffic', self.poll)
        self.timer = node.create_timer(period_s, callback, clock=steady_clock())

    def poll_topic(self, topic: str) -> None:
        names = self.expected.get(topic)
        if names is None:
            return
        now = time.monotonic()
        if now - self._last_poll.get(topic, -1e9) < self.RECHECK_S:
            return
        self._last_poll[topic] = now
        for info in self.node.get_publishers_info_by_topic(topic):
            if info.node_name in names or info.node_name == UNKNOWN_NODE:
                continue
            name = (info.node_namespace.rstrip('/') + '/' + info.node_name)
            known = self.strays.setdefault(topic, set())
            if name not in known:
                known.add(name)
                if (topic not in topics.PER_SAMPLE_TOPICS
                        or qos.offers_graph_lease(info.qos_profile)):
                    reach = 'its messages are not trusted'
                else:
                    reach = ('its QoS offers no finite liveliness lease, so DDS never matches it '
                             'with this graph (hydro_ftc.ros.qos) and none of its messages '
                             'reaches this node')
                self.node.get_logger().warning(
                    f'{name} publishes {topic}, which only {"/".join(sorted(names))} of this '
                    f'graph should: {reach}; the run is reported as contaminated')

    def poll(self) -> None:
        for topic in self.expected:
            self.poll_topic(topic)

    def only_expected(self, topic: str) -> bool:
        """True if every publisher of ``topic`` visible now is one of the graph's."""
        names = self.expected.get(topic, set())
        return all(i.node_name in names for i in self.node.get_publishers_info_by_topic(topic))

    def as_dict(self) -> dict[str, list[str]]:
        return {t: sorted(n) for t, n in sorted(self.strays.items()) if n}

    def as_text(self) -> str:
        return '; '.join(f'{t}: {", ".join(n)}' for t, n in self.as_dict().items())


SETTLE_S = 0.2
"""How long the handshake must stay complete before a node connects (see StartupWait)."""
DUPLICATE_WINDOW_S = 3.0
"""A node looks for another node of its name during its first seconds only: the newcomer
refuses, the graph already running is left alone (two nodes started within this window of
each other both refuse)."""


class StartupWait:
    """The start-up handshake loop: poll ``missing()`` (a list of what is not yet matched)
    every 20 ms on the steady clock; when it is empty call ``on_connected()``. Waiting is
    logged every 5 s; after ``timeout_s`` it logs what is missing and calls ``on_timeout()``.

    Duplicate check: while another node of this name is on the domain during the first
    :data:`DUPLICATE_WINDOW_S`, it refuses: ``on_refused()`` (default ``on_timeout``) - which
    must not publish anything, so the graph already running is not touched. ``on_unique()``
    is called once, when the window passed without a duplicate or just before
    ``on_connected()``: the place for a node's first publications. ``busy()`` (optional)
    returns why another graph is evidently running (the plant: commands arrive before its run
    started) or None: it refuses the same way, at any time before it connects. Once nothing is
    missing it waits :data:`SETTLE_S` more before connecting, still checking both (discovery
    of the other node's name can lag behind the endpoints that complete the handshake).
    """

    def __init__(self, node: Any, missing: Callable[[], list[str]],
                 on_connected: Callable[[], None], on_timeout: Callable[[], None],
                 timeout_s: float,
                 on_refused: Callable[[], None] | None = None,
                 on_unique: Callable[[], None] | None = None,
                 busy: Callable[[], str | None] | None = None) -> None:
        self.node, self.missing = node, missing
        self.on_connected, self.on_timeout = on_connected, on_timeout
        self.on_refused = on_refused or on_timeout
        self.on_unique = on_unique
        self.busy = busy
        self.complete_at = None  # monotonic time nothing was missing any more
        self.timeout_s = timeout_s
        self.t0 = time.monotonic()
        self.next_log_s = 5.0
        self.timer = node.create_timer(0.02, self._poll, clock=steady_clock())

    def _unique(self):
        if self.on_unique is not None:
            callback, self.on_unique = self.on_unique, None
            callback()

    def _refuse(self, why):
        self.timer.cancel()
        self.on_unique = None
        self.node.get_logger().error(
            f'{why} on ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID", "0")}: two graphs on one '
            'domain would mix their samples; refusing to start, publishing nothing (use '
            'another ROS_DOMAIN_ID, or stop the other graph)')
        self.on_refused()

    def _poll(self):
        now = time.monotonic()
        if now - self.t0 < DUPLICATE_WINDOW_S or self.complete_at is not None:
            if duplicate_nodes(self.node):
                self._refuse(f'another node named {self.node.get_fully_qualified_name()} is '
                             'already')
                return
        if now - self.t0 >= DUPLICATE_WINDOW_S:
            self._unique()
        busy = self.busy() if self.busy is not None else None
        if busy:
            self._refuse(busy)
            return
        missing = self.missing()
        if not missing:
            self.complete_at = self.complete_at or now
            if now - self.complete_at < SETTLE_S:
                return
            self.timer.cancel()
            self._unique()
            self.on_connected()
            return
        self.complete_at = None
        waited = time.monotonic() - self.t0
        if waited > self.next_log_s:
            self.next_log_s += 5.0
            self.node.get_logger().info('waiting for: ' + ', '.join(missing))
        if waited > self.timeout_s:
            self.timer.cancel()
            self.node.get_logger().error(f'graph not connected after {self.timeout_s:g} s; '
                                         'missing: ' + ', '.join(missing))
            self.on_timeout()


NODE_SUMMARY_TAG = 'HYDRO_FTC_NODE_SUMMARY '
"""Prefix of the one-line JSON summary a follower node prints at the end of a run (read into
run.json by ``hydro-ftc run``)."""


class RunFollower:
    """Mixin of the nodes that follow the plant's run (controller, detector).

    Phases, in order (a node's ``__init__`` calls them as its steps; ``ControllerNode``):

    1. configure - ``_configure(values)``: the scenario, the stage, ``self.T`` (the control
       period), ``self.mode``, ``self.observers``, ``self.run_config``;
    2. outputs - ``_create_outputs(values)``: publishers, then :meth:`_init_health` (needs
       the class attribute ``EXPECTED_PUBLISHERS``, {input topic: node names});
    3. inputs - ``_create_inputs()``: subscriptions other than the state's, buffers;
    4. await peers - :meth:`_follow_run`: the hook ``_missing()`` (what is not matched yet)
       until it is empty, then ``_connect()`` (the state subscription);
    5. follow the run - :meth:`_on_run_status` adopts the plant's run: ``_set_token(token)``;
    6. on input - the handlers given to :meth:`_sample_input`;
    7. drain and finish - at the run's end ``_caught_up(last_sample)`` (lockstep) or the grace,
       then ``_end_of_run()`` (the publishers to flush), the summary line with
       ``_health_values()``, ``stop`` completes. The host process (:mod:`hydro_ftc.ros.host`)
       does the rest.

    Run token (:mod:`hydro_ftc.core.traffic`): per-sample inputs are subscribed through
    :meth:`_sample_input`; until the run is known (its first ``waiting``/``running`` status)
    they are held, then judged with the run's token; ``_set_token(token)`` (node-specific)
    gives the token to the node's codecs, so its outputs carry it and its inputs must.

    Start-up (:class:`StartupWait`): once ``_missing()`` is empty ``_connect()`` creates the
    node's ``/hydro/state`` subscription; after ``startup_timeout_s`` ``stop`` completes with 1.
    End: on ``/hydro/run_status`` done/aborted the node finishes once ``_caught_up(last_sample)``
    holds (lockstep) or after a grace period (0.3 s realtime, 5 s lockstep): ``_end_of_run()``
    returns the publishers to flush; their samples are acknowledged before ``stop`` completes.
    """

    def _init_health(self, values):
        """Input guard and the node's health status on /diagnostics (``hydro_ftc/<name>/
        input``, wall-clock timer): OK, WARN while inputs are being rejected, STALE when no
        state arrived for ``stale_after_s`` during a run."""
        self.inputs = InputGuard(self)
        self.stale_after_s = values['stale_after_s']
        self.last_state_wall = None
        self._rejects_mark = 0
        self.health_updater = Updater(self, 1.0 / values['diagnostics_rate_hz'],
                                      wrap=self.inputs.wrap)
        self.health_updater.add(f'hydro_ftc/{self.get_name()}/input', self._diagnose_health)
        self.traffic = TrafficWatch(self, dict(self.EXPECTED_PUBLISHERS, **{
            topics.RUN_STATUS: {'plant'}}), wrap=self.inputs.wrap)
        self.inputs.on_reject = self.traffic.poll_topic
        self.wall = WallClockSample(self.T)  # realtime sample windows (core.traffic)
        self.run_token = None  # the token of the run followed (core.traffic.run_token)
        self._held = []  # (guarded handler, data) received before the run was known

    def _sample_input(self, topic, handler):
        """The raw-subscription callback of a per-sample input ``topic``: guarded
        (:class:`InputGuard`, oversize first), held while the run is not known yet."""
        guarded = self.inputs.wrap(topic, handler, MAX_MESSAGE_BYTES)
        held = self._held

        def on_message(data):
            if self.run_token is not None or len(data) > MAX_MESSAGE_BYTES:
                return guarded(data)
            if len(held) >= HELD_MAX:
                self.inputs.reject(topic, 'no_run', f'more than {HELD_MAX} inputs before the '
                                                    'run status')
                return None
            held.append((guarded, bytes(data)))
            return None
        return on_message

    def _adopt_run(self, run_id):
        """Follow run ``run_id`` from now on: its token for every codec, then the inputs held
        until now are judged with it."""
        self.run_id = run_id
        self.run_token = run_token(run_id)
        self._set_token(self.run_token)
        self.run_config.set_run(run_id)  # the node's parameters again, now with the run id
        held, self._held[:] = list(self._held), []
        for guarded, data in held:
            guarded(data)

    def _set_token(self, token):
        raise NotImplementedError
    def _state_seen(self):
        self.last_state_wall = time.monotonic()

    def health(self) -> tuple[Any, str]:
        """``(level, message)`` of the input health (diagnostic_msgs levels)."""
        now = time.monotonic()
        rejects = self.inputs.total()
        new_rejects = rejects - self._rejects_mark
        self._rejects_mark = rejects
        if self.last_state_wall is None:
            return Status.OK, 'waiting for the first state'
        silent = now - self.last_state_wall
        if self.end is None and silent > self.stale_after_s:
            return Status.STALE, f'no state for {silent:.2f} s'
        if new_rejects:
            return Status.WARN, (f'{new_rejects} inputs rejected in the last window: '
                                 f'{self.inputs.as_text()}')
        if self.traffic.strays:
            return Status.WARN, f'publishers not of this graph: {self.traffic.as_text()}'
        return Status.OK, 'inputs valid'

    def _diagnose_health(self, status):
        status.summary(*self.health())
        status.add('rejected_inputs', self.inputs.total())
        status.add('rejected_detail', self.inputs.as_text() or 'none')
        status.add('stray_publishers', self.traffic.as_text() or 'none')
        for key, value in self._health_values():
            status.add(key, value)

    def _health_values(self):
        return []

    def _follow_run(self, startup_timeout_s):
        self.stop = Future()
        self.steady = steady_clock()
        self.end = None  # (last_sample, monotonic time the end signal came)
        self.run_id = None  # the run followed (its plant's run_id), see _on_run_status
        self.runs = RunAnnouncements()
        self.create_subscription(String, topics.RUN_STATUS,
                                 self.inputs.wrap(topics.RUN_STATUS, self._on_run_status),
                                 qos.LATCHED)
        self._startup = StartupWait(self, self._missing, self._connect,
                                    lambda: self.stop.set_result(1), startup_timeout_s)
        self.create_timer(0.05, self.inputs.wrap('end', self._check_end), clock=self.steady)

    def _on_run_status(self, msg):
        """Only the graph's plant starts and ends the run (:class:`hydro_ftc.core.traffic.
        RunAnnouncements`): a run is adopted - its token given to the codecs, the held inputs
        judged - once the graph's ``/plant`` announces it by name (:func:`announced_by_plant`),
        and a run announced otherwise (a leftover tool's latched ``waiting``, a bag played back)
        is replaced and counted as a ``stray``; once followed, another run's status - or one
        without a run id (a plain node, an old bag) - is rejected as ``stray`` and never ends
        the run, unless the followed run was silent for
        :data:`~hydro_ftc.core.traffic.RUN_SILENT_S` (a plant restarted by hand)."""
        status = parse_run_status(msg)
        state = status.get('state')
        if state not in topics.RUN_STATES:
            raise InvalidRecord('layout', f'run status {str(msg.data)[:80]!r}')
        now = time.monotonic()
        action, replaced = self.runs.judge(
            state, status.get('run_id'), now,
            lambda: self.traffic.only_expected(topics.RUN_STATUS),
            lambda run_id: announced_by_plant(self, run_id))
        if action == 'ignore':
            return
        if replaced is not None:
            self.inputs.reject(topics.RUN_STATUS, 'stray',
                               f'run {replaced[:8]} was announced but never ran here; '
                               f'following run {self.runs.run_id[:8]} instead')
        if not self.runs.vouched:
            return  # not (yet) the run of the graph's /plant: inputs held, its end ends nothing
        if self.run_id != self.runs.run_id:
            self.end = None  # a new run (a plant started by hand)
            self._adopt_run(self.runs.run_id)
        sample = status.get('sample')
        if state == 'running' and isinstance(sample, (int, float)) and sample == sample:
            self.wall.observe_status(int(sample), now)
        if state in ('done', 'aborted') and self.end is None:
            last = status.get('last_sample', -1)
            last = int(last) if isinstance(last, (int, float)) and last == last else -1
            self.end = (last, now)

    def _check_end(self):
        if self.end is None or self.stop.done():
            return
        last, t_end = self.end
        grace = 0.3 if self.mode == 'realtime' else 5.0
        if self._caught_up(last) or time.monotonic() - t_end > grace:
            wait_all_acked(self._end_of_run())
            self.traffic.poll()
            summary = dict(self._health_values(), node=self.get_name(), rejected_inputs={
                f'{t} {k}': n for (t, k), n in self.inputs.counts.items()},
                stray_publishers=self.traffic.as_dict())
            print(NODE_SUMMARY_TAG + json.dumps(summary), flush=True)
            self.stop.set_result(0)
