"""The mapping file of a driver's topics and a driver's bag read through it (issue 31 part 1):
core/mapping.py, analysis/mapped_bag.py, the JointState / FluidPressure CDR of bag/cdr.py."""
import numpy as np
import pytest
import yaml

from driver_bag import CMD, EXAMPLE_MAP, PB, write_driver_bag
from hydro_ftc.analysis.mapped_bag import load_mapped_trace
from hydro_ftc.bag import cdr
from hydro_ftc.core.mapping import MappingError, load_mapping, parse_mapping

SIM = {'t_s': np.arange(400) * 1e-3, 'y_m': 0.1 * np.sin(np.arange(400) * 0.01),
       'v_mps': np.cos(np.arange(400) * 0.01), 'p1_pa': 3.0e6 + 1e4 * np.arange(400),
       'p2_pa': np.full(400, 2.5e6), 'u_v': np.linspace(-1, 1, 400)}


def example_doc():
    return yaml.safe_load(EXAMPLE_MAP.read_text())


def test_the_example_mapping_loads_with_its_units_and_joint():
    m = load_mapping(EXAMPLE_MAP)
    assert m.period_s == 1e-3 and m.max_age_s == 3e-3
    assert m.signals['y'].joint == 'rod' and m.signals['y'].field == 'position'
    assert m.signals['p1'].type_name == cdr.FLUID_PRESSURE and m.signals['p1'].factor == 1.0
    assert m.command is not None and m.command.topic == CMD


@pytest.mark.parametrize('change, words', [
    (lambda s: s.pop('p2'), ["signal 'p2'", 'missing', 'required: y, p1, p2, u']),
    (lambda s: s['p1'].update(type='sensor_msgs/msg/Temperature'),
     ["signal 'p1'", "key 'type'", 'sensor_msgs/msg/FluidPressure']),
    (lambda s: s['p1'].update(unit='psia'), ["signal 'p1'", "key 'unit'", 'bar', 'psi']),
    (lambda s: s['y'].pop('joint'), ["signal 'y'", "key 'joint'", 'joint name']),
    (lambda s: s['y'].update(field='angle'), ["signal 'y'", "key 'field'", 'position, velocity']),
    (lambda s: s['u'].update(type='std_msgs/Float64MultiArray'), ["signal 'u'", "key 'index'"]),
    (lambda s: s.update(x={'topic': '/x'}), ["signal 'x' unknown", 'allowed: y, v, p1']),
])
def test_a_wrong_mapping_is_one_line_naming_the_signal_and_what_is_allowed(change, words):
    doc = example_doc()
    change(doc['hydro_ftc_mapping']['signals'])
    with pytest.raises(MappingError) as err:
        parse_mapping(doc, 'map.yaml')
    text = str(err.value)
    assert '\n' not in text and text.startswith('map.yaml: ')
    for w in words:
        assert w in text, text


def test_a_float64_multi_array_index_and_a_scale_give_the_si_value():
    doc = example_doc()
    doc['hydro_ftc_mapping']['signals']['p1'] = {
        'topic': '/p', 'type': 'std_msgs/Float64MultiArray', 'index': 2, 'unit': 'bar',
        'scale': 2.0}
    m = parse_mapping(doc, 'map.yaml')
    from hydro_ftc.core.mapping import extract
    msg = cdr.decode(cdr.FLOAT64_MULTI_ARRAY, cdr.encode_float64_multi_array([1.0, 2.0, 17.5]))
    assert extract(m.signals['p1'], msg) == pytest.approx(17.5 * 1e5 * 2.0)
    short = cdr.decode(cdr.FLOAT64_MULTI_ARRAY, cdr.encode_float64_multi_array([1.0]))
    with pytest.raises(MappingError, match="signal 'p1'.*index 2 out of range"):
        extract(m.signals['p1'], short)


def test_joint_state_and_fluid_pressure_decode_what_rclpy_serializes():
    rclpy_ser = pytest.importorskip('rclpy.serialization')
    from sensor_msgs.msg import FluidPressure, JointState
    js = JointState(name=['a', 'rod'], position=[1.5, -2.0], velocity=[], effort=[0.25, 3.0])
    js.header.stamp.sec, js.header.stamp.nanosec, js.header.frame_id = 7, 9, 'base'
    got = cdr.decode(cdr.JOINT_STATE, rclpy_ser.serialize_message(js))
    assert got.name == ('a', 'rod') and got.frame_id == 'base' and got.stamp.ns == 7_000_000_009
    assert list(got.position) == [1.5, -2.0] and len(got.velocity) == 0
    assert list(got.effort) == [0.25, 3.0]
    back = rclpy_ser.deserialize_message(
        cdr.encode_joint_state(7_000_000_009, ['a', 'rod'], [1.5, -2.0], [], [0.25, 3.0],
                               'base'), JointState)
    assert list(back.name) == ['a', 'rod'] and list(back.effort) == [0.25, 3.0]
    fp = FluidPressure(fluid_pressure=3.5e6, variance=4.0e8)
    got = cdr.decode(cdr.FLUID_PRESSURE, rclpy_ser.serialize_message(fp))
    assert (got.fluid_pressure, got.variance) == (3.5e6, 4.0e8)
    back = rclpy_ser.deserialize_message(cdr.encode_fluid_pressure(0, 2.0e6, 1.0), FluidPressure)
    assert back.fluid_pressure == 2.0e6


def test_a_driver_bag_through_the_mapping_is_the_trace_it_was_written_from(tmp_path):
    bag = write_driver_bag(tmp_path / 'bag', SIM)
    trace, notes = load_mapped_trace(bag, load_mapping(EXAMPLE_MAP), ki_apv=4e-3)
    assert notes == []
    assert np.array_equal(trace['sample'], np.arange(400))
    np.testing.assert_allclose(trace['t_s'], SIM['t_s'], atol=1e-12)
    for f in ('y_m', 'v_mps', 'p1_pa', 'p2_pa'):
        np.testing.assert_array_equal(trace[f], SIM[f])
    # the command held before sample k is the one sent after sample k - 1
    np.testing.assert_array_equal(trace['u_v'][1:], SIM['u_v'][:-1])
    np.testing.assert_array_equal(trace['xv_a'][1:], 4e-3 * SIM['u_v'][:-1])
    assert trace['held_command_sample'][0] == -1
    np.testing.assert_array_equal(trace['held_command_sample'][1:], np.arange(399))


def test_late_pressures_are_missing_samples_not_values(tmp_path):
    drop = np.zeros(400, bool)
    # 10 ms without pressures (100..109): the nearest within max_age_s = 3 ms is missing for
    # 103..107 (the pressures of 99 and 110 are logged 1 and 2 us after their sample)
    drop[100:110] = True
    bag = write_driver_bag(tmp_path / 'bag', SIM, drop=drop)
    trace, notes = load_mapped_trace(bag, load_mapping(EXAMPLE_MAP), ki_apv=4e-3)
    k = trace['sample']
    missing = sorted(set(range(400)) - set(k.astype(int).tolist()))
    assert missing == list(range(103, 108)), missing
    assert any('5 sample(s) without a fresh value' in n for n in notes), notes


@pytest.mark.parametrize('case, words', [
    ('missing topic', ["signal 'p1'", "topic '/actuator/pressure_a' is not in the bag"]),
    ('wrong type', ["signal 'p1'", 'has type std_msgs/msg/Float64 in the bag',
                    'sensor_msgs/msg/FluidPressure']),
    ('bar as Pa', ["signal 'p1'", 'median', 'bar = 1e5 Pa']),
    ('absent joint', ["signal 'y'", "joint 'piston' not in the message's names ('other', 'rod')"]),
])
def test_a_bag_that_does_not_fit_its_mapping_is_one_line_naming_the_signal(tmp_path, case,
                                                                           words):
    doc = example_doc()
    sig = doc['hydro_ftc_mapping']['signals']
    kw = {}
    if case == 'missing topic':
        kw['pressure_topics'] = ('/somewhere/else', PB)
    elif case == 'wrong type':
        kw['pressure_type'] = cdr.FLOAT64
    elif case == 'bar as Pa':
        kw['pressure_factor'] = 1e5
    else:
        sig['y']['joint'] = sig['v']['joint'] = 'piston'
    bag = write_driver_bag(tmp_path / 'bag', SIM, **kw)
    with pytest.raises(MappingError) as err:
        load_mapped_trace(bag, parse_mapping(doc, 'map.yaml'), ki_apv=4e-3)
    text = str(err.value)
    assert '\n' not in text and text.startswith('map.yaml: ')
    for w in words:
        assert w in text, text


@pytest.mark.parametrize('lone_file', [False, True], ids=['bag_dir', 'mcap_file'])
def test_a_truncated_mcap_is_one_line_naming_the_file_for_each_command(tmp_path, lone_file):
    from analysis_helpers import cli
    bag = write_driver_bag(tmp_path / 'bag', SIM)
    mcap = next(bag.glob('*.mcap'))
    with open(mcap, 'r+b') as f:  # a copy cut short: the recorder killed, a partial transfer
        f.truncate(mcap.stat().st_size // 2)
    target = mcap if lone_file else bag
    if lone_file:
        (bag / 'metadata.yaml').unlink()
    model = 'config/scenarios/excitation.yaml'
    for args in (['identify', str(target), '--map', str(EXAMPLE_MAP), '--params', model,
                  '--out', str(tmp_path / 'out.yaml')],
                 ['replay', str(target), '--map', str(EXAMPLE_MAP), '--params', model],
                 ['design-threshold', '--from-bag', str(target), '--map', str(EXAMPLE_MAP),
                  '--params', model]):
        res = cli(args)
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2 and len(lines) == 1, (args[0], res.stderr)
        assert 'damaged or truncated MCAP' in lines[0] and str(mcap) in lines[0], lines[0]
