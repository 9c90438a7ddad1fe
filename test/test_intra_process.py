"""The intra-process bus (hydro_ftc/core/intra_process.py) without ROS: delivery in publish
order without re-entering a handler, the bounded drain, and a topic to DDS (for good) once a
subscriber outside the bus is matched."""
import pytest

from hydro_ftc.core import intra_process
from hydro_ftc.core.intra_process import IntraProcessBus


class Dds:
    """A topic's DDS side: the matched subscription count and what was sent."""

    def __init__(self, matched=0):
        self.matched, self.sent = matched, []

    def count(self):
        return self.matched

    def send(self, data):
        self.sent.append(data)


def callback(bus, fn):
    """``fn`` as a hosted node's guarded callback (InputGuard brackets it)."""
    def run(*args):
        bus.enter()
        try:
            return fn(*args)
        finally:
            bus.leave()
    return run


def test_publication_reaches_every_local_subscription_in_order_and_not_dds():
    bus = IntraProcessBus()
    got = []
    dds = Dds(matched=2)  # only the two local subscriptions are matched
    bus.subscribe('/s', callback(bus, lambda d: got.append(('a', d))))
    bus.subscribe('/s', callback(bus, lambda d: got.append(('b', d))))
    pub = bus.publisher('/s', dds.count, dds.send)
    pub.publish(b'1')
    pub.publish(b'2')
    assert got == [('a', b'1'), ('b', b'1'), ('a', b'2'), ('b', b'2')]
    assert dds.sent == []
    assert bus.counts()['/s'] == {'delivered': 4, 'from_dds': 0, 'published': 2,
                                  'sent_to_dds': 0}


def test_a_handler_that_publishes_is_not_reentered_and_order_is_kept():
    """The loop: state -> controller, detector; controller -> command -> plant -> state.
    Each handler runs to its end before the next delivery (as the executor runs callbacks)."""
    bus = IntraProcessBus()
    trace, active = [], set()
    dds = Dds()
    state = bus.publisher('/state', dds.count, dds.send)
    command = bus.publisher('/command', dds.count, dds.send)

    def node(name, fn):
        def handler(data):
            assert name not in active, f'{name} re-entered'
            active.add(name)
            trace.append((name, data))
            fn(data)
            active.discard(name)
        return callback(bus, handler)

    bus.subscribe('/state', node('controller', lambda d: command.publish(b'c' + d[1:])))
    bus.subscribe('/state', node('detector', lambda d: None))
    bus.subscribe('/command', node('plant', lambda d: state.publish(b's' + bytes(
        [d[1] + 1])) if d[1] < 3 else None))
    callback(bus, lambda: state.publish(b's\x00'))()  # the plant's first sample
    assert trace == [('controller', b's\x00'), ('detector', b's\x00'), ('plant', b'c\x00'),
                     ('controller', b's\x01'), ('detector', b's\x01'), ('plant', b'c\x01'),
                     ('controller', b's\x02'), ('detector', b's\x02'), ('plant', b'c\x02'),
                     ('controller', b's\x03'), ('detector', b's\x03'), ('plant', b'c\x03')]


def test_publications_inside_a_callback_wait_until_it_ends():
    bus = IntraProcessBus()
    got = []
    dds = Dds()
    bus.subscribe('/s', callback(bus, got.append))
    pub = bus.publisher('/s', dds.count, dds.send)

    def cb():
        pub.publish(b'x')
        assert got == []  # not delivered while the publishing callback runs
    callback(bus, cb)()
    assert got == [b'x']


def test_the_drain_yields_after_a_bounded_number_of_deliveries():
    scheduled = []
    bus = IntraProcessBus(batch=5, schedule=lambda: scheduled.append(1))
    got = []
    dds = Dds()
    pub = bus.publisher('/s', dds.count, dds.send)
    # a handler that publishes again: an endless chain without the bound
    bus.subscribe('/s', callback(bus, lambda d: (got.append(d), pub.publish(d + b'.'))))
    callback(bus, lambda: pub.publish(b'x'))()
    assert len(got) == 5 and scheduled == [1] and bus.pending() == 1
    bus.drain()  # the host's timer resumes it
    assert len(got) == 10 and scheduled == [1, 1]
    assert bus.yields == 2


def test_a_publication_outside_any_callback_is_drained_from_schedule():
    scheduled = []
    bus = IntraProcessBus(schedule=lambda: scheduled.append(1))
    got = []
    dds = Dds()
    bus.subscribe('/s', callback(bus, got.append))
    bus.publisher('/s', dds.count, dds.send).publish(b'x')
    assert got == [] and scheduled == [1]
    bus.drain()
    assert got == [b'x']


def test_an_exception_in_a_handler_leaves_the_bus_usable():
    bus = IntraProcessBus()
    got = []
    dds = Dds()

    def bad(data):
        if data == b'boom':
            raise RuntimeError('boom')
        got.append(data)
    bus.subscribe('/s', bad)
    pub = bus.publisher('/s', dds.count, dds.send)
    with pytest.raises(RuntimeError):
        pub.publish(b'boom')
    pub.publish(b'ok')
    assert got == [b'ok']



def test_the_match_count_is_asked_every_count_refresh_publications(monkeypatch):
    monkeypatch.setattr(intra_process, 'COUNT_REFRESH', 3)
    bus = IntraProcessBus()
    asked = []
    dds = Dds(matched=0)

    def count():
        asked.append(1)
        return dds.matched
    pub = bus.publisher('/s', count, dds.send)
    pub.publish(b'1')
    dds.matched = 1
    pub.publish(b'2')
    pub.publish(b'3')
    pub.publish(b'4')  # the first asked after the subscriber joined
    assert len(asked) == 2 and dds.sent == [b'4']



def test_batch_must_be_positive():
    with pytest.raises(ValueError, match='batch 0'):
        IntraProcessBus(batch=0)


def test_schedule_is_asked_once_until_the_drain_begins():
    scheduled = []
    bus = IntraProcessBus(schedule=lambda: scheduled.append(1))
    got = []
    dds = Dds()
    bus.subscribe('/s', callback(bus, got.append))
    pub = bus.publisher('/s', dds.count, dds.send)
    pub.publish(b'1')
    pub.publish(b'2')  # still waiting for the drain asked for: not asked again
    assert scheduled == [1]
    bus.drain()
    assert got == [b'1', b'2']
    pub.publish(b'3')
    assert scheduled == [1, 1]


def test_a_topic_goes_to_dds_for_good_once_an_outside_subscriber_is_matched(monkeypatch):
    monkeypatch.setattr(intra_process, 'COUNT_REFRESH', 1)
    bus = IntraProcessBus()
    got = []
    dds = Dds(matched=1)  # the local subscription alone
    local = bus.subscribe('/s', got.append)
    pub = bus.publisher('/s', dds.count, dds.send)
    pub.publish(b'1')
    assert dds.sent == [] and got == [b'1']
    dds.matched = 2  # `ros2 topic echo /s` joined
    pub.publish(b'2')
    assert dds.sent == [b'2'] and got == [b'1']  # the local one takes it from DDS now
    local.from_dds(b'2')
    dds.matched = 1  # it left: DDS still (the bus could overtake a copy still queued)
    pub.publish(b'3')
    assert dds.sent == [b'2', b'3'] and got == [b'1', b'2']
    assert bus.counts()['/s'] == {'delivered': 1, 'from_dds': 1, 'published': 3,
                                  'sent_to_dds': 2}


def test_pending_deliveries_go_before_the_first_dds_publication(monkeypatch):
    """Switched to DDS while the bus still holds older publications: those are delivered
    first (the drain runs before the executor takes the DDS copy of the newer one)."""
    monkeypatch.setattr(intra_process, 'COUNT_REFRESH', 1)
    bus = IntraProcessBus()
    got = []
    dds = Dds(matched=1)
    bus.subscribe('/s', callback(bus, got.append))
    pub = bus.publisher('/s', dds.count, dds.send)

    def cb():
        pub.publish(b'old')
        dds.matched = 2
        pub.publish(b'new')
        assert got == [] and dds.sent == [b'new']
    callback(bus, cb)()
    assert got == [b'old']


def test_message_objects_are_encoded_for_the_local_subscriptions():
    bus = IntraProcessBus()
    got = []
    dds = Dds(matched=1)
    bus.subscribe('/s', got.append)
    pub = bus.publisher('/s', dds.count, dds.send)
    pub.publish({'a': 1}, encode=lambda m: repr(m).encode())
    assert got == [b"{'a': 1}"] and dds.sent == []
