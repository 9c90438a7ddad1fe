"""Errors that help (issue 16): run/simulate say "did you mean" for a mistyped option or
command like campaign does for keys (one helper), a wrong scenario path lists the scenarios
there are, and analyze takes a run folder or the bag's .mcap file."""
import json
import os
import shutil

import pytest

from analysis_helpers import write_run
from hydro_ftc.analysis import analyze
from hydro_ftc.app import replay
from hydro_ftc.app import cli, run, simulate
from hydro_ftc.core.params import load_scenario, with_overrides
from hydro_ftc.core.simulator import simulate as simulate_core

from conftest import ROOT


@pytest.mark.parametrize('main, name', [(run.main, 'run'), (simulate.main, 'simulate')])
def test_a_mistyped_option_names_the_one_meant(main, name, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([str(ROOT / 'config' / 'scenarios' / 'case1.yaml'), '--contoller', 'nrc'])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert f'hydro-ftc {name}: error: unrecognized arguments: --contoller nrc' in err
    assert "did you mean '--controller'?" in err


def test_a_mistyped_command_names_the_one_meant(capsys):
    assert cli.main(['simulte', 'x.yaml']) == 2
    assert "unknown command 'simulte'; did you mean 'simulate'?" in capsys.readouterr().err
    assert cli.main(['bag', 'infos', 'x']) == 2
    assert "did you mean 'info'?" in capsys.readouterr().err


@pytest.mark.parametrize('main, name', [(run.main, 'run'), (simulate.main, 'simulate')])
def test_a_scenario_that_is_no_regular_file_is_named_so(main, name, tmp_path, capsys):
    """A FIFO or /dev/zero exists: 4df4187 said "does not exist" and listed the scenarios."""
    os.mkfifo(tmp_path / 'fifo.yaml')
    (tmp_path / 'zero.yaml').symlink_to('/dev/zero')
    for path in (tmp_path / 'fifo.yaml', tmp_path / 'zero.yaml'):
        assert main([str(path), '--out', str(tmp_path / 'o')]) == 2
        err = capsys.readouterr().err
        assert f'scenario {path}: is not a regular file (a FIFO, a device or a socket)' in err
        assert 'does not exist' not in err


@pytest.mark.parametrize('main, name', [(run.main, 'run'), (simulate.main, 'simulate')])
def test_a_wrong_scenario_path_lists_the_scenarios(main, name, tmp_path, capsys):
    wrong = ROOT / 'config' / 'scenarios' / 'cse2.yaml'
    assert main([str(wrong), '--out', str(tmp_path / 'o')]) == 2
    err = capsys.readouterr().err
    assert f"did you mean '{ROOT / 'config' / 'scenarios' / 'case2.yaml'}'?" in err, err
    assert 'case1, case2, case3, fault_free, ideal/case1' in err
    assert not (tmp_path / 'o').exists()


@pytest.fixture(scope='module')
def run_dir(tmp_path_factory, scenarios_dir):
    scen = with_overrides(load_scenario(scenarios_dir / 'case1.yaml'),
                          {'sim.duration_s': 1.5, 'fault.t_f_s': 0.5,
                           'design.controller': 'nrc'})
    trace, _ = simulate_core(scen)
    root = tmp_path_factory.mktemp('case')
    write_run(root / 'case2', scen, trace)
    return root / 'case2'


def test_analyze_of_a_run_folder_uses_its_bag(run_dir, capsys):
    assert analyze.main([str(run_dir), '--no-plots']) == 0
    metrics = json.loads((run_dir / 'report' / 'metrics.json').read_text())
    assert metrics['bag'] == str(run_dir / 'bag') and metrics['controller'] == 'nrc'
    assert replay.main([str(run_dir), '--set', 'detector.persistence_s=0.01']) == 0


def test_analyze_of_the_mcap_file_is_accepted(run_dir, tmp_path):
    mcap = run_dir / 'bag' / 'bag_0.mcap'
    assert analyze.main([str(mcap), '--no-plots', '--out', str(tmp_path / 'a')]) == 0
    assert json.loads((tmp_path / 'a' / 'metrics.json').read_text())['bag'] == \
        str(run_dir / 'bag')


def test_analyze_says_what_to_pass(run_dir, tmp_path, capsys):
    other = tmp_path / 'two'
    other.mkdir()
    for name in ('a.mcap', 'b.mcap'):
        shutil.copy(run_dir / 'bag' / 'bag_0.mcap', other / name)
    assert analyze.main([str(other / 'a.mcap'), '--no-plots']) == 2
    assert 'pass a bag directory: e.g. mkdir B && cp' in capsys.readouterr().err
    assert analyze.main([str(tmp_path), '--no-plots']) == 2
    err = capsys.readouterr().err
    assert f'{tmp_path} holds no bag' in err
    assert analyze.main([str(run_dir / 'params.yaml'), '--no-plots']) == 2
    assert 'is a file, not a bag' in capsys.readouterr().err
