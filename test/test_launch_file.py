"""launch/hydro_ftc.launch.py under stand-ins of the Jazzy launch 3.4.3 / launch_ros 0.26.6
classes that refuse what the real ones refuse (test/launch_standins.py): it loads, and every
documented variant starts the four executables with parameters each node accepts (the nodes'
own start-up validation, hydro_ftc.core.node_params.load_node_values, run on the evaluated
``--ros-args``)."""
import ast
from pathlib import Path

import pytest
import yaml

import launch_standins as lx

ROOT = Path(__file__).resolve().parent.parent
LAUNCH_FILE = ROOT / 'launch' / 'hydro_ftc.launch.py'
EXECUTABLES = {'plant', 'controller', 'detector', 'recorder'}
VARIANTS = {      # README's "Launch file" paragraph
    'default': {},
    'case2 lockstep recorded': {'scenario': 'case2', 'mode': 'lockstep', 'record': 'true'},
    'no recorder': {'record': 'false'},
    'nrc': {'controller': 'nrc'},
    'composed lockstep': {'mode': 'lockstep', 'compose': 'true'},
    'composed, no recorder': {'compose': 'true', 'record': 'false'},
    'composed, no intra-process': {'compose': 'true', 'mode': 'lockstep',
                                   'use_intra_process_comms': 'false'},
}


def test_launch_file_compiles_and_names_the_executables_and_arguments():
    tree = ast.parse(LAUNCH_FILE.read_text(), str(LAUNCH_FILE))
    compile(tree, str(LAUNCH_FILE), 'exec')
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)]

    def kwargs(call):
        return {k.arg: k.value.value for k in call.keywords
                if isinstance(k.value, ast.Constant)}
    nodes = [kwargs(c) for c in calls if getattr(c.func, 'id', '') == 'Node']
    assert {n['executable'] for n in nodes} == EXECUTABLES | {'graph'}
    assert all(n['package'] == 'hydro_ftc' for n in nodes)
    # each node keeps its name; the composed process renames none of its nodes
    assert all(n.get('name') == n['executable'] for n in nodes if n['executable'] != 'graph')
    assert not any('name' in n for n in nodes if n['executable'] == 'graph')
    args = {c.args[0].value: kwargs(c) for c in calls
            if getattr(c.func, 'id', '') == 'DeclareLaunchArgument'}
    assert set(args) == {'scenario', 'mode', 'controller', 'record', 'compose',
                         'use_intra_process_comms'}
    assert args['compose']['default_value'] == 'false'
    assert args['use_intra_process_comms']['default_value'] == 'true'
    assert args['scenario']['default_value'] == 'case1'
    assert args['mode']['default_value'] == 'realtime'


def _load(monkeypatch, share=ROOT):
    lx.install(monkeypatch, share)  # the source tree has the share layout: config/, launch/
    namespace = {}
    exec(compile(LAUNCH_FILE.read_text(), str(LAUNCH_FILE), 'exec'), namespace)  # noqa: S102
    return namespace['generate_launch_description']()


@pytest.fixture
def description(monkeypatch):
    return _load(monkeypatch)


def test_the_standins_refuse_what_launch_3_4_3_refuses(monkeypatch):
    """The line that broke `ros2 launch` on main 47d9135 is refused here, as the real class
    refuses it; what the launch file uses now is accepted."""
    lx.install(monkeypatch, ROOT)
    scenario = lx.LaunchConfiguration('scenario')
    with pytest.raises(TypeError, match="Failed to normalize given item of type '<class 'list'>'"):
        lx.PathJoinSubstitution(['config', 'scenarios', [scenario, '.yaml']])
    with pytest.raises(TypeError):
        lx.normalize_to_list_of_substitutions(['a', 3])
    with pytest.raises(TypeError):
        lx.Node(executable='plant', parameters=({'mode': 'x'},))   # a tuple, not a list
    with pytest.raises(TypeError):
        lx.Node(executable='plant', parameters=[3])
    with pytest.raises(TypeError):
        lx.DeclareLaunchArgument(lx.TextSubstitution(text='x'))
    with pytest.raises(TypeError):
        lx.Node(executable='graph', arguments=['--nodes', 3])
    with pytest.raises(TypeError, match="Failed to normalize"):
        lx.Node(executable='graph', arguments=[['--nodes', ['plant']]])
    lx.Node(executable='graph', arguments=['--nodes', [scenario, 'plant']])
    lx.Node(executable='plant', parameters=[[lx.PathJoinSubstitution(['a', scenario]), '.yaml']])


@pytest.mark.parametrize('variant', sorted(VARIANTS))
def test_every_documented_variant_starts_the_nodes_with_parameters_they_accept(
        description, tmp_path, variant):
    from hydro_ftc.core.params import defaults_file
    from hydro_ftc.core.node_params import load_node_values
    from hydro_ftc.ros.host import parse_nodes
    config = VARIANTS[variant]
    started = lx.evaluate(description, config, tmp_path)
    record = config.get('record', 'true') == 'true'
    nodes = EXECUTABLES if record else EXECUTABLES - {'recorder'}
    scenario = config.get('scenario', 'case1')
    mode = config.get('mode', 'realtime')
    controller = config.get('controller', 'ftc')
    if config.get('compose') == 'true':   # one process hosting the same nodes
        assert set(started) == {'graph'}
        args = started['graph']
        assert args[:2] == ['--nodes', args[1]] and set(parse_nodes(args[1])) == nodes
        started = {name: args[2:] for name in nodes}
    else:
        assert set(started) == nodes
    for name, args in started.items():
        assert args[0] == '--ros-args'
        files = [Path(args[i + 1]) for i, a in enumerate(args) if a == '--params-file']
        assert files[:2] == [defaults_file(), ROOT / 'config' / 'scenarios' / f'{scenario}.yaml']
        assert all(f.is_file() for f in files)
        overrides, own = {}, {}
        for f in files[2:]:
            blocks = yaml.safe_load(f.read_text())
            overrides.update(blocks.get('/**', {}).get('ros__parameters', {}))
            own.update(blocks.get(name, {}).get('ros__parameters', {}))
        assert overrides['mode'] == mode and overrides['design.controller'] == controller
        assert overrides['observers'] == ('recorder' if record else '')
        if name == 'recorder':
            assert own['sim_time_from_clock'] is (mode == 'lockstep')
            continue
        assert own == {}
        values = load_node_values(name, args)   # what the node does first when it starts
        assert values['mode'] == mode
        assert values['use_intra_process_comms'] is (
            config.get('use_intra_process_comms', 'true') == 'true')
        if name != 'plant':
            assert values['design.controller'] == controller


def test_a_value_outside_the_choices_is_refused(description, tmp_path):
    with pytest.raises(ValueError, match='not one of'):
        lx.evaluate(description, {'controller': 'pid'}, tmp_path)
    with pytest.raises(ValueError, match='undeclared'):
        lx.evaluate(description, {'scenarios': 'case2'}, tmp_path)


def test_the_graph_executable_takes_a_subset_in_start_order_and_refuses_others():
    from hydro_ftc.ros.host import parse_nodes
    assert parse_nodes('plant,recorder,detector') == ['recorder', 'detector', 'plant']
    assert parse_nodes(' controller ') == ['controller']
    for bad, said in (('plant,monitor', "'monitor'"), ('plant,plant', 'distinct'),
                      ('', 'distinct')):
        with pytest.raises(ValueError, match=said):
            parse_nodes(bad)
