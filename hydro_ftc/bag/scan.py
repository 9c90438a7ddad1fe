"""Read an MCAP file record by record, tolerating a file cut off mid-write (no ROS import).

A recorder killed with SIGKILL leaves an ``.mcap`` without DataEnd, summary and footer, and
possibly a partial last record. :func:`scan` walks the data section from the magic onwards,
checks before parsing that each record lies wholly inside the file, decompresses and
CRC-checks every chunk, and stops at the first record that is incomplete or damaged. It
yields the records a reader needs (Header, Schema, Channel, Message, Metadata) in file order,
with chunk contents expanded; :class:`ScanState` tells afterwards how far it got.

``mcap``'s own StreamReader is not used for this because a short read inside a record does not
raise there: a truncated chunk would be parsed from partial data.
"""
from typing import Any, Iterator
import io
import os
import struct
from dataclasses import dataclass

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import MAGIC_SIZE, breakup_chunk

MAGIC = b'\x89MCAP0\r\n'
_RECORD_HEAD = struct.Struct('<BQ')


@dataclass
class ScanState:
    """How far :func:`scan` got in a file (offsets in bytes)."""

    file_size: int = 0
    valid_end: int = 0
    """Offset just past the last record that was read completely."""
    complete: bool = False
    """True if the footer was reached (the file was closed properly)."""
    chunks: int = 0
    """Complete chunks read."""
    messages: int = 0
    compression: str = ''
    """Compression of the first chunk ('' = none)."""
    stop_reason: str = ''


def scan(path: str | os.PathLike[str], state: ScanState | None = None) -> Iterator[Any]:
    """Yield the Header/Schema/Channel/Message/Metadata records of ``path`` in file order.

    Stops quietly at the end of the data section, at the footer, or at the first truncated
    or damaged record; pass a :class:`ScanState` to learn which.
    """
    state = state if state is not None else ScanState()
    state.file_size = os.path.getsize(path)
    with open(path, 'rb') as stream:
        if stream.read(MAGIC_SIZE) != MAGIC:
            raise ValueError(f'{path} is not an MCAP file (bad magic)')
        offset = state.valid_end = MAGIC_SIZE
        in_summary = False  # after DataEnd: schemas/channels repeated, no messages
        while True:
            head = stream.read(_RECORD_HEAD.size)
            if len(head) < _RECORD_HEAD.size:
                state.stop_reason = 'end of file' if not head else 'truncated record header'
                return
            opcode, length = _RECORD_HEAD.unpack(head)
            end = offset + _RECORD_HEAD.size + length
            if end > state.file_size:
                state.stop_reason = f'truncated {_opcode_name(opcode)} record at {offset}'
                return
            body = stream.read(length)
            try:
                records = _parse(opcode, body)
            except Exception as exc:  # noqa: BLE001 - any parse error ends the usable part
                state.stop_reason = f'damaged {_opcode_name(opcode)} record at {offset}: {exc}'
                return
            if opcode == Opcode.CHUNK:
                if not state.chunks:
                    state.compression = _chunk_compression(body)
                state.chunks += 1
            offset = state.valid_end = end
            if opcode == Opcode.DATA_END:
                in_summary = True
            for record in () if in_summary else records:
                if isinstance(record, Message):
                    state.messages += 1
                yield record
            if opcode == Opcode.FOOTER:
                state.complete = True
                state.stop_reason = 'footer'
                return


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name
    except ValueError:
        return f'opcode {opcode}'


def _chunk_compression(body: bytes) -> str:
    # Chunk layout: start, end (u64), uncompressed size (u64), crc (u32), compression string.
    (size,) = struct.unpack_from('<I', body, 28)
    return body[32:32 + size].decode('utf-8')


def _parse(opcode: Any, body: bytes) -> list:
    data = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.MESSAGE:
        return [Message.read(data, len(body))]
    if opcode == Opcode.CHUNK:
        chunk = Chunk.read(data)
        records = breakup_chunk(chunk, validate_crc=True)
        if chunk.compression == '' and chunk.uncompressed_crc == 0:
            if len(chunk.data) != chunk.uncompressed_size:
                raise ValueError('chunk size mismatch')
        return [r for r in records if isinstance(r, (Schema, Channel, Message))]
    readers: dict[Any, Any] = {Opcode.HEADER: Header, Opcode.SCHEMA: Schema,
                               Opcode.CHANNEL: Channel, Opcode.METADATA: Metadata,
                               Opcode.FOOTER: Footer, Opcode.DATA_END: DataEnd}
    cls = readers.get(opcode)
    if cls is None:
        return []  # indexes, attachments, statistics...: not needed to rebuild a bag
    record = cls.read(data)
    return [] if cls is DataEnd else [record]
