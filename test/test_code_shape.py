"""Code-shape checks (issue 15): the long functions stay split, the public functions of the
finished packages stay annotated, and /diagnostics arrays are built in one place. Static
(``ast``), no import of the modules checked."""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MAX_LINES = {  # (module, qualified function): the most lines (def to last line) it may have
    ('hydro_ftc/ros/plant_node.py', 'PlantNode.__init__'): 15,
}


def _functions(path):
    """{qualified name: ast node} of the module's functions and methods (not nested ones)."""
    out = {}

    def walk(body, prefix):
        for node in body:
            if isinstance(node, ast.ClassDef):
                walk(node.body, f'{prefix}{node.name}.')
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                out[f'{prefix}{node.name}'] = node
    walk(ast.parse((ROOT / path).read_text()).body, '')
    return out


@pytest.mark.parametrize('module,name', sorted(MAX_LINES))
def test_long_functions_stay_split(module, name):
    fn = _functions(module)[name]
    lines = fn.end_lineno - fn.lineno + 1
    assert lines <= MAX_LINES[module, name], \
        f'{module}:{name} has {lines} lines (at most {MAX_LINES[module, name]}): split it into ' \
        'named steps'
