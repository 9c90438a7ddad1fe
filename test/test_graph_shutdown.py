"""Ctrl-C as `ros2 launch` delivers it (the terminal's SIGINT to every node, then launch's own a
moment later) never raises inside a callback or the C++ teardown (issue 14 item 10, issue 13
item 5): exit 0, no FATAL / traceback / "context is invalid" in any log, and the bag of an
interrupted `hydro-ftc run` opens with the independent rosbags reader."""
import os
import signal
import time

import pytest

from bag_helpers import rosbags_messages
from graph_support import HANG_TIMEOUT_S, Nodes, graph_pids, launch, node_args, wait_for, \
    write_scenario


BAD = ('FATAL', 'Traceback', 'context is invalid', 'KeyboardInterrupt', 'terminate called')


def double_sigint(pids):
    """The terminal's SIGINT to every process, then launch's own 20 ms later."""
    for _ in range(2):
        for pid in pids:
            try:
                os.kill(pid, signal.SIGINT)
            except ProcessLookupError:
                pass
        time.sleep(0.02)


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_double_sigint_of_hand_started_nodes_is_clean(tmp_path, probe, mode, layout):
    """Three rounds: start plant, controller, detector like `ros2 run` (each, or composed as
    `ros2 run hydro_ftc graph`: the same node names on the graph), interrupt them mid-run
    (1 kHz callbacks busy) with two SIGINTs each."""
    scen = write_scenario(tmp_path / 'c1.yaml', 'case1.yaml', {})
    args = node_args(scen, mode=mode, continuous=True)
    for round_ in range(3):
        probe.clear()
        with Nodes(probe.env) as nodes:
            procs = nodes.start_graph(*args, layout=layout)
            assert wait_for(lambda: probe.latest_sample() > 300, poll_s=0.01), 'no run'
            # the nodes by name on the ROS graph (discovery of names can lag the samples)
            assert wait_for(lambda: {'plant', 'controller', 'detector'} <= {
                n for n, _ in probe.node.get_node_names_and_namespaces()}, 30.0), \
                probe.node.get_node_names_and_namespaces()
            double_sigint([p.pid for p in procs.values()])
            for name, p in procs.items():
                out, _ = p.communicate(timeout=60)
                assert p.returncode == 0, f'round {round_} {name}:\n{out}'
                bad = [b for b in BAD if b in out]
                assert not bad, f'round {round_} {name}: {bad}\n{out}'


def test_double_sigint_of_hydro_ftc_run_leaves_clean_logs_and_a_bag(tmp_path, probe, layout):
    """`hydro-ftc run` with the recorder, interrupted twice mid-run (launcher and every node
    process, like a terminal Ctrl-C under launch): exit 130, clean logs, a bag rosbags opens."""
    scen = write_scenario(tmp_path / 'c1.yaml', 'case1.yaml', {'sim.duration_s': 30.0})
    out = tmp_path / 'run'
    proc = launch(scen, out, env=probe.env, record=True, layout=layout)
    assert wait_for(lambda: probe.latest_sample() > 1500 or proc.poll() is not None,
                    poll_s=0.01)
    pids = [proc.pid] + graph_pids(out)
    # launcher + recorder, controller, detector, plant (composed: one process hosting them)
    assert len(pids) == (2 if layout == 'composed' else 5), pids
    double_sigint(pids)
    _, err = proc.communicate(timeout=HANG_TIMEOUT_S)
    assert proc.returncode == 130, err
    for log in sorted((out / 'logs').glob('*.log')):
        text = log.read_text(errors='replace')
        bad = [b for b in BAD if b in text]
        assert not bad, f'{log.name}: {bad}\n{text[-3000:]}'
    messages, _ = rosbags_messages(out / 'bag')
    assert len(messages['/hydro/state']) > 1000


def test_a_stopped_controller_is_a_clean_stop_for_the_plant_but_a_stall_is_still_a_fault(
        tmp_path, probe):
    """Issue 27, case 10: a realtime graph started by hand; the controller is first stalled
    (SIGSTOP 0.2 s: the plant's watchdog trips, an ERROR - a real stall stays one), then stopped
    with SIGINT while the plant runs on (as under ``ros2 launch`` when the controller ends first):
    its command publisher leaves the graph first, so the plant's trip that follows is logged as a
    warning of a shutdown, not as an ERROR. On 4df4187 the plant logged two command-watchdog
    ERRORs (one in about 1 of 3 Ctrl-Cs of a default launch)."""
    from graph_support import stop_for
    scen = write_scenario(tmp_path / 'ff.yaml', 'fault_free.yaml', {})
    with Nodes(probe.env) as nodes:
        procs = nodes.start_graph(*node_args(scen, mode='realtime', continuous=True))
        assert wait_for(lambda: probe.latest_sample() > 1500, poll_s=0.01), 'no run'
        stop_for(procs['controller'].pid, 0.2)
        assert wait_for(lambda: probe.latest_sample() > 3000, poll_s=0.01), 'no run after'
        procs['controller'].send_signal(signal.SIGINT)
        out, _ = procs['controller'].communicate(timeout=60)
        assert procs['controller'].returncode == 0, out
        time.sleep(1.0)  # the plant runs on without commands
        assert procs['plant'].poll() is None
        nodes.stop_all()
        plant_log, _ = procs['plant'].communicate(timeout=60)
    errors = [line for line in plant_log.splitlines()
              if 'ERROR' in line and 'command watchdog' in line]
    assert len(errors) == 1, plant_log[-4000:]
    assert 'during a shutdown (the controller has stopped)' in plant_log, plant_log[-4000:]
