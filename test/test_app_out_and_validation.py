"""hydro-ftc run claims its --out directory (issue 14 item 7); simulate validates the scenario
file as run does (item 11)."""
import os

import pytest

from hydro_ftc.app import run, simulate


@pytest.fixture
def bad_controller(tmp_path, scenarios_dir):
    text = (scenarios_dir / 'case1.yaml').read_text()
    path = tmp_path / 'seven.yaml'
    assert '    design:' in text
    path.write_text(text.replace('    design:', '    design:\n      controller: 7\n   ', 1))
    return path


def test_simulate_rejects_a_controller_run_rejects(bad_controller, tmp_path, capsys):
    assert run.main([str(bad_controller), '--out', str(tmp_path / 'r')]) == 2
    run_err = capsys.readouterr().err
    assert simulate.main([str(bad_controller), '--out', str(tmp_path / 's'),
                          '--no-plots']) == 2
    sim_err = capsys.readouterr().err
    assert 'design.controller' in run_err and 'design.controller' in sim_err
    assert not (tmp_path / 's' / 'metrics.json').exists()
    # --controller replaces the file's value in both (run accepts it too)
    assert simulate.main([str(bad_controller), '--controller', 'nrc', '--no-plots',
                          '--set', 'sim.duration_s=0.05', '--out', str(tmp_path / 's')]) == 0


def test_a_directory_another_run_is_using_is_refused(tmp_path, scenarios_dir, capsys):
    from hydro_ftc.app.run_record import claim_out_dir
    out = tmp_path / 'X'
    first = claim_out_dir(out)            # what a running `hydro-ftc run --out X` holds
    try:
        code = run.main([str(scenarios_dir / 'case1.yaml'), '--out', str(out),
                         '--set', 'sim.duration_s=0.05', '--quiet'])
        err = capsys.readouterr().err
        assert code == 2, err
        assert 'another hydro-ftc run is using it' in err
        assert os.listdir(out) == []                                 # nothing written
    finally:
        first.release()
    again = claim_out_dir(out)            # released: the directory can be claimed again
    again.release()
