"""`hydro-ftc replay` with the recorded parameters reproduces a realtime graph run sample for
sample - through a fail-safe episode (controller SIGSTOP 0.35 s), a data gap (plant SIGSTOP
0.35 s), a live injection and a clear - because the detector node, the offline loop and the
replay run one detector stage (hydro_ftc.core.engine.detector_step) whose "no decision"
evidence travels in the recorded state stream (held_command_sample) and truth (failsafe), and
because the replay is fed the states the detector node processed (every recorded state with a
recorded detector status, :func:`hydro_ftc.analysis.replay.load_detector_inputs`).

On main 47d9135 the replay had its own gap rule and no fail-safe rule: it differed from such a
recording in thousands of samples and raised alarms the run never had. On main ebe8f36 it was fed
the analysis trace, which has no row where the stopped controller published no status: the
isolation stage skipped states the node's had filtered, and with 4 MiB socket buffers the
replayed fault_class differed in 202-398 samples from t = 3.89-3.93 s (2 of 2 runs, twice in CI;
test/test_replay_detector_inputs.py reproduces it offline)."""

import numpy as np
import pytest

from graph_support import node_pid, run_graph, stop_for, wait_for
from hydro_ftc.analysis import replay
from hydro_ftc.analysis.trace_from_bag import load_run

pytestmark = pytest.mark.slow  # a 9 s realtime run with recording (graph: conftest.py)

INPUTS = ('held_command_sample', 'failsafe', 'y_m', 'v_mps', 'p1_pa', 'p2_pa', 'xv_a')


def first_difference(field, rows, outputs, differ, around=3):
    """The first differing sample of ``field`` with its neighbours: sample, t, the gap before
    it, the detector's inputs, whether the controller published a status for it, recorded and
    replayed value (the failure message)."""
    i = int(differ[0])
    k = rows['sample']
    lines = [f'{field}: replay differs from the recording in {differ.size} samples, first at '
             f'sample {int(k[i])} (t = {rows["t_s"][i]:.4f} s); rows around it:']
    for j in range(max(0, i - around), min(len(k), i + around + 1)):
        gap = int(k[j] - k[j - 1] - 1) if j > 0 else 0
        ins = ' '.join(f'{f}={rows[f][j]:.6g}' for f in INPUTS if f in rows)
        ins += ' controller_status=' + ('yes' if np.isfinite(rows['theta_hat'][j]) else 'no')
        lines.append(f'  {"*" if j == i else " "} k={int(k[j])} gap_before={gap} {ins} '
                     f'recorded={rows[field][j]:.9g} replayed={outputs[field][j]:.9g}')
    return '\n'.join(lines)


def trigger_clients(node, services, timeout_s=120.0):
    """std_srvs/Trigger clients of ``services``, each service found (discovery is done before
    the run needs them: found only when called, under load a service was found after the 9 s
    run had ended)."""
    from std_srvs.srv import Trigger
    clients = {s: node.create_client(Trigger, s) for s in services}
    for s, client in clients.items():
        assert client.wait_for_service(timeout_sec=timeout_s), s
    return clients


def call_trigger(client, service):
    from std_srvs.srv import Trigger
    future = client.call_async(Trigger.Request())
    assert wait_for(future.done, 60.0, poll_s=0.005), service
    return future.result()


def test_replay_reproduces_a_realtime_run_with_failsafe_gap_injection_and_clear(tmp_path, probe):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    def reached(n):
        return wait_for(lambda: probe.latest_sample() > n, poll_s=0.005)

    def episodes(graph):
        client = AsyncParameterClient(probe.node, '/plant')
        assert client.wait_for_services(timeout_sec=120.0)
        clear = trigger_clients(probe.node, ('/plant/clear_fault', '/detector/clear'))
        assert reached(2000)
        stop_for(node_pid('controller', graph.out), 0.35)        # fail-safe episode
        assert reached(3500)
        stop_for(node_pid('plant', graph.out), 0.35)             # a gap in the samples
        assert reached(5000)
        future = client.set_parameters([Parameter('fault.ct', value=4.5e-7)])
        assert wait_for(future.done, 60.0, poll_s=0.005) and \
            future.result().results[0].successful
        # the clear well before the end (9000): service discovery under load takes a while
        assert reached(6500)
        for service, trigger in clear.items():
            assert call_trigger(trigger, service).success
    out = run_graph(tmp_path, 'fault_free.yaml', {'sim.duration_s': 9.0}, 'ff', '--mode',
                    'realtime', probe=probe, record=True, during=episodes,
                    samples=lambda run: 0).out    # exit 0, the probe saw the run 'done'

    run = load_run(out / 'bag', keep_trace=True)
    trace = run.trace
    k = trace['sample']
    # the run has what the test is about
    assert np.diff(k).max() >= 300, 'no gap in the recorded samples'
    failsafe = np.nan_to_num(trace['failsafe'])
    assert failsafe.sum() >= 100, 'no fail-safe episode'
    held = trace['held_command_sample']
    assert (held[failsafe > 0.5] == -1.0).all()
    ct = np.nan_to_num(trace['ct_true'])
    assert ct.max() == 4.5e-7 and ct[-1] == 0.0, 'no live injection and clear'
    i_m = trace['i_m']
    t = trace['t_s']
    rec_ok = np.isfinite(i_m)
    assert (i_m[rec_ok & (t > 5.0)] > 0.5).any(), 'the injection was not detected'
    # the clear drops I_m (the FTC transient right after it may raise it again)
    assert (np.diff(i_m[rec_ok]) < 0).any(), 'the clear did not clear'

    # the replay's rows: the states the detector processed (the fail-safe episode included,
    # where the stopped controller published no status)
    inputs = replay.load_detector_inputs(out / 'bag')
    rows = inputs.trace
    outputs, _ = replay.run_detector(rows, inputs.scenario)
    ok = np.isfinite(rows['i_m']) & np.isfinite(rows['v3'])
    assert ok.sum() >= 0.9 * len(rows['sample'])
    sel = {f: v[ok] for f, v in rows.items()}
    got = {f: v[ok] for f, v in outputs.items()}
    for field in ('i_m', 'no_decision', 'raw_violation', 'fault_class'):
        differ = np.flatnonzero(got[field] != sel[field])
        assert differ.size == 0, first_difference(field, sel, got, differ)
    for field in ('v3', 'vr', 'residual'):
        np.testing.assert_allclose(got[field], sel[field], rtol=1e-12, atol=0.0,
                                   err_msg=f'{field}: replay != recording')
    assert (sel['no_decision'] > 0.5).sum() >= 300     # the episodes were no decision
    result, _ = replay.replay_bag(out / 'bag', {})
    assert result['recorded_params']['samples_differing_from_recorded'] == 0
    assert result['recorded_params']['outputs_differing_from_recorded'] == dict.fromkeys(
        replay.COMPARED_OUTPUTS, 0)
    assert result['recorded_params']['transitions'] == result['recorded']['transitions']
    for key in replay.ISOLATION_KEYS:
        assert result['recorded_params'][key] == result['recorded'][key], key
