"""launch/hydro_ftc.launch.py under stand-ins of the Jazzy launch 3.4.3 / launch_ros 0.26.6
classes that refuse what the real ones refuse (test/launch_standins.py): it loads, and every
documented variant starts the four executables with parameters each node accepts (the nodes'
own start-up validation, hydro_ftc.ros.params.load_node_values, run on the evaluated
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
}


def test_launch_file_compiles_and_names_the_executables_and_arguments():
    tree = ast.parse(LAUNCH_FILE.read_text(), str(LAUNCH_FILE))
    compile(tree, str(LAUNCH_FILE), 'exec')
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)]

    def kwargs(call):
        return {k.arg: k.value.value for k in call.keywords
                if isinstance(k.value, ast.Constant)}
    nodes = [kwargs(c) for c in calls if getattr(c.func, 'id', '') == 'Node']
    assert {n['executable'] for n in nodes} == EXECUTABLES
    assert all(n['package'] == 'hydro_ftc' and n['name'] == n['executable'] for n in nodes)
    args = {c.args[0].value: kwargs(c) for c in calls
            if getattr(c.func, 'id', '') == 'DeclareLaunchArgument'}
    assert set(args) == {'scenario', 'mode', 'controller', 'record'}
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
    lx.Node(executable='plant', parameters=[[lx.PathJoinSubstitution(['a', scenario]), '.yaml']])


@pytest.mark.parametrize('variant', sorted(VARIANTS))
def test_every_documented_variant_starts_the_nodes_with_parameters_they_accept(
        description, tmp_path, variant):
    from hydro_ftc.core.params import defaults_file
    from hydro_ftc.ros.params import load_node_values
    config = VARIANTS[variant]
    started = lx.evaluate(description, config, tmp_path)
    record = config.get('record', 'true') == 'true'
    assert set(started) == (EXECUTABLES if record else EXECUTABLES - {'recorder'})
    scenario = config.get('scenario', 'case1')
    mode = config.get('mode', 'realtime')
    controller = config.get('controller', 'ftc')
    for name, args in started.items():
        files = [Path(args[i + 1]) for i, a in enumerate(args) if a == '--params-file']
        assert files[:2] == [defaults_file(), ROOT / 'config' / 'scenarios' / f'{scenario}.yaml']
        assert all(f.is_file() for f in files)
        overrides = {}
        for f in files[2:]:
            overrides.update(yaml.safe_load(f.read_text())['/**']['ros__parameters'])
        assert overrides['mode'] == mode and overrides['design.controller'] == controller
        assert overrides['observers'] == ('recorder' if record else '')
        if name == 'recorder':
            assert overrides['sim_time_from_clock'] is (mode == 'lockstep')
            continue
        values = load_node_values(name, args)   # what the node does first when it starts
        assert values['mode'] == mode
        if name != 'plant':
            assert values['design.controller'] == controller


def test_a_value_outside_the_choices_is_refused(description, tmp_path):
    with pytest.raises(ValueError, match='not one of'):
        lx.evaluate(description, {'controller': 'pid'}, tmp_path)
    with pytest.raises(ValueError, match='undeclared'):
        lx.evaluate(description, {'scenarios': 'case2'}, tmp_path)
