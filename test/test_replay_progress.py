"""What a person sees while ``hydro-ftc replay --publish`` runs (issue 16 A, "progress on all
long work"): what it waits for, how far it is, how long is left - on stderr, like ``run``,
``analyze`` and ``campaign``; ``--quiet`` leaves only the closing line. (main aa8fed8 printed
nothing between the domain line and "published N messages".) The live path is covered by
test_analysis_ros.py::test_replay_publish_delivers_the_recorded_bytes."""
import io

import pytest

from analysis_helpers import write_run
from hydro_ftc.app import replay as replay_cli
from hydro_ftc.app.progress import PublishProgress
from hydro_ftc.bag import metadata
from hydro_ftc.ros import bag_player
from hydro_ftc.core.params import load_scenario, with_overrides
from hydro_ftc.core.simulator import simulate


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def _progress(**kw):
    out, clock = io.StringIO(), Clock()
    return PublishProgress(stream=out, clock=clock, **kw), out, clock


def test_publish_progress_says_what_it_waits_for_how_far_and_how_long():
    p, out, clock = _progress(total=270_000, span_s=30.0, rate=1.0)
    p.waiting(2, 6, 0.0, 1.0)
    p.start(['/hydro/residual'], 6, 1.0)
    lines = out.getvalue().splitlines()
    assert lines[0] == ('hydro-ftc replay: waiting for subscribers (DDS discovery, at most 1 s): '
                        '2 of 6 topics have one after 0.0 s')
    assert '5 of 6 topics have a subscriber after 1.0 s; none on /hydro/residual' in lines[1]
    assert '--wait-s waits longer' in lines[1]
    assert lines[1].endswith('publishing 270,000 messages over 30.00 s of recorded time at 1x '
                             '(about 30 s)')
    clock.t += 1.0
    p.update(9_000, 1.0)                       # not due yet (every 2 s off a terminal)
    assert len(out.getvalue().splitlines()) == 2
    clock.t += 1.5
    p.update(22_500, 2.5)
    last = out.getvalue().splitlines()[-1]
    assert last == ('hydro-ftc replay: 22,500 of 270,000 messages (8.3 %), t = 2.50 of 30.00 s '
                    'of the bag, 9,000 msg/s, 1.00x, ETA 28 s')
    clock.t += 0.5
    p.finish(24_000, 3.0, interrupted=True)
    assert out.getvalue().splitlines()[-1] == (
        'hydro-ftc replay: interrupted after publishing 24,000 messages (t = 3.00 of 30.00 s of '
        'the bag) in 3.0 s')


def test_publish_progress_every_topic_matched_slow_machine_and_no_metadata():
    p, out, clock = _progress(total=1000, span_s=10.0, rate=2.0)
    p.start([], 3, 0.4)
    assert 'every topic (3) has a subscriber after 0.4 s; publishing 1,000 messages over ' \
        '10.00 s of recorded time at 2x (about 5 s)' in out.getvalue()
    clock.t += 4.0                      # a machine that only keeps up with 1x: ETA from that
    p.update(400, 4.0)
    assert out.getvalue().splitlines()[-1].endswith('1.00x, ETA 6 s')
    q, out2, clock2 = _progress(total=None, span_s=None)
    q.start([], 1, 0.0)
    clock2.t += 2.0
    q.update(50, 1.0)
    assert out2.getvalue().splitlines()[-1] == ('hydro-ftc replay: 50 messages, t = 1.00 s of '
                                                'the bag, 25 msg/s, 0.50x')


def test_quiet_leaves_only_the_closing_line():
    p, out, clock = _progress(total=10, span_s=1.0, quiet=True)
    p.waiting(0, 1, 0.0, 1.0)
    p.start(['/x'], 1, 1.0)
    clock.t += 5.0
    p.update(5, 0.5)
    p.finish(10, 1.0)
    assert out.getvalue() == ('hydro-ftc replay: published 10 messages (t = 1.00 of 1.00 s of '
                              'the bag) in 5.0 s\n')
    assert '--quiet' in replay_cli._parser().format_help()


def test_a_terminal_gets_one_line_rewritten_in_place():
    class Tty(io.StringIO):
        def isatty(self):
            return True
    out, clock = Tty(), Clock()
    p = PublishProgress(total=100, span_s=1.0, stream=out, clock=clock)
    p.start([], 1, 0.0)
    for k in range(1, 5):
        clock.t += 0.5
        p.update(10 * k, 0.1 * k)
    text = out.getvalue()
    assert text.count('\n') == 1 and text.count('\r') == 5     # the start line, then in place
    p.finish(100, 1.0)
    assert out.getvalue().endswith('\rhydro-ftc replay: published 100 messages (t = 1.00 of '
                                   '1.00 s of the bag) in 2.0 s\x1b[K\n')


@pytest.fixture(scope='module')
def bag(scenarios_dir, tmp_path_factory):
    scen = with_overrides(load_scenario(scenarios_dir / 'case2.yaml'), {'sim.duration_s': 0.5})
    trace, _ = simulate(scen)
    return write_run(tmp_path_factory.mktemp('ext') / 'run', scen, trace)


def test_bag_extent_counts_the_published_topics(bag):
    from hydro_ftc.bag.metadata import read_metadata_file
    info = read_metadata_file(str(bag))
    counts = {e['topic_metadata']['name']: e['message_count']
              for e in info['topics_with_message_count']}
    total, span = metadata.bag_extent(bag)
    assert total == sum(counts.values()) and 0.49 <= span <= 0.5
    assert metadata.bag_extent(bag, {'/hydro/state'})[0] == counts['/hydro/state'] == 500
    assert metadata.bag_extent(bag.parent)[0] is None           # no metadata.yaml there


def test_oversize_per_sample_messages_are_left_out_of_a_replay_and_counted():
    """A bag keeps a stray's oversize state (the recorder records the wire); publishing it
    again would cost a realtime graph the transfer while every node rejects it unread, so
    ``replay --publish`` leaves such messages out and says how many (issue 14, case 5)."""
    from hydro_ftc.core import topics
    from hydro_ftc.core.traffic import MAX_MESSAGE_BYTES
    big, small = bytes(MAX_MESSAGE_BYTES + 1), bytes(MAX_MESSAGE_BYTES)
    assert bag_player.too_large_to_republish(topics.STATE, big)
    assert bag_player.too_large_to_republish('/hydro/log/state', big)     # a lockstep log copy
    assert not bag_player.too_large_to_republish(topics.STATE, small)     # at the limit: kept
    assert not bag_player.too_large_to_republish('/camera/image', big)    # not a hydro_ftc input
    assert not bag_player.too_large_to_republish(topics.RUN_CONFIG, big)
    p, out, clock = _progress(total=10, span_s=1.0, quiet=True)
    p.start([], 1, 0.0)
    p.finish(8, 1.0, left_out=2)
    assert out.getvalue() == (
        'hydro-ftc replay: published 8 messages (t = 1.00 of 1.00 s of the bag) in 0.0 s; left '
        f'out 2 message(s) of more than {MAX_MESSAGE_BYTES} bytes on per-sample topics (every '
        'hydro_ftc node rejects them as oversize)\n')
