"""Rebuild a bag from its ``.mcap`` (also one cut off mid-write) and summarise a bag (no ROS).

``hydro-ftc bag repair DIR``: scan the ``.mcap`` of ``DIR`` up to the last complete record
(:mod:`hydro_ftc.bag.scan`), by default rewrite it as a properly closed MCAP (chunks,
indexes, summary, footer, ``rosbag2`` metadata record; same chunk compression, same log and
publish times and sequence numbers) keeping the original as ``<name>.mcap.truncated``, and
write ``metadata.yaml``. Messages of the chunk that was open when the recorder died are lost;
everything in complete chunks is kept.

``hydro-ftc bag repair DIR --out OTHER_DIR`` leaves ``DIR`` untouched and writes the repaired
bag (clean ``.mcap`` + ``metadata.yaml``) to ``OTHER_DIR`` (which must not exist or be empty):
the way out when ``DIR`` is on a full disk. The run's ``params.yaml`` (beside ``DIR`` or in
it) is copied into ``OTHER_DIR``, so an analysis of the copy uses the run's parameters (the
bag's own ``/hydro/run_config`` messages are copied with the rest). A repair in place that
fails (e.g. no space left) removes its temporary ``DIR/.repair-tmp`` and leaves ``DIR`` as it was.

``hydro-ftc bag info DIR``: a ``ros2 bag info``-like summary, from ``metadata.yaml`` or, if
there is none, from a scan of the ``.mcap``.
"""
import argparse
import datetime
import errno
import glob
import os
import shutil
import tempfile
import sys
from typing import Any
from dataclasses import dataclass

from ..core.loader import describe
from .metadata import (METADATA_FILE, PARAMS_FILE, BagFormatError, TopicStats, build_metadata,
                       find_params_file, path_inside, read_metadata_file, write_metadata_file)
from .qos import normalize_profiles
from .scan import ScanState, scan
from .writer import BagWriteError, BagWriter
from mcap.records import Channel, Message, Schema

TRUNCATED_SUFFIX = '.truncated'
_TMP_DIR = '.repair-tmp'


class RepairError(OSError):
    """A repair that could not be written (the bag is left as it was); ``errno`` as OSError."""


def find_mcap(bag_dir: str | os.PathLike[str]) -> str:
    """Path of the one ``.mcap`` file of ``bag_dir`` (as listed in metadata.yaml if any).

    Every path is resolved inside ``bag_dir`` (a metadata.yaml naming ``../other.mcap`` or a
    link leading out is a BagFormatError: a repair never touches a file outside the bag).
    """
    if not os.path.isdir(bag_dir):
        raise FileNotFoundError(f'bag directory {bag_dir} does not exist')
    info = read_metadata_file(bag_dir)
    if info:
        source = os.path.join(bag_dir, METADATA_FILE)
        for rel in info['relative_file_paths']:
            candidate = path_inside(bag_dir, rel, source)
            if os.path.isfile(candidate):
                return candidate
    files = sorted(glob.glob(os.path.join(glob.escape(os.fspath(bag_dir)), '*.mcap')))
    if len(files) != 1:
        raise FileNotFoundError(f'expected exactly one .mcap file in {bag_dir}, found '
                                f'{len(files)}')
    return path_inside(bag_dir, os.path.basename(files[0]), bag_dir)


@dataclass
class RepairResult:
    """Outcome of :func:`repair`."""

    metadata: dict
    scan: ScanState
    rewritten: bool
    backup: str = ''


def _topic_from_channel(channel: Channel, schemas: dict[int, Schema], path: str) -> TopicStats:
    schema = schemas.get(channel.schema_id)
    try:
        profiles = normalize_profiles(channel.metadata.get('offered_qos_profiles'))
    except ValueError as exc:   # not YAML, an alias, not a profile: the file is damaged
        raise BagFormatError(f'{path}: channel {describe(channel.topic)}: {exc}') from None
    return TopicStats(
        name=channel.topic,
        type=schema.name if schema else '',
        offered_qos_profiles=profiles,
        type_description_hash=channel.metadata.get('topic_type_hash', ''),
        serialization_format=channel.message_encoding)


def _failed(exc: BaseException, where: Any, hint: str) -> RepairError:
    cause = exc.cause if isinstance(exc, BagWriteError) else exc
    code = getattr(cause, 'errno', None) or errno.EIO
    reason = os.strerror(code) if getattr(cause, 'errno', None) else str(cause)
    return RepairError(code, f'cannot write the repaired bag to {where}: {reason}{hint}')


def repair(bag_dir: str | os.PathLike[str], rewrite: bool = True, backup: bool = True,
           out_dir: str | os.PathLike[str] | None = None) -> RepairResult:
    """Write ``bag_dir/metadata.yaml`` from its ``.mcap``; see the module docstring.

    With ``rewrite`` a file that was not closed properly is replaced by a clean copy of its
    readable part (the original kept with suffix ``.truncated`` if ``backup``). A file that
    was closed properly is never rewritten. With ``out_dir`` the repaired bag (always a clean
    copy) goes there and ``bag_dir`` is only read. Returns a :class:`RepairResult`; raises
    :class:`RepairError` if the result cannot be written (nothing half-written is left).
    """
    bag_dir = os.path.abspath(bag_dir)
    path = find_mcap(bag_dir)
    probe = ScanState()
    for _ in scan(path, probe):
        pass
    if out_dir is not None:
        from ..output import OutputError, Staged
        params = find_params_file(bag_dir)
        try:
            with Staged(out_dir, 'bag', inputs=[bag_dir]) as stage:
                try:
                    info, state = _copy(path, str(stage.path), probe)
                    if params is not None:  # the run's parameters travel with the repaired bag
                        shutil.copyfile(params, os.path.join(stage.path, PARAMS_FILE))
                except BagWriteError as exc:
                    raise _failed(exc, os.path.abspath(out_dir), '') from exc
        except OutputError as exc:
            raise RepairError(errno.EEXIST, str(exc)) from None
        return RepairResult(info, state, rewritten=True)
    if not rewrite or probe.complete:
        try:
            return RepairResult(_metadata_from_scan(path), probe, rewritten=False)
        except OSError as exc:
            raise _failed(exc, bag_dir, '; repair into another directory with --out '
                                        'OTHER_DIR') from exc

    # a new name of its own (never a directory that was already there)
    tmp_dir = tempfile.mkdtemp(dir=bag_dir, prefix=_TMP_DIR + '.')
    try:
        info, state = _copy(path, tmp_dir, probe)
    except (BagWriteError, OSError) as exc:
        shutil.rmtree(tmp_dir, ignore_errors=True)
        raise _failed(exc, bag_dir, '; nothing was changed there; repair into another '
                                    'directory (on a disk with space) with --out '
                                    'OTHER_DIR') from exc
    saved = ''
    if backup:
        saved = path + TRUNCATED_SUFFIX
        os.replace(path, saved)
    os.replace(os.path.join(tmp_dir, os.path.basename(path)), path)
    os.replace(os.path.join(tmp_dir, METADATA_FILE), os.path.join(bag_dir, METADATA_FILE))
    shutil.rmtree(tmp_dir, ignore_errors=True)
    return RepairResult(info, state, rewritten=True, backup=saved)


def _remove(path: str) -> None:
    if os.path.isdir(path) and not os.path.islink(path):
        shutil.rmtree(path, ignore_errors=True)
    else:
        try:
            os.unlink(path)
        except OSError:
            pass


def _copy(path: str, dest_dir: str, probe: ScanState) -> tuple[dict, ScanState]:
    """Write the readable part of ``path`` as a clean bag in ``dest_dir``; (info, ScanState)."""
    state = ScanState()
    writer = BagWriter(dest_dir, compression=probe.compression or 'none',
                       file_name=os.path.basename(path),
                       custom_data={'repaired': 'true', 'repair_stop_reason': probe.stop_reason})
    schemas, channels = {}, {}
    try:
        for record in scan(path, state):
            if isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is not None and writer.has_topic(channel.topic):
                    writer.write(channel.topic, record.data, record.log_time,
                                 record.publish_time, record.sequence)
            elif isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
                if record.schema_id in schemas and not writer.has_topic(record.topic):
                    _declare(writer, record, schemas, path)  # (schemaless: not ROS)
    except BaseException:
        try:
            writer.close()
        except BagWriteError:
            pass
        raise
    return writer.close(), state


def _declare(writer: BagWriter, channel: Channel, schemas: dict[int, Schema], path: str
             ) -> None:
    """Declare ``channel`` in ``writer`` with the schema text and QoS found in the file."""
    topic = _topic_from_channel(channel, schemas, path)
    schema = schemas.get(channel.schema_id)
    writer.add_topic(topic.name, topic.type, topic.offered_qos_profiles,
                     message_definition=schema.data.decode('utf-8') if schema else '',
                     type_description_hash=topic.type_description_hash,
                     serialization_format=topic.serialization_format)


def _metadata_from_scan(path: str, write: bool = True) -> dict:
    """Metadata dict of an ``.mcap`` from a full scan; written to its directory if ``write``."""
    state = ScanState()
    schemas, channels, topics = {}, {}, {}
    start = end = None
    custom = {}
    for record in scan(path, state):
        if isinstance(record, Message):
            topics[channels[record.channel_id].topic].message_count += 1
            start = record.log_time if start is None else min(start, record.log_time)
            end = record.log_time if end is None else max(end, record.log_time)
        elif isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
            if record.topic not in topics:  # in registration order, like the writer
                topics[record.topic] = _topic_from_channel(record, schemas, path)
    if not state.complete:
        custom['repair_stop_reason'] = state.stop_reason
    info = build_metadata(os.path.basename(path), topics.values(), state.messages,
                          start or 0, end or 0, custom)
    if write:
        write_metadata_file(os.path.dirname(path), info)
    return info


def bag_info(bag_dir: str | os.PathLike[str]) -> tuple[dict, str]:
    """(metadata dict, source) where source is 'metadata.yaml' or 'scan'.

    The metadata is validated (:func:`~hydro_ftc.bag.metadata.validate_metadata`) and its
    message count checked against the statistics record of each properly closed ``.mcap``
    (:func:`check_counts`); a mismatch is a BagFormatError.
    """
    if not os.path.isdir(bag_dir):
        raise FileNotFoundError(f'bag directory {bag_dir} does not exist')
    info = read_metadata_file(bag_dir)
    if info is not None:
        check_counts(bag_dir, info)
        return info, 'metadata.yaml'
    return _metadata_from_scan(find_mcap(bag_dir), write=False), 'scan'


def check_counts(bag_dir: str | os.PathLike[str], info: dict) -> None:
    """Compare metadata.yaml's message counts with the ``.mcap`` files' own statistics.

    Raises BagFormatError when a closed file's statistics record disagrees (total or per
    topic); a file without statistics (not closed) is not checked here.
    """
    from mcap.reader import SeekingReader
    source = os.path.join(bag_dir, METADATA_FILE)
    total, per_topic, checked = 0, {}, True
    for rel in info['relative_file_paths']:
        path = path_inside(bag_dir, rel, source)
        if not os.path.isfile(path):
            raise BagFormatError(f'{source}: names {rel!r}, which does not exist')
        try:
            with open(path, 'rb') as stream:
                summary = SeekingReader(stream).get_summary()
        except Exception:  # noqa: BLE001 - no readable summary: nothing to compare with
            summary = None
        if summary is None or summary.statistics is None:
            checked = False
            continue
        total += summary.statistics.message_count
        for cid, n in summary.statistics.channel_message_counts.items():
            channel = summary.channels.get(cid)
            if channel is not None:
                per_topic[channel.topic] = per_topic.get(channel.topic, 0) + n
    if not checked:
        return
    if total != info['message_count']:
        raise BagFormatError(f'{source}: says {info["message_count"]} messages, the .mcap '
                             f'file(s) hold {total}; "hydro-ftc bag repair {bag_dir}" '
                             f'rewrites metadata.yaml from the .mcap')
    for entry in info['topics_with_message_count']:
        name = entry['topic_metadata']['name']
        if per_topic.get(name, 0) != entry['message_count']:
            raise BagFormatError(f'{source}: says {entry["message_count"]} messages on {name}, '
                                 f'the .mcap file(s) hold {per_topic.get(name, 0)}; '
                                 f'"hydro-ftc bag repair {bag_dir}" rewrites metadata.yaml')


def _fmt_time(ns: int) -> str:
    stamp = datetime.datetime.fromtimestamp(ns / 1e9, tz=datetime.timezone.utc)
    return f'{stamp:%b %d %Y %H:%M:%S}.{ns % 1_000_000_000:09d} UTC ({ns / 1e9:.9f})'


def _fmt_size(size: float) -> str:
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if size < 1024 or unit == 'GiB':
            return f'{size:.1f} {unit}' if unit != 'B' else f'{size} B'
        size /= 1024.0
    return str(size)


def format_info(bag_dir: str | os.PathLike[str], info: dict, source: str = '') -> str:
    """Text of a ``ros2 bag info``-like summary of ``info`` (the metadata dict)."""
    files = info.get('relative_file_paths') or []
    paths = [path_inside(bag_dir, f, os.path.join(bag_dir, METADATA_FILE)) for f in files]
    size = sum(os.path.getsize(p) for p in paths if os.path.isfile(p))
    start = info['starting_time']['nanoseconds_since_epoch']
    duration = info['duration']['nanoseconds']
    lines = [
        f'Files:             {"  ".join(files)}',
        f'Bag size:          {_fmt_size(size)}',
        f'Storage id:        {info.get("storage_identifier", "")}',
        f'ROS Distro:        {info.get("ros_distro", "")}',
        f'Duration:          {duration / 1e9:.9f}s',
        f'Start:             {_fmt_time(start)}',
        f'End:               {_fmt_time(start + duration)}',
        f'Messages:          {info["message_count"]}',
    ]
    topics = info.get('topics_with_message_count') or []
    for i, entry in enumerate(topics):
        meta = entry['topic_metadata']
        label = 'Topic information: ' if i == 0 else ' ' * 19
        lines.append(f'{label}Topic: {meta["name"]} | Type: {meta["type"]} | '
                     f'Count: {entry["message_count"]} | '
                     f'Serialization Format: {meta["serialization_format"]}')
    if not topics:
        lines.append('Topic information: ')
    if source == 'scan':
        reason = info.get('custom_data', {}).get('repair_stop_reason', '')
        lines.append(f'(no metadata.yaml: summary from a scan of the .mcap'
                     f'{"; stopped at " + reason if reason else ""}; run '
                     f'"hydro-ftc bag repair {bag_dir}")')
    return '\n'.join(lines)


def repair_main(argv: list[str] | None = None) -> int:
    """``hydro-ftc bag repair DIR``; returns the exit code."""
    parser = argparse.ArgumentParser(
        prog='hydro-ftc bag repair',
        description='Rebuild metadata.yaml (and a properly closed .mcap) of a bag whose '
                    'recorder died; messages in complete chunks are kept.')
    parser.add_argument('dir', metavar='DIR', help='bag directory holding one .mcap file')
    parser.add_argument('--no-rewrite', action='store_true',
                        help='only write metadata.yaml; leave a truncated .mcap as it is')
    parser.add_argument('--no-backup', action='store_true',
                        help=f'do not keep the original as <name>.mcap{TRUNCATED_SUFFIX}')
    parser.add_argument('--out', metavar='OTHER_DIR', default=None,
                        help='write the repaired bag to OTHER_DIR (new or empty) and leave DIR '
                             'untouched, e.g. when DIR is on a full disk')
    args = parser.parse_args(argv)
    try:
        result = repair(args.dir, rewrite=not args.no_rewrite, backup=not args.no_backup,
                        out_dir=args.out)
    except BagFormatError as exc:
        hint = ('; remove it and run "hydro-ftc bag repair" again to rebuild it from the .mcap'
                if METADATA_FILE in str(exc).split(':')[0] and 'outside' not in str(exc)
                else '')
        print(f'hydro-ftc bag repair: {exc}{hint}', file=sys.stderr)
        return 2
    except (OSError, ValueError) as exc:
        print(f'hydro-ftc bag repair: {exc}', file=sys.stderr)
        return 1
    state = result.scan
    print(f'{args.dir}: {"closed properly" if state.complete else "not closed"}; read '
          f'{state.messages} messages in {state.chunks} chunks, {state.valid_end} of '
          f'{state.file_size} bytes ({state.stop_reason})')
    if args.out:
        print(f'wrote the repaired bag to {args.out}; {args.dir} left as it was')
    elif result.rewritten:
        kept = f'; original kept as {result.backup}' if result.backup else ''
        print(f'rewrote the .mcap{kept}')
    print(f'wrote {os.path.join(args.out or args.dir, "metadata.yaml")}: '
          f'{result.metadata["message_count"]} messages')
    return 0


def info_main(argv: list[str] | None = None) -> int:
    """``hydro-ftc bag info DIR``; returns the exit code."""
    parser = argparse.ArgumentParser(prog='hydro-ftc bag info',
                                     description='Summarise a bag like "ros2 bag info".')
    parser.add_argument('dir', metavar='DIR', help='bag directory')
    args = parser.parse_args(argv)
    try:
        info, source = bag_info(args.dir)
        text = format_info(args.dir, info, source)
    except BagFormatError as exc:
        print(f'hydro-ftc bag info: {exc}', file=sys.stderr)
        return 2
    except (OSError, ValueError) as exc:
        print(f'hydro-ftc bag info: {exc}', file=sys.stderr)
        return 1
    print(text)
    return 0


__all__ = ['repair', 'repair_main', 'RepairError', 'info_main', 'bag_info', 'format_info',
           'find_mcap', 'RepairResult']
