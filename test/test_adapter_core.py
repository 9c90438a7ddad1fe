"""The live adapter's pure rule (core/adapter.py, issue 31 part 4): a driver's messages in, the
graph's state record per sample out; a late signal is no state (no decision downstream)."""
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from driver_bag import CMD, EXAMPLE_MAP, JOINTS, PA, PB
from hydro_ftc.bag import cdr
from hydro_ftc.core.adapter import DriverCheck, LiveMapper, live_mapping
from hydro_ftc.core.mapping import MappingError, load_mapping, parse_mapping

ROOT = Path(__file__).resolve().parent.parent

MS = 1_000_000


def feed(m, t_ns, y=0.01, v=0.2, p1=3.0e6, p2=2.0e6, joint='rod'):
    m.on_message(JOINTS, cdr.decode(cdr.JOINT_STATE, cdr.encode_joint_state(
        t_ns, ['other', joint], [9.0, y], [9.0, v])), t_ns)
    m.on_message(PA, cdr.decode(cdr.FLUID_PRESSURE, cdr.encode_fluid_pressure(t_ns, p1)), t_ns)
    m.on_message(PB, cdr.decode(cdr.FLUID_PRESSURE, cdr.encode_fluid_pressure(t_ns, p2)), t_ns)


def test_fresh_signals_make_the_state_of_the_sample_with_the_held_command():
    m = LiveMapper(load_mapping(EXAMPLE_MAP), ki_apv=4e-3)
    feed(m, 10 * MS)
    rec = m.sample(10, 10 * MS)
    assert (rec.sample, rec.t_s, rec.y_m, rec.v_mps, rec.p1_pa, rec.p2_pa) == (
        10.0, pytest.approx(0.01), 0.01, 0.2, 3.0e6, 2.0e6)
    assert rec.held_command_sample == -1 and rec.xv_a == 0.0    # no command yet
    assert m.on_command(10, 2.5, 10 * MS + MS // 5) == 2.5       # unit V: the same value
    feed(m, 11 * MS)
    rec = m.sample(11, 11 * MS)
    assert rec.held_command_sample == 10 and rec.xv_a == pytest.approx(4e-3 * 2.5)


def test_a_late_pressure_is_no_state_not_an_old_value():
    m = LiveMapper(load_mapping(EXAMPLE_MAP), ki_apv=4e-3)
    feed(m, 0)
    assert m.sample(3, 3 * MS) is not None          # 3 ms old: max_age_s
    m.on_message(JOINTS, cdr.decode(cdr.JOINT_STATE, cdr.encode_joint_state(
        4 * MS, ['rod'], [0.0], [0.0])), 4 * MS)
    assert m.sample(4, 4 * MS) is None              # the pressures are 4 ms old


def test_a_message_without_the_joint_is_rejected_and_counted_not_a_crash():
    m = LiveMapper(load_mapping(EXAMPLE_MAP), ki_apv=4e-3)
    feed(m, 0, joint='piston')
    assert m.rejected == {'y': 1, 'v': 1}
    assert m.sample(0, 0) is None


def test_the_command_goes_out_in_the_drivers_unit():
    doc = yaml.safe_load(EXAMPLE_MAP.read_text())
    doc['hydro_ftc_mapping']['command'] = {'topic': CMD, 'type': 'std_msgs/Float64',
                                           'unit': 'mV'}
    m = LiveMapper(parse_mapping(doc, 'map.yaml'), ki_apv=4e-3)
    assert m.on_command(0, 1.5, 0) == pytest.approx(1500.0)


def test_missing_samples_and_late_commands_are_counted_with_the_signal_ages():
    m = LiveMapper(load_mapping(EXAMPLE_MAP), ki_apv=4e-3)
    feed(m, 0)
    m.sample(1, MS // 2)                              # no command yet: late
    m.on_command(1, 1.0, MS // 2)
    m.sample(2, MS)                                   # command 1 held: in the design loop
    assert m.sample(6, 5 * MS) is None                # 5 ms old: missing
    s = m.stats()
    assert (s['samples_missing'], s['commands_late'], s['max_age_ms']) == (1, 1, 3.0)
    assert s['signal_age_ms']['max'] == pytest.approx(5.0)
    assert LiveMapper(load_mapping(EXAMPLE_MAP), 4e-3, max_age_s=0.01).max_age_ns == 10 * MS


def fed_check(mapper, n, period_ns=MS, p1=3.0e6):
    check = DriverCheck(mapper, messages=n)
    for i in range(n):
        feed(mapper, i * period_ns, p1=p1)
        for topic in (JOINTS, PA, PB):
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
    from hydro_ftc.ros.params import load_node_values, node_parameter_names
    assert 'adapter.mapping_file' in node_parameter_names('adapter')
    for node in ('plant', 'controller', 'detector'):
        assert not [n for n in node_parameter_names(node) if n.startswith('adapter.')]
    values = load_node_values('adapter', ['--ros-args', '--params-file',
                                          str(ROOT / 'config' / 'adapter.yaml'), '-p',
                                          'adapter.max_age_s:=0.005'])
    assert (values['adapter.mapping_file'], values['adapter.max_age_s']) == ('', 0.005)
    assert 'plant.ki_apv' in values and 'design.eps3' not in values
