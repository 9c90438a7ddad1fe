"""The campaign's isolation figures (hydro_ftc/campaign/isolation_report.py): confusion matrix
and target rates from results.csv rows, with their denominators."""
import pytest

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


def test_confusion_png(tmp_path, monkeypatch):
    """The drawn matrix: one row a true class, one column an isolated class (the order of
    ORDER), the cell colour the share of its row, a cell's text its runs and share; the PNG
    is an image of the figure's size."""
    import matplotlib.image
    from matplotlib.figure import Figure
    drawn = []
    save = Figure.savefig
    monkeypatch.setattr(Figure, 'savefig',
                        lambda fig, *a, **kw: (drawn.append(fig), save(fig, *a, **kw))[1])
    p = ir.draw_confusion(ROWS, tmp_path / 'cm.png', 'test')
    assert p == tmp_path / 'cm.png' and len(drawn) == 1
    ax = drawn[0].axes[0]
    classes = {'none', 'internal_leak', 'valve_gain', 'p1_bias', 'friction'}  # of ROWS
    rows_ = [t.get_text() for t in ax.get_yticklabels()]
    cols = [t.get_text() for t in ax.get_xticklabels()]
    assert rows_ == cols == [c for c in ir.ORDER if c in classes]
    counts = {('none', 'none'): 1, ('none', 'friction'): 1, ('internal_leak', 'internal_leak'): 2,
              ('internal_leak', 'none'): 1, ('valve_gain', 'internal_leak'): 1,
              ('valve_gain', 'valve_gain'): 1, ('p1_bias', 'p1_bias'): 1, ('friction', 'none'): 1}
    of = {t: sum(n for (a, _), n in counts.items() if a == t) for t in classes}
    share = ax.images[0].get_array()
    assert share.shape == (len(rows_), len(cols))
    for a, t in enumerate(rows_):
        for b, i in enumerate(cols):
            assert share[a, b] == pytest.approx(counts.get((t, i), 0) / of[t]), (t, i)
    texts = {(round(x.get_position()[1]), round(x.get_position()[0])): x.get_text()
             for x in ax.texts}
    assert texts == {(rows_.index(t), cols.index(i)): f'{n}\n{100 * n / of[t]:.0f} %'
                     for (t, i), n in counts.items()}
    img = matplotlib.image.imread(p)
    w, h = drawn[0].get_size_inches() * 110
    assert img.shape[:2] == (round(h), round(w))
    assert ir.draw_confusion([], tmp_path / 'none.png') is None
