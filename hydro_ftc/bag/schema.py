"""``ros2msg`` schema text and type description hash of a ROS 2 message type (no ROS import).

The text is what rosbag2's ``LocalMessageDefinitionSource`` writes into an MCAP Schema record
and what Foxglove and PlotJuggler parse: the type's own ``.msg`` file verbatim, then for every
message type it depends on (recursively, depth first, each type once) a line of 80 ``=``, a line
``MSG: pkg/Type`` and that type's ``.msg`` text.

Definitions are read from ``<prefix>/share/<pkg>/msg/<Type>.msg`` for every prefix in
``AMENT_PREFIX_PATH`` and then ``sys.prefix`` (the project venv installs the PyPI ROS wheels
there). The type description hash (``RIHS01_...``, REP 2011) is read from the ``<Type>.json``
file that ``rosidl_generator_type_description`` installs next to the ``.msg`` file: it is the
hash the ROS 2 middleware itself advertises, so no recomputation is needed. If the JSON file
is missing the hash is the empty string (rosbag2 accepts that).
"""
import functools
import os
import re
import sys
from pathlib import Path

from ..core.loader import load_json

SEPARATOR = '=' * 80
"""Line between the definitions of a schema text (rosbag2 / ROS 1 convention)."""

PRIMITIVE_TYPES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring',
))

_NAME_RE = re.compile(r'^([A-Za-z][A-Za-z0-9_]*)/(?:(msg)/)?([A-Za-z][A-Za-z0-9_]*)$')


class DefinitionNotFoundError(LookupError):
    """No ``.msg`` file for a type in any searched prefix."""


def split_type_name(type_name: str) -> tuple[str, str]:
    """``'std_msgs/msg/Bool'`` or ``'std_msgs/Bool'`` -> ``('std_msgs', 'Bool')``."""
    match = _NAME_RE.match(type_name.strip())
    if not match:
        raise ValueError(f'not a message type name: {type_name!r} (expected pkg/msg/Type)')
    return match.group(1), match.group(3)


def full_type_name(type_name: str) -> str:
    """Normalise a type name to the ``pkg/msg/Type`` form rosbag2 stores."""
    package, name = split_type_name(type_name)
    return f'{package}/msg/{name}'


def share_prefixes() -> list[str]:
    """Install prefixes searched for ``share/<pkg>/msg`` (AMENT_PREFIX_PATH, then sys.prefix)."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    seen = []
    for prefix in prefixes:
        if prefix not in seen:
            seen.append(prefix)
    return seen


def _interface_file(type_name: str, suffix: str) -> Path | None:
    package, name = split_type_name(type_name)
    for prefix in share_prefixes():
        candidate = Path(prefix, 'share', package, 'msg', name + suffix)
        if candidate.is_file():
            return candidate
    return None


@functools.lru_cache(maxsize=None)
def msg_text(type_name: str) -> str:
    """The verbatim text of the ``.msg`` file of ``type_name``."""
    path = _interface_file(type_name, '.msg')
    if path is None:
        raise DefinitionNotFoundError(
            f'no .msg definition for {type_name} under share/ of {share_prefixes()}')
    return path.read_text(encoding='utf-8')


def msg_dependencies(text: str, package: str) -> list[str]:
    """Message types a ``.msg`` text uses, as ``pkg/Type`` in order of first use.

    Constants and primitive (also bounded-string and array) fields are skipped; an unqualified
    type refers to ``package``.
    """
    deps = []
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        field_type = line.split()[0]
        field_type = field_type.split('[', 1)[0].split('<=', 1)[0]
        if field_type in PRIMITIVE_TYPES:
            continue
        parts = field_type.split('/')
        if len(parts) == 1:
            dep = f'{package}/{parts[0]}'
        else:
            dep = f'{parts[0]}/{parts[-1]}'
        if dep not in deps:
            deps.append(dep)
    return deps


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """Full ``ros2msg`` schema text of ``type_name`` with all dependencies appended."""
    seen = set()

    def expand(name: str) -> str:
        package, _ = split_type_name(name)
        text = msg_text(name)
        parts = [text]
        for dep in msg_dependencies(text, package):
            if dep in seen:
                continue
            seen.add(dep)
            parts.append(f'\n{SEPARATOR}\nMSG: {dep}\n')
            parts.append(expand(dep))
        return ''.join(parts)

    package, name = split_type_name(type_name)
    seen.add(f'{package}/{name}')
    return expand(type_name)


@functools.lru_cache(maxsize=None)
def type_description_hash(type_name: str) -> str:
    """The ``RIHS01_...`` hash of ``type_name`` from its installed ``.json``; '' if unknown."""
    path = _interface_file(type_name, '.json')
    if path is None:
        return ''
    try:
        hashes = load_json(path, 'interface description').get('type_hashes', [])
    except (ValueError, AttributeError):   # InputError: unreadable, too large, not JSON
        return ''
    wanted = full_type_name(type_name)
    for entry in hashes:
        if entry.get('type_name') == wanted:
            return entry.get('hash_string', '')
    return ''
