"""``hydro-ftc run --cpus``: the CPU placement of the graph's processes (no ROS needed)."""
from pathlib import Path

import pytest

from hydro_ftc.app.cpu_placement import LOOP_NODES, cpu_placement

ROOT = Path(__file__).resolve().parent.parent


def test_auto_lockstep_pins_nothing_so_it_is_never_slower_than_off():
    # the former default (loop on one CPU) ran at ~0.5-0.8x of --cpus off (issue 15)
    assert cpu_placement('auto', 'lockstep', available={2, 5, 7}) == \
        cpu_placement('off', 'lockstep', available={2, 5, 7}) == {}
    assert set(LOOP_NODES) == {'plant', 'controller', 'detector'}


def test_auto_realtime_gives_the_plant_a_cpu_of_its_own():
    assert cpu_placement('auto', 'realtime', available={0, 1, 2}) == {
        'plant': {0}, 'controller': {1}, 'detector': {1}, 'recorder': {1}}


def test_auto_pins_nothing_on_one_cpu_and_off_never():
    assert cpu_placement('auto', 'lockstep', available={0}) == {}
    assert cpu_placement('auto', 'realtime', available={3}) == {}
    assert cpu_placement('off', 'lockstep', available={0, 1}) == {}


def test_realtime_graph_file_raises_the_controller_priority(tmp_path):
    import yaml

    from hydro_ftc.app.cpu_placement import CONTROLLER_RT_PRIORITY
    from hydro_ftc.app.run_record import write_params
    from hydro_ftc.core.params import load_scenario
    from hydro_ftc.core.params import NODE_DEFAULTS
    scenario = load_scenario(ROOT / 'config' / 'scenarios' / 'case1.yaml')
    _, graph = write_params(tmp_path, scenario, 'realtime', ['recorder'], True)
    doc = yaml.safe_load(graph.read_text())
    assert doc['/controller']['ros__parameters']['rt_priority'] == CONTROLLER_RT_PRIORITY
    assert CONTROLLER_RT_PRIORITY > NODE_DEFAULTS['rt_priority']
    _, graph = write_params(tmp_path, scenario, 'lockstep', [], False)
    assert '/controller' not in yaml.safe_load(graph.read_text())


def test_explicit_placement():
    assert cpu_placement('plant=0, controller=1,detector=0+1', 'realtime',
                         available={0, 1}) == {'plant': {0}, 'controller': {1},
                                               'detector': {0, 1}}


@pytest.mark.parametrize('spec, words', [
    ('plnt=0', ['plnt=0', 'plant', 'recorder']),
    ('plant=x', ['plant=x', 'integers']),
    ('plant=4', ['plant=4', '[4]', 'allowed']),
    ('plant', ['NAME=CPU']),
])
def test_bad_placement_names_the_item(spec, words):
    with pytest.raises(ValueError) as err:
        cpu_placement(spec, 'lockstep', available={0, 1})
    for w in words:
        assert w in str(err.value)


def _current_latency_request():
    import struct
    with open('/dev/cpu_dma_latency', 'rb') as f:
        return struct.unpack('i', f.read(4))[0]


def test_cpu_latency_request_holds_while_open(capsys):
    import os

    from hydro_ftc.core.realtime import hold_cpu_latency
    if not os.access('/dev/cpu_dma_latency', os.R_OK | os.W_OK):
        request = hold_cpu_latency(0, 'test')
        assert request is None and 'warning' in capsys.readouterr().err
        return
    before = _current_latency_request()
    request = hold_cpu_latency(7, 'test')
    assert request is not None
    assert _current_latency_request() == min(before, 7)
    request.close()
    assert _current_latency_request() == before
