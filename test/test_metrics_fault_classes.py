"""Episodes and false alarms for every fault class (issue 29 item 2, hydro_ftc/core/metrics.py):
a fault of any class in force (recorded truth) is an episode with its class and size; its
detection is a detection, not false-alarm time; each episode carries the isolation's verdict
(right / wrong / undecided) and its time; chunked == whole; a bag's analysis gives the same.
On main 4df4187 every test here fails: an external leak, a supply drop or a valve-gain loss had
no episode and its detection counted as false-alarm time."""
from pathlib import Path

import numpy as np
import pytest

from hydro_ftc.core.isolation import CLASS_CODE
from hydro_ftc.core.metrics import EPISODE_KEYS, MetricsAccumulator, compute_metrics
from hydro_ftc.core.params import load_scenario
from hydro_ftc.core.simulator import scenario_info, simulate

from analysis_helpers import live_trace

T = 1e-3
SCENARIOS = Path(__file__).resolve().parent.parent / 'config' / 'scenarios'
# (fault key, value, class, size unit): three classes that raise I_m (docs/isolation.md)
DETECTED = [('fault.ext_leak_a_ct', 6e-8, 'external_leak_a', 'm^3/(s*sqrt(Pa))'),
            ('fault.supply_drop_pa', 3e6, 'supply_drop', 'Pa'),
            ('fault.valve_gain_scale', 0.6, 'valve_gain', '')]


def _run(key, value, **more):
    scen = load_scenario(SCENARIOS / 'case2.yaml', {
        'fault.ct': 0.0, 'fault.mu': 10.0, 'fault.t_f_s': 2.5, 'sim.duration_s': 4.5,
        key: value, **more})
    return scen, *simulate(scen)


@pytest.fixture(scope='module', params=DETECTED, ids=[c for _, _, c, _ in DETECTED])
def detected(request):
    key, value, cls, unit = request.param
    return (cls, value, unit, *_run(key, value))


def test_a_detected_fault_of_another_class_is_a_detection_not_a_false_alarm(detected):
    cls, value, unit, scen, trace, m = detected
    t, im = trace['t_s'], trace['i_m'] > 0.5
    assert not im[t <= 2.5].any() and im.any()           # I_m rose only after the onset
    assert m['first_false_alarm_s'] is None and m['false_detection_rate'] == 0.0
    assert m['alarm_time_before_fault_s'] == 0.0
    (e,) = m['episodes']
    assert tuple(e) == EPISODE_KEYS
    assert e['onset_s'] == 2.5 and e['end_s'] is None
    assert (e['fault_class'], e['fault_size'], e['fault_size_unit']) == (cls, value, unit)
    first = float(t[np.argmax(im)])
    assert e['first_detection_s'] == first == m['first_detection_s']
    assert m['detection_delay_s'] == e['detection_delay_s'] == pytest.approx(first - 2.5)
    assert m['fault_time_s'] == pytest.approx(2.0 - T)
    assert m['true_detection_rate'] == pytest.approx(np.count_nonzero(im) / 1999)
    assert e['ct_true'] == 0.0 and e['theta_hat_rel_error'] is None   # no C_t to estimate


def test_each_episode_has_the_isolation_verdict_and_its_time(detected):
    cls, _, _, scen, trace, m = detected
    (e,) = m['episodes']
    codes = trace['fault_class']
    assert (e['isolated_class'], e['isolation_verdict']) == (cls, 'right')
    since = np.flatnonzero(codes != codes[-1])[-1] + 1           # the final decision's start
    assert e['isolation_time_s'] == trace['t_s'][since] > e['onset_s']
    assert m['isolation_verdict'] == 'right'
    info = scenario_info(scen)
    for name, verdict in (('internal_leak', 'wrong'), ('unknown', 'undecided'),
                          ('none', 'undecided')):
        tr = dict(trace)
        tr['fault_class'] = np.where(trace['t_s'] >= 3.2, float(CLASS_CODE[name]), codes)
        (f,) = compute_metrics(tr, info)['episodes']
        assert (f['isolated_class'], f['isolation_verdict']) == (name, verdict)
        assert f['isolation_time_s'] == (None if name == 'none' else 3.2)


def _live(steps, duration):
    return live_trace(load_scenario(SCENARIOS / 'case2.yaml',
                                    {'fault.ct': 0.0, 'sim.duration_s': duration}), steps)


@pytest.fixture(scope='module')
def live():
    """A valve-gain loss at 2 s removed at 4 s, an external leak of chamber 2 at 5 s, C_t
    added to it at 6 s (one episode of two classes), 7 s in all."""
    return _live({2000: lambda lp: lp.set_fault(valve_gain_scale=0.5, mu=10.0),
                  4000: lambda lp: lp.set_fault(valve_gain_scale=1.0),
                  5000: lambda lp: lp.set_fault(ext_leak_b_ct=6e-8),
                  6000: lambda lp: lp.set_fault(ct=6e-8)}, 7.0)


def test_an_episode_per_interval_of_any_class_with_its_class_and_size(live):
    m = compute_metrics(live, {'period_s': T})
    a, b = m['episodes']
    assert (a['onset_s'], a['end_s'], a['fault_class'], a['fault_size']) == (
        2.0, 4.0, 'valve_gain', 0.5)
    assert (b['onset_s'], b['end_s'], b['fault_class'], b['fault_size']) == (
        5.0, None, 'multiple', None)
    assert b['fault_size_unit'] is None and b['ct_true'] == 6e-8
    assert a['first_detection_s'] is not None and 2.0 < a['first_detection_s'] < 2.2
    assert m['fault_time_s'] == pytest.approx(4.0 - 2 * T)
    # false alarms only while no fault of any class is in force: [0, 2], [4, 5]
    t, im = live['t_s'], live['i_m'] > 0.5
    free = (t <= 2.0) | ((t >= 4.0) & (t <= 5.0))
    assert m['fault_free_time_s'] == pytest.approx(np.count_nonzero(free) * T)
    assert im[(t >= 4.0) & (t <= 5.0)].all()   # the valve-gain detection, held (latched)
    assert m['false_detection_rate'] == 0.0 and m['first_false_alarm_s'] is None


@pytest.mark.parametrize('size', [7, 999, 4096])
def test_chunked_equals_whole_with_classes_and_isolation(live, size):
    whole = compute_metrics(live, {'period_s': T})
    acc = MetricsAccumulator(T)
    for i in range(0, len(live['t_s']), size):
        acc.add({k: v[i:i + size] for k, v in live.items()})
    assert acc.result() == whole


def test_a_trace_without_class_fields_or_decisions_is_an_internal_leak_only():
    """A bag of an older plant (ct_true and t_f_s, no class fields, no fault_class): the
    episodes of C_t as before, class internal_leak, no isolation verdict."""
    scen, trace, m = _run('fault.ct', 6e-8)
    old = {k: v for k, v in trace.items()
           if k not in ('fault_class', 'ext_leak_a_ct', 'ext_leak_b_ct', 'supply_drop_pa',
                        'p1_bias_pa', 'p2_bias_pa', 'friction_scale', 'valve_gain_scale')}
    got = compute_metrics(old, scenario_info(scen))
    (e,) = got['episodes']
    assert (e['fault_class'], e['fault_size']) == ('internal_leak', 6e-8)
    assert e['isolated_class'] is e['isolation_verdict'] is e['isolation_time_s'] is None
    assert e['first_detection_s'] == m['episodes'][0]['first_detection_s']


def test_analyze_of_a_recorded_run_gives_the_same_class_episodes(live, tmp_path):
    from analysis_helpers import write_run
    from hydro_ftc.analysis.trace_from_bag import load_run
    scen = load_scenario(SCENARIOS / 'case2.yaml', {'fault.ct': 0.0, 'sim.duration_s': 7.0})
    bag = write_run(tmp_path / 'live', scen, live)
    got = load_run(bag).metrics()
    want = compute_metrics(live, {'period_s': T})
    assert got['episodes'] == want['episodes'] and len(got['episodes']) == 2
    assert got['false_detection_rate'] == want['false_detection_rate']


def test_the_verdict_names_the_fault_of_another_class_and_its_isolation(detected):
    """On 4df4187: 'No fault in this run, but the fault flag I_m rose at ...: a false alarm.'"""
    from hydro_ftc.analysis.verdict import run_verdict
    cls, _, _, scen, _, m = detected
    lines = run_verdict(m, 'ftc')
    head = {'external_leak_a': 'External leak of chamber 1, C_a = 6e-08 m³/(s·√Pa)',
            'supply_drop': 'Supply pressure drop of 3 MPa', 'valve_gain': 'Valve gain x0.6'}[cls]
    first = m['episodes'][0]
    assert lines[0] == (f'{head}: detected at {first["first_detection_s"]:.3f} s, '
                        f'{first["detection_delay_s"]:.3f} s after the onset at 2.500 s.')
    assert lines[1].startswith('False alarms: none before the onset')
    assert not [ln for ln in lines if 'a false alarm' in ln or 'leak flow' in ln]
    assert lines[-1] == f'Isolated as {cls} at {first["isolation_time_s"]:.3f} s: right.'


def test_analyze_lists_each_episode_with_its_class_and_isolation(live, tmp_path):
    from analysis_helpers import cli, write_run
    scen = load_scenario(SCENARIOS / 'case2.yaml', {'fault.ct': 0.0, 'sim.duration_s': 7.0})
    write_run(tmp_path / 'run', scen, live)
    res = cli(['analyze', str(tmp_path / 'run'), '--out', str(tmp_path / 'report')])
    assert res.returncode == 0, res.stderr
    a, b = compute_metrics(live, {'period_s': T})['episodes']
    said = [ln.strip() for ln in res.stderr.splitlines() if ln.strip().startswith('Episode ')]
    assert said[0].startswith('Episode 1 (Valve gain x0.5, 2.000 s to 4.000 s): detected at '
                              f'{a["first_detection_s"]:.3f} s')
    assert said[0].endswith(f'isolated as {a["isolated_class"]} at '
                            f'{a["isolation_time_s"]:.3f} s: {a["isolation_verdict"]}.')
    assert said[1].startswith('Episode 2 (Faults of several classes, 5.000 s to the end)')
    html = (tmp_path / 'report' / 'report.html').read_text()
    for column in ('fault class', 'size unit', 'isolated as', 'isolation'):
        assert f'<th>{column}</th>' in html, column
    assert '<td>valve_gain</td>' in html and '<td>multiple</td>' in html
