"""`hydro-ftc analyze` of an interrupted run or a bag still being written (issue 28 section 1):
the verdict begins with "partial run: ...", one warning says so instead of one "samples
missing" warning per topic for the samples never recorded, and the report shows the warnings
above the figures. On main 4df4187 such a bag gave five "33.33 % samples missing" warnings,
placed after the figures, and a verdict that read as a complete run."""
import json

import pytest

from analysis_helpers import cli, write_run
from report_text import visible
from hydro_ftc.analysis.trace_from_bag import partial_run
from hydro_ftc.core.params import load_scenario
from hydro_ftc.core.simulator import simulate

KEEP = 2000   # samples written of the 3,000 of the scenario: 2.0 of 3 s


@pytest.fixture(scope='module')
def run(scenarios_dir):
    scen = load_scenario(scenarios_dir / 'case1.yaml', {'sim.duration_s': 3.0,
                                                        'fault.t_f_s': 1.0})
    trace, _ = simulate(scen)
    return scen, {k: v[:KEEP] for k, v in trace.items()}


def _analyze(run_dir):
    res = cli(['analyze', str(run_dir), '--out', str(run_dir / 'report')])
    assert res.returncode == 0, res.stderr
    return res.stderr, (run_dir / 'report' / 'report.html').read_text()


def _verdict_lines(err):
    return [ln.strip() for ln in err.splitlines() if ln.startswith('  ')]


def test_a_bag_cut_short_is_a_partial_run(run, tmp_path):
    scen, trace = run
    write_run(tmp_path / 'cut', scen, trace)
    err, html = _analyze(tmp_path / 'cut')
    warnings = [ln for ln in err.splitlines() if ln.startswith('warning:')]
    assert warnings and warnings[0].startswith(
        'warning: partial run: the bag holds 2.0 of the 3 s expected'), err
    assert not [w for w in warnings if 'samples missing' in w], warnings
    verdict = _verdict_lines(err)
    assert verdict[0].startswith('partial run: the bag holds 2.0 of the 3 s expected'), err
    page = visible(html)
    text = page.text
    assert text.index('partial run:') < text.index('Warnings') < text.index('Figures'), text
    assert 'Warnings' in page.sections and 'partial run' in page.sections['Warnings']


def test_an_interrupted_run_says_where_it_was_interrupted(run, tmp_path):
    scen, trace = run
    run_dir = tmp_path / 'run'
    write_run(run_dir, scen, trace)
    (run_dir / 'run.json').write_text(json.dumps({'final_status': 'interrupted'}))
    err, _ = _analyze(run_dir)
    assert _verdict_lines(err)[0].startswith('partial run: interrupted at 2.0 of 3 s;'), err


def test_gaps_inside_a_partial_run_are_still_counted(run, tmp_path):
    scen, trace = run
    write_run(tmp_path / 'gap', scen, trace, drop={'/hydro/command': set(range(500, 510))})
    err, _ = _analyze(tmp_path / 'gap')
    assert ('warning: /hydro/command: 10 of 2000 samples of the recorded span missing (0.50 %)'
            in err), err


def test_a_whole_run_is_not_partial(run, tmp_path):
    assert partial_run(3000, 3000, 1e-3, False, 'done') is None
    assert partial_run(2000, 2000, 1e-3, True, None) is None      # ran until stopped
    assert partial_run(3000, 3000, 1e-3, False, 'running').startswith('partial run: run.json')
