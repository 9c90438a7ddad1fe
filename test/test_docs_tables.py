"""Generated docs tables (issue 15): the parameter table and the record table follow their one
source; a doc that disagrees with the declaration or the schema fails here."""
import re

import pytest

from hydro_ftc import docs_tables
from hydro_ftc.core import topics
from hydro_ftc.core.params import SPECS


def test_generated_tables_are_current():
    assert docs_tables.stale() == [], 'run: .venv/bin/python -m hydro_ftc.docs_tables'


def test_architecture_lists_every_plant_truth_field():
    text = (docs_tables.ROOT / 'docs' / 'architecture.md').read_text()
    assert '`' + ','.join(topics.PLANT_TRUTH_FIELDS) + '`' in text
    assert len(topics.PLANT_TRUTH_FIELDS) == 23


def test_parameter_table_has_every_key_with_its_default():
    text = (docs_tables.ROOT / 'docs' / 'parameters.md').read_text()
    for key in SPECS:
        assert f'| `{key}` |' in text
    assert '| `detector.gap_holdoff_s` | float | 0.1 |' in text


def test_a_changed_declaration_makes_the_table_stale(tmp_path, monkeypatch):
    for rel in ('docs/parameters.md', 'docs/architecture.md', 'docs/campaigns.md'):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text((docs_tables.ROOT / rel).read_text())
    assert docs_tables.stale(tmp_path) == []
    monkeypatch.setitem(docs_tables.TABLES, 'records',
                        ('docs/architecture.md', lambda: docs_tables.record_table() + '\n| x |'))
    assert docs_tables.stale(tmp_path) == ['records (docs/architecture.md)']
    assert docs_tables.write(tmp_path) == ['records (docs/architecture.md)']
    assert docs_tables.stale(tmp_path) == []


def test_missing_markers_are_an_error():
    with pytest.raises(ValueError, match='markers'):
        docs_tables.render('no markers here', 'records', 'x')


# --- numbers the docs quote, recomputed from the code (issue 28 section 3) -----------------------

RUN_COUNT = re.compile(r'=\s*([\d,]+) runs')
DOC_RUN_COUNTS = [   # (doc, spec, the quoted count in its context: group 1 is the count)
    ('docs/campaigns.md', 'smoke', r'smoke\.yaml --out out/smoke +# (\d+) runs'),
    ('docs/campaigns.md', 'realistic', r'10 s runs, ([\d,]+) runs in 33\.6 s'),
    ('docs/campaigns.md', 'realistic', r'`realistic\.yaml` \(([\d,]+) × 10 s'),
    ('docs/campaigns.md', 'realistic', r'`realistic\.yaml` ([\d,]+) × 10 s in 33\.6 s'),
    ('docs/campaigns.md', 'smallest_leak', r'20 seeds, ([\d,]+) runs in 8\.8 s'),
    ('docs/campaigns.md', 'false_alarms', r'60 s per grade, ([\d,]+) runs in'),
    ('docs/campaigns.md', 'false_alarms', r'`false_alarms\.yaml` ([\d,]+) × 60 s in 79\.7 s'),
    ('docs/campaigns.md', 'robustness', r'robustness\.yaml --workers 2`, ([\d,]+) runs'),
    ('docs/campaigns.md', 'robustness', r'all ([\d,]+) runs: 1\.10 h'),
    ('docs/campaigns.md', 'robustness', r'`robustness\.yaml` ([\d,]+) × 10 s in 17\.0 s'),
    ('docs/isolation.md', 'isolation_paper',
     r'case2\.yaml\): ([\d,]+) runs\s+for `isolation_paper`'),
    ('docs/isolation.md', 'isolation', r'within delta_d; issue 29\), ([\d,]+) runs'),
    ('docs/isolation.md', 'isolation', r'the ([\d,]+)-run\s+campaigns in 25-29 s'),
    ('docs/isolation.md', 'isolation_holdout', r'\+68 N\); ([\d,]+) runs, 27 s'),
    ('docs/isolation.md', 'isolation_loads', r'10 s, fault at 6 s; ([\d,]+) runs in 25 s'),
]


def _count(name):
    from hydro_ftc.campaign.expand import count_runs
    from hydro_ftc.campaign.spec import load_spec
    return count_runs(load_spec(str(docs_tables.ROOT / 'config' / 'campaigns' / f'{name}.yaml')))[0]


@pytest.mark.parametrize('doc,name,pattern', DOC_RUN_COUNTS,
                         ids=[f'{d}:{n}:{i}' for i, (d, n, _) in enumerate(DOC_RUN_COUNTS)])
def test_run_counts_quoted_in_the_docs_are_the_specs(doc, name, pattern):
    text = ' '.join((docs_tables.ROOT / doc).read_text(encoding='utf-8').split())
    found = re.findall(pattern, text)
    assert len(found) == 1, (doc, pattern, found)
    assert int(found[0].replace(',', '')) == _count(name), (doc, name, found[0])


def test_every_spec_comment_states_its_own_run_count():
    """A spec's header comment ('... = 600 runs') is what --dry-run counts."""
    stated = {}
    for path in docs_tables.campaign_specs():
        comments = ' '.join(ln for ln in path.read_text(encoding='utf-8').splitlines()
                            if ln.lstrip().startswith('#'))
        for n in RUN_COUNT.findall(comments):
            stated[path.stem] = stated.get(path.stem, []) + [int(n.replace(',', ''))]
    assert {'realistic', 'robustness', 'smallest_leak', 'isolation_holdout'} <= set(stated)
    assert {k: v for k, v in stated.items() if set(v) != {_count(k)}} == {}


def test_scenario_seconds_sums_every_runs_duration(tmp_path):
    """scenario_seconds (the generated table, --dry-run) = the sum over the expanded runs,
    with the duration varied by the points, the grid or the random samples."""
    from hydro_ftc.campaign.expand import build_scenarios, expand, scenario_seconds
    from hydro_ftc.campaign.spec import load_spec
    variants = {
        'points': 'points: [{sim.duration_s: 2.0}, {sim.duration_s: 3.0}, {}]\n'
                  'grid: {fault.mu: [1.0, 2.0]}\n',
        'grid': 'points: [{fault.mu: 1.0}, {fault.mu: 3.0}]\n'
                'grid: {sim.duration_s: [1.0, 4.0], fault.ct: [0.0, 1.0e-7, 2.0e-7]}\n',
        'random': 'grid: {fault.mu: [1.0, 2.0]}\n'
                  'random: {n: 5, params: {sim.duration_s: {uniform: [1.0, 3.0]}}}\n',
    }
    for name, body in variants.items():
        path = tmp_path / f'{name}.yaml'
        path.write_text(f'name: {name}\nseed: 3\nrepetitions: 2\nset: {{sim.duration_s: 5.0}}\n'
                        + body)
        spec = load_spec(str(path))
        want = sum(s.sim.duration_s for s in build_scenarios(spec, expand(spec)))
        assert scenario_seconds(spec) == pytest.approx(want), name


IN_FORCE = re.compile(r'(?:C_t > 0|a fault class (?:is )?set(?: \([^.)]*\))?) and '
                      r't(?:_k)? (>=|≥|>) T_f')


def test_docs_state_the_onset_rule_the_code_applies():
    """'A fault is in force when a fault class is set and t > T_f': the operator the docs give is
    the one the metrics apply (the onset sample, where eta (12) is 0, is fault-free time)."""
    from hydro_ftc.core.params import load_scenario
    from hydro_ftc.core.plant import fault_profile
    from hydro_ftc.core.simulator import simulate
    scen = load_scenario(docs_tables.ROOT / 'config' / 'scenarios' / 'case1.yaml',
                         {'fault.t_f_s': 0.5, 'sim.duration_s': 1.0})
    assert fault_profile(0.5, scen.fault) == 0.0 < fault_profile(0.5 + 1e-3, scen.fault)
    period = scen.sim.control_period_s
    fault_time = simulate(scen)[1]['fault_time_s']
    after = sum(1 for k in range(scen.n_samples) if k * period > 0.5 + 1e-9) * period
    code = '>' if fault_time == pytest.approx(after) else '≥'
    assert code == '>' and fault_time == pytest.approx(0.5 - period)
    root = docs_tables.ROOT
    files = [root / 'README.md', *sorted((root / 'docs').glob('*.md')),
             *sorted((root / 'hydro_ftc').rglob('*.py'))]
    stated = {(str(p.relative_to(root)), op) for p in files
              for op in IN_FORCE.findall(' '.join(p.read_text(encoding='utf-8').split()))}
    assert {'README.md', 'docs/campaigns.md'} <= {p for p, _ in stated}, stated
    assert {(p, op) for p, op in stated if op.replace('>=', '≥') != code} == set()
