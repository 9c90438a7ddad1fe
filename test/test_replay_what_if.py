"""``hydro-ftc replay BAG --set ... --out DIR``: the what-if figure and files (issue 28 section
3), written by the project's one output writer (issue 27)."""
import json

from analysis_helpers import cli, write_run
from figure_layout import SavedFigures
from hydro_ftc.core.params import load_scenario, with_overrides
from hydro_ftc.core.simulator import simulate


def _bag(tmp_path, scenarios_dir):
    scen = with_overrides(load_scenario(scenarios_dir / 'case1.yaml'),
                          {'sim.duration_s': 1.0, 'fault.t_f_s': 0.5})
    trace, metrics = simulate(scen)
    return write_run(tmp_path / 'run', scen, trace), metrics


def test_replay_out_draws_the_recorded_and_the_replayed_detection(monkeypatch, tmp_path,
                                                                  scenarios_dir):
    bag, metrics = _bag(tmp_path, scenarios_dir)
    saved = SavedFigures().install(monkeypatch)
    res = cli(['replay', str(bag), '--set', 'detector.persistence_s=0.05', '--out',
               str(tmp_path / 'w')])
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in (tmp_path / 'w').iterdir()) == ['replay.json', 'what_if.png']
    assert saved.problems == {'what_if.png': []}
    result = json.loads((tmp_path / 'w' / 'replay.json').read_text())
    recorded = result['recorded']['first_detection_s']
    assert recorded == metrics['first_detection_s']
    # a longer persistence: the replayed alarm rises later, by the added persistence at most
    assert recorded < result['replay']['first_detection_s'] <= recorded + 0.05 + 1e-9
    assert 'envelopes' not in result


def test_replay_json_and_out_are_never_an_input_and_need_force(tmp_path, scenarios_dir):
    bag, _ = _bag(tmp_path, scenarios_dir)
    params = tmp_path / 'run' / 'params.yaml'
    before = params.read_bytes()
    res = cli(['replay', str(bag), '--json', str(params), '--force'])
    assert res.returncode == 2 and 'is an input' in res.stderr
    assert params.read_bytes() == before
    mine = tmp_path / 'mine.json'
    mine.write_text('{"mine": 1}')
    res = cli(['replay', str(bag), '--json', str(mine)])
    assert res.returncode == 2 and '--force' in res.stderr and mine.read_text() == '{"mine": 1}'
    assert cli(['replay', str(bag), '--json', str(mine), '--force']).returncode == 0
    assert 'recorded' in json.loads(mine.read_text())
