"""DDS tests of the analysis tools: ``replay --publish`` and ``monitor`` (subprocesses).

Every participant is on localhost in this test session's own domain (conftest.py and
graph_env.apply_to_current_process). Timeouts below only stop a hung test; nothing asserts on
durations.
"""
import os
import queue
import signal
import subprocess
import threading

import pytest

from analysis_helpers import ROOT, python, write_run
from hydro_ftc.app.supervisor import stop_processes
from hydro_ftc.core import topics
from hydro_ftc.graph_env import apply_to_current_process, graph_environment
from hydro_ftc.core.params import load_scenario, with_overrides
from hydro_ftc.core.simulator import simulate


GUARD_S = 60.0  # a hung process fails the test after this (not a timing assertion)


def _env():
    env = graph_environment()
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(ROOT), env.get('PYTHONPATH')]))
    return env


def _popen(args, **kw):
    return subprocess.Popen([python(), *args], cwd=str(ROOT), env=_env(),
                            start_new_session=True, **kw)


@pytest.fixture(scope='module')
def short_bag(scenarios_dir, tmp_path_factory):
    scen = with_overrides(load_scenario(scenarios_dir / 'case1.yaml'),
                          {'sim.duration_s': 0.8, 'fault.t_f_s': 0.6})
    trace, _ = simulate(scen)
    return write_run(tmp_path_factory.mktemp('pub') / 'run', scen, trace), trace


@pytest.fixture
def rclpy_context():
    apply_to_current_process()
    import rclpy
    rclpy.init()
    yield rclpy
    rclpy.try_shutdown()


def test_replay_publish_delivers_the_recorded_bytes(short_bag, rclpy_context):
    from rclpy.task import Future
    from std_msgs.msg import Bool, Float64MultiArray

    from hydro_ftc.bag.reader import read_messages
    from hydro_ftc.ros.qos import LATCHED, OBSERVER_SUB
    from hydro_ftc.ros.spin import spin

    bag, trace = short_bag
    rclpy = rclpy_context
    node = rclpy.create_node('replay_listener')
    got, flags = [], []
    node.create_subscription(Float64MultiArray, topics.STATE, got.append, OBSERVER_SUB,
                             raw=True)
    node.create_subscription(Bool, topics.FAULT_FLAG, lambda m: flags.append(m.data), LATCHED)
    proc = _popen(['-m', 'hydro_ftc.app.cli', 'replay', str(bag), '--publish',
                   '--current-domain', '--rate', '4', '--wait-s', '30',
                   '--topics', topics.STATE, topics.FAULT_FLAG],  # starts once both matched
                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    done = Future()
    node.create_timer(0.05, lambda: done.set_result(True) if proc.poll() is not None else None)
    guard = threading.Timer(GUARD_S, proc.kill)
    guard.start()
    try:
        spin(node, stop_future=done)
        out = proc.communicate()[0].decode()
    finally:
        guard.cancel()
        node.destroy_node()
    assert proc.returncode == 0, out
    # what a person sees: the wait, who matched, what is published, the closing line
    assert 'waiting for subscribers (DDS discovery, at most 30 s)' in out \
        or 'every topic (2) has a subscriber' in out, out
    assert 'every topic (2) has a subscriber after' in out, out
    n = sum(1 for _ in read_messages(bag, topics=[topics.STATE, topics.FAULT_FLAG]))
    assert f'publishing {n:,} messages over' in out and f'published {n:,} messages' in out, out
    expected = [m.data for m in read_messages(bag, topics=[topics.STATE])]
    assert len(expected) == len(trace['t_s'])
    # Other test sessions on this machine pick random domains too; a rare collision with a
    # running graph adds foreign /hydro/state samples, which cannot equal the bag's bytes.
    wanted = set(expected)
    assert [bytes(g) for g in got if bytes(g) in wanted] == expected
    assert flags and flags[-1] is True


def _reader(stream):
    q = queue.Queue()

    def pump():
        for line in iter(stream.readline, ''):
            q.put(line)
        q.put(None)
    threading.Thread(target=pump, daemon=True).start()
    return q


def _wait_line(q, predicate, lines):
    while True:
        line = q.get(timeout=GUARD_S)
        if line is None:
            return None
        lines.append(line)
        if predicate(line):
            return line


def test_monitor_shows_a_replayed_run_and_exits_on_sigint(short_bag):
    bag, _ = short_bag
    mon = _popen(['-m', 'hydro_ftc.ros.monitor_node', '--plain'], stdout=subprocess.PIPE,
                 stderr=subprocess.STDOUT, text=True)
    lines = []
    try:
        q = _reader(mon.stdout)
        assert _wait_line(q, lambda s: s.startswith('t='), lines), ''.join(lines)
        # starts once the monitor matched all three (a fixed 1 s wait lost the race to a
        # slow discovery on a loaded host: the monitor saw none of the 0.8 s bag)
        pub = _popen(['-m', 'hydro_ftc.app.cli', 'replay', str(bag), '--publish',
                      '--current-domain', '--rate', '0.5', '--wait-s', '30',
                      '--topics', topics.DETECTOR_STATUS, topics.CONTROLLER_STATUS,
                      topics.FAULT_FLAG],
                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        seen = _wait_line(q, lambda s: 'I_m=1' in s and 'k=-' not in s, lines)
        assert pub.wait(timeout=GUARD_S) == 0
        assert seen, ''.join(lines)
        assert 'last_transition' in seen and 'leak_est_lpm=' in seen
        mon.send_signal(signal.SIGINT)
        assert mon.wait(timeout=GUARD_S) == 0, ''.join(lines)
    finally:
        stop_processes([mon], group=False)  # SIGINT, SIGTERM, SIGKILL the last resort


@pytest.mark.parametrize('extra', [[], ['--use-sim-time']])
def test_monitor_exits_on_sigint_when_idle(extra):
    mon = _popen(['-m', 'hydro_ftc.app.cli', 'monitor', '--plain', *extra], stdout=subprocess.PIPE,
                 stderr=subprocess.STDOUT, text=True)
    lines = []
    try:
        assert _wait_line(_reader(mon.stdout), lambda s: s.startswith('t='), lines)
        mon.send_signal(signal.SIGINT)
        assert mon.wait(timeout=GUARD_S) == 0, ''.join(lines)
        assert 'Traceback' not in ''.join(lines)
    finally:
        stop_processes([mon], group=False)  # SIGINT, SIGTERM, SIGKILL the last resort


def test_render_is_pure():
    from hydro_ftc.analysis.monitor_view import MonitorState, plain_line, render
    st = MonitorState()
    st.on_detector({'sample': 5, 't_s': 0.005, 'v3': 2.0, 'vr': 4.0, 'i_m': 0.0,
                    'raw_violation': 0.0})
    st.on_controller({'theta_hat': 1e-7, 'leak_lpm_est': 1.25, 'z1_m': 1e-3, 'ftc_active': 0})
    st.on_detector({'sample': 6, 't_s': 0.006, 'v3': 5.0, 'vr': 4.0, 'i_m': 1.0,
                    'raw_violation': 1.0})
    st.on_flag(True)
    st.on_diagnostics([('plant', 1, 'late', '', {'deadline_misses': '3', 'x': '1'})])
    text = '\n'.join(render(st, 12.5, color=False))
    assert 'V3/Vr 1.25' in text and 'leak est 1.250 L/min' in text
    assert 'plant: deadline_misses = 3' in text and '[WARN] plant: late' in text
    assert 't = 0.0060 s (sample 6) -> I_m = 1   [data]' in text
    line = plain_line(st, 12.5)
    assert 'I_m=1' in line and 'deadline_misses=3' in line
