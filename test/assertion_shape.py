"""Static check of the test suite's assertions (issue 33), called by test/test_code_shape.py.

A test function must be able to fail on the behaviour it names. This checker (``ast``, no
import of the files checked) refuses a ``test_*`` function of ``test/test_*.py`` that

* asserts nothing: no ``assert`` statement, no ``pytest.raises`` / ``pytest.warns`` block, no
  call of an asserting helper; or
* asserts only weakly: every assertion it makes is one of the WEAK shapes below, on a value
  the test could know exactly (a count, a size, a detection time).

WEAK shapes (each side of an ``and``, and ``all(...)`` / ``any(...)`` over such a shape, too):
``x >= 0``, ``x > 0``, ``x != 0``, ``x is not None``, ``x != None``, ``len(x) > 0``, and a bare
``assert x`` of a name, attribute or subscript (truthiness). Such an assert next to a real one
is fine: only a test with nothing else is refused.

What counts as an assertion besides ``assert``:

* a ``with pytest.raises(...)`` / ``pytest.warns(...)`` block, or ``pytest.raises`` /
  ``pytest.fail`` called directly;
* a call of a function named in ASSERTING_HELPERS (library assertions: ``np.testing``);
* a call of a function of the suite (any ``test/*.py`` module, nested functions of the test
  included) that itself asserts - it gets the strength of its own assertions.

A test whose value really cannot be known (a wall-clock count, a benchmark's figure) may be
named in ALLOWED with the reason; keep that list short.
"""
from __future__ import annotations

import ast
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Tuple

ASSERTING_HELPERS = frozenset({
    # numpy.testing (np.testing.assert_*): raise AssertionError on a mismatch
    'assert_array_equal', 'assert_allclose', 'assert_array_almost_equal', 'assert_equal',
    'assert_array_less', 'assert_almost_equal',
})
RAISING_CONTEXTS = frozenset({'raises', 'warns', 'deprecated_call'})   # pytest.<name>(...)
ALLOWED: Dict[Tuple[str, str], str] = {
    # (file, test function): why it has no assertion, or its value cannot be known to the test
    ('test_cdr.py', 'test_random_bytes_raise_only_cdr_error'):
        'fuzz (hypothesis): it fails when a decoder raises anything but CdrError',
    ('test_cdr.py', 'test_corrupted_messages_raise_only_cdr_error'):
        'fuzz (hypothesis): it fails when a decoder raises anything but CdrError',
}

STRONG, WEAK, NONE = 2, 1, 0


def _is_zero(node: ast.AST) -> bool:
    return isinstance(node, ast.Constant) and not isinstance(node.value, bool) and \
        node.value in (0, 0.0)


def _is_none(node: ast.AST) -> bool:
    return isinstance(node, ast.Constant) and node.value is None


def weak_test(node: ast.AST) -> bool:
    """The expression of an ``assert`` is one of the WEAK shapes."""
    if isinstance(node, ast.BoolOp) and isinstance(node.op, ast.And):
        return all(weak_test(v) for v in node.values)
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and \
            node.func.id in ('all', 'any') and len(node.args) == 1 and \
            isinstance(node.args[0], (ast.GeneratorExp, ast.ListComp)):
        return weak_test(node.args[0].elt)
    if isinstance(node, (ast.Name, ast.Attribute, ast.Subscript)):
        return True
    if isinstance(node, ast.Compare) and len(node.ops) == 1:
        op, right = node.ops[0], node.comparators[0]
        if isinstance(op, (ast.GtE, ast.Gt, ast.NotEq)) and _is_zero(right):
            return True
        if isinstance(op, (ast.IsNot, ast.NotEq)) and _is_none(right):
            return True
    return False


def _called_name(call: ast.Call) -> Optional[str]:
    func = call.func
    if isinstance(func, ast.Name):
        return func.id
    if isinstance(func, ast.Attribute):
        return func.attr
    return None


def _is_pytest_call(call: ast.AST, names: Iterable[str]) -> bool:
    return isinstance(call, ast.Call) and isinstance(call.func, ast.Attribute) and \
        isinstance(call.func.value, ast.Name) and call.func.value.id == 'pytest' and \
        call.func.attr in names


class _Strength(ast.NodeVisitor):
    """The strongest assertion found in one function body (nested functions included)."""

    def __init__(self, known: Dict[str, int]) -> None:
        self.known = known
        self.level = NONE

    def _raise(self, level: int) -> None:
        self.level = max(self.level, level)

    def visit_Assert(self, node: ast.Assert) -> None:
        self._raise(WEAK if weak_test(node.test) else STRONG)
        self.generic_visit(node)

    def visit_With(self, node: ast.With) -> None:
        if any(_is_pytest_call(item.context_expr, RAISING_CONTEXTS) for item in node.items):
            self._raise(STRONG)
        self.generic_visit(node)

    def visit_Call(self, node: ast.Call) -> None:
        name = _called_name(node)
        if _is_pytest_call(node, RAISING_CONTEXTS | {'fail'}) or name in ASSERTING_HELPERS:
            self._raise(STRONG)
        elif name is not None and name in self.known:
            self._raise(self.known[name])
        self.generic_visit(node)


def _functions(tree: ast.Module) -> List[Tuple[str, ast.AST]]:
    """(name, node) of every function and method of a module, nested ones included."""
    return [(n.name, n) for n in ast.walk(tree)
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]


def helper_strengths(trees: Iterable[ast.Module]) -> Dict[str, int]:
    """{function name: strength} of every non-test function of the suite that asserts (by
    name: a name defined twice gets the weaker strength), to a fixed point (helpers calling
    helpers)."""
    funcs = [(name, node) for tree in trees for name, node in _functions(tree)
             if not name.startswith('test_')]
    known: Dict[str, int] = {}
    while True:
        found: Dict[str, int] = {}
        for name, node in funcs:
            v = _Strength(known)
            for stmt in node.body:  # type: ignore[attr-defined]
                v.visit(stmt)
            found[name] = min(found.get(name, STRONG), v.level)
        new = {k: v for k, v in found.items() if v > NONE}
        if new == known:
            return known
        known = new


def test_functions(tree: ast.Module) -> List[ast.AST]:
    """The module's test functions (module level, and methods of ``Test*`` classes)."""
    out: List[ast.AST] = []
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and \
                node.name.startswith('test_'):
            out.append(node)
        elif isinstance(node, ast.ClassDef) and node.name.startswith('Test'):
            out += [n for n in node.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))
                    and n.name.startswith('test_')]
    return out


def refusals(test_dir: Path, sources: Optional[Dict[str, str]] = None) -> List[str]:
    """'file:line name: why' of every test function this checker refuses. ``sources``
    ({file name: text}) replaces reading ``test_dir`` (for the checker's own tests)."""
    if sources is None:
        sources = {p.name: p.read_text(encoding='utf-8') for p in sorted(test_dir.glob('*.py'))}
    trees = {name: ast.parse(text) for name, text in sources.items()}
    known = helper_strengths(trees.values())
    out = []
    for name, tree in sorted(trees.items()):
        if not name.startswith('test_'):
            continue
        for fn in test_functions(tree):
            if (name, fn.name) in ALLOWED:  # type: ignore[attr-defined]
                continue
            v = _Strength(known)
            for stmt in fn.body:  # type: ignore[attr-defined]
                v.visit(stmt)
            if v.level == NONE:
                out.append(f'{name}:{fn.lineno} {fn.name}: asserts nothing')  # type: ignore
            elif v.level == WEAK:
                out.append(f'{name}:{fn.lineno} {fn.name}: only >= 0 / > 0 / is not None '  # type: ignore
                           'style assertions')
    return out
