"""Every topic plottable by name in Foxglove and PlotJuggler (issue 16 B): the JointState
series, the offline ``bag export --format mcap``, the live bridge's rule, and the shipped
layouts checked against the one schema (core/topics.py)."""
import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from analysis_helpers import ROOT, cli, write_run
from hydro_ftc.analysis import layouts
from hydro_ftc.bag.plot_series import (JOINT_STATE, PLOT_PREFIX, PLOT_SERIES, SERIES_BY_RECORD,
                                       decode_joint_state)
from hydro_ftc.core import topics
from hydro_ftc.core.params import load_scenario, with_overrides
from hydro_ftc.core.simulator import simulate
from hydro_ftc.bag.plot_series import Bridge

LAYOUT_DIR = ROOT / 'docs' / 'layouts'


def test_every_record_type_has_a_series_named_by_the_schema():
    assert set(PLOT_SERIES) == {r.topic for r in topics.RECORDS}
    for rec in topics.RECORDS:
        s = PLOT_SERIES[rec.topic]
        assert s.topic == f'{PLOT_PREFIX}/{rec.name}'
        vals = np.arange(len(rec.fields), dtype=float) * 0.5 + 1.0
        vals[1] = 6.023
        stamp, names, got = decode_joint_state(s.encode(6.023, vals))
        assert names == list(rec.fields) and np.array_equal(got, vals)
        assert stamp == pytest.approx(6.023, abs=1e-9)


def test_joint_state_bytes_are_what_rclpy_reads():
    serialization = pytest.importorskip('rclpy.serialization')
    from sensor_msgs.msg import JointState
    s = SERIES_BY_RECORD['controller_status']
    vals = np.linspace(-1, 1, len(s.fields))
    msg = serialization.deserialize_message(s.encode(12.5, vals), JointState)
    assert list(msg.name) == list(s.fields) and np.allclose(msg.position, vals)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 500_000_000)
    assert len(msg.velocity) == 0 and len(msg.effort) == 0


@pytest.fixture(scope='module')
def bag(scenarios_dir, tmp_path_factory):
    scen = with_overrides(load_scenario(scenarios_dir / 'case1.yaml'),
                          {'sim.duration_s': 1.0, 'fault.t_f_s': 0.5})
    trace, _ = simulate(scen)
    return write_run(tmp_path_factory.mktemp('plot') / 'run', scen, trace), trace


def test_export_mcap_has_one_named_message_per_sample_for_every_topic(bag, tmp_path):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    src, trace = bag
    out = tmp_path / 'plot'
    proc = cli(['bag', 'export', str(src), '--format', 'mcap', '--out', str(out)])
    assert proc.returncode == 0, proc.stderr
    store = get_typestore(Stores.ROS2_JAZZY)
    got = {}
    with Reader(out) as reader:      # an independent reader: metadata + schema + CDR
        conns = {c.topic: c for c in reader.connections}
        for rec in topics.RECORDS:
            assert conns[PLOT_SERIES[rec.topic].topic].msgtype == JOINT_STATE
            assert rec.topic in conns                  # the original topics are kept
        for conn, _, raw in reader.messages():
            if conn.topic.startswith(PLOT_PREFIX):
                msg = store.deserialize_cdr(raw, conn.msgtype)
                got.setdefault(conn.topic, []).append(msg)
    n = len(trace['t_s'])
    for rec in topics.RECORDS:                   # batched topics too: one message per row
        msgs = got[PLOT_SERIES[rec.topic].topic]
        assert len(msgs) == n, rec.topic
        assert list(msgs[0].name) == list(rec.fields)
        for field in rec.values_fields:
            col = np.array([m.position[rec.index(field)] for m in msgs])
            assert np.array_equal(col, np.asarray(trace[field], float)), (rec.topic, field)
        stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in msgs])
        assert np.allclose(stamps, trace['t_s'], atol=1e-9)
    assert cli(['bag', 'export', str(src), '--format', 'mcap', '--out',
                str(out)]).returncode == 2          # never over an existing directory


def test_bridge_publishes_every_row_and_decimates():
    sent = []
    b = Bridge(lambda t, d: sent.append((t, d)))
    rec = topics.PLANT_TRUTH_RECORD
    rows = np.zeros((10, len(rec.fields)))
    rows[:, 0] = np.arange(100, 110)
    rows[:, 1] = rows[:, 0] * 1e-3
    from hydro_ftc.bag import cdr
    b.on_message(rec.topic, cdr.encode_rows(rec.fields, rows, batched=True))
    assert len(sent) == 10 and {t for t, _ in sent} == {'/hydro/plot/plant_truth'}
    assert decode_joint_state(sent[3][1])[2][0] == 103
    b.on_message(rec.topic, b'garbage')
    b.on_message(rec.topic, cdr.encode_rows(topics.COMMAND_FIELDS, [[1, 0.001, 2.0]]))
    assert b.rejected == 2
    sent.clear()
    b10 = Bridge(lambda t, d: sent.append(d), every=5)
    b10.on_message(rec.topic, cdr.encode_rows(rec.fields, rows, batched=True))
    assert [decode_joint_state(d)[2][0] for d in sent] == [100, 105]


def _schema_field(topic, field):
    """The record type a /hydro/plot/<record> topic stands for, and the field's index."""
    assert topic.startswith(PLOT_PREFIX + '/'), topic
    rec = {r.name: r for r in topics.RECORDS}[topic[len(PLOT_PREFIX) + 1:]]
    return rec, rec.index(field)


WANTED = {('detector_status', 'v3'), ('detector_status', 'vr'), ('detector_status', 'i_m'),
          ('state', 'y_m'), ('controller_status', 'y_ref_m'),
          ('controller_status', 'theta_hat'), ('plant_truth', 'ct_true'),
          ('state', 'p1_pa'), ('state', 'p2_pa'), ('command', 'u_v'),
          ('plant_truth', 'fault_leak_lpm'), ('controller_status', 'leak_lpm_est')}
"""The series issue 16 names: V3 vs Vr with I_m, y vs y_ref, theta_hat vs C_t, P1/P2, u,
leak L/min."""


def test_shipped_foxglove_layout_references_resolve_in_the_schema():
    data = json.loads((LAYOUT_DIR / layouts.FOXGLOVE_FILE).read_text())
    assert data == json.loads(json.dumps(layouts.foxglove_layout()))   # current
    seen = set()
    panels = data['configById']
    assert len(panels) == 6
    for pid, cfg in panels.items():
        assert pid.startswith('Plot!') and cfg['title']
        for p in cfg['paths']:
            topic, rest = p['value'].split('.', 1)
            assert rest.startswith('position[') and rest.endswith(']')
            index = int(rest[len('position['):-1])
            rec = {r.name: r for r in topics.RECORDS}[topic.rsplit('/', 1)[1]]
            field = rec.fields[index]
            _schema_field(topic, field)
            assert p['label'] and p['timestampMethod'] == 'headerStamp'
            seen.add((rec.name, field))
    assert WANTED <= seen

    def ids(node):
        return [node] if isinstance(node, str) else ids(node['first']) + ids(node['second'])
    assert sorted(ids(data['layout'])) == sorted(panels)


def test_shipped_plotjuggler_layout_references_resolve_in_the_schema():
    text = (LAYOUT_DIR / layouts.PLOTJUGGLER_FILE).read_text()
    assert text == layouts.plotjuggler_layout()
    root = ET.fromstring(text)
    areas = root.findall('.//DockArea')
    assert len(areas) == 6 and all(a.get('name') for a in areas)
    seen = set()
    for curve in root.findall('.//curve'):
        topic, field, leaf = curve.get('name').rsplit('/', 2)
        assert leaf == 'position'
        rec, _ = _schema_field(topic, field)
        seen.add((rec.name, field))
    assert WANTED <= seen


@pytest.mark.graph
def test_live_bridge_republishes_a_replayed_run_by_name(bag):
    """replay --publish -> plot_bridge -> a subscriber of /hydro/plot/controller_status."""
    import os
    import subprocess
    import threading

    from rclpy.task import Future

    from analysis_helpers import python
    from hydro_ftc.graph_env import apply_to_current_process, graph_environment
    from hydro_ftc.ros.spin import spin
    src, trace = bag
    env = graph_environment()
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(ROOT), env.get('PYTHONPATH')]))
    apply_to_current_process()
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = rclpy.create_node('plot_listener')
    got = []
    node.create_subscription(JointState, '/hydro/plot/controller_status', got.append,
                             QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    bridge = subprocess.Popen([python(), '-m', 'hydro_ftc.app.cli', 'plot-bridge'], env=env,
                              cwd=str(ROOT), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True, start_new_session=True)
    # the bridge's publisher must be matched to this listener before the replay starts (the
    # replay waits only for its own subscribers - the bridge - not for the bridge's): on a
    # loaded host the listener otherwise discovered the bridge after its first ~400 samples
    import time
    deadline = time.monotonic() + 60.0
    while node.count_publishers('/hydro/plot/controller_status') == 0:
        assert bridge.poll() is None and time.monotonic() < deadline, 'bridge never came up'
        time.sleep(0.05)
    time.sleep(0.5)   # discovery names the writer; matching the reader follows in the same pass
    pub = subprocess.Popen([python(), '-m', 'hydro_ftc.app.cli', 'replay', str(src),
                            '--publish', '--current-domain', '--rate', '0.5', '--wait-s', '10',
                            '--topics', *PLOT_SERIES],   # the wait ends once the bridge has all
                           env=env,
                           cwd=str(ROOT), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                           text=True)
    done = Future()
    node.create_timer(0.1, lambda: done.set_result(True) if pub.poll() is not None else None)
    guard = threading.Timer(90.0, pub.kill)
    guard.start()
    try:
        spin(node, stop_future=done)
        end = Future()
        node.create_timer(1.0, lambda: end.set_result(True))
        spin(node, stop_future=end)            # the last rows in flight
    finally:
        guard.cancel()
        import signal
        bridge.send_signal(signal.SIGINT)
        out = bridge.communicate(timeout=60)[0]
        node.destroy_node()
        rclpy.try_shutdown()
    replay_err = pub.stderr.read()
    assert pub.returncode == 0 and bridge.returncode == 0, (out, replay_err)
    rec = topics.CONTROLLER_STATUS_RECORD
    samples = [int(m.position[0]) for m in got if list(m.name) == list(rec.fields)]
    n = len(trace['t_s'])
    assert len(set(samples)) >= 0.9 * n, (len(samples), min(samples, default=None), n, out,
                                          replay_err)
    m = got[-1]
    k = int(m.position[0])
    assert m.position[rec.index('theta_hat')] == trace['theta_hat'][k]
