"""hydro_ftc.output: nothing a user owns is destroyed (issue 27, cases 1-5).

Each test is a case of the issue as a careless or hostile user meets it; every one failed on
main 4df4187 (the data was deleted, overwritten, followed or left half-written there).
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from analysis_helpers import ROOT, cli, run_cli, write_run
from full_disk import small_tmpfs
from hydro_ftc.core.params import load_scenario, with_overrides
from hydro_ftc.core.simulator import simulate
from hydro_ftc.output import OutputError, Staged, check_output, write_text


def _tree(root):
    """{relative path: bytes or link target} of everything under ``root`` (links not followed)."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            rel = str(p.relative_to(root))
            if p.is_symlink():
                out[rel] = ('link', os.readlink(p))
            elif p.is_file():
                out[rel] = p.read_bytes()
            else:
                out[rel] = 'dir'
    return out


@pytest.fixture(scope='module')
def run_dir(scenarios_dir, tmp_path_factory):
    """A run folder (params.yaml, bag/) of a 0.6 s Case 1 run."""
    scen = with_overrides(load_scenario(scenarios_dir / 'case1.yaml'),
                          {'sim.duration_s': 0.6, 'fault.t_f_s': 0.3})
    trace, _ = simulate(scen)
    return write_run(tmp_path_factory.mktemp('out') / 'run', scen, trace).parent


# --- case 1: run --overwrite of a directory that is not a hydro-ftc run -------------------------

def _foreign_dir(d):
    d.mkdir()
    (d / 'run.json').write_text('{"app": "my web app"}')
    (d / 'bag').mkdir()
    (d / 'bag' / 'other_robot_2023.db3').write_bytes(b'SQLite format 3\0 precious')
    (d / 'logs').mkdir()
    (d / 'logs' / 'app.log').write_text('precious log')
    (d / 'params.yaml').write_text('mine: 1\n')
    return _tree(d)


def test_run_overwrite_refuses_a_directory_that_is_not_a_hydro_ftc_run(tmp_path):
    d = tmp_path / 'theirs'
    before = _foreign_dir(d)
    res = run_cli(['run', str(ROOT / 'config/scenarios/fault_free.yaml'), '--set',
                   'sim.duration_s=1', '--no-record', '--overwrite', '--out', str(d)])
    assert res.returncode == 2, res.stderr
    assert 'removes only a run hydro-ftc wrote' in res.stderr
    assert 'nothing was removed' in res.stderr and 'removed bag' not in res.stderr
    assert _tree(d) == before


def test_run_without_overwrite_refuses_a_params_yaml_of_the_users(tmp_path):
    from hydro_ftc.app.run_record import OutDirError, prepare_out_dir
    d = tmp_path / 'mine'
    d.mkdir()
    (d / 'params.yaml').write_text('mine: 1\n')
    with pytest.raises(OutDirError, match='params.yaml'):
        prepare_out_dir(d)
    with pytest.raises(OutDirError, match='params.yaml is not of one'):
        prepare_out_dir(d, overwrite=True)
    assert (d / 'params.yaml').read_text() == 'mine: 1\n'


def test_overwrite_refuses_a_link_among_a_runs_files(tmp_path):
    from hydro_ftc.app.run_record import OutDirError, foreign_run_files, prepare_out_dir
    from hydro_ftc.output import RUN_FORMAT
    d = tmp_path / 'run'
    (d / 'logs').mkdir(parents=True)
    (d / 'run.json').write_text(json.dumps({'format': RUN_FORMAT}))
    precious = tmp_path / 'precious'
    precious.mkdir()
    (precious / 'x.log').write_text('keep')
    (d / 'logs' / 'plant.log').symlink_to(precious / 'x.log')
    assert foreign_run_files(d) == ['logs/plant.log']
    with pytest.raises(OutDirError):
        prepare_out_dir(d, overwrite=True)
    assert (precious / 'x.log').read_text() == 'keep' and (d / 'run.json').exists()


# --- case 2: export onto an input ---------------------------------------------------------------

@pytest.mark.parametrize('target', ['bag/bag_0.mcap', 'params.yaml', 'bag', 'run.json'])
def test_export_never_writes_onto_or_into_an_input(run_dir, target):
    (run_dir / 'run.json').write_text(json.dumps({'format': 'hydro_ftc.run/1'}))
    before = _tree(run_dir)
    res = cli(['bag', 'export', str(run_dir / 'bag'), '--out', str(run_dir / target),
               '--force'])
    assert res.returncode == 2 and 'is an input of this command' in res.stderr, res.stderr
    assert _tree(run_dir) == before


def test_analyze_may_write_beside_the_runs_files_but_not_onto_them(run_dir, tmp_path):
    res = cli(['analyze', str(run_dir / 'bag'), '--out', str(run_dir / 'bag'), '--no-plots'])
    assert res.returncode == 2 and 'is an input' in res.stderr
    res = cli(['analyze', str(run_dir), '--out', str(run_dir / 'report_x'), '--no-plots'])
    assert res.returncode == 0, res.stderr
    assert json.loads((run_dir / 'report_x' / 'metrics.json').read_text())['samples'] == 600


# --- case 3: existing outputs, planted links and directories ------------------------------------

def test_export_onto_an_existing_file_needs_force(run_dir, tmp_path):
    out = tmp_path / 'trace.csv'
    out.write_text('mine')
    res = cli(['bag', 'export', str(run_dir / 'bag'), '--out', str(out)])
    assert res.returncode == 2 and '--force' in res.stderr and out.read_text() == 'mine'
    res = cli(['bag', 'export', str(run_dir / 'bag'), '--out', str(out), '--force'])
    assert res.returncode == 0, res.stderr
    assert out.read_text().splitlines()[0].startswith('sample,t_s')
    assert len(out.read_text().splitlines()) == 601
    assert sorted(p.name for p in tmp_path.iterdir()) == ['trace.csv']


def test_a_planted_partial_link_and_directory_are_neither_followed_nor_deleted(run_dir,
                                                                                 tmp_path):
    victim = tmp_path / 'victim.txt'
    victim.write_text('keep')
    (tmp_path / 'trace.csv.partial').symlink_to(victim)
    mine = tmp_path / 'plot.partial'
    mine.mkdir()
    (mine / 'notes').write_text('keep')
    before = _tree(tmp_path)
    assert cli(['bag', 'export', str(run_dir / 'bag'), '--out',
                str(tmp_path / 'trace.csv')]).returncode == 0
    assert cli(['bag', 'export', str(run_dir / 'bag'), '--format', 'mcap', '--out',
                str(tmp_path / 'plot')]).returncode == 0
    after = _tree(tmp_path)
    assert {k: v for k, v in after.items() if k in before} == before
    assert not (tmp_path / 'trace.csv').is_symlink() and victim.read_text() == 'keep'
    assert sorted(set(after) - set(before)) == ['plot', 'plot/metadata.yaml',
                                                'plot/plot_0.mcap', 'trace.csv']


@pytest.mark.parametrize('kind', ['directory', 'dangling link', 'link to a file'])
def test_export_onto_a_directory_or_a_link_is_refused_and_leaves_nothing(run_dir, tmp_path,
                                                                           kind):
    out = tmp_path / 'out.parquet'
    if kind == 'directory':
        out.mkdir()
    elif kind == 'dangling link':
        out.symlink_to(tmp_path / 'nowhere')
    else:
        (tmp_path / 'target').write_text('keep')
        out.symlink_to(tmp_path / 'target')
    before = _tree(tmp_path)
    res = cli(['bag', 'export', str(run_dir / 'bag'), '--out', str(out), '--force'])
    assert res.returncode == 2, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and 'Traceback' not in res.stderr
    assert _tree(tmp_path) == before


def test_force_replaces_an_earlier_analysis_and_nothing_else(run_dir, tmp_path):
    out = tmp_path / 'report'
    out.mkdir()
    (out / 'metrics.json').write_text('old')
    (out / 'mine.txt').write_text('keep')
    res = cli(['analyze', str(run_dir / 'bag'), '--out', str(out), '--no-plots'])
    assert res.returncode == 2 and 'metrics.json' in res.stderr and '--force' in res.stderr
    assert (out / 'metrics.json').read_text() == 'old'
    res = cli(['analyze', str(run_dir / 'bag'), '--out', str(out), '--no-plots', '--force'])
    assert res.returncode == 0, res.stderr
    assert json.loads((out / 'metrics.json').read_text())['samples'] == 600
    assert sorted(p.name for p in out.iterdir()) == ['metrics.json', 'mine.txt']
    assert sorted(p.name for p in tmp_path.iterdir()) == ['report']  # no staging left


def test_a_bag_directory_is_replaced_only_by_a_bag(run_dir, tmp_path):
    out = tmp_path / 'notabag'
    out.mkdir()
    (out / 'thesis.tex').write_text('keep')
    res = cli(['bag', 'export', str(run_dir / 'bag'), '--format', 'mcap', '--out', str(out),
               '--force'])
    assert res.returncode == 2 and 'not a bag directory' in res.stderr
    assert _tree(out) == {'thesis.tex': b'keep'}


# --- case 4: main.sh ----------------------------------------------------------------------------

def test_main_sh_refuses_a_directory_that_holds_no_run(tmp_path):
    d = tmp_path / 'home'
    d.mkdir()
    (d / 'thesis.tex').write_text('keep')
    res = subprocess.run(['bash', str(ROOT / 'scripts' / 'main.sh'), str(d)],
                         capture_output=True, text=True)
    assert res.returncode == 2, res.stderr
    assert 'holds no hydro-ftc run' in res.stderr
    assert _tree(d) == {'thesis.tex': b'keep'}
    assert 'rm -rf' not in (ROOT / 'scripts' / 'main.sh').read_text()


# --- case 5: a full disk --------------------------------------------------------------------------

@pytest.mark.parametrize('args', [['analyze', '{bag}', '--out', '{out}/report'],
                                  ['bag', 'export', '{bag}', '--out', '{out}/t.csv'],
                                  ['bag', 'export', '{bag}', '--out', '{out}/t.parquet'],
                                  ['bag', 'export', '{bag}', '--format', 'mcap', '--out',
                                   '{out}/plot']],
                         ids=['analyze', 'csv', 'parquet', 'mcap'])
def test_a_full_disk_is_one_line_naming_the_output_and_leaves_nothing(run_dir, tmp_path, args):
    with small_tmpfs(tmp_path / 'small', size='200k') as small:
        (small / 'filler').write_bytes(b'x' * 150_000)
        argv = [a.format(bag=run_dir / 'bag', out=small) for a in args]
        res = run_cli(argv)
        assert res.returncode == 2, res.stderr
        err = [line for line in res.stderr.splitlines() if 'hydro-ftc' in line]
        assert 'Traceback' not in res.stderr and len(err) == 1, res.stderr
        assert 'No space left on device' in err[0] and argv[-1] in err[0]
        assert 'bag' not in err[0].split(':')[1]  # the input is not blamed
        assert sorted(p.name for p in small.iterdir()) == ['filler']


# --- the module's own rules ---------------------------------------------------------------------

def test_staged_removes_its_temporary_on_every_failure(tmp_path):
    with pytest.raises(KeyError):
        with Staged(tmp_path / 'x.csv', 'file') as stage:
            stage.path.write_text('half')
            raise KeyError('boom')
    with pytest.raises(OutputError, match='x.csv: cannot write it: No space'):
        with Staged(tmp_path / 'x.csv', 'file') as stage:
            raise OSError(28, os.strerror(28))
    assert list(tmp_path.iterdir()) == []


def test_a_file_that_appears_while_writing_is_not_replaced(tmp_path):
    out = tmp_path / 'x.txt'
    with pytest.raises(OutputError, match='appeared'):
        with Staged(out, 'file') as stage:
            stage.path.write_text('new')
            out.write_text('theirs')
    assert out.read_text() == 'theirs' and sorted(tmp_path.iterdir()) == [out]


def test_check_output_refuses_a_path_inside_an_input(tmp_path):
    (tmp_path / 'bag').mkdir()
    (tmp_path / 'bag' / 'metadata.yaml').write_text('x')
    for target in ('bag', 'bag/a.csv', 'params.yaml'):
        with pytest.raises(OutputError, match='is an input'):
            check_output(tmp_path / target, 'file', inputs=[tmp_path / 'bag'], force=True)
    assert check_output(tmp_path / 'report.csv', 'file', inputs=[tmp_path / 'bag']) == \
        tmp_path / 'report.csv'
    write_text(tmp_path / 'report.csv', 'a\n')
    with pytest.raises(OutputError, match='exists'):
        write_text(tmp_path / 'report.csv', 'b\n')
    assert (tmp_path / 'report.csv').read_text() == 'a\n'


# --- test-wide: no command writes through a link or outside its --out -------------------------

WRITE_EVENTS = ('open', 'os.rename', 'os.replace', 'os.remove', 'os.rmdir', 'os.mkdir',
                'os.symlink', 'os.link', 'shutil.rmtree', 'os.truncate')


def _audited(argv, roots):
    """Run ``hydro-ftc ARGV`` in a child whose audit hook records every write-like call whose
    path lies under one of ``roots``; returns (exit code, [(event, path)])."""
    code = f'''
import os, sys, json
roots = {[str(r) for r in roots]!r}
seen = []
def hook(event, args):
    if event not in {WRITE_EVENTS!r} or not args:
        return
    if event == 'open':
        mode, flags = args[1], args[2] if len(args) > 2 else 0
        if isinstance(mode, str) and not any(c in mode for c in 'wax+'):
            return
        if mode is None and not (flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT)):
            return
    paths = [a for a in args[:2] if isinstance(a, (str, bytes, os.PathLike))]
    for p in paths:
        p = os.fsdecode(os.fspath(p))
        if any(p.startswith(r) for r in roots):
            seen.append((event, p, os.path.islink(p)))
sys.addaudithook(hook)
from hydro_ftc.app.cli import main
try:
    rc = main({list(argv)!r})
except SystemExit as e:
    rc = e.code
sys.stderr.write('\\nAUDIT ' + json.dumps(seen) + '\\n')
sys.exit(rc)
'''
    from hydro_ftc.graph_env import graph_environment
    env = graph_environment(None)
    env['PYTHONPATH'] = str(ROOT)
    res = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, env=env,
                         cwd=str(ROOT))
    line = [x for x in res.stderr.splitlines() if x.startswith('AUDIT ')]
    assert line, res.stderr
    return res.returncode, json.loads(line[-1][len('AUDIT '):]), res.stderr


@pytest.mark.slow
def test_no_command_writes_through_a_link_or_outside_its_out(run_dir, tmp_path, scenarios_dir):
    """analyze, compare, simulate, bag export (3 formats), bag repair --out, campaign and
    design-threshold (its exit 1: no setting qualified, the report is still written), each
    with a planted link at every name it could use: every write lands under its --out (or
    its staging name beside it) and none goes through a link."""
    spec = tmp_path / 'spec.yaml'
    spec.write_text(f'name: audit\nbase: {scenarios_dir / "case1.yaml"}\nset:\n'
                    f'  sim.duration_s: 0.2\n  fault.t_f_s: 0.1\nrepetitions: 1\n')
    cases = {
        'analyze': ['analyze', str(run_dir / 'bag'), '--out', '{out}'],
        'compare': ['compare', str(run_dir / 'bag'), str(run_dir / 'bag'), '--out', '{out}'],
        'simulate': ['simulate', str(scenarios_dir / 'case1.yaml'), '--set',
                     'sim.duration_s=0.2', '--out', '{out}'],
        'csv': ['bag', 'export', str(run_dir / 'bag'), '--out', '{out}.csv'],
        'parquet': ['bag', 'export', str(run_dir / 'bag'), '--out', '{out}.parquet'],
        'mcap': ['bag', 'export', str(run_dir / 'bag'), '--format', 'mcap', '--out', '{out}'],
        'repair': ['bag', 'repair', str(run_dir / 'bag'), '--out', '{out}'],
        'replay': ['replay', str(run_dir / 'bag'), '--set', 'detector.persistence_s=0.01',
                   '--out', '{out}'],
        'campaign': ['campaign', str(spec), '--out', '{out}', '--quiet'],
        'design-threshold': ['design-threshold', '--leak-lpm', '3', '--duration', '2.0',
                             '--t-f', '1.0', '--delta-q', '1000', '--eps3', '1000',
                             '--persistence', '0.003', '--out', '{out}', '--quiet'],
    }
    victim = tmp_path / 'victim'
    victim.write_text('keep')
    for name, argv in cases.items():
        place = tmp_path / name
        place.mkdir()
        out = place / 'o'
        # links planted where a careless implementation would write
        for planted in ('o.partial', 'o.csv.partial', 'o.parquet.partial', 'o.tmp'):
            (place / planted).symlink_to(victim)
        argv = [a.format(out=out) for a in argv]
        rc, seen, err = _audited(argv, [str(tmp_path)])
        assert rc == 0 or (name == 'design-threshold' and rc == 1), (name, err)
        target = Path(argv[argv.index('--out') + 1])
        for event, path, was_link in seen:
            p = Path(path)
            staged = [q for q in (p, *p.parents) if q.parent == target.parent
                      and q.name.startswith(f'.{target.name}.')]
            allowed = p == target or target in p.parents or bool(staged)
            assert allowed, (name, event, path)
            assert not was_link or event in ('os.remove',), (name, event, path)
        assert any(Path(path) == target for _, path, _ in seen), (name, seen)  # it was seen
        assert victim.read_text() == 'keep', name
        assert all((place / planted).is_symlink() for planted in ('o.partial', 'o.tmp')), name


@pytest.mark.parametrize('name', ['../../escaped', '/abs', '.hidden', 'a b'])
def test_a_campaign_name_never_leads_its_default_output_out_of_out_campaigns(tmp_path, name):
    spec = tmp_path / 'spec.yaml'
    spec.write_text(f'name: "{name}"\nbase: {ROOT / "config/scenarios/case1.yaml"}\n')
    res = cli(['campaign', str(spec), '--dry-run'])
    assert res.returncode == 2 and 'letters, digits' in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


DEFAULT_OUTPUTS = {'run': 'out/{name}-{mode}-{stamp}', 'analyze': '<run>/report',
                   'simulate': 'out/<scenario>', 'campaign': 'out/campaigns/<name>',
                   'design-threshold': 'out/design_threshold/<L>lpm'}
"""Every command's default output, as the README's "Commands" states it."""


def test_every_default_output_is_under_out_as_the_readme_says(tmp_path):
    from hydro_ftc.analysis.analyze import default_out
    from hydro_ftc.app import run
    assert run.DEFAULT_OUT == DEFAULT_OUTPUTS['run']
    (tmp_path / 'r' / 'bag').mkdir(parents=True)
    assert default_out(tmp_path / 'r' / 'bag') == tmp_path / 'r' / 'report'
    readme = (ROOT / 'README.md').read_text()
    assert '`run` -> `out/<scenario>-<mode>-<time>/`' in readme
    assert '`analyze RUN` -> `RUN/report/`' in readme
    for name in ('simulate', 'campaign', 'design-threshold'):
        assert f'`{name}` -> `{DEFAULT_OUTPUTS[name]}/`' in readme, name
    helps = {'simulate': 'default out/<scenario>', 'campaign': 'default out/campaigns/<name>',
             'design-threshold': 'default out/design_threshold/<L>lpm'}
    for name, text in helps.items():
        res = cli([name, '--help'])
        assert text in ' '.join(res.stdout.split()), name
