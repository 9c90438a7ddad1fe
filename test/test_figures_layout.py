"""Every figure a report shows keeps its text on the canvas and its labels apart (issue 28
section 2), checked with test/figure_layout.py on the figures as the commands save them."""
import pytest

from analysis_helpers import ROOT, cli, write_run
from figure_layout import SavedFigures, layout_problems
from hydro_ftc.core.params import load_scenario, with_overrides
from hydro_ftc.core.simulator import simulate


def test_the_checker_finds_a_clipped_title_and_overlapping_ticks():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(2, 2))
    ax.set_title('a title far too long for a two-inch figure of a report')
    ax.set_xticks(range(3), ['a long tick label', 'another long one', 'a third'])
    problems = layout_problems(fig)
    plt.close(fig)
    assert any('leaves the canvas' in p and 'a title' in p for p in problems), problems
    assert any("'a long tick label' overlaps 'another long one'" in p for p in problems)


def test_analyze_and_compare_figures_are_laid_out(monkeypatch, tmp_path, scenarios_dir):
    scen = with_overrides(load_scenario(scenarios_dir / 'case1.yaml'),
                          {'sim.duration_s': 1.0, 'fault.t_f_s': 0.5})
    trace, _ = simulate(scen)
    bag = write_run(tmp_path / 'run', scen, trace)
    saved = SavedFigures().install(monkeypatch)
    assert cli(['analyze', str(bag), '--out', str(tmp_path / 'a')]).returncode == 0
    assert cli(['compare', str(bag), str(bag), '--out', str(tmp_path / 'c')]).returncode == 0
    assert len(saved.problems) >= 10 and saved.bad() == {}
    assert 'pressures_ftc.png' in saved.problems  # P1/P2 are in the report (issue 28)
    page = (tmp_path / 'a' / 'report.md').read_text()
    assert 'Chamber pressures (FTC): P1 and P2 in MPa' in page


@pytest.mark.slow
def test_campaign_figures_are_laid_out(monkeypatch, tmp_path):
    """The smallest-leak campaign's figures (P_D vs leak over 0.85-1.5 L/min, the isolation
    confusion matrix): the clipped title and labels of the issue, and readable log ticks."""
    spec = (ROOT / 'config/campaigns/smallest_leak.yaml').read_text()
    spec = (spec.replace('repetitions: 20', 'repetitions: 1')
            .replace('sim.duration_s: 10.0', 'sim.duration_s: 7.0')
            .replace('{logspace: [1.0e-8, 1.7782794e-8, 9]}', '1.0e-8, 1.7782794e-8')
            .replace('base: ../scenarios/case2.yaml',
                     f'base: {ROOT / "config/scenarios/case2.yaml"}'))
    path = tmp_path / 'spec.yaml'
    path.write_text(spec)
    saved = SavedFigures().install(monkeypatch)
    res = cli(['campaign', str(path), '--out', str(tmp_path / 'c'), '--quiet'])
    assert res.returncode == 0, res.stderr
    assert {'p_vs_leak.png', 'confusion.png'} <= set(saved.problems), saved.problems
    assert saved.bad() == {}


@pytest.mark.slow
def test_design_threshold_figures_are_laid_out_and_no_one_cell_heat_map(monkeypatch, tmp_path):
    saved = SavedFigures().install(monkeypatch)
    res = cli(['design-threshold', '--leak-lpm', '3', '--duration', '2.5', '--t-f', '1.5',
               '--delta-q', '1000,2000', '--eps3', '1000', '--persistence', '0.003',
               '--out', str(tmp_path / 'd'), '--quiet'])
    assert res.returncode in (0, 1), res.stderr  # 1: no setting qualifies (still a report)
    assert saved.problems and saved.bad() == {}
    # one C_t and one mu per setting: a heat map of one cell per panel says nothing
    assert 'delay_heatmap.png' not in saved.problems and 'roc.png' in saved.problems
    md = (tmp_path / 'd' / 'report.md').read_text()
    assert 'one C_t x mu cell per condition' in md
    # the reader's order: a short verdict, the copyable YAML, the ranked table, then the rest
    verdict = md.split('## Verdict')[1].split('\n## ')[0]
    assert verdict.count('\n- ') <= 4, verdict
    order = [md.index(h) for h in ('## Verdict', '## The choice as a scenario file', '```\n/**:',
                                   '## Evidence (one row per setting, ranked', '## Metrics',
                                   '## Figures')]
    assert order == sorted(order)
    assert '| delta_q (N/s) | eps3 (N²/s) | persistence (s) |' in md  # names with units
    html = (tmp_path / 'd' / 'report.html').read_text()
    assert '<pre class="copy"><code>/**:\n  ros__parameters:\n' in html


def test_detection_figure_shows_the_alarm_as_a_flag_and_each_episodes_end(monkeypatch,
                                                                           tmp_path):
    """I_m is drawn as red spans in a band along the top (not a second curve that reads as a
    threshold), the time a fault is in force shaded, and a removed fault's end marked; a fault
    still in force at the end has no end line (censored)."""
    import numpy as np

    from hydro_ftc.analysis import plots
    t = np.arange(0, 3.0, 1e-3)
    ct = np.where((t > 0.5) & (t < 1.2), 1e-7, 0.0) + np.where(t > 2.0, 2e-7, 0.0)
    i_m = ((t > 0.6) & (t < 1.5)) | (t > 2.1)
    trace = {'t_s': t, 'v3': np.where(i_m, 5e4, 10.0), 'vr': np.full_like(t, 2e3),
             'i_m': i_m.astype(float), 'ct_true': ct, 't_f_s': np.where(t > 1.9, 2.0, 0.5)}
    spans = plots.fault_spans(trace)
    assert [e for *_, e in spans] == [True, False]
    assert np.allclose([x for a, b, _ in spans for x in (a, b)], [0.501, 1.2, 2.001, 2.999])
    figs = []
    monkeypatch.setattr(plots, '_finish', lambda fig, path: figs.append(fig) or path)
    plots.plot_detection(trace, tmp_path / 'd.png', 'x')
    (fig,) = figs
    assert len(fig.axes) == 1                       # no twin axis for I_m
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert labels.count('fault removed') == 1 and 'I_m = 1: alarm (45)' in labels
    assert 'fault in force (plant truth)' in labels
    removed = [ln for ln in fig.axes[0].lines if ln.get_label() == 'fault removed']
    assert np.allclose([float(ln.get_xdata()[0]) for ln in removed], [1.2])
    assert layout_problems(fig) == []
