"""The detector replay is fed the states the detector node processed - every recorded state with
a recorded detector status - and so reproduces the recording under any timing of the run.

A realtime run whose controller is stopped (the plant's watchdog holds the fail-safe) has
states and detector statuses but no controller status for those samples. The analysis trace
(:func:`hydro_ftc.analysis.trace_from_bag.load_run`) joins state, controller status and detector
status (until main 8408267; now state and detector status, as the replay), so on main
ebe8f36 the replay, fed that trace, skipped the episode: the detector's
outputs still agreed (outside the envelope either way), but the isolation stage (its state-variable
filters and least-squares sums, hydro_ftc.core.isolation) had filtered states the replay never
saw, and the replayed ``fault_class`` differed from the recorded one from then on (the realtime
graph test with 4 MiB socket buffers: 202-398 samples from t = 3.89-3.93 s; here 373).
"""
import numpy as np
import pytest

from analysis_helpers import write_run
from hydro_ftc.analysis import replay
from hydro_ftc.analysis.trace_from_bag import load_run
from hydro_ftc.core.engine import DetectorStage
from hydro_ftc.core.params import load_scenario, with_overrides
from hydro_ftc.core.simulator import simulate
from hydro_ftc.core.topics import (COMMAND, CONTROLLER_STATUS, DETECTOR_STATUS, PLANT_TRUTH,
                                   STATE, STATE_RECORD)

OUTPUTS = ('v3', 'vr', 'i_m', 'residual', 'raw_violation', 'no_decision', 'fault_class')
STOPPED = (1600, 1900)   # controller stopped: fail-safe, no controller status or command
GAP = (2100, 2150)       # plant stopped: no state, truth or detector status
CLEAR_AT = 2300          # /detector/clear before this sample
UNSEEN = (1421, 1449)    # states the recorder got and the detector did not (lost, or rejected
                         # as late): no detector status - a gap for the node


@pytest.fixture(scope='module')
def recording(scenarios_dir, tmp_path_factory):
    """A bag as a realtime run with a stopped controller, a gap and a clear records it: the
    detector statuses are those of the node's stage (DetectorStage) run over the states it
    received, in the order it received them."""
    scen = with_overrides(load_scenario(scenarios_dir / 'case1.yaml'),
                          {'sim.duration_s': 2.5, 'fault.t_f_s': 1.5,
                           'design.controller': 'ftc'})
    trace, _ = simulate(scen)
    trace = {k: np.array(v, dtype=float) for k, v in trace.items()}
    k = trace['sample']
    stopped = (k >= STOPPED[0]) & (k < STOPPED[1])
    gap = (k >= GAP[0]) & (k < GAP[1])
    unseen = (k >= UNSEEN[0]) & (k < UNSEEN[1])
    trace['failsafe'] = np.where(stopped, 1.0, 0.0)
    trace['held_command_sample'] = np.where(stopped, -1.0, k - 1)
    stage = DetectorStage(scen)  # the node
    out = {f: np.zeros(len(k)) for f in OUTPUTS}
    for i in np.flatnonzero(~gap & ~unseen):
        if k[i] == CLEAR_AT:
            stage.clear()
        rec = stage.update(STATE_RECORD.record(*[trace[f][i] for f in STATE_RECORD.fields]))
        for f in OUTPUTS:
            out[f][i] = getattr(rec, f)
    trace.update(out)
    drop = {CONTROLLER_STATUS: set(np.flatnonzero(stopped)),
            COMMAND: set(np.flatnonzero(stopped))}
    for topic in (STATE, DETECTOR_STATUS, PLANT_TRUTH):
        drop[topic] = set(np.flatnonzero(gap))
    drop[DETECTOR_STATUS] |= set(np.flatnonzero(unseen))
    bag = write_run(tmp_path_factory.mktemp('inputs') / 'run', scen, trace, drop=drop)
    return scen, trace, stopped, gap | unseen, bag


def test_the_recording_has_what_the_test_is_about(recording):
    scen, trace, stopped, gap, _ = recording
    ok = ~gap
    assert trace['no_decision'][stopped].all()
    assert len(set(trace['fault_class'][ok])) > 1, 'the isolation decided nothing'
    k = trace['sample']
    assert trace['i_m'][k == CLEAR_AT - 1] == 1.0 and trace['i_m'][k == CLEAR_AT] == 0.0


def test_replay_equals_the_recording_through_a_stopped_controller_a_gap_and_a_clear(recording):
    scen, trace, stopped, gap, bag = recording
    result, _ = replay.replay_bag(bag, {})
    for key in replay.ISOLATION_KEYS:          # ebe8f36: 'none' against the recorded class
        assert result['recorded_params'][key] == result['recorded'][key], key
    assert result['recorded_params']['samples_differing_from_recorded'] == 0
    assert result['recorded_params']['outputs_differing_from_recorded'] == dict.fromkeys(
        replay.COMPARED_OUTPUTS, 0)

    run = replay.load_detector_inputs(bag)
    rows = run.trace
    np.testing.assert_array_equal(rows['sample'], trace['sample'][~gap])
    assert np.isnan(rows['theta_hat'][np.isin(rows['sample'], trace['sample'][stopped])]).all()
    outputs, transitions = replay.run_detector(rows, run.scenario)
    for f in OUTPUTS:
        np.testing.assert_array_equal(outputs[f], trace[f][~gap], err_msg=f)
    assert transitions == replay.transitions_of(rows)


def test_the_analysis_trace_is_the_detector_input(recording):
    """The analysis trace has the detector input's rows (on main 8408267 it left out the samples
    without a controller status, and the isolation stage run over it differed from the
    recording): the stopped controller's samples are rows, with their tracking error rebuilt
    from the state, and the detector run over the analysis trace reproduces the recording."""
    scen, trace, stopped, gap, bag = recording
    analysed = load_run(bag, keep_trace=True).trace
    np.testing.assert_array_equal(analysed['sample'], trace['sample'][~gap])
    np.testing.assert_array_equal(analysed['z1_m'], trace['z1_m'][~gap])
    outputs, _ = replay.run_detector(analysed, scen)
    differ = replay.outputs_differing(outputs, analysed)
    assert all(v.size == 0 for v in differ.values()), {k: v.size for k, v in differ.items()}


def test_held_command_sample_is_the_one_the_node_read():
    """The recorded state's held_command_sample decides; the truth's fail-safe flag only stands in
    for a bag recorded before the field existed."""
    trace = {'sample': np.array([0.0, 1.0, 2.0, 3.0]),
             'held_command_sample': np.array([-1.0, 0.0, np.nan, np.nan]),
             'failsafe': np.array([0.0, 1.0, 1.0, 0.0])}
    np.testing.assert_array_equal(replay.held_command_samples(trace), [-1.0, 0.0, -1.0, 2.0])


def test_outputs_differing_counts_only_recorded_rows():
    rec = {'i_m': np.array([0.0, 1.0, np.nan]), 'v3': np.array([1.0, 2.0, 3.0])}
    rep = {'i_m': np.array([0.0, 0.0, 1.0]), 'v3': np.array([1.0, 2.0 * (1 + 1e-13), 3.1])}
    differ = replay.outputs_differing(rep, rec)
    assert differ['i_m'].tolist() == [1]
    assert differ['v3'].tolist() == [2]
    assert set(differ) == {'i_m', 'v3'}
