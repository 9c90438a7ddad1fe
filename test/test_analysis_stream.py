"""Streaming, ROS-free bag analysis: accumulator == compute_metrics, live-injected fault from the
recorded truth, malformed messages / NaN / gaps counted and warned, no rclpy needed."""
import json
import os
import subprocess
import textwrap

import numpy as np
import pytest

from analysis_helpers import ROOT, cli, python, write_run
from detector_oracle import oracle_first_detection
from hydro_ftc.bag import cdr
from hydro_ftc.core import topics
from hydro_ftc.analysis import analyze
from hydro_ftc.analysis.trace_from_bag import load_run
from hydro_ftc.core.metrics import MetricsAccumulator, compute_metrics
from hydro_ftc.core.params import load_scenario, with_overrides
from hydro_ftc.core.simulator import scenario_info, simulate

T_INJ = 1.5


@pytest.fixture(scope='module')
def sim(scenarios_dir):
    scen = with_overrides(load_scenario(scenarios_dir / 'case1.yaml'),
                          {'sim.duration_s': 3.0, 'fault.t_f_s': T_INJ})
    trace, metrics = simulate(scen)
    return scen, trace, metrics


def _live(trace):
    """The trace as a live injection at T_INJ records it: ct_true 0 before, t_f_s set then."""
    tr = dict(trace)
    before = tr['t_s'] < T_INJ
    tr['ct_true'] = np.where(before, 0.0, 4.5e-7)
    tr['t_f_s'] = np.where(before, 6.0, T_INJ)
    return tr


def _close(a, b, rel=1e-12):
    if isinstance(a, float) and isinstance(b, float):
        return abs(a - b) <= rel * max(abs(a), abs(b), 1e-300)
    return a == b


# one row a chunk: 6 000 accumulator calls, ~2 s of CPU (full suite); 7 is the quick run's
# smallest chunk; -1: n - 1 rows, then a last chunk of one row. Every size cuts the trace
# (a chunk as long as the trace would compare compute_metrics with itself).
@pytest.mark.parametrize('size', [pytest.param(1, marks=pytest.mark.slow), 7, 10, 999, 1000,
                                  -1])
def test_accumulator_over_chunks_equals_compute_metrics(sim, size):
    scen, trace, _ = sim
    for tr in (trace, _live(trace)):
        whole = compute_metrics(tr, scenario_info(scen))
        acc = MetricsAccumulator(scen.sim.control_period_s)
        n = len(tr['t_s'])
        step = n - 1 if size == -1 else size
        assert 1 <= step < n
        for i in range(0, n, step):
            acc.add({k: v[i:i + step] for k, v in tr.items()})
        got = acc.result()
        assert set(got) == set(whole)
        for k in whole:
            assert _close(got[k], whole[k]), (size, k, got[k], whole[k])


def test_truth_beats_scenario_info_and_fallback(sim):
    scen, trace, metrics = sim
    wrong = {'t_f_s': 0.2, 'ct': 1e-9, 'period_s': scen.sim.control_period_s}
    assert compute_metrics(trace, wrong)['detection_delay_s'] == metrics['detection_delay_s']
    bare = {k: v for k, v in trace.items() if k not in ('ct_true', 't_f_s')}
    m = compute_metrics(bare, scenario_info(scen))
    assert m['detection_delay_s'] == pytest.approx(metrics['detection_delay_s'], abs=1e-12)
    none = compute_metrics(bare, {'period_s': scen.sim.control_period_s})
    assert none['detection_delay_s'] is None and none['ct_true'] is None


def test_nan_is_counted_and_left_out(sim):
    scen, trace, metrics = sim
    tr = {k: v.copy() for k, v in trace.items()}
    tr['u_v'][5] = np.nan
    tr['q_leak_lpm'][7] = np.inf
    with pytest.warns(RuntimeWarning, match='non-finite'):
        m = compute_metrics(tr, scenario_info(scen))
    assert m['max_abs_u_v'] == metrics['max_abs_u_v']
    assert all(not (isinstance(v, float) and not np.isfinite(v)) for v in m.values())


def test_live_injected_fault_from_the_recorded_truth(sim, tmp_path):
    scen, trace, _ = sim
    live = _live(trace)
    # the scenario file says "no fault": only the truth knows about the injection
    free = with_overrides(scen, {'fault.ct': 0.0, 'fault.t_f_s': 6.0})
    bag = write_run(tmp_path / 'live', free, live)
    run = load_run(bag)
    m = run.metrics()
    first = m['first_detection_s']
    assert m['ct_true'] == 4.5e-7 and run.onset_s == T_INJ
    assert m['detection_delay_s'] == pytest.approx(first - T_INJ, abs=1e-12)
    assert m['max_fault_leak_flow_lpm'] == float(np.max(np.abs(live['fault_leak_lpm'])))
    assert m['theta_hat_rel_error'] == pytest.approx(abs(live['theta_hat'][-1] - 4.5e-7)
                                                     / 4.5e-7)
    assert run.warnings == []


def test_without_plant_truth_truth_metrics_are_none(sim, tmp_path):
    scen, trace, metrics = sim
    bag = write_run(tmp_path / 'nt', scen, trace,
                    drop={topics.PLANT_TRUTH: set(range(scen.n_samples))})
    m = load_run(bag).metrics()
    for k in ('detection_delay_s', 'ct_true', 'theta_hat_rel_error', 'max_leak_flow_lpm',
              'max_fault_leak_flow_lpm', 'alarm_time_before_fault_s', 'rms_z1_m_1_to_tf'):
        assert m[k] is None, k
    assert m['first_detection_s'] == metrics['first_detection_s']
    proc = cli(['analyze', str(bag), '--no-plots'])
    assert proc.returncode == 0 and 'plant_truth not in the bag' in proc.stderr


def test_malformed_messages_nan_and_gaps(sim, tmp_path):
    scen, trace, metrics = sim
    n = scen.n_samples
    rng = np.random.default_rng(1)
    lost = set(int(k) for k in rng.choice(np.arange(100, n), size=int(0.05 * n),
                                          replace=False))
    corrupt = {
        (topics.STATE, 50): b'\x00\x01\x00\x00\xff\xff',                       # bad CDR
        (topics.STATE, 51): cdr.encode_rows(topics.COMMAND_FIELDS, [[51, 0.051, 1.0]]),
        (topics.DETECTOR_STATUS, 60): lambda b: b.replace(b'residual', b'residuaX'),
        (topics.COMMAND, 70): cdr.encode_rows(topics.COMMAND_FIELDS, [[70, 0.07, np.nan]]),
    }
    bag = write_run(tmp_path / 'bad', scen, trace, corrupt=corrupt,
                    drop={topics.COMMAND: lost})
    run = load_run(bag)
    st = run.timing['topics']
    assert st[topics.STATE]['bad_messages'] == {'bad CDR': 1, 'wrong field label': 1}
    assert st[topics.DETECTOR_STATUS]['bad_messages'] == {'wrong field label': 1}
    assert st[topics.COMMAND]['nonfinite_values'] == 1
    assert st[topics.COMMAND]['missing'] == len(lost)
    assert st[topics.STATE]['missing'] == 2
    m = run.metrics()
    assert m['samples'] == n - 3
    assert all(not (isinstance(v, float) and not np.isfinite(v)) for v in m.values())
    text = '\n'.join(run.warnings)
    assert 'malformed' in text and 'NaN/inf' in text and f'{len(lost)} of {n} samples missing' \
        in text
    proc = cli(['analyze', str(bag), '--no-plots', '--out', str(tmp_path / 'o')])
    assert proc.returncode == 0, proc.stderr
    assert 'samples missing' in proc.stderr and 'malformed' in proc.stderr
    written = json.loads((tmp_path / 'o' / 'metrics.json').read_text())
    assert written['warnings'] == run.warnings
    def no_constant(name):
        raise AssertionError(f'{name} in metrics.json')
    json.loads((tmp_path / 'o' / 'metrics.json').read_text(), parse_constant=no_constant)


def test_unreadable_bag_exit_2(sim, tmp_path):
    scen, trace, _ = sim
    bag = write_run(tmp_path / 'u', scen, trace)
    for f in bag.glob('*.mcap'):
        f.write_bytes(b'not an mcap file at all' * 10)
    assert analyze.main([str(bag), '--no-plots', '--out', str(tmp_path / 'o')]) == 2
    assert analyze.main([str(tmp_path / 'nope'), '--out', str(tmp_path / 'o')]) == 2


BLOCKER = textwrap.dedent('''
    import importlib.abc, sys
    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split('.')[0] in ('rclpy', 'std_msgs', 'rosgraph_msgs', 'diagnostic_msgs',
                                      'builtin_interfaces', 'rpyutils') \\
                    or name.startswith('rosidl'):
                raise ImportError(f'{name} is blocked in this test')
    sys.meta_path.insert(0, Block())
''')


def test_analysis_without_rclpy_gives_the_same_metrics(sim, tmp_path):
    scen, trace, metrics = sim
    bag = write_run(tmp_path / 'r', scen, trace)
    site = tmp_path / 'site'
    site.mkdir()
    (site / 'sitecustomize.py').write_text(BLOCKER)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), str(ROOT)]))
    check = subprocess.run([python(), '-c', 'import rclpy'], env=env, capture_output=True,
                           text=True)
    assert check.returncode != 0 and 'blocked' in check.stderr
    out = tmp_path / 'o'
    proc = subprocess.run([python(), '-m', 'hydro_ftc.app.cli', 'analyze', str(bag), '--out',
                           str(out)], env=env, capture_output=True, text=True, cwd=str(ROOT))
    assert proc.returncode == 0, proc.stderr
    written = json.loads((out / 'metrics.json').read_text())
    for k, v in metrics.items():
        if k not in ('wall_seconds', 'scenario'):
            assert written[k] == v, k
    assert (out / 'report.html').is_file()
    proc = subprocess.run([python(), '-m', 'hydro_ftc.app.cli', 'replay', str(bag), '--set',
                           'detector.persistence_s=0.02'], env=env, capture_output=True,
                          text=True, cwd=str(ROOT))
    assert proc.returncode == 0, proc.stderr
    # the replay's first detection with the longer persistence is the numpy oracle's over the
    # recorded states (test/detector_oracle.py), later than the recorded one
    want = oracle_first_detection(with_overrides(scen, {'detector.persistence_s': 0.02}), trace)
    assert want > metrics['first_detection_s']
    row = next(line.split() for line in proc.stdout.splitlines()
               if line.startswith('first_detection_s'))
    assert [float(x) for x in row[1:]] == pytest.approx(
        [metrics['first_detection_s'], metrics['first_detection_s'], want], abs=5e-4), row
    assert f'transitions, replay, detector.persistence_s=0.02: {want:.4f} s -> 1' in proc.stdout
