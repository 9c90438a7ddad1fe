"""Edges of the command line (issue 28 section 3): a closed pipe, a warning printed once."""
import subprocess

from analysis_helpers import cli, params_yaml, python, run_config_messages, write_run
from hydro_ftc.core.params import load_scenario, with_overrides
from hydro_ftc.core.simulator import simulate


def _bag(tmp_path, scenarios_dir, other_params=False):
    scen = with_overrides(load_scenario(scenarios_dir / 'case1.yaml'),
                          {'sim.duration_s': 0.4, 'fault.t_f_s': 0.2})
    trace, _ = simulate(scen)
    bag = write_run(tmp_path / 'run', scen, trace, run_config=run_config_messages(scen))
    if other_params:  # a params.yaml that is not the bag's own: the bag wins, with a warning
        (tmp_path / 'run' / 'params.yaml').write_text(
            params_yaml(load_scenario(scenarios_dir / 'case2.yaml')))
    return bag


def test_bag_info_into_a_closed_pipe_ends_quietly(tmp_path, scenarios_dir):
    bag = _bag(tmp_path, scenarios_dir)
    res = subprocess.run(f'{python()} -m hydro_ftc.app.cli bag info {bag} | head -n 1',
                         shell=True, capture_output=True, text=True,
                         executable='/bin/bash')
    assert res.stdout.startswith('Files:'), res.stdout
    assert 'Traceback' not in res.stderr and 'BrokenPipe' not in res.stderr, res.stderr


def test_a_bag_note_is_printed_once_without_source_lines(tmp_path, scenarios_dir):
    bag = _bag(tmp_path, scenarios_dir, other_params=True)
    res = subprocess.run([python(), '-m', 'hydro_ftc.app.cli', 'analyze', str(bag),
                          '--no-plots', '--out', str(tmp_path / 'a')],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    lines = [ln for ln in res.stderr.splitlines()
             if 'differs from the parameters recorded in the bag' in ln]
    assert len(lines) == 1 and lines[0].startswith('warning: '), res.stderr
    assert 'UserWarning' not in res.stderr and 'load_run(' not in res.stderr
    # in Python (not the command line) the note stays a warning a caller can see or filter
    assert cli(['analyze', str(bag), '--no-plots', '--out', str(tmp_path / 'b')]).returncode == 0


def test_every_commands_help_begins_with_a_whole_sentence():
    """The description under `usage:` is a whole phrase: no reST markup, not cut mid-sentence
    (it was the first line of a module docstring, ending in a comma)."""
    import contextlib
    import io

    import pytest

    from hydro_ftc.app.cli import COMMANDS, main
    for name in COMMANDS:
        if name in ('bag', 'node', 'param', 'fault', 'flag', 'monitor', 'plot-bridge'):
            continue  # live/ROS commands: their parsers are built inside the node entry points
        out = io.StringIO()
        with contextlib.redirect_stdout(out), pytest.raises(SystemExit):
            main([name, '--help'])
        text = out.getvalue()
        para = text.split('\n\n')[1].strip()
        assert '``' not in para and not para.endswith((',', ':', ';', '(')), (name, para)
        assert para and para.count('(') == para.count(')'), (name, para)
