"""graph_support's failure reports (no ROS process): what fell short, from which sample."""
import json
from types import SimpleNamespace

from graph_support import Probe, run_report, sample_coverage


def test_sample_coverage_names_the_first_missing_sample():
    assert sample_coverage([]) == (0, None, None, None)
    assert sample_coverage([0, 1, 2, 3]) == (4, 0, 3, None)
    assert sample_coverage([0, 1, 2, 5, 6, 9]) == (6, 0, 9, 3)
    assert sample_coverage([3.0, 2.0, 2.0, 4.0]) == (4, 2, 4, None)  # a duplicate, unordered


def test_run_report_has_the_outcome_the_diagnostics_and_the_logs(tmp_path):
    out = tmp_path / 'soak'
    (out / 'logs').mkdir(parents=True)
    (out / 'run.json').write_text(json.dumps({
        'final_status': 'done', 'ok': True, 'exit_codes': {'plant': 0},
        'node_summaries': {'detector': {'samples_missing': 7, 'data_gaps': 1}},
        'scenario': 'not in the report'}))
    (out / 'logs' / 'detector.log').write_text(''.join(f'line {i}\n' for i in range(50)))
    (tmp_path / 'soak.log').write_text('[soak] t = 4.0 s inject\n')
    text = run_report(out, log_lines=5)
    lines = text.splitlines()
    assert 'run.json final_status: "done"' in lines
    assert 'run.json node_summaries: {"detector": {"data_gaps": 1, "samples_missing": 7}}' \
        in lines
    assert 'not in the report' not in text
    assert 'bag: none' in lines
    assert '--- detector.log (last 5 lines)' in lines and '  | line 49' in lines
    assert '  | line 44' not in lines
    assert '  | [soak] t = 4.0 s inject' in lines


def test_wait_done_gives_up_soon_after_done_and_names_the_short_topic():
    """After run status 'done' (the launcher has exited, the writers are gone) a missing row
    never comes: the probe stops waiting after ``after_done_s`` instead of the 300 s hang
    guard, and says which topic fell short from which sample."""
    rows = {'/hydro/state': [(k,) for k in range(10)], '/hydro/command': [(k,) for k in range(7)]}
    fake = SimpleNamespace(status=[{'state': 'running'}, {'state': 'done'}], rows=rows)
    fake.coverage = lambda: {t: sample_coverage([x[0] for x in r]) for t, r in rows.items()}
    done = Probe.wait_done(fake, 10, after_done_s=0.2)
    assert not done
    assert "0.2 s after run status 'done'" in done.why
    assert "'/hydro/command': (7, 0, 6, None)" in done.why
    rows['/hydro/command'].extend((k,) for k in range(7, 10))
    assert Probe.wait_done(fake, 10, after_done_s=0.2)
