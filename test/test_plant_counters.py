"""The plant node's bookkeeping without ROS (hydro_ftc.core.plant_counters): the summary's
figures, the realtime skips and the /diagnostics windows."""
import pytest

from hydro_ftc.core.plant_counters import PlantCounters


def test_summary_counts_samples_commands_and_their_round_trip():
    c = PlantCounters(now=0.0)
    c.start(now=10.0)
    for k in range(4):
        c.published_at(k, now=10.0 + k * 0.01)
        c.command(k, now=10.0 + k * 0.01 + 0.002)
    c.stale_commands += 1
    s = c.summary(k=4, T=0.001, now=12.0)
    assert (s['samples'], s['published'], s['commands_received'], s['stale_commands']) == \
        (4, 4, 4, 1)
    assert s['wall_s'] == pytest.approx(2.0) and s['steps_per_s'] == pytest.approx(2.0)
    assert s['sim_s'] == pytest.approx(0.004) and s['rtf'] == pytest.approx(0.002)
    assert s['latency_ms']['median'] == pytest.approx(2.0)
    assert s['ticks_on_time_pct'] == 100.0 and s['ticks_missed'] == 0 and s['skips'] == []


def test_summary_before_the_start_has_no_rates():
    s = PlantCounters(now=0.0).summary(k=0, T=0.001, now=5.0)
    assert s['steps_per_s'] is None and s['rtf'] is None and s['ticks_on_time_pct'] is None
    assert s['wall_s'] == 0.0


def test_realtime_ticks_count_skips_and_late_commands():
    c = PlantCounters(now=0.0)
    c.tick(k=0, due=1, late_s=0.0001, answered=True)      # on time, answered
    c.tick(k=1, due=4, late_s=0.0003, answered=False)     # 2 periods skipped, command late
    c.published_at(0, now=0.0)
    c.published_at(4, now=0.004)
    s = c.summary(k=5, T=0.001, now=1.0)
    assert (s['ticks_missed'], s['commands_late'], s['skips']) == (2, 1, [[1, 2]])
    assert s['published'] + s['ticks_missed'] < 5
    assert s['tick_late_ms']['max'] == pytest.approx(0.3)


def test_each_diagnostics_window_counts_only_what_came_since_the_last():
    c = PlantCounters(now=0.0)
    c.start(now=0.0)
    c.published_at(0, now=0.0)
    c.command(0, now=0.001)
    c.tick(k=0, due=3, late_s=0.0, answered=False)
    w = c.window(k=100, T=0.001, now=1.0)
    assert (w.ticks_missed, w.commands_late) == (2, 1)
    assert w.rtf == pytest.approx(0.1) and w.latency_ms['median'] == pytest.approx(1.0)
    w = c.window(k=300, T=0.001, now=2.0)
    assert (w.ticks_missed, w.commands_late) == (0, 0) and w.latency_ms['median'] is None
    assert w.rtf == pytest.approx(0.2)
    assert c.window(k=300, T=0.001, now=2.0).rtf == 0.0   # no wall time: no rate
