"""hydro-ftc analyze / compare: a bag made from a simulate() trace gives the simulator's
metrics."""
import json

import numpy as np
import pytest

from analysis_helpers import (STATE_TO_COMMAND_NS, STATE_TO_STATUS_NS, assert_metrics_equal,
                              cli, write_run)
from detector_oracle import trace_metrics_oracle
from hydro_ftc.core import topics
from hydro_ftc.analysis import analyze, compare
from hydro_ftc.analysis.trace_from_bag import BagContentError, load_run
from hydro_ftc.core.metrics import TRACE_FIELDS
from hydro_ftc.core.params import load_scenario, with_overrides
from hydro_ftc.core.simulator import simulate

SIM_ONLY = ('wall_seconds', 'scenario')   # keys that legitimately differ (wall clock, run name)


@pytest.fixture(scope='module')
def sims(scenarios_dir):
    base = with_overrides(load_scenario(scenarios_dir / 'case1.yaml'),
                          {'sim.duration_s': 3.0, 'fault.t_f_s': 1.5})
    out = {}
    for ctl in ('ftc', 'nrc'):
        scen = with_overrides(base, {'design.controller': ctl})
        trace, metrics = simulate(scen)
        out[ctl] = (scen, trace, metrics)
    return out


@pytest.fixture(scope='module')
def runs(sims, tmp_path_factory):
    root = tmp_path_factory.mktemp('runs')
    return {ctl: write_run(root / ctl, scen, trace) for ctl, (scen, trace, _) in sims.items()}


def _keys(metrics):
    return [k for k in metrics if k not in SIM_ONLY]


def test_trace_equals_simulator_trace(sims, runs):
    scen, trace, _ = sims['ftc']
    run = load_run(runs['ftc'], keep_trace=True)
    assert run.params_path == runs['ftc'].parent / 'params.yaml'
    assert run.scenario.flat() == scen.flat()
    assert set(run.trace) == set(TRACE_FIELDS)
    for name in TRACE_FIELDS:
        np.testing.assert_array_equal(run.trace[name], trace[name], err_msg=name)
    assert run.warnings == []
    assert run.has_truth and run.onset_s == scen.fault.t_f_s


def test_metrics_equal_simulator(sims, runs):
    for ctl, (_, _, metrics) in sims.items():
        run = load_run(runs[ctl])
        assert_metrics_equal(metrics, run.metrics(), _keys(metrics), rel=0.0)


@pytest.mark.parametrize('ctl', ['ftc', 'nrc'])
def test_bag_metrics_equal_a_numpy_computation_on_the_simulator_trace(sims, runs, ctl):
    """The bag's metrics (MetricsAccumulator over the streamed bag) against numpy masks of
    simulate()'s trace (test/detector_oracle.py), not against MetricsAccumulator again."""
    scen, trace, _ = sims[ctl]
    got = load_run(runs[ctl]).metrics()
    want = trace_metrics_oracle(trace, scen.fault.t_f_s, scen.sim.control_period_s)
    assert want['first_detection_s'] is not None and want['alarm_time_before_fault_s'] == 0.0
    for key, value in want.items():
        if isinstance(value, float):
            assert got[key] == pytest.approx(value, rel=1e-12, abs=1e-15), key
        else:
            assert got[key] == value, key


def test_timing_of_synthetic_bag(sims, runs):
    scen = sims['ftc'][0]
    timing = load_run(runs['ftc']).timing
    n = scen.n_samples
    batch = topics.DEFAULT_BATCH
    for topic in (topics.STATE, topics.COMMAND, topics.CONTROLLER_STATUS,
                  topics.DETECTOR_STATUS, topics.PLANT_TRUTH):
        st = timing['topics'][topic]
        batched = topic in topics.BATCHED_TOPICS
        assert (st['rows'], st['missing'], st['out_of_order'], st['duplicates']) == \
            (n, 0, 0, 0), topic
        assert st['batched'] == batched
        assert st['messages'] == (-(-n // batch) if batched else n), topic
        assert st['log_period']['median_s'] == pytest.approx(1e-3 * (batch if batched else 1))
        assert st['log_jitter']['max_s'] == pytest.approx(0.0, abs=1e-12)
    # a batch's log time is that of its last row: no loop latency for batched topics
    assert topics.CONTROLLER_STATUS not in timing['latency_from_state']
    lat = timing['state_to_command_latency']
    for key in ('median_s', 'p99_s', 'max_s', 'min_s'):
        assert lat[key] == pytest.approx(STATE_TO_COMMAND_NS * 1e-9, abs=1e-12)
    assert timing['latency_from_state'][topics.DETECTOR_STATUS]['median_s'] == \
        pytest.approx(STATE_TO_STATUS_NS * 1e-9, abs=1e-12)


def test_gaps_and_join(sims, tmp_path):
    scen, trace, _ = sims['ftc']
    bag = write_run(tmp_path / 'lossy', scen, trace,
                    drop={topics.DETECTOR_STATUS: {10, 11, 12}, topics.COMMAND: {20}})
    run = load_run(bag, keep_trace=True)
    st = run.timing['topics'][topics.DETECTOR_STATUS]
    assert st['missing'] == 3 and st['missing_first'] == [10, 11, 12]
    assert st['log_period']['max_s'] == pytest.approx(4e-3)
    assert run.timing['topics'][topics.COMMAND]['missing_first'] == [20]
    assert run.timing['state_to_command_latency']['count'] == scen.n_samples - 1
    # the trace holds the samples present in every required topic
    assert len(run.trace['sample']) == scen.n_samples - 3
    assert 10 not in run.trace['sample'] and np.isnan(
        run.trace['u_v'][run.trace['sample'] == 20]).all()


def test_rows_recorded_after_their_sample_was_joined_are_counted_not_dropped_silently(
        sims, tmp_path, monkeypatch):
    """Detector statuses of samples 100-109 recorded after the run's last sample (a recorder
    that got them seconds late): their samples were joined without them (no row: the rows need
    a detector status), the late rows are left out - the chunks stay in sample order - and
    counted, with a warning (on main 8408267 they vanished without a word). The join's block
    and margin are scaled down to the 3000-sample bag (20,000 messages / 2000 samples)."""
    from hydro_ftc.analysis import trace_from_bag
    monkeypatch.setattr(trace_from_bag, 'BLOCK', 100)
    monkeypatch.setattr(trace_from_bag, 'JOIN_MARGIN', 200)
    scen, trace, _ = sims['ftc']
    late = set(range(100, 110))
    run = load_run(write_run(tmp_path / 'late', scen, trace,
                             late={topics.DETECTOR_STATUS: late}), keep_trace=True)
    assert run.timing['late_rows'] == {topics.DETECTOR_STATUS: 10}
    assert len(run.trace['sample']) == scen.n_samples - 10
    assert not np.isin(run.trace['sample'], sorted(late)).any()
    assert (np.diff(run.trace['sample']) > 0).all()
    assert any(f'{topics.DETECTOR_STATUS}: 10 row(s) recorded more than 200 samples' in w
               for w in run.warnings), run.warnings
    assert run.timing['topics'][topics.DETECTOR_STATUS]['missing'] == 0   # they are in the bag


def test_missing_topic_is_an_error(sims, tmp_path):
    scen, trace, _ = sims['ftc']
    bag = write_run(tmp_path / 'nodet', scen, trace,
                    drop={topics.DETECTOR_STATUS: set(range(scen.n_samples))})
    with pytest.raises(BagContentError, match='detector_status'):
        load_run(bag)
    assert analyze.main([str(bag), '--out', str(tmp_path / 'o')]) == 2


def test_analyze_cli_writes_metrics_figures_report(sims, runs):
    import matplotlib.image
    scen, trace, metrics = sims['ftc']
    proc = cli(['analyze', str(runs['ftc'])])
    assert proc.returncode == 0, proc.stderr
    out = runs['ftc'].parent / 'report'
    written = json.loads((out / 'metrics.json').read_text())
    assert_metrics_equal(metrics, written, _keys(metrics), rel=0.0)
    assert written['timing']['topics'][topics.STATE]['missing'] == 0
    assert written['fault_flag_transitions'][-1]['i_m'] is True
    for name in ('tracking.png', 'input.png', 'detection_ftc.png', 'theta_ftc.png',
                 'leakage_ftc.png'):
        img = matplotlib.image.imread(out / name)   # a real image, not a blank one
        assert img.ndim == 3 and min(img.shape[:2]) >= 200 and np.ptp(img[..., :3]) > 0.5, name
    md = (out / 'report.md').read_text()
    assert 'Loop timing' in md
    # the verdict states the detection read from the trace (numpy, not the metrics code)
    want = trace_metrics_oracle(trace, scen.fault.t_f_s, scen.sim.control_period_s)
    assert f"detected at {want['first_detection_s']:.3f} s, {want['detection_delay_s']:.3f} s " \
        f"after the onset at {scen.fault.t_f_s:.3f} s" in md


def test_compare(sims, runs, tmp_path):
    out = tmp_path / 'cmp'
    assert compare.main([str(runs['nrc']), str(runs['ftc']), '--out', str(out)]) == 0
    written = json.loads((out / 'metrics.json').read_text())
    assert set(written) == {'NRC', 'FTC'}
    for ctl in ('nrc', 'ftc'):
        m = sims[ctl][2]
        assert_metrics_equal(m, written[ctl.upper()], _keys(m), rel=0.0)
    md = (out / 'report.md').read_text()
    assert '| metric | NRC | FTC |' in md
    assert (out / 'detection_nrc.png').exists() and (out / 'detection_ftc.png').exists()


def test_without_params_file_uses_defaults_with_warning(sims, tmp_path):
    scen, trace, _ = sims['ftc']
    bag = write_run(tmp_path / 'np', scen, trace)
    (bag.parent / 'params.yaml').unlink()
    with pytest.warns(UserWarning, match='params.yaml'):
        run = load_run(bag)
    assert run.params_path is None and run.warnings


def test_partial_batches_and_a_gap_inside_a_batch(sims, tmp_path):
    """batch 7 over 3000 samples: the last message holds 4 rows; a dropped row is missing."""
    scen, trace, metrics = sims['nrc']
    full = load_run(write_run(tmp_path / 'b7', scen, trace, batch=7), keep_trace=True)
    for name in TRACE_FIELDS:
        np.testing.assert_array_equal(full.trace[name], trace[name], err_msg=name)
    assert_metrics_equal(metrics, full.metrics(), _keys(metrics), rel=0.0)
    st = full.timing['topics'][topics.PLANT_TRUTH]
    n = scen.n_samples
    assert (st['messages'], st['rows'], st['missing']) == (-(-n // 7), n, 0)
    assert st['log_jitter']['max_s'] == pytest.approx(0.0, abs=1e-12)
    lossy = load_run(write_run(tmp_path / 'b7gap', scen, trace, batch=7,
                               drop={topics.CONTROLLER_STATUS: {15}}), keep_trace=True)
    st = lossy.timing['topics'][topics.CONTROLLER_STATUS]
    assert (st['rows'], st['missing'], st['missing_first']) == (n - 1, 1, [15])
    # the sample stays a row (the detector decided on it); its controller fields are missing
    # but for the tracking error, rebuilt from the state and the reference
    assert len(lossy.trace['sample']) == n and lossy.timing['rows_without_controller_status'] == 1
    assert np.isnan(lossy.trace['theta_hat'][15]) and np.isnan(lossy.trace['u_unsat_v'][15])
    assert lossy.trace['z1_m'][15] == trace['z1_m'][15]
    assert lossy.trace['y_ref_m'][15] == trace['y_ref_m'][15]


def test_a_fail_safe_episode_without_controller_status_stays_in_the_z1_metrics(sims, tmp_path):
    """A realtime run whose controller was stopped: the plant ran in fail-safe, the detector
    decided on every state, the controller published no status for 300 samples. The tracking
    error of those samples is the actuator's: rebuilt from the state (z1 = y - x_1d, (24)), it
    equals the simulator's, and every z1 metric equals the complete run's; a warning says how
    many samples had no controller status. (Before, the samples were no rows at all: the RMS
    and the maximum of z1 left the episode out.)"""
    scen, trace, metrics = sims['ftc']
    gap = set(range(1100, 1400))         # inside the window [1 s, T_f = 1.5 s)
    run = load_run(write_run(tmp_path / 'stopped', scen, trace,
                             drop={topics.CONTROLLER_STATUS: gap}), keep_trace=True)
    assert len(run.trace['sample']) == scen.n_samples
    rows = np.isin(run.trace['sample'], sorted(gap))
    np.testing.assert_array_equal(run.trace['z1_m'], trace['z1_m'])
    np.testing.assert_array_equal(run.trace['y_ref_m'], trace['y_ref_m'])
    assert np.isnan(run.trace['theta_hat'][rows]).all()
    got = run.metrics()
    z1_keys = [k for k in metrics if 'z1' in k]
    assert len(z1_keys) == 4
    assert_metrics_equal(metrics, got, z1_keys, rel=0.0)
    assert_metrics_equal(metrics, got, _keys(metrics), rel=0.0)
    assert run.timing['rows_without_controller_status'] == len(gap)
    assert any('none for 300 of the' in w and 'rebuilt from the state' in w
               for w in run.warnings), run.warnings
    # leaving the samples out (the join before) gives another RMS: the test can tell
    z1 = np.asarray(trace['z1_m'])
    t = np.asarray(trace['t_s'])
    window = (t >= 1.0) & (t < scen.fault.t_f_s)
    kept = window & ~np.isin(np.arange(len(t)), sorted(gap))
    assert np.sqrt(np.mean(z1[kept] ** 2)) != pytest.approx(got['rms_z1_m_1_to_tf'], rel=1e-6)
