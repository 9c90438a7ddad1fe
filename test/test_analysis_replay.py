"""hydro-ftc replay: the detector re-run over a bag's recorded states.

What the replay must equal:
* with the recorded parameters: the recorded I_m, sample for sample;
* with other ``detector.*`` settings: simulate() with those settings. Exact for the NRC (the
  loop never reads I_m); for the FTC, whose adaptation starts when I_m rises, exact for the first
  detection in these runs (the states differ only after the recorded alarm);
* with other ``design.*`` settings: a core Detector with those settings run over the
  simulator's recorded states (simulate() would also change the controller). In particular
  design.delta_q enters only the control law (k3s2), so the replayed alarms do not move.
"""
import json

import numpy as np
import pytest

from analysis_helpers import cli, write_run
from detector_oracle import oracle_first_detection
from hydro_ftc.analysis import replay
from hydro_ftc.analysis.trace_from_bag import load_run
from hydro_ftc.core.params import ParameterError, load_scenario, with_overrides
from hydro_ftc.core.simulator import simulate


@pytest.fixture(scope='module')
def recorded(scenarios_dir, tmp_path_factory):
    base = with_overrides(load_scenario(scenarios_dir / 'case1.yaml'),
                          {'sim.duration_s': 2.5, 'fault.t_f_s': 1.5})
    root = tmp_path_factory.mktemp('replay')
    out = {}
    for ctl in ('nrc', 'ftc'):
        scen = with_overrides(base, {'design.controller': ctl})
        trace, metrics = simulate(scen)
        out[ctl] = (scen, trace, metrics, write_run(root / ctl, scen, trace))
    return out


def _detector_over_states(scen, trace):
    """First detection over the given states by the numpy oracle of (39), (42), (45)
    (test/detector_oracle.py: not the project's Detector, which replay runs)."""
    assert not trace['no_decision'].any()     # one bound (42) from the first sample
    return oracle_first_detection(scen, trace)


@pytest.mark.parametrize('ctl', ['nrc', 'ftc'])
def test_recorded_parameters_reproduce_the_recording(recorded, ctl):
    scen, _, metrics, bag = recorded[ctl]
    run = load_run(bag, keep_trace=True)
    result = replay.replay_detector(run.trace, run.scenario, {})
    assert result['recorded_params']['samples_differing_from_recorded'] == 0
    assert result['recorded']['first_detection_s'] == metrics['first_detection_s']
    assert result['recorded_params']['transitions'] == result['recorded']['transitions']


@pytest.mark.parametrize('persistence', [0.02, 0.05])
@pytest.mark.parametrize('ctl', ['nrc', 'ftc'])
def test_persistence_matches_simulation(recorded, ctl, persistence):
    scen, _, metrics, bag = recorded[ctl]
    run = load_run(bag, keep_trace=True)
    ov = {'detector.persistence_s': persistence}
    result = replay.replay_detector(run.trace, run.scenario, ov)
    trace2, sim2 = simulate(with_overrides(scen, ov))
    assert sim2['first_detection_s'] > metrics['first_detection_s']   # it did change
    assert result['replay']['first_detection_s'] == sim2['first_detection_s']
    assert result['replay']['alarm_time_before_fault_s'] == sim2['alarm_time_before_fault_s']
    if ctl == 'nrc':  # the loop never reads I_m: identical states, identical detector output
        assert result['replay']['transitions'] == [
            {'t_s': t, 'i_m': f} for t, f in replay.transitions_of(trace2)]
        assert result['replay']['alarm_time_total_s'] == sim2['alarm_time_total_s']


@pytest.mark.parametrize('overrides, moves', [({'design.delta_q': 8000.0}, False),
                                              ({'design.eps3': 3.0e5}, True),
                                              ({'design.eps2': 3.0e5}, True)])
def test_design_keys_match_detector_over_recorded_states(recorded, overrides, moves):
    scen, trace, metrics, bag = recorded['ftc']
    run = load_run(bag, keep_trace=True)
    result = replay.replay_detector(run.trace, run.scenario, overrides)
    expected = _detector_over_states(with_overrides(scen, overrides), trace)
    assert result['replay']['first_detection_s'] == expected
    assert (expected != metrics['first_detection_s']) == moves


def test_only_detector_and_design_keys():
    with pytest.raises(ParameterError, match='detector'):
        replay.parse_overrides(['plant.m_kg=30'])
    with pytest.raises(ParameterError, match='not a hydro_ftc parameter'):
        replay.parse_overrides(['detector.persistance_s=0.1'])
    assert replay.parse_overrides(['detector.persistence_s=1', 'design.delta_q=8000']) == \
        {'detector.persistence_s': 1.0, 'design.delta_q': 8000.0}


def test_out_of_range_value_rejected(recorded):
    scen, trace, _, _ = recorded['ftc']
    with pytest.raises(ParameterError, match='persistence_s'):
        replay.replay_detector(trace, scen, {'detector.persistence_s': -1.0})


def test_replay_cli(recorded, tmp_path):
    _, _, _, bag = recorded['nrc']
    out = tmp_path / 'r.json'
    proc = cli(['replay', str(bag), '--set', 'detector.persistence_s=0.02',
                    '--json', str(out)])
    assert proc.returncode == 0, proc.stderr
    assert 'first_detection_s' in proc.stdout
    data = json.loads(out.read_text())
    assert data['overrides'] == {'detector.persistence_s': 0.02}
    assert data['replay']['first_detection_s'] > data['recorded']['first_detection_s']
    bad = cli(['replay', str(bag), '--set', 'plant.m_kg=3'])
    assert bad.returncode == 2 and 'detector.*' in bad.stderr


def test_transitions_of():
    trace = {'t_s': np.arange(5) * 0.1, 'i_m': np.array([0, 1, 1, 0, 1.0])}
    assert replay.transitions_of(trace) == [(0.1, True), (pytest.approx(0.3), False),
                                            (0.4, True)]


def test_replay_takes_failsafe_episodes_and_clears_from_the_recording(recorded):
    """A recording with a fail-safe episode in its truth and a /detector/clear: the replay with
    the recorded parameters reproduces it (on main 47d9135 the replay knew neither: it alarmed
    in the episode and kept the cleared alarm latched)."""
    from hydro_ftc.core.engine import DetectorStage
    from hydro_ftc.core.topics import STATE_RECORD

    scen, trace, _, _ = recorded['ftc']
    trace = {k: np.array(v, dtype=float) for k, v in trace.items()}
    k = trace['sample']
    episode = (k >= 600) & (k < 700)
    trace['failsafe'] = np.where(episode, 1.0, 0.0)
    trace['held_command_sample'] = np.where(episode, -1.0, k - 1)
    trace['y_m'] = np.where(episode, trace['y_m'] + 0.01, trace['y_m'])  # the loop ran open
    stage = DetectorStage(scen)             # the "run": the node's stage, a clear at 2.0 s
    rows = []
    for i in range(len(k)):
        if k[i] == 2000:
            stage.clear()
        rows.append(stage.update(STATE_RECORD.record(*[trace[f][i] for f in STATE_RECORD.fields])))
    for f in ('v3', 'vr', 'i_m', 'residual', 'raw_violation', 'no_decision'):
        trace[f] = np.array([getattr(r, f) for r in rows])
    assert trace['no_decision'][episode].all() and not trace['i_m'][episode].any()
    assert trace['i_m'][k == 1999] == 1.0 and trace['i_m'][k == 2000] == 0.0
    del trace['held_command_sample']        # a bag from before the field: truth only
    outputs, transitions = replay.run_detector(trace, scen)
    for f in ('v3', 'vr', 'i_m', 'no_decision'):
        np.testing.assert_array_equal(outputs[f], trace[f], err_msg=f)
    assert transitions == replay.transitions_of(trace)


def test_replay_reruns_the_isolation_stage_with_isolation_overrides(recorded, tmp_path):
    """``--set isolation.*`` (b2412ef refused it: "only detector.* and design.*"): the replay
    with the recorded parameters reproduces the recorded isolation decision and its time, in
    memory and streamed from the bag; a flow threshold no leak reaches isolates nothing, and
    I_m does not move (it does not depend on the isolation stage)."""
    scen, trace, _, bag = recorded['ftc']
    res = replay.replay_detector(trace, scen, {'isolation.min_flow_lpm': 1000.0})
    assert res['recorded']['isolated_class'] not in (None, 'none')
    for key in replay.ISOLATION_KEYS:
        assert res['recorded_params'][key] == res['recorded'][key], key
    assert res['replay']['isolated_class'] == 'none'
    assert res['replay']['isolation_time_s'] is None
    assert res['replay']['first_detection_s'] == res['recorded']['first_detection_s']
    out = tmp_path / 'r.json'
    proc = cli(['replay', str(bag), '--set', 'isolation.min_flow_lpm=1000', '--json', str(out)])
    assert proc.returncode == 0, proc.stderr
    assert 'isolated_class' in proc.stdout and 'isolation_time_s' in proc.stdout
    data = json.loads(out.read_text())
    for key in replay.ISOLATION_KEYS:
        assert data['recorded_params'][key] == data['recorded'][key] == res['recorded'][key]
    assert data['replay']['isolated_class'] == 'none'
    bad = cli(['replay', str(bag), '--set', 'isolation.min_flow_lpm=-1'])
    assert bad.returncode == 2 and 'isolation.min_flow_lpm' in bad.stderr, bad.stderr
