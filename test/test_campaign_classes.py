"""Campaign tables and figures by fault class (issue 29 item 2, hydro_ftc/campaign/table.py,
statistics.py, figures.py, report.py): a run of any fault class is faulty, its detection a
detection and no false alarm, the isolation verdict of its episode a column; the leak levels
take the internal-leak runs only; a per-class table and figure. On main 4df4187 the external
leak's, the supply drop's and the valve-gain loss's runs were fault-free runs with a false
alarm."""
import json

import pytest

from hydro_ftc.campaign.runner import run_campaign
from hydro_ftc.campaign.spec import parse_spec
from hydro_ftc.campaign.table import read_table

from conftest import ROOT

CASE2 = str(ROOT / 'config' / 'scenarios' / 'case2.yaml')
POINTS = [{'label': 'fault-free'},
          {'label': 'internal 6e-8', 'fault.ct': 6e-8},
          {'label': 'ext A 6e-8', 'fault.ext_leak_a_ct': 6e-8},
          {'label': 'supply -3 MPa', 'fault.supply_drop_pa': 3e6},
          {'label': 'valve gain 0.6', 'fault.valve_gain_scale': 0.6}]


@pytest.fixture(scope='module')
def campaign(tmp_path_factory):
    out = tmp_path_factory.mktemp('classes')
    spec = parse_spec({'name': 'classes', 'base': CASE2, 'seed': 29, 'repetitions': 1,
                       'batch_size': 5,
                       'set': {'sim.duration_s': 4.5, 'fault.t_f_s': 2.5, 'fault.ct': 0.0,
                               'fault.mu': 10.0},
                       'points': POINTS}, 'classes.yaml')
    run_campaign(spec, out, progress=None)
    _, rows = read_table(out)
    return out, {r['label']: r for r in rows}


def test_every_fault_class_is_faulty_and_its_detection_no_false_alarm(campaign):
    _, rows = campaign
    want = {'fault-free': (False, 'none', None, None),
            'internal 6e-8': (True, 'internal_leak', 6e-8, 'm^3/(s*sqrt(Pa))'),
            'ext A 6e-8': (True, 'external_leak_a', 6e-8, 'm^3/(s*sqrt(Pa))'),
            'supply -3 MPa': (True, 'supply_drop', 3e6, 'Pa'),
            'valve gain 0.6': (True, 'valve_gain', 0.6, '')}
    for name, (faulty, cls, size, unit) in want.items():
        r = rows[name]
        assert (r['faulty'], r['true_fault_class'], r['fault_size']) == (faulty, cls, size), name
        assert r['fault_size_unit'] == (unit or None), name     # '' is written as empty
        assert not r['false_alarm'] and r['false_detection_rate'] == 0.0, name
        assert r['first_false_alarm_s'] is None, name
        if faulty:
            assert r['detected'] and 2.5 < r['first_detection_s'] < 3.0, name
            assert r['detection_delay_s'] == pytest.approx(r['first_detection_s'] - 2.5)
            assert r['isolation_verdict'] == 'right' and r['isolated_class'] == cls, name
            assert r['fault_time_s'] == pytest.approx(2.0 - 1e-3), name
    assert rows['fault-free']['isolation_verdict'] is None


def test_leak_levels_take_the_internal_leaks_and_a_table_per_class(campaign):
    out, rows = campaign
    summary = json.loads((out / 'summary.json').read_text())
    assert [(e['condition'], e['ct']) for e in summary['levels']] == [('internal 6e-8', 6e-8)]
    by_class = {e['fault_class']: e for e in summary['classes']}
    assert list(by_class) == ['internal_leak', 'external_leak_a', 'supply_drop', 'valve_gain']
    for cls, e in by_class.items():
        r = next(r for r in rows.values() if r['true_fault_class'] == cls)
        assert (e['runs'], e['p_detect_any'], e['isolated_right'], e['false_alarms']) == (
            1, 1.0, 1, 0), cls
        assert e['detected_within'] == int(r['detection_delay_s'] <= 1.0)
        assert e['median_delay_s'] == r['detection_delay_s']
        assert e['median_onset_to_isolation_s'] == pytest.approx(r['isolation_time_s'] - 2.5)
    assert (out / 'figures' / 'by_class.png').is_file()
    html = (out / 'report.html').read_text()
    assert 'Per fault class (plant truth)' in html
    assert '<figcaption>Per true fault class (plant truth): the share' in html
    # the verdict of a condition without an internal leak: its class, not "no detectable leak"
    assert 'supply_drop: detected within 1 s in 1 of 1 runs, isolated right in 1' in html
    assert 'ext A 6e-8: P_FA' not in html


def test_the_class_figure_is_laid_out(campaign, monkeypatch, tmp_path):
    from figure_layout import SavedFigures

    from hydro_ftc.campaign import figures
    out, rows = campaign
    saved = SavedFigures().install(monkeypatch)
    assert figures.plot_by_class(list(rows.values()), {'detection_within_s': 1.0},
                                 tmp_path / 'by_class.png') == tmp_path / 'by_class.png'
    assert saved.problems.keys() == {'by_class.png'} and saved.bad() == {}
    # one class only: no figure (the per-class table says it)
    only = [r for r in rows.values() if r['true_fault_class'] in ('none', 'supply_drop')]
    assert figures.plot_by_class(only, {'detection_within_s': 1.0}, tmp_path / 'x.png') is None


def test_the_leak_size_figures_draw_the_internal_leaks_only(monkeypatch, tmp_path):
    """A detected, recovered external leak has a leak size of 0 (no internal leak flow): it is
    no point of the recovery-vs-leak figure (it was once the other classes counted as
    detections; on a campaign of every class its legend overflowed the figure)."""
    from matplotlib.figure import Figure

    from hydro_ftc.campaign import figures
    drawn = []
    monkeypatch.setattr(Figure, 'savefig', lambda fig, *a, **kw: drawn.append(fig))
    base = {'faulty': True, 'detected': True, 'recovery_time_s': 1.5, 'label': 'a'}
    rows = [dict(base, true_fault_class='internal_leak', max_fault_leak_flow_lpm=2.0),
            dict(base, true_fault_class='external_leak_a', max_fault_leak_flow_lpm=0.0,
                 label='b')]
    assert figures.plot_recovery(rows, ['label'], {'leak': 'max_fault_leak_flow_lpm'},
                                 tmp_path / 'r.png') == tmp_path / 'r.png'
    (line,) = drawn[0].axes[0].get_lines()
    assert [float(x) for x in line.get_xdata()] == [2.0]
    assert figures.plot_recovery(rows[1:], ['label'], {'leak': 'max_fault_leak_flow_lpm'},
                                 tmp_path / 'n.png') is None
