"""Write a rosbag2-compatible bag: a directory with ``metadata.yaml`` (v9) and one ``.mcap``.

The bag opens without conversion in ``ros2 bag info/play`` (Jazzy, ``rosbag2_storage_mcap``),
Foxglove and PlotJuggler: MCAP profile ``ros2``; one Schema per type with encoding ``ros2msg``
and the full definition text (:mod:`hydro_ftc.bag.schema`); one Channel per topic with message
encoding ``cdr`` and the metadata keys ``offered_qos_profiles`` (YAML string, v9 form) and
``topic_type_hash``; on close a ``rosbag2`` Metadata record, summary, footer and
``metadata.yaml``. Message payloads are the serialized CDR bytes given to :meth:`write`,
stored as they are.

Threading. :meth:`BagWriter.write` only appends a tuple to a queue; a background thread owns
the MCAP writer and does all encoding, compression and disk I/O. Building and flushing a chunk
takes up to ~85 ms (docs/notes.md §1); it must never stall a subscription callback. The GIL
is released by the compressors and by ``os.write`` and is otherwise handed over every
``sys.getswitchinterval()`` (5 ms by default; the recorder sets 1 ms), so a callback waits at
most a few ms while a chunk is built (measured: benchmarks/bench_recorder.py). Every wake-up of
the thread is a GIL hand-over from the caller's thread; with ``gather_s`` > 0 the thread, after
writing, sleeps that long before it waits again, so that a stream of messages wakes it once per
``gather_s`` instead of once per message (the recorder: ``writer_gather_s``), and
:meth:`BagWriter.write_many` queues a batch of messages as one item, which the thread appends
to the open chunk as one block of Message records (:class:`_MessageBlocks`: the bytes, message
index, chunk boundaries and statistics of one ``add_message`` each, ~1 us per message instead
of ~6).

Crash safety. Chunk records are written to the file with one unbuffered ``os.write`` each, and
the thread closes the current chunk at least every ``flush_interval_s`` (default 1 s) even if it
is not full. After a SIGKILL the file therefore holds every chunk finished so far, and
:mod:`hydro_ftc.bag.repair` turns it into a bag; what is lost is at most the last
``flush_interval_s`` (or ``chunk_size`` bytes) plus the queue.

Write errors (ENOSPC, EIO, ...). A failed ``os.write`` may leave part of a record on disk;
the writer thread then truncates the file back to the end of the last complete write (the
last complete chunk and its message indexes), stops, and reports the error: :attr:`error`,
the ``on_error`` callback (called on the writer thread), and :class:`BagWriteError` from
:meth:`write`, :meth:`flush` and :meth:`close`. :meth:`close` then neither finishes the MCAP
file nor writes ``metadata.yaml`` (its counts would include the lost open chunk): the file
stays a valid, cut-off MCAP that :mod:`hydro_ftc.bag.reader` reads and
``hydro-ftc bag repair DIR [--out OTHER_DIR]`` turns into a bag.

Library choice: ``mcap`` (Foxglove's reference Python writer) rather than
``rosbags.rosbag2.Writer``, because (1) it takes a schema text and raw bytes per message with
separate log and publish times, so nothing is decoded or re-encoded and the schema text comes
from the installed ``.msg`` files as rosbag2 does, while rosbags generates definitions from its
own type store; (2) it exposes chunking, chunk compression (zstd/lz4), CRCs and an explicit
chunk flush, which the crash-safety rule above needs, whereas rosbags writes the summary and
``metadata.yaml`` only on close and keeps no flush control; (3) the tests use ``rosbags`` as an
independent reader, which is only meaningful if it did not also write the bag.
"""
import errno
import os
import queue
import struct
import threading
import time
from itertools import chain
from typing import Any, Callable, Optional, Sequence, cast

from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from . import schema as _schema
from .metadata import (MCAP_METADATA_NAME, ROS_DISTRO, TopicStats, build_metadata,
                       dump_inner, write_metadata_file)
from .qos import normalize_profiles, profiles_to_yaml

DEFAULT_CHUNK_SIZE = 768 * 1024
"""Bytes of uncompressed records per chunk (rosbag2 / libmcap default)."""
DEFAULT_FLUSH_INTERVAL_S = 1.0
"""Longest time a message waits in an open chunk before the chunk is written."""
COMPRESSIONS = {'none': CompressionType.NONE, 'zstd': CompressionType.ZSTD,
                'lz4': CompressionType.LZ4}

_TOPIC, _MESSAGE, _MESSAGES, _FLUSH, _CLOSE = range(5)


class BagWriteError(RuntimeError):
    """The writer thread failed (e.g. no space left on device); ``cause`` is the exception."""

    def __init__(self, path: str, cause: BaseException | None) -> None:
        self.path = path
        self.cause = cause
        self.errno = getattr(cause, 'errno', None)
        reason = os.strerror(self.errno) if self.errno else repr(cause)
        super().__init__(f'bag writer thread failed on {path}: {reason}; the file is cut at '
                         f'the last complete chunk (hydro-ftc bag repair makes a bag of it)')

    @property
    def disk_full(self) -> bool:
        """True for ENOSPC / EDQUOT."""
        return self.errno in (errno.ENOSPC, errno.EDQUOT)


class _UnbufferedFile:
    """Minimal binary sink for ``mcap.writer.Writer``: each write is one ``os.write``.

    The MCAP writer hands over whole records (a chunk with its message indexes is a handful
    of writes), so nothing finished sits in a user-space buffer when the process is killed.
    """

    def __init__(self, path: str) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._offset = 0

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        try:
            while view:
                written = os.write(self._fd, view)
                view = view[written:]
        except OSError:
            self.cut()
            raise
        self._offset += len(data)
        return len(data)

    def cut(self) -> None:
        """Truncate the file to the end of the last complete write (drops a partial record)."""
        try:
            os.ftruncate(self._fd, self._offset)
        except OSError:
            pass

    def tell(self) -> int:
        return self._offset

    def flush(self) -> None:
        """Nothing is buffered here."""

    def close(self, sync: bool = True) -> None:
        if self._fd >= 0:
            fd, self._fd = self._fd, -1
            try:
                if sync:
                    os.fsync(fd)
            finally:
                os.close(fd)


class _Topic:
    __slots__ = ('stats', 'channel_id', 'schema_id', 'sequence')

    def __init__(self, stats: TopicStats, channel_id: int, schema_id: Any) -> None:
        self.stats = stats
        self.channel_id = channel_id
        self.schema_id = schema_id
        self.sequence = 0


_MESSAGE_HEAD = struct.Struct('<BQHIQQ')  # opcode, record length, channel, sequence, 2 times
_MESSAGE_FIXED = _MESSAGE_HEAD.size - 9    # record length without the data


class _MessageIndex(MessageIndex):
    """``mcap.records.MessageIndex`` written with one ``struct.pack`` (the same bytes)."""

    def write(self, stream: Any) -> None:
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(self.records) * 16)
        stream.write(struct.pack(f'<{2 * len(self.records)}Q', *chain.from_iterable(self.records)))
        stream.finish_record()


class _MessageBlocks:
    """Append many messages of one channel to an ``mcap.writer.Writer``'s open chunk at once:
    the Message records packed in one ``bytes.join``, the chunk's message index, time range
    and count and the writer's statistics updated once per block, the chunk finished after
    the message that takes it past the chunk size - byte for byte what one ``add_message``
    per message writes (test_bag_writer.py). It uses the writer's private chunk builder
    (mcap 1.6, pinned in requirements.txt); :meth:`of` gives None for a writer without one,
    and the caller then calls ``add_message``."""

    def __init__(self, mcap: Writer) -> None:
        self._mcap = mcap
        self._chunks = mcap._Writer__chunk_builder  # type: ignore[attr-defined]
        self._stats = mcap._Writer__statistics  # type: ignore[attr-defined]
        self._chunk_size = mcap._Writer__chunk_size  # type: ignore[attr-defined]
        self._finish_chunk = mcap._Writer__finalize_chunk  # type: ignore[attr-defined]

    @classmethod
    def of(cls, mcap: Writer) -> Optional['_MessageBlocks']:
        try:
            blocks = cls(mcap)
        except AttributeError:
            return None
        return blocks if blocks._chunks is not None else None

    def chunks(self) -> int:
        """Chunks the writer has finished so far."""
        return int(self._stats.chunk_count)

    def open_messages(self) -> int:
        """Messages in the open chunk."""
        return int(self._chunks.num_messages)

    def add(self, channel_id: int, datas: Sequence[bytes], times: Sequence[int],
            first_sequence: int) -> None:
        """Messages ``datas`` logged (and published) at ``times``, sequence numbers from
        ``first_sequence``."""
        pack, fixed, limit = _MESSAGE_HEAD.pack, _MESSAGE_FIXED, self._chunk_size
        stats, n, i = self._stats, len(datas), 0
        while i < n:
            chunk = self._chunks
            index = chunk.message_indices.get(channel_id)
            if not index:
                index = chunk.message_indices[channel_id] = _MessageIndex(channel_id, [])
            entries, parts = index.records, []
            offset, start = chunk.record_writer.count, i
            while i < n:
                data, t = datas[i], times[i]
                entries.append((t, offset))
                parts.append(pack(Opcode.MESSAGE, fixed + len(data), channel_id,
                                  first_sequence + i, t, t))
                parts.append(data)
                offset += fixed + 9 + len(data)
                i += 1
                if offset > limit:
                    break
            chunk.record_writer.write(b''.join(parts))
            block = times[start:i]
            lo, hi = min(block), max(block)
            chunk.message_start_time = lo if chunk.num_messages == 0 else min(
                chunk.message_start_time, lo)
            chunk.message_end_time = max(chunk.message_end_time, hi)
            chunk.num_messages += i - start
            stats.message_start_time = lo if stats.message_count == 0 else min(
                stats.message_start_time, lo)
            stats.message_end_time = max(stats.message_end_time, hi)
            stats.channel_message_counts[channel_id] += i - start
            stats.message_count += i - start
            if offset > limit:
                self._finish_chunk()


def _normal_scheduling() -> None:
    """Put the calling thread (the disk writer) under SCHED_OTHER if it inherited a real-time
    policy: in a SCHED_FIFO recorder, compression and disk writes must never compete with the
    control loop; only the receiving thread needs real-time priority (the queue absorbs the
    writer's pauses). On Linux ``sched_setscheduler(0, ...)`` applies to the calling thread."""
    try:
        if os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, OSError):
        pass


class BagWriter:
    """A rosbag2 bag directory being written (see the module docstring).

    ``path`` must not exist or be an empty directory. ``compression`` is the MCAP chunk
    compression ('none', 'zstd', 'lz4'); ``chunk_size`` the chunk size in bytes;
    ``flush_interval_s`` the longest time (s) a message stays in an open chunk. ``file_name``
    defaults to ``<dir name>_0.mcap`` as rosbag2 names it. ``custom_data`` (str -> str) goes
    into ``metadata.yaml``. ``on_error(exc)`` is called once on the writer thread if a write
    fails (see "Write errors" in the module docstring). ``gather_s`` (0..1 s, default 0)
    the writer thread's sleep after writing (see "Threading"). Use as a context manager or
    call :meth:`close`.
    """

    def __init__(self, path: str | os.PathLike[str], compression: str = 'none',
                 chunk_size: int = DEFAULT_CHUNK_SIZE,
                 flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
                 file_name: str | None = None, custom_data: dict | None = None,
                 on_error: Callable[[BaseException], None] | None = None,
                 gather_s: float = 0.0) -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f'compression must be one of {sorted(COMPRESSIONS)}, '
                             f'not {compression!r}')
        if int(chunk_size) <= 0:
            raise ValueError('chunk_size must be positive')
        self.path = os.path.abspath(os.fspath(path))
        if os.path.exists(self.path) and (not os.path.isdir(self.path) or os.listdir(self.path)):
            raise FileExistsError(f'bag path {self.path} exists and is not an empty directory')
        os.makedirs(self.path, exist_ok=True)
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.flush_interval_s = float(flush_interval_s)
        if not 0.0 <= gather_s <= 1.0:
            raise ValueError(f'gather_s must be in [0, 1] s, not {gather_s!r}')
        self.gather_s = float(gather_s)
        self.file_name = file_name or os.path.basename(self.path) + '_0.mcap'
        self.custom_data = {'mcap_chunk_compression': compression,
                            'mcap_chunk_size_bytes': str(self.chunk_size)}
        self.custom_data.update(custom_data or {})

        self._file = _UnbufferedFile(os.path.join(self.path, self.file_name))
        self._mcap = Writer(self._file,  # type: ignore[arg-type]  # a duck-typed binary sink
                            chunk_size=self.chunk_size,
                            compression=COMPRESSIONS[compression], enable_crcs=True)
        from hydro_ftc import __version__
        self._mcap.start(profile='ros2', library=f'hydro_ftc.bag/{__version__} '
                                                 f'({LIBRARY_IDENTIFIER})')
        self._topics = {}
        self._queued_at: dict[str, float] = {}   # topic -> time.monotonic() of its last write
        self._schemas = {}
        self._lock = threading.Lock()
        self._queue = queue.SimpleQueue()
        self._closed = False
        self._error: BaseException | None = None
        self._on_error = on_error
        self._info: dict | None = None
        self.message_count = 0
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self.chunks_flushed = 0
        self.max_chunk_write_s = 0.0
        self._blocks = _MessageBlocks.of(self._mcap)
        self._thread = threading.Thread(target=self._run, name='bag-writer', daemon=True)
        self._thread.start()

    # -- caller side -------------------------------------------------------------------
    def add_topic(self, name: str, type_name: str, offered_qos_profiles: Any = None, *,
                  message_definition: str | None = None,
                  type_description_hash: str | None = None,
                  serialization_format: str = 'cdr') -> None:
        """Declare a topic before writing to it; a second call for the same name is a no-op.

        ``type_name`` like ``std_msgs/msg/Float64MultiArray``; ``offered_qos_profiles`` a YAML
        string, a profile dict, an rclpy QoSProfile, or a list of those (see
        :mod:`hydro_ftc.bag.qos`). ``message_definition`` (schema text) and
        ``type_description_hash`` default to what :mod:`hydro_ftc.bag.schema` finds installed.
        """
        self._check_open()
        type_name = _schema.full_type_name(type_name)
        with self._lock:
            if name in self._topics:
                return
            if message_definition is None:
                message_definition = _schema.message_definition(type_name)
            if type_description_hash is None:
                type_description_hash = _schema.type_description_hash(type_name)
            profiles = normalize_profiles(offered_qos_profiles)
            schema_id = self._schemas.get(type_name)
            new_schema = schema_id is None
            if new_schema:
                schema_id = self._schemas[type_name] = len(self._schemas) + 1
            stats = TopicStats(name, type_name, profiles, type_description_hash,
                               serialization_format)
            topic = _Topic(stats, len(self._topics) + 1, schema_id)
            self._topics[name] = topic
            channel_metadata = {'offered_qos_profiles': profiles_to_yaml(profiles),
                                'topic_type_hash': type_description_hash}
            self._queue.put((_TOPIC, topic, new_schema, message_definition, channel_metadata))

    def has_topic(self, name: str) -> bool:
        """True once :meth:`add_topic` was called for ``name``."""
        return name in self._topics

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None,
              sequence: int | None = None) -> None:
        """Queue one serialized message (bytes) with its log and publish times (ns).

        ``publish_time_ns`` defaults to ``log_time_ns``; ``sequence`` to a per-topic counter.
        Returns immediately; raises if the topic is unknown or the writer failed or is closed.
        """
        if self._closed or self._error is not None:
            self._check_open()
        entry = self._topics[topic]
        self._queue.put((_MESSAGE, entry, data, log_time_ns,
                         log_time_ns if publish_time_ns is None else publish_time_ns, sequence))
        self._queued_at[topic] = time.monotonic()

    def write_many(self, topic: str, datas: Sequence[bytes], log_times_ns: Sequence[int]
                   ) -> None:
        """Queue several messages of ``topic`` as one item (each with publish time = log time
        and the next per-topic sequence number): the same records as one :meth:`write` each,
        for a tenth of the queue traffic when a batch arrives at once (the recorder's lockstep
        logs)."""
        if self._closed or self._error is not None:
            self._check_open()
        if len(datas) != len(log_times_ns):
            raise ValueError(f'{len(datas)} messages but {len(log_times_ns)} log times')
        self._queue.put((_MESSAGES, self._topics[topic], datas, log_times_ns))
        self._queued_at[topic] = time.monotonic()

    def flush(self, timeout_s: float | None = None) -> bool:
        """Write the open chunk now and wait until it is on disk (returns False on timeout)."""
        self._check_open()
        done = threading.Event()
        self._queue.put((_FLUSH, done))
        return done.wait(timeout_s)

    def pending(self) -> int:
        """Messages queued but not yet handed to the MCAP writer."""
        return self._queue.qsize()

    def last_write_s(self, skip: str | None = None) -> float:
        """``time.monotonic()`` of the latest :meth:`write` / :meth:`write_many` call of any topic
        but ``skip`` (-inf if none)."""
        return max((t for name, t in self._queued_at.items() if name != skip),
                   default=float('-inf'))

    def topic_counts(self) -> dict[str, int]:
        """{topic: messages written} (messages that reached the MCAP writer)."""
        return {name: t.stats.message_count for name, t in self._topics.items()}

    def close(self) -> dict:
        """Drain the queue, finish the MCAP file and write ``metadata.yaml``; idempotent.

        Returns the metadata dict (inner part). Re-raises an error of the writer thread.
        """
        if self._closed:
            if self._error is not None:
                raise BagWriteError(self.path, self._error) from self._error
            return cast(dict, self._info)  # set by the first close (or it raised)
        self._closed = True
        self._queue.put((_CLOSE,))
        self._thread.join()
        info = self._metadata()
        if self._error is None:
            try:
                self._mcap.add_metadata(MCAP_METADATA_NAME, {
                    'serialized_metadata': dump_inner(info), 'ROS_DISTRO': ROS_DISTRO})
                self._mcap.finish()
                self._file.close()
                write_metadata_file(self.path, info)
            except OSError as exc:  # e.g. the summary did not fit on the disk any more
                self._error = exc
                self._file.cut()
        if self._error is not None:
            self._file.close(sync=False)
            raise BagWriteError(self.path, self._error) from self._error
        self._info = info
        return info

    @property
    def error(self) -> BaseException | None:
        """The exception that stopped the writer thread, or None."""
        return self._error

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _check_open(self) -> None:
        if self._error is not None:
            raise BagWriteError(self.path, self._error) from self._error
        if self._closed:
            raise RuntimeError(f'bag {self.path} is closed')

    def _metadata(self) -> dict:
        topics = [t.stats for t in self._topics.values()]
        return build_metadata(self.file_name, topics, self.message_count,
                              self.start_ns or 0, self.end_ns or 0, self.custom_data)

    # -- writer thread -----------------------------------------------------------------
    def _count(self, entry: _Topic, n: int, lo_ns: int, hi_ns: int) -> None:
        """``n`` messages of ``entry`` logged in [lo_ns, hi_ns] reached the MCAP writer."""
        entry.stats.message_count += n
        self.message_count += n
        if self.start_ns is None or lo_ns < self.start_ns:
            self.start_ns = lo_ns
        if self.end_ns is None or hi_ns > self.end_ns:
            self.end_ns = hi_ns

    def _run(self) -> None:
        _normal_scheduling()
        mcap = self._mcap
        get = self._queue.get
        open_messages = 0
        chunk_opened = time.monotonic()
        last_offset = self._file.tell()
        gather, empty, kind = self.gather_s, self._queue.empty, _TOPIC
        while True:
            if gather and kind in (_MESSAGE, _MESSAGES) and empty():
                time.sleep(gather)  # let a stream of messages collect: one wake-up per gather_s
            if open_messages:
                timeout = max(0.0, chunk_opened + self.flush_interval_s - time.monotonic())
            else:
                timeout = None
            try:
                item = get(timeout=timeout)
            except queue.Empty:
                item = (_FLUSH, None)
            kind = item[0]
            t0 = time.monotonic()
            try:
                if kind == _MESSAGES and self._blocks is not None:
                    entry, datas, times = item[1], item[2], item[3]
                    if datas:
                        was_open, chunks = open_messages, self._blocks.chunks()
                        self._blocks.add(entry.channel_id, datas, times, entry.sequence + 1)
                        entry.sequence += len(datas)
                        self._count(entry, len(datas), min(times), max(times))
                        done = self._blocks.chunks() - chunks
                        if done:  # chunks went to disk
                            self.chunks_flushed += done
                            self.max_chunk_write_s = max(self.max_chunk_write_s,
                                                         time.monotonic() - t0)
                            last_offset = self._file.tell()
                        open_messages = self._blocks.open_messages()
                        if open_messages and (done or not was_open):
                            chunk_opened = t0
                elif kind == _MESSAGE or kind == _MESSAGES:
                    entry = item[1]
                    if kind == _MESSAGE:
                        _, _, data, log_ns, pub_ns, seq = item
                        batch: Any = ((data, log_ns, pub_ns, seq),)
                    else:
                        batch = ((d, t, t, None) for d, t in zip(item[2], item[3]))
                    for data, log_ns, pub_ns, seq in batch:
                        if seq is None:
                            entry.sequence += 1
                            seq = entry.sequence
                        mcap.add_message(entry.channel_id, log_ns, data, pub_ns, seq)
                        if not open_messages:
                            chunk_opened = t0
                        open_messages += 1
                        self._count(entry, 1, log_ns, log_ns)
                        offset = self._file.tell()
                        if offset != last_offset:  # a chunk went to disk
                            self.chunks_flushed += 1
                            self.max_chunk_write_s = max(self.max_chunk_write_s,
                                                         time.monotonic() - t0)
                            last_offset = offset
                            open_messages = 0
                elif kind == _TOPIC:
                    _, entry, new_schema, definition, channel_metadata = item
                    if new_schema:
                        schema_id = mcap.register_schema(entry.stats.type, 'ros2msg',
                                                         definition.encode('utf-8'))
                        assert schema_id == entry.schema_id
                    channel_id = mcap.register_channel(entry.stats.name,
                                                       entry.stats.serialization_format,
                                                       entry.schema_id, channel_metadata)
                    assert channel_id == entry.channel_id
                elif kind == _FLUSH:
                    if open_messages:
                        mcap.flush()
                    if item[1] is not None:
                        item[1].set()
                elif kind == _CLOSE:
                    return
                offset = self._file.tell()
                if offset != last_offset:  # a chunk went to disk
                    self.chunks_flushed += 1
                    self.max_chunk_write_s = max(self.max_chunk_write_s, time.monotonic() - t0)
                    last_offset = offset
                    open_messages = 0
            except Exception as exc:  # noqa: BLE001 - handed to the caller thread
                self._error = exc
                self._file.cut()
                if kind == _FLUSH and item[1] is not None:
                    item[1].set()
                if self._on_error is not None:
                    try:
                        self._on_error(exc)
                    except Exception:  # noqa: BLE001 - never kill the thread's report
                        pass
                return
