"""The ``isolation.*`` parameter group (issue 17): one declaration in core/params.py, read by
the isolation stage, the detector node's descriptors, the shipped YAML, the docs table,
range-checked in scenario files, --set and campaign specs."""
import dataclasses
import textwrap

import pytest

from hydro_ftc.core import isolation as iso
from hydro_ftc.core import params as core
from hydro_ftc.core.params import SPECS, IsolationParams, ParameterError, load_scenario
from hydro_ftc.core import node_params
from hydro_ftc.ros import params as ros_params

from conftest import BOTH_CORES

ISOLATION_KEYS = [k for k in SPECS if k.startswith('isolation.')]


def test_every_isolation_threshold_is_declared_once_with_unit_range_and_description():
    fields = [f.name for f in dataclasses.fields(IsolationParams)]
    assert ISOLATION_KEYS == [f'isolation.{f}' for f in fields]
    assert iso.IsolationParams is IsolationParams          # the stage uses the declared class
    for key in ISOLATION_KEYS:
        spec = SPECS[key]
        assert spec.description and spec.kind == 'float'
        assert not spec.live                               # read-only on the detector node
        assert getattr(IsolationParams(), key.split('.', 1)[1]) == spec.default
    assert SPECS['isolation.min_flow_lpm'].unit == 'L/min'
    assert SPECS['isolation.window_s'].unit == 's'
    assert 'isolation' in core.GROUPS and core.GROUP_CLASSES['isolation'] is IsolationParams


def test_the_shipped_yaml_carries_the_isolation_group():
    values = core.read_ros_parameters(core.defaults_file())
    assert {k: values[k] for k in ISOLATION_KEYS} == {k: SPECS[k].default
                                                      for k in ISOLATION_KEYS}


def test_the_stage_reads_the_scenario_values(scenarios_dir):
    s = load_scenario(scenarios_dir / 'case2.yaml', {'isolation.min_flow_lpm': 2.0,
                                                     'isolation.window_s': 0.5,
                                                     'isolation.min_friction_change': 0.25})
    assert s.isolation.min_flow_lpm == 2.0
    im = iso.model_for_scenario(s)
    assert im.min_flow == pytest.approx(2.0 / 6.0e4)       # m^3/s
    assert im.lam == pytest.approx(2.718281828 ** (-s.sim.control_period_s / 0.5))
    assert im.min_friction_change == 0.25
    default = iso.model_for_scenario(load_scenario(scenarios_dir / 'case2.yaml'))
    assert default.min_flow == pytest.approx(0.5 / 6.0e4)


# two 5 s runs: on the compiled core in the quick run (its isolation stage equal to simulate()'s:
# test_batch.py), on the reference simulate() as well in the full suite (~2 s of CPU)
@pytest.mark.parametrize('core', BOTH_CORES)
def test_a_threshold_changes_the_decision_offline(scenarios_dir, core):
    """A 2.7 L/min internal leak is isolated with the defaults; with min_flow_lpm = 20 no class
    may name it and its residual is above min_unknown_flow_lpm: unknown."""
    over = {'sim.duration_s': 5.0, 'fault.t_f_s': 3.0, 'fault.ct': 6.0e-8, 'fault.mu': 10.0}
    trace, _ = core(load_scenario(scenarios_dir / 'case2.yaml', over))
    assert iso.CLASSES[int(trace['fault_class'][-1])] == 'internal_leak'
    trace, _ = core(load_scenario(scenarios_dir / 'case2.yaml',
                                  dict(over, **{'isolation.min_flow_lpm': 20.0})))
    assert iso.CLASSES[int(trace['fault_class'][-1])] == 'unknown'


def test_range_errors_name_file_key_and_range(tmp_path, scenarios_dir):
    bad = tmp_path / 'bad.yaml'
    bad.write_text(textwrap.dedent('''\
        /**:
          ros__parameters:
            isolation:
              min_explained: 1.5
        '''))
    with pytest.raises(ParameterError) as err:
        load_scenario(bad)
    msg = str(err.value)
    assert str(bad) in msg and "'isolation.min_explained'" in msg and '(0, 1]' in msg
    with pytest.raises(ParameterError, match=r"--set: key 'isolation.window_s'.*\(0, 100\] s"):
        core.parse_assignment('isolation.window_s=-1')
    with pytest.raises(ParameterError, match="did you mean 'isolation.min_flow_lpm'"):
        core.parse_assignment('isolaton.min_flow_lpm=1')


def test_the_detector_node_declares_the_group_read_only_with_ranges():
    names = node_params.node_parameter_names('detector')
    assert set(ISOLATION_KEYS) <= set(names)
    assert not set(ISOLATION_KEYS) & set(node_params.node_parameter_names('plant'))
    assert not set(ISOLATION_KEYS) & node_params.WRITABLE['detector']
    d = ros_params.descriptor(SPECS['isolation.min_explained'], read_only=True)
    assert d.read_only and d.floating_point_range[0].to_value == 1.0
    assert 'allowed: (0, 1]' in d.description
    values = node_params.scenario_of({'isolation.min_rss_ratio': 5.0}).isolation
    assert values.min_rss_ratio == 5.0


def test_a_campaign_can_vary_the_isolation_group(tmp_path):
    from hydro_ftc.campaign.expand import build_scenarios, expand
    from hydro_ftc.campaign.spec import SpecError, load_spec
    path = tmp_path / 'spec.yaml'
    path.write_text(textwrap.dedent('''\
        name: iso_grid
        set: {sim.duration_s: 2.0}
        grid:
          isolation.window_s: [0.5, 2.0]
        '''))
    spec = load_spec(path)
    runs = expand(spec)
    scenarios = build_scenarios(spec, runs)
    assert sorted(s.isolation.window_s for s in scenarios) == [0.5, 2.0]
    path.write_text('name: x\ngrid:\n  isolation.window_s: [0.0]\n')
    with pytest.raises(SpecError, match=r"isolation.window_s.*\(0, 100\]"):
        load_spec(path)


def test_the_docs_table_lists_the_group():
    from hydro_ftc.docs_tables import parameter_table
    table = parameter_table()
    for key in ISOLATION_KEYS:
        assert f'`{key}`' in table
