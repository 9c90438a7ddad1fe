"""design-threshold (issue 13 item 3, issue 16 A): candidate settings see the same noise
(common random numbers), the choice comes first as pasteable YAML and --set options, the
report says how it chooses and what each column means, a noiseless single-repetition search
warns, --help is whole and documents --workers; campaigns say when numba compiles."""
import io
import json

import pytest
import yaml

from hydro_ftc.campaign import design_threshold, runner
from hydro_ftc.campaign.expand import expand
from hydro_ftc.campaign.spec import SpecError, parse_spec
from hydro_ftc.core.params import parse_assignment

from conftest import ROOT
from report_text import visible

CASE2 = str(ROOT / 'config' / 'scenarios' / 'case2.yaml')


def _spec(common=None):
    doc = {'name': 'crn', 'base': CASE2, 'seed': 3, 'repetitions': 3,
           'grid': {'design.eps3': [1e5, 4e5], 'detector.persistence_s': [0.0, 0.005],
                    'fault.ct': [0.0, 1e-7]}}
    if common is not None:
        doc['common_noise'] = common
    return parse_spec(doc, 'crn.yaml')


def test_common_random_numbers_give_every_setting_the_same_noise():
    runs = expand(_spec(['design.eps3', 'detector.persistence_s']))
    seeds = {}
    for r in runs:
        seeds.setdefault((r.values['fault.ct'], r.rep), set()).add(r.seed)
    assert len(seeds) == 6 and all(len(s) == 1 for s in seeds.values())
    assert len({s for v in seeds.values() for s in v}) == 6     # reps and levels still differ
    # without it, each setting draws its own noise (the old behaviour)
    plain = expand(_spec())
    assert len({r.seed for r in plain}) == len(plain)
    assert len({r.run_id for r in runs}) == len(runs)
    with pytest.raises(SpecError, match="'common_noise.design.delta_q': not a varied key"):
        _spec(['design.delta_q'])


@pytest.fixture(scope='module')
def designed(tmp_path_factory):
    out = tmp_path_factory.mktemp('dt')
    import contextlib
    so, se = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
        rc = design_threshold.main(['--leak-lpm', '20', '--t-f', '2.0', '--duration', '3.0',
                                    '--delta-q', '7200,1e7', '--eps3', '1e5',
                                    '--persistence', '0.005', '--out', str(out)])
    return rc, so.getvalue(), se.getvalue(), out


def test_choice_first_as_yaml_and_set_options(designed):
    rc, out, err, d = designed
    assert rc == 0, out + err
    head = out.split('--set options:')[0]
    doc = yaml.safe_load(head.split('\n', 1)[1])
    assert doc == {'/**': {'ros__parameters': {'design': {'delta_q': 7200.0, 'eps3': 100000.0},
                                               'detector': {'persistence_s': 0.005}}}}
    line = out.split('--set options: ', 1)[1].split('\n')[0]
    sets = dict(parse_assignment(a) for a in line.split('--set ')[1:])
    assert sets == {'design.delta_q': 7200.0, 'design.eps3': 1e5,
                    'detector.persistence_s': 0.005}
    assert out.index('--set options') < out.index('Ranking:') < out.index('false_alarms_per_h')
    spec = yaml.safe_load((d / 'design_spec.yaml').read_text())
    assert spec['common_noise'] == list(design_threshold.SEARCH_KEYS)
    res = json.loads((d / 'design_threshold.json').read_text())
    assert res['set'] == line.strip() and 'fa_per_h_upper95' in res['evidence'][0]


def test_noiseless_single_repetition_warns(designed):
    _, _, err, d = designed
    assert 'warning: no measurement noise and one repetition' in err
    assert design_threshold.design_warnings(True, 20) == []
    assert '1/5' in design_threshold.design_warnings(True, 5)[0]


def test_report_says_how_it_chooses_and_what_the_columns_mean(designed):
    _, _, _, d = designed
    page = visible((d / 'report.html').read_text())
    verdict = page.sections['Verdict']
    assert '--set design.delta_q=7200 --set design.eps3=100000' in verdict
    assert 'Warning: no measurement noise' in verdict
    block = page.sections['The choice as a scenario file (ros__parameters; copy it into your '
                          'YAML)']
    assert 'ros__parameters' in block and 'delta_q: 7200.0' in block
    assert 'fewest runs with a false alarm' in page.sections['How the setting is chosen']
    cols = page.sections['Evidence columns']
    for key, _ in design_threshold.COLUMNS:
        assert key in cols
    heads = list(page.sections)
    assert heads.index('Verdict') < heads.index('How the setting is chosen') < heads.index(
        'Smallest detectable leak per condition')


def test_help_is_whole_and_documents_workers(capsys):
    with pytest.raises(SystemExit):
        design_threshold.main(['--help'])
    text = ' '.join(capsys.readouterr().out.split())
    assert 'with P_D >= 0.95 within 1 s and the fewest false alarms (Remark 10)' in text
    assert '--workers WORKERS processes on this machine' in text
    assert 'Ranking:' in text and 'fa_per_h_upper95:' in text


def test_campaign_says_when_the_core_compiles(tmp_path, monkeypatch):
    from hydro_ftc.core import batch
    monkeypatch.setattr(batch, 'cache_dir', lambda: tmp_path / 'cold')
    notice = runner.compile_notice('batch')
    assert notice.startswith('compiling the core with numba (~20 s, once')
    assert runner.compile_notice('reference') is None
    shown = []
    monkeypatch.setattr(runner, 'compile_notice', lambda core, workers=1: 'NOTICE')
    spec = parse_spec({'name': 'one', 'base': CASE2, 'set': {'sim.duration_s': 0.05}},
                      'one.yaml')
    buf = io.StringIO()
    runner.run_campaign(spec, tmp_path / 'o', progress=buf, report=False, core='reference')
    shown = buf.getvalue()
    assert shown.startswith('campaign one: NOTICE')
