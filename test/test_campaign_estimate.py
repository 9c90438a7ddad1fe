"""``hydro-ftc campaign SPEC --dry-run`` estimates the campaign's time (issue 28 section 3):
its scenario-seconds over the throughput measured on the development VM (the figures of
docs/campaigns.md "Speed"), labelled as an estimate; the campaigns timed there fall inside it."""

import pytest

from analysis_helpers import ROOT, cli
from hydro_ftc.campaign import estimate, runner
from hydro_ftc.campaign.expand import scenario_seconds
from hydro_ftc.campaign.spec import load_spec

SPECS = ROOT / 'config' / 'campaigns'
SPEED = (ROOT / 'docs' / 'campaigns.md').read_text(encoding='utf-8')


def test_the_throughput_is_the_one_measured_in_the_docs():
    one, two = estimate.MEASURED_SCENARIO_S_PER_S[1], estimate.MEASURED_SCENARIO_S_PER_S[2]
    assert one == (277.0, 1014.0) and two == (301.0, 1930.0)
    assert '150 / 255 / 314 / 277 (loaded); 398 / 389 / 446 / 448 (quiet)' in SPEED
    assert '400 × 60 s in 79.7 s = 301 (loaded)' in SPEED
    assert ('| after (this branch), quiet | 1,119 | 1,014 | 2,085 (1,043 per worker) | **1,930**'
            in SPEED)


@pytest.mark.parametrize('spec,wall', [('realistic', 33.6), ('realistic', 60.1),
                                       ('false_alarms', 79.7), ('robustness', 17.0)])
def test_the_campaigns_timed_in_the_docs_fall_inside_the_estimate(spec, wall):
    """docs/campaigns.md "Speed": realistic.yaml 33.6 s and 60.1 s, false_alarms.yaml 79.7 s,
    robustness.yaml 17.0 s, each with 2 workers and a warm cache."""
    assert f'{wall} s' in SPEED
    lo, hi = estimate.estimate_s(scenario_seconds(load_spec(str(SPECS / f'{spec}.yaml'))), 2)
    assert lo <= wall <= hi, (spec, lo, hi)


def test_dry_run_prints_the_estimate_labelled_as_one(monkeypatch, tmp_path):
    monkeypatch.setattr(runner, 'compile_notice', lambda core, workers=1: None)   # warm cache
    monkeypatch.chdir(tmp_path)
    res = cli(['campaign', str(SPECS / 'smallest_leak.yaml'), '--dry-run', '--workers', '2'])
    assert res.returncode == 0, res.stderr
    first, second = res.stderr.strip().splitlines()
    assert first == ('hydro-ftc campaign: smallest_leak: 600 runs (3 points x 10 grid '
                     'combinations x 20 repetitions)')
    lo, hi = 6000 / 1930 + 1.0, 6000 / 301 + 4.0
    assert second == ('hydro-ftc campaign: smallest_leak: 6,000 scenario-seconds; estimated '
                      f'time with 2 workers: {int(-(-lo // 1))} s to {int(-(-hi // 1))} s (an '
                      'estimate, at 301-1930 scenario-seconds per second measured on the '
                      '2-vCPU development VM, docs/campaigns.md "Speed")')
    assert list(tmp_path.iterdir()) == []                    # a dry run writes nothing


def test_a_cold_cache_adds_the_compilation_and_one_worker_its_own_figures():
    lo, hi = estimate.estimate_s(4480.0, 1, cold=True)
    assert (lo, hi) == (4480 / 1014 + 20.0, 4480 / 277 + 24.0)
    text = estimate.estimate_text(4480.0, 1, cold=True)
    assert 'with 1 worker: 25 s to 41 s (an estimate' in text and 'compile the core' in text
    assert '25 min 56 s to 2 h 46 min' in estimate.estimate_text(3.0e6, 2)
    assert 'gain nothing' in estimate.estimate_text(100.0, 4)
    for other in (estimate.estimate_text(100.0, 2, scheduler='tcp://127.0.0.1:8786'),
                  estimate.estimate_text(100.0, 1, core='reference')):
        assert other.startswith('100 scenario-seconds; no time estimate for ')
