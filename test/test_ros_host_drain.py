"""hydro_ftc/ros/host.py's drain: the recorder's bag is closed once it has written nothing
but /diagnostics for the quiet time, counted from its last write - not from the stop."""
import time

import pytest

from hydro_ftc.bag.writer import BagWriter
from hydro_ftc.core.topics import DIAGNOSTICS
from hydro_ftc.ros import host

QUIET_S = 0.05


class FakeBag:
    """``last_write_s`` of a bag, and the messages written (``counts``)."""

    def __init__(self, last_write_ago_s):
        self.counts = {'/hydro/state': 10, DIAGNOSTICS: 3}
        self.at = {'/hydro/state': time.monotonic() - last_write_ago_s}

    def write(self, topic):
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.at[topic] = time.monotonic()

    def last_write_s(self, skip=None):
        return max(t for name, t in self.at.items() if name != skip)


class FakeTicker:
    """Each spin: ``on_spin(n)`` (n = spins so far), then a short sleep (a tick)."""

    def __init__(self, on_spin=lambda n: None):
        self.spins, self.on_spin = 0, on_spin

    def spin(self, executor):
        self.spins += 1
        self.on_spin(self.spins)
        time.sleep(QUIET_S / 5)


@pytest.fixture(autouse=True)
def rclpy_ok(monkeypatch):
    monkeypatch.setattr(host.rclpy, 'ok', lambda: True)


def drain(bag, ticker):
    recorder = type('Recorder', (), {'bag': bag})()
    host.drain(None, recorder, ticker, quiet_s=QUIET_S, limit_s=60.0)


def test_a_recorder_quiet_since_before_the_stop_closes_after_one_spin():
    ticker = FakeTicker()
    drain(FakeBag(last_write_ago_s=10 * QUIET_S), ticker)
    assert ticker.spins == 1


def test_what_is_waiting_is_taken_and_then_quiet_is_waited_for():
    """Writes in the first spins (the executor takes what was waiting): the drain goes on
    until the quiet time has passed after the last of them."""
    bag = FakeBag(last_write_ago_s=10 * QUIET_S)
    ticker = FakeTicker(lambda n: bag.write('/hydro/state') if n <= 4 else None)
    drain(bag, ticker)
    assert bag.counts['/hydro/state'] == 14
    assert ticker.spins > 4 + 1                  # quiet waited for after the 4th spin's write
    assert time.monotonic() - bag.at['/hydro/state'] >= QUIET_S


def test_diagnostics_do_not_hold_the_drain():
    bag = FakeBag(last_write_ago_s=10 * QUIET_S)
    ticker = FakeTicker(lambda n: bag.write(DIAGNOSTICS))
    drain(bag, ticker)
    assert ticker.spins == 1


def test_the_bag_writer_knows_its_last_write_per_topic(tmp_path):
    with BagWriter(tmp_path / 'b') as bag:
        assert bag.last_write_s() == float('-inf')
        bag.add_topic('/hydro/state', 'std_msgs/msg/Float64MultiArray')
        bag.add_topic(DIAGNOSTICS, 'diagnostic_msgs/msg/DiagnosticArray')
        before = time.monotonic()
        bag.write('/hydro/state', b'\x00\x01\x00\x00', 1)
        state_at = bag.last_write_s()
        assert state_at >= before
        bag.write_many(DIAGNOSTICS, [b'\x00\x01\x00\x00'], [2])
        assert bag.last_write_s(skip=DIAGNOSTICS) == state_at
        assert bag.last_write_s() >= state_at
