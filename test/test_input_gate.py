"""One gate for every input a node or ``analyze`` reads (issue 27, cases 6-8), without ROS: the
run a follower follows (:class:`hydro_ftc.core.traffic.RunAnnouncements`), the run a bag is of
(:func:`hydro_ftc.core.traffic.choose_run`, :func:`hydro_ftc.analysis.trace_from_bag.
recorded_run`) and the latched messages the analysis keeps (run config, fault class, fault flag).
The graph cases: test/test_graph_traffic.py (test_6_*, test_7_*, test_8_*)."""
import json

import pytest

from analysis_helpers import run_config_messages, write_run
from hydro_ftc.analysis import analyze
from hydro_ftc.analysis.trace_from_bag import load_run
from hydro_ftc.bag import cdr
from hydro_ftc.core import topics
from hydro_ftc.core.engine import InvalidRecord
from hydro_ftc.core.params import load_scenario, with_overrides
from hydro_ftc.core.run_config import encode_run_config, run_config_run_id
from hydro_ftc.core.simulator import simulate
from hydro_ftc.core.traffic import RUN_SILENT_S, RunAnnouncements, choose_run

RUN = 'a1' * 16
FORGED = 'deadbeef' * 4
STRING = 'std_msgs/msg/String'


def stray(fn):
    with pytest.raises(InvalidRecord) as info:
        fn()
    return info.value.kind == 'stray'


def test_a_latched_waiting_of_a_run_that_never_ran_is_replaced_by_the_plants_run():
    """Case 7: the leftover tool's latched ``waiting`` comes first; the plant's ``waiting``
    replaces it (returned, to be counted as a stray) - on 4df4187 the followers kept deadbeef
    and rejected the real run as stray/foreign (0 samples, a lockstep stall)."""
    runs = RunAnnouncements()
    assert runs.judge('waiting', FORGED, 0.0) == ('adopt', None)
    assert runs.judge('waiting', RUN, 0.5) == ('adopt', FORGED)
    assert runs.judge('running', RUN, 0.6) == ('same', None)
    # once the followed run ran: another run's status is a stray, whatever its state
    for state in ('waiting', 'running', 'done', 'aborted'):
        assert stray(lambda s=state: runs.judge(s, FORGED, 1.0)), state
    assert stray(lambda: runs.judge('running', None, 1.0))
    assert runs.judge('done', RUN, 2.0) == ('same', None) and runs.run_id == RUN


def test_a_forged_running_before_the_plant_gives_way_once_silent():
    """A latched ``running`` of another run, sent once: followed (it says it runs) until it
    has been silent for RUN_SILENT_S, then the plant's ``running`` takes over (a plant
    restarted by hand is the same case); a forged done/aborted never ends the real run."""
    runs = RunAnnouncements()
    assert runs.judge('running', FORGED, 0.0) == ('adopt', None)
    assert stray(lambda: runs.judge('waiting', RUN, 1.0))
    assert stray(lambda: runs.judge('running', RUN, RUN_SILENT_S - 0.5))
    assert runs.judge('running', RUN, RUN_SILENT_S + 0.5) == ('adopt', None)
    assert stray(lambda: runs.judge('aborted', FORGED, 5.0))


def test_8_a_replayed_run_gives_way_to_the_run_the_graphs_plant_announces_by_name():
    """Case 8: an old run replayed into the domain says ``running`` every second; the graph's
    plant announces its run by name (``vouched``: its run-id endpoint on the ROS graph), so
    its ``waiting`` replaces the replayed run although that one runs, and the replayed run's
    statuses are strays from then on (on 4df4187 the followers had no way to tell the two)."""
    plant = {RUN}
    runs = RunAnnouncements()
    assert runs.judge('running', FORGED, 0.0, vouched=plant.__contains__) == ('adopt', None)
    assert runs.judge('running', FORGED, 1.0, vouched=plant.__contains__) == ('same', None)
    assert runs.judge('waiting', RUN, 1.5, vouched=plant.__contains__) == ('adopt', FORGED)
    for state in ('running', 'waiting', 'done'):
        assert stray(lambda s=state: runs.judge(s, FORGED, 9.0, vouched=plant.__contains__))
    assert runs.judge('running', RUN, 9.5) == ('same', None) and runs.run_id == RUN


def test_a_plant_restarted_by_hand_takes_over_once_the_old_one_is_silent():
    plants = {RUN, 'b2' * 16}
    runs = RunAnnouncements()
    assert runs.judge('running', RUN, 0.0, vouched=plants.__contains__) == ('adopt', None)
    assert runs.judge('waiting', 'b2' * 16, 1.0, vouched=plants.__contains__) == ('ignore', None)
    assert stray(lambda: runs.judge('running', 'b2' * 16, 1.0, vouched=plants.__contains__))
    assert runs.judge('running', 'b2' * 16, RUN_SILENT_S + 0.5,
                      vouched=plants.__contains__) == ('adopt', None)


def test_an_anonymous_status_before_any_run_is_ignored_only_from_the_graphs_plant():
    runs = RunAnnouncements()
    assert runs.judge('aborted', None, 0.0, lambda: True) == ('ignore', None)
    assert stray(lambda: runs.judge('aborted', None, 0.0, lambda: False))
    assert stray(lambda: runs.judge('running', None, 0.0, lambda: True))
    assert stray(lambda: runs.judge('done', FORGED, 0.0))  # the end of a run never followed


def test_the_run_of_a_recording_is_the_one_its_plant_announced_the_most():
    assert choose_run([]) == (None, {})
    assert choose_run([('waiting', FORGED), ('waiting', RUN), ('running', RUN),
                       ('done', RUN)]) == (RUN, {FORGED: 1, RUN: 3})
    assert choose_run([('waiting', FORGED), ('waiting', RUN)])[0] == FORGED  # tie: first


def test_run_config_messages_carry_the_run_id():
    text = encode_run_config('plant', {'sim.duration_s': 2.0}, RUN)
    assert run_config_run_id(text) == RUN
    assert run_config_run_id(encode_run_config('plant', {})) is None
    assert run_config_run_id('not json') is None


@pytest.fixture(scope='module')
def nrc(scenarios_dir):
    """A 2 s NRC run of case 1 with a detection at ~1 s (I_m: False, then True)."""
    scen = with_overrides(load_scenario(scenarios_dir / 'case1.yaml'),
                          {'sim.duration_s': 2.0, 'fault.t_f_s': 1.0,
                           'design.controller': 'nrc', 'detector.persistence_s': 0.004})
    trace, metrics = simulate(scen)
    assert metrics['first_detection_s'] is not None
    return scen, trace, metrics


def forgeries(scen):
    """Case 6: what a leftover tool left latched before the run, recorded first: the plant's
    parameters of another run (FTC, 30 s, no run id), a supply-drop decision, I_m = 1."""
    forged = with_overrides(scen, {'design.controller': 'ftc', 'sim.duration_s': 30.0})
    config = run_config_messages(forged)[0]
    assert json.loads(config)['node'] == 'plant'
    decision = json.dumps({'class': 'supply_drop', 't_s': 0.0, 'confidence': 1.0})
    return [(topics.RUN_CONFIG, STRING, cdr.encode_string(config)),
            (topics.FAULT_CLASS, STRING, cdr.encode_string(decision)),
            (topics.FAULT_FLAG, 'std_msgs/msg/Bool', cdr.encode_bool(True))]


def test_6_analyze_keeps_only_the_runs_own_latched_messages(nrc, tmp_path, capsys):
    """Case 6: the bag holds the forgeries beside the run's own messages (which carry its
    run id). The analysis uses the run's parameters, its own fault-class decisions and flag
    transitions only, and says what it left out - on 4df4187 it analysed an FTC run of 30 s
    ("28000 of 30000 samples missing"), listed the forged supply_drop and a flag rise at 0 s."""
    scen, trace, metrics = nrc
    own_class = json.dumps({'class': 'internal_leak', 't_s': 1.1, 'run_id': RUN})
    bag = write_run(tmp_path / 'run', scen, trace, params=False, run_id=RUN,
                    run_config=run_config_messages(scen, run_id=RUN),
                    latched=forgeries(scen) + [
                        (topics.FAULT_CLASS, STRING, cdr.encode_string(own_class))])
    run = load_run(bag, plot_points=None)
    assert run.run_id == RUN
    assert run.scenario.flat() == scen.flat() and run.metrics()['controller'] == 'nrc'
    assert not any('samples missing' in w for w in run.warnings), run.warnings
    assert [d['class'] for d in run.fault_classes] == ['internal_leak']
    assert [t['i_m'] for t in run.flag_transitions] == [False, True], run.flag_transitions
    for text in (f'{topics.RUN_CONFIG}: 1 message(s) of another run',
                 f'{topics.FAULT_CLASS}: 1 message(s) of another run',
                 f'{topics.FAULT_FLAG}: 1 recorded transition(s)'):
        assert any(text in w for w in run.warnings), (text, run.warnings)
    assert analyze.main([str(bag), '--out', str(tmp_path / 'a')]) == 0
    report = (tmp_path / 'a' / 'report.md').read_text()
    assert '| supply_drop |' not in report and '| 1.1 | internal_leak |' in report
    assert 'NRC' in capsys.readouterr().err


def test_7_a_latched_status_of_another_run_is_named_not_adopted(nrc, tmp_path):
    """Case 7 in the bag: the leftover ``waiting`` of deadbeef is recorded before the plant's
    run; the analysis takes the run the plant announced (every sample of it) and names the
    other - on 4df4187 it took deadbeef, left every state out as foreign and failed."""
    scen, trace, _ = nrc
    forged = {'state': 'waiting', 'run_id': FORGED}
    bag = write_run(tmp_path / 'run', scen, trace, run_id=RUN,
                    latched=[(topics.RUN_STATUS, STRING, cdr.encode_string(json.dumps(forged)))])
    run = load_run(bag, plot_points=None)
    assert run.run_id == RUN and run.timing['joined_samples'] == len(trace['t_s'])
    assert any('other run(s) (deadbeef: 1 status(es))' in w and 'analysing run a1a1a1a1' in w
               for w in run.warnings), run.warnings


def test_8_a_bag_holding_a_replayed_run_is_analysed_as_the_run_json_names(nrc, tmp_path):
    """Case 8 in the bag: an old run replayed into the new run's domain was recorded too (its
    statuses - more of them than the new run's - and its states, with its token).
    ``hydro-ftc run`` names its plant's run in run.json; the analysis keeps that run, leaves
    the old run's states out and says the bag holds another run - never adopting the other's
    id silently (on 4df4187: the old run's samples, rc 0, no word)."""
    scen, trace, _ = nrc
    from hydro_ftc.core.traffic import run_token
    old = [(topics.RUN_STATUS, STRING, cdr.encode_string(json.dumps(
        {'state': state, 'run_id': FORGED}))) for state in ['waiting'] + ['running'] * 5]
    row = [float(trace[f][0]) for f in topics.STATE_FIELDS]
    old += [(topics.STATE, 'std_msgs/msg/Float64MultiArray',
             cdr.encode_rows(topics.STATE_FIELDS, [row], batched=False,
                             token=run_token(FORGED)))] * 3
    bag = write_run(tmp_path / 'run', scen, trace, run_id=RUN, latched=old)
    (tmp_path / 'run' / 'run.json').write_text(json.dumps({'run_id': RUN}))
    run = load_run(bag, plot_points=None)
    assert run.run_id == RUN and run.timing['joined_samples'] == len(trace['t_s'])
    assert run.timing['topics'][topics.STATE]['foreign_messages'] == 3
    assert any('deadbeef: 6 status(es)' in w and 'named in run.json' in w
               for w in run.warnings), run.warnings
