"""The input rules of hydro_ftc.core.traffic without ROS: windows that follow the receiver's
progress, one copy per sample, the run's traffic verdict, the recorder's own copies of
/hydro/residual told from another publisher's (:class:`OwnCopies`)."""
import pytest

from hydro_ftc.bag.cdr import encode_float64
from hydro_ftc.core.engine import InvalidRecord
from hydro_ftc.core.traffic import (REALTIME_SLACK_S, SETTLING_SAMPLES, OwnCopies,
                                    SampleLedger, WallClockSample, traffic_report, window)

T = 1e-3


def kind(fn):
    with pytest.raises(InvalidRecord) as info:
        fn()
    return info.value.kind


def test_a_second_copy_is_a_duplicate_if_equal_and_a_conflict_if_not():
    led = SampleLedger('state')
    window(led, 5, (5.0, 0.005, 1.0), 5, 5)
    led.accept(5, (5.0, 0.005, 1.0))
    assert kind(lambda: window(led, 5, (5.0, 0.005, 1.0), 6, 6)) == 'duplicate'
    assert kind(lambda: window(led, 5, (5.0, 0.005, 2.0), 6, 6)) == 'conflict'
    # even inside the window (lockstep: a buffered state waiting for its flag)
    assert kind(lambda: window(led, 5, (5.0, 0.005, 2.0), 5, 5)) == 'conflict'
    assert kind(lambda: window(led, 3, (3.0, 0.003, 1.0), 6, 6)) == 'stale'
    assert kind(lambda: window(led, 7, (7.0, 0.007, 1.0), 6, 6)) == 'window'
    window(led, 6, (6.0, 0.006, 1.0), 6, None)  # no upper bound yet


def feed(wall, k0, n, t0=100.0, latency=2e-4):
    """Samples k0..k0+n-1 delivered ``latency`` after their due time t0 + k T."""
    for k in range(k0, k0 + n):
        now = t0 + k * T + latency
        assert wall.bound(k, now) >= k
        wall.observe(k, now)
    return t0 + (k0 + n) * T


def test_the_realtime_window_follows_the_wall_clock_sample_not_a_60_s_span():
    wall = WallClockSample(T)
    wall.observe_status(0, 100.0)
    now = feed(wall, 0, SETTLING_SAMPLES + 10)
    k_now = SETTLING_SAMPLES + 10
    hi = wall.latest(now)
    assert k_now <= hi <= k_now + round(REALTIME_SLACK_S / T) + 1
    assert wall.bound(k_now + 50_000, now) < k_now + 50_000   # issue 14 case 1: rejected
    assert wall.bound(k_now + 59_000, now) < k_now + 59_000   # case 2
    # the plant skipping ticks or stalling: its samples jump with the wall clock, accepted
    later = now + 0.35
    assert wall.bound(k_now + 349, later) >= k_now + 349


def test_before_any_sample_the_run_status_bounds_the_window():
    wall = WallClockSample(T)
    assert wall.latest(5.0) is None
    wall.observe_status(2000, 5.0)
    assert 2000 + 2000 <= wall.latest(5.0) <= 2000 + 2001
    assert wall.latest(6.0) >= 2000 + 3000


def test_a_late_first_second_is_re_anchored_by_two_samples_not_by_one():
    """Every early sample 0.2 s late: after settling the window is too tight for on-time
    samples; one on-time sample is rejected, the next re-anchors."""
    wall = WallClockSample(T)
    wall.observe_status(0, 100.0)
    now = feed(wall, 0, SETTLING_SAMPLES + 5, latency=0.2)
    k = SETTLING_SAMPLES + 5 + 200  # on time now
    wall.observe_status(k - 100, now - 0.1)
    assert wall.bound(k, now) < k                       # rejected (one sample)
    assert wall.bound(k + 1, now + T) >= k + 1          # follows directly: re-anchored
    wall.observe(k + 1, now + T)
    assert wall.bound(k + 2, now + 2 * T) >= k + 2
    assert wall.reanchored == 1
    # a lone stray in the loose range does not re-anchor
    assert wall.bound(k + 900, now + 3 * T) < k + 900
    assert wall.bound(k + 3, now + 4 * T) >= k + 3


def test_traffic_report_flags_any_rejected_input_or_stray_publisher():
    clean = traffic_report({'rejected_inputs': {}, 'stray_publishers': {}},
                           {'controller': {'rejected_inputs': {}}, 'detector': None})
    assert clean['contaminated'] is False and clean['text'] == ''
    bad = traffic_report({'rejected_inputs': {}},
                         {'controller': {'rejected_inputs': {'/hydro/state window': 1},
                                         'stray_publishers': {'/hydro/state': ['/intruder']}}})
    assert bad['contaminated'] is True
    assert bad['rejected_inputs'] == {'controller': {'/hydro/state window': 1}}
    assert '/intruder' in bad['text'] and 'window=1' in bad['text']
    only_seen = traffic_report({'stray_publishers': {'/hydro/command': ['/x']}}, {})
    assert only_seen['contaminated'] is True


# --- the run token (issue 14: a stray copy of the current sample changes nothing) ---------

def test_run_token_is_32_bits_of_the_run_id_and_never_zero():
    from hydro_ftc.core.traffic import NO_TOKEN, run_token
    assert run_token('deadbeef' + '0' * 24) == 0xDEADBEEF
    assert run_token('00000000' + 'f' * 24) == 1 != NO_TOKEN
    with pytest.raises(ValueError):
        run_token('not-hex!')


def test_a_message_without_the_runs_token_is_foreign_whatever_its_values():
    """The receiver's codec accepts only its run's token - on the fast path and on the slow
    one (another writer's bytes) - and says which token came; values are never returned."""
    from hydro_ftc.bag import cdr
    from hydro_ftc.core import topics
    fields = topics.STATE_FIELDS
    values = (7.0, 0.007, 0.1, -0.2, 3.5, 2.1e7, 1.9e6, 1e-4, 6.0)
    mine = cdr.RawCodec(fields, token=0x1234)
    sender = cdr.RawCodec(fields, token=0x1234)
    assert mine.decode(sender.encode(*values)) == values and mine.fallbacks == 0
    for token in (0, 0x1235):  # a plain node / an old bag; another run
        other = cdr.RawCodec(fields, token=token).encode(*values)
        with pytest.raises(cdr.ForeignRunToken) as info:
            mine.decode(other)
        assert info.value.token == token and info.value.values == values
    # the same through the generic encoder (another writer's bytes: the slow path)
    with pytest.raises(cdr.ForeignRunToken):
        mine.decode(cdr.encode_rows(fields, [values], batched=False, token=7))
    assert mine.decode(cdr.encode_rows(fields, [values], batched=False, token=0x1234)) == values
    # a receiver that does not know its run yet accepts any token
    anyone = cdr.RawCodec(fields, token=None)
    assert anyone.decode(cdr.RawCodec(fields, token=99).encode(*values)) == values
    assert anyone.fallbacks == 0
    anyone.set_token(99)
    with pytest.raises(cdr.ForeignRunToken):
        anyone.decode(mine.encode(*values))


def test_bags_with_tokens_read_in_bulk_and_say_each_messages_token():
    import numpy as np

    from hydro_ftc.bag import cdr
    from hydro_ftc.core import topics
    fields = topics.COMMAND_FIELDS
    payloads = [cdr.RawCodec(fields, token=t).encode(float(k), k * 1e-3, 0.5)
                for k, t in enumerate((0, 5, 5, 0xFFFFFFFF))]
    values, ok, tokens = cdr.decode_rows_bulk(payloads, fields, tokens=True)
    assert ok.all() and list(tokens) == [0, 5, 5, 0xFFFFFFFF]
    assert np.array_equal(values[:, 0], [0, 1, 2, 3])
    got, rows = cdr.decode_rows(payloads[1], fields)  # the slow path reads them too
    assert got == fields and rows[0][0] == 1.0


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


def test_own_copies_match_the_oldest_held_copy_and_keep_arrival_order():
    own = OwnCopies()
    for t, v in enumerate((7.0, 1.0, 7.0, 2.0, 7.0)):
        own.on_direct(b(v), t)
    own.on_log([])                       # the held ones are now one log message old
    for t, v in enumerate((7.0, 3.0), start=5):
        own.on_direct(b(v), t)
    # 7.0 logged twice: the two oldest copies are the graph's (arrivals 0 and 2), the third
    # (arrival 4) and the unmatched 1.0, 2.0 are foreign, returned in arrival order
    assert own.on_log([b(7.0), b(7.0), b(2.0)]) == [(b(1.0), 1), (b(7.0), 4)]
    assert own.close() == [(b(7.0), 5), (b(3.0), 6)]
