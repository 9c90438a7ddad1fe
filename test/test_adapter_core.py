"""The live adapter's pure rule (core/adapter.py, issue 31 part 4): a driver's messages in, the
graph's state record per sample out; a late signal is no state (no decision downstream)."""
import pytest
import yaml

from driver_bag import CMD, EXAMPLE_MAP, JOINTS, PA, PB
from hydro_ftc.bag import cdr
from hydro_ftc.core.adapter import LiveMapper
from hydro_ftc.core.mapping import load_mapping, parse_mapping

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
