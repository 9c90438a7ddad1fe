"""The verdict of `hydro-ftc analyze` names the isolated fault class, its time and its evidence
in one sentence, from the recorded /hydro/fault_class decisions (issue 28 section 1; on main
4df4187 the verdict said nothing about the class)."""
import pytest

from analysis_helpers import cli, write_run
from hydro_ftc.analysis.analyze import fault_class_decisions
from hydro_ftc.analysis.verdict import isolation_sentence
from hydro_ftc.core.params import load_scenario
from hydro_ftc.core.simulator import simulate


def decision(cls, t_s, best='internal_leak', share=0.96, ratio=12.3, offset=2.5, size=None):
    """A /hydro/fault_class message as the detector node publishes it."""
    return {'class': cls, 't_s': t_s, 'confidence': 0.93 if cls != 'none' else 0.0,
            'fault_size': size if size is not None else (
                {'ct_m3ps_sqrtpa': 4.4e-7} if cls == 'internal_leak' else {}),
            'adapting_theta_hat': cls == 'internal_leak',
            'evidence': {'flow': {'best': best, 'explained_best': share, 'rss_ratio': ratio,
                                  'rms_residual_lpm': 0.05},
                         'force': {'offset_n': offset, 'friction_change': 0.012}}}


@pytest.fixture(scope='module')
def case1(scenarios_dir):
    scen = load_scenario(scenarios_dir / 'case1.yaml', {'sim.duration_s': 2.0,
                                                        'fault.t_f_s': 1.0})
    trace, _ = simulate(scen)
    return scen, trace


def test_analyze_verdict_names_the_class_its_time_and_its_evidence(case1, tmp_path):
    scen, trace = case1
    write_run(tmp_path / 'run', scen, trace,
              fault_class={0: decision('none', 0.0), 1213: decision('internal_leak', 1.213),
                           1800: decision('none', 1.8)})
    rows = fault_class_decisions(tmp_path / 'run' / 'bag')
    assert [r['class'] for r in rows] == ['none', 'internal_leak', 'none']
    res = cli(['analyze', str(tmp_path / 'run'), '--out', str(tmp_path / 'report')])
    assert res.returncode == 0, res.stderr
    line = [ln.strip() for ln in res.stderr.splitlines()
            if ln.strip().startswith('Fault isolation:')]
    assert line == [
        'Fault isolation: internal_leak isolated at 1.213 s (confidence 0.93; size '
        'ct_m3ps_sqrtpa = 4.4e-07; the internal_leak flow explains 96% of the continuity '
        'residual, RSS ratio 12.3 to the runner-up; force balance: offset 2.5 N, friction '
        '+1.2%); last none at 1.800 s (2 class changes in all).'], res.stderr
    html = (tmp_path / 'report' / 'report.html').read_text()
    assert 'Fault isolation: internal_leak isolated at 1.213 s' in html


def test_isolation_sentence_edge_cases():
    assert isolation_sentence([]) == ('Fault isolation: no /hydro/fault_class decision in the '
                                      'bag (not recorded).')
    assert isolation_sentence(None) == isolation_sentence([])
    none_only = [{'class': 'none', 'decided at (s)': 0.0}]
    assert isolation_sentence(none_only) == ('Fault isolation: no fault class isolated (the '
                                             'class stayed none).')
    # one class to the end, evidence partly missing (NaN, None): no "last", no broken numbers
    rows = [{'class': 'none', 'decided at (s)': 0.0},
            {'class': 'supply_drop', 'decided at (s)': 3.5, 'confidence': float('nan'),
             'size': 'supply_drop_pa = 1.5e+06', 'best flow hypothesis': None}]
    assert isolation_sentence(rows) == ('Fault isolation: supply_drop isolated at 3.500 s (size '
                                        'supply_drop_pa = 1.5e+06).')


def test_unknown_before_a_class_is_not_called_the_isolated_class():
    """A realtime run (hydro-ftc run, leak 4.5e-7 at 11.879 s, repaired, again at 26.996 s)
    published none, unknown at 13.251 s, internal_leak at 13.452 s, none at 19.355 s,
    internal_leak at 27.575 s: the class is internal_leak, not the unknown before it."""
    rows = [{'class': 'none', 'decided at (s)': 0.0},
            {'class': 'unknown', 'decided at (s)': 13.251, 'confidence': 0.0},
            {'class': 'internal_leak', 'decided at (s)': 13.452, 'confidence': 0.045},
            {'class': 'none', 'decided at (s)': 19.355},
            {'class': 'internal_leak', 'decided at (s)': 27.575}]
    assert isolation_sentence(rows) == (
        'Fault isolation: internal_leak isolated at 13.452 s (confidence 0.04), unknown (no '
        'class fits yet) from 13.251 s; last internal_leak at 27.575 s (4 class changes in '
        'all).')
    only_unknown = rows[:2]
    assert isolation_sentence(only_unknown) == ('Fault isolation: a fault that fits no class '
                                                '(unknown) at 13.251 s (confidence 0.00).')
