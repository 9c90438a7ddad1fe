"""The one skeleton of the graph's loop nodes: :class:`LoopNode`. Plant, controller and detector
are declarations of it (their stage, inputs, outputs, one diagnostics task); the process that
hosts them is :mod:`hydro_ftc.ros.host`."""
from __future__ import annotations

import json
import secrets
import time
from typing import Any, Callable, ClassVar, Collection, Mapping, Sequence

from rclpy.node import Node
from rclpy.serialization import serialize_message
from rclpy.task import Future
from std_msgs.msg import Float64MultiArray, String

from ..core import topics
from ..core.node_params import ROS_NAMES, observer_names, scenario_of
from ..core.engine import InvalidRecord, validate
from ..core.intra_process import IntraProcessBus, LocalPublisher, LocalSubscription
from ..core.traffic import HELD_MAX, MAX_MESSAGE_BYTES, RunAnnouncements, SampleLedger, \
    WallClockSample, run_token, window
from . import qos
from .diagnostics import Status, Updater
from .input_gate import InputGuard
from .messages import BatchPacker, RawCodec
from .params import ParameterGuard, current_values, declare, overrides_for_node
from .peers import announced_by_plant, missing_observers, missing_publishers, steady_clock, \
    wait_all_acked
from .record_log import RecordLog, flush_batches
from .run_config import RunConfigPublisher
from .startup import StartupWait
from .traffic_watch import TrafficWatch

NODE_SUMMARY_TAG = 'HYDRO_FTC_NODE_SUMMARY '
"""Prefix of the one-line JSON summary a follower node prints at the end of a run (read into
run.json by ``hydro-ftc run``)."""
END_GRACE_S = {'realtime': 0.3, 'lockstep': 5.0}
"""How long a follower waits after the plant's done/aborted for the samples still due (s)."""


class IntraPublisher:
    """What :meth:`LoopNode.output` returns when its host has an intra-process bus
    (:mod:`hydro_ftc.core.intra_process`): ``publish`` delivers to the hosted nodes'
    subscriptions of the topic directly and to DDS only while another subscriber is matched;
    everything else is the rclpy publisher's (``pub``)."""

    def __init__(self, pub: Any, local: LocalPublisher) -> None:
        self.pub, self.local = pub, local
        self.destroyed = False

    def publish(self, msg: Any) -> None:
        if self.destroyed:
            self.pub.publish(msg)  # fails as the destroyed rclpy publisher does
        else:
            self.local.publish(msg, serialize_message)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.pub, name)


class LoopNode(Node):
    """A node of the closed loop, in phases. A subclass declares ``NAME`` (node and parameter
    block), ``LEADER`` (True: the plant, which announces the run; False: a follower of it) and
    ``EXPECTED_PUBLISHERS`` ({input topic: node names allowed to publish it},
    :class:`~hydro_ftc.ros.traffic_watch.TrafficWatch`), and fills in the hooks below.

    1. **configure** (``__init__``, the skeleton's): the parameters declared with their
       descriptors; ``scenario``, ``mode``, ``observers``, ``T`` (control period), ``batch``,
       ``inputs`` (:class:`~hydro_ftc.ros.input_gate.InputGuard`), ``traffic``, ``guard``
       (:class:`~hydro_ftc.ros.params.ParameterGuard`), ``run_config``, ``stop`` (a Future
       completed with the exit code); the leader draws ``run_id`` and ``run_token``. Then the
       hook **configure(values)** -> None: the stage, its outputs (:meth:`output`,
       :meth:`batch_output`, codecs by :meth:`codec`), its inputs (:meth:`sample_input`), its
       services and timers. Then, for a follower, the input health on /diagnostics
       (``hydro_ftc/<name>/input``).
    2. **await peers** (:class:`~hydro_ftc.ros.startup.StartupWait`): until every ``peers`` and
       observer of each :meth:`output` is subscribed and every ``publishers`` of each
       :meth:`sample_input` publishes. Hooks: **on_unique()** -> None (no other node of this
       name: the first publications; default nothing), **busy()** -> str | None (why another
       graph evidently runs; default None), **on_connected()** -> None (a follower by default
       subscribes ``/hydro/state`` with **on_state(data)**; the leader starts the run),
       **on_startup_timeout()** -> None (default: ``stop`` = 1; the leader aborts the run),
       **awaiting()** -> list[str] (what else the handshake waits for; default none).
    3. **follow the run** (follower): ``/hydro/run_status`` of the graph's ``/plant`` adopts its
       run: ``run_id``, ``run_token`` given to every :meth:`codec`, batch and log, the inputs
       held until then judged (:meth:`_on_run_status`). The leader's run is its own.
    4. **on input**: the handlers given to :meth:`sample_input`, each guarded (a rejected
       input raises :class:`~hydro_ftc.core.engine.InvalidRecord`, counted; nothing ends the
       node); a follower's **on_state(data)** takes its state from :meth:`accept_state`. Live
       parameters:
       **on_parameters(changed)** -> None (default nothing).
    5. **drain** (follower): after the plant's done/aborted, until **caught_up(last_sample)** ->
       bool (lockstep) or :data:`END_GRACE_S`.
    6. **finish**: a follower calls **end_of_run()** -> None (its log line), publishes its
       partial batches (:meth:`flush_batches`, also called by the host on a signal), waits for
       its outputs' acknowledgements, prints the :data:`NODE_SUMMARY_TAG` line with
       **health_values()** -> [(key, value)] and completes ``stop`` with 0; the leader ends
       the run itself. The host (:mod:`hydro_ftc.ros.host`) does the rest.
    """

    NAME: ClassVar[str]
    LEADER: ClassVar[bool] = False
    EXPECTED_PUBLISHERS: ClassVar[Mapping[str, Collection[str]]]

    def __init__(self, values: dict, intra: IntraProcessBus | None = None) -> None:
        super().__init__(ROS_NAMES.get(self.NAME, self.NAME),
                         parameter_overrides=overrides_for_node(values))
        declare(self, self.NAME, values)
        values = current_values(self, self.NAME)
        self._settings(values, intra)
        self.configure(values)
        self._watch_inputs(values)
        self._startup = StartupWait(
            self, self._missing, self.on_connected, self.on_startup_timeout,
            values['startup_timeout_s'], on_refused=lambda: self.stop.set_result(1),
            on_unique=self.on_unique, busy=self.busy)
        if not self.LEADER:
            self._follow_run()

    # --- 1. configure ---------------------------------------------------------------------
    def _settings(self, values: dict, intra: IntraProcessBus | None) -> None:
        self.intra = intra  # the host's bus (several loop nodes in one process), else None
        self._intra_pubs: list[LocalPublisher] = []
        self._intra_subs: list[LocalSubscription] = []
        self.scenario = scenario_of(values)
        self.mode = values['mode']
        self.observers = observer_names(values)
        self.T = self.scenario.sim.control_period_s
        self.batch = values['batch']
        self.stop = Future()
        self.steady = steady_clock()
        self.inputs = InputGuard(self)
        self.inputs.bus = self.intra
        expected = dict(self.EXPECTED_PUBLISHERS)
        if not self.LEADER:
            expected[topics.RUN_STATUS] = {'plant'}
        self.traffic = TrafficWatch(self, expected, wrap=self.inputs.wrap)
        self.inputs.on_reject = self.traffic.poll_topic
        self.guard = ParameterGuard(self, self.NAME, self.on_parameters)
        self.run_id: str | None = secrets.token_hex(16) if self.LEADER else None
        self.run_token: int | None = None
        if self.run_id is not None:  # the leader announces its run by name: an endpoint never
            # sent on, which the ROS graph lists as /plant's (peers.announced_by_plant)
            self.run_token = run_token(self.run_id)
            self.run_id_endpoint = self.create_publisher(
                String, topics.RUN_ID_TOPIC_PREFIX + self.run_id, qos.LATCHED)
        # the parameters, in any bag: first published once the node knows its run
        self.run_config = RunConfigPublisher(self, self.NAME, start=False, run_id=self.run_id)
        self.record_log: RecordLog | None = None
        self._tokened: list = []    # codecs, batches, the log: the run token goes to each
        self._batches: list = []    # (packer, publisher)
        self._outputs: list = []    # (publisher, topic, peers, observed, log alternatives)
        self._awaited_inputs: list = []  # (subscription, topic, publisher names)
        # a follower's run: its windows, the inputs held before it was known, its end
        self.wall = WallClockSample(self.T)  # realtime sample windows (core.traffic)
        self._held: list = []  # (guarded handler, data)
        self.end: tuple[int, float] | None = None  # (last_sample, monotonic time of the end)
        self.runs = RunAnnouncements()

    def configure(self, values: dict) -> None:
        raise NotImplementedError

    def output(self, topic: str, msg_type: Any = Float64MultiArray,
               profile: Any = qos.SAMPLE_PUB, peers: Sequence[str] = (), observed: bool = True,
               record: topics.RecordType | None = None, logged: bool = False) -> Any:
        """A publisher of ``topic``, acknowledged at the end of the run and awaited at start-up:
        subscribed by ``peers`` and (``observed``) by every observer. ``record``: in lockstep
        its rows also go, batched, on the record's log topic (``record_log``, created first
        so that a recorder discovering ``topic`` already sees it; an observer may take
        either). ``logged``: the values of ``topic`` travel in the record log made before
        (the detector's residual in its status rows), so an observer of the log counts too."""
        alternatives = []
        if logged and self.record_log is not None:
            alternatives = [(self.record_log.publisher, self.record_log.topic)]
        if record is not None and self.mode == 'lockstep':
            self.record_log = RecordLog(self, record, self.batch, self.run_token or 0)
            self._tokened.append(self.record_log)
            alternatives = [(self.record_log.publisher, self.record_log.topic)]
        pub = self.create_publisher(msg_type, topic, profile)
        self._outputs.append((pub, topic, tuple(peers), observed, alternatives))
        if self.intra is None or profile is not qos.SAMPLE_PUB:
            return pub  # latched topics always go to DDS (a late subscriber gets them)
        local = self.intra.publisher(topic, pub.get_subscription_count, pub.publish)
        self._intra_pubs.append(local)
        return IntraPublisher(pub, local)

    def destroy_publisher(self, publisher: Any) -> bool:
        """rclpy's, for an :class:`IntraPublisher` too (taken off the bus first)."""
        if isinstance(publisher, IntraPublisher):
            publisher.destroyed = True
            if self.intra is not None:
                self.intra.unpublish(publisher.local)
            publisher = publisher.pub
        return super().destroy_publisher(publisher)

    def batch_output(self, topic: str, fields: Sequence[str]) -> tuple[Any, BatchPacker]:
        """An observed :meth:`output` of batched rows and its packer (flushed at the end)."""
        pub = self.output(topic)
        packer = BatchPacker(fields, self.batch, self.run_token or 0)
        self._tokened.append(packer)
        self._batches.append((packer, pub))
        return pub, packer

    def codec(self, fields: Sequence[str]) -> RawCodec:
        """A hot-path codec (serialized bytes) carrying the run's token."""
        codec = RawCodec(fields, self.run_token)
        self._tokened.append(codec)
        return codec

    def sample_input(self, topic: str, handler: Callable[[bytes], None],
                     publishers: Sequence[str] = ()) -> Any:
        """The raw subscription of a per-sample input: ``handler`` guarded (oversize first)
        and, in a follower, held until the run is known; ``publishers`` awaited at start-up."""
        guarded = self.inputs.wrap(topic, handler, MAX_MESSAGE_BYTES)
        callback = guarded if self.LEADER else self._held_until_run(topic, guarded)
        if self.intra is not None:  # the hosted nodes' publications come by the bus; their
            local = self.intra.subscribe(topic, callback)  # DDS copies are dropped
            self._intra_subs.append(local)
            callback = local.from_dds
        sub = self.create_subscription(Float64MultiArray, topic, callback, qos.SAMPLE_SUB,
                                       raw=True)
        if publishers:
            self._awaited_inputs.append((sub, topic, tuple(publishers)))
        return sub

    def _watch_inputs(self, values: dict) -> None:
        if self.LEADER:
            return
        self.stale_after_s = values['stale_after_s']
        self.last_state_wall: float | None = None
        self.state_codec = self.codec(topics.STATE_FIELDS)
        self.state_ledger = SampleLedger(topics.STATE_RECORD.name)
        self._rejects_mark = 0
        self.health_updater = Updater(self, 1.0 / values['diagnostics_rate_hz'],
                                      wrap=self.inputs.wrap)
        self.health_updater.add(f'hydro_ftc/{self.get_name()}/input', self._diagnose_health)

    def on_parameters(self, changed: dict) -> None:
        """After an accepted set: the new values of the changed parameters."""

    # --- 2. await peers -------------------------------------------------------------------
    def _missing(self) -> list[str]:
        out = []
        for pub, topic, peers, observed, alternatives in self._outputs:
            if peers:
                out += missing_observers(self, [(pub, topic)], peers)
            if observed and self.observers:
                out += missing_observers(self, [(pub, topic)] + alternatives, self.observers)
        for sub, topic, names in self._awaited_inputs:
            out += missing_publishers(self, sub, topic, names)
        return out + self.awaiting()

    def awaiting(self) -> list[str]:
        return []

    def on_unique(self) -> None:
        """No other node of this name on the domain: the first publications."""

    def busy(self) -> str | None:
        return None

    def on_connected(self) -> None:
        self.sub_state = self.sample_input(topics.STATE, self.on_state)
        self.get_logger().info(f'{self.mode}: outputs matched; subscribed to {topics.STATE}')

    def on_state(self, data: bytes) -> None:
        raise NotImplementedError

    def on_startup_timeout(self) -> None:
        self.stop.set_result(1)

    # --- 3. follow the run ----------------------------------------------------------------
    def _follow_run(self) -> None:
        self.create_subscription(String, topics.RUN_STATUS,
                                 self.inputs.wrap(topics.RUN_STATUS, self._on_run_status),
                                 qos.LATCHED)
        self.create_timer(0.05, self.inputs.wrap('end', self._check_end), clock=self.steady)

    def _held_until_run(self, topic: str, guarded: Callable) -> Callable:
        held = self._held

        def on_message(data: bytes) -> None:
            if self.run_token is not None or len(data) > MAX_MESSAGE_BYTES:
                return guarded(data)
            if len(held) >= HELD_MAX:
                self.inputs.reject(topic, 'no_run', f'more than {HELD_MAX} inputs before the '
                                                    'run status')
                return None
            held.append((guarded, bytes(data)))
            return None
        return on_message

    def _adopt_run(self, run_id: str) -> None:
        """Follow run ``run_id`` from now on: its token for every codec, then the inputs held
        until now are judged with it."""
        self.run_id = run_id
        self.run_token = run_token(run_id)
        for each in self._tokened:
            each.set_token(self.run_token)
        self.run_config.set_run(run_id)  # the node's parameters again, now with the run id
        held, self._held[:] = list(self._held), []
        for guarded, data in held:
            guarded(data)

    def _on_run_status(self, msg: Any) -> None:
        """Only the graph's plant starts and ends the run (:class:`hydro_ftc.core.traffic.
        RunAnnouncements`): a run is adopted once the graph's ``/plant`` announces it by name
        (:func:`~hydro_ftc.ros.peers.announced_by_plant`), and a run announced otherwise (a
        leftover tool's latched ``waiting``, a bag played back) is replaced and counted as a
        ``stray``; once followed, another run's status - or one without a run id - is rejected
        as ``stray`` and never ends the run, unless the followed run was silent for
        :data:`~hydro_ftc.core.traffic.RUN_SILENT_S` (a plant restarted by hand)."""
        status = topics.parse_run_status(msg.data)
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
                               f'following run {str(self.runs.run_id)[:8]} instead')
        if not self.runs.vouched:
            return  # not (yet) the run of the graph's /plant: inputs held, its end ends nothing
        if self.run_id != self.runs.run_id:
            self.end = None  # a new run (a plant started by hand)
            self._adopt_run(str(self.runs.run_id))
        sample = status.get('sample')
        if state == 'running' and isinstance(sample, (int, float)) and sample == sample:
            self.wall.observe_status(int(sample), now)
        if state in ('done', 'aborted') and self.end is None:
            last = status.get('last_sample', -1)
            last = int(last) if isinstance(last, (int, float)) and last == last else -1
            self.end = (last, now)

    # --- 4. on input: the follower's state, its input health ------------------------------
    def accept_state(self, data: bytes, next_k: int) -> Any:
        """The state in ``data``: decoded, valid, the first copy of its sample and inside this
        node's window (:mod:`hydro_ftc.core.traffic`), which follows its progress - lockstep
        exactly ``next_k``, realtime from it up to the plant's clock as seen from here (a gap
        is the stage's "no decision"); else :class:`~hydro_ftc.core.engine.InvalidRecord`."""
        values = self.state_codec.decode(data)
        state = validate(topics.STATE_RECORD, values, self.T)
        k = int(state.sample)
        now = time.monotonic()
        hi = self.wall.bound(k, now) if self.mode == 'realtime' else next_k
        window(self.state_ledger, k, values, next_k, hi)
        self.state_ledger.accept(k, values)
        if self.mode == 'realtime':
            self.wall.observe(k, now)
        self.last_state_wall = now
        return state

    def health(self) -> tuple[Any, str]:
        """``(level, message)`` of the input health (diagnostic_msgs levels): OK, WARN while
        inputs are being rejected, STALE when no state came for ``stale_after_s`` in a run."""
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

    def _diagnose_health(self, status: Status) -> None:
        status.summary(*self.health())
        for key, value in self.input_values() + self.health_values():
            status.add(key, value)

    def input_values(self) -> list[tuple[str, Any]]:
        """The /diagnostics values of the node boundary: rejected inputs, strays."""
        return [('rejected_inputs', self.inputs.total()),
                ('rejected_detail', self.inputs.as_text() or 'none'),
                ('stray_publishers', self.traffic.as_text() or 'none')]

    def traffic_summary(self) -> dict[str, Any]:
        """The end-of-run summary's rejected inputs and strays (run.json) and, on a bus, the
        ``intra_process`` counters of this node's subscriptions and outputs by topic."""
        out: dict[str, Any] = {'rejected_inputs': self.inputs.as_dict(),
                               'stray_publishers': self.traffic.as_dict()}
        if self.intra is not None:
            intra: dict[str, dict[str, int]] = {}
            for each in self._intra_subs + self._intra_pubs:
                row = intra.setdefault(each.topic, {})
                for key, n in each.counts().items():
                    row[key] = row.get(key, 0) + n
            out['intra_process'] = intra
        return out

    def health_values(self) -> list[tuple[str, Any]]:
        return []

    # --- 5. drain, 6. finish --------------------------------------------------------------
    def caught_up(self, last_sample: int) -> bool:
        raise NotImplementedError

    def end_of_run(self) -> None:
        """The follower's end: its log line."""

    def flush_batches(self) -> list:
        """Publish the rows waiting in the batches (end of run, or a stop by a signal); the
        publishers used."""
        return flush_batches(self._batches, self.record_log)

    def await_acks(self, *extra: Any) -> None:
        """Wait (:func:`~hydro_ftc.ros.peers.wait_all_acked`) for every :meth:`output`, the
        lockstep log and ``extra`` publishers to be acknowledged."""
        logs = [self.record_log.publisher] if self.record_log is not None else []
        wait_all_acked([pub for pub, *_ in self._outputs] + logs + list(extra))

    def _check_end(self) -> None:
        if self.end is None or self.stop.done():
            return
        last, t_end = self.end
        if self.caught_up(last) or time.monotonic() - t_end > END_GRACE_S[self.mode]:
            self.end_of_run()
            self.flush_batches()
            self.await_acks()
            self.traffic.poll()
            summary = dict(self.health_values(), node=self.get_name(),
                           **self.traffic_summary())
            print(NODE_SUMMARY_TAG + json.dumps(summary), flush=True)
            self.stop.set_result(0)
