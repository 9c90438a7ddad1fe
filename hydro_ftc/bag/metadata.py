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
"""
import os
from dataclasses import dataclass, field

import yaml

from .qos import normalize_profiles

VERSION = 9
ROS_DISTRO = 'jazzy'
METADATA_FILE = 'metadata.yaml'
TOP_KEY = 'rosbag2_bagfile_information'
MCAP_METADATA_NAME = 'rosbag2'


@dataclass
class TopicStats:
    """One topic of a bag and what was written on it (times in ns since the epoch)."""

    name: str
    type: str
    offered_qos_profiles: list = field(default_factory=list)
    type_description_hash: str = ''
    serialization_format: str = 'cdr'
    message_count: int = 0


def build_metadata(file_name, topics, message_count, start_ns, end_ns, custom_data=None):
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


def dump_inner(info):
    """YAML text of the inner dict (the MCAP ``rosbag2`` record's ``serialized_metadata``)."""
    return yaml.safe_dump(info, default_flow_style=False, sort_keys=False)


def write_metadata_file(bag_dir, info):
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


def read_metadata_file(bag_dir):
    """The inner dict of ``bag_dir/metadata.yaml``, or None if there is none."""
    path = os.path.join(bag_dir, METADATA_FILE)
    if not os.path.isfile(path):
        return None
    with open(path, encoding='utf-8') as stream:
        return (yaml.safe_load(stream) or {}).get(TOP_KEY)
