"""Campaign specs: validation errors name the file, the key and what is allowed; the expansion
(grid, ranges, seeded random sampling, derived sensor.seed) is deterministic."""
import textwrap

import pytest

from hydro_ftc.campaign import expand as ex
from hydro_ftc.campaign.spec import SpecError, load_spec, parse_spec
from hydro_ftc.campaign.table import columns_for, format_value, indices, parse_value
from hydro_ftc.core.params import SPECS, load_scenario

from conftest import ROOT


def _write(tmp_path, text, name='spec.yaml'):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


@pytest.mark.parametrize('body, words', [
    ('name: x\ngrid:\n  fault.cT: [1.0e-7]\n', ["'grid.fault.cT'", 'not a hydro_ftc parameter',
                                                "did you mean 'fault.ct'"]),
    ('name: x\ngrid:\n  fault.ct: [-1.0]\n', ["'fault.ct'", 'outside the allowed range',
                                             '[0, 0.001]']),
    ('name: x\ngrid:\n  design.controller: [nrc, pid]\n', ["'design.controller'", "'pid'",
                                                           "'nrc', 'ftc'"]),
    ('name: x\ngrid:\n  fault.ct: {logspace: [0.0, 1.0e-6, 4]}\n', ['logspace', '> 0']),
    ('name: x\ngrid:\n  fault.ct: {geomspace: [1, 2, 3]}\n', ['logspace', 'linspace']),
    ('name: x\nrepetitions: 0\n', ["'repetitions'", 'outside the allowed range']),
    ('name: x\ngrids: {}\n', ["'grids'", 'unknown top-level key', 'grid']),
    ('name: x\nrandom: {n: 3, params: {fault.mu: {normal: [0, 1]}}}\n',
     ["'random.params.fault.mu'", 'uniform', 'loguniform']),
    ('name: x\nrandom: {n: 3, params: {fault.mu: {loguniform: [0.0, 1.0]}}}\n',
     ['0 < lo <= hi']),
    ('name: x\npoints: [{fault.ct: 1.0e-7}]\ngrid: {fault.ct: [1.0e-8]}\n',
     ["'grid.fault.ct'", "also varied in 'points'"]),
    ('name: x\nbase: nowhere.yaml\n', ["'base'", 'not found']),
    ('name: x\nfigures: {leak: volume}\n', ["'figures.leak'", 'max_fault_leak_flow_lpm']),
    ('name: x\nset: {sim.duration_s: "long"}\n', ["'sim.duration_s'", 'not a number']),
])
def test_spec_errors_name_file_key_and_allowed(tmp_path, body, words):
    p = _write(tmp_path, body)
    with pytest.raises(SpecError) as err:
        load_spec(p)
    text = str(err.value)
    assert str(p) in text
    for w in words:
        assert w in text, (w, text)


def test_unreadable_spec_names_file(tmp_path):
    p = _write(tmp_path, 'name: x\nname: y\n')
    with pytest.raises(SpecError, match='duplicate key'):
        load_spec(p)
    p = _write(tmp_path, '- 1\n- 2\n', 'list.yaml')
    with pytest.raises(SpecError, match='expected a mapping'):
        load_spec(p)


def test_cross_field_error_names_the_point(tmp_path):
    spec = parse_spec({'name': 'x', 'points': [{'plant.fc_n': 100.0}]}, 'inline.yaml')
    runs = ex.expand(spec)
    with pytest.raises(SpecError, match=r"inline.yaml: point 0 .*plant.fs_n"):
        ex.build_scenarios(spec, runs)


def test_ranges_expand_cleanly():
    spec = parse_spec({'name': 'x', 'grid': {
        'fault.ct': [0.0, {'logspace': [1e-9, 1e-6, 13]}],
        'fault.mu': {'linspace': [1.0, 2.0, 3]},
        'design.controller': ['nrc', 'ftc']}}, 'inline.yaml')
    assert spec.grid['fault.ct'][:5] == [0.0, 1e-9, 1.77827941004e-09, 3.16227766017e-09,
                                         5.62341325190e-09]
    assert spec.grid['fault.ct'][-1] == 1e-6 and spec.grid['fault.ct'][9] == 1e-7
    assert spec.grid['fault.mu'] == [1.0, 1.5, 2.0]
    runs = ex.expand(spec)
    assert len(runs) == 14 * 3 * 2
    assert [r.index for r in runs] == list(range(len(runs)))
    assert runs[0].values['fault.ct'] == 0.0 and runs[0].values['design.controller'] == 'nrc'
    assert runs[1].values['design.controller'] == 'ftc'


def _random_spec(seed):
    return parse_spec({'name': 'r', 'seed': seed, 'repetitions': 3,
                       'grid': {'design.controller': ['nrc', 'ftc']},
                       'random': {'n': 5, 'params': {
                           'fault.ct': {'loguniform': [1e-9, 1e-6]},
                           'fault.mu': {'uniform': [0.5, 10.0]},
                           'plant.substeps': {'randint': [1, 4]},
                           'design.acceleration': {'choice': ['measured', 'model']}}}},
                      'inline.yaml')


def test_random_expansion_deterministic_in_the_seed():
    a, b, c = ex.expand(_random_spec(7)), ex.expand(_random_spec(7)), ex.expand(_random_spec(8))
    assert a == b
    assert [r.values for r in a] != [r.values for r in c]
    assert len(a) == 2 * 5 * 3
    for r in a:
        assert 1e-9 <= r.values['fault.ct'] <= 1e-6
        assert 0.5 <= r.values['fault.mu'] <= 10.0
        assert r.values['plant.substeps'] in (1, 2, 3, 4)
    # repetitions of a point share its values, not their noise seed
    assert a[0].point == a[1].point == a[2].point
    assert {k: v for k, v in a[0].values.items() if k != 'sensor.seed'} == \
        {k: v for k, v in a[1].values.items() if k != 'sensor.seed'}
    assert len({r.values['sensor.seed'] for r in a}) == len(a)
    assert len({r.run_id for r in a}) == len(a)


def test_sensor_seed_independent_of_position():
    s1 = parse_spec({'name': 'x', 'seed': 3, 'repetitions': 2,
                     'grid': {'fault.ct': [1e-8, 1e-7]}}, 'a.yaml')
    s2 = parse_spec({'name': 'x', 'seed': 3, 'repetitions': 2,
                     'grid': {'fault.ct': [5e-9, 1e-8, 1e-7]}}, 'b.yaml')
    seeds1 = {(r.values['fault.ct'], r.rep): (r.seed, r.run_id) for r in ex.expand(s1)}
    seeds2 = {(r.values['fault.ct'], r.rep): (r.seed, r.run_id) for r in ex.expand(s2)}
    for k, v in seeds1.items():
        assert seeds2[k] == v
    spec = SPECS['sensor.seed']
    assert all(spec.lo <= s <= spec.hi for s, _ in seeds2.values())
    # an explicit sensor.seed is left alone
    s3 = parse_spec({'name': 'x', 'set': {'sensor.seed': 5}, 'repetitions': 2}, 'c.yaml')
    assert all(r.seed is None and 'sensor.seed' not in r.values for r in ex.expand(s3))


def test_example_specs_are_valid():
    for path in sorted((ROOT / 'config' / 'campaigns').glob('*.yaml')):
        spec = load_spec(path)
        runs = ex.expand(spec)
        # every point repeated spec.repetitions times, one id a run
        assert len(runs) % spec.repetitions == 0 and len(runs) >= spec.repetitions, path
        assert len({r.run_id for r in runs}) == len(runs), path
        assert [r.rep for r in runs[:spec.repetitions]] == list(range(spec.repetitions)), path
        scens = ex.build_scenarios(spec, runs[:3])
        assert len(scens) == len(runs[:3])
        for run, scen in zip(runs[:3], scens):   # the run's values are in its scenario
            for key, value in run.values.items():
                group, name = key.split('.', 1)
                assert getattr(getattr(scen, group), name) == SPECS[key].check(value, 'x'), \
                    (path, key)


def test_table_values_round_trip():
    for v, kind in ((0.1 + 0.2, 'float'), (None, 'float'), (True, 'bool'), (False, 'bool'),
                    (12, 'int'), ('ftc', 'str'), (1e-300, 'float')):
        assert parse_value(format_value(v, kind), kind) == v
    assert format_value(float('nan'), 'float') == ''
    cols = columns_for(['fault.ct', 'design.controller'])
    assert [c.name for c in cols][:6] == ['run_index', 'point', 'rep', 'run_id', 'fault.ct',
                                          'design.controller']
    assert cols[4].unit == 'm^3/(s*sqrt(Pa))'


def test_indices_derived_when_the_core_lacks_them():
    scen = load_scenario(ROOT / 'config' / 'scenarios' / 'case2.yaml', {'sim.duration_s': 10.0})
    m = {'first_detection_s': 5.0, 'detection_delay_s': -1.0, 'alarm_time_before_fault_s': 1.0,
         'alarm_time_total_s': 5.0, 'sim_seconds': 10.0, 'samples': 10000}
    out = indices(m, scen)
    assert out['false_alarm'] and not out['detected']
    assert out['first_false_alarm_s'] == 5.0
    assert out['false_detection_rate'] == pytest.approx(1.0 / 6.0)
    assert out['true_detection_rate'] == pytest.approx(4.0 / 4.0)
    # the core's own value wins
    out = indices({**m, 'false_detection_rate': 0.5}, scen)
    assert out['false_detection_rate'] == 0.5
    free = load_scenario(ROOT / 'config' / 'scenarios' / 'fault_free.yaml')
    out = indices({'first_detection_s': None, 'alarm_time_before_fault_s': 0.0,
                   'alarm_time_total_s': 0.0, 'sim_seconds': 30.0}, free)
    assert not out['faulty'] and not out['false_alarm'] and out['true_detection_rate'] is None
    assert out['false_detection_rate'] == 0.0


@pytest.mark.parametrize('kind, values', [
    ('int', [0, 3, None, -2**62, 7]), ('int', [1, 2]), ('int', []),
    ('float', [0.1, None, -0.0, 1e-308, 5e-324, 1.7976931348623157e308, None]), ('float', [2.5]),
    ('bool', [True, None, False, True, True, False, False, True, None]), ('bool', [False] * 9),
    ('str', ['internal_leak', None, '', 'é,"x"\n', 'none']), ('str', ['a', 'bc']), ('str', []),
])
def test_arrow_column_is_the_array_pyarrow_builds(kind, values):
    pa = pytest.importorskip('pyarrow')
    from hydro_ftc.campaign.table import arrow_column
    types = {'int': pa.int64(), 'float': pa.float64(), 'bool': pa.bool_(), 'str': pa.string()}
    got, want = arrow_column(values, kind), pa.array(values, type=types[kind])
    assert got.type == want.type and got.null_count == want.null_count
    assert got.equals(want) and got.to_pylist() == values
    got.validate(full=True)


def test_the_parquet_of_a_campaign_is_written_without_pandas(tmp_path):
    # pyarrow's first pa.array imports pandas (~0.4 s at the end of every campaign): the table's
    # columns are built from their buffers instead; the file reads back as the table
    pytest.importorskip('pyarrow')
    import subprocess
    import sys
    code = ('import sys; from hydro_ftc.campaign.runner import run_campaign; '
            'from hydro_ftc.campaign.spec import load_spec; '
            f'run_campaign(load_spec({str(ROOT / "config/campaigns/smoke.yaml")!r}), '
            f'{str(tmp_path)!r}, progress=None, report=False); '
            'print("pandas" in sys.modules)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out[-1] == 'False'
    import pyarrow.parquet as pq
    from hydro_ftc.campaign.table import read_table
    cols, rows = read_table(tmp_path)
    assert pq.read_table(tmp_path / 'results.parquet').to_pylist() == rows
