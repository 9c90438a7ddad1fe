"""Generated docs tables (issue 15): the parameter table and the record table follow their one
source; a doc that disagrees with the declaration or the schema fails here."""
import pytest

from hydro_ftc import docs_tables
from hydro_ftc.core import topics
from hydro_ftc.core.params import SPECS


def test_generated_tables_are_current():
    assert docs_tables.stale() == [], 'run: .venv/bin/python -m hydro_ftc.docs_tables'


def test_architecture_lists_every_plant_truth_field():
    text = (docs_tables.ROOT / 'docs' / 'architecture.md').read_text()
    assert '`' + ','.join(topics.PLANT_TRUTH_FIELDS) + '`' in text
    assert len(topics.PLANT_TRUTH_FIELDS) == 23


def test_parameter_table_has_every_key_with_its_default():
    text = (docs_tables.ROOT / 'docs' / 'parameters.md').read_text()
    for key in SPECS:
        assert f'| `{key}` |' in text
    assert '| `detector.gap_holdoff_s` | float | 0.1 |' in text


def test_a_changed_declaration_makes_the_table_stale(tmp_path, monkeypatch):
    for rel in ('docs/parameters.md', 'docs/architecture.md'):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text((docs_tables.ROOT / rel).read_text())
    assert docs_tables.stale(tmp_path) == []
    monkeypatch.setitem(docs_tables.TABLES, 'records',
                        ('docs/architecture.md', lambda: docs_tables.record_table() + '\n| x |'))
    assert docs_tables.stale(tmp_path) == ['records (docs/architecture.md)']
    assert docs_tables.write(tmp_path) == ['records (docs/architecture.md)']
    assert docs_tables.stale(tmp_path) == []


def test_missing_markers_are_an_error():
    with pytest.raises(ValueError, match='markers'):
        docs_tables.render('no markers here', 'records', 'x')
