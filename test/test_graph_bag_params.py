"""A bag of a hand-started graph (as the launch file starts it: parameter files and a few -p,
no params.yaml anywhere near the bag) carries the run's parameters on /hydro/run_config and is
analysed with them: a design.controller:=nrc graph is NRC, and a graph that ran ~3 s until
Ctrl-C is not reported as missing most of sim.duration_s (issue 13 item 5)."""
import pytest

from bag_helpers import start_recorder
from graph_support import SCENARIOS, run_graph, wait_for
from hydro_ftc.analysis.trace_from_bag import load_run


def test_a_hand_recorded_bag_is_analysed_with_its_own_parameters(tmp_path, probe):
    bag = tmp_path / 'rosbag2_by_hand'

    def record(graph):  # the plant waits for its observer, the recorder
        graph.nodes.add('recorder', start_recorder(bag, tmp_path, env=probe.env))
        assert wait_for(lambda: probe.latest_sample() > 3000), 'no run'
    run_graph(tmp_path, 'case1.yaml', {}, 'by_hand', '-p', 'design.controller:=nrc',
              '-p', 'observers:=recorder', probe=probe, hand_started=True, during=record,
              interrupt='graph')
    assert not (tmp_path / 'params.yaml').exists() and not (bag / 'params.yaml').exists()
    run = load_run(bag, plot_points=None)
    assert run.params_from_bag == ['controller', 'detector', 'plant']
    assert run.metrics()['controller'] == 'nrc'
    assert run.scenario.fault.ct == 4.5e-7            # case1's fault, from the plant's config
    states = run.timing['topics']['/hydro/state']
    assert run.timing['expected_samples'] == states['unique_samples'] + states['missing']
    # ~3 s recorded (realtime: a loaded host skips ticks, so some samples are missing), not
    # the 30 s of sim.duration_s that a graph running until Ctrl-C never had
    assert 3000 < run.timing['expected_samples'] < 10000, run.timing['expected_samples']
    assert not any('defaults' in w for w in run.warnings), run.warnings


@pytest.mark.parametrize('arguments', [{'controller': 'nrc'},
                                       {'scenario': 'case2', 'mode': 'lockstep'}],
                         ids=['nrc realtime', 'case2 lockstep'])
def test_the_launch_files_nodes_run_and_their_bag_analyses_right(tmp_path, monkeypatch, probe,
                                                                 arguments):
    """The processes the launch file starts (evaluated with the launch stand-ins), started as
    ros2 launch would, in the working directory of the default bag path; Ctrl-C; the bag."""
    import os
    import subprocess
    import sys

    import launch_standins as lx
    from test_launch_file import _load
    started = lx.evaluate(_load(monkeypatch), arguments, tmp_path)

    def start(nodes):  # as ros2 launch starts them, in the default bag path's directory
        for name in ('recorder', 'controller', 'detector', 'plant'):
            nodes.add(name, subprocess.Popen(
                [sys.executable, '-m', f'hydro_ftc.ros.{name}_node', *started[name]],
                env=dict(probe.env, PYTHONPATH=os.pathsep.join(
                    filter(None, [str(SCENARIOS.parents[1]), os.environ.get('PYTHONPATH')]))),
                cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                start_new_session=True))
    run_graph(tmp_path, 'case1.yaml', {}, 'launch', probe=probe, hand_started=True,
              start=start, after_sample=2000, interrupt='graph')
    bags = sorted(tmp_path.glob('rosbag2_*'))
    assert len(bags) == 1, os.listdir(tmp_path)
    from hydro_ftc.bag import repair
    assert repair.info_main([str(bags[0])]) == 0
    run = load_run(bags[0], plot_points=None)
    assert run.metrics()['controller'] == arguments.get('controller', 'ftc')
    assert run.params_from_bag == ['controller', 'detector', 'plant']
    assert run.timing['expected_samples'] < 10000     # as long as it ran, not 20 or 30 s
    if arguments.get('mode') == 'lockstep':
        # lockstep: nothing is lost; only the batched topics' rows still in their last,
        # unfinished batch at the Ctrl-C may be absent
        n = run.timing['expected_samples']
        for topic, st in run.timing['topics'].items():
            assert st['missing'] <= 10 and all(k >= n - 10 for k in st['missing_first']), \
                (topic, st['missing_first'])
        # the recorder takes the states from the plant's batched log: the rows of the batch
        # unfinished at the Ctrl-C were published on the signal, so the bag has every state
        # the probe saw (issue 15)
        from hydro_ftc.bag.reader import read_messages
        from hydro_ftc.core import topics
        from hydro_ftc.ros.messages import RawCodec
        codec = RawCodec(topics.STATE_FIELDS)
        last = max(int(codec.decode(m.data)[0]) for m in read_messages(bags[0], [topics.STATE]))
        assert last == probe.latest_sample(), (last, probe.latest_sample())
