"""The graph under hostile input and dead peers (issue #8): malformed or poisoned messages are
rejected and counted, never integrated; no callback kills a node; the plant's command watchdog
holds the fail-safe when the controller dies and releases it when commands resume; the
followers report STALE when states stop; Ctrl-C ends hand-started nodes cleanly."""
import math
import signal
import threading
import time

import numpy as np
import pytest

from graph_support import (HANG_TIMEOUT_S, CompetingLoad, Nodes, Probe, longest_episode,
                           node_args, node_pid, run_graph, stop_for, wait_for, write_scenario)
from hydro_ftc.core import topics
from hydro_ftc.core.engine import InvalidRecord, validate
from hydro_ftc.core.simulator import simulate


T = 1e-3


class FilteringProbe(Probe):
    """A probe that keeps only valid rows of the run (the hostile publisher shares the topics)."""

    n = None

    def _make_cb(self, topic):
        out = self.rows[topic]
        rtype = topics.RECORD_BY_TOPIC[topic]
        unpack = self._rows
        seen = set()

        def cb(msg):
            try:
                rows = unpack(msg, rtype.fields)[1]
            except ValueError:
                return
            for row in rows:
                try:
                    rec = validate(rtype, row, T)
                except InvalidRecord:
                    continue
                k = int(rec.sample)
                if k not in seen and (self.n is None or k < self.n):
                    seen.add(k)
                    out.append(row)
        return cb

    def trace(self):
        for rows in self.rows.values():
            rows.sort(key=lambda r: r[0])
        return super().trace()


def garbage(probe, stop, counts):
    """Publish malformed / poisoned messages on the loop's topics until ``stop`` is set."""
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from hydro_ftc.ros import qos
    from hydro_ftc.ros.messages import row_msg as make_row

    node = probe.node
    pubs = {t: node.create_publisher(Float64MultiArray, t, qos.SAMPLE_PUB)
            for t in (topics.STATE, topics.COMMAND, topics.DETECTOR_STATUS)}

    def current():
        return max(probe.latest_sample(), 0)

    def live_token():  # copied from the run status, so validation, not the token, rejects
        from hydro_ftc.core.traffic import run_token
        ids = [s['run_id'] for s in probe.status if isinstance(s.get('run_id'), str)]
        return run_token(ids[0]) if ids else 0

    def bad_messages(topic):
        rtype = topics.RECORD_BY_TOPIC[topic]
        nf = len(rtype.fields)
        k = current()
        tok = live_token()

        def row_msg(fields, values):
            return make_row(fields, values, tok)
        base = [float(k), k * T] + [0.5] * (nf - 2)
        nan_vals = base[:2] + [math.nan] * (nf - 2)
        yield row_msg(rtype.fields, nan_vals)                      # NaN values, current k
        yield row_msg(rtype.fields, (math.nan, *base[1:]))              # NaN sample index
        yield row_msg(rtype.fields, (math.inf, *base[1:]))              # inf sample index
        yield row_msg(rtype.fields, (k + 1e9, (k + 1e9) * T, *base[2:]))  # far-future index
        yield row_msg(rtype.fields, (float(k), 123.0, *base[2:]))       # t_s is not k T
        short = Float64MultiArray()                                 # wrong length
        short.layout.dim = [MultiArrayDimension(label=','.join(rtype.fields), size=nf,
                                                stride=nf)]
        short.data = base[:-1]
        short.layout.data_offset = tok
        yield short
        yield Float64MultiArray()                                   # empty, no layout
        other = Float64MultiArray()                                 # foreign label
        other.layout.dim = [MultiArrayDimension(label='a,b,c', size=3, stride=3)]
        other.data = [1.0, 2.0, 3.0]
        yield other

    while not stop.is_set():
        for topic, pub in pubs.items():
            for msg in bad_messages(topic):
                pub.publish(msg)
                counts[topic] = counts.get(topic, 0) + 1
        time.sleep(0.02)


@pytest.mark.probe(cls=FilteringProbe)
def test_lockstep_run_under_garbage_equals_the_simulator(tmp_path, probe, layout):
    stop, counts = threading.Event(), {}

    def garbage_from_the_first_sample(graph):
        probe.n = graph.scenario.n_samples
        threading.Thread(target=garbage, args=(probe, stop, counts), daemon=True).start()
    try:
        # completed; its inputs were contaminated (issue 14): exit 3
        scenario, graph, run = run_graph(
            tmp_path, 'case1.yaml', {'sim.duration_s': 2.0, 'fault.t_f_s': 1.0}, 'c1',
            probe=probe, layout=layout, after_sample=0, during=garbage_from_the_first_sample,
            expect_code=3)
    finally:
        stop.set()
    assert sum(counts.values()) > 100, counts
    ref, _ = simulate(scenario)
    for topic, fields in graph.items():
        for field, values in fields.items():
            np.testing.assert_allclose(values, ref[field if field not in ('sample', 't_s')
                                                   else field], rtol=1e-12, atol=0.0,
                                       err_msg=f'{topic} {field} poisoned')
    rejected = run['plant_summary']['rejected_inputs']
    assert sum(rejected.values()) > 0 and any('non_finite' in k for k in rejected), rejected
    assert run['ok'] is False and run['contaminated'] is True and run['completed'] is True
    assert '/probe' in run['traffic']['stray_publishers']['plant'][topics.COMMAND]


def diag_levels(probe_node, names):
    """Latest /diagnostics level per status name, updated by a subscription."""
    from diagnostic_msgs.msg import DiagnosticArray
    latest = {}

    def cb(msg):
        for st in msg.status:
            if st.name in names:
                latest[st.name] = (int.from_bytes(st.level, 'little')
                                   if isinstance(st.level, bytes) else int(st.level))
    probe_node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, cb, 50)
    return latest


def test_hand_started_realtime_graph_watchdog_stale_and_clean_ctrl_c(tmp_path, probe):
    """`ros2 run hydro_ftc plant|controller|detector --ros-args --params-file ...` by hand
    (separate processes: a node process is killed and started again)."""
    from std_msgs.msg import Bool

    from hydro_ftc.ros import qos

    failsafe = []
    probe.node.create_subscription(Bool, topics.PLANT_FAILSAFE,
                                   lambda m: failsafe.append(m.data), qos.LATCHED)
    levels = diag_levels(probe.node, {'hydro_ftc/plant', 'hydro_ftc/detector/input'})

    def kill_restart_kill(graph):
        procs = graph.procs
        # continuous: past sim.duration_s? (20 s would take too long; run is unbounded anyway)
        procs['controller'].kill()
        procs['controller'].wait()
        assert wait_for(lambda: failsafe and failsafe[-1] is True, 60.0), \
            'watchdog did not trip'
        assert wait_for(lambda: levels.get('hydro_ftc/plant') == 2, 60.0), 'plant not ERROR'
        assert procs['plant'].poll() is None and procs['detector'].poll() is None
        graph.nodes.start('controller', *node_args(graph.scenario_file, continuous=True))
        assert wait_for(lambda: failsafe[-1] is False), \
            'fail-safe not released when commands resumed'
        procs['plant'].kill()
        procs['plant'].wait()
        assert wait_for(lambda: levels.get('hydro_ftc/detector/input') == 3, 60.0), \
            'detector not STALE after the plant died'
    # then what `ros2 launch` does on Ctrl-C: the terminal's SIGINT to the whole process group,
    # then launch's own SIGINT to each node - the second one must not kill the node
    run = run_graph(tmp_path, 'case1.yaml', {}, 'c1', probe=probe, hand_started=True,
                    continuous=True, after_sample=1500, during=kill_restart_kill,
                    interrupt='graph', sigints=2)
    assert set(run.codes) == {'controller', 'detector'}, run.codes   # each exited 0
    for name in ('controller', 'detector'):
        out = run.outputs[name]
        assert 'Traceback' not in out and 'FATAL' not in out, out


STALL_RUN = {'sim.duration_s': 3.0, 'fault.t_f_s': 1.0}
"""The hand-started lockstep runs: 3 s of Case 1, the fault at 1 s."""


def test_lockstep_stall_ends_the_run_with_an_error(tmp_path, probe):
    """A peer that stops answering (SIGSTOP) ends a lockstep run: exit 1, the sample named."""
    run = run_graph(tmp_path, 'case1.yaml', STALL_RUN, 'ls', '-p', 'lockstep_timeout_s:=1.0',
                    '-p', 'max_rtf:=1.0', probe=probe, hand_started=True, mode='lockstep',
                    continuous=False, after_sample=201,
                    during=lambda graph: graph.procs['controller'].send_signal(signal.SIGSTOP),
                    expect_code=1)
    assert 'lockstep stalled: no valid command for sample' in run.outputs['plant'], \
        run.outputs['plant']
    assert any(s.get('state') == 'aborted' for s in probe.status)


def test_lockstep_max_rtf_paces_the_run(tmp_path, probe):
    """max_rtf = 1: an outside recorder sees a lockstep run at real time at most."""
    run = run_graph(tmp_path, 'case1.yaml', STALL_RUN, 'ls', '-p', 'max_rtf:=1.0',
                    probe=probe, hand_started=True, mode='lockstep', continuous=False)
    import json
    line = next(x for x in run.outputs['plant'].splitlines()
                if x.startswith('HYDRO_FTC_SUMMARY '))
    summary = json.loads(line.split(' ', 1)[1])
    assert summary['samples'] == 3000 and summary['rtf'] <= 1.02, summary


LOAD_AFTER_STOP_S = 0.5
"""How long the competing load outlives the stop: a host that stays loaded keeps the loop out of
its envelope (late commands) for the rest of the run - measured: 99.98 % of an 8 s run's detector
statuses "no decision" under two busy processes, 57 % unloaded - and a detector that never
decides cannot show a false alarm; after the load it decides again (on how many samples depends
on the host: 78 in one CI run of an 8 s run, 820-2,550 here; hence 10 s runs and >= 50)."""


def stalled_realtime_run(probe, tmp_path, duration_s, node, after_sample):
    """A fault-free hand-started realtime run of ``duration_s`` on a loaded host (two busy
    processes competing for the cores) in which ``node`` is stopped (SIGSTOP) for 0.35 s once
    the probe saw sample ``after_sample``; the load ends :data:`LOAD_AFTER_STOP_S` after the
    stop. Returns the probe's detector-status and state rows and what the stop saw."""
    stopped = []
    load = CompetingLoad(2)

    def stall(graph):
        # the stop once the probe receives the detector's statuses too: on a loaded host its
        # subscription may match the detector late (in CI: 6,025 statuses of the 8 s run, none
        # showing the stop made at state sample 1514 - they began after it)
        assert wait_for(lambda: min(probe.latest_sample(topics.STATE),
                                    probe.latest_sample(topics.DETECTOR_STATUS)) > after_sample)
        seen_at_stop = probe.latest_sample()
        stop_for(graph.procs[node].pid, 0.35)
        time.sleep(LOAD_AFTER_STOP_S)
        load.release()
        # the probe lags the plant on a loaded host: with 4 s runs a stop once came after the
        # plant's last sample and tested nothing ("no gap seen: max jump 36"), hence long runs
        first = probe.rows[topics.DETECTOR_STATUS][0][0]
        stopped.append(f'stopped when the probe was at sample {seen_at_stop} (its first '
                       f'detector status: sample {first:g}), load off at sample '
                       f'{probe.latest_sample()}'
                       + (', after the plant had ended' if graph.ended() else ''))
    with load:
        # the plant exits 0; then the probe has the run status 'done' (samples=0)
        run_graph(tmp_path, 'fault_free.yaml', {'sim.duration_s': duration_s}, 'ff',
                  probe=probe, hand_started=True, continuous=False, during=stall, samples=0)
    time.sleep(0.5)
    return (np.array(probe.rows[topics.DETECTOR_STATUS]), np.array(probe.rows[topics.STATE]),
            stopped[0])


light_probe = pytest.mark.probe(sample_topics=(topics.STATE, topics.DETECTOR_STATUS),
                                residuals=False)
"""The stall tests' probe takes only what they read: the full probe's three more topics cost the
shared cores enough that after the load the detector decided on 112-411 samples of the last
3.6 s in four runs, 820-2,550 with this one."""


def decided_after(det, sample):
    """Detector statuses after ``sample`` that made a decision (not "no decision")."""
    f = topics.DETECTOR_STATUS_RECORD.index
    return int(((det[:, f('sample')] > sample) & (det[:, f('no_decision')] < 0.5)).sum())


@light_probe
def test_a_stall_is_no_decision_not_a_fault(tmp_path, probe):
    """A 0.35 s stall of the plant (SIGSTOP) in a fault-free realtime run, on a loaded host (two
    busy processes competing for the cores): the loop runs open, the detector sees a gap in the
    samples and makes no decision - until the loop is back inside its envelope, however long
    the load keeps it out - instead of a false alarm; once the load is gone it decides again,
    and still finds no fault."""
    det, _, stopped = stalled_realtime_run(probe, tmp_path, 10.0, 'plant', after_sample=1500)
    f = topics.DETECTOR_STATUS_RECORD.index
    k = det[:, f('sample')]
    jumps = np.diff(k)
    assert jumps.max() >= 300, f'no gap seen (max jump {jumps.max()}): {stopped}'
    gap_end = k[np.argmax(jumps) + 1]
    # the 0.1 s hold-off after the gap: every status of its first 90 samples is no decision
    holdoff = (k >= gap_end) & (k < gap_end + 90)
    assert holdoff.sum() >= 10 and (det[holdoff, f('no_decision')] > 0.5).all(), (
        f'no hold-off after the gap at {gap_end:g}: {stopped}')
    assert decided_after(det, gap_end) >= 50, f'the detector never decided again: {stopped}'
    after = k > gap_end
    ratio = det[after, f('v3')] / det[after, f('vr')]
    assert not (det[:, f('i_m')] > 0.5).any(), (
        f'false alarm after the stall; max V3/Vr after it {np.nanmax(ratio):.3g}')


@light_probe
def test_a_stopped_controller_is_no_decision_not_a_fault(tmp_path, probe):
    """The controller stopped (SIGSTOP) for 0.35 s at ~3 s of a fault-free 10 s realtime run on
    a loaded host (two busy processes): the watchdog holds the fail-safe, the states say so
    (held_command_sample = -1), and the detector makes no decision until the loop is back in
    its envelope - no false alarm (on main 47d9135: I_m at 6.059 s under load) - and once the
    load is gone it decides again, and still finds no fault."""
    det, state, stopped = stalled_realtime_run(probe, tmp_path, 10.0, 'controller',
                                               after_sample=3000)
    # episodes in samples, not rows: the probe's best-effort subscription drops ~40 % of the
    # states under this load (CI: 181 and 192 held rows received of a ~330-sample fail-safe)
    s = topics.STATE_RECORD.index
    first, held_last, rows = longest_episode(state[:, s('sample')],
                                             state[:, s('held_command_sample')] == -1.0)
    assert rows >= 20 and held_last - first + 1 >= 200, (
        f'no fail-safe episode ({first}..{held_last}, {rows} rows): {stopped}')
    f = topics.DETECTOR_STATUS_RECORD.index
    no_decision = det[:, f('no_decision')] > 0.5
    held = (det[:, f('sample')] >= first) & (det[:, f('sample')] <= held_last)
    assert no_decision[held].all(), 'a decision inside the fail-safe episode'
    assert decided_after(det, held_last) >= 50, f'the detector never decided again: {stopped}'
    ratio = det[:, f('v3')] / det[:, f('vr')]
    i_m = det[:, f('i_m')] > 0.5
    assert not i_m.any(), (
        f'false alarm at {det[i_m, f("t_s")][:3]} s; max V3/Vr {np.nanmax(ratio):.3g}')


def test_a_stalled_detector_is_reported_not_ok_silently(tmp_path, probe):
    """SIGSTOP of the detector for 1 s under `hydro-ftc run` (realtime): the run completes,
    and run.json and the console say how many samples the detector never received."""
    run = run_graph(tmp_path, 'fault_free.yaml', {'sim.duration_s': 4.0}, 'ff', '--mode',
                    'realtime', probe=probe, after_sample=1001,
                    during=lambda graph: stop_for(node_pid('detector', graph.out), 1.0),
                    samples=lambda run: 0)
    missing = run.run['node_summaries']['detector']['samples_missing']
    assert missing > 500, run.run['node_summaries']
    assert any('detector never received' in w for w in run.run['warnings']), run.run['warnings']
    assert 'detector never received' in run.err


def test_two_graphs_on_one_domain_are_refused(tmp_path, probe):
    """A second /plant on the same ROS_DOMAIN_ID (e.g. a user's exported id) is refused."""
    args = node_args(write_scenario(tmp_path / 'ls.yaml', 'case1.yaml', STALL_RUN),
                     mode='lockstep', continuous=False)
    with Nodes(probe.env) as procs:
        first = procs.start('plant', *args)
        time.sleep(5.0)  # the first plant is past its duplicate window: it stays
        second = procs.start('plant', *args)
        out, _ = second.communicate(timeout=HANG_TIMEOUT_S)
        assert second.returncode == 1, out
        assert 'another node named /plant is already on ROS_DOMAIN_ID' in out, out
        assert first.poll() is None, 'the graph already running must not be stopped'
