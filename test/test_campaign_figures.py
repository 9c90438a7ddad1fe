"""Campaign figures and the numbers they state (issue 13 items 3-4, issue 16 A): exact
binomial / Poisson bounds, the smallest detectable leak interpolated with its interval (not a
grid value), false alarms with their exposure and 95 % upper bound, the delay heat map keeps a
labelled point's mu and draws no empty colour bar, P vs leak has one panel per sensor grade
with named axes, and the report says the result in words before figures before tables."""
import math

import pytest

from hydro_ftc.campaign import figures, statistics, stats
from hydro_ftc.campaign.runner import run_campaign
from hydro_ftc.campaign.spec import load_spec

from conftest import ROOT
from report_text import visible

FIG = {'detection_within_s': 1.0, 'probability': 0.95, 'false_alarm_max': 0.05,
       'leak': 'max_fault_leak_flow_lpm', 'noise_key': None}
BASE = {'fault.mu': 0.5}


def test_exact_bounds():
    lo, hi = stats.binomial_interval(20, 20)
    assert hi == 1.0 and lo == pytest.approx(0.025 ** (1 / 20), rel=1e-9)     # 0.832
    lo, hi = stats.binomial_interval(10, 20)
    assert (lo, hi) == (pytest.approx(0.27196, abs=1e-5), pytest.approx(0.72804, abs=1e-5))
    assert stats.binomial_upper(0, 20) == pytest.approx(1 - 0.05 ** (1 / 20), rel=1e-9)
    assert stats.poisson_rate_upper(0, 1.67) == pytest.approx(-math.log(0.05) / 1.67, rel=1e-9)
    assert stats.poisson_rate_upper(4, 2.0) == pytest.approx(9.1535 / 2.0, rel=1e-4)  # chi2/2
    x, where = stats.crossing([1.0, 2.0, 4.0], [0.2, 0.9, 1.0], 0.95)
    assert where == 'interpolated' and x == pytest.approx(2.0 * 2 ** 0.5)
    assert stats.crossing([1.0, 2.0], [1.0, 1.0], 0.95) == (1.0, 'at_or_below_grid')
    assert stats.crossing([1.0, 2.0], [0.1, 0.5], 0.95) == (None, 'above_grid')


def _run(leak, detected, ct, label='good', mu=10.0, false_alarm=False, first_fa=None,
         delay=0.25, t_f=6.0, end=10.0):
    return {'faulty': ct > 0, 't_f_s': t_f, 'sim_seconds': end, 'fault.ct': ct, 'ct_true': ct,
            'label': label, 'fault.mu': mu, 'detected': detected,
            'detection_delay_s': delay if detected else None, 'false_alarm': false_alarm,
            'first_false_alarm_s': first_fa, 'max_fault_leak_flow_lpm': leak,
            'fault_free_time_s': t_f if ct > 0 else end}


def _levels(spec, n=20, label='good', mu=10.0):
    """Runs of leak levels {leak: detected count of n}."""
    rows = []
    for i, (leak, k) in enumerate(spec.items()):
        ct = 1e-9 * (i + 1)
        rows += [_run(leak, j < k, ct, label, mu) for j in range(n)]
    return rows


def test_smallest_leak_is_an_interpolated_point_with_an_interval():
    rows = _levels({0.5: 0, 1.13: 9, 1.5: 20, 2.7: 20})        # P_D 0, 0.45, 1, 1
    best = statistics.smallest_leak(statistics.level_table(rows, FIG), 0.95)
    assert best['where'] == 'interpolated'
    assert 1.13 < best['leak_lpm'] < 1.5                         # not the grid step 1.5
    f = (0.95 - 0.45) / (1.0 - 0.45)
    assert best['leak_lpm'] == pytest.approx(math.exp(math.log(1.13) + f * math.log(1.5 / 1.13)))
    assert best['grid_leak_lpm'] == 1.5
    # 20 of 20 cannot show P_D >= 0.95 at 95 % (lower bound 0.83): the interval's upper end
    # lies above the grid; its lower end below the point
    assert best['leak_hi_lpm'] is None
    assert best['leak_lo_lpm'] is not None and best['leak_lo_lpm'] < best['leak_lpm']
    assert 'above the grid' in statistics.leak_text(best)


def test_false_alarms_come_with_exposure_and_upper_bound():
    rows = [_run(0.0, False, 0.0) for _ in range(100)]           # 100 fault-free 10 s runs
    fa = statistics.false_alarm_stats(rows)
    assert fa['false_alarms'] == 0 and fa['exposure_h'] == pytest.approx(1000 / 3600)
    assert fa['per_h_upper'] == pytest.approx(-math.log(0.05) / (1000 / 3600), rel=1e-9)
    assert fa['P_FA_upper'] == pytest.approx(1 - 0.05 ** (1 / 100), rel=1e-9)
    text = statistics.fa_text(fa)
    assert '0 false alarm(s) in 100 runs' in text and '0.278 h at risk' in text
    assert '< 10.8 /h at 95 %' in text
    # a latched alarm ends the time at risk of its run
    rows[0] = _run(0.0, False, 0.0, false_alarm=True, first_fa=1.0)
    fa = statistics.false_alarm_stats(rows)
    assert fa['exposure_h'] == pytest.approx(991 / 3600)
    assert fa['false_alarms'] == 1 and fa['per_h'] == pytest.approx(3600 / 991, rel=1e-12)
    # the exact one-sided 95 % bounds of 1 event, solved here by bisection: Poisson
    # e^-L (1 + L) = 0.05, binomial (1 - p)^100 + 100 p (1 - p)^99 = 0.05
    lam = _bisect(lambda x: math.exp(-x) * (1 + x) - 0.05, 0.0, 50.0)
    p_up = _bisect(lambda p: (1 - p) ** 100 + 100 * p * (1 - p) ** 99 - 0.05, 0.0, 1.0)
    assert lam == pytest.approx(4.7439, abs=1e-4)
    assert fa['per_h_upper'] == pytest.approx(lam / (991 / 3600), rel=1e-9)
    assert fa['P_FA_upper'] == pytest.approx(p_up, rel=1e-9)
    row = statistics.summary_rows(rows, ['label'], FIG)[0]
    assert row['exposure_h'] == pytest.approx(991 / 3600, rel=1e-12)
    assert row['false_alarms_per_h_upper95'] == pytest.approx(lam / (991 / 3600), rel=1e-9)
    assert row['P_FA_upper95'] == pytest.approx(p_up, rel=1e-9)


def _bisect(f, lo, hi):
    """The root of a function that is decreasing on [lo, hi] (f(lo) > 0 > f(hi))."""
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def _smoke_rows():
    """The smoke campaign's shape: labelled points with their own mu, case3 never detected."""
    return [_run(4.0, True, 4.5e-7, 'case1', 10.0), _run(2.0, True, 1e-7, 'case2', 0.5),
            _run(1.0, False, 1.2e-8, 'case3', 5.0), _run(0.0, False, 0.0, 'fault_free', 10.0)]


def test_delay_heat_map_keeps_a_labelled_points_mu(monkeypatch, tmp_path):
    panels = statistics.delay_panels(_smoke_rows(), ['label'], BASE)
    mus = {statistics.label(c): m for c, _, m, _, _ in panels}
    assert mus == {'case1': [10.0], 'case2': [0.5], 'case3': [5.0]}   # not the base 0.5
    # nothing detected: no empty colour bar
    only3 = [r for r in _smoke_rows() if r['label'] in ('case3', 'fault_free')]
    only3.append(_run(1.0, False, 1.2e-8, 'case3b', 5.0))
    assert statistics.delay_scale(statistics.delay_panels(only3, ['label'], BASE)) is None
    import matplotlib.figure     # here, not at collection: ~0.5 s in every xdist worker
    bars = []
    orig = matplotlib.figure.Figure.colorbar
    monkeypatch.setattr(matplotlib.figure.Figure, 'colorbar',
                        lambda self, *a, **k: bars.append(1) or orig(self, *a, **k))
    # one C_t x mu cell per panel (the smoke campaign's points): no heat map at all
    assert figures.plot_delay_heatmap(_smoke_rows(), ['label'], BASE, tmp_path / 'h0.png') \
        is None and not (tmp_path / 'h0.png').exists()
    # two leak levels per point: a heat map, a colour bar per panel with a detection
    rows = _smoke_rows() + [_run(8.0, True, 9e-7, 'case1', 10.0),
                            _run(4.0, True, 2e-7, 'case2', 0.5),
                            _run(2.0, False, 2.4e-8, 'case3', 5.0)]
    only3 += [_run(2.0, False, 2.4e-8, 'case3', 5.0), _run(2.0, False, 2.4e-8, 'case3b', 5.0)]
    assert figures.plot_delay_heatmap(only3, ['label'], BASE, tmp_path / 'h.png').is_file()
    assert bars == []
    figures.plot_delay_heatmap(rows, ['label'], BASE, tmp_path / 'h2.png')
    assert len(bars) == 2                  # case1, case2; case3 (never detected) none


def test_p_vs_leak_one_panel_per_grade_with_named_axes(monkeypatch, tmp_path):
    rows = []
    for grade in ('lab', 'good', 'basic'):
        for mu in (0.5, 2.0, 10.0):
            rows += _levels({0.5: 0, 1.5: 15, 2.7: 20}, n=4, label=grade, mu=mu)
    saved = []
    monkeypatch.setattr(figures, '_save', lambda fig_, path: saved.append(fig_) or path)
    figures.plot_p_vs_leak(rows, ['label', 'fault.mu'], FIG, tmp_path / 'p.png')
    axes = [ax for ax in saved[0].axes if ax.get_visible()]
    assert [ax.get_title() for ax in axes] == ['lab', 'good', 'basic']
    for ax in axes:
        assert len(ax.get_legend().get_texts()) == 3                  # one curve per mu
        assert 'L/min' in ax.get_xlabel() and 'max_fault_leak_flow_lpm' not in ax.get_xlabel()
    saved.clear()
    rows = [dict(r, **{'sensor.noise_p1_pa': 1e4 * (1 + (r['label'] == 'basic'))})
            for r in rows]
    figures.plot_p_vs_noise(rows, ['label'], dict(FIG, noise_key='sensor.noise_p1_pa'),
                            tmp_path / 'n.png')
    assert saved[0].axes[0].get_xlabel() == 'sensor noise p1 (Pa)'


def test_campaign_report_words_then_figures_then_tables(tmp_path):
    run_campaign(load_spec(ROOT / 'config' / 'campaigns' / 'smoke.yaml'), tmp_path,
                 progress=None)
    page = visible((tmp_path / 'report.html').read_text())
    text = page.text
    assert text.index('Verdict') < text.index('Figures') < text.index('Per leak level')
    verdict = page.sections['Verdict']
    assert 'h at risk' in verdict and '/h at 95 %' in verdict
    assert 'case1:' in verdict and 'case3:' in verdict
    # each point is one C_t x mu cell: the heat map and P-vs-leak are left out, and the
    # report says why; the figures it has carry captions, not file names
    assert 'one C_t x mu cell per condition' in text and 'one leak level per condition' in text
    assert 'Smallest detectable leak per condition (P_D >=' in text
    assert 'delay heatmap' not in text
    # the tables name their columns with units; summary.json keeps the keys
    assert 'false alarms, 95 % upper bound (1/h)' in text and 'hours at risk (h)' in text
    for key in ('smallest_leak_lo_lpm', 'false_alarms_per_h_upper95', 'exposure_h',
                'p_detect_within_lo'):
        assert key not in text, key
    summary = (tmp_path / 'summary.json').read_text()
    assert 'exposure_h' in summary and 'smallest_leak_lo_lpm' in summary


def test_statistics_are_numbers_only_and_the_figures_module_only_draws():
    """Issue 30 item 5: campaign/statistics.py (the numbers) imports no matplotlib;
    campaign/figures.py holds the plots and nothing else."""
    import subprocess
    import sys
    code = ('import sys, hydro_ftc.campaign.statistics as s; '
            'print("matplotlib" in sys.modules, hasattr(s, "plt"))')
    res = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True)
    assert res.stdout.split() == ['False', 'False']
    own = {n for n, v in vars(figures).items()
           if callable(v) and getattr(v, '__module__', None) == figures.__name__}
    assert own and all(n.startswith('plot_') for n in own - {
        '_save', 'axis_label', 'readable_log_ticks', 'make_figures'}), own
