"""Ctrl-C as `ros2 launch` delivers it (the terminal's SIGINT to every node, then launch's own a
moment later) never raises inside a callback or the C++ teardown (issue 14 item 10, issue 13
item 5): exit 0, no FATAL / traceback / "context is invalid" in any log, and the bag of an
interrupted `hydro-ftc run` opens with the independent rosbags reader."""
import signal
import time

import pytest

from bag_helpers import rosbags_messages
from hydro_ftc.bag.cdr import rows
from hydro_ftc.core import topics
from graph_support import COMPOSED, run_graph, stop_for, wait_for


BAD = ('FATAL', 'Traceback', 'context is invalid', 'KeyboardInterrupt', 'terminate called')


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_double_sigint_of_hand_started_nodes_is_clean(tmp_path, probe, mode, layout):
    """Three rounds: start plant, controller, detector like `ros2 run` (each, or composed as
    `ros2 run hydro_ftc graph`: the same node names on the graph), interrupt them mid-run
    (1 kHz callbacks busy) with two SIGINTs each: the terminal's to every process, then
    launch's own 20 ms later."""
    def named(graph):  # the nodes by name on the ROS graph (discovery of names can lag samples)
        assert wait_for(lambda: {'plant', 'controller', 'detector'} <= {
            n for n, _ in probe.node.get_node_names_and_namespaces()}, 30.0), \
            probe.node.get_node_names_and_namespaces()
    for round_ in range(3):
        run = run_graph(tmp_path, 'case1.yaml', {}, f'round{round_}', probe=probe,
                        hand_started=True, mode=mode, continuous=True, layout=layout,
                        after_sample=300, during=named, interrupt='graph', sigints=2)
        assert set(run.codes) == ({'graph'} if layout in COMPOSED else
                                  {'plant', 'controller', 'detector'}), run.codes
        for name, out in run.outputs.items():
            bad = [b for b in BAD if b in out]
            assert not bad, f'round {round_} {name}: {bad}\n{out}'


def test_double_sigint_of_hydro_ftc_run_leaves_clean_logs_and_a_bag(tmp_path, probe, layout):
    """`hydro-ftc run` with the recorder, interrupted twice mid-run (launcher and every node
    process, like a terminal Ctrl-C under launch): exit 130, clean logs, a bag rosbags opens,
    and in it the rows a node had batched (lockstep: 100 a message, record_log.batch_rows),
    flushed on the signal: a truth row for every state, a controller status for every command."""
    run = run_graph(tmp_path, 'case1.yaml', {'sim.duration_s': 30.0}, 'c1', probe=probe,
                    record=True, layout=layout, after_sample=1500, interrupt='graph',
                    sigints=2, expect_code=130)
    # recorder, controller, detector, plant (composed: one process hosting them)
    assert len(run.pids) == (1 if layout in COMPOSED else 4), run.pids
    for log in sorted((run.out / 'logs').glob('*.log')):
        text = log.read_text(errors='replace')
        bad = [b for b in BAD if b in text]
        assert not bad, f'{log.name}: {bad}\n{text[-3000:]}'
    messages, _ = rosbags_messages(run.out / 'bag')
    assert len(messages['/hydro/state']) > 1000

    def samples(topic):
        return [row[0] for m in messages.get(topic, []) for row in rows(m)[1]]
    assert samples(topics.PLANT_TRUTH) == samples(topics.STATE)
    assert samples(topics.CONTROLLER_STATUS) == samples(topics.COMMAND)


def test_a_stopped_controller_is_a_clean_stop_for_the_plant_but_a_stall_is_still_a_fault(
        tmp_path, probe):
    """Issue 27, case 10: a realtime graph started by hand; the controller is first stalled
    (SIGSTOP 0.2 s: the plant's watchdog trips, an ERROR - a real stall stays one), then stopped
    with SIGINT while the plant runs on (as under ``ros2 launch`` when the controller ends first):
    its command publisher leaves the graph first, so the plant's trip that follows is logged as a
    warning of a shutdown, not as an ERROR. On 4df4187 the plant logged two command-watchdog
    ERRORs (one in about 1 of 3 Ctrl-Cs of a default launch)."""
    def stall_then_stop_the_controller(graph):
        stop_for(graph.procs['controller'].pid, 0.2)
        assert wait_for(lambda: probe.latest_sample() > 3000, poll_s=0.01), 'no run after'
        graph.procs['controller'].send_signal(signal.SIGINT)
        out, _ = graph.procs['controller'].communicate(timeout=60)
        assert graph.procs['controller'].returncode == 0, out
        time.sleep(1.0)  # the plant runs on without commands
        assert graph.procs['plant'].poll() is None
    run = run_graph(tmp_path, 'fault_free.yaml', {}, 'ff', probe=probe, hand_started=True,
                    mode='realtime', continuous=True, after_sample=1500,
                    during=stall_then_stop_the_controller, interrupt='graph')
    plant_log = run.outputs['plant']
    errors = [line for line in plant_log.splitlines()
              if 'ERROR' in line and 'command watchdog' in line]
    assert len(errors) == 1, plant_log[-4000:]
    assert 'during a shutdown (the controller has stopped)' in plant_log, plant_log[-4000:]
