"""The pip set-up's own way to do what the README's ``ros2`` lines do (issue 16 B): start a
node as ``ros2 run`` would, set/clear a fault live, watch the flag; generic executable names
stay off a venv's PATH while ``ros2 run`` keeps its executables; the documented ``ros2 topic
echo`` of the latched flag gets it as the first command on a domain."""
import os
import re
import shlex
import signal
import subprocess
import sys
import time

import pytest

from analysis_helpers import ROOT, python
from hydro_ftc.app import live

GENERIC = {'plant', 'controller', 'detector', 'recorder', 'monitor', 'plot_bridge'}


def _setup_kwargs(argv, monkeypatch):
    import setuptools
    captured = {}
    monkeypatch.setattr(setuptools, 'setup', lambda **kw: captured.update(kw))
    monkeypatch.setattr(sys, 'argv', ['setup.py', *argv])
    monkeypatch.chdir(ROOT)
    exec(compile((ROOT / 'setup.py').read_text(), 'setup.py', 'exec'), {'__name__': '__main__'})
    return {s.split('=')[0].strip() for s in captured['entry_points']['console_scripts']}


@pytest.mark.parametrize('argv', [['bdist_wheel'], ['editable_wheel'], ['egg_info']])
def test_a_pip_install_puts_only_hydro_ftc_on_the_path(argv, monkeypatch):
    assert _setup_kwargs(argv, monkeypatch) == {'hydro-ftc'}


@pytest.mark.parametrize('argv', [['egg_info', 'build', 'install', '--prefix', 'x'],
                                  ['develop', '--script-dir', 'x']])
def test_a_ros_build_installs_the_node_executables(argv, monkeypatch):
    # what colcon runs (setup.py install / develop); setup.cfg sends them to lib/hydro_ftc
    assert _setup_kwargs(argv, monkeypatch) == GENERIC | {'hydro-ftc'}
    assert set(live.NODES) == GENERIC
    cfg = (ROOT / 'setup.cfg').read_text()
    assert 'install_scripts=$base/lib/hydro_ftc' in cfg and 'script_dir=$base/lib/hydro_ftc' in cfg


def test_node_command_lists_the_nodes(capsys):
    assert live.node_main(['plnat']) == 2
    err = capsys.readouterr().err
    assert "unknown node 'plnat'" in err and 'plant, controller, detector' in err


def test_values_are_read_as_ros2_param_set_means_them():
    assert live._value('4.5e-7') == 4.5e-7 and isinstance(live._value('2e-3'), float)
    assert live._value('true') is True and live._value('10') == 10
    assert live._value('lockstep') == 'lockstep'


README_ECHO = re.compile(r'^(ros2 topic echo [^\n#`]*/hydro/fault_flag[^\n#`]*)', re.M)


def _readme_echo():
    """The ``ros2 topic echo`` line the README gives for the latched flag."""
    found = README_ECHO.findall((ROOT / 'README.md').read_text())
    assert found, 'README gives no ros2 topic echo of /hydro/fault_flag'
    return [ln.strip() for ln in found]


def _ros2cli_qos(cmd):
    """The subscription QoS ros2cli's ``topic echo`` builds from these options (ros2topic
    ``qos_profile_from_short_keys``: given policies replace its default profile's)."""
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSPresetProfiles, QoSProfile,
                           ReliabilityPolicy)
    words = shlex.split(cmd)
    opts = {w: words[i + 1] for i, w in enumerate(words[:-1]) if w.startswith('--qos-')}
    base = QoSPresetProfiles.get_from_short_key('sensor_data')   # ros2cli's echo default
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=int(opts.get('--qos-depth', base.depth)),
        reliability=ReliabilityPolicy.get_from_short_key(
            opts['--qos-reliability']) if '--qos-reliability' in opts else base.reliability,
        durability=DurabilityPolicy.get_from_short_key(
            opts['--qos-durability']) if '--qos-durability' in opts else base.durability), words


def test_documented_echo_states_the_latched_qos():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    for cmd in _readme_echo():
        qos, words = _ros2cli_qos(cmd)
        assert qos.durability == DurabilityPolicy.TRANSIENT_LOCAL, cmd
        assert qos.reliability == ReliabilityPolicy.RELIABLE and qos.depth == 1, cmd
        assert words[-1] == 'std_msgs/msg/Bool', cmd   # the type given: no discovery wait
        assert '--once' in words


LATCH_CODE = ('import sys, time, rclpy; from std_msgs.msg import Bool; '
              'from hydro_ftc.graph_env import apply_to_current_process; '
              'apply_to_current_process(); rclpy.init(); n = rclpy.create_node("latch"); '
              'from hydro_ftc.ros.qos import LATCHED; '
              'p = n.create_publisher(Bool, "/hydro/fault_flag", LATCHED); '
              'p.publish(Bool(data=True)); print("up", flush=True); sys.stdin.read()')


@pytest.mark.graph
def test_documented_echo_gets_the_latched_flag_as_first_subscriber():
    """The README's echo QoS, as a fresh first subscription on the domain, five times: each
    gets the latched True at once (a volatile subscription, ros2cli's pick before it has seen
    the publisher, would get nothing)."""
    import rclpy
    from rclpy.task import Future
    from std_msgs.msg import Bool

    from hydro_ftc.graph_env import apply_to_current_process, graph_environment
    from hydro_ftc.ros.spin import spin
    env = graph_environment()
    env['PYTHONPATH'] = str(ROOT)
    pub = subprocess.Popen([python(), '-c', LATCH_CODE], env=env, stdin=subprocess.PIPE,
                           stdout=subprocess.PIPE, text=True)
    try:
        assert pub.stdout.readline().strip() == 'up'
        time.sleep(0.5)     # the flag was published before anyone listened
        apply_to_current_process()
        qos, _ = _ros2cli_qos(_readme_echo()[0])
        for attempt in range(5):
            rclpy.init()
            node = rclpy.create_node(f'echo_{attempt}')
            got = Future()
            node.create_subscription(Bool, '/hydro/fault_flag',
                                     lambda m, f=got: f.done() or f.set_result(m.data), qos)
            node.create_timer(15.0, lambda f=got: f.done() or f.set_result(None))
            spin(node, stop_future=got)
            node.destroy_node()
            rclpy.try_shutdown()
            assert got.result() is True, attempt
    finally:
        pub.stdin.close()
        pub.wait(timeout=30)


def _cli(args, env, timeout=60):
    return subprocess.run([python(), '-m', 'hydro_ftc.app.cli', *args], env=env, cwd=str(ROOT),
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.graph
def test_hand_started_graph_fault_set_watch_clear_without_ros2():
    """README "without a ROS 2 install": three `hydro-ftc node` processes, then `fault set`,
    `flag --once`, `fault clear` - what `ros2 run` / `ros2 param set` / `ros2 topic echo` /
    `ros2 service call` do with a full ROS install."""
    from hydro_ftc.graph_env import graph_environment
    env = graph_environment()
    env['PYTHONPATH'] = str(ROOT)
    files = ['--ros-args', '--params-file', 'config/hydro_ftc.yaml', '--params-file',
             'config/scenarios/fault_free.yaml']
    procs = {name: subprocess.Popen([python(), '-m', 'hydro_ftc.app.cli', 'node', name, *files],
                                    env=env, cwd=str(ROOT), stdout=subprocess.PIPE,
                                    stderr=subprocess.STDOUT, text=True, start_new_session=True)
             for name in ('controller', 'detector', 'plant')}
    try:
        first = _cli(['flag', '--once', '--timeout', '30'], env)
        assert first.returncode == 0 and '/hydro/fault_flag: I_m = 0' in first.stdout, \
            first.stdout + first.stderr
        s = _cli(['fault', 'set', '4.5e-7', '--timeout', '20'], env)
        assert s.returncode == 0 and '/plant fault.ct: set' in s.stdout, s.stdout + s.stderr
        deadline = time.monotonic() + 40
        while True:
            f = _cli(['flag', '--once', '--timeout', '10'], env)
            if 'I_m = 1' in f.stdout or time.monotonic() > deadline:
                break
            time.sleep(1.0)
        assert 'I_m = 1' in f.stdout, f.stdout + f.stderr
        c = _cli(['fault', 'clear', '--timeout', '20'], env)
        assert c.returncode == 0, c.stdout + c.stderr
        assert '/plant/clear_fault:' in c.stdout and '/detector/clear: alarm cleared' in c.stdout
        p = _cli(['param', 'set', '/plant', 'fault.ct', '-1.0', '--timeout', '20'], env)
        assert p.returncode == 1 and 'refused' in p.stdout, p.stdout + p.stderr
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
        outs = {n: proc.communicate(timeout=60)[0] for n, proc in procs.items()}
    for name, proc in procs.items():
        assert proc.returncode == 0, (name, outs[name][-2000:])
