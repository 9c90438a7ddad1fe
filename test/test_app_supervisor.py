"""``hydro-ftc run`` supervision (hydro_ftc.app): failures stop the graph, no orphans, the run
directory is never overwritten by accident, run.json is always there.

Tests marked ``graph`` run the real node graph (a probe node in this process is an observer the
plant waits for, so a node can be killed while samples are flowing). Timeouts only guard
against hangs; the measured reaction times are printed (``pytest -s``)."""
import errno
import json
import os
import signal
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hydro_ftc.app import run_record, supervisor
from hydro_ftc.app.run_record import OutDirError, prepare_out_dir, write_run_json
from hydro_ftc.output import RUN_FORMAT
from hydro_ftc.core import topics
from graph_support import COMPOSED

ROOT = Path(__file__).resolve().parent.parent
HANG_S = 120.0


# -- helpers ------------------------------------------------------------------------------
def _alive(pid):
    """True if ``pid`` runs (a zombie counts as gone: it waits only to be reaped)."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except OSError:
        return False


def _wait(predicate, timeout=HANG_S, period=0.02):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(period)
    return predicate()


# -- no ROS -------------------------------------------------------------------------------
def _previous_run(out):
    """The files of a hydro-ftc run (as --overwrite recognises them) and a user's file."""
    (out / 'bag').mkdir(parents=True)
    (out / 'bag' / 'bag_0.mcap').write_bytes(b'old bag')
    (out / 'bag' / 'metadata.yaml').write_text('rosbag2_bagfile_information: {}\n')
    (out / 'run.json').write_text(json.dumps({'format': RUN_FORMAT, 'old': True}) + '\n')
    (out / 'notes.txt').write_text('mine')


def test_refused_out_fails_before_any_process_and_overwrites_nothing(tmp_path):
    out = tmp_path / 'run'
    _previous_run(out)
    before = {p: p.read_bytes() for p in out.rglob('*') if p.is_file()}
    res = subprocess.run([sys.executable, '-m', 'hydro_ftc.app.cli', 'run',
                          str(ROOT / 'config' / 'scenarios' / 'case1.yaml'), '--out', str(out)],
                         cwd=ROOT, capture_output=True, text=True, timeout=HANG_S)
    assert res.returncode == 2, res.stderr
    assert 'previous run' in res.stderr and '--overwrite' in res.stderr and str(out) in res.stderr
    assert {p: p.read_bytes() for p in out.rglob('*') if p.is_file()} == before
    assert not (out / 'logs').exists() and not (out / 'params.yaml').exists()  # nothing started


def test_overwrite_removes_only_the_previous_run(tmp_path):
    out = tmp_path / 'run'
    _previous_run(out)
    (out / 'logs').mkdir()
    (out / 'logs' / 'plant.log').write_text('old')
    with pytest.raises(OutDirError):
        prepare_out_dir(out)
    (out / 'logs' / 'ros').mkdir()
    (out / 'logs' / 'ros' / 'python3_1_2.log').write_text('old')
    removed = prepare_out_dir(out, overwrite=True)
    assert set(removed) == {'bag', 'run.json', 'logs'}
    assert sorted(p.name for p in out.iterdir()) == ['logs', 'notes.txt']
    assert list((out / 'logs').iterdir()) == []
    (tmp_path / 'file').write_text('x')
    with pytest.raises(OutDirError, match='not a directory'):
        prepare_out_dir(tmp_path / 'file')
    assert prepare_out_dir(tmp_path / 'new') == [] and (tmp_path / 'new' / 'logs').is_dir()


def test_run_json_is_atomic(tmp_path, monkeypatch):
    write_run_json(tmp_path, {'first': 1})

    def no_space(src, dst):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(run_record.os, 'replace', no_space)
    with pytest.raises(OSError):
        write_run_json(tmp_path, {'second': 2})
    monkeypatch.undo()
    assert json.loads((tmp_path / 'run.json').read_text()) == {'first': 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ['run.json']  # no temp file left


def test_unwritable_run_json_goes_to_stderr(tmp_path, monkeypatch, capsys):
    from hydro_ftc.app import run as run_module
    from hydro_ftc.app.progress import Console

    def full(out, record):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(run_module, 'write_run_json', full)
    record = {'ok': False, 'plant_summary': None, 'exit_codes': {}}
    assert run_module._write_record(tmp_path, record, Console(quiet=True)) is False
    err = capsys.readouterr().err
    assert 'No space left on device' in err and '"ok": false' in err
    assert 'Traceback' not in err


def _supervisor(tmp_path):
    return supervisor.Supervisor(dict(os.environ), tmp_path)


def _py(code):
    return [sys.executable, '-c', code]


def test_check_names_the_failed_node_with_its_log(tmp_path):
    sup = _supervisor(tmp_path)
    sup.start('plant', _py('import time; time.sleep(60)'))
    sup.start('detector', _py('import sys; print("boom: no space"); sys.exit(5)'))
    try:
        failure = _wait(sup.check, 30)
        assert failure.node == 'detector' and failure.code == 5
        assert 'boom: no space' in failure.text() and 'exit code 5' in failure.text()
        assert failure.record()['log_tail'] == ['boom: no space']
    finally:
        sup.stop(grace=2.0)
    assert all(c.poll() is not None for c in sup.children.values())


def test_a_recorder_that_ends_by_itself_is_a_failure(tmp_path):
    sup = _supervisor(tmp_path)
    sup.start('recorder', _py('pass'))
    try:
        failure = _wait(sup.check, 30)
        assert failure.node == 'recorder' and 'before the end' in failure.reason
    finally:
        sup.stop(grace=2.0)


def test_stopped_children_are_not_failures(tmp_path):
    sup = _supervisor(tmp_path)
    sup.start('recorder', _py('import time; time.sleep(60)'))
    sup.stop(grace=2.0)
    assert sup.check() is None and sup.children['recorder'].code is not None


HUNG_TEARDOWN = '''
import faulthandler, sys, time
{summary}
def teardown():  # the name hydro_ftc.ros.spin.teardown has; stuck, as in native code
    time.sleep(30)
faulthandler.dump_traceback_later(0.2, exit={watchdog}, file=sys.stderr)
teardown() if {watchdog} else sys.exit(1)
'''


@pytest.mark.parametrize('summary, watchdog, hung', [
    ('print("HYDRO_FTC_NODE_SUMMARY {}", flush=True)', True, True),
    ('pass', True, False),  # no summary: the run was not complete, a failure as before
    ('print("HYDRO_FTC_NODE_SUMMARY {}", flush=True)', False, False),  # exit 1, no dump
])
def test_a_hung_teardown_after_a_complete_run_is_a_warning_not_a_failure(
        tmp_path, summary, watchdog, hung):
    sup = _supervisor(tmp_path)
    child = sup.start('controller', _py(HUNG_TEARDOWN.format(summary=summary,
                                                             watchdog=watchdog)))
    try:
        assert _wait(lambda: child.poll() is not None, 30)
        assert child.code == supervisor.TEARDOWN_HUNG_EXIT_CODE
        assert child.teardown_hung is hung and child.record()['teardown_hung'] is hung
        failure = sup.check()
        if hung:
            assert failure is None
            (warning,) = sup.teardown_warnings()
            assert warning.startswith('controller: its teardown') and str(child.log_path) in warning
        else:
            assert failure.node == 'controller' and failure.reason == 'failed'
            assert sup.teardown_warnings() == []
        assert sup.clean_exits() is hung
    finally:
        sup.stop(grace=2.0)


def test_the_teardown_exit_code_is_the_nodes():
    from hydro_ftc.ros import spin  # imports rclpy, starts no DDS participant
    assert spin.EXIT_TEARDOWN_HUNG == supervisor.TEARDOWN_HUNG_EXIT_CODE


LAUNCHER = '''
import os, sys, time
sys.path.insert(0, {root!r})
from hydro_ftc.app.supervisor import Supervisor
sup = Supervisor(dict(os.environ), {logs!r})
c = sup.start('recorder', [sys.executable, '-c', 'import time; time.sleep(600)'])
print(c.pid, flush=True)
time.sleep(600)
'''


def test_children_die_with_a_killed_launcher_pdeathsig(tmp_path):
    launcher = subprocess.Popen(
        [sys.executable, '-c', LAUNCHER.format(root=str(ROOT), logs=str(tmp_path))],
        stdout=subprocess.PIPE, text=True)
    try:
        child = int(launcher.stdout.readline())
        assert _alive(child)
        launcher.send_signal(signal.SIGKILL)
        launcher.wait(HANG_S)
        assert _wait(lambda: not _alive(child), 30), 'child orphaned'
    finally:
        launcher.kill()
        launcher.wait()


# -- the real graph -----------------------------------------------------------------------
HOSTED = ('plant', 'controller', 'detector')


def long_run(tmp_path, probe, record=False, layout='separate', **kw):
    """graph_support.run_graph of a 30 s Case 1 with the probe observer, past sample 300 (and
    every node process there) before ``kw``'s kill or interrupt."""
    from graph_support import run_graph
    return run_graph(tmp_path, 'case1.yaml', {'sim.duration_s': 30.0}, 'long', probe=probe,
                     record=record, layout=layout, after_sample=kw.pop('after_sample', 300),
                     **kw)


def _check_killed_node(run, name, record=False):
    print(f'\n{name} SIGKILLed: launcher exited {run.code} after {run.exit_after_s:.2f} s')
    assert f'{name} died (killed by SIGKILL)' in run.err
    doc = run.run
    assert doc['failure']['node'] == name and doc['ok'] is False
    # the composed process: each node it hosted ended with it
    hosted = HOSTED + (('recorder',) if record else ())
    assert {doc['exit_codes'][n] for n in (hosted if name == 'graph' else [name])} == \
        {-signal.SIGKILL}
    assert not any(_alive(pid) for pid in run.pids.values())
    return doc


@pytest.mark.graph
def test_node_death_stops_the_graph_and_names_the_node(tmp_path, probe, layout):
    name = 'graph' if layout in COMPOSED else 'controller'
    _check_killed_node(long_run(tmp_path, probe, layout=layout, kill=name, expect_code=1), name)


@pytest.mark.graph
def test_recorder_death_mid_run_stops_the_graph(tmp_path, probe, layout):
    """Composed, the recorder is in the one process: its death is that process's."""
    from hydro_ftc.bag import repair
    from graph_support import bag_coverage
    from hydro_ftc.bag.reader import read_messages
    # past 3 s: the recorder has flushed (flush_interval_s 1 s) at least once
    name = 'graph' if layout in COMPOSED else 'recorder'
    run = long_run(tmp_path, probe, record=True, layout=layout, after_sample=3000, kill=name,
                   expect_code=1)
    _check_killed_node(run, name, record=True)
    result = repair.repair(run.out / 'bag', out_dir=tmp_path / 'fixed')  # what it had written
    assert result.rewritten
    # the repaired bag holds every message its metadata counts, and /hydro/state as a prefix
    # of the run: from sample 0, none missing inside
    assert result.metadata['message_count'] == \
        sum(1 for _ in read_messages(tmp_path / 'fixed'))
    rows, first, last, missing = bag_coverage(tmp_path / 'fixed')[topics.STATE]
    assert rows > 0 and first == 0 and missing is None and rows == last + 1, \
        (rows, first, last, missing)


@pytest.mark.graph
def test_launcher_sigkill_leaves_no_orphans(tmp_path, probe, layout):
    run = long_run(tmp_path, probe, record=True, layout=layout, kill='launcher',
                   expect_code=-signal.SIGKILL)
    gone = _wait(lambda: not any(_alive(pid) for pid in run.pids.values()), HANG_S)
    print(f'\nlauncher SIGKILLed: all nodes gone after {run.exit_after_s:.2f} s or more')
    assert gone, {n: p for n, p in run.pids.items() if _alive(p)}
    from graph_support import bag_coverage
    from hydro_ftc.bag.metadata import read_metadata_file
    from hydro_ftc.bag.reader import read_messages
    assert (run.out / 'bag' / 'metadata.yaml').exists()  # SIGTERM: the recorder closed it
    # closed, not cut: its metadata counts the messages in it, and /hydro/state runs from
    # sample 0, none missing, at least to sample 300 (the probe, another reader of the same
    # writer, had seen it before the kill)
    info = read_metadata_file(run.out / 'bag')
    assert info['message_count'] == sum(1 for _ in read_messages(run.out / 'bag'))
    rows, first, last, missing = bag_coverage(run.out / 'bag')[topics.STATE]
    assert first == 0 and missing is None and rows == last + 1 and last >= 300, \
        (rows, first, last, missing)


@pytest.mark.graph
def test_sigint_leaves_a_complete_run_json(tmp_path, probe, layout):
    run = long_run(tmp_path, probe, record=True, layout=layout, interrupt='launcher',
                   expect_code=130)
    doc, err = run.run, run.err
    assert doc['interrupted'] is True and doc['ok'] is False
    # issue 28: said in the terminal and in run.json (main 4df4187: nothing, and 'running')
    assert doc['final_status'] == 'interrupted', doc['final_status']
    assert re.search(r'interrupted \(SIGINT\) at \d+\.\d of 30 s: stopping the graph', err), err
    assert re.search(r'interrupted at \d+\.\d of 30 s \(simulated time\); the bag .* holds the '
                     r'run up to there', err), err
    assert set(doc['exit_codes']) == {'recorder', 'controller', 'detector', 'plant'}
    assert all(c is not None for c in doc['exit_codes'].values())
    assert not [p.name for p in run.out.iterdir() if p.name.endswith('.tmp')]
    assert (run.out / 'bag' / 'metadata.yaml').exists()


@pytest.mark.graph
def test_disk_full_stops_the_run_and_leaves_a_repairable_bag(tmp_path, capsys, layout):
    """The whole run directory on a 2 MiB tmpfs: the bag fills it mid-run; composed too, the
    run fails with the recorder's name."""
    from full_disk import small_tmpfs
    from graph_support import finish, launch, write_scenario

    from hydro_ftc.bag import repair
    scen = write_scenario(tmp_path / 'long.yaml', 'case1.yaml', {'sim.duration_s': 60.0})
    with small_tmpfs(tmp_path / 'small', '2m') as mnt:
        out = mnt / 'run'
        code, _, err = finish(launch(scen, out, observers='', record=True, layout=layout),
                              timeout=600)
        assert code not in (0, 130), err
        assert 'recorder failed (exit code 3)' in err and 'disk full' in err, err
        if (out / 'run.json').exists():
            doc = json.loads((out / 'run.json').read_text())
            assert doc['failure']['node'] == 'recorder' and doc['ok'] is False
        else:
            assert 'the run record follows' in err and '"failure"' in err
        bag = out / 'bag'
        before = {n: os.path.getsize(bag / n) for n in os.listdir(bag)}
        assert repair.repair_main([str(bag)]) == 1  # in place: no room for the clean copy
        assert 'No space left on device' in capsys.readouterr().err
        assert {n: os.path.getsize(bag / n) for n in os.listdir(bag)} == before  # no .repair-tmp
        assert repair.repair_main([str(bag), '--out', str(tmp_path / 'fixed')]) == 0
        from hydro_ftc.bag.reader import read_messages
        states = [m for m in read_messages(tmp_path / 'fixed') if m.topic == '/hydro/state']
        assert len(states) > 1000


class _UnansweredWriter:
    """A publisher whose readers never acknowledge: ``wait_for_all_acked`` waits its whole
    timeout (recorded) and returns False."""

    def __init__(self):
        self.waited_s = None

    def wait_for_all_acked(self, timeout):
        self.waited_s = timeout.nanoseconds * 1e-9
        time.sleep(self.waited_s)
        return False


def test_a_nodes_ack_waits_share_one_deadline_inside_the_early_exit_grace():
    """The plant waits for its last samples to be acknowledged on four writers before it exits;
    2 s apiece (ebe8f36) let one unanswering reader keep it 8 s, so the supervisor took the
    controller, which had ended on the plant's 'done', for one that "exited before the end of
    the run" (EARLY_EXIT_GRACE_S = 3 s). One deadline for all of them fits in the grace."""
    from hydro_ftc.ros.peers import ACK_WAIT_S, wait_all_acked
    assert ACK_WAIT_S < supervisor.EARLY_EXIT_GRACE_S
    writers = [_UnansweredWriter() for _ in range(4)]
    assert wait_all_acked(writers, total_s=0.2) is False
    assert writers[0].waited_s == pytest.approx(0.2, abs=0.05)
    assert sum(w.waited_s for w in writers) <= 0.2 + 0.05   # the later ones get what is left
    assert all(w.waited_s > 0 for w in writers)             # ... but each is still asked


def bare_watcher():
    """The launcher's Watcher without rclpy (its status callback alone) and ``status(**fields)``
    feeding it one run status."""
    from types import SimpleNamespace

    from hydro_ftc.app.progress import Watcher
    from hydro_ftc.core.traffic import RunAnnouncements
    from hydro_ftc.core.topics import parse_run_status
    w = Watcher.__new__(Watcher)
    w._parse, w.status, w.run_id, w.ignored = parse_run_status, {}, None, 0
    w.runs = RunAnnouncements()
    w.node = SimpleNamespace(get_publishers_info_by_topic=lambda topic: [])  # no /plant

    def status(**fields):
        w._on_status(SimpleNamespace(data=json.dumps(fields)))
    return w, status


def test_the_launchers_watcher_is_not_taken_by_a_leftover_latched_waiting():
    """Issue 27, case 7: a leftover tool's latched ``waiting`` of run deadbeef reaches the
    watcher before the plant says anything; the plant's own ``waiting`` and ``running`` then
    take its place (on 4df4187 the watcher followed deadbeef, ignored the real run and wrote
    ``final_status: None`` into run.json)."""
    w, status = bare_watcher()
    status(state='waiting', run_id='deadbeef' * 4)
    status(state='waiting', run_id='a' * 32)
    status(state='running', run_id='a' * 32, t_s=1.0)
    status(state='waiting', run_id='deadbeef' * 4)            # once the run ran: a stray
    status(state='done', run_id='a' * 32, t_s=3.0)
    assert w.run_id == 'a' * 32 and w.status['state'] == 'done', w.status
    assert w.ignored == 2


def test_the_launchers_watcher_follows_only_the_plants_run():
    """``hydro-ftc run`` records the run status it follows (run.json ``final_status``): the run
    of the first status that names one (the plant's ``waiting``). A stray "aborted" without a
    run id, or with another run's, arriving during the run or after its "done", neither
    replaces it nor ends it - on main 8408267 the last status won, and a stray that came after
    "done" made run.json say ``final_status: aborted, completed: false`` for a completed run
    (seen in test_graph_traffic.py::test_3_a_stray_run_status_does_not_end_the_run)."""
    from types import SimpleNamespace

    w, status = bare_watcher()
    status(state='aborted', last_sample=0)                     # before the plant: no run id
    assert w.status == {} and w.run_id is None
    status(state='waiting', run_id='a' * 32)
    status(state='running', run_id='a' * 32, t_s=1.0)
    status(state='aborted', last_sample=0)                     # a stray without a run id
    status(state='aborted', run_id='f' * 32, last_sample=0)    # another run's
    assert w.status['state'] == 'running' and w.ignored == 3
    status(state='done', run_id='a' * 32, t_s=3.0)
    status(state='aborted', run_id='f' * 32)                   # after the end
    w._on_status(SimpleNamespace(data='not json'))
    assert w.status == {'state': 'done', 'run_id': 'a' * 32, 't_s': 3.0} and w.ignored == 5


def blind_watcher(on_close=lambda: None):
    """A stand-in for ``app.run.Watcher`` that sees no node on the graph and no status (no
    DDS); ``on_close`` is called when the launcher closes it."""
    class BlindWatcher:
        status, i_m = {}, None

        def __init__(self, nodes):
            pass

        def node_names(self):
            return set()

        def close(self):
            on_close()
    return BlindWatcher


def test_the_launcher_writes_run_json_before_closing_its_watcher(tmp_path, monkeypatch,
                                                                 scenarios_dir):
    """The watcher's DDS teardown comes after run.json: a teardown that hangs (and ends the
    launcher after hydro_ftc.ros.spin.TEARDOWN_LIMIT_S) cannot lose the run's record."""
    from hydro_ftc.app import run as run_module
    out = tmp_path / 'r'
    seen = []

    monkeypatch.setattr(run_module, 'Watcher', blind_watcher(
        on_close=lambda: seen.append((out / 'run.json').exists())))
    monkeypatch.setattr(run_module, '_supervise', lambda *args: None)  # no graph started
    code = run_module.main([str(scenarios_dir / 'case1.yaml'), '--out', str(out),
                            '--set', 'sim.duration_s=0.05', '--quiet'])
    assert seen == [True]
    assert code == 1 and json.loads((out / 'run.json').read_text())['completed'] is False


def test_an_interrupted_run_is_recorded_and_said_as_interrupted(tmp_path):
    """run.json's final_status and the launcher's last line after a Ctrl-C (issue 28; on main
    4df4187 the status was the plant's last, 'running', and nothing was said)."""
    from hydro_ftc.app.run import final_status, interrupted_text, signal_names
    assert final_status({'state': 'running'}, True) == 'interrupted'
    assert final_status({}, True) == 'interrupted'
    assert final_status({'state': 'done'}, True) == 'done'       # it ended before the signal
    assert final_status({'state': 'aborted'}, False) == 'aborted'
    assert final_status({'state': 'running'}, False) == 'running'
    text = interrupted_text(20.46, 30.0, tmp_path, True)
    assert text.startswith('interrupted at 20.5 of 30 s (simulated time)'), text
    assert 'partial run' in text and str(tmp_path / 'bag') in text
    assert 'nothing was recorded' in interrupted_text(1.0, 30.0, tmp_path, False)
    assert signal_names([signal.SIGINT, signal.SIGINT, signal.SIGTERM]) == 'SIGINT, SIGTERM'


# -- a composed child: several nodes in one process (hydro_ftc.ros.host) --------------------
def _host_exits(*pairs):
    return '; '.join(f'print({(supervisor.NODE_EXIT_TAG + json.dumps({"node": n, "code": c}))!r})'
                     for n, c in pairs)


def test_a_composed_child_names_the_node_that_failed_and_keeps_each_nodes_code(tmp_path):
    sup = _supervisor(tmp_path)
    code = _host_exits(('controller', 0), ('plant', 4))
    child = sup.start_composed(['recorder', 'controller', 'detector', 'plant'],
                               _py(f'import sys; {code}; print("plant: stalled"); sys.exit(4)'))
    try:
        failure = _wait(sup.check, 30)
        assert failure.node == 'plant' and failure.code == 4 and failure.reason == 'failed'
        assert 'plant: stalled' in failure.text()
    finally:
        sup.stop(grace=2.0)
    assert child.log_path.name == 'graph.log'
    assert sup.processes() == [child] and set(sup.children) == {
        'recorder', 'controller', 'detector', 'plant'}
    # a node that printed no exit line has the process's code
    assert sup.codes() == {'recorder': 4, 'controller': 0, 'detector': 4, 'plant': 4}


def test_a_composed_child_that_ends_with_its_run_is_no_failure(tmp_path):
    sup = _supervisor(tmp_path)
    code = _host_exits(('plant', 0), ('controller', 0), ('detector', 0))
    sup.start_composed(['recorder', 'controller', 'detector', 'plant'], _py(code))
    assert _wait(lambda: sup.children['plant'].poll() is not None, 30)
    assert sup.check() is None   # the recorder ended with the run, not before its end
    assert sup.clean_exits() and set(sup.codes().values()) == {0}


def test_a_composed_child_is_signalled_once_per_step(tmp_path):
    sup = _supervisor(tmp_path)
    counter = tmp_path / 'signals'
    sup.start_composed(['controller', 'detector', 'plant'], _py(
        'import signal, time, pathlib\n'
        f'p = pathlib.Path({str(counter)!r})\n'
        'def on(s, f):\n'
        '    p.write_text(p.read_text() + "x" if p.exists() else "x"); raise SystemExit(0)\n'
        'signal.signal(signal.SIGINT, on); print("ready", flush=True)\n'
        'time.sleep(60)'))
    assert _wait(lambda: 'ready' in (tmp_path / 'graph.log').read_text(), 30)
    sup.stop(grace=5.0)
    assert counter.read_text() == 'x'   # one SIGINT, not one per hosted node


def test_the_hosts_tags_are_the_supervisors():
    from hydro_ftc.ros import host, loop_node
    assert host.NODE_EXIT_TAG == supervisor.NODE_EXIT_TAG
    assert loop_node.NODE_SUMMARY_TAG == run_record.NODE_SUMMARY_TAG


def test_a_composed_log_gives_each_nodes_summary(tmp_path):
    log = tmp_path / 'graph.log'
    log.write_text('\n'.join([
        run_record.NODE_SUMMARY_TAG + json.dumps({'node': 'detector', 'processed': 5}),
        run_record.NODE_SUMMARY_TAG + json.dumps({'node': 'controller', 'computed': 5}),
        'other line']) + '\n')
    assert run_record.node_summary_from_log(log, 'detector')['processed'] == 5
    assert run_record.node_summary_from_log(log, 'controller')['computed'] == 5
    assert run_record.node_summary_from_log(log, 'plant') is None


def test_a_composed_child_hosting_the_recorder_gets_the_recorders_grace(tmp_path):
    """It closes the bag after its loop nodes stopped: SIGINT, then the recorder's grace."""
    sup = _supervisor(tmp_path)
    sup.start_composed(['recorder', 'controller', 'detector', 'plant'], _py(
        'import signal, time\n'
        'signal.signal(signal.SIGINT, lambda s, f: None); print("ready", flush=True)\n'
        'time.sleep(60)'))
    assert _wait(lambda: 'ready' in (tmp_path / 'graph.log').read_text(), 30)
    t0 = time.monotonic()
    sup.stop(grace=0.5, recorder_grace=3.0)
    assert time.monotonic() - t0 >= 3.0   # not SIGTERM'ed after the loop nodes' 0.5 s
    assert sup.children['plant'].code == -signal.SIGTERM


def test_a_node_its_host_stopped_drops_every_input():
    """Composed, the executor spins on after a node was stopped (the recorder drains): its
    guarded callbacks must not run - the controller's would publish on its destroyed command
    publisher (an InvalidHandle traceback in the composed double-SIGINT test)."""
    from hydro_ftc.ros.input_gate import InputGuard

    class Node:
        def get_logger(self):
            raise AssertionError('nothing to log')
    calls = []
    guard = InputGuard(Node())
    handler = guard.wrap('/hydro/state', calls.append)
    handler(b'x')
    guard.closed = True
    handler(b'y')
    assert calls == [b'x'] and guard.total() == 0


@pytest.mark.parametrize('compose', ['--compose-loop', '--no-compose'])
def test_the_loop_starts_with_the_recorder_and_a_recorder_never_on_the_graph_fails_it(
        tmp_path, monkeypatch, scenarios_dir, compose):
    """The launcher starts the recorder's process and the loop's together (until issue 30 it
    waited up to RECORDER_APPEAR_S for the recorder to join the graph before starting the loop,
    which cost main.sh the recorder's start-up). A recorder that never joins still fails the
    run with its name, while the loop waits for it. Stand-ins: a recorder that sleeps, loop
    processes that sleep and exit 1 (as a plant whose start-up timed out does)."""
    from hydro_ftc.app import run as run_module
    out = tmp_path / 'r'
    started = tmp_path / 'started'

    def cmd(name, *args):
        return _py(f'import pathlib, sys, time; pathlib.Path({str(started)!r}, {name!r}).touch(); '
                   f'time.sleep(60 if {name!r} == "recorder" else 20); sys.exit(1)')
    started.mkdir()
    monkeypatch.setattr(run_module, 'Watcher', blind_watcher())  # the recorder never joins
    monkeypatch.setattr(run_module, 'RECORDER_APPEAR_S', 2.0)
    monkeypatch.setattr(run_module, '_node_cmd', cmd)
    monkeypatch.setattr(run_module, '_host_cmd', lambda names, *a: cmd('graph'))
    code = run_module.main([str(scenarios_dir / 'case1.yaml'), '--out', str(out), compose,
                            '--set', 'sim.duration_s=0.05', '--quiet'])
    doc = json.loads((out / 'run.json').read_text())
    assert code == 1 and doc['failure']['node'] == 'recorder', doc['failure']
    assert doc['failure']['reason'] == 'did not join the graph within 2 s'
    loop = {'--compose-loop': {'graph'}, '--no-compose': {'controller', 'detector', 'plant'}}
    assert {p.name for p in started.iterdir()} == {'recorder'} | loop[compose]
