"""Parameter files: defaults are the paper's tables; bad input names file, key, value, range."""
from pathlib import Path

import pytest

from hydro_ftc.app import simulate as sim_cli
from hydro_ftc.core.params import (SPECS, ParameterError, check_trace_memory, defaults_file,
                              load_scenario, load_yaml_file, parse_assignment,
                              read_ros_parameters, scenario_warnings, with_overrides)


def test_defaults_are_the_papers_tables():
    s = load_scenario()
    assert (s.plant.m_kg, s.plant.a1_m2, s.plant.b_nspm, s.plant.ps_pa) == (40.0, 1.92e-4, 45.0,
                                                                           7e6)
    assert (s.design.k1, s.design.k2s1, s.design.k3s1, s.design.delta_q) == (10, 2000, 50, 7200)
    assert (s.design.eps2, s.design.eps3, s.design.gamma) == (1.0, 1e5, 1e-21)
    assert s.plant.valve_model == 'second_order'
    assert set(read_ros_parameters(defaults_file())) == set(SPECS)


@pytest.mark.parametrize('yaml_text,key,fragment', [
    ('plant:\n      m_kg: -4.0', 'plant.m_kg', '(0, inf]'),
    ('design:\n      eps3: 0.0', 'design.eps3', '(0, inf]'),
    ('plant:\n      valve_model: third_order', 'plant.valve_model', "'second_order'"),
    ('design:\n      theta_min: 1.0e-6', 'design.theta_min', 'theta_max'),
    ('plant:\n      v01_m3: 1.0e-5', 'plant.v01_m3', 'A1*|y_min|'),
    ('plant:\n      m_kg: heavy', 'plant.m_kg', 'not a number'),
    ('plant:\n      mass: 3.0', 'plant.mass', 'not a hydro_ftc parameter'),
])
def test_bad_values_name_file_key_and_range(tmp_path, yaml_text, key, fragment):
    path = tmp_path / 'bad.yaml'
    path.write_text('/**:\n  ros__parameters:\n    ' + yaml_text + '\n')
    with pytest.raises(ParameterError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert key in msg and fragment in msg
    assert str(path) in msg or key == 'design.theta_min'


def test_not_ros_parameters_form_is_rejected(tmp_path):
    path = tmp_path / 'flat.yaml'
    path.write_text('plant:\n  m_kg: 3\n')
    with pytest.raises(ParameterError, match="no ros__parameters"):
        load_scenario(path)


def test_scientific_notation_floats_and_set_assignments():
    assert parse_assignment('design.eps3=2e5') == ('design.eps3', 2e5)
    assert parse_assignment('detector.latch=false') == ('detector.latch', False)
    assert parse_assignment('design.k1=12') == ('design.k1', 12.0)
    with pytest.raises(ParameterError):
        parse_assignment('design.nope=1')


def test_every_scenario_file_loads(scenarios_dir):
    files = sorted(Path(scenarios_dir).rglob('*.yaml'))
    assert len(files) == 9   # + excitation.yaml (issue 31)
    for f in files:
        s = load_scenario(f)
        assert s.name == f.stem


# --- issue #8: malformed input is an exit-2 message, never a traceback ---------------------

ROS_HEAD = '/**:\n  ros__parameters:\n'


def _simulate(capsys, *argv):
    code = sim_cli.main([*argv, '--no-plots', '--controller', 'nrc'])
    err = capsys.readouterr().err
    assert 'Traceback' not in err
    return code, err


def test_set_with_unparsable_value_exits_2_naming_set_key_and_range(capsys, scenarios_dir,
                                                                     tmp_path):
    code, err = _simulate(capsys, str(scenarios_dir / 'case1.yaml'), '--set', 'fault.ct=[1,2',
                          '--out', str(tmp_path))
    assert code == 2
    assert '--set' in err and "'fault.ct'" in err and 'cannot parse' in err
    assert '[0, 0.001]' in err


@pytest.mark.parametrize('text, words', [
    ('fault.ct=', ['no value']),
    ('fault.ct=-1', ['outside the allowed range', '[0, 0.001]']),
    ('plant.substeps=2.5', ['not an integer', '[1, 10000]']),
    ('plant.substeps=' + '9' * 5000, ['plant.substeps']),
    ('sim.duration_s=.inf', ['not finite']),
    ('detector.latch=maybe', ['not a bool']),
    ('fault.ct', ['expected KEY=VALUE']),
    ('fault.cT=1', ['not a hydro_ftc parameter']),
])
def test_bad_set_assignments(text, words):
    with pytest.raises(ParameterError) as err:
        parse_assignment(text)
    msg = str(err.value)
    assert msg.startswith('--set') and all(w in msg for w in words)
    assert len(msg) < 400


def test_set_values_are_checked_and_converted():
    assert parse_assignment('plant.substeps=4.0') == ('plant.substeps', 4)
    assert parse_assignment(' fault.ct = 1e-7') == ('fault.ct', 1e-7)


@pytest.mark.parametrize('content, words', [
    (ROS_HEAD.encode() + b'    fault:\n      ct: 1.0e-7 \xff\xfe\n', ['not UTF-8', 'line 4']),
    (b'\xff\xfe' + ROS_HEAD.encode('utf-16-le'), ['not UTF-8', 'line 1']),
    (b'- a\n- b\n', ['expected a mapping', 'list']),
    (b'just text\n', ['expected a mapping', 'str']),
    (b'', ['empty']),
    ((ROS_HEAD + '    fault:\n      ct: 1.0e-7\n      ct: 2.0e-7\n').encode(),
     ['duplicate key', "'ct'", 'line 5']),
    ((ROS_HEAD + '    fault:\n      ct: 1.0e-7\n    fault:\n      mu: 1.0\n').encode(),
     ['duplicate key', "'fault'"]),
    ((ROS_HEAD + '    fault:\n      ct: 1.0e-7\n    fault.ct: 2.0e-7\n').encode(),
     ["'fault.ct' is given twice"]),
    ((ROS_HEAD + '    fault: {ct: [1, \n').encode(), ['not valid YAML']),
])
def test_bad_files_exit_2_naming_the_file(capsys, tmp_path, content, words):
    path = tmp_path / 'bad.yaml'
    path.write_bytes(content)
    with pytest.raises(ParameterError) as err:
        load_scenario(path)
    assert str(path) in str(err.value) and all(w in str(err.value) for w in words), err.value
    code, err_text = _simulate(capsys, str(path), '--out', str(tmp_path / 'out'))
    assert code == 2 and str(path) in err_text


def test_unreadable_file_names_it(tmp_path):
    with pytest.raises(ParameterError, match='cannot read'):
        load_yaml_file(tmp_path / 'missing.yaml')
    with pytest.raises(ParameterError, match='cannot read'):
        load_scenario(tmp_path)


def test_yaml_merge_keys_are_not_duplicates(tmp_path):
    path = tmp_path / 'merge.yaml'
    path.write_text(ROS_HEAD + '    fault: {ct: 1.0e-7, mu: 5.0}\n'
                    'x: {ros__parameters: {<<: {ct: 1.0e-7}, mu: 5.0}}\n')
    assert load_yaml_file(path)['x']['ros__parameters'] == {'ct': 1e-7, 'mu': 5.0}


def test_run_too_long_for_memory_is_refused_before_allocating(capsys, monkeypatch,
                                                              scenarios_dir, tmp_path):
    def boom(*a, **k):
        raise AssertionError('simulate must not be called')
    monkeypatch.setattr(sim_cli, 'simulate', boom)
    code, err = _simulate(capsys, str(scenarios_dir / 'case1.yaml'), '--set',
                          'sim.duration_s=1e6', '--out', str(tmp_path))
    assert code == 2
    assert err.count('--set') == 1 and "'sim.duration_s'" in err and 'GiB' in err
    assert 'MemAvailable' in err and 'sim.duration_s <=' in err


def test_check_trace_memory_limit():
    s = load_scenario()  # 30 s at 1 kHz: 30000 samples
    assert check_trace_memory(s, fields=30, limit_bytes=30000 * 30 * 8) == 30000 * 30 * 8
    with pytest.raises(ParameterError, match=r'sim\.duration_s <= 29\.99'):
        check_trace_memory(s, fields=30, limit_bytes=30000 * 30 * 8 - 8 * 30 * 10)
    with pytest.raises(ParameterError, match='x 2 runs'):
        check_trace_memory(s, fields=30, copies=2, limit_bytes=30000 * 30 * 8)
    tiny = with_overrides(s, {'sim.control_period_s': 5e-324})
    with pytest.raises(ParameterError, match='unbounded'):
        check_trace_memory(tiny)


@pytest.mark.parametrize('overrides, words', [
    ({'fault.ct': 1e-7, 'fault.t_f_s': 30.0}, ['fault.t_f_s', 'never occurs']),
    ({'fault.ct': 1e-7, 'fault.t_f_s': 50.0}, ['fault.t_f_s', 'never occurs']),
    ({'fault.ct': 5e-7, 'design.theta_max': 4e-7}, ['design.theta_max', 'projection (22)']),
    ({'fault.ct': 1e-7, 'design.theta_min': 2e-7, 'design.theta_max': 6e-7},
     ['design.theta_min']),
    ({'detector.persistence_s': 5.0, 'sim.duration_s': 4.0}, ['persistence_s', 'never']),
    ({'fault.ct': 1e-7, 'fault.t_f_s': 6.0, 'detector.persistence_s': 5.0,
      'sim.duration_s': 10.0}, ['time left after the fault']),
    ({'design.gamma': 0.0, 'design.controller': 'ftc'}, ['design.gamma', 'NRC']),
    ({'sim.duration_s': 1.0005, 'sim.control_period_s': 0.001}, ['not a multiple']),
])
def test_scenario_warnings(overrides, words):
    warnings = scenario_warnings(with_overrides(load_scenario(), overrides))
    assert any(all(w in x for w in words) for x in warnings), warnings


def test_shipped_scenarios_have_no_warnings(scenarios_dir):
    for f in sorted(Path(scenarios_dir).rglob('*.yaml')):
        assert scenario_warnings(load_scenario(f)) == [], f


def test_simulate_prints_each_warning_once(capsys, scenarios_dir, tmp_path):
    code = sim_cli.main([str(scenarios_dir / 'case2.yaml'), '--no-plots', '--out', str(tmp_path),
                         '--set', 'sim.duration_s=0.02', '--set', 'design.theta_max=5e-8'])
    err = capsys.readouterr().err
    assert code == 0
    assert err.count('warning: fault.t_f_s') == 1 and err.count('warning: fault.ct') == 1


# --- the same checks when a node reads --params-file --------------------------------------

@pytest.mark.parametrize('content, words', [
    (ROS_HEAD.encode() + b'    fault:\n      ct: 1.0e-7 \xff\n', ['not UTF-8']),
    (b'[1, 2\n', ['not valid YAML']),
    (b'', ['empty']),
    ((ROS_HEAD + '    fault:\n      ct: 1.0e-7\n      ct: 2.0e-7\n').encode(), ['duplicate']),
])
def test_node_params_file_errors_exit_2_naming_the_file(capsys, tmp_path, content, words):
    from hydro_ftc.core import node_params
    path = tmp_path / 'node.yaml'
    path.write_bytes(content)
    args = ['--ros-args', '--params-file', str(path)]
    with pytest.raises(ParameterError) as err:
        node_params.load_node_values('plant', args)
    assert str(path) in str(err.value) and all(w in str(err.value) for w in words)
    with pytest.raises(SystemExit) as exit_:
        node_params.startup_or_exit('plant', args)
    assert exit_.value.code == 2
    out = capsys.readouterr().err
    assert str(path) in out and 'Traceback' not in out


def test_node_p_override_unparsable_names_key_and_range():
    from hydro_ftc.core import node_params
    with pytest.raises(ParameterError) as err:
        node_params.load_node_values('plant', ['--ros-args', '-p', 'fault.ct:=[1,'])
    assert 'command line -p' in str(err.value) and "'fault.ct'" in str(err.value)
    assert '[0, 0.001]' in str(err.value)
