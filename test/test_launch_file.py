"""launch/hydro_ftc.launch.py: it compiles, and (run against stand-ins for ``launch`` and
``launch_ros``, which are not installable in the venv) declares the arguments and starts the
four executables with the parameter files that exist in the package."""
import ast
import sys
import types
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LAUNCH_FILE = ROOT / 'launch' / 'hydro_ftc.launch.py'
EXECUTABLES = {'plant', 'controller', 'detector', 'recorder'}


def test_launch_file_compiles_and_names_the_executables_and_arguments():
    tree = ast.parse(LAUNCH_FILE.read_text(), str(LAUNCH_FILE))
    compile(tree, str(LAUNCH_FILE), 'exec')
    assert any(isinstance(n, ast.FunctionDef) and n.name == 'generate_launch_description'
               for n in tree.body)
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
    assert (ROOT / 'config' / 'scenarios' / 'case1.yaml').is_file()
    assert (ROOT / 'config' / 'hydro_ftc.yaml').is_file()


# -- stand-ins that record what the launch file builds --------------------------------------
class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def _sub(name):
    return type(name, (_Recorded,), {})


def _evaluate(value, config):
    """Resolve the stand-in substitutions with launch arguments ``config``."""
    if isinstance(value, str):
        return value
    if isinstance(value, list):
        return ''.join(_evaluate(v, config) for v in value)
    kind = type(value).__name__
    if kind == 'LaunchConfiguration':
        return config[value.args[0]]
    if kind == 'FindPackageShare':
        return str(ROOT)  # the source tree has the share layout: config/, launch/
    if kind == 'PathJoinSubstitution':
        return str(Path(*[_evaluate(v, config) for v in value.args[0]]))
    if kind == 'PythonExpression':
        return str(eval(_evaluate(value.args[0], config)))  # noqa: S307 - our own file
    if kind == 'ParameterValue':
        text = _evaluate(value.args[0], config)
        return {'str': str, 'bool': lambda t: t == 'True'}[value.kwargs['value_type'].__name__](
            text)
    if kind == 'IfCondition':
        return _evaluate(value.args[0], config) == 'True'
    raise AssertionError(f'unexpected {kind}')


@pytest.fixture
def description(monkeypatch):
    names = {
        'launch': ['LaunchDescription'], 'launch.actions': ['DeclareLaunchArgument'],
        'launch.conditions': ['IfCondition'],
        'launch.substitutions': ['LaunchConfiguration', 'PathJoinSubstitution',
                                 'PythonExpression'],
        'launch_ros.actions': ['Node'], 'launch_ros.parameter_descriptions': ['ParameterValue'],
        'launch_ros.substitutions': ['FindPackageShare'],
    }
    for module, classes in names.items():
        mod = types.ModuleType(module)
        for cls in classes:
            setattr(mod, cls, _sub(cls))
        monkeypatch.setitem(sys.modules, module, mod)
    monkeypatch.setitem(sys.modules, 'launch_ros', types.ModuleType('launch_ros'))
    namespace = {}
    exec(compile(LAUNCH_FILE.read_text(), str(LAUNCH_FILE), 'exec'), namespace)  # noqa: S102
    return namespace['generate_launch_description']()


def _started(description, **config):
    args = {a.args[0]: a.kwargs['default_value'] for a in description.args[0]
            if type(a).__name__ == 'DeclareLaunchArgument'}
    args.update(config)
    out = {}
    for action in description.args[0]:
        if type(action).__name__ != 'Node':
            continue
        condition = action.kwargs.get('condition')
        if condition is not None and not _evaluate(condition, args):
            continue
        params = []
        for p in action.kwargs['parameters']:
            params.append({k: _evaluate(v, args) for k, v in p.items()} if isinstance(p, dict)
                          else _evaluate(p, args))
        out[action.kwargs['executable']] = params
    return out


def test_launch_file_starts_the_graph_with_the_run_parameter_files(description):
    nodes = _started(description)
    assert set(nodes) == EXECUTABLES
    for name, params in nodes.items():
        files = [Path(p) for p in params if isinstance(p, str)]
        assert files == [ROOT / 'config' / 'hydro_ftc.yaml',
                         ROOT / 'config' / 'scenarios' / 'case1.yaml'], name
        assert all(f.is_file() for f in files)
        overrides = {}
        for p in params:
            if isinstance(p, dict):
                overrides.update(p)
        assert overrides['mode'] == 'realtime' and overrides['design.controller'] == 'ftc'
        assert overrides['observers'] == 'recorder'
    assert nodes['recorder'][-1] == {'sim_time_from_clock': False}


def test_launch_arguments_change_scenario_mode_controller_record(description):
    nodes = _started(description, scenario='case2', mode='lockstep', controller='nrc',
                     record='false')
    assert set(nodes) == EXECUTABLES - {'recorder'}
    for params in nodes.values():
        assert Path(params[1]) == ROOT / 'config' / 'scenarios' / 'case2.yaml'
        assert params[2] == {'mode': 'lockstep', 'design.controller': 'nrc', 'observers': ''}
    assert _started(description, mode='lockstep')['recorder'][-1] == {
        'sim_time_from_clock': True}
