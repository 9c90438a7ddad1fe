"""The one way the project writes an output a user asked for (``--out`` of every command).

Rules (docs/security.md, "Outputs"), the same for analyze, bag export (every format),
compare, simulate, campaign, design-threshold, bag repair ``--out`` and run's record:

1. **Never onto or inside an input.** The inputs a command read (a bag directory, a
   parameter file, a spec, a scenario) are protected, and so are the files of the hydro-ftc
   run folder a bag lies in (:data:`RUN_FILES`: ``bag``, ``run.json``, ``params.yaml``,
   ``graph.yaml``, ``logs``); a new entry beside them (``RUN/report``) is fine.
2. **An existing entry is replaced only with ``--force``.** A directory output's entries
   (``metrics.json``, ``report.html``, ...) are the entries checked; anything else in the
   directory is left alone. A symbolic link as the output is refused (it would be followed).
3. **Staged, then published.** Everything is first written into a temporary file or
   directory created exclusively (``mkstemp`` / ``mkdtemp``: ``O_EXCL``, a new name, so
   nothing that was already there is followed, reused or deleted) in the output's own folder,
   then renamed into place; on every failure path the temporary is removed, so an output is
   either complete or absent.
4. **Write errors are one line** naming the output (:class:`OutputError`, exit status
   :data:`EXIT_OUTPUT`); a full disk or a read-only folder never blames the input.

Use::

    with Staged(out, 'dir', inputs=[bag_dir, params], force=args.force) as stage:
        write_json(stage.path / 'metrics.json', ...)   # stage.path: the temporary directory
    # stage.final(stage.path / 'report.html') -> the path it has once published
"""
from __future__ import annotations

import errno
import os
import shutil
import sys
import tempfile
from pathlib import Path
from types import TracebackType
from typing import Callable, Iterable, Literal

RUN_FILES = ('bag', 'run.json', 'params.yaml', 'graph.yaml', 'logs')
"""What a ``hydro-ftc run`` puts in its directory (what ``run --overwrite`` may remove)."""
RUN_FORMAT = 'hydro_ftc.run/1'
"""``run.json``'s ``format``: how a run folder this project wrote is recognised."""
EXIT_OUTPUT = 2
"""Exit status of a command whose output cannot be written (refused, or a write error)."""
STAGE_SUFFIX = '.partial'

Kind = Literal['file', 'dir', 'bag']


class OutputError(Exception):
    """An output cannot be written: one line naming it (exit status :data:`EXIT_OUTPUT`)."""


class DirClaim:
    """The exclusive claim of an output directory (its open, flock'ed descriptor): held by one
    process - the one writing there - until :meth:`release` or its death (the kernel drops the
    lock then, even on SIGKILL, so no stale claim is left; nothing is written for it)."""

    def __init__(self, path: Path, fd: int | None) -> None:
        self.path, self.fd = path, fd

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def claim_dir(out: str | os.PathLike[str], busy: str) -> DirClaim:
    """Create the directory ``out`` if needed and claim it (:class:`DirClaim`); a second
    claim while one is held raises :class:`OutputError` ``busy``. A path that is not a
    directory, or one that cannot be created or opened, raises :class:`OutputError` too."""
    import fcntl
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise OutputError(f'{path}: exists and is not a directory')
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    except OSError as exc:
        raise OutputError(f'{path}: cannot use it ({exc.strerror or exc})') from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        os.close(fd)
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
            raise OutputError(f'{path}: {busy}') from None
        raise OutputError(f'{path}: cannot claim it ({exc.strerror or exc})') from None
    return DirClaim(path, fd)


def _abs(path: str | os.PathLike[str]) -> Path:
    """``path`` absolute, its folder resolved and its last component kept as it is (a link
    stays a link, so it can be refused rather than followed)."""
    p = Path(os.path.abspath(os.fspath(path)))
    return p.parent.resolve() / p.name if p.name else p.resolve()


def _inside(path: Path, root: Path) -> bool:
    return path == root or root in path.parents


def run_folder_of(path: str | os.PathLike[str]) -> Path | None:
    """The hydro-ftc run folder ``path`` is (or lies in: ``RUN/bag``, ``RUN/bag/x.mcap``,
    ``RUN/params.yaml``), recognised by its ``run.json`` (:func:`is_run_record`); else None."""
    p = Path(path).resolve()
    for cand in (p, *p.parents)[:3]:
        if is_run_record(cand / 'run.json'):
            return cand
    return None


def is_run_record(path: str | os.PathLike[str]) -> bool:
    """True if ``path`` is a ``run.json`` written by ``hydro-ftc run``: a regular file (not a
    link) of at most 4 MiB holding a JSON object with ``format`` :data:`RUN_FORMAT`, or (runs
    before the format key) every key a run record has always had."""
    from .core.loader import load_json
    p = Path(path)
    try:
        if p.is_symlink() or not p.is_file():
            return False
        record = load_json(p, 'run record', limit=4 << 20)
    except (OSError, ValueError):
        return False
    if not isinstance(record, dict):
        return False
    if record.get('format') == RUN_FORMAT:
        return True
    return {'scenario', 'mode', 'domain_id', 'final_status', 'exit_codes',
            'plant_summary', 'node_summaries'} <= set(record)


def protected(inputs: Iterable[str | os.PathLike[str] | None]) -> list[Path]:
    """The paths no output may be written onto or into: each input, and the files of the run
    folder an input lies in."""
    out: list[Path] = []
    for item in inputs:
        if item is None:
            continue
        p = _abs(item)
        run = run_folder_of(p) if p.exists() else None
        if run is None and p.is_dir() and (p / 'bag').is_dir():
            run = p.resolve()  # a run folder given for its bag (analyze RUN): its files
        if run != p.resolve():  # a run folder itself: its files are the input, not all of it
            out.append(p)
            if p.is_symlink():
                out.append(p.resolve())
        if run is not None:
            out += [run / name for name in RUN_FILES]
        elif (p / 'metadata.yaml').is_file():  # a bag: the params.yaml read beside it
            out.append(p.parent / 'params.yaml')
    return out


def check_output(out: str | os.PathLike[str], kind: Kind,
                 inputs: Iterable[str | os.PathLike[str] | None] = (), force: bool = False,
                 entries: Iterable[str] = ()) -> Path:
    """Refuse (:class:`OutputError`) an output that breaks rules 1-2 of the module docstring;
    return its absolute path. ``entries``: the names a directory output will hold (those
    already there need ``force``)."""
    p = _abs(out)
    if p.is_symlink():
        raise OutputError(f'{out}: is a symbolic link; give the real path (an output is never '
                          f'written through a link)')
    for guarded in protected(inputs):
        if _inside(p, guarded) or (kind == 'dir' and _inside(guarded, p)
                                   and any(_inside(guarded, p / e) for e in entries)):
            raise OutputError(f'{out}: is an input of this command or lies in one '
                              f'({guarded}); choose another output')
    if kind == 'file':
        if p.is_dir():
            raise OutputError(f'{out}: is a directory; give a file name')
        if p.exists() and not force:
            raise OutputError(f'{out}: exists; pass --force to replace it')
    elif kind == 'bag':
        if p.is_dir() and not any(p.iterdir()):
            pass  # an empty directory is taken as new
        elif p.exists() and not force:
            raise OutputError(f'{out}: exists; pass --force to replace it, or choose a new '
                              f'directory')
        if p.exists() and not is_bag_dir(p):
            raise OutputError(f'{out}: exists and is not a bag directory (metadata.yaml and '
                              f'.mcap files only); it is not replaced')
    else:
        if p.exists() and not p.is_dir():
            raise OutputError(f'{out}: exists and is not a directory')
        taken = sorted(e for e in entries if os.path.lexists(p / e))
        if taken and not force:
            raise OutputError(f'{out}: already holds {", ".join(taken)}; pass --force to '
                              f'replace them (nothing else in it is touched), or choose '
                              f'another directory')
    if not p.parent.is_dir():
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f'{out}: cannot create its folder ({exc.strerror or exc})'
                              ) from None
    return p


def check_workdir(out: str | os.PathLike[str],
                  inputs: Iterable[str | os.PathLike[str] | None] = (),
                  entries: Iterable[str] = ()) -> Path:
    """A directory a command keeps working in across runs (a campaign's table, resumed):
    rule 1 of the module docstring, no link as the directory or as any of ``entries`` (they
    are appended to and rewritten in place); returns its absolute path."""
    p = check_output(out, 'dir', inputs, force=True)
    links = sorted(e for e in entries if os.path.islink(p / e))
    if links:
        raise OutputError(f'{out}: {", ".join(links)} is a symbolic link; an output is never '
                          f'written through a link')
    return p


def is_bag_dir(path: str | os.PathLike[str]) -> bool:
    """True if ``path`` is a directory (not a link) holding a ``metadata.yaml`` and nothing but
    regular bag files (``.mcap``, ``.db3``, ``.yaml``): what ``--force`` may replace whole."""
    p = Path(path)
    if p.is_symlink() or not p.is_dir() or not (p / 'metadata.yaml').is_file():
        return False
    return all(e.is_file() and not e.is_symlink()
               and e.suffix in ('.mcap', '.db3', '.yaml', '.zstd')
               for e in p.iterdir())


WRITE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EIO, errno.EROFS, errno.EACCES,
                          errno.EPERM, errno.EFBIG, errno.ENAMETOOLONG})
"""Error numbers that a failed write carries; an exception with one of them (an OSError, or a
wrapper such as :class:`hydro_ftc.bag.writer.BagWriteError`) raised while an output is staged
becomes :class:`OutputError`."""


def write_error(out: str | os.PathLike[str], exc: BaseException) -> OutputError:
    """The one-line error for an error met while writing ``out`` (no traceback, no input
    blamed)."""
    code = getattr(exc, 'errno', None)
    why = (getattr(exc, 'strerror', None) or (os.strerror(code) if code else None)
           or type(exc).__name__)
    hint = ' (disk full)' if code in (errno.ENOSPC, errno.EDQUOT) else ''
    return OutputError(f'{out}: cannot write it: {why}{hint}; nothing was written')


class Staged:
    """Stage an output and publish it when the ``with`` block ends without an error (rules 3-4
    of the module docstring). ``path`` is the temporary file or directory to write to; an
    OSError raised in the block (ENOSPC, EACCES, ...) leaves as :class:`OutputError`."""

    def __init__(self, out: str | os.PathLike[str], kind: Kind,
                 inputs: Iterable[str | os.PathLike[str] | None] = (), force: bool = False,
                 entries: Iterable[str] = ()) -> None:
        self.inputs = list(inputs)
        self.entries = list(entries)
        self.kind: Kind = kind
        self.force = force
        self.given = out
        self.out = check_output(out, kind, self.inputs, force, self.entries)
        self.path = self.out  # replaced by the temporary in __enter__
        self.published: list[str] = []

    def __enter__(self) -> 'Staged':
        prefix = f'.{self.out.name}.'
        try:
            if self.kind == 'file':
                fd, tmp = tempfile.mkstemp(dir=self.out.parent, prefix=prefix,
                                           suffix=STAGE_SUFFIX)
                os.close(fd)
            else:
                tmp = tempfile.mkdtemp(dir=self.out.parent, prefix=prefix, suffix=STAGE_SUFFIX)
        except OSError as exc:
            raise write_error(self.given, exc) from None
        self.path = Path(tmp)
        return self

    def final(self, staged: str | os.PathLike[str]) -> Path:
        """Where ``staged`` (the temporary or a path in it) is once published."""
        rel = os.path.relpath(staged, self.path)
        return self.out if rel == '.' else self.out / rel

    def discard(self) -> None:
        """Remove the temporary (only what this object created)."""
        if self.path == self.out:
            return
        if self.kind != 'file':
            shutil.rmtree(self.path, ignore_errors=True)
        else:
            try:
                os.unlink(self.path)
            except OSError:
                pass

    def __exit__(self, typ: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc is not None:
            self.discard()
            if getattr(exc, 'errno', None) in WRITE_ERRNOS:
                raise write_error(self.given, exc) from None
            return None
        try:
            self._publish()
        except OutputError:
            self.discard()
            raise
        except OSError as err:
            self.discard()
            raise write_error(self.given, err) from None
        return None

    def _publish(self) -> None:
        if self.kind == 'file':
            self._publish_file(self.path, self.out)
            self.published = [self.out.name]
            return
        names = sorted(os.listdir(self.path))
        if self.kind == 'bag':
            self._publish_bag()
            self.published = names
            return
        if not os.path.lexists(self.out):
            try:
                os.rename(self.path, self.out)
                self.published = names
                return
            except OSError as exc:
                if exc.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                    raise
        check_output(self.given, 'dir', self.inputs, self.force, names)
        for name in names:
            src, dst = self.path / name, self.out / name
            if src.is_dir() and os.path.isdir(dst) and not os.path.islink(dst):
                old = Path(tempfile.mkdtemp(dir=self.path, prefix='.replaced.'))
                os.rename(dst, old / name)
                os.rename(src, dst)
            else:
                self._publish_file(src, dst)
        os.rmdir(self.path) if not os.listdir(self.path) else shutil.rmtree(self.path)
        self.published = names

    def _publish_bag(self) -> None:
        """The staged directory becomes ``out`` whole; an existing bag there (``force``,
        checked again now) is moved aside first and removed after."""
        if not os.path.lexists(self.out) or (self.out.is_dir() and not self.out.is_symlink()
                                             and not any(self.out.iterdir())):
            os.rename(self.path, self.out)  # onto nothing or an empty directory
            return
        check_output(self.given, 'bag', self.inputs, self.force)
        trash = Path(tempfile.mkdtemp(dir=self.out.parent, prefix=f'.{self.out.name}.',
                                      suffix='.replaced'))
        os.rename(self.out, trash / self.out.name)
        try:
            os.rename(self.path, self.out)
        except OSError:
            os.rename(trash / self.out.name, self.out)
            os.rmdir(trash)
            raise
        shutil.rmtree(trash, ignore_errors=True)

    def _publish_file(self, src: Path, dst: Path) -> None:
        if self.force:
            if os.path.isdir(dst) and not os.path.islink(dst):
                raise OutputError(f'{dst}: is a directory; not replaced by a file')
            os.replace(src, dst)
            return
        try:  # no-clobber: a file that appeared meanwhile is not replaced
            os.link(src, dst, follow_symlinks=False)
        except FileExistsError:
            raise OutputError(f'{dst}: appeared while the output was written; pass --force '
                              f'to replace it') from None
        except OSError as exc:  # a file system without hard links
            if exc.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK):
                raise
            if os.path.lexists(dst):
                raise OutputError(f'{dst}: exists; pass --force to replace it') from None
            os.rename(src, dst)
            return
        os.unlink(src)


def publish_report(prog: str, out: str | os.PathLike[str],
                   write: Callable[[Path], Path | None],
                   inputs: Iterable[str | os.PathLike[str] | None] = (), force: bool = False,
                   entries: Iterable[str] = ()) -> Staged | None:
    """The report directory of analyze, compare and simulate: ``write(staged dir)`` (returns
    the report's path, or None without one) inside a :class:`Staged` directory output, then
    ``report: PATH`` and ``metrics: PATH`` on stderr as published. A refusal or write error is
    printed as ``PROG: ...``; then None is returned (exit status :data:`EXIT_OUTPUT`)."""
    try:
        with Staged(out, 'dir', inputs, force, entries) as stage:
            report = write(stage.path)
    except OutputError as exc:
        print(f'{prog}: {exc}', file=sys.stderr)
        return None
    if report is not None:
        print(f'report: {stage.final(report)}', file=sys.stderr)
    print(f'metrics: {stage.out / "metrics.json"}', file=sys.stderr)
    return stage


def write_text(out: str | os.PathLike[str], text: str,
               inputs: Iterable[str | os.PathLike[str] | None] = (),
               force: bool = False) -> Path:
    """One text file written by the rules above (fsync'ed before it is published)."""
    with Staged(out, 'file', inputs, force) as stage:
        with open(stage.path, 'w', encoding='utf-8') as stream:
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())
    return stage.out


__all__ = ['EXIT_OUTPUT', 'WRITE_ERRNOS', 'OutputError', 'RUN_FILES', 'RUN_FORMAT', 'Staged',
           'check_output', 'check_workdir', 'publish_report',
           'is_bag_dir', 'is_run_record', 'protected', 'run_folder_of', 'write_error', 'write_text']
