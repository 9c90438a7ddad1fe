"""Realtime mode through the real processes: bookkeeping and completeness, no timing limits.

How often ticks are late depends on the machine (benchmarks/bench_graph.py measures it); what
must hold on any machine: every period is either published or counted as skipped, every
published state reaches its subscribers, and the controller answers each one.
"""
import os

import numpy as np

from graph_support import run_graph
from hydro_ftc.core import topics


def test_realtime_run_accounts_for_every_period(tmp_path, probe):
    scenario, _, run = run_graph(tmp_path, 'case1.yaml', {'sim.duration_s': 1.5,
                                                          'fault.t_f_s': 0.5}, 'rt',
                                 '--mode', 'realtime', probe=probe,
                                 samples=lambda run: run['plant_summary']['published'])
    n, period_ms = scenario.n_samples, scenario.sim.control_period_s * 1e3
    s = run['plant_summary']
    assert run['final_status'] == 'done' and s['mode'] == 'realtime'
    assert s['samples'] == n
    assert s['published'] + s['ticks_missed'] == n            # published or skipped
    assert sum(p for _, p in s['skips']) == s['ticks_missed'] or len(s['skips']) == 200
    assert 0.0 <= s['tick_late_ms']['median'] <= s['tick_late_ms']['max'] < period_ms
    published = s['published']
    states = np.array([int(r[0]) for r in probe.rows[topics.STATE]])
    assert len(states) == published and np.all(np.diff(states) > 0)
    assert states[0] == 0 and states[-1] <= n - 1
    for topic in (topics.COMMAND, topics.DETECTOR_STATUS, topics.CONTROLLER_STATUS):
        got = np.array([int(r[0]) for r in probe.rows[topic]])
        assert np.array_equal(got, states), topic               # one answer per state
    assert s['commands_received'] <= published
    allowed = sorted(os.sched_getaffinity(0))
    if len(allowed) >= 2:  # --cpus auto, realtime: the plant has a CPU of its own
        assert run['cpu_affinity'] == {'plant': [allowed[0]], 'controller': [allowed[1]],
                                       'detector': [allowed[1]]}
    graph = (tmp_path / 'run_rt' / 'graph.yaml').read_text()
    assert 'rt_priority: 20' in graph
