"""The live adapter's pure rule (core/adapter.py, issue 31 part 4): a driver's messages in, the
graph's state record per sample out; a late signal is no state (no decision downstream)."""
import dataclasses
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from driver_bag import CMD, EXAMPLE_MAP, JOINTS, PA, PB
from hydro_ftc.bag import cdr
from hydro_ftc.core.adapter import (DriverCheck, LiveMapper, PublisherTrust, command_data,
                                    live_mapping, publishers_trusted)
from hydro_ftc.core.engine import InvalidRecord
from hydro_ftc.core.topics import CommandRecord
from hydro_ftc.core.mapping import MappingError, load_mapping, parse_mapping

ROOT = Path(__file__).resolve().parent.parent

MS = 1_000_000
T0 = 1_700_000_000 * 1_000_000_000   # the driver's clock (its stamps), not the adapter's


def msgs(k, y=0.01, v=0.2, p1=3.0e6, p2=2.0e6, joint='rod'):
    """The three messages of driver sample ``k`` (stamped T0 + k ms), decoded."""
    ns = T0 + k * MS
    return [(JOINTS, cdr.decode(cdr.JOINT_STATE, cdr.encode_joint_state(
        ns, ['other', joint], [9.0, y], [9.0, v]))),
        (PA, cdr.decode(cdr.FLUID_PRESSURE, cdr.encode_fluid_pressure(ns, p1))),
        (PB, cdr.decode(cdr.FLUID_PRESSURE, cdr.encode_fluid_pressure(ns, p2)))]


def feed(m, k, now_ns=None, **kw):
    """Sample ``k``'s messages received at ``now_ns`` (default k ms); what on_message returned."""
    now = k * MS if now_ns is None else now_ns
    return [m.on_message(topic, msg, now) for topic, msg in msgs(k, **kw)]


def started(**kw):
    m = LiveMapper(load_mapping(EXAMPLE_MAP), ki_apv=4e-3, **kw)
    m.start(0)
    return m


def test_a_complete_driver_sample_is_one_state_with_the_held_command():
    m = started()
    out = feed(m, 0)
    assert out[:2] == [None, None]            # incomplete until its last message
    rec = out[2]
    assert (rec.sample, rec.t_s, rec.y_m, rec.v_mps, rec.p1_pa, rec.p2_pa) == (
        0.0, 0.0, 0.01, 0.2, 3.0e6, 2.0e6)
    assert rec.held_command_sample == -1 and rec.xv_a == 0.0    # no command yet
    m.command_window(0)
    assert m.on_command(0, 2.5, MS // 5) == 2.5                  # unit V: the same value
    rec = feed(m, 1, p1=3.1e6)[2]
    assert (rec.sample, rec.p1_pa, rec.held_command_sample) == (1.0, 3.1e6, 0.0)
    assert rec.xv_a == pytest.approx(4e-3 * 2.5)


def test_a_burst_of_samples_is_never_mixed_and_each_sample_comes_once():
    """The driver publishes samples 0, 1 late, the executor delivers sample 1's position before
    sample 0's pressures: each state holds its own sample's values (the old adapter's tick
    sampled the newest of each signal: 1's position with 0's pressures, or 0 twice)."""
    m = started()
    (j0, a0), (pa0, b0), (pb0, c0) = msgs(0, y=0.0, p1=1e6)
    (j1, a1), (pa1, b1), (pb1, c1) = msgs(1, y=0.5, p1=2e6)
    got = [m.on_message(t, x, 100_000) for t, x in
           ((j0, a0), (j1, a1), (pa0, b0), (pa1, b1), (pb0, c0), (pb1, c1))]
    states = [r for r in got if r is not None]
    assert [(r.sample, r.y_m, r.p1_pa) for r in states] == [(0.0, 0.0, 1e6), (1.0, 0.5, 2e6)]
    assert feed(m, 1, 200_000) == [None, None, None]               # sample 1 again: dropped
    assert m.stats()['rejected'] == {'out_of_order': 1}


def test_a_late_sample_is_no_state_and_its_gap_is_counted():
    m = started()
    assert feed(m, 0)[2] is not None
    assert feed(m, 1, 1 * MS + 4 * MS)[2] is None      # 4 ms later than sample 0 was: too old
    assert feed(m, 2, 2 * MS + 100_000)[2].sample == 2.0
    assert feed(m, 5)[2].sample == 5.0                 # 3, 4 never came
    s = m.stats()
    assert (s['samples_missing'], s['max_age_ms']) == (3, 3.0)
    assert s['signal_age_ms']['max'] == pytest.approx(4.0, abs=0.01)
    assert LiveMapper(load_mapping(EXAMPLE_MAP), 4e-3, max_age_s=0.01).max_age_ns == 10 * MS


def test_a_sample_whose_messages_arrive_far_apart_is_no_state():
    m = started()
    (j, a), (pa, b), (pb, c) = msgs(0)
    m.on_message(j, a, 0)
    m.on_message(pa, b, MS)
    assert m.on_message(pb, c, 4 * MS) is None         # 4 ms between its first and last
    assert m.stats()['samples_missing'] == 1


def test_a_message_without_the_joint_is_rejected_and_counted_not_a_crash():
    m = started()
    assert feed(m, 0, joint='piston') == [None, None, None]
    assert m.rejected == {'y': 1}


def test_nothing_before_the_run_starts_and_the_first_sample_after_is_sample_0():
    m = LiveMapper(load_mapping(EXAMPLE_MAP), ki_apv=4e-3)
    assert feed(m, 7) == [None, None, None]
    m.start(8 * MS)
    assert feed(m, 9)[2].sample == 0.0 and feed(m, 10)[2].sample == 1.0
    assert m.due(8 * MS + 2_500_000) == 2


def test_unstamped_topics_complete_a_sample_with_one_new_message_each(tmp_path):
    doc = yaml.safe_load(EXAMPLE_MAP.read_text())
    for name in ('p1', 'p2'):
        doc['hydro_ftc_mapping']['signals'][name]['type'] = 'std_msgs/msg/Float64'
    m = LiveMapper(parse_mapping(doc, 'map.yaml'), ki_apv=4e-3)
    m.start(0)
    (j, a), _, _ = msgs(0)
    assert m.on_message(j, a, 10) is None
    assert m.on_message(PA, 3e6, 20) is None and m.on_message(PA, 3.1e6, 30) is None
    rec = m.on_message(PB, 2e6, 40)
    assert (rec.sample, rec.p1_pa, rec.p2_pa) == (0.0, 3.1e6, 2e6)
    assert m.on_message(PB, 2e6, 50) is None           # no new position, no new p1


def test_the_command_goes_out_in_the_drivers_unit():
    doc = yaml.safe_load(EXAMPLE_MAP.read_text())
    doc['hydro_ftc_mapping']['command'] = {'topic': CMD, 'type': 'std_msgs/Float64',
                                           'unit': 'mV'}
    m = LiveMapper(parse_mapping(doc, 'map.yaml'), ki_apv=4e-3)
    assert m.on_command(0, 1.5, 0) == pytest.approx(1500.0)


def test_a_command_is_taken_once_for_a_published_sample_only_and_late_ones_are_counted():
    m = started()
    feed(m, 0)
    feed(m, 1)                                         # no command for 0: late
    for bad in (2, -1):                                # ahead of the last state; never a state
        with pytest.raises(InvalidRecord, match='command for sample'):
            m.command_window(bad)
    m.command_window(1)
    m.on_command(1, 1.0, MS)
    with pytest.raises(InvalidRecord, match='answered up to 1'):
        m.command_window(1)
    assert feed(m, 2)[2].held_command_sample == 1.0    # in the design loop
    assert m.stats()['commands_late'] == 1


@pytest.mark.parametrize('count, names, trusted', [
    (1, ['controller'], True), (2, ['controller', 'intruder'], False),
    (2, ['controller'], False),                 # matched, not listed yet: not trusted
    (1, ['intruder'], False), (0, [], True)])
def test_only_the_runs_publishers_are_trusted(count, names, trusted):
    assert publishers_trusted(count, names, {'controller'}) is trusted


def fed_check(mapper, n, period_ns=MS, p1=3.0e6):
    check = DriverCheck(mapper, messages=n)
    for i in range(n):
        for topic, msg in msgs(i, p1=p1):
            mapper.on_message(topic, msg, i * period_ns)
            check.note(topic, i * period_ns * 1e-9)
    return check


TYPES = {JOINTS: 'sensor_msgs/msg/JointState', PA: 'sensor_msgs/msg/FluidPressure',
         PB: 'sensor_msgs/msg/FluidPressure'}


def test_the_driver_check_waits_for_messages_then_accepts_a_driver_that_fits():
    m = LiveMapper(load_mapping(EXAMPLE_MAP), ki_apv=4e-3)
    assert DriverCheck(m, messages=5).pending({}) == [
        f'0/5 messages on {t}' for t in (JOINTS, PA, PB)]
    assert fed_check(m, 5).pending(TYPES) == []


@pytest.mark.parametrize('case, words', [
    ('slow', "signal 'y' (/actuator/joint_states): 100 messages/s from the driver; period_s "
             "0.001 s needs 1000"),
    ('bar', "signal 'p1' (/actuator/pressure_a): median 30 Pa"),
    ('type', "signal 'p2': topic '/actuator/pressure_b' has type std_msgs/msg/Float64"),
])
def test_a_driver_that_does_not_fit_is_one_line_naming_the_signal(case, words):
    m = LiveMapper(load_mapping(EXAMPLE_MAP), ki_apv=4e-3)
    check = fed_check(m, 5, period_ns=10 * MS if case == 'slow' else MS,
                      p1=30.0 if case == 'bar' else 3.0e6)
    types = dict(TYPES, **({PB: 'std_msgs/msg/Float64'} if case == 'type' else {}))
    with pytest.raises(MappingError) as exc:
        check.pending(types)
    assert words in str(exc.value) and '\n' not in str(exc.value)


@pytest.mark.parametrize('change, words', [
    ({'path': ''}, 'adapter.mapping_file is empty'),
    ({'mode': 'lockstep'}, "mode 'lockstep': the adapter runs realtime only"),
    ({'period_s': 0.002}, "key 'period_s': 0.001 s, but the graph runs at "
                          "sim.control_period_s = 0.002 s"),
    ({'no_command': True}, "no 'command:' entry"),
])
def test_the_adapters_mapping_is_refused_in_one_line(tmp_path, change, words):
    doc = yaml.safe_load(EXAMPLE_MAP.read_text())
    if change.get('no_command'):
        del doc['hydro_ftc_mapping']['command']
    path = tmp_path / 'map.yaml'
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(MappingError, match=re.escape(words)):
        live_mapping(change.get('path', str(path)), change.get('period_s', 0.001),
                     change.get('mode', 'realtime'))
    assert live_mapping(str(EXAMPLE_MAP), 0.001).command is not None


def test_the_adapter_exits_2_before_ros_starts_on_a_bad_mapping(tmp_path):
    res = subprocess.run([sys.executable, '-m', 'hydro_ftc.ros.adapter_node', '--ros-args',
                          '--params-file', str(ROOT / 'config' / 'adapter.yaml'), '-p',
                          f'adapter.mapping_file:={tmp_path / "none.yaml"}'],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip().splitlines() == [
        f'adapter: mapping error: {tmp_path / "none.yaml"}: cannot read: No such file or '
        'directory'], res.stderr


def test_the_adapter_parameters_are_its_own_and_its_file_block_is_the_plants():
    from hydro_ftc.core.node_params import load_node_values, node_parameter_names
    assert 'adapter.mapping_file' in node_parameter_names('adapter')
    for node in ('plant', 'controller', 'detector'):
        assert not [n for n in node_parameter_names(node) if n.startswith('adapter.')]
    values = load_node_values('adapter', ['--ros-args', '--params-file',
                                          str(ROOT / 'config' / 'adapter.yaml'), '-p',
                                          'adapter.max_age_s:=0.005'])
    assert (values['adapter.mapping_file'], values['adapter.max_age_s']) == ('', 0.005)
    assert 'plant.ki_apv' in values and 'design.eps3' not in values


def test_a_missing_command_is_reported_once_per_outage():
    m = LiveMapper(load_mapping(EXAMPLE_MAP), ki_apv=4e-3)
    assert m.command_overdue(50 * MS, 20 * MS) is None            # not started
    m.start(0)
    assert m.command_overdue(20 * MS, 20 * MS) is None
    assert m.command_overdue(21 * MS, 20 * MS) == pytest.approx(0.021)
    assert m.command_overdue(30 * MS, 20 * MS) is None            # reported already
    feed(m, 30)
    m.on_command(0, 1.0, 31 * MS)
    assert m.command_overdue(40 * MS, 20 * MS) is None
    assert m.command_overdue(52 * MS, 20 * MS) == pytest.approx(0.021)


def test_the_trust_asks_the_graph_only_when_the_count_moves_and_takes_the_first_publishers():
    expected, asked, moved = {'/cmd': {'controller'}}, [], []
    trust = PublisherTrust(expected)

    def judge(topic, count, names):
        return trust.judge(topic, count, lambda: asked.append(topic) or names, moved.append)
    assert judge('/cmd', 1, ['controller']) and judge('/cmd', 1, ['controller'])
    assert asked == ['/cmd']                                       # once per count
    assert not judge('/cmd', 2, ['controller'])                    # matched, not listed yet
    assert not judge('/cmd', 3, ['controller', 'intruder', 'x'])
    assert judge('/drv', 1, ['driver']) and expected['/drv'] == {'driver'}   # the first
    assert not judge('/drv', 2, ['driver', 'intruder']) and judge('/drv', 1, ['driver'])
    assert moved == asked == ['/cmd', '/cmd', '/cmd', '/drv', '/drv', '/drv']


def test_a_message_or_command_not_heard_is_a_stray_never_a_state_or_a_drive():
    m = started()
    (j, a), _, _ = msgs(0)
    with pytest.raises(InvalidRecord, match='no state while it is there') as exc:
        m.on_message(j, a, 0, heard=False)
    assert exc.value.kind == 'stray' and m.pending == {}
    feed(m, 0)
    cmd = CommandRecord(0.0, 0.0, 7.77)
    with pytest.raises(InvalidRecord, match='no command goes to the driver'):
        m.take_command(cmd, False, MS)
    assert m.command is None and m.take_command(cmd, True, MS) == 7.77


def test_no_state_from_sample_n_on_and_the_command_data_of_each_type():
    m = LiveMapper(load_mapping(EXAMPLE_MAP), ki_apv=4e-3, n_samples=2)
    m.start(0)
    assert [feed(m, k)[2] is not None for k in range(3)] == [True, True, False]
    sig = load_mapping(EXAMPLE_MAP).command
    assert command_data(sig, 1.5) == 1.5
    multi = dataclasses.replace(sig, type_name='std_msgs/msg/Float64MultiArray', index=2)
    assert command_data(multi, 1.5) == [0.0, 0.0, 1.5]


def test_stats_since_a_count_cover_only_the_ages_added_since():
    """The node's periodic diagnostics take the ages since their last call (``since``); the
    end line (no ``since``) the whole run. Whole-run percentiles at every diagnostics period
    were the 10 min live run's stall, growing with the ring (docs/identification.md, 5)."""
    m = started()
    for age in (0.004, 0.001, 0.002):
        m.ages.add(age)
    assert m.stats()['signal_age_ms']['max'] == pytest.approx(4.0)
    got = m.stats(since=1)['signal_age_ms']
    assert (got['max'], got['median']) == (pytest.approx(2.0), pytest.approx(1.5))
    assert m.stats(since=m.ages.count)['signal_age_ms']['max'] is None


def test_the_node_diagnostics_report_the_period_s_ages_not_the_whole_run_s():
    """AdapterNode._diagnose: each call reports the ages added since the previous one (the
    mark advances), so its cost is one diagnostics period's, whatever the run's length."""
    from types import SimpleNamespace
    from hydro_ftc.ros.adapter_node import AdapterNode
    from hydro_ftc.ros.diagnostics import Status
    m = started()
    node = SimpleNamespace(live=m, running=True, diag_mark=0, input_values=lambda: [],
                           traffic=SimpleNamespace(as_text=lambda: ''))

    def diagnose():
        st = Status('hydro_ftc/adapter')
        AdapterNode._diagnose(node, st)
        return dict(st.values)
    for _ in range(1000):
        m.ages.add(0.05)            # a stall early in the run
    assert "'max': 50.0" in diagnose()['signal_age_ms']
    for _ in range(10):
        m.ages.add(0.001)
    assert "'max': 1.0" in diagnose()['signal_age_ms']     # this period's only
    assert node.diag_mark == 1010
