"""``recorder``: record topics into a rosbag2-compatible bag (metadata.yaml v9 + one MCAP).

Run: ``recorder --ros-args -p bag_path:=out/run1 [-p topics:='[/hydro/state]']
[--params-file config/recorder.yaml]`` (parameters in ``ros__parameters`` form under the node
name ``recorder``; see ``config/recorder.yaml``).

Subscriptions. Every topic (or the ones in ``topics``) is found by polling the graph every
``discovery_period_s`` (0.1 s); a topic is subscribed once it has a publisher, with
``raw=True`` so callbacks get the serialized CDR bytes and nothing is decoded. QoS: KEEP_LAST
``qos_depth`` (5000: at depth 1000 a 30 s lockstep run lost a block of 99 detector_status
samples; 5000 lost none), RELIABLE (BEST_EFFORT only if some publisher offers best effort,
since a reliable reader would not match it), TRANSIENT_LOCAL if every publisher offers it (so
latched samples such as ``/hydro/fault_flag`` are recorded) else VOLATILE, as rosbag2 adapts
its requests. The publishers' QoS profiles (``get_publishers_info_by_topic``) are stored as the
topic's ``offered_qos_profiles``.

Lockstep logs. A record's batched log (``/hydro/log/<record>``) is recorded as the record's
own 1-row messages, and ``/hydro/residual`` (a ``std_msgs/Float64`` per sample) as the
Float64 of the ``residual`` column of the detector status log, dated its t_k: the recorder
then gets no message per sample. Other publishers on a logged topic are recorded from the
topic itself: their messages of another run token, and on ``/hydro/residual`` (no token) the
messages that are not the detector's copies (:class:`hydro_ftc.core.traffic.OwnCopies`).

Timestamps. ``log_time`` is the receive time on the node's clock: ROS time, i.e. the simulated
``/clock`` time when ``use_sim_time`` is true (then a bag of a simulated run is in simulated
time throughout, as docs/notes.md §2 asks), else the system time. With ``sim_time_from_clock`` (what
``hydro-ftc run`` uses in lockstep) the log time is the simulated time the recorded data carry
instead (:mod:`hydro_ftc.bag.log_time`): a per-sample record's own ``t_s`` (state, command,
detector status), a ``/clock`` message's time, and for any other message the latest of those
recorded so far - without the second ``/clock`` subscription that rclpy's TimeSource would add
(one DDS delivery and callback less per clock tick), and exact per sample although the plant
publishes ``/clock`` only every ``batch`` samples.
``publish_time`` would be the DDS source timestamp, which rclpy hands only to callbacks taking
a second ``MessageInfo`` argument; with the EventsExecutor that every hydro_ftc node must use
(``hydro_ftc.ros.spin``),
such callbacks fail in this rclpy build (``SystemError: null argument to internal routine``,
checked with rclpy 7.1.6), and the source timestamp is wall-clock time anyway, which would mix
clocks in a simulated-time bag. So ``publish_time = log_time``. Per-sample messages carry their
own sample index and simulated time (``hydro_ftc.core.topics``) for exact timing analysis.

Disk I/O runs on :class:`hydro_ftc.bag.writer.BagWriter`'s background thread, so a callback
only enqueues bytes; the GIL switch interval is set to 1 ms so that the writer thread, while
building a chunk, hands the GIL to a waiting callback quickly (max callback 12 ms -> 3-5 ms in
benchmarks/bench_recorder.py on the 2-core machine). The rows of a lockstep log message go to
the writer as one item (:meth:`BagWriter.write_many`), and the writer thread gathers for
``writer_gather_s`` after writing, so that it wakes ~100 times per second, not once per message:
each wake-up is a GIL hand-over from the thread that runs the callbacks - in a composed graph
the loop's own thread.

Shutdown. SIGINT, SIGTERM and SIGHUP only set a flag (:func:`hydro_ftc.ros.spin.init`: rclpy's
own handlers are not installed, so no ``KeyboardInterrupt`` reaches a callback or pybind11
code); the spin loop ends within 0.1 s; ``main`` then closes the bag properly (summary,
footer, metadata.yaml), as
it does when rclpy is shut down otherwise. After SIGKILL every chunk finished so far is on
disk (chunks are closed at least every ``flush_interval_s``) and ``hydro-ftc bag repair DIR``
makes a bag of it.

Write errors. If the bag writer thread fails (ENOSPC or any other write error) the file is
cut back to its last complete chunk (:class:`hydro_ftc.bag.writer.BagWriter`), the recorder
logs ``FATAL`` (and publishes an ERROR status on ``/diagnostics``) naming the error and the
repair command, stops spinning within ``0.5`` s and exits with status
:data:`EXIT_WRITE_ERROR`, so that ``hydro-ftc run`` stops the graph. Messages received after
the failure are dropped (counted as ``dropped``).

Compression: ``zstd`` chunk compression by default (rosbag2's MCAP presets use zstd too);
``none`` and ``lz4`` on request (docs/notes.md §4, "Bag compression", has the figures).

Status: a ``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics`` every ``status_period_s``
(1 s, steady clock; :class:`hydro_ftc.ros.diagnostics.Updater`), status name
``recorder: bag``, with the message count per topic (key = topic name),
the writer's queue length (``queue``), chunks written (``chunks``), the longest callback
(``max_callback_s``) and the longest chunk write on the writer thread (``max_chunk_write_s``).
"""
from __future__ import annotations

import datetime
import os
import sys
import time
from typing import Any, Callable

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)
from rclpy.task import Future

from hydro_ftc.bag.qos import profile_from_qos
from hydro_ftc.bag.reader import message_class
from hydro_ftc.bag.writer import (COMPRESSIONS, DEFAULT_CHUNK_SIZE, DEFAULT_FLUSH_INTERVAL_S,
                                  BagWriteError, BagWriter)
from hydro_ftc.ros import qos as graph_qos
from hydro_ftc.ros.diagnostics import Status, Updater
from std_msgs.msg import Float64, Float64MultiArray

from hydro_ftc.bag.cdr import (FLOAT64, FLOAT64_MULTI_ARRAY, RawCodec,
                               decode_float64_multi_array, encode_float64_many, parse_layout)
from hydro_ftc.bag.log_time import log_times_ns, sim_time_reader
from hydro_ftc.core.topics import (DETECTOR_STATUS_RECORD, LOG_TOPIC_OF, LOG_TOPICS, RESIDUAL,
                                   RUN_ID_TOPIC_PREFIX, RecordType)
from hydro_ftc.core.traffic import OwnCopies

NODE_NAME = 'recorder'
DEFAULT_COMPRESSION = 'zstd'
EXIT_WRITE_ERROR = 3
"""Exit status of a recorder whose bag could not be written (e.g. disk full)."""
MIN_CHUNK_SIZE = 4 * 1024
MAX_CHUNK_SIZE = 64 * 1024 * 1024
DEFAULT_GATHER_S = 0.01
"""Default ``writer_gather_s`` (:class:`BagWriter` ``gather_s``): the writer thread wakes ~100
times per second instead of once per message (docs/notes.md §4, "Lockstep speed: the recorder
in the composed process")."""
SWITCH_INTERVAL_S = 0.001
"""GIL switch interval (s): the writer thread yields to a waiting callback within 1 ms."""


RESIDUAL_LOG = LOG_TOPIC_OF[DETECTOR_STATUS_RECORD.topic]
"""The log whose rows carry r (46): ``/hydro/residual`` is written from its ``residual``
column (:meth:`RecorderNode._subscribe_log`)."""
_RESIDUAL_COLUMN = DETECTOR_STATUS_RECORD.index('residual')
LOG_WAIT_S = 1.0
"""A record topic of a lockstep log (state, command, detector status; ``/hydro/residual``) seen
without its log is subscribed itself only once it has been listed this long (s) and its log
still is not (realtime has no log): discovery does not keep the order in which a node made
its endpoints (the log first, ``LoopNode.output``), and a record taken from the topic costs
the loop a delivery to this process per sample (seen in CI: test_end_to_end's run)."""


def default_bag_path(now: datetime.datetime | None = None) -> str:
    """``rosbag2_YYYY_MM_DD-HH_MM_SS`` in the working directory (``ros2 bag record`` style)."""
    now = now or datetime.datetime.now()
    return os.path.abspath(now.strftime('rosbag2_%Y_%m_%d-%H_%M_%S'))


def subscription_qos(publisher_profiles: list[QoSProfile], depth: int) -> QoSProfile:
    """QoS to request given the publishers' offered profiles (see the module docstring)."""
    reliability = ReliabilityPolicy.RELIABLE
    if any(p.reliability == ReliabilityPolicy.BEST_EFFORT for p in publisher_profiles):
        reliability = ReliabilityPolicy.BEST_EFFORT
    durability = DurabilityPolicy.VOLATILE
    if publisher_profiles and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                  for p in publisher_profiles):
        durability = DurabilityPolicy.TRANSIENT_LOCAL
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability)


class RecorderNode(Node):
    """The ``recorder`` node: subscribes raw, writes through a :class:`BagWriter`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        p = self._declare_parameters()
        self._depth = p['qos_depth']
        self._clock_from_topic = p['sim_time_from_clock']
        self._sim_ns = [0]  # latest recorded sim time (sim_time_from_clock); 0 before the first
        self._wanted = set(p['topics'] or [])
        self._excluded = {self.resolve_topic_name(t) for t in p['exclude_topics'] or []}
        self.fatal: BaseException | None = None
        """The bag writer's failure (an exception), set on the writer thread."""
        self.dropped = 0
        """Messages received after the writer failed (not recorded)."""
        self.malformed = 0
        """Log messages (lockstep batched copies) that were not of their record's layout."""
        self._direct: dict[str, Any] = {}
        """record topic -> its direct subscription beside the log (:meth:`_subscribe_direct`)."""
        self._log_token: dict[str, int] = {}
        """record topic -> the run token of its latest log message."""
        self._direct_checked: dict[str, tuple[int, int]] = {}
        """log topic -> the publisher counts (log, record topic) of its last direct check."""
        self._pending: dict[str, list] = {}
        """record topic -> direct messages (bytes, log time, token) waiting for the log's token."""
        self._residual_log = False
        """/hydro/residual is written from the detector status log (:data:`RESIDUAL_LOG`)."""
        self._residual_own: OwnCopies | None = None
        """With other publishers on /hydro/residual: the detector's copies among them."""
        self.stop_future = Future()
        self.bag = BagWriter(
            p['bag_path'] or default_bag_path(), compression=p['compression'],
            chunk_size=p['chunk_size_bytes'], flush_interval_s=p['flush_interval_s'],
            on_error=self._on_bag_error, gather_s=p['writer_gather_s'],
            custom_data={'recorder_node': self.get_fully_qualified_name(),
                         'use_sim_time': str(self.get_parameter('use_sim_time').value
                                             or p['sim_time_from_clock']).lower()})
        self.max_callback_s = 0.0
        """Longest time (s) a subscription callback took (timestamp + enqueue)."""
        try:
            self._recorded = {}
            self._skipped = set()
            self._seen_without_log: dict[str, float] = {}  # record topic -> first seen
            # Steady-clock timers: with use_sim_time, ROS-time timers would stop with /clock.
            self.diag = Updater(self, period_s=p['status_period_s'], hardware_id=self.bag.path)
            self.diag.add(f'{self.get_name()}: bag', self._diagnose)
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            self.create_timer(p['discovery_period_s'], self.discover, clock=steady)
            self.add_on_set_parameters_callback(self._reject_changes)
            self.get_logger().info(
                f'recording {"all topics" if not self._wanted else sorted(self._wanted)} to '
                f'{self.bag.path} (compression {self.bag.compression}, '
                f'chunk {self.bag.chunk_size} B)')
            self.discover()
        except BaseException:
            self.bag.close()
            raise

    def _declare_parameters(self) -> dict[str, Any]:
        """Declare every parameter; returns {name: value} (None for an unset array)."""
        values = {}

        def declare(name: str, default: Any, text: str, **extra: Any) -> None:
            descriptor = ParameterDescriptor(description=text, read_only=True, **extra)
            values[name] = self.declare_parameter(name, default, descriptor).value

        declare('bag_path', '', 'Bag directory to create (must not exist); empty: '
                'rosbag2_<date>-<time> in the working directory.')
        declare('topics', Parameter.Type.STRING_ARRAY, 'Topics to record; empty or unset: all '
                'topics (new ones are picked up while recording).')
        declare('exclude_topics', ['/rosout', '/parameter_events'],
                'Topics never recorded when recording all topics.')
        declare('compression', DEFAULT_COMPRESSION, 'MCAP chunk compression: zstd (default, '
                'as rosbag2\'s MCAP presets), lz4 or none.',
                additional_constraints='one of: none, zstd, lz4')
        declare('chunk_size_bytes', DEFAULT_CHUNK_SIZE, 'Uncompressed MCAP chunk size in bytes.',
                integer_range=[IntegerRange(from_value=MIN_CHUNK_SIZE,
                                            to_value=MAX_CHUNK_SIZE, step=0)])
        declare('flush_interval_s', DEFAULT_FLUSH_INTERVAL_S, 'Longest time in s a message '
                'waits in an open chunk (bounds what a SIGKILL loses).',
                floating_point_range=[FloatingPointRange(from_value=0.01, to_value=60.0,
                                                         step=0.0)])
        declare('writer_gather_s', DEFAULT_GATHER_S, 'After writing, the bag writer thread '
                'waits this long (s) for more messages before it waits for the next one: a '
                'stream wakes it once per period instead of once per message.',
                floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1.0,
                                                         step=0.0)])
        declare('qos_depth', 5000, 'KEEP_LAST depth of every recorder subscription.',
                integer_range=[IntegerRange(from_value=1, to_value=100000, step=0)])
        declare('discovery_period_s', 0.1, 'Period in s of the poll for new topics.',
                floating_point_range=[FloatingPointRange(from_value=0.01, to_value=10.0,
                                                         step=0.0)])
        declare('sim_time_from_clock', False, 'Log times = the simulated time the recorded '
                'data carry (a record its own t_s, /clock its time, else the latest so far); '
                'needs /clock or the per-sample topics among the recorded topics.')
        declare('status_period_s', 1.0, 'Period in s of the status on /diagnostics.',
                floating_point_range=[FloatingPointRange(from_value=0.1, to_value=60.0,
                                                         step=0.0)])
        if values['compression'] not in COMPRESSIONS:
            raise ValueError(f'compression must be one of {sorted(COMPRESSIONS)}, '
                             f'not {values["compression"]!r}')
        return values

    @staticmethod
    def _reject_changes(params: list[Parameter]) -> SetParametersResult:
        return SetParametersResult(successful=False,
                                   reason='recorder parameters are fixed at start-up')

    def discover(self) -> None:
        """Subscribe to every wanted topic that has a publisher and is not yet recorded.

        A lockstep log topic (:data:`~hydro_ftc.core.topics.LOG_TOPICS`) is recorded as its
        record's own topic (:meth:`_subscribe_log`), and then that topic is not subscribed
        itself; a record topic subscribed directly first (its log appeared later) keeps that.
        """
        listed = dict(self.get_topic_names_and_types())
        # log topics first: a record topic whose log is there is recorded through the log
        for name in sorted(listed, key=lambda n: n not in LOG_TOPICS):
            record = LOG_TOPICS.get(name)
            target = record.topic if record is not None else name
            if name in self._recorded or name in self._skipped:
                continue
            if not self._wants(target):
                continue  # (the plant's run-id endpoint carries no message)
            publishers = self.get_publishers_info_by_topic(name)
            if not publishers:
                continue
            if record is not None:
                if target in self._recorded:  # recorded directly: never twice
                    self._skipped.add(name)
                else:
                    self._subscribe_log(name, record, publishers)
                continue
            if self._log_may_come(name, listed):
                continue
            self._subscribe(name, listed[name], publishers)
        logged: list[tuple[str, str, RecordType | None]] = [
            (name, record.topic, record) for name, record in LOG_TOPICS.items()]
        if self._residual_log:
            logged.append((RESIDUAL_LOG, RESIDUAL, None))
        for name, topic, rec in logged:
            if name in self._recorded and topic not in self._direct:
                # the full query (~0.4 ms each, every discovery_period_s, on the loop's thread
                # when composed) only when a publisher count changed (~20 us)
                counts = (self.count_publishers(name), self.count_publishers(topic))
                if self._direct_checked.get(topic) == counts:
                    continue
                self._direct_checked[topic] = counts
                owners = {i.node_name for i in self.get_publishers_info_by_topic(name)}
                others = sorted({i.node_name for i in
                                 self.get_publishers_info_by_topic(topic)} - owners)
                if owners and others:
                    self._subscribe_direct(topic, rec, others)

    def _log_may_come(self, topic: str, listed: dict) -> bool:
        """``topic`` is a log's record topic whose log is not listed yet, first seen less than
        :data:`LOG_WAIT_S` ago: wait for the log rather than subscribe the topic itself."""
        log = RESIDUAL_LOG if topic == RESIDUAL else LOG_TOPIC_OF.get(topic)
        if log is None or log in listed:
            return False
        now = time.monotonic()
        return now - self._seen_without_log.setdefault(topic, now) < LOG_WAIT_S

    def _wants(self, topic: str) -> bool:
        """``topic`` is to be recorded (``topics``, ``exclude_topics``)."""
        if self._wanted:
            return topic in self._wanted
        return topic not in self._excluded and not topic.startswith(RUN_ID_TOPIC_PREFIX)

    def _subscribe_direct(self, topic: str, record: RecordType | None, others: list[str]
                          ) -> None:
        """A topic taken from a log also has other publishers: record its messages of every
        other run token too (``record`` None: ``/hydro/residual``, whose messages carry no
        token: the ones that are not the detector's copies, :class:`OwnCopies`; the graph's
        own come through the log), so that the bag stays a record of the wire (issue 14:
        foreign traffic is in the bag, the analysis leaves it out and says so)."""
        profiles = [info.qos_profile for info in self.get_publishers_info_by_topic(topic)]
        if record is None:
            msg_type: Any = Float64
            self._residual_own = OwnCopies()
            callback = self._make_residual_direct_callback(self._residual_own)
        else:
            msg_type, callback = Float64MultiArray, self._make_direct_callback(record)
        # with the graph's liveliness lease, as the graph's nodes subscribe: what could reach
        # them is recorded, a writer DDS never matches with them is not even sent to the
        # recorder (hydro_ftc.ros.qos; the graph API still names it, in run.json)
        self._direct[topic] = self.create_subscription(
            msg_type, topic, callback,
            graph_qos.with_graph_lease(subscription_qos(profiles, self._depth)), raw=True)
        self.get_logger().warning(
            f'{topic} has publishers other than its log\'s ({", ".join(others)}): recording '
            'its messages of other run tokens from the topic itself')

    def _subscribe_log(self, name: str, record: RecordType, publishers: list) -> None:
        """Record the batched log ``name`` as the 1-row messages of ``record.topic``."""
        profiles = [info.qos_profile for info in
                    self.get_publishers_info_by_topic(record.topic) or publishers]
        self.bag.add_topic(record.topic, FLOAT64_MULTI_ARRAY,
                           [profile_from_qos(p) for p in profiles])
        if name == RESIDUAL_LOG and RESIDUAL not in self._recorded and self._wants(RESIDUAL):
            # r (46) is a column of the detector's status rows: /hydro/residual from them,
            # 0 deliveries per sample to the recorder (the detector's own Float64 per sample
            # is for the other observers)
            res = [info.qos_profile for info in
                   self.get_publishers_info_by_topic(RESIDUAL) or publishers]
            self.bag.add_topic(RESIDUAL, FLOAT64, [profile_from_qos(p) for p in res])
            self._residual_log = True
        sub = self.create_subscription(Float64MultiArray, name,
                                       self._make_log_callback(record),
                                       subscription_qos(profiles, self._depth), raw=True)
        self._recorded[name] = self._recorded[record.topic] = sub
        if self._residual_log and name == RESIDUAL_LOG:
            self._recorded[RESIDUAL] = sub
        self.get_logger().info(f'recording {record.topic} [{FLOAT64_MULTI_ARRAY}] from its '
                               f'batched log {name}')
        if self._residual_log and name == RESIDUAL_LOG:
            self.get_logger().info(f'recording {RESIDUAL} [{FLOAT64}] from the residual column '
                                   f'of {name}')

    def _subscribe(self, name: str, types: list[str], publishers: list) -> None:
        type_name = types[0]
        if len(types) > 1:
            self.get_logger().warning(f'{name} has several types {types}; recording {type_name}')
        try:
            cls = message_class(type_name)
        except (ImportError, AttributeError, ValueError) as exc:
            self.get_logger().error(f'cannot record {name}: no message class for {type_name} '
                                    f'({exc})')
            self._skipped.add(name)
            return
        profiles = [info.qos_profile for info in publishers]
        qos = subscription_qos(profiles, self._depth)
        if qos.reliability == ReliabilityPolicy.BEST_EFFORT:
            self.get_logger().warning(f'{name}: a publisher is best effort; subscribing best '
                                      f'effort')
        self.bag.add_topic(name, type_name, [profile_from_qos(p) for p in profiles])
        self._recorded[name] = self.create_subscription(
            cls, name, self._make_callback(name), qos, raw=True)
        self.get_logger().info(f'recording {name} [{type_name}] '
                               f'{qos.reliability.name.lower()}/{qos.durability.name.lower()}')

    def _make_callback(self, name: str) -> Callable[[bytes], None]:
        write = self.bag.write
        clock = self.get_clock()
        perf_counter = time.perf_counter
        if self._clock_from_topic:
            sim_ns = self._sim_ns
            time_of = sim_time_reader(name)

            def log_time_ns(data: bytes) -> int:
                t = time_of(data) if time_of is not None else None
                if t is None:
                    t = sim_ns[0]
                elif t > sim_ns[0]:
                    sim_ns[0] = t
                return t
        else:
            def log_time_ns(data: bytes) -> int:
                return clock.now().nanoseconds

        def on_message(data: bytes) -> None:
            start = perf_counter()
            try:
                write(name, data, log_time_ns(data))
            except BagWriteError:
                self.dropped += 1
                return
            duration = perf_counter() - start
            if duration > self.max_callback_s:
                self.max_callback_s = duration
        return on_message

    def _make_direct_callback(self, record: RecordType) -> Callable[[bytes], None]:
        """A message on a record's own topic (:meth:`_subscribe_direct`): written unless it
        carries the run token of the record's log (the graph's own message, written from the
        log); undecided until the log's token is known (:attr:`_pending`)."""
        topic, write = record.topic, self.bag.write
        time_of, clock, sim_ns = sim_time_reader(topic), self.get_clock(), self._sim_ns
        from_data, log_token = self._clock_from_topic, self._log_token
        pending = self._pending.setdefault(topic, [])

        def on_direct(data: bytes) -> None:
            t = time_of(data) if (from_data and time_of is not None) else None
            if t is None:
                t = sim_ns[0] if from_data else clock.now().nanoseconds
            try:
                token: int | None = decode_float64_multi_array(bytes(data)).layout.data_offset
            except ValueError:  # not a Float64MultiArray: a record of the wire all the same
                token = None
            if topic not in log_token:
                pending.append((data, t, token))
                return
            if token != log_token[topic]:
                try:
                    write(topic, data, t)
                except BagWriteError:
                    self.dropped += 1
        return on_direct

    def _make_residual_direct_callback(self, own: OwnCopies) -> Callable[[bytes], None]:
        """A message on /hydro/residual beside the log (:meth:`_subscribe_direct`): held by
        ``own`` until it is known to be the detector's copy or another publisher's."""
        clock, sim_ns, from_data = self.get_clock(), self._sim_ns, self._clock_from_topic

        def on_direct(data: bytes) -> None:
            own.on_direct(bytes(data), sim_ns[0] if from_data else clock.now().nanoseconds)
        return on_direct

    def _write_foreign(self, held: list[tuple[bytes, int]]) -> None:
        for data, t in held:
            try:
                self.bag.write(RESIDUAL, data, t)
            except BagWriteError:
                self.dropped += 1

    def _write_pending(self, topic: str, token: int | None) -> None:
        """The direct messages held until the log's token was known: those of another token
        (``token`` None: all of them - the log never came)."""
        held = self._pending.get(topic)
        while held:
            data, t, tok = held.pop(0)
            if token is None or tok != token:
                try:
                    self.bag.write(topic, data, t)
                except BagWriteError:
                    self.dropped += 1

    def _make_log_callback(self, record: RecordType) -> Callable[[bytes], None]:
        """Each row of a log message written as the record's 1-row message (the same bytes as
        the node's per-sample publication, :meth:`RawCodec.encode_rows`), dated its t_k in sim
        time; the rows of one message go to the writer as one item
        (:meth:`BagWriter.write_many`)."""
        write_many, topic, fields = self.bag.write_many, record.topic, record.fields
        codecs: dict[int, RawCodec] = {}  # run token -> the codec of its 1-row messages
        log_token = self._log_token
        clock = self.get_clock()
        sim_ns = self._sim_ns
        from_data = self._clock_from_topic
        perf_counter = time.perf_counter
        n_fields = len(fields)
        residual = record is DETECTOR_STATUS_RECORD

        def on_log(data: bytes) -> None:
            start = perf_counter()
            try:
                msg = decode_float64_multi_array(data)
                n_rows = parse_layout(msg, fields)[1]
                rows = msg.data.reshape(n_rows, n_fields)
            except ValueError as exc:  # not this record's batched layout
                self.malformed += 1
                if self.malformed == 1:
                    self.get_logger().warning(f'{topic}: log message not recorded ({exc})')
                return
            token = msg.layout.data_offset  # each row with the run token it was sent with
            if log_token.get(topic) != token:
                log_token[topic] = token
                self._write_pending(topic, token)
            codec = codecs.get(token)
            if codec is None:
                codec = codecs[token] = RawCodec(fields, token)
            if from_data:
                times = log_times_ns(rows[:, 1].tolist(), sim_ns)
            else:
                times = [clock.now().nanoseconds] * n_rows
            try:
                write_many(topic, codec.encode_rows(rows), times)
                if residual and self._residual_log:
                    payloads = encode_float64_many(rows[:, _RESIDUAL_COLUMN])
                    write_many(RESIDUAL, payloads, times)
                    if self._residual_own is not None:
                        self._write_foreign(self._residual_own.on_log(payloads))
            except BagWriteError:
                self.dropped += n_rows
                return
            duration = perf_counter() - start
            if duration > self.max_callback_s:
                self.max_callback_s = duration
        return on_log

    def _on_bag_error(self, exc: BaseException) -> None:
        """Writer thread: the bag cannot be written any more; end the spin (see main)."""
        self.fatal = exc
        try:
            self.stop_future.set_result(True)
        except Exception:  # noqa: BLE001 - main also polls self.fatal
            pass

    def fatal_text(self) -> str:
        """The FATAL message for a failed bag writer."""
        err = BagWriteError(self.bag.path, self.fatal)
        what = 'disk full' if err.disk_full else 'write error'
        return (f'cannot write the bag ({what}): {err}; stopping. Make a bag of what was '
                f'recorded with: hydro-ftc bag repair {self.bag.path} --out OTHER_DIR')

    def publish_status(self) -> None:
        """Publish the status now (also every ``status_period_s`` on the updater's timer)."""
        self.diag.update()

    def _diagnose(self, st: Status) -> None:
        """The message count per topic, the queue length, chunks, callback and chunk-write
        maxima, messages dropped; ERROR with the FATAL text once the writer failed."""
        counts = self.bag.topic_counts()
        if self.fatal is not None:
            st.summary(Status.ERROR, 'FATAL: ' + self.fatal_text())
        else:
            st.summary(Status.OK, f'{sum(counts.values())} messages on {len(counts)} topics')
        for topic, n in sorted(counts.items()):
            st.add(topic, n)
        st.add('queue', self.bag.pending())
        st.add('chunks', self.bag.chunks_flushed)
        st.add('max_callback_s', f'{self.max_callback_s:.6f}')
        st.add('max_chunk_write_s', f'{self.bag.max_chunk_write_s:.6f}')
        st.add('dropped', self.dropped)

    def close(self) -> dict | None:
        """Close the bag (idempotent); returns its metadata dict (None if the writer failed)."""
        for topic in list(self._pending):
            self._write_pending(topic, self._log_token.get(topic))
        if self._residual_own is not None:
            self._write_foreign(self._residual_own.close())
        try:
            info = self.bag.close()
        except BagWriteError:
            self.fatal = self.fatal or self.bag.error
            return None
        text = f'closed {self.bag.path}: {info["message_count"]} messages'
        if self.context.ok():
            self.get_logger().info(text)
        else:  # after a signal the context is gone and /rosout with it
            print(f'[recorder] {text}', file=sys.stderr)
        return info


def report_fatal(node: RecorderNode) -> None:
    """Log the writer failure as FATAL (stderr and /rosout) and publish an ERROR status."""
    text = node.fatal_text()
    try:
        print(f'[recorder] FATAL: {text}', file=sys.stderr, flush=True)
    except OSError:  # the log may be on the full disk too
        pass
    if node.context.ok():
        try:
            node.get_logger().fatal(text)
            node.publish_status()
        except Exception:  # noqa: BLE001 - best effort; the exit status carries it
            pass


def main(args: list[str] | None = None) -> int:
    """Console script ``recorder``: spin until SIGINT, SIGTERM, rclpy shutdown or a bag write
    error, then close (:func:`hydro_ftc.ros.host.host` of the recorder alone). Returns (and
    exits with) 0, or :data:`EXIT_WRITE_ERROR`."""
    from .host import run_node
    return run_node(None, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
