"""Only the graph's own traffic counts (issue 14, "Stray messages" 1-5): one valid-looking
message from another publisher on the run's domain - here a plain rclpy node ``intruder`` -
changes nothing in the loop; it is rejected and counted by kind, its publisher is named in
run.json, and the run is never ``ok: true`` (exit 3). Each case runs through a real
``hydro-ftc run``, lockstep (compared with the simulator sample for sample) and realtime.

A plain node, an old bag or a second graph does not carry the run's token
(``layout.data_offset``, :mod:`hydro_ftc.core.traffic`): its messages are ``foreign`` (case 4).
Cases 1, 2 and 4b send the live run's token, copied from the topic as a hostile process could:
the sample windows and the ledger are what stops them then."""
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

from graph_support import HANG_TIMEOUT_S, node_args, run_graph, start_node, write_scenario
from hydro_ftc.core import topics
from hydro_ftc.core.params import load_scenario
from hydro_ftc.core.simulator import simulate
from test_graph_hardening import FilteringProbe

MODES = ['lockstep', 'realtime']
MODE_LAYOUTS = [pytest.param('lockstep', 'separate', id='lockstep-separate'),
                pytest.param('lockstep', 'composed', id='lockstep-composed'),
                pytest.param('lockstep', 'composed-intra-off', id='lockstep-composed-intra-off'),
                pytest.param('realtime', 'separate', id='realtime-separate')]
"""Each case in each mode's default layout and lockstep in both: composed (its default) and
separate processes (realtime composed is an option, measured by benchmarks/bench_graph.py)."""
T = 1e-3
EXIT_CONTAMINATED = 3


class TokenProbe(FilteringProbe):
    """A FilteringProbe that, like the graph's receivers, keeps only messages with the run's
    token (the intruder's come first in case 4)."""

    def _make_cb(self, topic):
        inner = super()._make_cb(topic)

        held = []  # messages with a token before the run is known (judged once it is)

        def cb(msg):
            token, got = self.token(), msg.layout.data_offset
            if token is None:
                if got != 0 and len(held) < 100_000:
                    held.append(msg)
                return
            while held:
                early = held.pop(0)
                if early.layout.data_offset == token:
                    inner(early)
            if got == token:
                inner(msg)
        return cb

    def token(self):
        """The token of the run the graph's /plant announces by name (a leftover latched
        status of another run comes first, a replayed run talks all along: issue 27)."""
        from hydro_ftc.core.traffic import run_token
        from hydro_ftc.ros.peers import announced_by_plant
        if getattr(self, 'run_id', None) is None:
            for run_id in {s.get('run_id') for s in list(self.status)}:
                if isinstance(run_id, str) and announced_by_plant(self.node, run_id):
                    self.run_id = run_id
        return None if getattr(self, 'run_id', None) is None else run_token(self.run_id)


token_probe = pytest.mark.probe(cls=TokenProbe)
"""The probe of the tests whose graph an intruder shares: only the run's own rows."""


class Intruder:
    """A plain rclpy node named ``intruder`` in the probe's process, publishing on the graph's
    topics (each publish waits until the topic's subscribers of the graph matched)."""

    def __init__(self, probe):
        import rclpy
        from std_msgs.msg import Float64MultiArray, String

        from hydro_ftc.ros import qos
        self.node = rclpy.create_node('intruder')
        self.pubs = {t: self.node.create_publisher(Float64MultiArray, t, qos.SAMPLE_PUB)
                     for t in (topics.STATE, topics.DETECTOR_STATUS)}
        from std_msgs.msg import Bool
        for topic, cls in ((topics.RUN_STATUS, String), (topics.RUN_CONFIG, String),
                           (topics.FAULT_CLASS, String), (topics.FAULT_FLAG, Bool)):
            self.pubs[topic] = self.node.create_publisher(cls, topic, qos.LATCHED)

    def publish(self, topic, msg, subscribers):
        pub = self.pubs[topic]
        deadline = time.monotonic() + 30
        while pub.get_subscription_count() < subscribers and time.monotonic() < deadline:
            time.sleep(0.01)
        pub.publish(msg)

    def watch(self, topic, callback):
        """Call ``callback(msg)`` for ``topic`` messages (the node spun on a thread of its own)."""
        import threading

        from rclpy.task import Future
        from std_msgs.msg import Float64MultiArray

        from hydro_ftc.ros import qos
        from hydro_ftc.ros.spin import spin
        self.node.create_subscription(Float64MultiArray, topic, callback, qos.OBSERVER_SUB)
        self.stop = Future()
        self.thread = threading.Thread(target=spin, args=(self.node,),
                                       kwargs={'stop_future': self.stop}, daemon=True)
        self.thread.start()

    def close(self):
        if getattr(self, 'thread', None) is not None:
            self.stop.set_result(None)
            self.thread.join(timeout=10)
        self.node.destroy_node()


def live_token(probe):
    """The run's token as a process watching the topics could learn it."""
    token = probe.token()
    assert token is not None, probe.status
    return token


def state_row(probe, ahead):
    """The probe's latest state, moved ``ahead`` samples (t_s = k T: a valid-looking record)."""
    row = list(probe.rows[topics.STATE][-1])
    k = int(row[0]) + ahead
    row[0], row[1] = float(k), k * T
    return row


RUN_TAG = 'ff'
"""run_with's run: the scenario ``tmp_path / 'ff.yaml'``, the run directory ``tmp_path / RUN``."""
RUN = f'run_{RUN_TAG}'


def run_with(tmp_path, probe, mode, layout, inject, seconds=None, record=False, prepare=None,
             expect_code=EXIT_CONTAMINATED):
    """A fault-free ``hydro-ftc run`` (graph_support.run_graph) with observer ``probe`` (a
    :class:`TokenProbe`: the tests' ``token_probe`` mark) ending with ``expect_code`` (default
    3, contaminated; asserted there); ``inject(probe, intruder)`` once the run passed sample
    1500 (realtime: past the receivers' settling); ``prepare(probe, intruder)``, if given,
    before the run starts.
    Returns (exit code, run.json, probe, stderr, scenario).
    ``seconds``: the run's length, default 5 s realtime and 6 s lockstep - a lockstep run goes
    faster than real time (1.7x here) and the probe, decoding every topic in Python, may see
    sample 1500 seconds late: in a 3 s run the strays then came after the nodes had ended
    (lockstep, and realtime on a slow CI host: a detector status injected at the probe's sample
    1500 of a 3 s realtime run reached no controller, twice).
    Lockstep: the probe has every row of the run when it returns; realtime: its run status
    'done'."""
    if seconds is None:
        seconds = 5.0 if mode == 'realtime' else 6.0
    probe.n = int(round(seconds / T))
    probe.strays_on_diagnostics = strays = {}

    def on_diagnostics(msg):  # status name -> the stray_publishers values it showed
        for st in msg.status:
            for kv in st.values:
                if kv.key == 'stray_publishers' and kv.value != 'none':
                    strays.setdefault(st.name, set()).add(kv.value)
    from diagnostic_msgs.msg import DiagnosticArray
    probe.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diagnostics, 50)
    intruder = Intruder(probe)
    try:
        if prepare is not None:
            prepare(probe, intruder)
        run = run_graph(tmp_path, 'fault_free.yaml', {'sim.duration_s': seconds}, RUN_TAG,
                        '--mode', mode, probe=probe, layout=layout, record=record,
                        after_sample=1500, during=lambda graph: inject(probe, intruder),
                        expect_code=expect_code,
                        samples=None if mode == 'lockstep' else 0)
        time.sleep(0.2)
    finally:
        intruder.close()
    assert run.scenario.n_samples == probe.n
    return run.code, run.run, probe, run.err, run.scenario


def assert_contaminated_and_named(code, run, err, nodes, topic, kinds):
    """Exit 3, ok false, each of ``nodes`` rejected exactly the ``kinds`` counts on ``topic``
    and named /intruder."""
    assert code == EXIT_CONTAMINATED, err
    assert run['ok'] is False and run['contaminated'] is True and run['completed'] is True
    assert run['final_status'] == 'done', run['final_status']
    for node in nodes:
        rejected = run['traffic']['rejected_inputs'].get(node, {})
        got = {k.split(' ', 1)[1]: n for k, n in rejected.items() if k.startswith(topic + ' ')}
        assert got == kinds, (node, rejected)
        strays = run['traffic']['stray_publishers'].get(node, {})
        assert '/intruder' in strays.get(topic, []), (node, run['traffic'])
    assert any('/intruder' in w for w in run['warnings']), run['warnings']


def assert_loop_unchanged(mode, run, probe, scenario):
    """lockstep: every record equals the simulator's; realtime: every published state was
    computed, no watchdog trip for want of commands, the fault-free run never switched FTC on."""
    if mode == 'lockstep':
        ref, _ = simulate(scenario)
        for topic, fields in probe.trace().items():
            for field, values in fields.items():
                np.testing.assert_allclose(values, ref[field], rtol=1e-12, atol=0.0,
                                           err_msg=f'{topic} {field} changed')
        return
    plant = run['plant_summary']
    ctl = run['node_summaries']['controller']
    # no trip for want of commands; a trip inside a tick where the plant itself was late (the
    # host stalled the plant >= command_timeout_s) is the plant's own, not the stray's
    assert plant['failsafe_trips'] == plant['failsafe_trips_plant_late'], plant
    assert ctl['computed'] >= plant['published'] - 2, (ctl, plant)
    status = np.array(probe.rows[topics.CONTROLLER_STATUS])
    assert not status[:, topics.CONTROLLER_STATUS_RECORD.index('ftc_active')].any()


@token_probe
@pytest.mark.parametrize('mode, layout', MODE_LAYOUTS)
def test_1_one_state_far_ahead_is_rejected_by_the_window(tmp_path, probe, mode, layout):
    """Case 1: one finite state for k+50000 (correct t_s)."""
    from hydro_ftc.ros.messages import row_msg

    def inject(probe, intruder):
        intruder.publish(topics.STATE, row_msg(topics.STATE_FIELDS, state_row(probe, 50_000),
                                               live_token(probe)), 3)
    code, run, probe, err, scenario = run_with(tmp_path, probe, mode, layout, inject)
    assert_contaminated_and_named(code, run, err, ('controller', 'detector'), topics.STATE,
                                  {'window': 1})
    assert_loop_unchanged(mode, run, probe, scenario)
    if mode == 'realtime':  # and named on /diagnostics while the run went on
        for name in ('hydro_ftc/controller/input', 'hydro_ftc/detector/input'):
            assert any('/intruder' in v for v in probe.strays_on_diagnostics.get(name, ())), \
                probe.strays_on_diagnostics


@token_probe
@pytest.mark.parametrize('mode, layout', MODE_LAYOUTS)
def test_2_one_detector_status_far_ahead_with_i_m_1_is_rejected(tmp_path, probe, mode, layout):
    """Case 2: one detector status for k+59000 with I_m = 1 (would switch FTC on)."""
    from hydro_ftc.ros.messages import row_msg

    def inject(probe, intruder):
        k = probe.latest_sample() + 59_000
        values = dict.fromkeys(topics.DETECTOR_STATUS_FIELDS, 0.0)
        values.update(sample=float(k), t_s=k * T, v3=1.0, vr=0.5, i_m=1.0, raw_violation=1.0)
        intruder.publish(topics.DETECTOR_STATUS,
                         row_msg(topics.DETECTOR_STATUS_FIELDS, list(values.values()),
                                 live_token(probe)), 2)
    code, run, probe, err, scenario = run_with(tmp_path, probe, mode, layout, inject)
    assert_contaminated_and_named(code, run, err, ('controller',), topics.DETECTOR_STATUS,
                                  {'window': 1})
    assert_loop_unchanged(mode, run, probe, scenario)


@token_probe
@pytest.mark.parametrize('mode, layout', MODE_LAYOUTS)
def test_3_a_stray_run_status_does_not_end_the_run(tmp_path, probe, mode, layout):
    """Case 3: "aborted" without a run id, then with another run's id: controller and
    detector keep following the real plant to its end."""
    from std_msgs.msg import String

    def inject(probe, intruder):
        for fields in ({}, {'run_id': 'f' * 32}):
            msg = String(data=json.dumps(dict(state='aborted', last_sample=0, **fields)))
            intruder.publish(topics.RUN_STATUS, msg, 3)
            time.sleep(0.05)
    code, run, probe, err, scenario = run_with(tmp_path, probe, mode, layout, inject)
    assert_contaminated_and_named(code, run, err, ('controller', 'detector'), topics.RUN_STATUS,
                                  {'stray': 2})
    assert run['plant_summary']['samples'] == scenario.n_samples
    assert_loop_unchanged(mode, run, probe, scenario)


def leftover_latched(messages):
    """prepare: a leftover tool - the node ``intruder`` - publishes ``{topic: message}``
    latched (transient local, depth 1) before the run starts, and stays on the domain."""
    def prepare(probe, intruder):
        for topic, msg in messages.items():
            intruder.publish(topic, msg, 0)
    return prepare


def analysed(run_dir):
    """load_run of a run directory, warnings collected in ``.warnings``."""
    import warnings

    from hydro_ftc.analysis.trace_from_bag import load_run
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        return load_run(run_dir, plot_points=None)


@token_probe
@pytest.mark.parametrize('mode, layout', MODE_LAYOUTS)
def test_6_leftover_latched_forgeries_are_named_and_left_out_of_the_analysis(
        tmp_path, probe, mode, layout):
    """Issue 27, case 6: a leftover tool, started before the run, holds latched forgeries of
    the plant's parameters (NRC, 30 s), a supply-drop decision and I_m = 1. The run is
    contaminated with the tool named on each of the three topics (the plant watches them), the
    loop is unchanged, and the analysis of the bag uses the run's own parameters, decisions and
    flag only, saying what it left out. On 4df4187: rc 0, ``ok: true``, nobody named, and the
    analysis took the forgeries (NRC, "samples missing", supply_drop, a flag rise at 0 s)."""
    from std_msgs.msg import Bool, String

    from hydro_ftc.core.run_config import encode_run_config
    forged = {topics.RUN_CONFIG: String(data=encode_run_config(
                  'plant', {'design.controller': 'nrc', 'sim.duration_s': 30.0})),
              topics.FAULT_CLASS: String(data=json.dumps({'class': 'supply_drop', 't_s': 0.0})),
              topics.FAULT_FLAG: Bool(data=True)}
    code, run, probe, err, scenario = run_with(tmp_path, probe, mode, layout,
                                               lambda probe, intruder: None,
                                               record=True, prepare=leftover_latched(forged))
    assert code == EXIT_CONTAMINATED, err
    assert run['ok'] is False and run['contaminated'] is True and run['completed'] is True
    strays = run['traffic']['stray_publishers'].get('plant', {})
    for topic in forged:
        assert '/intruder' in strays.get(topic, []), (topic, run['traffic'])
    assert_loop_unchanged(mode, run, probe, scenario)
    bag = analysed(tmp_path / RUN)
    assert bag.run_id == run['run_id'], (bag.run_id, run['run_id'])
    assert bag.scenario.design.controller == scenario.design.controller == 'ftc'
    assert bag.scenario.sim.duration_s == scenario.sim.duration_s
    # the run's own length (a realtime recorder may lose a few samples, not the forged 30 s)
    assert not any('of 30000 samples' in w for w in bag.warnings), bag.warnings
    assert 'supply_drop' not in [d.get('class') for d in bag.fault_classes], bag.fault_classes
    assert [t['i_m'] for t in bag.flag_transitions] == [False], bag.flag_transitions
    for topic in (topics.RUN_CONFIG, topics.FAULT_CLASS, topics.FAULT_FLAG):
        assert any(w.startswith(topic) and 'left out' in w for w in bag.warnings), \
            (topic, bag.warnings)


@token_probe
@pytest.mark.parametrize('mode, layout', MODE_LAYOUTS)
def test_7_a_leftover_latched_waiting_does_not_take_the_run(tmp_path, probe, mode, layout):
    """Issue 27, case 7: one latched ``waiting`` of run deadbeef from a tool that is not the
    graph's plant, left on the domain before the run. Controller and detector follow the
    plant's run (the announcement that never ran is replaced and counted as a stray), every
    sample is computed (lockstep: equal to the simulator), the run is contaminated with the tool
    named, and the analysis takes the plant's run, naming the other. On 4df4187 both nodes
    followed deadbeef: 0 samples, a lockstep stall after 10 s, rc 1 ("plant failed")."""
    from std_msgs.msg import String
    forged = {topics.RUN_STATUS: String(data=json.dumps({'state': 'waiting',
                                                         'run_id': 'deadbeef' * 4}))}
    code, run, probe, err, scenario = run_with(tmp_path, probe, mode, layout,
                                               lambda probe, intruder: None,
                                               record=mode == 'lockstep',
                                               prepare=leftover_latched(forged))
    assert_contaminated_and_named(code, run, err, ('controller', 'detector'), topics.RUN_STATUS,
                                  {'stray': 1})
    assert '/intruder' in run['traffic']['stray_publishers']['plant'][topics.RUN_STATUS]
    assert run['plant_summary']['samples'] == scenario.n_samples
    assert_loop_unchanged(mode, run, probe, scenario)
    if mode == 'lockstep':
        bag = analysed(tmp_path / RUN)
        assert bag.run_id == run['run_id'] and bag.timing['joined_samples'] == scenario.n_samples
        assert any('deadbeef: 1 status(es)' in w for w in bag.warnings), bag.warnings


@token_probe
@pytest.mark.parametrize('mode, layout', MODE_LAYOUTS)
def test_8_a_bag_replayed_into_the_domain_is_a_stray_not_a_second_plant(tmp_path, probe, mode,
                                                                         layout):
    """Issue 27, case 8: ``hydro-ftc replay OLD_RUN --publish --current-domain`` while a run
    starts on that domain. The plant takes the replayed commands (the old run's token) for
    strays, not for another plant; controller and detector follow the run the graph's /plant
    announces by name, not the replayed one; the run completes (lockstep: equal to the
    simulator), contaminated, with the replay named; the analysis keeps the run of run.json
    and names the replayed one; the replay ends on SIGTERM without a traceback. On 4df4187 the
    plant refused (rc 1, ``contaminated: false``, the replay not named), analyze adopted the
    old run's id silently, and SIGTERM gave "publisher's context is invalid"."""
    import signal
    import subprocess
    import sys

    from analysis_helpers import write_run
    from graph_support import ROOT
    old = load_scenario(write_scenario(tmp_path / 'old.yaml', 'fault_free.yaml',
                                       {'sim.duration_s': 30.0}))
    trace, _ = simulate(old)
    old_bag = write_run(tmp_path / 'old', old, trace, run_id='0d' * 16)
    replay = []

    def prepare(probe, intruder):
        replay.append(subprocess.Popen(
            [sys.executable, '-m', 'hydro_ftc.app.cli', 'replay', str(old_bag), '--publish',
             '--current-domain', '--wait-s', '0', '--rate', '0.25', '--quiet'], env=probe.env,
            cwd=ROOT,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
        time.sleep(2.0)  # publishing before the run's nodes start
    try:
        code, run, probe, err, scenario = run_with(tmp_path, probe, mode, layout, lambda p, i: None,
                                                   record=mode == 'lockstep', prepare=prepare)
    finally:
        for p in replay:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        out, rerr = replay[0].communicate(timeout=60)
    assert 'Traceback' not in rerr, rerr[-3000:]
    assert replay[0].returncode == 130, (replay[0].returncode, rerr[-2000:])
    assert code == EXIT_CONTAMINATED, err[-3000:]
    assert run['completed'] is True and run['contaminated'] is True
    assert run['plant_summary']['samples'] == scenario.n_samples
    strays = run['traffic']['stray_publishers']
    assert '/hydro_replay' in strays['plant'][topics.COMMAND], run['traffic']
    for node in ('controller', 'detector'):
        assert '/hydro_replay' in strays[node][topics.STATE], run['traffic']
    assert_loop_unchanged(mode, run, probe, scenario)
    if mode == 'lockstep':
        bag = analysed(tmp_path / RUN)
        assert bag.run_id == run['run_id'] and bag.timing['joined_samples'] == scenario.n_samples
        assert any('0d0d0d0d' in w and 'named in run.json' in w for w in bag.warnings), \
            bag.warnings


def just_ahead(token):
    """inject: foreign states for k+1..k+20 (y_m + 1 cm), sent the moment the intruder sees
    state k, with ``token(probe)`` as their run token."""
    from hydro_ftc.ros.messages import row_msg

    def inject(probe, intruder):
        pub = intruder.pubs[topics.STATE]
        sent = []
        tok = token(probe)

        def on_state(msg):
            if sent:
                return
            k = int(msg.data[0])
            for j in range(1, 21):
                row = list(msg.data)
                row[0], row[1], row[2] = float(k + j), (k + j) * T, row[2] + 0.01
                pub.publish(row_msg(topics.STATE_FIELDS, row, tok))
            sent.append(k)
        deadline = time.monotonic() + 30  # the run may have ended already: never wait forever
        while pub.get_subscription_count() < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        intruder.watch(topics.STATE, on_state)
    return inject


def state_rejects(run, node):
    rejected = run['traffic']['rejected_inputs'][node]
    return {k.split(' ', 1)[1]: n for k, n in rejected.items()
            if k.startswith(topics.STATE + ' ')}


@token_probe
@pytest.mark.parametrize('mode, layout', MODE_LAYOUTS)
def test_4_states_sent_just_ahead_without_the_token_change_nothing(tmp_path, probe, mode, layout):
    """Case 4 as a plain node, an old bag or a buggy node sends them (data_offset 0): all 20
    are rejected as ``foreign`` before use - whichever copy of a sample came first - and the
    loop is exactly the undisturbed one (lockstep: equal to the simulator)."""
    lockstep = mode == 'lockstep'  # (realtime: no recorder, its load is not the point here)
    code, run, probe, err, scenario = run_with(tmp_path, probe, mode, layout,
                                               just_ahead(lambda p: 0), record=lockstep)
    assert_contaminated_and_named(code, run, err, ('controller', 'detector'), topics.STATE,
                                  {'foreign': 20})
    assert_loop_unchanged(mode, run, probe, scenario)
    if not lockstep:
        return
    # the bag holds them too (a record of the wire); the analysis leaves them out, says so
    import warnings

    from hydro_ftc.analysis.trace_from_bag import load_run
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        bag = load_run(tmp_path / RUN, keep_trace=True, plot_points=None)
    state = bag.timing['topics'][topics.STATE]
    assert state['foreign_messages'] == 20 and state['duplicates'] == 0, state
    assert any('another run or publisher' in n for n in bag.warnings), bag.warnings
    ref, _ = simulate(scenario)
    k = bag.trace['sample'].astype(int)  # every row read from the bag is the real one
    assert len(k) > scenario.n_samples // 2, state
    for field in topics.STATE_FIELDS:
        np.testing.assert_allclose(bag.trace[field], ref[field][k], rtol=1e-12, atol=0.0,
                                   err_msg=field)


@token_probe
@pytest.mark.parametrize('mode, layout', MODE_LAYOUTS)
def test_4b_states_just_ahead_with_a_copied_token_are_conflicts_or_outside_the_window(
        tmp_path, probe, mode, layout):
    """Case 4 by a process that copied the live token (not covered by the token; SROS2 is):
    each one is rejected (window), or is a second copy of its sample - conflict, whichever
    copy came first - never kept silently (realtime: unless the plant skipped that sample); the
    run ends normally (no stall), reported."""
    code, run, probe, err, scenario = run_with(tmp_path, probe, mode, layout,
                                               just_ahead(live_token))
    assert code == EXIT_CONTAMINATED, err
    assert run['final_status'] == 'done'
    for node in ('controller', 'detector'):
        state = state_rejects(run, node)
        skipped = run['plant_summary']['ticks_missed']
        assert set(state) <= {'window', 'conflict'}, state
        assert 20 - skipped <= sum(state.values()) <= 20, (state, skipped)
        assert '/intruder' in run['traffic']['stray_publishers'][node][topics.STATE]


@token_probe
@pytest.mark.parametrize('mode, layout', MODE_LAYOUTS)
def test_5_oversize_states_are_rejected_before_decoding(tmp_path, probe, mode, layout):
    """Case 5: two 8 MB arrays on /hydro/state: rejected as oversize, counted (DDS may drop
    the second while the first is reassembled, so at least one)."""
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    def inject(probe, intruder):
        big = Float64MultiArray()
        big.layout.dim = [MultiArrayDimension(label=','.join(topics.STATE_FIELDS),
                                              size=len(topics.STATE_FIELDS),
                                              stride=len(topics.STATE_FIELDS))]
        big.data = [math.pi] * (1 << 20)
        for _ in range(2):
            intruder.publish(topics.STATE, big, 3)
    code, run, probe, err, scenario = run_with(tmp_path, probe, mode, layout, inject)
    rejected = run['traffic']['rejected_inputs']
    # lockstep: both receivers get them; realtime: DDS may drop a fragmented 8 MB sample for
    # a busy reader altogether (seen for the detector), and what never arrives is not counted
    receivers = ('controller', 'detector') if mode == 'lockstep' else tuple(
        node for node in ('controller', 'detector') if node in rejected)
    assert receivers, run['traffic']
    for node in receivers:
        n = rejected[node].get(topics.STATE + ' oversize')
        assert n in (1, 2), run['traffic']
        assert_contaminated_and_named(code, run, err, (node,), topics.STATE, {'oversize': n})
    if mode == 'lockstep':
        assert_loop_unchanged(mode, run, probe, scenario)


@token_probe
@pytest.mark.parametrize('mode, layout', MODE_LAYOUTS)
def test_5_a_stock_tools_oversize_states_never_reach_the_loop(tmp_path, probe, mode, layout):
    """Case 5 from a ROS tool with Fast DDS's stock settings (``ros2 bag play``, any node
    started without the project's profile; test/stock_intruder.py): its two 8 MB states come
    as ~65.4 kB fragments, which the project's receive limit (``maxMessageSize`` 65000 in
    hydro_ftc/dds/loopback.xml) discards before any reassembly - no node receives them, the
    loop is unchanged (lockstep: equal to the simulator; realtime: no watchdog trip for want of
    commands), and the run still ends contaminated with the intruder named (the graph API
    lists its publisher). On b434a93 (the stock 65500-byte limit) both nodes received and
    counted both samples, and the realtime loop lost 11-78 samples to the fail-safe
    (benchmarks/bench_oversize_graph.py --stock, 3 runs)."""
    # published while the graph's three readers listened
    assert_stock_intruder_never_reached_the_loop(tmp_path, probe, mode, layout, 8, 'graph',
                                                 matched=3)


def assert_stock_intruder_never_reached_the_loop(tmp_path, probe, mode, layout, mb, qos, matched):
    """A run with a test/stock_intruder.py process publishing two ``mb`` MB states with ``qos``
    at sample 1500: ``matched`` readers matched it, no node received anything of it (nothing
    rejected), the loop is unchanged, the run is contaminated and the intruder named."""
    from stock_intruder import StockIntruder
    stock = []
    try:
        code, run, probe, err, scenario = run_with(
            tmp_path, probe, mode, layout, lambda probe, intruder: stock[0].go(),
            prepare=lambda probe, _: stock.append(StockIntruder(probe.domain_id, mb, qos)))
    finally:
        for s in stock:
            s.close()
    assert stock[0].lines == ['serialized', f'matched {matched}', f'sent matched={matched}'], \
        stock[0].lines
    assert code == EXIT_CONTAMINATED, err
    assert run['ok'] is False and run['contaminated'] is True and run['completed'] is True
    for node in ('controller', 'detector'):
        assert '/intruder' in run['traffic']['stray_publishers'].get(node, {}).get(
            topics.STATE, []), (node, run['traffic'])
        rejected = run['traffic']['rejected_inputs'].get(node, {})
        assert not rejected, (node, rejected)   # nothing of it arrived
    assert_loop_unchanged(mode, run, probe, scenario)


@token_probe
@pytest.mark.parametrize('mode, layout', MODE_LAYOUTS)
def test_5_a_default_qos_writers_states_are_never_even_sent_to_the_graph(tmp_path, probe, mode,
                                                                          layout):
    """Case 5 as issue 14 found it (64 MB arrays on ``/hydro/state``), from a writer with
    rclpy's default QoS (``ros2 topic pub``, a node with default QoS, a bag played back whose
    publishers offered the default): it offers an infinite liveliness lease, the graph's
    readers request a finite one (hydro_ftc.ros.qos.GRAPH_LEASE_S), so DDS matches it with
    no reader of the graph and sends none of its bytes - the transfer that cost the realtime
    loop 55-99 fail-safe samples from a stock tool on 8408267, where every reader matched
    (docs/security.md). The loop is unchanged, nothing is rejected (nothing arrived), and the
    run still ends contaminated with the writer named."""
    assert_stock_intruder_never_reached_the_loop(tmp_path, probe, mode, layout, 64, 'default',
                                                 matched=0)


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_3b_a_refused_second_plant_does_not_touch_the_running_graph(tmp_path, mode, layout,
                                                                     probe):
    """Case 3, second half: a second ``plant`` started by hand beside a running hand-started
    graph (each node, or composed as ``ros2 run hydro_ftc graph``) refuses to start and
    publishes nothing: the graph keeps running (and ends on Ctrl-C with exit 0)."""
    from std_msgs.msg import Bool

    from hydro_ftc.ros import qos
    # the default rt_priority (SCHED_FIFO 10), as a hand-started graph runs: with rt_priority 0
    # any process starting on the 2 cores (even one that only imports rclpy and numpy, never
    # joining DDS, measured) starved the realtime loop past the 20 ms command
    # watchdog in about half the runs, at aa8fed8 as on main - CPU contention is the stall
    # tests' subject (CompetingLoad), this one's is what the refused plant publishes
    extra = ('-p', 'rt_priority:=10', '-p', 'max_rtf:=1.0')
    failsafe = []
    probe.node.create_subscription(Bool, topics.PLANT_FAILSAFE,
                                   lambda m: failsafe.append(m.data), qos.LATCHED)

    def second_plant(graph):
        time.sleep(3.5)  # the first plant is past its duplicate window
        second = graph.nodes.add('second', start_node(
            'plant', *node_args(graph.scenario_file, *extra, mode=mode, continuous=True),
            env=probe.env))
        out, _ = second.communicate(timeout=60)
        assert second.returncode == 1, out
        assert 'refusing to start, publishing nothing' in out, out
        k = probe.latest_sample()
        time.sleep(1.5)
        for name, p in graph.procs.items():
            assert name == 'second' or p.poll() is None, f'{name} ended by the refused plant'
        assert probe.latest_sample() > k + 500, (
            f'the running graph stopped: state {k} when the second plant ended, 1.5 s later '
            f'{probe.latest_sample()}; probe (rows, first, last, first missing) per topic '
            f'{probe.coverage()}; fail-safe {failsafe[-5:]}; run states '
            f'{[s.get("state") for s in probe.status]}')
        assert not any(s.get('state') in ('aborted', 'waiting') for s in probe.status[1:]), \
            probe.status
        # the refused plant publishes nothing, so it cannot put the running plant in fail-safe;
        # a watchdog episode of the running plant from CPU contention while ~1 s of imports
        # start beside it (seen in the full suite even at SCHED_FIFO, whose DDS threads stay
        # SCHED_OTHER) is the stall tests' subject - the graph must not be left in fail-safe
        assert failsafe and failsafe[0] is False and failsafe[-1] is False, failsafe
    run_graph(tmp_path, 'fault_free.yaml', {}, 'ff', *extra, probe=probe, hand_started=True,
              mode=mode, continuous=True, layout=layout, after_sample=500,
              during=second_plant, interrupt='graph')


def test_replay_publish_uses_a_free_domain_and_says_which(tmp_path, probe):
    """`hydro-ftc replay BAG --publish` without --domain-id/--current-domain publishes on a
    free domain of its own: a subscriber on the current domain (a running graph's) gets
    nothing, and the domain used is printed."""
    import re
    import subprocess
    import sys

    from analysis_helpers import write_run
    from graph_support import ROOT
    scen = write_scenario(tmp_path / 'ff.yaml', 'fault_free.yaml', {'sim.duration_s': 0.2})
    scenario = load_scenario(scen)
    trace, _ = simulate(scenario)
    bag = write_run(tmp_path / 'src', scenario, trace)
    res = subprocess.run([sys.executable, '-m', 'hydro_ftc.app.cli', 'replay', str(bag),
                          '--publish', '--rate', '4', '--wait-s', '1.0'], env=probe.env,
                         cwd=ROOT, capture_output=True, text=True, timeout=HANG_TIMEOUT_S)
    time.sleep(0.5)
    received = len(probe.rows[topics.STATE])
    assert res.returncode == 0, res.stderr
    used = re.search(r'publishing on ROS_DOMAIN_ID=(\d+), a free domain', res.stderr)
    assert used and int(used.group(1)) != probe.domain_id, res.stderr
    assert 'published ' in res.stderr and 'published 0 ' not in res.stderr, res.stderr
    assert received == 0, f'{received} replayed states reached the current domain'


FOREIGN_RESIDUALS = [1e6 + j for j in range(20)]


@pytest.mark.parametrize('layout', ['separate', 'composed'])
def test_9_foreign_residuals_are_recorded_beside_the_detectors(tmp_path, probe, layout):
    """/hydro/residual carries no run token, and in lockstep the recorder writes the detector's
    from its status log: another publisher's residuals on the topic (a plain node, which no
    loop node subscribes) are still in the bag, a record of the wire - every one, and the
    detector's each once - and the recorder names the publisher."""
    import rclpy
    from std_msgs.msg import Float64

    from hydro_ftc.bag.cdr import RawCodec, decode_float64
    from hydro_ftc.bag.reader import read_messages
    from hydro_ftc.ros import qos
    writer = []

    def during(graph):  # from sample 500 (after_sample below)
        node = rclpy.create_node('residual_writer')
        writer.append(node)
        pub = node.create_publisher(Float64, topics.RESIDUAL, qos.SAMPLE_PUB)
        deadline = time.monotonic() + 30  # the probe's subscription and the recorder's
        while pub.get_subscription_count() < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        for v in FOREIGN_RESIDUALS:
            pub.publish(Float64(data=v))
    try:
        scenario, _, run = run_graph(tmp_path, 'fault_free.yaml', {'sim.duration_s': 6.0},
                                     'res', probe=probe, layout=layout, record=True,
                                     # once the run goes: the recorder has taken
                                     # /hydro/residual from the log by then (a publisher it
                                     # sees before the log would have it subscribe the
                                     # topic as any other)
                                     after_sample=500, during=during)
    finally:
        for node in writer:
            node.destroy_node()
    bag = tmp_path / 'run_res' / 'bag'
    codec = RawCodec(topics.DETECTOR_STATUS_FIELDS)
    i = topics.DETECTOR_STATUS_RECORD.index('residual')
    own = sorted(codec.decode(m.data)[i] for m in read_messages(bag, [topics.DETECTOR_STATUS]))
    got = [decode_float64(m.data) for m in read_messages(bag, [topics.RESIDUAL])]
    assert len(own) == scenario.n_samples
    assert sorted(v for v in got if v >= 1e6) == FOREIGN_RESIDUALS
    assert sorted(v for v in got if v < 1e6) == own
    log = Path(run['nodes']['recorder']['log']).read_text()
    assert (f"{topics.RESIDUAL} has publishers other than its log's (residual_writer)"
            in log), log
