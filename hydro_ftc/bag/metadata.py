"""The rosbag2 ``metadata.yaml`` document, version 9 (Jazzy), for a one-file MCAP bag.

Written by :class:`~hydro_ftc.bag.writer.BagWriter` on close and by
:mod:`~hydro_ftc.bag.repair` after a crash; both go through :func:`build_metadata`. Its inner
dict (without the top key) is also stored in the MCAP file as a Metadata record named
``rosbag2`` with key ``serialized_metadata``, as rosbag2's MCAP plugin does: rosbag2 reads the
bag version from that record to parse the channels' QoS strings (version < 9 would mean integer
policies).

``compression_format``/``compression_mode`` describe rosbag2-level (file or message)
compression and stay empty: MCAP chunk compression is transparent to every reader, and a
``file`` mode would make ``ros2 bag play`` try to decompress the whole ``.mcap``. The chunk
compression is recorded in ``custom_data`` instead.

Reading (:func:`read_metadata_file`) trusts nothing in the file: a document that is not YAML,
not a mapping under ``rosbag2_bagfile_information``, has a field of the wrong type or a
negative count, message counts that do not add up, or a file path that resolves outside the
bag directory (``../``, an absolute path, a symlink leading out) is a :class:`BagFormatError`
naming the file and what is wrong. Every path a bag names goes through :func:`path_inside`.
"""
from typing import Any, Iterable
import os
from dataclasses import dataclass, field

import yaml

from ..core import loader
from .qos import normalize_profiles

VERSION = 9
ROS_DISTRO = 'jazzy'
METADATA_FILE = 'metadata.yaml'
TOP_KEY = 'rosbag2_bagfile_information'
MCAP_METADATA_NAME = 'rosbag2'
PARAMS_FILE = 'params.yaml'
"""The run's parameter file: ``DIR/params.yaml`` beside ``DIR/bag`` (``hydro-ftc run``), or
inside the bag directory (a bag repaired into another directory keeps it there)."""


def find_params_file(bag_dir: str | os.PathLike[str]) -> str | None:
    """Path of the run's ``params.yaml`` beside ``bag_dir`` or inside it, else None."""
    bag_dir = os.path.abspath(bag_dir)
    for cand in (os.path.join(os.path.dirname(bag_dir), PARAMS_FILE),
                 os.path.join(bag_dir, PARAMS_FILE)):
        if os.path.isfile(cand):
            return cand
    return None


class BagFormatError(ValueError):
    """A bag file is damaged or names something outside its bag; the text says which file
    and what is wrong (the command line prints it and exits with status 2)."""


def path_inside(bag_dir: str | os.PathLike[str], rel: Any, source: str | os.PathLike[str]) -> str:
    """Absolute path of ``rel`` (a file named by the bag) if it resolves inside ``bag_dir``.

    Symlinks are followed; ``..``, absolute paths and links that lead out of the directory
    are refused (:class:`BagFormatError` naming ``source``, the file that named the path).
    """
    if not isinstance(rel, str) or not rel or '\0' in rel:
        raise BagFormatError(f'{source}: file path {rel!r} is not a file name')
    root = os.path.realpath(bag_dir)
    target = os.path.realpath(os.path.join(root, rel))
    if target == root or os.path.commonpath([root, target]) != root:
        raise BagFormatError(f'{source}: file path {rel!r} resolves to {target}, outside the '
                             f'bag directory {root}; a bag may only name its own files')
    return target


@dataclass
class TopicStats:
    """One topic of a bag and what was written on it (times in ns since the epoch)."""

    name: str
    type: str
    offered_qos_profiles: list = field(default_factory=list)
    type_description_hash: str = ''
    serialization_format: str = 'cdr'
    message_count: int = 0


def build_metadata(file_name: str, topics: Iterable, message_count: int, start_ns: int, end_ns: int,
                   custom_data: dict | None = None) -> dict[str, Any]:
    """The inner ``rosbag2_bagfile_information`` dict.

    ``topics`` is an iterable of :class:`TopicStats`; ``start_ns``/``end_ns`` are the first and
    last log times (ignored when ``message_count`` is 0).
    """
    if message_count == 0:
        start_ns = end_ns = 0
    duration = {'nanoseconds': int(end_ns - start_ns)}
    starting = {'nanoseconds_since_epoch': int(start_ns)}
    custom = {str(k): str(v) for k, v in (custom_data or {}).items()}
    custom.setdefault('writer', 'hydro_ftc.bag')
    return {
        'version': VERSION,
        'storage_identifier': 'mcap',
        'duration': duration,
        'starting_time': starting,
        'message_count': int(message_count),
        'topics_with_message_count': [
            {
                'topic_metadata': {
                    'name': t.name,
                    'type': t.type,
                    'serialization_format': t.serialization_format,
                    'offered_qos_profiles': normalize_profiles(t.offered_qos_profiles),
                    'type_description_hash': t.type_description_hash or '',
                },
                'message_count': int(t.message_count),
            }
            for t in topics
        ],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [file_name],
        'files': [{
            'path': file_name,
            'starting_time': dict(starting),
            'duration': dict(duration),
            'message_count': int(message_count),
        }],
        'custom_data': custom,
        'ros_distro': ROS_DISTRO,
    }


def dump_inner(info: dict) -> str:
    """YAML text of the inner dict (the MCAP ``rosbag2`` record's ``serialized_metadata``)."""
    return yaml.safe_dump(info, default_flow_style=False, sort_keys=False)


def write_metadata_file(bag_dir: str | os.PathLike[str], info: dict) -> str:
    """Write ``bag_dir/metadata.yaml`` atomically (temp file + rename; no temp file is left on
    an error)."""
    path = os.path.join(bag_dir, METADATA_FILE)
    tmp = path + '.tmp'
    try:
        with open(tmp, 'w', encoding='utf-8') as stream:
            yaml.safe_dump({TOP_KEY: info}, stream, default_flow_style=False, sort_keys=False)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, path)
    except BaseException:  # e.g. ENOSPC: leave no half-written metadata.yaml(.tmp) behind
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


def read_metadata_file(bag_dir: str | os.PathLike[str]) -> dict | None:
    """The inner dict of ``bag_dir/metadata.yaml`` (validated), or None if there is none.

    Raises :class:`BagFormatError` for a file that cannot be read as a rosbag2 metadata
    document (see the module docstring), also one that cannot be read at all, is not a
    regular file, is larger than :data:`MAX_METADATA_BYTES` or uses a YAML alias (the one
    reader, :func:`hydro_ftc.core.loader.load_yaml`).
    """
    path = os.path.join(bag_dir, METADATA_FILE)
    if not os.path.isfile(path):
        return None
    doc = loader.load_yaml(path, 'rosbag2 metadata file', MAX_METADATA_BYTES, BagFormatError)
    if not isinstance(doc, dict) or TOP_KEY not in doc:
        found = (f'a mapping with keys {", ".join(map(loader.describe_key, list(doc)[:5]))}'
                 if isinstance(doc, dict) else f'a {type(doc).__name__}')
        raise BagFormatError(f'{path}: expected a mapping with the key {TOP_KEY!r}, found '
                             f'{found}')
    info = doc[TOP_KEY]
    validate_metadata(info, bag_dir, path)
    return info


MAX_METADATA_BYTES = 16 * 2 ** 20
"""A metadata.yaml larger than this is refused (a real one is a few KiB per topic)."""


def _count(value: Any, where: str, path: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise BagFormatError(f'{path}: {where} must be a non-negative integer, not '
                             f'{_short(value)}')
    return value


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + '...'


def _mapping(value: Any, where: str, path: str) -> dict:
    if not isinstance(value, dict):
        raise BagFormatError(f'{path}: {where} must be a mapping, not {_short(value)}')
    return value


def validate_metadata(info: Any, bag_dir: str | os.PathLike[str], path: str) -> dict:
    """Check the inner metadata dict ``info`` of ``bag_dir`` (read from ``path``).

    Types and ranges of what the tools use (counts, times, topics, file paths); the bag's
    message count must equal the sum of its topics' counts; every file path must resolve
    inside ``bag_dir`` (:func:`path_inside`). Raises :class:`BagFormatError`.
    """
    _mapping(info, TOP_KEY, path)
    storage = info.get('storage_identifier', 'mcap')
    if storage != 'mcap':
        raise BagFormatError(f'{path}: storage_identifier {_short(storage)}: only mcap bags '
                             f'can be read')
    files = info.get('relative_file_paths')
    if files is None or not isinstance(files, list) or not files:
        raise BagFormatError(f'{path}: relative_file_paths must be a non-empty list of file '
                             f'names, not {_short(files)}')
    for rel in files:
        path_inside(bag_dir, rel, path)
    for i, entry in enumerate(info.get('files') or []):
        path_inside(bag_dir, _mapping(entry, f'files[{i}]', path).get('path'), path)
    total = _count(info.get('message_count'), 'message_count', path)
    topics = info.get('topics_with_message_count')
    if not isinstance(topics, list):
        raise BagFormatError(f'{path}: topics_with_message_count must be a list, not '
                             f'{_short(topics)}')
    counted = 0
    for i, entry in enumerate(topics):
        where = f'topics_with_message_count[{i}]'
        meta = _mapping(_mapping(entry, where, path).get('topic_metadata'),
                        f'{where}.topic_metadata', path)
        for key in ('name', 'type'):
            if not isinstance(meta.get(key), str) or not meta.get(key):
                raise BagFormatError(f'{path}: {where}.topic_metadata.{key} must be a '
                                     f'non-empty string, not {_short(meta.get(key))}')
        counted += _count(entry.get('message_count'), f'{where}.message_count', path)
    if counted != total:
        raise BagFormatError(f'{path}: message_count is {total} but the topics\' counts add '
                             f'up to {counted}')
    _count(_mapping(info.get('starting_time'), 'starting_time', path)
           .get('nanoseconds_since_epoch'), 'starting_time.nanoseconds_since_epoch', path)
    _count(_mapping(info.get('duration'), 'duration', path).get('nanoseconds'),
           'duration.nanoseconds', path)
    custom = info.get('custom_data')
    if custom is not None:
        _mapping(custom, 'custom_data', path)
    return info


def bag_topics(bag_dir: str | os.PathLike[str]) -> dict[str, tuple[str | None, list[dict]]]:
    """{topic: (type_name, offered profiles)} from metadata.yaml (empty dict if none)."""
    info = read_metadata_file(str(bag_dir)) or {}
    out = {}
    for entry in info.get('topics_with_message_count') or []:
        tm = entry.get('topic_metadata') or {}
        out[tm['name']] = (tm.get('type'), normalize_profiles(tm.get('offered_qos_profiles')))
    return out


def bag_extent(bag_dir: str | os.PathLike[str],
               topics: set[str] | None = None) -> tuple[int | None, float | None]:
    """(messages, recorded span in s) of the bag's ``topics`` (all when None) from its
    metadata.yaml; (None, None) when the bag has none."""
    info = read_metadata_file(str(bag_dir))
    if not info:
        return None, None
    total = 0
    for entry in info.get('topics_with_message_count') or []:
        name = (entry.get('topic_metadata') or {}).get('name')
        if topics is None or name in topics:
            total += int(entry.get('message_count') or 0)
    span_ns = (info.get('duration') or {}).get('nanoseconds')
    return total, (None if span_ns is None else int(span_ns) * 1e-9)
