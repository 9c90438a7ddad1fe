"""What a bag's analysis needs comes from the bag (issue 13 item 5, issue 14 "Stalls and
overload"): the run's parameters recorded on /hydro/run_config (no params.yaml beside the
bag), the length of a graph that ran until stopped, and missing optional rows reported as
missing, not as non-finite values."""
import json

import pytest

from analysis_helpers import run_config_messages, write_run
from hydro_ftc.analysis import analyze
from hydro_ftc.analysis.trace_from_bag import load_run
from hydro_ftc.core import topics
from hydro_ftc.core.params import load_scenario, with_overrides
from hydro_ftc.core.simulator import simulate


@pytest.fixture(scope='module')
def nrc(scenarios_dir):
    """A 2 s NRC run of case 1 (the defaults: FTC, 30 s)."""
    scen = with_overrides(load_scenario(scenarios_dir / 'case1.yaml'),
                          {'sim.duration_s': 2.0, 'fault.t_f_s': 1.0,
                           'design.controller': 'nrc', 'detector.persistence_s': 0.004})
    trace, metrics = simulate(scen)
    return scen, trace, metrics


def test_a_bag_without_params_yaml_is_analysed_with_its_recorded_parameters(nrc, tmp_path,
                                                                             capsys):
    scen, trace, metrics = nrc
    bag = write_run(tmp_path / 'run', scen, trace, params=False,
                    run_config=run_config_messages(scen))
    assert not (tmp_path / 'run' / 'params.yaml').exists()
    run = load_run(bag, plot_points=None)
    assert run.params_from_bag == ['controller', 'detector', 'plant']
    assert run.scenario.flat() == scen.flat()
    assert run.metrics()['controller'] == 'nrc'
    assert run.timing['expected_samples'] == 2000
    assert not any('missing' in w or 'defaults' in w for w in run.warnings), run.warnings
    assert run.metrics()['first_detection_s'] == metrics['first_detection_s']
    assert analyze.main([str(bag), '--no-plots', '--out', str(tmp_path / 'a')]) == 0
    assert '[NRC]' in capsys.readouterr().err
    assert json.loads((tmp_path / 'a' / 'metrics.json').read_text())['controller'] == 'nrc'


def test_the_bag_wins_over_a_params_yaml_that_is_not_its_own(nrc, tmp_path, scenarios_dir):
    scen, trace, _ = nrc
    bag = write_run(tmp_path / 'run', scen, trace, run_config=run_config_messages(scen))
    other = load_scenario(scenarios_dir / 'case2.yaml')   # FTC, 20 s
    from analysis_helpers import params_yaml
    (tmp_path / 'run' / 'params.yaml').write_text(params_yaml(other))
    run = load_run(bag, plot_points=None)
    assert run.metrics()['controller'] == 'nrc' and run.scenario.sim.duration_s == 2.0
    assert any('differs from the parameters recorded in the bag' in w for w in run.warnings)


def test_a_continuous_graph_is_expected_to_be_as_long_as_it_ran(nrc, tmp_path):
    """A hand-started/launch-file graph runs until Ctrl-C (continuous: true): a 2 s bag is
    not "28 s missing" against sim.duration_s = 30 s."""
    scen, trace, _ = nrc
    long = with_overrides(scen, {'sim.duration_s': 30.0})
    bag = write_run(tmp_path / 'run', scen, trace, params=False,
                    run_config=run_config_messages(long, {'continuous': True}))
    run = load_run(bag, plot_points=100)
    assert run.scenario.sim.duration_s == 30.0
    assert run.timing['expected_samples'] == 2000
    assert not any('missing' in w for w in run.warnings), run.warnings


def test_missing_optional_rows_are_missing_not_non_finite(nrc, tmp_path):
    scen, trace, _ = nrc
    lost = set(range(1200, 1706))                   # 506 commands the recorder never got
    bag = write_run(tmp_path / 'run', scen, trace, drop={topics.COMMAND: lost,
                                                         topics.PLANT_TRUTH: {5, 6}})
    run = load_run(bag, plot_points=None)
    assert not any('non-finite' in w or 'NaN' in w for w in run.warnings), run.warnings
    assert any(w.startswith(f'{topics.COMMAND}: 506 of 2000 samples missing')
               for w in run.warnings), run.warnings
    assert run.timing['topics'][topics.COMMAND]['nonfinite_values'] == 0


def test_real_non_finite_values_are_still_counted_beside_missing_rows(nrc, tmp_path):
    from hydro_ftc.bag import cdr
    scen, trace, _ = nrc
    row = [float('nan') if f == 'u_v' else trace[f][30] for f in topics.COMMAND_FIELDS]
    bag = write_run(tmp_path / 'run', scen, trace, drop={topics.COMMAND: {40, 41}},
                    corrupt={(topics.COMMAND, 30): cdr.encode_rows(topics.COMMAND_FIELDS,
                                                                   row, batched=False)})
    run = load_run(bag, plot_points=None)
    assert '1 non-finite value(s) of u_v left out of the metrics' in run.warnings, run.warnings


def test_merge_configs_takes_the_start_values_and_lists_changes():
    from hydro_ftc.core.run_config import decode_run_config, merge_configs
    msgs = [('plant', {'fault.ct': 0.0, 'sim.duration_s': 5.0, 'continuous': True}),
            ('controller', {'design.controller': 'nrc', 'sim.duration_s': 7.0}),
            ('plant', {'fault.ct': 4.5e-7, 'sim.duration_s': 5.0, 'continuous': True})]
    flat, graph, nodes, changes = merge_configs(msgs)
    assert flat == {'fault.ct': 0.0, 'sim.duration_s': 5.0, 'design.controller': 'nrc'}
    assert graph == {'continuous': True} and nodes == ['controller', 'plant']
    assert changes == ['plant: fault.ct 0.0 -> 4.5e-07']
    with pytest.raises(ValueError):
        decode_run_config('{"format": "other"}')
    assert decode_run_config('{"format": "hydro_ftc/run_config/1", "node": "plant", '
                             '"parameters": {"fault.ct": 1e-7, "evil": 1}}') == (
        'plant', {'fault.ct': 1e-7})
