"""hydro_ftc/core/topics.py: the one schema of the per-sample records. Each record is declared
once, as a NamedTuple class; the record type's fields, the layouts, the trace and the docs
table derive from it (until issue 30 a second copy of every class, for the type checker, was
held equal to the field lists by a test)."""
from typing import NamedTuple

import pytest

from hydro_ftc.core import topics


class _Good(NamedTuple):
    """A record."""

    sample: float
    t_s: float
    y_m: float


class _NoKey(NamedTuple):
    t_s: float
    sample: float


class _IntField(NamedTuple):
    sample: float
    t_s: float
    count: int


def test_a_record_type_takes_its_fields_and_description_from_its_class():
    rec = topics.RecordType('x', '/x', _Good)
    assert rec.fields == ('sample', 't_s', 'y_m') and rec.values_fields == ('y_m',)
    assert rec.record is _Good and rec.doc == 'A record.' and rec.index('y_m') == 2
    assert topics.STATE_RECORD.record is topics.StateRecord
    assert topics.STATE_FIELDS == topics.StateRecord._fields


def test_a_record_class_without_the_key_or_with_a_non_float_field_is_refused():
    with pytest.raises(ValueError, match=r"^bad: fields must start with \('sample', 't_s'\)"):
        topics.RecordType('bad', '/bad', _NoKey)
    with pytest.raises(ValueError, match="^ints: field 'count' is int; every field is a float"):
        topics.RecordType('ints', '/ints', _IntField)


def test_every_record_class_is_a_module_level_name_of_topics():
    """numba's on-disk cache pickles the record classes by module and name."""
    for rec in topics.RECORDS:
        cls = rec.record
        assert cls.__module__ == 'hydro_ftc.core.topics'
        assert getattr(topics, cls.__name__) is cls, rec.name


def test_run_status_text_round_trip_and_what_is_not_a_json_object():
    """The run status (core.topics.RUN_STATUS): its JSON text and the dict a reader makes of it;
    text that is not a JSON object is state ``invalid`` with the text."""
    text = topics.run_status_json('done', run_id='ab', last_sample=9)
    assert text == '{"last_sample": 9, "run_id": "ab", "state": "done"}'
    assert topics.parse_run_status(text) == {'state': 'done', 'run_id': 'ab', 'last_sample': 9}
    for bad in ('not json', '[1, 2]', '3', ''):
        assert topics.parse_run_status(bad) == {'state': 'invalid', 'text': bad}
