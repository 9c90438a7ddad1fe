"""Read the messages of a bag in log-time order.

:func:`read_messages` imports no ROS code and yields the raw CDR bytes. A properly closed
``.mcap`` is read through its chunk index with ``mcap``'s SeekingReader (log-time order across
chunks); a file without a summary (recorder killed, not yet repaired) is scanned with
:mod:`hydro_ftc.bag.scan` up to its last complete chunk and sorted in memory.

:func:`read_decoded_messages` deserializes with rclpy (imported on first use).
"""
import heapq
import os
from typing import Iterator, NamedTuple, Optional

from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Schema

from .metadata import read_metadata_file
from .scan import scan


class BagMessage(NamedTuple):
    """One message of a bag: CDR bytes and times in ns."""

    topic: str
    type_name: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


def bag_files(bag_dir):
    """The ``.mcap`` files of a bag: those listed in metadata.yaml, else all in the dir."""
    info = read_metadata_file(bag_dir)
    if info and info.get('relative_file_paths'):
        return [os.path.join(bag_dir, rel) for rel in info['relative_file_paths']]
    return sorted(os.path.join(bag_dir, f) for f in os.listdir(bag_dir) if f.endswith('.mcap'))


def _read_indexed(path, topics):
    """Messages of a closed ``.mcap`` via its chunk index, lazily; None if it has no index."""
    stream = open(path, 'rb')
    try:
        reader = SeekingReader(stream)
        summary = reader.get_summary()
    except Exception:  # noqa: BLE001 - no usable footer/summary: the caller scans instead
        summary = None
    if summary is None or not summary.chunk_indexes:
        stream.close()
        return None

    def generate():
        with stream:
            for schema, channel, msg in reader.iter_messages(topics=topics,
                                                             log_time_order=True):
                yield BagMessage(channel.topic, schema.name if schema else '', bytes(msg.data),
                                 msg.log_time, msg.publish_time)
    return generate()


def _read_scanned(path, topics):
    schemas, channels, out = {}, {}, []
    for record in scan(path):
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
    return out


def _file_messages(path, topics):
    messages = _read_indexed(path, topics)
    return messages if messages is not None else iter(_read_scanned(path, topics))


def read_messages(bag_dir, topics=None) -> Iterator[BagMessage]:
    """Yield (topic, type_name, cdr_bytes, log_time_ns, publish_time_ns) in log-time order.

    ``topics``: an iterable of topic names to keep (None = all).
    """
    topics = None if topics is None else set([topics] if isinstance(topics, str) else topics)
    files = bag_files(bag_dir)
    if not files:
        raise FileNotFoundError(f'no .mcap file in {bag_dir}')
    streams = [_file_messages(path, topics) for path in files]
    if len(streams) == 1:
        yield from streams[0]
    else:
        yield from heapq.merge(*streams, key=lambda m: m.log_time_ns)


class DecodedMessage(NamedTuple):
    """One message of a bag as an rclpy message object."""

    topic: str
    type_name: str
    message: object
    log_time_ns: int
    publish_time_ns: int


def message_class(type_name):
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


def read_decoded_messages(bag_dir, topics=None, classes: Optional[dict] = None):
    """Like :func:`read_messages` but yielding :class:`DecodedMessage` (rclpy objects).

    ``classes`` may map type names to message classes to override the lookup.
    """
    from rclpy.serialization import deserialize_message

    cache = dict(classes or {})
    for item in read_messages(bag_dir, topics):
        cls = cache.get(item.type_name)
        if cls is None:
            cls = cache[item.type_name] = message_class(item.type_name)
        yield DecodedMessage(item.topic, item.type_name, deserialize_message(item.data, cls),
                             item.log_time_ns, item.publish_time_ns)
