"""graph_support's failure reports and run_graph's end checks (no ROS process): what fell
short, from which sample; a run that ended otherwise than the test expects fails."""
import json
import subprocess
import sys
from types import SimpleNamespace

import pytest

import graph_support
from graph_support import Done, Probe, longest_episode, run_graph, run_report, sample_coverage


def test_sample_coverage_names_the_first_missing_sample():
    assert sample_coverage([]) == (0, None, None, None)
    assert sample_coverage([0, 1, 2, 3]) == (4, 0, 3, None)
    assert sample_coverage([0, 1, 2, 5, 6, 9]) == (6, 0, 9, 3)
    assert sample_coverage([3.0, 2.0, 2.0, 4.0]) == (4, 2, 4, None)  # a duplicate, unordered


def test_longest_episode_spans_samples_not_received_rows():
    assert longest_episode([], []) == (None, None, 0)
    assert longest_episode([0, 1, 2], [False, False, False]) == (None, None, 0)
    # flagged 10..40 with rows lost inside it, and a 2-sample episode later
    k = [0, 5, 10, 17, 40, 41, 60, 61, 62]
    on = [False, False, True, True, True, False, True, True, False]
    assert longest_episode(k, on) == (10, 40, 3)
    # unordered rows are put in sample order first; a received unflagged row splits episodes
    assert longest_episode([40, 10, 25, 17], [True, True, False, True]) == (10, 17, 2)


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


def fake_launcher(code, run_json=None):
    """graph_support.launch's stand-in: a process that writes ``run_json`` (if given) to the
    run directory and exits ``code``."""
    def launch(scenario_file, out_dir, *extra, **kwargs):
        script = ('import json, pathlib, sys; d = pathlib.Path(sys.argv[1]); '
                  'd.mkdir(parents=True); (d / "run.json").write_text(sys.argv[2]) '
                  'if sys.argv[2] else None; sys.stderr.write("launcher said so"); '
                  f'sys.exit({code})')
        return subprocess.Popen([sys.executable, '-c', script, str(out_dir),
                                 json.dumps(run_json) if run_json else ''],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return launch


def test_run_graph_fails_a_run_that_ended_otherwise(tmp_path, monkeypatch):
    """The launcher's exit code, the nodes' codes, the domain and what the probe received are
    each checked: a contaminated run (3) fails a test expecting 0, and a run that exited as
    expected fails when a node did not, on another domain or with samples missing."""
    probe = SimpleNamespace(env={}, domain_id=7, clear=lambda: None, status=[],
                            wait_done=lambda n: Done(True, ''), trace=lambda: 'the trace')
    good = {'exit_codes': {'plant': 0, 'controller': 0}, 'domain_id': 7, 'composed': True}
    monkeypatch.setattr(graph_support, 'launch', fake_launcher(3, good))
    with pytest.raises(AssertionError, match='launcher exit 3, wanted 0'):
        run_graph(tmp_path, 'fault_free.yaml', {}, 'a', probe=probe)
    ran = run_graph(tmp_path, 'fault_free.yaml', {}, 'b', probe=probe, expect_code=3,
                    layout='composed')
    assert ran.code == 3 and ran.run == good and ran.trace == 'the trace'
    assert ran.err == 'launcher said so'
    for bad, why, said in (({'plant': -9, 'controller': 0}, 'exit_codes', "'plant': -9"),
                           (8, 'domain_id', "domain 8, the probe's 7")):
        doc = dict(good, **{why: bad})
        monkeypatch.setattr(graph_support, 'launch', fake_launcher(0, doc))
        with pytest.raises(AssertionError, match=said):
            run_graph(tmp_path, 'fault_free.yaml', {}, f'c{why}', probe=probe)
    monkeypatch.setattr(graph_support, 'launch', fake_launcher(0, good))
    with pytest.raises(AssertionError, match="layout: composed True, asked for separate"):
        run_graph(tmp_path, 'fault_free.yaml', {}, 'd', probe=probe, layout='separate')
    probe.wait_done = lambda n: Done(False, f'{n} rows wanted')
    with pytest.raises(AssertionError, match='probe did not receive every sample: 30000 rows'):
        run_graph(tmp_path, 'fault_free.yaml', {}, 'e', probe=probe)
    monkeypatch.setattr(graph_support, 'launch', fake_launcher(0))
    with pytest.raises(AssertionError, match='no run.json'):
        run_graph(tmp_path, 'fault_free.yaml', {}, 'f', probe=probe)
