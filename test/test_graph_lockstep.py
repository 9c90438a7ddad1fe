"""The node graph in lockstep equals the offline simulator sample for sample, is repeatable,
and a live fault injection through a parameter set is detected."""
import numpy as np
import pytest

from graph_support import run_graph, set_parameter
from hydro_ftc.core import topics
from hydro_ftc.core.params import load_scenario
from hydro_ftc.core.simulator import simulate


CASE1 = {'sim.duration_s': 2.0, 'fault.t_f_s': 1.0}
FAULT_FREE = {'sim.duration_s': 1.5}

# graph field -> (topic, simulator trace field)
COMPARED = {
    'y_m': (topics.STATE, 'y_m'), 'p1_pa': (topics.STATE, 'p1_pa'),
    'a_mps2': (topics.STATE, 'a_mps2'), 'xv_a': (topics.STATE, 'xv_a'),
    'u_v': (topics.COMMAND, 'u_v'),
    'z1_m': (topics.CONTROLLER_STATUS, 'z1_m'), 'z3_n': (topics.CONTROLLER_STATUS, 'z3_n'),
    'theta_hat': (topics.CONTROLLER_STATUS, 'theta_hat'),
    'u_unsat_v': (topics.CONTROLLER_STATUS, 'u_unsat_v'),
    'ftc_active': (topics.CONTROLLER_STATUS, 'ftc_active'),
    'v3': (topics.DETECTOR_STATUS, 'v3'), 'vr': (topics.DETECTOR_STATUS, 'vr'),
    'i_m': (topics.DETECTOR_STATUS, 'i_m'), 'residual': (topics.DETECTOR_STATUS, 'residual'),
    'q_leak_lpm': (topics.PLANT_TRUTH, 'q_leak_lpm'), 'eta': (topics.PLANT_TRUTH, 'eta'),
    'ct_true': (topics.PLANT_TRUTH, 'ct_true'),
}


def first_detection(t, i_m):
    i_m = np.asarray(i_m) > 0.5
    return float(t[np.argmax(i_m)]) if i_m.any() else None


def assert_equal_to_simulator(scenario, graph):
    ref, metrics = simulate(scenario)
    n = scenario.n_samples
    for field, (topic, ref_field) in COMPARED.items():
        got = graph[topic][field]
        assert len(got) == n
        np.testing.assert_allclose(got, ref[ref_field], rtol=1e-12, atol=0.0,
                                   err_msg=f'{field} differs from simulate()')
    t = graph[topics.STATE]['t_s']
    np.testing.assert_array_equal(t, ref['t_s'])
    assert first_detection(t, graph[topics.DETECTOR_STATUS]['i_m']) == \
        metrics['first_detection_s']
    return metrics


def test_noisy_sensors_graph_equals_simulator(tmp_path, probe, layout):
    """Measurement noise, quantisation and bias: the same seed gives the same noise in the
    plant node as offline, sample for sample."""
    noisy = dict(CASE1, **{'sensor.noise_y_m': 2e-6, 'sensor.noise_p1_pa': 3e3,
                           'sensor.noise_p2_pa': 3e3, 'sensor.noise_v_mps': 1e-3,
                           'sensor.quant_y_m': 1e-6, 'sensor.bias_p1_pa': 5e3,
                           'sensor.seed': 11})
    scenario, graph, _ = run_graph(tmp_path, 'case1.yaml', noisy, 'noisy', probe=probe,
                                   layout=layout)
    assert_equal_to_simulator(scenario, graph)
    y, y_true = graph[topics.STATE]['y_m'], graph[topics.PLANT_TRUTH]['y_true_m']
    assert np.std(y - y_true) > 1e-6   # the state carries the measurement, the truth the truth


def test_fault_free_equals_simulator(tmp_path, probe, layout):
    scenario, graph, run = run_graph(tmp_path, 'fault_free.yaml', FAULT_FREE, 'ff', probe=probe,
                                     layout=layout)
    assert run['exit_codes'] == {'controller': 0, 'detector': 0, 'plant': 0}
    # --cpus auto, lockstep: nothing pinned (pinned layouts measured slower, issue 15)
    assert run['cpu_affinity'] == {}
    metrics = assert_equal_to_simulator(scenario, graph)
    assert run['plant_summary']['samples'] == scenario.n_samples
    assert metrics['ct_true'] == 0.0


def test_case1_equals_simulator_and_is_repeatable(tmp_path, probe, layout):
    scenario, graph_a, _ = run_graph(tmp_path, 'case1.yaml', CASE1, 'c1a', probe=probe,
                                     layout=layout)
    metrics = assert_equal_to_simulator(scenario, graph_a)
    assert metrics['first_detection_s'] is not None  # the fault is detected
    assert metrics['first_detection_s'] >= CASE1['fault.t_f_s']
    _, graph_b, _ = run_graph(tmp_path, 'case1.yaml', CASE1, 'c1b', probe=probe, layout=layout)
    for topic, fields in graph_a.items():
        for field, values in fields.items():
            np.testing.assert_array_equal(values, graph_b[topic][field],
                                          err_msg=f'{topic} {field}: runs differ')


def test_live_fault_injection_is_detected(tmp_path, probe, layout):
    """What `ros2 param set /plant fault.ct 4.5e-7` does, during a fault-free run."""
    # 6 s: room for a probe that lags the lockstep graph by seconds on a loaded host
    scenario, graph, _ = run_graph(
        tmp_path, 'fault_free.yaml', {'sim.duration_s': 6.0, 'fault.t_f_s': 0.5}, 'live',
        layout=layout, record=True, probe=probe,
        during=lambda graph: set_parameter(probe, '/plant', 'fault.ct', 4.5e-7, after_sample=1500))
    scen_file = tmp_path / 'live.yaml'
    ct = graph[topics.PLANT_TRUTH]['ct_true']
    t = graph[topics.STATE]['t_s']
    assert ct[0] == 0.0 and ct[-1] == 4.5e-7
    t_set = float(t[np.argmax(ct > 0)])
    i_m = graph[topics.DETECTOR_STATUS]['i_m']
    assert not (i_m[t < t_set] > 0.5).any(), 'false alarm before the fault was injected'
    t_det = first_detection(t, i_m)
    assert t_det is not None and t_det >= t_set
    # the onset the plant applied is recorded: the sample in progress when the set arrived
    # (the file's T_f = 0.5 s is long past and no fault was active)
    truth = graph[topics.PLANT_TRUTH]
    k_on = int(np.argmax(ct > 0))
    onset = float(truth['t_f_s'][k_on])
    assert onset == pytest.approx(t[k_on - 1], abs=1e-12)
    assert (truth['t_f_s'][k_on:] == onset).all()
    assert truth['eta'][k_on - 1] == 0.0 and truth['eta'][k_on] > 0.0
    # ... and the whole run equals simulate() with that fault starting at that time
    offline = load_scenario(scen_file, {'fault.ct': 4.5e-7, 'fault.t_f_s': onset})
    ref, metrics = simulate(offline)
    for field, (topic, ref_field) in COMPARED.items():
        got, want = graph[topic][field], ref[ref_field]
        if field == 'ct_true':  # the truth row of the onset sample predates the set
            got, want = got[k_on:], want[k_on:]
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=0.0,
                                   err_msg=f'{field} differs from simulate(T_f = onset)')
    np.testing.assert_allclose(truth['fault_leak_lpm'], ref['fault_leak_lpm'], rtol=1e-12,
                               atol=0.0)
    assert t_det == metrics['first_detection_s']
    # the recorded bag analyses (ROS-free) to the metrics of simulate() with that onset
    from analysis_helpers import assert_metrics_equal
    from hydro_ftc.analysis.trace_from_bag import load_run
    bag_metrics = load_run(tmp_path / 'run_live' / 'bag').metrics()
    assert bag_metrics['detection_delay_s'] == pytest.approx(t_det - onset, abs=1e-9)
    assert bag_metrics['alarm_time_before_fault_s'] == 0.0
    assert bag_metrics['ct_true'] == 4.5e-7 and bag_metrics['max_fault_leak_flow_lpm'] > 1.0
    assert_metrics_equal(bag_metrics, metrics, rel=1e-9, keys=[
        k for k in metrics if k not in ('wall_seconds', 'scenario', 'controller')])
    # ... and to numpy masks of that simulate() trace (not MetricsAccumulator on both sides)
    from detector_oracle import trace_metrics_oracle
    want = trace_metrics_oracle(ref, onset, scenario.sim.control_period_s)
    assert want['detection_delay_s'] == pytest.approx(t_det - onset, abs=1e-9)
    for key, value in want.items():
        assert bag_metrics[key] == (pytest.approx(value, rel=1e-9, abs=1e-12)
                                    if isinstance(value, float) else value), key
    # the FTC adapts once the flag is up
    assert graph[topics.CONTROLLER_STATUS]['theta_hat'][-1] > 0.0


def test_an_outside_state_subscriber_gets_every_sample_once_and_the_run_stays_equal(
        tmp_path, probe):
    """Lockstep's default layout (the loop composed, intra-process delivery on): the probe, a
    subscriber of /hydro/state, /hydro/command and /hydro/detector_status outside the process
    that joined before the start, gets every sample of each exactly once, equal to simulate():
    those topics went to DDS from their first sample, and the hosted nodes took them from DDS
    (none from the bus, none twice, nothing rejected)."""
    scenario, graph, run = run_graph(tmp_path, 'case1.yaml', CASE1, 'outside', probe=probe)
    assert run['layout'] == 'loop' and run['use_intra_process_comms'] is True
    n = scenario.n_samples
    for topic in (topics.STATE, topics.COMMAND, topics.DETECTOR_STATUS):
        samples = [int(r[0]) for r in probe.rows[topic]]
        assert samples == list(range(n)), f'{topic}: {len(samples)} rows for {n} samples'
    assert_equal_to_simulator(scenario, graph)
    plant = run['plant_summary']['intra_process']
    ctl = run['node_summaries']['controller']['intra_process']
    det = run['node_summaries']['detector']['intra_process']
    for topic, pub, readers in ((topics.STATE, plant, (ctl, det)), (topics.COMMAND, ctl, (plant,)),
                                (topics.DETECTOR_STATUS, det, (ctl,))):
        assert pub[topic] == {'published': n, 'sent_to_dds': n}, (topic, pub[topic])
        for reader in readers:
            assert reader[topic] == {'delivered': 0, 'from_dds': n}, (topic, reader[topic])
    for name in ('controller', 'detector'):
        assert run['node_summaries'][name]['rejected_inputs'] == {}, run['node_summaries'][name]
