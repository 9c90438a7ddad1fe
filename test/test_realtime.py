"""The realtime measures of a process (hydro_ftc/core/realtime.py), without ROS: which node's
values the host takes, what a refused SCHED_FIFO does."""
import os

from hydro_ftc.core import realtime


def _values(mode, priority, latency_us):
    return {'mode': mode, 'rt_priority': priority, 'rt_cpu_latency_us': latency_us}


def test_the_host_takes_the_plants_realtime_values_first(monkeypatch):
    calls = []
    monkeypatch.setattr(realtime, 'try_sched_fifo', lambda p, name=None: calls.append(('fifo', p)))
    monkeypatch.setattr(realtime, 'hold_cpu_latency',
                        lambda us, name: calls.append(('latency', us)) or 'request')
    composed = {'controller': _values('realtime', 20, 5), 'plant': _values('realtime', 80, 0)}
    assert realtime.realtime_setup(composed, 'graph') == 'request'
    assert calls == [('fifo', 80), ('latency', 0)]
    calls.clear()
    assert realtime.realtime_setup({'detector': _values('realtime', 0, -1)}, 'detector') is None
    assert realtime.realtime_setup({'plant': _values('lockstep', 80, 0)}, 'plant') is None
    assert realtime.realtime_setup({}, 'monitor') is None and calls == []


def test_a_refused_sched_fifo_warns_by_name_or_stays_silent(monkeypatch, capsys):
    def refuse(*args):
        raise PermissionError('not permitted')
    monkeypatch.setattr(os, 'sched_setscheduler', refuse)
    assert realtime.try_sched_fifo(80, 'plant') is False
    assert 'plant: warning: SCHED_FIFO not permitted' in capsys.readouterr().err
    assert realtime.try_sched_fifo(80) is False      # between fork and exec: nothing printed
    assert capsys.readouterr().err == ''


def test_the_teardown_watchdog_writes_to_a_real_descriptor(monkeypatch):
    """faulthandler needs a file descriptor: a ``sys.stderr`` without one (pytest's capsys, a
    StringIO) falls back to the process's own stderr, and without any there is none."""
    import io
    import sys
    assert realtime.dump_stream() in (sys.stderr, sys.__stderr__)
    monkeypatch.setattr(sys, 'stderr', io.StringIO())
    assert realtime.dump_stream() is sys.__stderr__
    monkeypatch.setattr(sys, '__stderr__', None)
    assert realtime.dump_stream() is None
