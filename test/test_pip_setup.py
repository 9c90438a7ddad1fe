"""The pip set-up's own way to do what the README's ``ros2`` lines do (issue 16 B): start a
node as ``ros2 run`` would, set/clear a fault live, watch the flag; generic executable names
stay off a venv's PATH while ``ros2 run`` keeps its executables; the documented ``ros2 topic
echo`` of the latched flag gets it as the first command on a domain."""
import os
import re
import signal
import subprocess
import sys
import time

import pytest

from analysis_helpers import ROOT, python
from hydro_ftc.app import live

GENERIC = {'plant', 'controller', 'detector', 'recorder', 'graph', 'monitor', 'plot_bridge',
           'adapter'}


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


@pytest.fixture
def offline(monkeypatch):
    """The live commands with joining the graph replaced: a bad argument must be refused
    before (exit 2, one line)."""
    def join(args):
        raise AssertionError('joined the graph')
    monkeypatch.setattr(live, '_join', join)


@pytest.mark.parametrize('argv, words', [
    (['param', 'set', '/plant', 'fault.cT', '1e-7'],
     ["/plant has no parameter 'fault.cT'; did you mean 'fault.ct'?", 'live parameters of '
      '/plant: fault.ct, fault.ext_leak_a_ct']),
    (['param', 'set', 'detector', 'detector.persistance_s', '0.01'],
     ["did you mean 'detector.persistence_s'?"]),
    (['param', 'set', '/controller', 'fault.ct', '1e-7'],
     ["/controller has no parameter 'fault.ct'; it is a parameter of /plant"]),
    (['param', 'set', '/plant', 'plant.m_kg', '3.0'], ["'plant.m_kg' is read-only while the "
                                                      "graph runs"]),
    (['param', 'set', '/plant', 'fault.ct', '5'],
     ["/plant: key 'fault.ct': value 5.0 outside the allowed range [0, 0.001] m^3/(s*sqrt(Pa))"]),
    (['param', 'set', '/plant', 'fault.ct', 'lots'],
     ["key 'fault.ct': value 'lots' is not a number; allowed range [0, 0.001]"]),
    (['fault', 'set', '-1e-7'],
     ["key 'fault.ct': value -1e-07 outside the allowed range [0, 0.001] m^3/(s*sqrt(Pa))"]),
    (['fault', 'set', '1e-7', '--mu', '-2'], ["key 'fault.mu': value -2.0 outside the allowed "
                                              "range"]),
])
def test_live_commands_refuse_bad_arguments_before_joining_the_graph(offline, capsys, argv,
                                                                    words):
    from hydro_ftc.app.cli import main
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and 'Traceback' not in err, err
    for w in words:
        assert w in err, (w, err)


def test_live_values_get_the_declared_type(monkeypatch):
    """``fault.ct 5`` was sent as an integer (rclpy: a type error); a float parameter gets a
    float, a negative number is a value, not an option; other nodes' parameters pass."""
    sent = []

    def act_instead(prog, argv, build, act, check=None):
        import argparse
        ap = argparse.ArgumentParser()
        build(ap)
        live._common(ap)
        args = ap.parse_args(live.negative_numbers_as_values(argv, ('--mu', '--timeout')))
        check(args)
        sent.append(args)
        return 0
    monkeypatch.setattr(live, '_run', act_instead)
    assert live.param_main(['set', 'plant', 'fault.mu', '10']) == 0
    assert sent[-1].node == '/plant' and sent[-1].value == 10.0
    assert isinstance(sent[-1].value, float)
    assert live.fault_main(['set', '0', '--mu', '5', '--timeout', '3']) == 0
    assert sent[-1].values == {'fault.ct': 0.0, 'fault.mu': 5.0} and sent[-1].timeout == 3.0
    assert live.param_main(['set', '/plant', 'fault.p1_bias_pa', '-5e3']) == 0
    assert sent[-1].value == -5000.0
    assert live.param_main(['set', '/other_robot', 'gain', '-1e-7']) == 0
    assert sent[-1].value == -1e-7
    assert live.param_main(['set', '/plant', 'use_sim_time', 'true']) == 0


ECHO = re.compile(r'(ros2 topic echo [^`\n#]*/hydro/fault_flag[^`\n#]*)')


def _readme_echo():
    """The documented ``ros2 topic echo`` commands of the latched flag: (recommended - the
    README's table row and code block, and the code block of docs/ros2.md -, the
    ``--no-daemon --spin-time`` alternative and the plain one docs/ros2.md warns about)."""
    text = (ROOT / 'README.md').read_text()
    notes = (ROOT / 'docs' / 'ros2.md').read_text()
    table = [ln for ln in text.splitlines() if ln.startswith('| `ros2 topic echo')]
    block = [ln.strip() for ln in text.splitlines() if ln.startswith('ros2 topic echo')]
    block += [ln.strip() for ln in notes.splitlines() if ln.startswith('ros2 topic echo')]
    found = [c.strip() for c in ECHO.findall(text + '\n' + notes)]
    spin = [c for c in found if '--spin-time' in c]
    plain = [c for c in found if c == 'ros2 topic echo --once /hydro/fault_flag']
    assert len(table) == 1 and len(block) == 2 and spin and plain, found
    return [ECHO.search(table[0]).group(1).strip(), *block], spin, plain


def test_documented_echo_gets_the_latched_flag_under_ros2cli_logic():
    """The README's echo lines, parsed with ros2cli 0.32.2's options and put through its QoS
    choice (test/ros2cli_echo.py; ros2/ros2cli ros2topic/ros2topic/verb/echo.py @fc5b2214
    L111-170 ``choose_qos``, L201 chosen before the type and before any wait; api/__init__.py
    @ef5f23a9 L162-196 ``qos_profile_from_short_keys``; ros2cli/node/direct.py @048791c5 L45-49
    the ``--spin-time`` spin, strategy.py @216c1d79 L28-38 the first command on a domain runs
    a DirectNode): the recommended line subscribes reliable + transient local even when
    discovery has shown no publisher yet, so the latched flag reaches it whenever it matches;
    remove its ``--qos-*`` options and it is the plain line, which gets ``sensor_data`` (best
    effort, volatile) in that case - the 3 of 6 misses measured with the real tool."""
    from rclpy.qos import QoSDurabilityPolicy, QoSReliabilityPolicy

    from hydro_ftc.ros.qos import LATCHED
    from ros2cli_echo import choose_qos, gets_latched_sample, parse
    recommended, spin, plain = _readme_echo()
    assert len(set(recommended)) == 1, recommended     # table and code blocks agree
    for cmd in recommended:
        args = parse(cmd)                           # ros2cli's options: a typo is an error
        assert args.once and args.message_type == 'std_msgs/msg/Bool', cmd  # no type lookup
        assert args.timeout is None, cmd            # --once waits for the sample (L259-260)
        qos = choose_qos(args, [])                  # the publisher not seen yet
        assert gets_latched_sample(qos) and qos.depth == 1, (cmd, qos)
        assert choose_qos(args, [LATCHED]) == qos   # nor does seeing it change anything
        bare = ' '.join(w for w, prev in zip(cmd.split(), [''] + cmd.split())
                        if not w.startswith('--qos-') and not prev.startswith('--qos-'))
        assert not gets_latched_sample(choose_qos(parse(bare), []))   # the options matter
    for cmd in spin:                                # relies on discovery within --spin-time
        args = parse(cmd)
        assert args.no_daemon and args.spin_time >= 3.0 and args.message_type, cmd
        assert gets_latched_sample(choose_qos(args, [LATCHED]))
        assert not gets_latched_sample(choose_qos(args, []))       # README says: not assured
    for cmd in plain:
        lost = choose_qos(parse(cmd), [])
        assert lost.durability == QoSDurabilityPolicy.VOLATILE
        assert lost.reliability == QoSReliabilityPolicy.BEST_EFFORT
    with pytest.raises(ValueError):
        parse('ros2 topic echo --once --qos-durability transient-local /hydro/fault_flag')


LATCH_CODE = ('import sys, time, rclpy; from std_msgs.msg import Bool; '
              'from hydro_ftc.graph_env import apply_to_current_process; '
              'apply_to_current_process(); rclpy.init(); n = rclpy.create_node("latch"); '
              'from hydro_ftc.ros.qos import LATCHED; '
              'p = n.create_publisher(Bool, "/hydro/fault_flag", LATCHED); '
              'p.publish(Bool(data=True)); print("up", flush=True); sys.stdin.read()')


@pytest.mark.graph
def test_documented_echo_gets_the_latched_flag_as_first_subscriber():
    """The README's recommended echo line run as ros2cli's ``main`` runs it
    (test/ros2cli_echo.py ``echo_once``: a fresh participant spun for ``--spin-time``, then
    ``choose_qos``, the given type, one subscription, the wait of ``--once``) against a flag
    latched before anyone listened: it gets True each time, also when the choice is made as
    if discovery had shown nothing yet; the ``--no-daemon --spin-time 3`` line gets it once
    the publisher is seen; the plain line, when its choice is made before that, gets nothing
    (the control: this test can fail)."""
    from hydro_ftc.graph_env import apply_to_current_process, graph_environment
    from ros2cli_echo import echo_once
    recommended, spin, plain = _readme_echo()
    env = graph_environment()
    env['PYTHONPATH'] = str(ROOT)
    pub = subprocess.Popen([python(), '-c', LATCH_CODE], env=env, stdin=subprocess.PIPE,
                           stdout=subprocess.PIPE, text=True)
    try:
        assert pub.stdout.readline().strip() == 'up'
        time.sleep(0.5)     # the flag was published before anyone listened
        apply_to_current_process()
        for attempt in range(6):
            data, _, _ = echo_once(recommended[0], unseen=attempt % 2 == 1)
            assert data is True, attempt
        data, _, seen = echo_once(spin[0])
        assert seen and data is True, seen
        data, _, _ = echo_once(plain[0] + ' std_msgs/msg/Bool', timeout_s=3.0, unseen=True)
        assert data is None
    finally:
        pub.stdin.close()
        pub.wait(timeout=30)


STATE_CODE = ('import sys, time, rclpy; from std_msgs.msg import Float64MultiArray; '
              'from hydro_ftc.graph_env import apply_to_current_process; '
              'apply_to_current_process(); rclpy.init(); n = rclpy.create_node("plant"); '
              'from hydro_ftc.ros.qos import SAMPLE_PUB; '
              'p = n.create_publisher(Float64MultiArray, "/hydro/state", SAMPLE_PUB); '
              'print("up", flush=True); '
              '[(p.publish(Float64MultiArray(data=[float(k)])), time.sleep(0.01)) '
              'for k in range(3000)]')


@pytest.mark.graph
def test_echo_of_a_per_sample_topic_matches_the_graphs_lease():
    """The graph's per-sample writers offer a finite liveliness lease (hydro_ftc.ros.qos) so that
    a default-QoS writer never matches its readers; ``ros2 topic echo`` (its choice restated in
    test/ros2cli_echo.py: the ``sensor_data`` preset adapted to the publishers, the default
    lease, i.e. infinite) still matches them and prints a state. (That the graph's readers do
    not match a default writer: test_graph_traffic.py::test_5_a_default_qos_writers_...)"""
    from hydro_ftc.graph_env import allocate_domain, apply_to_current_process, graph_environment
    from ros2cli_echo import echo_once
    lease = allocate_domain()
    env = graph_environment(domain_id=lease.domain_id)
    env.update(PYTHONPATH=str(ROOT), ROS_DOMAIN_ID=str(lease.domain_id))
    pub = subprocess.Popen([python(), '-c', STATE_CODE], env=env, stdout=subprocess.PIPE,
                           text=True)
    saved = os.environ.get('ROS_DOMAIN_ID')
    try:
        assert pub.stdout.readline().strip() == 'up'
        os.environ['ROS_DOMAIN_ID'] = str(lease.domain_id)
        apply_to_current_process(domain_id=lease.domain_id)
        for command in ('ros2 topic echo --once /hydro/state',
                        'ros2 topic echo --once --no-daemon --spin-time 2 /hydro/state '
                        'std_msgs/msg/Float64MultiArray'):
            # whether discovery showed the writer within --spin-time or not (the choice then
            # differs: adapted, or the bare sensor_data preset), the lease is the default
            data, profile, seen = echo_once(command)
            assert data is not None and len(data) == 1, (command, seen, profile)
            assert profile.liveliness_lease_duration.nanoseconds == 0   # the default
    finally:
        pub.kill()
        pub.wait(timeout=30)
        lease.release()
        if saved is None:
            os.environ.pop('ROS_DOMAIN_ID', None)
        else:
            os.environ['ROS_DOMAIN_ID'] = saved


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
        assert '/plant fault onset: T_f = ' in s.stdout, s.stdout
        deadline = time.monotonic() + 40
        while True:
            f = _cli(['flag', '--once', '--timeout', '10'], env)
            if 'I_m = 1' in f.stdout or time.monotonic() > deadline:
                break
            time.sleep(1.0)
        assert 'I_m = 1' in f.stdout, f.stdout + f.stderr
        c = _cli(['fault', 'clear', '--timeout', '20'], env)
        assert c.returncode == 0, c.stdout + c.stderr
        assert '/plant/clear_fault:' in c.stdout and '/controller/reset_adaptation:' in c.stdout
        assert '/detector/repair: alarm cleared' in c.stdout, c.stdout
        assert '/hydro/fault_flag: I_m = 0 0.5 s after the repair' in c.stdout, c.stdout
        a = _cli(['fault', 'ack', '--timeout', '20'], env)
        assert a.returncode == 0 and '/detector/clear: no alarm was latched' in a.stdout, \
            a.stdout + a.stderr
        p = _cli(['param', 'set', '/plant', 'fault.ct', '-1.0', '--timeout', '20'], env)
        assert p.returncode == 2 and 'allowed range [0, 0.001]' in p.stderr, \
            p.stdout + p.stderr
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
        outs = {n: proc.communicate(timeout=60)[0] for n, proc in procs.items()}
    for name, proc in procs.items():
        assert proc.returncode == 0, (name, outs[name][-2000:])
