"""What a person gets from the run/analyze, simulate and compare reports (issue 16 A).

The reports are read as a browser shows them: the visible text of report.html parsed
(:mod:`report_text`), the figures decoded; every assertion is about what a reader sees.
"""
import json

import numpy as np
import pytest

from analysis_helpers import write_run
from conftest import compiled_core
from report_text import visible
from hydro_ftc.analysis import analyze, compare, plots
from hydro_ftc.analysis.verdict import (PAPER_CASES, compare_verdict, false_alarm_rises, paper_case,
                                        run_verdict)
from hydro_ftc.app import simulate as simulate_cli
from hydro_ftc.core.metric_names import EPISODE_METRICS, RUN_METRICS, describe, display
from hydro_ftc.core.metrics import METRIC_KEYS
from hydro_ftc.core.params import load_scenario, with_overrides


@pytest.fixture(scope='module')
def case1(scenarios_dir):
    """The paper's Case 1 (C_t 4.5e-7, mu 10, T_f 6 s), cut to 7 s: detected at 6.02 s. Run
    by the compiled core (equal to simulate() to 1e-9, test_batch.py): the reports are read
    from the bags written of these traces."""
    base = with_overrides(load_scenario(scenarios_dir / 'case1.yaml'), {'sim.duration_s': 7.0})
    out = {}
    for ctl in ('nrc', 'ftc'):
        scen = with_overrides(base, {'design.controller': ctl})
        out[ctl] = (scen,) + compiled_core(scen)
    return out


@pytest.fixture(scope='module')
def bags(case1, tmp_path_factory):
    root = tmp_path_factory.mktemp('bags')
    return {ctl: write_run(root / f'case1_{ctl}', scen, trace,
                           custom_data={'use_sim_time': 'true'})
            for ctl, (scen, trace, _) in case1.items()}


@pytest.fixture(scope='module')
def analyzed(bags, tmp_path_factory):
    out = tmp_path_factory.mktemp('an') / 'report'
    assert analyze.main([str(bags['ftc']), '--out', str(out)]) == 0
    return out, json.loads((out / 'metrics.json').read_text())


def test_every_metric_key_is_declared_with_a_unit_and_a_definition():
    declared = {m.key for m in RUN_METRICS}
    assert set(METRIC_KEYS) <= declared
    for m in RUN_METRICS + EPISODE_METRICS:
        assert m.name and m.definition and ('_' not in m.key or m.key not in m.name), m
    assert display('rms_z1_m_last5', 0.001341) == '1.341 mm'
    assert display('true_detection_rate', 0.9737) == '97.4 %'
    assert display('theta_hat_final', 1.022e-7) == '1.022e-07 m³/(s·√Pa)'
    assert display('first_detection_s', None) == '-'
    assert describe('samples').text(30000) == '30000'


def test_analyze_report_says_the_result_in_words_first(analyzed, case1):
    out, m = analyzed
    page = visible((out / 'report.html').read_text())
    text = page.text
    verdict = page.sections['Verdict']
    assert text.index('Verdict') < text.index('Results') < text.index('Figures')
    det = m['first_detection_s']
    assert 6.0 < det < 6.1
    assert f'detected at {det:.3f} s, {det - 6.0:.3f} s after the onset at 6.000 s' in verdict
    assert f'{abs(m["fault_leak_at_detection_lpm"]):.2f} L/min at the detection' in verdict
    assert f'{m["max_fault_leak_flow_lpm"]:.2f} L/min at its peak' in verdict
    assert 'False alarms: none before the onset' in verdict
    assert f'{m["rms_z1_m_1_to_tf"] * 1e3:.2f} mm before the fault' in verdict
    assert f'{m["rms_z1_m_last5"] * 1e3:.2f} mm in the last 5 s' in verdict
    # the paper's published value beside ours
    assert 'Paper (Case 1 (abrupt), Yao et al. 2014 Fig. 4): detected at 6.00 s' in verdict
    assert f'ours: {det:.3f} s' in verdict


def test_analyze_report_names_and_units_raw_keys_only_collapsed(analyzed):
    out, m = analyzed
    html_text = (out / 'report.html').read_text()
    shown = visible(html_text).text
    for key in [k for k in METRIC_KEYS if '_' in k]:   # raw keys are not what one sees ...
        assert key not in shown, key
    everything = visible(html_text, open_details=True).text
    for key in ('rms_z1_m_last5', 'true_detection_rate', 'first_detection_s'):
        assert key in everything                 # ... unless "All metrics" is opened
    assert 'All metrics (raw keys of metrics.json)' in shown
    results = visible(html_text).sections['Results']
    # z1 in mm, rates in %, theta_hat with its unit
    assert f'RMS tracking error, last 5 s mm {m["rms_z1_m_last5"] * 1e3:.3f}' in results
    assert f'true detection rate % {m["true_detection_rate"] * 100:.3g}' in results
    assert 'final estimate theta_hat of C_t m³/(s·√Pa)' in results


def test_figures_have_captions_saying_what_they_show(analyzed):
    out, _ = analyzed
    page = visible((out / 'report.html').read_text())
    assert len(page.captions) == len(page.images) == 6  # 5 of the paper's kinds + pressures
    for cap in page.captions:
        assert '.png' not in cap and len(cap.split()) >= 10, cap
    joined = ' '.join(page.captions)
    for words in ('tracking error z1', 'V3 (39) against its threshold Vr (42)',
                  'theta_hat (47)', 'Internal leakage', 'Valve command u'):
        assert words in joined


def test_lockstep_report_shows_no_wall_clock_jitter(analyzed):
    out, m = analyzed
    assert m['timing']['log_clock'] == 'sim'
    page = visible((out / 'report.html').read_text())
    assert 'jitter p99' not in page.text and '(ms)' not in page.text
    assert 'lockstep run: no wall-clock loop timing' in page.text
    # the clock note is prose (wrapped), not a preformatted line cut at the right edge
    assert not page.pre
    assert 'not wall-clock timing' in page.sections['Clock of the log times']


def test_realtime_report_keeps_the_loop_timing(bags, tmp_path):
    bag = bags['nrc']
    meta = bag / 'metadata.yaml'
    real = tmp_path / 'rt' / 'bag'
    import shutil
    shutil.copytree(bag, real)
    shutil.copy(bag.parent / 'params.yaml', real.parent / 'params.yaml')
    (real / 'metadata.yaml').write_text(meta.read_text().replace("use_sim_time: 'true'",
                                                                 "use_sim_time: 'false'"))
    assert analyze.main([str(real), '--out', str(tmp_path / 'o'), '--no-plots']) == 0
    rows = analyze.timing_rows(json.loads((tmp_path / 'o' / 'metrics.json').read_text())
                               ['timing'])
    assert 'jitter p99 (ms)' in rows[0]


def test_leakage_legend_does_not_cover_the_data(case1, tmp_path):
    _, trace, _ = case1['ftc']
    fig = plots.leakage_figure(trace, 'case 1')
    fig.canvas.draw()
    ax = fig.axes[0]
    legend = ax.get_legend().get_window_extent()
    axes = ax.get_window_extent()
    assert legend.y1 <= axes.y0 or legend.x1 <= axes.x0 or legend.x0 >= axes.x1
    path = plots._finish(fig, tmp_path / 'l.png')
    import matplotlib.image
    img = matplotlib.image.imread(path)
    red = (img[..., 0] > 0.7) & (img[..., 1] < 0.3) & (img[..., 2] < 0.3)
    assert red.sum() > 200          # the fault leak curve is drawn


def test_episode_table_and_verdict_per_episode(tmp_path):
    eps = [{'onset_s': 5.0, 'end_s': 10.0, 'ct_true': 4.5e-7, 'mu_true': 10.0,
            'first_detection_s': 5.02, 'detection_delay_s': 0.02,
            'fault_leak_at_detection_lpm': 3.1, 'max_fault_leak_flow_lpm': 38.0,
            'theta_hat_end': 5e-7},
           {'onset_s': 16.0, 'end_s': None, 'ct_true': 1e-7, 'mu_true': 0.5,
            'first_detection_s': None, 'detection_delay_s': None,
            'fault_leak_at_detection_lpm': None, 'max_fault_leak_flow_lpm': 2.5,
            'theta_hat_end': 1e-8}]
    m = {'first_detection_s': 5.02, 'sim_seconds': 20.0, 'ct_true': 1e-7, 'episodes': eps,
         'controller': 'ftc'}
    lines = run_verdict(m)
    assert lines[0] == '2 fault episodes in 20.0 s:'
    assert 'Episode 1' in lines[1] and 'detected at 5.020 s, 0.020 s after its onset' in lines[1]
    assert 'Episode 2' in lines[2] and 'not detected (peak leak 2.50 L/min)' in lines[2]
    html_path = plots.write_report(tmp_path, 'episodes', {'FTC': m}, [], verdict=lines)
    page = visible(html_path.read_text())
    table = page.sections['Fault episodes (FTC)']
    assert 'onset (s)' in table and 'detected at (s)' in table and 'peak leak (L/min)' in table
    assert '16.000' in table and '38.000' in table


def test_paper_cases_and_false_alarms():
    assert [c.published_detection_s for c in PAPER_CASES] == [6.00, 6.33, None]
    assert paper_case(1e-7, 0.5, 6.0).name.startswith('Case 2')
    assert paper_case(1e-7, 0.5, 5.0) is None
    m = {'ct_true': 1.2e-8, 'first_detection_s': None, 'sim_seconds': 30.0,
         'alarm_time_before_fault_s': 0.0, 'max_fault_leak_flow_lpm': 1.01}
    lines = run_verdict(m, 'ftc', (1.2e-8, 5.0, 6.0))
    assert 'NOT detected in 30.0 s' in lines[0]
    assert lines[-1].endswith('never detected; ours: not detected (agrees).')
    one = [{'onset_s': 6.0, 'end_s': None}]
    assert false_alarm_rises([0.5, 1.0, 2.0, 3.0, 7.0], [1, 0, 1, 0, 1], one) == (2, 0.5)
    free = {'ct_true': 0.0, 'first_detection_s': 2.0, 'alarm_time_before_fault_s': 0.5,
            'first_false_alarm_s': 2.0, 'sim_seconds': 10.0}
    lines = run_verdict(free, 'nrc', false_alarms=2)
    assert 'false alarm' in lines[0]
    assert lines[1] == '2 false alarm(s): the flag was up for 0.500 s of the run, first at 2.000 s.'


@pytest.mark.slow  # compare's figures of two 7 s runs: ~4 s of CPU (its numbers
# equal the simulator's in the quick run: test_analysis_bag.py::test_compare)
def test_compare_report_difference_column_and_verdict(bags, tmp_path):
    out = tmp_path / 'cmp'
    assert compare.main([str(bags['nrc']), str(bags['ftc']), '--out', str(out)]) == 0
    m = json.loads((out / 'metrics.json').read_text())
    page = visible((out / 'report.html').read_text())
    line = page.sections['Verdict'].split('NRC')[0]
    a, b = m['NRC']['rms_z1_m_last5'] * 1e3, m['FTC']['rms_z1_m_last5'] * 1e3
    assert b < a
    assert f'FTC cuts the last-5 s RMS tracking error from {a:.2f} mm (NRC) to {b:.2f} mm' \
        in page.sections['Verdict'], line
    results = page.sections['Results']
    assert 'difference FTC - NRC' in results
    assert f'RMS tracking error, last 5 s mm {a:.3f} {b:.3f} {b - a:+.3f} (FTC better)' \
        in results
    assert 'jitter p99' not in page.text and '(ms)' not in page.text


def test_compare_verdict_wording():
    assert compare_verdict('NRC', {'rms_z1_m_last5': 0.0112, 'first_detection_s': 6.6},
                           'FTC', {'rms_z1_m_last5': 0.00134, 'first_detection_s': 6.6}) == (
        'FTC cuts the last-5 s RMS tracking error from 11.20 mm (NRC) to 1.34 mm (88 % less); '
        'both detect at the same time.')


@pytest.mark.slow  # two 7 s Python runs and 8 figures: ~5 s of CPU
def test_simulate_report_verdict_for_both_controllers(scenarios_dir, tmp_path):
    out = tmp_path / 'sim'
    assert simulate_cli.main([str(scenarios_dir / 'case3.yaml'), '--set', 'sim.duration_s=7.0',
                              '--out', str(out)]) == 0
    page = visible((out / 'report.html').read_text())
    verdict = page.sections['Verdict']
    assert 'Comparison' in verdict and 'FTC' in verdict and 'NRC' in verdict
    assert 'NOT detected in 7.0 s' in verdict
    assert 'Paper (Case 3 (slight), Yao et al. 2014 Fig. 12): never detected' in verdict


@pytest.mark.slow  # two 7 s Python runs and 8 figures: ~6 s of CPU
def test_simulate_report_difference_reads_ftc_minus_nrc_with_words(scenarios_dir, tmp_path):
    """simulate's difference column is the compared run minus the baseline (FTC - NRC), as
    compare's: its sign and the words say which controller did better (main aa8fed8 showed
    'difference NRC - FTC', a positive number for FTC's smaller error, and no words)."""
    out = tmp_path / 'sim'
    assert simulate_cli.main([str(scenarios_dir / 'case1.yaml'), '--set', 'sim.duration_s=7.0',
                              '--out', str(out)]) == 0
    ftc = json.loads((out / 'metrics.json').read_text())
    nrc = json.loads((out / 'metrics_nrc.json').read_text())
    page = visible((out / 'report.html').read_text())
    results = page.sections['Results']
    assert results.startswith('quantity unit NRC FTC difference FTC - NRC definition'), results
    a, b = nrc['rms_z1_m_last5'] * 1e3, ftc['rms_z1_m_last5'] * 1e3
    assert b < a
    assert f'RMS tracking error, last 5 s mm {a:.3f} {b:.3f} {b - a:+.3f} (FTC better)' \
        in results
    # no direction (the truth, a time): the signed number alone; equal values say so
    assert f'true fault coefficient C_t m³/(s·√Pa) {nrc["ct_true"]:.4g} {ftc["ct_true"]:.4g} 0 ' \
        in results
    md = (out / 'report.md').read_text()
    assert '| quantity | unit | NRC | FTC | difference FTC - NRC | definition |' in md
    # the same wording as compare's
    assert page.sections['Verdict'].startswith(
        f'Comparison FTC cuts the last-5 s RMS tracking error from {a:.2f} mm (NRC)')


def test_metric_difference_words():
    rms = describe('rms_z1_m_last5')
    assert rms.difference(0.0112, 0.00134, 'FTC') == '-9.860 (FTC better)'
    assert rms.difference(0.00134, 0.0112, 'NRC') == '+9.860 (NRC worse)'
    assert rms.difference(0.001, 0.001, 'FTC') == '0 (same)'
    assert rms.difference(None, 0.001, 'FTC') == '-'
    assert describe('true_detection_rate').difference(0.5, 0.9, 'B') == '+40 (B better)'
    assert describe('first_detection_s').difference(6.6, 6.5, 'B') == '-0.100'


def test_analyze_prints_progress_for_a_long_bag(bags, capsys):
    prog = analyze.ChunkProgress(7000, every_s=0.0)
    prog({'sample': np.arange(0, 3500, dtype=float)})
    err = capsys.readouterr().err
    assert 'analyze:  50.0 % of 7,000 samples read' in err and 's left' in err


def test_run_progress_has_an_eta():
    from hydro_ftc.app.progress import Progress

    class Say:
        lines = []

        def say(self, text):
            self.lines.append(text)

    p = Progress(Say(), 30.0, now=0.0)
    p.update(2.0, 4.0, 0, 'running')       # 4 simulated s in 2 s: RTF 2, 26 s left -> 13 s
    assert 'ETA 13 s' in Say.lines[-1]


def test_verdict_of_a_run_that_ends_before_the_onset():
    """A scheduled leak that never came into force (the run ended at or before T_f) is not
    "NOT detected": there was nothing to detect, and no paper comparison (main aa8fed8 said
    "NOT detected ... (the fault leak peaked at 0.00 L/min)" and "ours: not detected")."""
    m = {'ct_true': 4.5e-7, 'first_detection_s': None, 'sim_seconds': 6.0, 'fault_time_s': 0.0,
         'max_fault_leak_flow_lpm': 0.0, 'alarm_time_before_fault_s': 0.0}
    lines = run_verdict(m, 'ftc', (4.5e-7, 10.0, 6.0))
    assert lines[0] == ('Leak C_t = 4.5e-07 m³/(s·√Pa): never in force - the 6.0 s run ended '
                        'before its onset, so there was nothing to detect.')
    assert not any('NOT detected' in ln for ln in lines)
    assert lines[-1].endswith('no comparison - this run ended before the fault\'s onset.')
    flagged = run_verdict(dict(m, first_detection_s=2.5), 'ftc')
    assert flagged[0].endswith('the fault flag rose at 2.500 s: a false alarm.')


def test_ftc_verdict_compares_theta_hat_with_c_t_only_for_a_detected_leak_in_force():
    """b2412ef said "theta_hat ends at 0 against C_t = 4.5e-07" for a run that ended before
    the onset: an estimate that never ran, read as a wrong estimate."""
    base = {'ct_true': 4.5e-7, 'rms_z1_m_1_to_tf': 1e-3, 'rms_z1_m_last5': 2e-3,
            'theta_hat_final': 0.0, 'sim_seconds': 6.0}
    never = controller_line(run_verdict(dict(base, fault_time_s=0.0, first_detection_s=None),
                                        'ftc'))
    assert 'the leak was never in force, so the adaptation never switched on' in never
    assert 'against C_t' not in never
    missed = controller_line(run_verdict(dict(base, fault_time_s=4.0, first_detection_s=None),
                                         'ftc'))
    assert 'the leak was never detected, so the adaptation never switched on' in missed
    false_alarm = controller_line(run_verdict(dict(base, fault_time_s=0.0, first_detection_s=2.5,
                                                   theta_hat_final=1e-7), 'ftc'))
    assert 'never in force: theta_hat ends at 1e-07' in false_alarm
    assert 'against C_t' not in false_alarm
    caught = controller_line(run_verdict(dict(base, fault_time_s=4.0, first_detection_s=6.4,
                                              theta_hat_final=4.1e-7), 'ftc'))
    assert 'theta_hat ends at 4.1e-07 against C_t = 4.5e-07' in caught


def controller_line(lines):
    (line,) = [ln for ln in lines if ln.startswith('FTC (adaptive')]
    return line


def test_false_alarms_after_a_fault_episode_are_not_said_to_be_before_the_onset():
    """A live injection at 5.002 s, the fault cleared at 6.505 s, the alarm cleared and raised
    again at 6.609 s with no fault in force (the realtime run of test/test_graph_replay.py). On
    2a3f15d the verdict read "False alarms before the onset: at least one, first at 6.609 s;
    the flag was up for 0.000 s before the fault" - before an onset at 5.002 s."""
    episode = {'onset_s': 5.002, 'end_s': 6.505}
    times, flags = [5.133, 6.52, 6.609, 8.0], [1, 0, 1, 1]
    assert false_alarm_rises(times, flags, [episode]) == (1, 6.609)
    assert false_alarm_rises([4.0, 4.5, 5.1], [1, 0, 1], [episode]) == (1, 4.0)  # 5.1: detection
    m = {'ct_true': 4.5e-7, 'first_detection_s': 5.133, 'detection_delay_s': 0.131,
         'sim_seconds': 8.359, 'alarm_time_before_fault_s': 0.0, 'first_false_alarm_s': 6.609,
         'fault_free_time_s': 6.863, 'false_detection_rate': 0.3481,
         'episodes': [dict(episode, first_detection_s=5.133, detection_delay_s=0.131)]}
    lines = run_verdict(m, 'ftc', false_alarms=1)
    said = [ln for ln in lines if ln.startswith('False alarms')]
    assert said == ['False alarms while no fault was in force: 1, the flag up for 2.389 s of '
                    'the 6.863 s without a fault (34.8 %), first at 6.609 s, after the fault '
                    'from 5.002 s to 6.505 s had ended.'], lines
    assert not any('before the onset' in ln for ln in lines), lines
    # the estimate is compared with C_t at the fault's end, not at the run's (no fault there)
    m.update(theta_hat_final=1.416e-8, rms_z1_m_1_to_tf=0.0155, rms_z1_m_last5=0.030)
    m['episodes'][0].update(theta_hat_end=5.964e-7, ct_true=4.5e-7)
    ftc = [ln for ln in run_verdict(m, 'ftc') if ln.startswith('FTC')]
    assert ftc and ('theta_hat was 5.96e-07 at the end of the fault from 5.002 s to 6.505 s, '
                    'against its C_t = 4.5e-07' in ftc[0]), ftc
    assert 'it ends the run at 1.42e-08, with no fault in force' in ftc[0], ftc
    assert 'ends at 1.42e-08 against' not in ftc[0], ftc   # 2a3f15d
    # a single episode to the end of the run: all the fault-free time is before its onset
    case1 = {'ct_true': 4.5e-7, 'first_detection_s': 6.02, 'detection_delay_s': 0.02,
             'sim_seconds': 30.0, 'alarm_time_before_fault_s': 0.0, 'first_false_alarm_s': None,
             'fault_free_time_s': 6.0, 'false_detection_rate': 0.0,
             'episodes': [{'onset_s': 6.0, 'end_s': None}]}
    assert 'False alarms: none before the onset (6.000 s without a fault).' in run_verdict(
        case1, 'ftc')

