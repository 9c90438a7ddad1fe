"""Count annotated public functions per package of hydro_ftc (no import, ``ast`` only).

    .venv/bin/python tools/annotation_coverage.py [PACKAGE ...]   # default: every package

A function is *public* when its name and every enclosing class name have no leading
underscore (``__init__`` of a public class counts: it is how the class is called) and it is
not nested in another function; it is *annotated* when its return and every parameter but
``self``/``cls`` carry an annotation. Prints ``package annotated/total percent`` and, with
``--missing``, the functions that are not. ``test/test_code_shape.py`` asserts 100 % for the
packages mypy.ini holds to ``disallow_untyped_defs``.
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path
from typing import Iterator, List, Tuple

ROOT = Path(__file__).resolve().parent.parent / 'hydro_ftc'
PACKAGES = ('core', 'ros', 'analysis', 'campaign', 'app', 'bag')


def _is_public(name: str) -> bool:
    return name == '__init__' or not name.startswith('_')


def _annotated(fn: ast.FunctionDef | ast.AsyncFunctionDef, method: bool) -> bool:
    a = fn.args
    params = a.posonlyargs + a.args + a.kwonlyargs
    if method and params and params[0].arg in ('self', 'cls'):
        params = params[1:]
    params = params + [p for p in (a.vararg, a.kwarg) if p is not None]
    return fn.returns is not None and all(p.annotation is not None for p in params)


def public_functions(path: Path) -> Iterator[Tuple[str, bool]]:
    """(qualified name, annotated) of every public function or method of one module."""
    tree = ast.parse(path.read_text(), str(path))

    def walk(body: List[ast.stmt], prefix: str, in_class: bool) -> Iterator[Tuple[str, bool]]:
        for node in body:
            if isinstance(node, ast.ClassDef) and not node.name.startswith('_'):
                yield from walk(node.body, f'{prefix}{node.name}.', True)
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                if _is_public(node.name) and not (node.name == '__init__' and not in_class):
                    yield f'{prefix}{node.name}', _annotated(node, in_class)
    yield from walk(tree.body, '', False)


def coverage(package: str) -> Tuple[int, int, List[str]]:
    """(annotated, total, names of the unannotated) over the package's modules."""
    done = total = 0
    missing = []
    for path in sorted((ROOT / package).rglob('*.py')):
        for name, ok in public_functions(path):
            total += 1
            done += ok
            if not ok:
                missing.append(f'{path.relative_to(ROOT.parent)}:{name}')
    return done, total, missing


def main(argv: List[str]) -> int:
    show = '--missing' in argv
    packages = [a for a in argv if not a.startswith('--')] or list(PACKAGES)
    for package in packages:
        done, total, missing = coverage(package)
        pct = 100.0 * done / total if total else 100.0
        print(f'{package:10s} {done:4d}/{total:<4d} {pct:5.1f} %')
        if show:
            for name in missing:
                print(f'    {name}')
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
