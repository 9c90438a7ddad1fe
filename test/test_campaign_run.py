"""Campaign runs: the paper's three cases at their grid points, resume gives the same table
byte for byte, a process pool and a local Dask cluster give the table of ``--workers 1``,
the CLI and the threshold designer."""
import json
import os

import pytest

from hydro_ftc.campaign import cli as campaign_cli
from hydro_ftc.campaign import design_threshold, runner
from hydro_ftc.campaign.runner import CampaignInterrupted, run_campaign
from hydro_ftc.campaign.spec import load_spec, parse_spec
from hydro_ftc.campaign.table import read_table

from conftest import ROOT

SMOKE = ROOT / 'config' / 'campaigns' / 'smoke.yaml'
CASE2 = str(ROOT / 'config' / 'scenarios' / 'case2.yaml')


def _small_spec(path='small.yaml'):
    return parse_spec({'name': 'small', 'base': CASE2, 'seed': 5, 'repetitions': 2,
                       'batch_size': 2,
                       'set': {'sim.duration_s': 3.0, 'fault.t_f_s': 1.5},
                       'points': [{'fault.ct': 4.5e-7, 'fault.mu': 10.0}, {'fault.ct': 0.0}],
                       'grid': {'design.controller': ['nrc', 'ftc']}}, path)


def _files(d):
    return (d / 'results.csv').read_bytes(), (d / 'results.schema.json').read_bytes()


def test_smoke_campaign_reproduces_the_paper_cases(tmp_path):
    summary = run_campaign(load_spec(SMOKE), tmp_path, progress=None)
    assert summary['runs'] == 4 and (tmp_path / 'report.html').is_file()
    _, rows = read_table(tmp_path)
    by_ct = {r['fault.ct']: r for r in rows}
    c1, c2, c3, free = by_ct[4.5e-7], by_ct[1e-7], by_ct[1.2e-8], by_ct[0.0]
    assert c1['detected'] and 6.0 <= c1['first_detection_s'] < 6.1          # Case 1
    assert c2['detected'] and 6.5 < c2['first_detection_s'] < 6.8           # Case 2: 6.631
    assert not c3['detected'] and c3['first_detection_s'] is None          # Case 3 tolerated
    assert free['first_detection_s'] is None and not free['false_alarm']    # fault-free
    for r in rows:
        assert not r['false_alarm'] and r['false_detection_rate'] == 0.0
    assert c1['true_detection_rate'] > 0.9
    summary_json = json.loads((tmp_path / 'summary.json').read_text())
    assert summary_json['conditions'][0]['P_FA'] == 0.0
    figs = {p.name for p in (tmp_path / 'figures').glob('*.png')}
    # each paper case is one C_t x mu point: no one-cell heat map, no one-point "curves"
    assert not {'delay_heatmap.png', 'p_vs_leak.png'} & figs and 'smallest_leak.png' in figs


def test_resume_gives_the_same_table(tmp_path):
    full, part = tmp_path / 'full', tmp_path / 'part'
    run_campaign(_small_spec(), full, progress=None, report=False)
    with pytest.raises(CampaignInterrupted):
        run_campaign(_small_spec(), part, progress=None, report=False, stop_after=3)
    _, rows = read_table(part)
    assert 3 <= len(rows) < 8
    # a crash in the middle of a line: the partial row is dropped on resume
    with open(part / 'results.csv', 'a') as fh:
        fh.write('7,3,1,deadbeef,0.0,ft')
    summary = run_campaign(_small_spec(), part, progress=None, report=False)
    assert summary['new_runs'] == 8 - len(rows)
    assert _files(part) == _files(full)
    # the resumed campaign's time is the sum of its sessions, the interrupted one included
    sessions = json.loads((part / 'campaign.json').read_text())['sessions']
    assert [x['interrupted'] for x in sessions] == [True, False]
    assert [x['new_runs'] for x in sessions] == [len(rows), 8 - len(rows)]
    assert summary['sessions'] == 2
    assert summary['wall_s_total'] == pytest.approx(sum(x['wall_s'] for x in sessions))
    assert summary['wall_s_total'] > summary['wall_s']
    # nothing left to do: a rerun changes nothing
    assert run_campaign(_small_spec(), part, progress=None, report=False)['new_runs'] == 0
    assert _files(part) == _files(full)


def test_another_spec_is_refused_in_the_same_dir(tmp_path):
    run_campaign(_small_spec(), tmp_path, progress=None, report=False)
    other = tmp_path / 'other.yaml'
    other.write_text(f'name: small\nbase: {CASE2}\nset: {{sim.duration_s: 2.0}}\n')
    assert campaign_cli.main([str(other), '--out', str(tmp_path), '--quiet']) == 2
    assert campaign_cli.main([str(other), '--out', str(tmp_path), '--quiet', '--overwrite',
                              '--no-report']) == 0
    _, rows = read_table(tmp_path)
    assert len(rows) == 1


def test_a_directory_another_campaign_is_writing_is_refused(tmp_path, capsys):
    from hydro_ftc.output import claim_dir
    out = tmp_path / 'X'
    first = claim_dir(out, runner.BUSY)        # what a running campaign into X holds
    try:
        assert campaign_cli.main([str(SMOKE), '--out', str(out), '--quiet']) == 2
        err = capsys.readouterr().err
        assert f'{out}: another campaign is writing its table here' in err
        assert os.listdir(out) == []                                     # nothing written
    finally:
        first.release()
    run_campaign(_small_spec(), out, progress=None, report=False)       # free again
    assert len(read_table(out)[1]) == 8


_KILLED = """import sys, time
from hydro_ftc.campaign.runner import run_campaign
from hydro_ftc.campaign.spec import parse_spec
spec = parse_spec({{'name': 'k', 'base': {case2!r}, 'batch_size': 1, 'repetitions': 400,
                   'set': {{'sim.duration_s': 20.0}}, 'points': [{{'fault.ct': 0.0}}]}}, 'k.yaml')
run_campaign(spec, {out!r}, workers=2, progress=sys.stdout, report=False)
"""


def _children(pid):
    with open(f'/proc/{pid}/task/{pid}/children') as fh:
        return [int(x) for x in fh.read().split()]


def _alive(pid):
    try:
        with open(f'/proc/{pid}/stat') as fh:
            return fh.read().split(') ')[1][0] != 'Z'
    except FileNotFoundError:
        return False


@pytest.mark.slow
def test_the_pool_dies_with_a_killed_campaign(tmp_path):
    # SIGKILL of the campaign's process: its workers die too (PR_SET_PDEATHSIG), so they hold
    # neither the directory's claim nor a core; the same command resumes at once
    import signal
    import subprocess
    import sys
    import time
    from hydro_ftc.output import claim_dir
    out = tmp_path / 'k'
    proc = subprocess.Popen([sys.executable, '-c', _KILLED.format(case2=CASE2, out=str(out))],
                            stdout=subprocess.PIPE, text=True)
    workers = []
    try:
        assert 'k: ' in proc.stdout.readline()       # the first batch is stored: pool running
        workers = _children(proc.pid)
        assert len(workers) == 2 and all(_alive(w) for w in workers)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        for _ in range(600):                          # no wall-clock bound: poll, then assert
            if not any(_alive(w) for w in workers):
                break
            time.sleep(0.05)
        assert not any(_alive(w) for w in workers), 'workers outlived the campaign'
        claim_dir(out, 'still held').release()        # nobody holds the directory
    finally:
        proc.kill()
        proc.wait()
        for w in workers:
            if _alive(w):
                os.kill(w, signal.SIGKILL)


def test_cli_errors(tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: b\ngrid: {fault.ct: [2.0]}\n')
    assert campaign_cli.main([str(bad), '--out', str(tmp_path / 'o')]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "'fault.ct'" in err and '[0, 0.001]' in err
    assert campaign_cli.main([str(SMOKE), '--workers', '0']) == 2


@pytest.mark.slow
def test_process_pool_gives_the_same_table(tmp_path):
    run_campaign(_small_spec(), tmp_path / 'one', progress=None, report=False)
    run_campaign(_small_spec(), tmp_path / 'two', workers=2, progress=None, report=False)
    assert _files(tmp_path / 'one') == _files(tmp_path / 'two')


@pytest.mark.parametrize('n, bs, workers', [(0, 16, 2), (1, 16, 2), (8, 2, 2), (1000, 16, 2),
                                            (1000, 16, 1), (37, 5, 3), (100, 1, 4),
                                            (250, 64, 2)])
def test_task_bounds_cover_the_runs_in_order(n, bs, workers):
    bounds = runner.task_bounds(n, bs, workers)
    assert [a for a, _ in bounds] == [0] + [b for _, b in bounds[:-1]] if n else bounds == []
    assert (bounds[-1][1] if bounds else 0) == n
    sizes = [b - a for a, b in bounds]
    assert all(0 < x <= bs for x in sizes)
    if workers == 1:
        assert sizes[:-1] == [bs] * (len(sizes) - 1)        # one worker: the spec's batches
    elif n >= 4 * bs * workers:
        # the workers finish nearly together: the last tasks are at most a quarter batch
        assert sizes[0] == bs and sizes[-1] <= max(1, bs // 4)
        assert max(sizes[-2 * workers:]) <= max(1, bs // 2)
        assert len(bounds) <= -(-n // bs) + 4 * workers * 2   # a few more tasks, not many


def _core_loaded():
    from hydro_ftc.core import batch
    return bool(batch._CORE) and len(batch._CORE['run_compiled'].signatures) > 0


def test_pool_workers_start_with_the_compiled_core():
    # each worker loads the core before its first task (campaign/preload.py): the task finds it
    pool = runner._Pool(2, 'batch')
    pool.start()
    try:
        pool._wait_started()
        assert pool.ex.submit(_core_loaded).result(timeout=600)
    finally:
        pool.close()


@pytest.mark.slow
def test_local_dask_cluster_gives_the_same_table(tmp_path):
    distributed = pytest.importorskip('distributed')
    run_campaign(_small_spec(), tmp_path / 'one', progress=None, report=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host='127.0.0.1', dashboard_address=None,
                                  silence_logs=40) as cluster:
        summary = run_campaign(_small_spec(), tmp_path / 'dask',
                               scheduler=cluster.scheduler_address, progress=None, report=False)
    assert summary['engine'] == 'dask'
    assert _files(tmp_path / 'one') == _files(tmp_path / 'dask')


def test_design_threshold_picks_a_detecting_setting(tmp_path, capsys):
    rc = design_threshold.main(['--leak-lpm', '20', '--t-f', '2.0', '--duration', '3.0',
                                '--delta-q', '7200,1e7', '--eps3', '1e5',
                                '--persistence', '0.005', '--out', str(tmp_path), '--quiet'])
    out = capsys.readouterr().out
    assert rc == 0, out
    res = json.loads((tmp_path / 'design_threshold.json').read_text())
    assert abs(res['ct_leak_lpm'] - 20.0) <= 0.2
    assert res['choice']['design.delta_q'] == 7200.0 and res['choice']['P_D'] == 1.0
    # delta_q = 1e7 N/s raises Vr so far that the leak goes undetected
    worst = [e for e in res['evidence'] if e['design.delta_q'] == 1e7][0]
    assert not worst['qualifies']
    assert out.startswith('choice for leak 20 L/min')
    assert '--set design.delta_q=7200 --set design.eps3=100000' in out
    # the spec it wrote reproduces its table
    assert campaign_cli.main([str(tmp_path / 'design_spec.yaml'), '--out', str(tmp_path),
                              '--quiet', '--no-report']) == 0
