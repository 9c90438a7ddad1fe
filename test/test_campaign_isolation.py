"""The campaign's isolation figures (hydro_ftc/campaign/isolation_report.py): confusion matrix
and target rates from results.csv rows, with their denominators."""
from hydro_ftc.campaign import isolation_report as ir


def row(true, iso, det=None, t_iso=None):
    return {'true_fault_class': true, 'isolated_class': iso, 'first_detection_s': det,
            'isolation_time_s': t_iso}


ROWS = [row('none', 'none'), row('none', 'friction', t_iso=3.0),
        row('internal_leak', 'internal_leak', 6.1, 6.5),
        row('internal_leak', 'internal_leak', 6.2, 7.2),
        row('internal_leak', 'none'),                        # too small: nothing reported
        row('valve_gain', 'internal_leak', 6.0, 6.6),       # misblamed
        row('valve_gain', 'valve_gain', 6.0, 6.4),
        row('p1_bias', 'p1_bias', None, 7.0),               # I_m never rose
        row('friction', 'none')]


def test_confusion_counts_true_against_isolated():
    cm = ir.confusion(ROWS)
    assert cm['internal_leak'] == {'internal_leak': 2, 'none': 1}
    assert cm['valve_gain'] == {'internal_leak': 1, 'valve_gain': 1}


def test_rates_have_their_denominators():
    r = ir.rates(ROWS)
    assert r['internal_leak_isolated'] == {'rate': 2 / 3, 'runs': 2, 'of': 3}
    assert r['internal_leak_isolated_detected'] == {'rate': 1.0, 'runs': 2, 'of': 2}
    # reported: I_m = 1 or a class: valve_gain x2, p1_bias (friction 'none' was not reported)
    assert r['misblamed_on_internal_leak'] == {'rate': 1 / 3, 'runs': 1, 'of': 3}
    assert r['paper_blames_internal_leak'] == {'rate': 2 / 4, 'runs': 2, 'of': 4}
    assert r['fault_free_none'] == {'rate': 0.5, 'runs': 1, 'of': 2}
    assert r['right_class'] == {'rate': 4 / 5, 'runs': 4, 'of': 5}
    assert r['bias_friction_from_residuals'] == {'rate': 0.5, 'runs': 1, 'of': 2}
    assert abs(r['median_detection_to_isolation_s'] - 0.4) < 1e-12   # 0.4, 1.0, 0.4 s
    assert any('misblamed on internal leak: 33.3 %' in s for s in ir.rate_lines(r))


def test_confusion_png(tmp_path):
    p = ir.draw_confusion(ROWS, tmp_path / 'cm.png', 'test')
    assert p.exists() and p.stat().st_size > 1000
    assert ir.draw_confusion([], tmp_path / 'none.png') is None
