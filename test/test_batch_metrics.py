"""The metrics of the campaign path (hydro_ftc/core/metrics.py) after issue 32's speed-ups: the
same numbers as the general code they shortcut."""
import numpy as np
from hypothesis import given, settings, strategies as st

from hydro_ftc.core.metrics import _ffill


def ffill_reference(values, known, carry):
    """The forward fill, one entry at a time (the definition of metrics._ffill)."""
    out, last = [], carry
    for v, k in zip(values, known):
        if k:
            last = v
        out.append(last)
    return np.array(out, dtype=float), last


floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(floats, st.booleans()), min_size=1, max_size=40), floats,
       st.booleans())
def test_ffill_equals_the_one_by_one_fill(rows, carry, all_known):
    """Every entry known (what a compiled or simulated trace gives: the shortcut that skips the
    index arithmetic) and partly known, against the fill one entry at a time: the same values
    (NaN where NaN) and the same carry."""
    values = np.array([v for v, _ in rows], dtype=float)
    known = np.array([True if all_known else k for _, k in rows])
    got, got_carry = _ffill(values, known, carry)
    want, want_carry = ffill_reference(values, known, carry)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got_carry, want_carry)
    assert got is not values   # a copy: the caller's column is not aliased
