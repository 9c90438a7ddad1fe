"""``hydro-ftc monitor`` opened late (issue 13 item 4): transition times from the data, the
run's domain found without --domain-id, a word when nothing arrives, simulated time."""
import json
import os
import subprocess
import types

import pytest

from analysis_helpers import ROOT, python
from hydro_ftc.analysis.monitor_view import MonitorState, plain_line, render
from hydro_ftc.graph_env import choose_domain, find_run_domains


def _det(k, i_m, period=1e-3):
    return {'sample': float(k), 't_s': k * period, 'v3': 2.0, 'vr': 1.0, 'i_m': float(i_m),
            'raw_violation': float(i_m)}


def _detector_diag(t, value):
    return [('hydro_ftc/detector', 2, 'fault detected (I_m = 1)', 'hydro_ftc',
             {'sample': '18071', 'last_transition_t_s': repr(t),
              'last_transition_i_m': str(int(value))})]


def test_a_late_monitor_dates_the_transition_by_the_data_not_its_join_time():
    st = MonitorState()
    st.on_flag(True)                  # the latched flag: no time in it
    st.on_detector(_det(18070, 1))    # joined at 18.07 s, long after the detection
    st.on_detector(_det(18071, 1))
    text = '\n'.join(render(st, 1.0, color=False))
    assert 'I_m was already 1 when the monitor joined' in text
    st.on_diagnostics(_detector_diag(6.023, True))
    text = '\n'.join(render(st, 1.5, color=False))
    assert 't = 6.0230 s (sample 6023) -> I_m = 1   [detector]' in text
    assert '18.07' not in text.split('flag transitions')[1]
    assert 'already 1' not in text
    assert 'last_transition t=6.0230 k=6023->1' in plain_line(st, 1.5)


def test_transitions_seen_in_the_stream_carry_sample_and_time():
    st = MonitorState()
    for k in range(6020, 6024):
        st.on_detector(_det(k, k >= 6023))
    st.on_diagnostics(_detector_diag(6.023, True))     # the same transition: not twice
    assert st.transitions == [(6023.0, 6.023, True, 'data')]
    st.on_detector(_det(9000, 0))                      # cleared while samples were lost
    assert st.transitions[-1] == (9000.0, 9.0, False, 'data, after a gap')
    st.on_diagnostics(_detector_diag(8.5, False))      # the detector knows the exact time
    assert st.transitions[-1] == (8500, 8.5, False, 'detector')
    assert len(st.transitions) == 2


def test_says_so_when_nothing_arrives_and_shows_simulated_time():
    st = MonitorState()
    assert 'nothing received' not in plain_line(st, 1.0, 17)
    line = plain_line(st, 5.0, 17)
    assert line.startswith('t=- k=- I_m=-')
    assert 'nothing received on ROS_DOMAIN_ID 17 for 5 s' in line and '--domain-id' in line
    st.on_detector(_det(2500, 0))
    head = render(st, 6.0, color=False, domain=17)[0]
    assert 'ROS_DOMAIN_ID 17' in head and 't = 2.500 s (simulated)' in head
    assert 'nothing received' not in '\n'.join(render(st, 6.0, color=False, domain=17))
    st.last_rx = 100.0
    assert 'no message on ROS_DOMAIN_ID 17 for 5 s' in plain_line(st, 9.0, 17, now=105.0)


def test_after_the_graph_ended_a_fault_is_shown_stale_not_live():
    """A monitor left running after the graph ended showed "I_m = 1 FAULT" with frozen values
    as if live (issue 28): past SILENCE_S without a message the flag says it is the last value."""
    from hydro_ftc.analysis.monitor_view import SILENCE_S
    st = MonitorState()
    st.on_detector(_det(2500, 1))
    st.on_flag(True)
    st.last_rx = 100.0
    live = '\n'.join(render(st, 6.0, color=False, domain=17, now=100.0 + SILENCE_S - 0.5))
    assert 'I_m = 1  FAULT' in live and 'STALE' not in live
    ended = '\n'.join(render(st, 60.0, color=False, domain=17, now=100.0 + SILENCE_S + 7.0))
    assert 'I_m = 1  FAULT' not in ended
    assert f'STALE: last I_m = 1, no data for {SILENCE_S + 7.0:.0f} s' in ended
    assert 'I_m=1(stale)' in plain_line(st, 60.0, 17, now=100.0 + SILENCE_S + 7.0)
    assert 'I_m=1 ' in plain_line(st, 6.0, 17, now=100.0)


@pytest.fixture
def run_holder(tmp_path):
    """A process holding a domain lease as ``hydro-ftc run`` does (its command line has
    ``run``)."""
    code = ('import sys; from hydro_ftc.graph_env import allocate_domain; '
            f'lease = allocate_domain(lock_path={str(tmp_path)!r}, check_ports=False); '
            'print(lease.domain_id, flush=True); sys.stdin.read()')
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop('ROS_DOMAIN_ID', None)
    proc = subprocess.Popen([python(), '-c', code, 'run', 'config/scenarios/case2.yaml'],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
    domain = int(proc.stdout.readline())
    yield domain, proc.pid, tmp_path
    proc.stdin.close()
    proc.wait(timeout=30)


def test_finds_the_domain_of_a_running_hydro_ftc_run(run_holder, tmp_path):
    domain, pid, locks = run_holder
    runs = find_run_domains(locks)
    assert [(d, p) for d, p, _, _ in runs] == [(domain, pid)]
    args = types.SimpleNamespace(domain_id=None, run=None)
    got, how = choose_domain(args, env={}, lock_path=locks)
    assert got == domain and f'pid {pid}' in how and 'case2.yaml' in how
    # an exported ROS_DOMAIN_ID and --domain-id win
    assert choose_domain(args, env={'ROS_DOMAIN_ID': '42'}, lock_path=locks)[0] == 42
    assert choose_domain(types.SimpleNamespace(domain_id=7, run=None), {}, locks)[0] == 7


def test_run_dir_gives_its_domain(tmp_path):
    (tmp_path / 'run.json').write_text(json.dumps({'domain_id': 33}))
    args = types.SimpleNamespace(domain_id=None, run=str(tmp_path))
    assert choose_domain(args, env={}, lock_path=tmp_path / 'locks')[0] == 33
    with pytest.raises(SystemExit, match='no domain_id'):
        choose_domain(types.SimpleNamespace(domain_id=None, run=str(tmp_path / 'x')), {})


def test_no_run_no_env_is_domain_0_and_says_why(tmp_path):
    args = types.SimpleNamespace(domain_id=None, run=None)
    got, how = choose_domain(args, env={}, lock_path=tmp_path)
    assert got == 0 and 'no hydro-ftc run holds a domain' in how


@pytest.mark.graph
def test_monitor_without_domain_joins_the_run_and_says_nothing_arrives(run_holder):
    domain, pid, locks = run_holder
    from hydro_ftc.graph_env import graph_environment
    env = graph_environment()
    env.pop('ROS_DOMAIN_ID', None)
    env.update(PYTHONPATH=str(ROOT), HYDRO_FTC_DOMAIN_LOCK_DIR=str(locks))
    mon = subprocess.Popen([python(), '-m', 'hydro_ftc.app.cli', 'monitor', '--plain'],
                           cwd=str(ROOT), env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines = []
    try:
        for line in mon.stdout:
            lines.append(line)
            if 'nothing received' in line:
                break
        text = ''.join(lines)
        assert f'ROS_DOMAIN_ID {domain} (the domain lease of pid {pid}' in text
        assert f'nothing received on ROS_DOMAIN_ID {domain}' in text
    finally:
        import signal
        mon.send_signal(signal.SIGINT)
        assert mon.wait(timeout=60) == 0, ''.join(lines)

