"""The one reader of every file the project reads (no ROS import).

Scenarios, campaign specs, ``params.yaml``, the defaults file, a bag's ``metadata.yaml``,
``run.json``, a campaign's ``results.schema.json`` / ``campaign.json``: each goes through
:func:`read_input` and then :func:`load_yaml` / :func:`load_json` (YAML text that is not a
file - a ``--set`` value, the QoS string of a bag's channel - through :func:`yaml_document`).
What they guarantee:

* **A regular file under a size limit.** The file is opened without blocking (a FIFO does not
  hang the command), must be a regular file (not a directory, FIFO or device such as
  ``/dev/zero``) and at most ``limit`` bytes (:data:`MAX_INPUT_BYTES`, 1 MiB, unless the
  caller gives its own: a bag's metadata 16 MiB); at most ``limit + 1`` bytes are ever read.
* **No YAML aliases.** A document in which one node is used twice (``&anchor`` ... ``*alias``,
  merge keys ``<<: *x`` too) is refused before any Python value is built, naming the line of
  the anchored node. Refused rather than capped: no file the project reads needs one - the
  scenarios and specs are written by hand, the project's own writers build every value
  afresh (its bags and params.yaml are read back through here in the tests), and rosbag2
  0.26.5 (Jazzy) builds every node of a metadata.yaml afresh in its
  ``YAML::convert<...>::encode`` functions, while yaml-cpp's emitter writes an anchor only
  for a node referenced twice (``NodeEvents::IsAliased``) - and a refusal costs nothing to
  decide, where a cap needs a number and still lets a 500-byte file expand 10^8-fold.
  Without aliases a document has at most about as many values as its bytes, so the size
  limit bounds the memory too. Nesting deeper than libyaml's 1000 levels (or the
  constructor's recursion) is refused as well. ROS 2 itself refuses aliases in a parameter
  file (rcl_yaml_param_parser: "Will not support aliasing at line N"), so a scenario with
  one could not be given to a node with ``--params-file`` anyway.
* **One-line errors that quote nothing.** Every failure is one line naming the file and what
  is allowed; it never contains the file's text. :func:`describe` is how a value is shown in
  an error: a short scalar as itself, anything else by its type and size.

The YAML is read as ROS 2 reads parameter files: ``1e5`` is a float (YAML 1.2), and a key
given twice in one mapping is an error (PyYAML would keep the last one silently).
"""
from __future__ import annotations

import json
import os
import re
import stat
from pathlib import Path
from typing import Any, Type, Union

import yaml

MAX_INPUT_BYTES = 2 ** 20
"""Largest scenario, spec, params or JSON file read (1 MiB; a scenario is ~1-3 KiB)."""


class InputError(ValueError):
    """A file cannot be read as the input it should be (the default error class)."""


class AliasRefused(yaml.YAMLError):
    """A YAML document uses an alias (``*name``): refused, see the module docstring."""

    def __init__(self, mark: Any) -> None:
        self.problem = (f'an alias (*name) repeats the value anchored at line {mark.line + 1}, '
                        f'column {mark.column + 1}; YAML aliases and merge keys are not '
                        f'allowed: write the value out')
        super().__init__(self.problem)
        self.problem_mark = None
        self.context = None


class _Resolver(yaml.resolver.Resolver):
    """Resolver that reads ``1e5`` / ``2.0e8`` as floats (YAML 1.2, as ROS 2 does)."""


_Resolver.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'''^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+][0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$''', re.X),
    list('-+0123456789.'))


class _Constructor(yaml.constructor.SafeConstructor):
    """SafeConstructor that rejects a key given twice in one mapping."""

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            seen = {}
            for key_node, _ in node.value:
                if key_node.tag == 'tag:yaml.org,2002:merge':
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    hash(key)
                except TypeError:
                    continue  # the base class reports unhashable keys
                if key in seen:
                    raise yaml.constructor.ConstructorError(
                        'while constructing a mapping', node.start_mark,
                        f'found duplicate key {describe(key)} (first at line '
                        f'{seen[key].line + 1})', key_node.start_mark)
                seen[key] = key_node.start_mark
        return super().construct_mapping(node, deep=deep)


class _PyLoader(yaml.reader.Reader, yaml.scanner.Scanner, yaml.parser.Parser,
                yaml.composer.Composer, _Constructor, _Resolver):
    def __init__(self, stream: str) -> None:
        yaml.reader.Reader.__init__(self, stream)
        yaml.scanner.Scanner.__init__(self)
        yaml.parser.Parser.__init__(self)
        yaml.composer.Composer.__init__(self)
        _Constructor.__init__(self)
        _Resolver.__init__(self)


_Loader: Type[Any] = _PyLoader
if getattr(yaml, '__with_libyaml__', False):   # libyaml: faster, the same documents (tested)
    from yaml.cyaml import CParser

    class _CLoader(CParser, _Constructor, _Resolver):  # type: ignore[misc]
        def __init__(self, stream: str) -> None:
            CParser.__init__(self, stream)
            _Constructor.__init__(self)
            _Resolver.__init__(self)

    _Loader = _CLoader


def _refuse_aliases(root: Any) -> None:
    """Raise :class:`AliasRefused` if any node of the composed graph is reached twice (an
    alias composes to the anchored node object itself, so nothing is expanded here)."""
    seen: set[int] = set()
    stack = [root]
    while stack:
        node = stack.pop()
        if id(node) in seen:
            raise AliasRefused(node.start_mark)
        seen.add(id(node))
        if isinstance(node, yaml.SequenceNode):
            stack.extend(node.value)
        elif isinstance(node, yaml.MappingNode):
            for key, value in node.value:
                stack.extend((key, value))


def yaml_document(text: str) -> Any:
    """The value of one YAML document (see the module docstring for what is refused).

    Raises ``yaml.YAMLError`` (:class:`AliasRefused` for an alias) for anything it cannot
    read: also for a duplicate key, an integer of more than 4300 digits and nesting too deep.
    """
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _refuse_aliases(node)
        return loader.construct_document(node)
    except (ValueError, OverflowError) as exc:  # e.g. int('9' * 5000)
        raise yaml.YAMLError(f'unreadable value: {str(exc)[:80]}') from None
    except RecursionError:
        raise yaml.YAMLError('nested too deeply') from None
    finally:
        loader.dispose()


def yaml_reason(exc: BaseException) -> str:
    """One-line reason of a YAML error (problem and position, without the source excerpt)."""
    problem = getattr(exc, 'problem', None)
    mark = getattr(exc, 'problem_mark', None)
    if problem is None:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return first[:200]
    where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark is not None else ''
    context = getattr(exc, 'context', None)
    return f'{context + ": " if context else ""}{problem}{where}'


_KINDS = {stat.S_IFDIR: 'a directory', stat.S_IFIFO: 'a FIFO', stat.S_IFCHR: 'a device',
          stat.S_IFBLK: 'a device', stat.S_IFSOCK: 'a socket'}


def _size_text(n: int) -> str:
    return f'{n // 2 ** 20} MiB' if n >= 2 ** 20 and n % 2 ** 20 == 0 else \
        f'{n // 1024} KiB' if n >= 1024 and n % 1024 == 0 else f'{n} bytes'


def read_input(path: Union[str, 'os.PathLike[str]'], what: str = 'file',
               limit: int = MAX_INPUT_BYTES, error: Type[Exception] = InputError) -> bytes:
    """The bytes of ``path``: a regular file of at most ``limit`` bytes, else ``error`` (one
    line naming the file, what it is and the limit). ``what`` names the expected input in
    the message ("scenario file", "campaign spec", ...)."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, 'O_NONBLOCK', 0) | os.O_CLOEXEC)
    except OSError as exc:
        raise error(f'{path}: cannot read: {exc.strerror or exc}') from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = _KINDS.get(stat.S_IFMT(st.st_mode), 'not a regular file')
            raise error(f'{path}: cannot read: it is {kind}, not a {what} (a regular file)')
        if st.st_size > limit:
            raise error(f'{path}: {st.st_size:,} bytes; a {what} may have at most '
                        f'{_size_text(limit)}')
        chunks, total = [], 0
        while total <= limit:   # a file that grows while it is read is cut at limit + 1
            chunk = os.read(fd, limit + 1 - total)
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
    except OSError as exc:
        raise error(f'{path}: cannot read: {exc.strerror or exc}') from None
    finally:
        os.close(fd)
    if total > limit:
        raise error(f'{path}: more than {_size_text(limit)}; a {what} may have at most '
                    f'{_size_text(limit)}')
    return b''.join(chunks)


def _text(path: Any, data: bytes, error: Type[Exception]) -> str:
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError as exc:
        line = data.count(b'\n', 0, exc.start) + 1
        raise error(f'{path}: not UTF-8 text: byte {data[exc.start]:#04x} at line {line} '
                    f'(byte offset {exc.start}); save the file as UTF-8') from None


def load_yaml(path: Union[str, 'os.PathLike[str]'], what: str = 'YAML file',
              limit: int = MAX_INPUT_BYTES, error: Type[Exception] = InputError) -> Any:
    """The YAML document of the file ``path`` (:func:`read_input`, UTF-8,
    :func:`yaml_document`); any failure is one line of ``error`` naming the file."""
    text = _text(path, read_input(path, what, limit, error), error)
    try:
        return yaml_document(text)
    except yaml.YAMLError as exc:
        raise error(f'{path}: not valid YAML: {yaml_reason(exc)}') from None


def load_json(path: Union[str, 'os.PathLike[str]'], what: str = 'JSON file',
              limit: int = MAX_INPUT_BYTES, error: Type[Exception] = InputError) -> Any:
    """The JSON document of the file ``path`` (:func:`read_input`, UTF-8); any failure is
    one line of ``error`` naming the file and the position."""
    text = _text(path, read_input(path, what, limit, error), error)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f'{path}: not valid JSON: {exc.msg} at line {exc.lineno}, column '
                    f'{exc.colno}') from None
    except RecursionError:
        raise error(f'{path}: not valid JSON: nested too deeply') from None
    except ValueError:   # an integer of more than 4300 digits
        raise error(f'{path}: not valid JSON: a number is too long') from None


_NAME = re.compile(r'[A-Za-z0-9_./~*\[\]-]{1,80}\Z')


def describe_key(key: object) -> str:
    """How an error shows a mapping key of a file: quoted if it looks like a name (a parameter,
    a node, a dotted spec key such as ``grid.fault.ct[0]``), else only its length - a line of
    a file that is not YAML at all (``/etc/shadow`` parses as keys) is content, not a name."""
    if isinstance(key, str):
        return repr(key) if _NAME.match(key) else \
            f'<a key of {len(key)} characters that is not a name>'
    return describe(key)


def describe(value: object, limit: int = 60) -> str:
    """How an error shows ``value``: a short scalar as its ``repr`` (one line, at most
    ``limit`` characters), a longer string by its length, a huge integer by its digit count,
    a list or mapping by its type and length - never its items (an expanded or huge value
    must not become the error)."""
    if isinstance(value, dict):
        return f'a mapping of {len(value)} key{"s" * (len(value) != 1)}'
    if isinstance(value, (list, tuple, set)):
        return f'a list of {len(value)} item{"s" * (len(value) != 1)}'
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10 ** 40:
        try:
            digits = str(len(str(abs(value))))
        except ValueError:   # more than sys.get_int_max_str_digits()
            digits = f'~{int(abs(value).bit_length() * 0.30103) + 1}'
        return f'{"-" if value < 0 else ""}<{digits}-digit integer>'
    if isinstance(value, (str, bytes)) and len(value) > limit - 2:
        return f'a string of {len(value)} characters'
    if value is None or isinstance(value, (bool, int, float, str, bytes)):
        text = repr(value)
    elif isinstance(value, Path):
        text = repr(str(value))
    else:
        text = f'a {type(value).__name__}'
    return text if len(text) <= limit else text[:limit - 3] + '...'

