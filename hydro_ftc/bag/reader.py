"""Read the messages of a bag in log-time order (no ROS import).

:func:`read_messages` yields the raw CDR bytes (decode them with :mod:`hydro_ftc.bag.cdr`). A
properly closed ``.mcap`` is read through its chunk index: chunks in start-time order, each
read with one ``read``, decompressed and walked record by record here (``mcap``'s
``iter_messages`` builds several objects per message: ~5 us per message against ~1 us, which
decides whether an hour at 1 kHz takes minutes or seconds); messages inside a chunk are sorted
by log time when they are not already, and a chunk's messages logged after the start of the
next chunk wait to be merged with it. Memory: one chunk and its overlap at a time. A file
without a summary (recorder killed, not yet repaired) is scanned with
:mod:`hydro_ftc.bag.scan` up to its last complete chunk and sorted in memory.

Damage is reported, never passed on as a library traceback: a chunk that does not
decompress, fails its CRC or holds a cut record raises
:class:`~hydro_ftc.bag.metadata.BagFormatError` naming the file and the chunk's offset; the
files read are those metadata.yaml names, each resolved inside the bag directory
(:func:`~hydro_ftc.bag.metadata.path_inside`).
"""
from typing import Any
import heapq
import os
import struct
import zlib
from operator import attrgetter
from typing import Iterator, NamedTuple

from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Schema

from .metadata import BagFormatError, path_inside, read_metadata_file
from .scan import ScanState, scan


class BagMessage(NamedTuple):
    """One message of a bag: CDR bytes and times in ns."""

    topic: str
    type_name: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


def bag_files(bag_dir: str | os.PathLike[str], info: dict | None = None) -> list[str]:
    """The ``.mcap`` files of a bag: those listed in metadata.yaml (``info``, read if None),
    else all in the dir; each resolved inside ``bag_dir`` (else BagFormatError)."""
    info = read_metadata_file(bag_dir) if info is None else info
    if info:
        source = os.path.join(bag_dir, 'metadata.yaml')
        return [path_inside(bag_dir, rel, source) for rel in info['relative_file_paths']]
    return sorted(path_inside(bag_dir, f, bag_dir) for f in os.listdir(bag_dir)
                  if f.endswith('.mcap'))


_RECORD_HEAD = struct.Struct('<BQ')
_MESSAGE_HEAD = struct.Struct('<HIQQ')   # channel id, sequence, log time, publish time
_U16_U16 = struct.Struct('<HH')
_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x03, 0x04, 0x05, 0x06
_LOG_TIME = attrgetter('log_time_ns')


def _string_at(buf: bytes, pos: int) -> tuple[str, int]:
    n = _U32.unpack_from(buf, pos)[0]
    return buf[pos + 4:pos + 4 + n].decode('utf-8', 'replace'), pos + 4 + n


def _chunk_records(stream: Any, index: Any, path: str = '') -> Any:
    """Uncompressed records of the chunk at ``index`` (bytes), CRC-checked; a damaged chunk
    is a BagFormatError naming ``path`` and the offset."""
    where = f'{path}: chunk at byte {index.chunk_start_offset}'
    stream.seek(index.chunk_start_offset)
    raw = stream.read(index.chunk_length)
    try:
        op, length = _RECORD_HEAD.unpack_from(raw, 0)
        if op != _OP_CHUNK or len(raw) < 9 + length:
            raise BagFormatError(f'{where}: no complete chunk record there')
        (crc,) = _U32.unpack_from(raw, 9 + 8 + 8 + 8)
        pos = 9 + 8 + 8 + 8 + 4                  # start, end, uncompressed size, crc
        compression, pos = _string_at(raw, pos)
        (n,) = struct.unpack_from('<Q', raw, pos)
        data = raw[pos + 8:pos + 8 + n]
        if len(data) != n:
            raise BagFormatError(f'{where}: cut off ({len(data)} of {n} bytes)')
        if compression == '':
            records = data
        elif compression == 'zstd':
            import zstandard
            records = zstandard.decompress(data, index.uncompressed_size)
        elif compression == 'lz4':
            import lz4.frame
            records = lz4.frame.decompress(data)
        else:
            raise BagFormatError(f'{where}: unsupported compression {compression!r}')
    except BagFormatError:
        raise
    except Exception as exc:  # noqa: BLE001 - zstd/lz4/struct errors: the chunk is damaged
        raise BagFormatError(f'{where} is damaged ({type(exc).__name__}: {exc}); '
                             f'"hydro-ftc bag repair DIR --out OTHER_DIR" keeps the messages '
                             f'before it') from None
    if crc and zlib.crc32(records) != crc:
        raise BagFormatError(f'{where} is damaged (CRC mismatch); "hydro-ftc bag repair DIR '
                             f'--out OTHER_DIR" keeps the messages before it')
    return records


def _walk(records: Any, channels: dict, schemas: dict, wanted: Any) -> list:
    """BagMessages of one chunk's records (channels of ``wanted`` topics), in file order."""
    out = []
    append = out.append
    head = _RECORD_HEAD.unpack_from
    mhead = _MESSAGE_HEAD.unpack_from
    keep = {cid: ch for cid, ch in channels.items() if wanted is None or ch[0] in wanted}
    pos, end = 0, len(records)
    ordered, last = True, -1
    while pos + 9 <= end:
        op, length = head(records, pos)
        body = pos + 9
        pos = body + length
        if pos > end:
            break  # truncated record: stop at the last complete one
        if op == _OP_MESSAGE:
            cid, _, log_ns, pub_ns = mhead(records, body)
            ch = keep.get(cid)
            if ch is not None:
                append(BagMessage(ch[0], ch[1], records[body + 22:pos], log_ns, pub_ns))
                if log_ns < last:
                    ordered = False
                last = log_ns
        elif op == _OP_CHANNEL:
            cid, sid = _U16_U16.unpack_from(records, body)
            topic, _ = _string_at(records, body + 4)
            channels[cid] = (topic, schemas.get(sid, ''))
            if wanted is None or topic in wanted:
                keep[cid] = channels[cid]
        elif op == _OP_SCHEMA:
            (sid,) = _U16.unpack_from(records, body)
            schemas[sid], _ = _string_at(records, body + 2)
    if not ordered:
        out.sort(key=_LOG_TIME)  # stable: file order among equal log times
    return out


def _read_indexed(path: str, topics: Any) -> Iterator[BagMessage] | None:
    """Messages of a closed ``.mcap`` via its chunk index, lazily; None if it has no index."""
    stream = open(path, 'rb')
    try:
        summary = SeekingReader(stream).get_summary()
    except Exception:  # noqa: BLE001 - no usable footer/summary: the caller scans instead
        summary = None
    if summary is None or not summary.chunk_indexes:
        stream.close()
        return None
    schemas = {sid: s.name for sid, s in summary.schemas.items()}
    channels = {cid: (c.topic, schemas.get(c.schema_id, ''))
                for cid, c in summary.channels.items()}
    wanted_ids = None if topics is None else {
        cid for cid, (topic, _) in channels.items() if topic in topics}
    indexes = sorted(summary.chunk_indexes, key=lambda c: (c.message_start_time,
                                                            c.chunk_start_offset))
    if wanted_ids is not None:  # chunks that hold none of the wanted channels: skip
        indexes = [c for c in indexes
                   if not c.message_index_offsets or wanted_ids & set(c.message_index_offsets)]

    def generate() -> Iterator[BagMessage]:
        # Chunks in start-time order; after loading chunk j, every message logged before the
        # start of chunk j+1 can be emitted (no later chunk holds an earlier one); the rest of
        # chunk j (its overlap with the next chunks) waits in ``pending``. Memory: one chunk
        # plus the overlap. (Merging whole groups of overlapping chunks chained through 1 us
        # overlaps at every boundary and held the whole bag: 4.7 GB for an hour at 1 kHz.)
        with stream:
            pending = []
            for j, index in enumerate(indexes):
                msgs = _walk(_chunk_records(stream, index, path), channels, schemas, topics)
                if pending:
                    if msgs and msgs[0].log_time_ns < pending[-1].log_time_ns:
                        msgs = sorted(pending + msgs, key=_LOG_TIME)  # nearly sorted: O(n)
                    else:
                        msgs = pending + msgs
                if j + 1 == len(indexes):
                    yield from msgs
                    return
                cut = indexes[j + 1].message_start_time
                i = len(msgs)
                while i > 0 and msgs[i - 1].log_time_ns >= cut:
                    i -= 1
                pending = msgs[i:]
                yield from msgs[:i] if pending else msgs
    return generate()


def _read_scanned(path: str, topics: Any, notes: list | None = None) -> list:
    schemas, channels, out = {}, {}, []
    state = ScanState()
    for record in scan(path, state):
        if isinstance(record, Message):
            channel = channels[record.channel_id]
            if topics is None or channel.topic in topics:
                schema = schemas.get(channel.schema_id)
                out.append(BagMessage(channel.topic, schema.name if schema else '',
                                      bytes(record.data), record.log_time, record.publish_time))
        elif isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
    out.sort(key=lambda m: m.log_time_ns)  # stable: file order among equal times
    if notes is not None and not state.complete:
        notes.append(f'{path}: not closed properly (no index): read {state.messages} messages '
                     f'in {state.chunks} complete chunks, {state.valid_end} of '
                     f'{state.file_size} bytes ({state.stop_reason}); "hydro-ftc bag repair '
                     f'{os.path.dirname(path)}" makes a closed bag of it')
    return out


def _file_messages(path: str, topics: Any, notes: list | None = None) -> Iterator[BagMessage]:
    messages = _read_indexed(path, topics)
    return messages if messages is not None else iter(_read_scanned(path, topics, notes))


def read_messages(bag_dir: str | os.PathLike[str], topics: Any = None, info: dict | None = None,
                  notes: list | None = None) -> Iterator[BagMessage]:
    """Yield (topic, type_name, cdr_bytes, log_time_ns, publish_time_ns) in log-time order.

    ``topics``: an iterable of topic names to keep (None = all); ``info``: the bag's
    metadata dict if already read (else metadata.yaml is read and validated here);
    ``notes``: a list that gets a line per file that was not closed properly (read up to its
    last complete chunk).
    """
    topics = None if topics is None else set([topics] if isinstance(topics, str) else topics)
    files = bag_files(bag_dir, info)
    if not files:
        raise FileNotFoundError(f'no .mcap file in {bag_dir}')
    streams = [_file_messages(path, topics, notes) for path in files]
    if len(streams) == 1:
        yield from streams[0]
    else:
        yield from heapq.merge(*streams, key=lambda m: m.log_time_ns)


def message_class(type_name: str) -> Any:
    """The Python message class of ``pkg/msg/Type`` (needs the generated ROS Python code)."""
    try:
        from rosidl_runtime_py.utilities import get_message
    except ImportError:
        get_message = None
    if get_message is not None:
        return get_message(type_name)
    import importlib

    from .schema import split_type_name
    package, name = split_type_name(type_name)
    return getattr(importlib.import_module(f'{package}.msg'), name)
