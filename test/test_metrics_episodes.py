"""Per-fault-episode analysis and index definitions (hydro_ftc/core/metrics.py, issue 13
items 2 and 3): a live inject / clear / inject run gives one episode per fault, the rates count
only time with a fault in force, a latched alarm is no detection, the leak at detection is a
magnitude, max V3/Vr leaves out the start-up, theta_hat's error is empty without adaptation,
a recovery needs a hold window and is censored by the end of the run; chunked == whole."""
from pathlib import Path

import numpy as np
import pytest

from hydro_ftc.core.metrics import (EPISODE_KEYS, RECOVERY_HOLD_S, V3_RATIO_START_S,
                                    MetricsAccumulator, compute_metrics)
from hydro_ftc.core.params import load_scenario
from hydro_ftc.core.simulator import scenario_info, simulate
from hydro_ftc.core.topics import TRACE_FIELDS

from analysis_helpers import live_trace

T = 1e-3
SCENARIOS = Path(__file__).resolve().parent.parent / 'config' / 'scenarios'


def _run_live(steps, duration=10.0):
    """A fault-free scenario stepped with live changes {k: callable(loop)}: the trace."""
    return live_trace(load_scenario(SCENARIOS / 'fault_free.yaml', {'sim.duration_s': duration}),
                      steps)


def _clear(loop):
    loop.set_fault(ct=0.0)
    loop.clear_alarm()


@pytest.fixture(scope='module')
def live():
    """Leak 4.5e-7 at 2 s, cleared (C_t = 0, /detector/clear) at 5 s, the detector cleared
    again at 7.5 s (the FTC transient after the clear re-raises it at 5.007 s: a false
    alarm), a smaller leak at 8 s, 11 s in all."""
    return _run_live({2000: lambda lp: lp.set_fault(ct=4.5e-7, mu=10.0),
                      5000: _clear,
                      7500: lambda lp: lp.clear_alarm(),
                      8000: lambda lp: lp.set_fault(ct=1e-7)}, duration=11.0)


@pytest.fixture(scope='module')
def case1():
    scen = load_scenario(SCENARIOS / 'case1.yaml', {'fault.t_f_s': 1.5, 'sim.duration_s': 4.0})
    trace, metrics = simulate(scen)
    return scen, trace, metrics


def test_one_episode_per_fault_with_its_own_values(live):
    m = compute_metrics(live, {'period_s': T})
    eps = m['episodes']
    assert [tuple(e) for e in eps] == [EPISODE_KEYS] * 2
    a, b = eps
    assert a['onset_s'] == pytest.approx(2.0) and a['end_s'] == pytest.approx(5.0)
    assert b['onset_s'] == pytest.approx(8.0) and b['end_s'] is None
    assert (a['ct_true'], a['mu_true']) == (4.5e-7, 10.0)
    assert (b['ct_true'], b['mu_true']) == (1e-7, 10.0)
    for e in eps:
        assert e['alarm_latched_at_onset'] is False
        assert e['onset_s'] < e['first_detection_s'] < e['onset_s'] + 1.0
        assert e['detection_delay_s'] == pytest.approx(e['first_detection_s'] - e['onset_s'])
        k = int(round(e['first_detection_s'] / T))
        assert e['fault_leak_at_detection_lpm'] == abs(live['fault_leak_lpm'][k])
    t = live['t_s']
    in_a = (t >= 2.0) & (t < 5.0)
    assert a['max_fault_leak_flow_lpm'] == np.max(np.abs(live['fault_leak_lpm'][in_a]))
    assert b['max_fault_leak_flow_lpm'] == np.max(np.abs(live['fault_leak_lpm'][t >= 8.0]))
    assert a['theta_hat_end'] == live['theta_hat'][4999]
    assert b['theta_hat_end'] == live['theta_hat'][-1]
    assert b['theta_hat_rel_error'] == pytest.approx(abs(live['theta_hat'][-1] - 1e-7) / 1e-7)
    # run level: the first episode; the rates over the time with a fault in force only
    assert m['detection_delay_s'] == a['detection_delay_s'] and m['ct_true'] == 4.5e-7
    assert m['theta_hat_rel_error'] == a['theta_hat_rel_error']
    # the onset rows (2 s, 8 s: eta (12) = 0 there) are not fault time
    assert m['fault_time_s'] == pytest.approx(6.0 - 2 * T)
    assert m['fault_free_time_s'] == pytest.approx(5.0 + 2 * T)
    im = live['i_m'] > 0.5
    true_rows = sum(np.count_nonzero(im[(t >= e['first_detection_s']) & (
        t < (e['end_s'] if e['end_s'] is not None else 1e9))]) for e in eps)
    assert m['true_detection_rate'] == pytest.approx(true_rows / 5998)
    assert m['true_detection_rate'] < 1.0


def test_a_detection_held_after_its_fault_ended_is_no_false_alarm(live):
    m = compute_metrics(live, {'period_s': T})
    t, im = live['t_s'], live['i_m'] > 0.5
    # the alarm raised again right after the clear at 5 s (FTC transient) is a false alarm
    # (until the clear at 7.5 s); nothing before 2 s
    assert not im[t < 2.0].any()
    after = im & (t >= 5.0) & (t < 8.0)
    assert 2000 < np.count_nonzero(after) < 2500
    assert m['false_detection_rate'] == pytest.approx(np.count_nonzero(after) / 5002)
    assert m['first_false_alarm_s'] == pytest.approx(5.007)
    # ... and the detection of the first episode held until the clear at 5 s is not one:
    # stop the detector clear at 5 s and the alarm held from 2.016 s on is no false alarm
    held = dict(live)
    held['i_m'] = np.where((t >= 5.0) & (t < 5.007), 1.0, live['i_m'])
    mh = compute_metrics(held, {'period_s': T})
    assert mh['first_false_alarm_s'] is None
    assert mh['false_detection_rate'] == 0.0


# one row a chunk: 11 000 accumulator calls, ~3 s of CPU (full suite); 7 is the quick run's
# smallest chunk; -1: n - 1 rows, then a last chunk of one row. Every size cuts the trace
# (a chunk as long as the trace would compare compute_metrics with itself).
@pytest.mark.parametrize('size', [pytest.param(1, marks=pytest.mark.slow), 7, 333, 1000, 4096,
                                  -1])
def test_chunked_equals_whole_for_episodes(live, size):
    whole = compute_metrics(live, {'period_s': T})
    assert len(whole['episodes']) == 2
    acc = MetricsAccumulator(T)
    n = len(live['t_s'])
    size = n - 1 if size == -1 else size
    assert 1 <= size < n
    for i in range(0, n, size):
        acc.add({k: v[i:i + size] for k, v in live.items()})
    assert acc.result() == whole


def test_alarm_latched_from_an_earlier_episode_is_not_a_detection():
    tr = _run_live({2000: lambda lp: lp.set_fault(ct=4.5e-7),
                    4000: lambda lp: lp.set_fault(ct=0.0),     # no /detector/clear
                    5000: lambda lp: lp.set_fault(ct=1e-7)}, duration=6.0)
    a, b = compute_metrics(tr, {'period_s': T})['episodes']
    # the first sample after the onset at 2 s with I_m = 1, read from the trace
    t, im = tr['t_s'], tr['i_m'] > 0.5
    assert not im[t < 2.0].any()
    assert a['first_detection_s'] == pytest.approx(t[np.argmax(im & (t >= 2.0))], abs=1e-12)
    assert 2.0 < a['first_detection_s'] < 2.1
    assert b['alarm_latched_at_onset'] is True and im[t >= 4.0].all()   # held from then on
    assert b['first_detection_s'] is None and b['detection_delay_s'] is None
    assert b['fault_leak_at_detection_lpm'] is None


def test_latched_false_alarm_before_the_fault_is_no_true_detection(case1):
    scen, trace, _ = case1
    tr = dict(trace)
    t = tr['t_s']
    tr['i_m'] = np.where(t >= 1.0, 1.0, 0.0)           # a false alarm at 1 s that latches
    m = compute_metrics(tr, scenario_info(scen))
    (e,) = m['episodes']
    assert e['alarm_latched_at_onset'] is True and e['first_detection_s'] is None
    assert m['true_detection_rate'] == 0.0
    assert m['detection_delay_s'] is None and m['fault_leak_at_detection_lpm'] is None
    assert m['first_false_alarm_s'] == pytest.approx(1.0)
    # false: rows 1.000..1.500 s of the fault-free rows 0..1.500 s
    assert m['false_detection_rate'] == pytest.approx(0.501 / 1.501)


def test_leak_at_detection_is_a_magnitude(case1):
    scen, trace, metrics = case1
    tr = dict(trace)
    tr['fault_leak_lpm'] = -trace['fault_leak_lpm']    # the leak flows the other way
    m = compute_metrics(tr, scenario_info(scen))
    k = int(round(metrics['first_detection_s'] / T))
    assert m['fault_leak_at_detection_lpm'] == abs(trace['fault_leak_lpm'][k]) > 0
    assert m['fault_leak_at_detection_lpm'] == metrics['fault_leak_at_detection_lpm']


def test_max_v3_over_vr_leaves_out_the_start_up_window(case1):
    scen, trace, _ = case1
    tr = dict(trace)
    t = tr['t_s']
    tr['v3'] = trace['v3'].copy()
    tr['v3'][1] = 1e6 * tr['vr'][1]                   # a start-up spike at 1 ms
    m = compute_metrics(tr, scenario_info(scen))
    late = (t >= V3_RATIO_START_S) & (tr['vr'] > 0)
    assert m['max_v3_over_vr'] == np.max(tr['v3'][late] / tr['vr'][late]) < 1e6


def test_theta_hat_error_is_empty_without_adaptation():
    scen = load_scenario(SCENARIOS / 'case1.yaml', {'fault.t_f_s': 1.0, 'sim.duration_s': 2.0,
                                'design.controller': 'nrc'})
    _, m = simulate(scen)
    assert m['first_detection_s'] is not None
    assert m['theta_hat_rel_error'] is None and m['episodes'][0]['theta_hat_rel_error'] is None


def _recovery_trace(t_end, last_exceed):
    """Fault at 2 s detected at 2.1 s; |z1| 1 mm before, 5 mm from 2.1 s to last_exceed,
    0.5 mm after."""
    t = np.arange(int(round(t_end / T))) * T
    n = len(t)
    tr = {k: np.zeros(n) for k in TRACE_FIELDS}
    tr['t_s'] = t
    tr['ct_true'][:] = 1e-7
    tr['t_f_s'][:] = 2.0
    tr['mu_true'][:] = 10.0
    tr['i_m'][:] = (t >= 2.1 - 1e-9)
    tr['ftc_active'][:] = (t >= 2.101)
    tr['v3'][:], tr['vr'][:] = 1.0, 2.0
    tr['z1_m'][:] = np.where(t < 2.1, 1e-3, np.where(t < last_exceed, 5e-3, 0.5e-3))
    tr['z1_m'][t < 1.0] = 9e-3                          # before the tracking window
    return tr


def test_recovery_needs_a_hold_window():
    m = compute_metrics(_recovery_trace(8.0, 4.0), {'period_s': T})
    assert m['recovery_time_s'] == pytest.approx(4.0 - 2.1) and m['recovery_censored'] is False
    # an excursion shorter than the hold window after a brief dip does not count as recovered
    tr = _recovery_trace(8.0, 4.0)
    t = tr['t_s']
    tr['z1_m'][(t >= 3.0) & (t < 3.0 + RECOVERY_HOLD_S / 2)] = 0.5e-3
    assert compute_metrics(tr, {'period_s': T})['recovery_time_s'] == pytest.approx(1.9)


def test_recovery_censored_by_the_end_of_the_run():
    m = compute_metrics(_recovery_trace(4.5, 4.0), {'period_s': T})
    assert m['recovery_time_s'] is None and m['recovery_censored'] is True
    assert m['episodes'][0]['recovery_censored'] is True


def test_analyze_of_the_recorded_run_gives_the_same_episodes(live, tmp_path):
    """The bag path (streaming, chunks of the reader) uses the same definitions."""
    from analysis_helpers import write_run
    from hydro_ftc.analysis.trace_from_bag import load_run
    scen = load_scenario(SCENARIOS / 'fault_free.yaml', {'sim.duration_s': 11.0})
    bag = write_run(tmp_path / 'live', scen, live)
    got = load_run(bag).metrics()
    want = compute_metrics(live, {'period_s': T})
    assert len(got['episodes']) == 2 and got['episodes'] == want['episodes']
    for key in ('true_detection_rate', 'false_detection_rate', 'fault_time_s',
                'first_false_alarm_s', 'detection_delay_s'):
        assert got[key] == want[key], key


def test_the_onset_row_is_not_fault_time_whatever_its_recorded_c_t(case1):
    """At t_k = T_f eta (12) is 0: the fault does nothing yet. A live injection's truth row of
    the onset sample predates the set (C_t = 0 there), simulate()'s has C_t > 0: both must give
    the same fault time and rates (on 47d9135 + episodes they differed by one sample)."""
    scen, trace, _ = case1
    k_on = int(np.argmax(trace['t_s'] >= trace['t_f_s'] - 1e-9))
    assert trace['t_s'][k_on] == pytest.approx(1.5, abs=1e-9) and trace['ct_true'][k_on] > 0
    live_like = {k: v.copy() for k, v in trace.items()}
    live_like['ct_true'][k_on] = 0.0
    info = scenario_info(scen)
    a, b = compute_metrics(trace, info), compute_metrics(live_like, info)
    n_after = int(np.count_nonzero(trace['t_s'] > trace['t_f_s'][k_on] + 1e-9))
    assert a['fault_time_s'] == pytest.approx(n_after * T, abs=1e-12)
    for key in ('fault_time_s', 'fault_free_time_s', 'true_detection_rate',
                'false_detection_rate', 'detection_delay_s'):
        assert a[key] == b[key], key
