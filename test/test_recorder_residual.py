"""The recorder writes /hydro/residual from the detector status log (lockstep): the Float64
bytes of the status rows' residual column, and, beside the log, another publisher's messages on
the topic told from the detector's own copies (:class:`recorder_node.OwnCopies`)."""
import numpy as np

from hydro_ftc.bag.cdr import encode_float64
from hydro_ftc.ros.recorder_node import OwnCopies, float64_messages


def test_float64_messages_are_the_detectors_bytes():
    values = np.array([0.0, -1.5e-7, 3.25, np.inf, 1e300])
    assert float64_messages(values) == [encode_float64(float(v)) for v in values]
    assert float64_messages(np.empty(0)) == []


def b(v):
    return encode_float64(v)


def test_direct_copies_of_logged_values_are_not_written_twice():
    own = OwnCopies()
    for v in (1.0, 2.0, 3.0):  # the detector's copies come first, the log later
        own.on_direct(b(v), int(v))
    assert own.on_log([b(1.0), b(2.0)]) == []
    assert own.on_log([b(3.0), b(4.0)]) == []
    own.on_direct(b(4.0), 4)   # a copy after its log message: matched too
    assert own.on_log([]) == [] and own.close() == []


def test_unmatched_direct_messages_are_foreign_after_two_log_messages():
    own = OwnCopies()
    own.on_direct(b(1.0), 1)
    own.on_direct(b(99.0), 7)  # another publisher's
    own.on_direct(b(1.0), 8)   # equal to a logged value, but one copy per value is the graph's
    assert own.on_log([b(1.0)]) == []
    assert own.on_log([]) == [(b(99.0), 7), (b(1.0), 8)]
    own.on_direct(b(5.0), 9)
    assert own.close() == [(b(5.0), 9)]


def test_a_logged_value_matches_a_late_copy_only_for_two_log_messages():
    own = OwnCopies()
    assert own.on_log([b(2.0)]) == []   # no direct copy (e.g. before the subscription)
    own.on_log([])
    own.on_log([])
    own.on_direct(b(2.0), 3)            # now another publisher's: kept
    own.on_log([])
    assert own.on_log([]) == [(b(2.0), 3)]
