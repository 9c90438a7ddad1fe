"""One declaration per parameter (issue 15): the dataclasses, the shipped YAML, the ROS
descriptors, the report names and the "did you mean" hint all follow core.params.SPECS."""
import dataclasses
import textwrap
from types import SimpleNamespace

import pytest
from rclpy.parameter import Parameter

from hydro_ftc.core import params as core
from hydro_ftc.core.params import (GROUP_CLASSES, NODE_SPECS, SPECS, DetectorParams,
                                   ParameterError,
                                   defaults_file, load_scenario, package_root, parse_assignment,
                                   read_ros_parameters)
from hydro_ftc.core import node_params
from hydro_ftc.ros import params as ros_params


def test_shipped_yaml_holds_exactly_the_declared_defaults():
    shipped = read_ros_parameters(defaults_file())
    assert set(shipped) == set(SPECS)
    wrong = {k: (shipped[k], core.DEFAULTS[k]) for k in SPECS
             if SPECS[k].check(shipped[k], 'yaml') != core.DEFAULTS[k]}
    assert wrong == {}, f'config/hydro_ftc.yaml disagrees with the declaration: {wrong}'


@pytest.mark.parametrize('path', sorted((package_root() / 'config' / 'scenarios').rglob('*.yaml')),
                         ids=lambda p: str(p.relative_to(package_root())))
def test_every_shipped_scenario_uses_declared_keys_with_valid_values(path):
    keys = read_ros_parameters(path)
    assert set(keys) <= set(SPECS)
    scenario = load_scenario(path)
    flat = scenario.flat()
    assert all(flat[k] == SPECS[k].check(v, str(path)) for k, v in keys.items())


def test_dataclass_defaults_are_the_declared_defaults():
    # detector.gap_holdoff_s was 0.1 in the dataclass but fell back to 0.0 in the detector
    for group, cls in GROUP_CLASSES.items():
        obj = cls()
        for f in dataclasses.fields(cls):
            assert getattr(obj, f.name) == core.DEFAULTS[f'{group}.{f.name}'], f'{group}.{f.name}'
            assert f.type == SPECS[f'{group}.{f.name}'].kind
    assert DetectorParams().gap_holdoff_s == core.DEFAULTS['detector.gap_holdoff_s'] == 0.1


def test_a_field_that_is_not_declared_fails_at_class_creation():
    with pytest.raises(TypeError, match='differ from the declared'):
        @dataclasses.dataclass(frozen=True)
        @core._declared('fault')
        class Wrong:
            ct: float = core.DECLARED
            mu: float = core.DECLARED
    with pytest.raises(TypeError, match='declared float'):
        @dataclasses.dataclass(frozen=True)
        @core._declared('sim')
        class WrongType:
            duration_s: str = core.DECLARED
            control_period_s: float = core.DECLARED


def test_a_declaration_with_a_default_out_of_its_range_is_rejected():
    with pytest.raises(ParameterError, match='outside the allowed range'):
        core.Spec('x.y', 'float', 0.0, 1.0, default=2.0)
    with pytest.raises(ValueError, match='no default'):
        core.Spec('x.y', 'float')


def test_writable_and_descriptors_follow_the_declared_live_flag():
    live = {k for k, s in SPECS.items() if s.live}
    assert live >= {'fault.ct', 'fault.mu', 'fault.t_f_s', 'detector.persistence_s',
                    'detector.gap_holdoff_s'}
    for node, groups in node_params.NODE_GROUPS.items():
        assert node_params.WRITABLE[node] == {k for k in live if k.split('.')[0] in groups}
    assert node_params.WRITABLE['controller'] == set()
    for key in ('fault.ct', 'plant.m_kg'):
        d = ros_params.descriptor(SPECS[key], read_only=key not in live)
        assert d.read_only is (key not in live)


MAX_DESCRIPTION = 160
"""Characters of a declared description (the descriptor adds the unit and the range)."""


def test_every_ros_description_is_one_short_statement_with_unit_and_range():
    """What ``ros2 param describe`` shows: the description - at most MAX_DESCRIPTION characters,
    no document reference (the why goes to docs) - then the unit and the allowed range. Until
    issue 30 seven read as essays (command_timeout_s 232 characters, failsafe_hold_damping_vspm
    a measurement story citing docs/architecture.md)."""
    every = {**SPECS, **NODE_SPECS}
    essays = {k: len(s.description) for k, s in every.items()
              if len(s.description) > MAX_DESCRIPTION or 'docs/' in s.description}
    assert essays == {}
    spec = NODE_SPECS['command_timeout_s']
    d = ros_params.descriptor(spec, read_only=True)
    assert d.description == f'{spec.description} [s]; allowed: {spec.range_text()}'


@pytest.mark.parametrize('key, name', [
    ('detector.persistence_s', 'detector persistence (s)'),
    ('fault.ct', 'fault leak coefficient C_t (m^3/(s*sqrt(Pa)))'),
    ('plant.fe_step_t_s', 'plant fe step t (s)'),
    ('mismatch.beta_e', 'mismatch beta e'),
    ('command_timeout_s', 'command timeout (s)'),
    ('not.a_key', 'not.a_key'),
])
def test_display_name(key, name):
    assert core.display_name(key) == name


def _scenario_file(tmp_path, body):
    f = tmp_path / 's.yaml'
    f.write_text('/**:\n  ros__parameters:\n' + textwrap.indent(textwrap.dedent(body), '    '))
    return f


# 'persistance' (misspelt leaf): the hint came only from the campaign spec before; now every
# entry point gives the same one
@pytest.mark.parametrize('entry', ['scenario', 'set', 'campaign', 'node'])
def test_the_same_did_you_mean_hint_everywhere(tmp_path, entry):
    want = "did you mean 'detector.persistence_s'"
    with pytest.raises(ParameterError) as err:
        if entry == 'scenario':
            load_scenario(_scenario_file(tmp_path, 'detector:\n  persistance_s: 0.1\n'))
        elif entry == 'set':
            parse_assignment('detector.persistance_s=0.1')
        elif entry == 'campaign':
            from hydro_ftc.campaign.spec import load_spec
            f = tmp_path / 'c.yaml'
            f.write_text('name: x\ngrid:\n  detector.persistance_s: [0.1]\n')
            load_spec(f)
        else:
            node_params.load_node_values('detector', ['--ros-args', '-p',
                                                     'detector.persistance_s:=0.1'])
    assert want in str(err.value)


def _count_yaml_parses(monkeypatch):
    count = []
    real = core.load_yaml_file
    monkeypatch.setattr(core, 'load_yaml_file', lambda p: count.append(str(p)) or real(p))
    return count


class FakeNode:
    """What ParameterGuard and declare need of an rclpy Node (no ROS context)."""

    def __init__(self, values):
        self.values = dict(values)
        self.on_set, self.post_set, self.declared = [], [], {}

    def declare_parameter(self, name, default, descriptor):
        self.declared[name] = (default, descriptor)

    def get_parameter(self, name):
        return SimpleNamespace(value=self.values[name])

    def add_on_set_parameters_callback(self, cb):
        self.on_set.append(cb)

    def add_post_set_parameters_callback(self, cb):
        self.post_set.append(cb)

    def create_timer(self, *args, **kwargs):
        return None


def test_a_node_start_parses_the_defaults_file_once(monkeypatch):
    parses = _count_yaml_parses(monkeypatch)
    args = ['plant', '--ros-args', '--params-file', str(defaults_file())]
    values = node_params.load_node_values('plant', args)
    node = FakeNode(values)
    ros_params.declare(node, 'plant', values)
    node_params.scenario_of(values)
    ros_params.ParameterGuard(node, 'plant')
    assert parses == [str(defaults_file())]
    assert node.declared['fault.ct'][0] == core.DEFAULTS['fault.ct']
    assert node.declared['mode'][0] == core.NODE_DEFAULTS['mode']


def test_param_set_reads_no_file_and_keeps_the_cross_field_rules(monkeypatch):
    values = node_params.load_node_values('plant', ['plant'])
    node = FakeNode(values)
    changed = []
    guard = ros_params.ParameterGuard(node, 'plant', changed.append)
    monkeypatch.setattr(core, 'load_yaml_file', lambda p: pytest.fail(f'set read {p}'))
    ok = guard._on_set([Parameter('fault.ct', value=1e-7)])
    assert ok.successful
    guard._post_set([Parameter('fault.ct', value=1e-7)])
    assert changed == [{'fault.ct': 1e-7}]
    bad = guard._on_set([Parameter('plant.fs_n', value=10.0)])  # < plant.fc_n = 52
    assert not bad.successful and 'plant.fs_n' in bad.reason and 'plant.fc_n' in bad.reason
    bad = guard._on_set([Parameter('fault.ct', value=-1.0)])
    assert not bad.successful and 'outside the allowed range' in bad.reason
    guard.log('queued')
    assert guard._log_queue == ['queued']  # written by the timer, not inside the set
