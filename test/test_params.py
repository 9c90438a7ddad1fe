"""Parameter files: defaults are the paper's tables; bad input names file, key, value, range."""
from pathlib import Path

import pytest

from hydro_ftc.params import (SPECS, ParameterError, defaults_file, load_scenario,
                              parse_assignment, read_ros_parameters)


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
    assert len(files) == 8
    for f in files:
        s = load_scenario(f)
        assert s.name == f.stem
