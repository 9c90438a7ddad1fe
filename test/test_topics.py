"""hydro_ftc/core/topics.py: the one schema of the per-sample records."""
import ast
from pathlib import Path

from hydro_ftc.core import topics

TOPICS_PY = Path(topics.__file__)


def _type_checking_classes():
    """``{class name: [(field, annotation), ...]}`` of the NamedTuples in topics.py's
    ``if TYPE_CHECKING:`` block (what mypy sees instead of the classes made at run time)."""
    tree = ast.parse(TOPICS_PY.read_text(encoding='utf-8'))
    block = next(node for node in tree.body if isinstance(node, ast.If)
                 and isinstance(node.test, ast.Name) and node.test.id == 'TYPE_CHECKING'
                 and any(isinstance(b, ast.ClassDef) for b in node.body))
    return {cls.name: [(a.target.id, ast.unparse(a.annotation)) for a in cls.body
                       if isinstance(a, ast.AnnAssign)]
            for cls in block.body if isinstance(cls, ast.ClassDef)}


def test_record_types_of_the_type_checker_equal_the_schema():
    """Each record class mypy checks against has the schema's fields in the schema's order,
    all floats, and there is one for every record (a field added to the schema and not to the
    type checker's class, or the other way round, fails here)."""
    seen = _type_checking_classes()
    expected = {type(rec.record(*([0.0] * len(rec.fields)))).__name__: rec
                for rec in topics.RECORDS}
    assert set(seen) == set(expected)
    for name, rec in expected.items():
        assert [f for f, _ in seen[name]] == list(rec.fields), name
        assert {a for _, a in seen[name]} == {'float'}, name
        assert getattr(topics, name) is rec.record  # the run-time class of the same name
