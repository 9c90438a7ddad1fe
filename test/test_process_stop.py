"""The one stop rule for node processes (hydro_ftc.app.supervisor.stop_sequence): SIGINT, then
SIGTERM, then SIGKILL only as the last resort - what ``hydro-ftc run`` and the graph tests use,
so that a node ends its participant (Fast DDS's shared memory is released) whenever it can."""
import os
import signal
import subprocess
import sys
import time

import pytest

from hydro_ftc.app import supervisor


@pytest.fixture
def short_waits(monkeypatch):
    monkeypatch.setattr(supervisor, 'TERM_WAIT_S', 0.3)
    monkeypatch.setattr(supervisor, 'KILL_WAIT_S', 2.0)


def child(code):
    p = subprocess.Popen([sys.executable, '-c', 'import signal, sys, time\n' + code +
                          '\nprint("ready", flush=True)\ntime.sleep(60)'],
                         stdout=subprocess.PIPE, text=True, start_new_session=True)
    assert p.stdout.readline().strip() == 'ready'
    return p


def test_the_sequence_is_sigint_sigterm_sigkill():
    assert [s for s, _ in supervisor.stop_sequence(1.5)] == [
        signal.SIGINT, signal.SIGTERM, signal.SIGKILL]
    assert supervisor.stop_sequence(1.5)[0][1] == 1.5


def test_a_process_that_stops_on_sigint_gets_nothing_else(short_waits):
    p = child('signal.signal(signal.SIGINT, lambda *a: sys.exit(0))')
    assert supervisor.stop_processes([p], grace=5.0) == [signal.SIGINT]
    assert p.returncode == 0


def test_a_stopped_process_is_continued_and_stops_on_sigint(short_waits):
    p = child('signal.signal(signal.SIGINT, lambda *a: sys.exit(0))')
    p.send_signal(signal.SIGSTOP)
    assert supervisor.stop_processes([p], grace=5.0) == [signal.SIGINT]
    assert p.returncode == 0


def test_sigkill_only_when_sigint_and_sigterm_are_ignored(short_waits):
    p = child('signal.signal(signal.SIGINT, signal.SIG_IGN)\n'
              'signal.signal(signal.SIGTERM, signal.SIG_IGN)')
    assert supervisor.stop_processes([p], grace=0.3) == [
        signal.SIGINT, signal.SIGTERM, signal.SIGKILL]
    assert p.returncode == -signal.SIGKILL


def _alive(pid):
    try:
        with open(f'/proc/{pid}/stat') as fh:
            return fh.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except FileNotFoundError:
        return False


def test_the_signals_reach_the_process_group(short_waits):
    """A node started in its own session (the tests' start_node, the supervisor's children):
    its own children get the SIGINT too."""
    p = child('import subprocess\n'
              'g = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])\n'
              'signal.signal(signal.SIGINT, lambda *a: sys.exit(0))')
    grandchild = next(int(pid) for pid in os.listdir('/proc') if pid.isdigit() and
                      _ppid(pid) == p.pid)
    assert supervisor.stop_processes([p], grace=5.0) == [signal.SIGINT]
    deadline = time.monotonic() + 5.0
    while _alive(grandchild) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(grandchild), 'the group member survived'


def _ppid(pid):
    try:
        with open(f'/proc/{pid}/stat') as fh:
            return int(fh.read().rsplit(')', 1)[1].split()[1])
    except (OSError, ValueError, IndexError):
        return None
