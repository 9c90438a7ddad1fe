"""Errors that help on the command line: "did you mean" for a mistyped option or command,
the scenarios there are for a scenario path that does not exist.

The hint itself is :func:`hydro_ftc.core.params.did_you_mean`, the one used for unknown
parameter keys (scenario files, ``--set``, campaign specs, node parameters), so every command
suggests the same way.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Iterable, List, NoReturn, Optional

from ..core.params import ParameterError, did_you_mean, package_root


class HintingParser(argparse.ArgumentParser):
    """ArgumentParser whose "unrecognized arguments" error names the closest option."""

    def error(self, message: str) -> NoReturn:
        if message.startswith('unrecognized arguments:'):
            options = [s for a in self._actions for s in a.option_strings]
            hints = []
            for token in message.split(':', 1)[1].split():
                if token.startswith('-'):
                    hint = did_you_mean(token.split('=', 1)[0], options)
                    if hint:
                        hints.append(f'{token}{hint}')
            if hints:
                message = f'{message} ({"; ".join(h.replace("; ", ": ", 1) for h in hints)})'
        self.print_usage(sys.stderr)
        self.exit(2, f'{self.prog}: error: {message}\n')


def command_hint(name: str, commands: Iterable[str]) -> str:
    """``"; did you mean 'simulate'?"`` for a mistyped command name (or '')."""
    return did_you_mean(name, list(commands))


def scenario_files(directory: Path) -> List[str]:
    """The scenario files under ``directory`` (relative paths, sorted; ``ideal/`` included)."""
    return sorted(str(p.relative_to(directory)) for p in directory.rglob('*.yaml'))


def check_scenario_path(text: str) -> Path:
    """``Path(text)`` if it is a file; else a ParameterError that lists the scenarios in the
    directory named (or the package's ``config/scenarios``) with the closest one."""
    path = Path(text)
    if path.is_file():
        return path
    if path.exists() and not path.is_dir():
        raise ParameterError(f'scenario {text}: is not a regular file (a FIFO, a device or a '
                             f'socket); give a .yaml scenario file')
    where: Optional[Path]
    if path.is_dir():
        where, what = path, 'is a directory, not a scenario file'
    else:
        where = path.parent if path.parent.is_dir() and str(path.parent) != '.' else None
        what = 'does not exist'
    if where is None or not scenario_files(where):
        try:
            where = package_root() / 'config' / 'scenarios'
        except FileNotFoundError:
            raise ParameterError(f'scenario {text}: {what}') from None
    names = scenario_files(where)
    bare = [n[:-len('.yaml')] for n in names]
    stem = path.name[:-len('.yaml')] if path.name.endswith('.yaml') else path.name
    close = did_you_mean(stem, bare)   # "; did you mean 'case1'?"
    hint = f"; did you mean {str(where / (close.split(chr(39))[1] + '.yaml'))!r}?" \
        if close else ''
    shown = ', '.join(bare[:30]) + (' ...' if len(bare) > 30 else '')
    raise ParameterError(f'scenario {text}: {what}{hint}; the scenarios in {where} are '
                         f'(.yaml): {shown}')
