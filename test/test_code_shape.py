"""Code-shape checks (issue 15): the long functions stay split, the public functions of the
finished packages stay annotated, and /diagnostics arrays are built in one place; (issue 30)
each layer imports only the layers before it, only the host initialises rclpy; (issue 33)
every test function asserts something that can fail (test/assertion_shape.py). Static
(``ast``), no import of the modules checked."""
import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MAX_LINES = {  # (module, qualified function): the most lines (def to last line) it may have
    ('hydro_ftc/ros/loop_node.py', 'LoopNode.__init__'): 15,
    ('hydro_ftc/analysis/trace_from_bag.py', '_Topic.process'): 20,
}
DIAGNOSTIC_MESSAGES = {'DiagnosticArray', 'DiagnosticStatus', 'KeyValue'}
DIAGNOSTICS_HELPER = 'hydro_ftc/ros/diagnostics.py'


def _functions(path):
    """{qualified name: ast node} of the module's functions and methods (not nested ones)."""
    out = {}

    def walk(body, prefix):
        for node in body:
            if isinstance(node, ast.ClassDef):
                walk(node.body, f'{prefix}{node.name}.')
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                out[f'{prefix}{node.name}'] = node
    walk(ast.parse((ROOT / path).read_text()).body, '')
    return out


@pytest.mark.parametrize('module,name', sorted(MAX_LINES))
def test_long_functions_stay_split(module, name):
    fn = _functions(module)[name]
    lines = fn.end_lineno - fn.lineno + 1
    assert lines <= MAX_LINES[module, name], \
        f'{module}:{name} has {lines} lines (at most {MAX_LINES[module, name]}): split it into ' \
        'named steps'


LOOP_NODES = {'hydro_ftc/ros/plant_node.py': 'PlantNode',
              'hydro_ftc/ros/controller_node.py': 'ControllerNode',
              'hydro_ftc/ros/detector_node.py': 'DetectorNode'}


@pytest.mark.parametrize('module', sorted(LOOP_NODES))
def test_loop_nodes_are_declarations_of_the_one_skeleton(module):
    """Issue 30: plant, controller and detector derive from LoopNode only (the plant too: the
    leader variant), with an ``__init__`` of at most 15 lines if any (the skeleton's is
    checked above); until then the followers hung on a RunFollower mixin and the plant had
    its own start-up."""
    cls = next(n for n in ast.parse((ROOT / module).read_text()).body
               if isinstance(n, ast.ClassDef) and n.name == LOOP_NODES[module])
    assert [getattr(b, 'id', None) for b in cls.bases] == ['LoopNode'], module
    init = _functions(module).get(f'{cls.name}.__init__')
    assert init is None or init.end_lineno - init.lineno + 1 <= 15, module


def test_the_skeletons_hooks_are_its_documented_contract():
    """Every hook LoopNode's class docstring names (``**hook(...)**``) is a method of it, and
    every LoopNode method a node overrides is one of them: no undocumented hook protocol (the
    RunFollower mixin's was written down nowhere)."""
    import re
    tree = ast.parse((ROOT / 'hydro_ftc/ros/loop_node.py').read_text())
    skeleton = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == 'LoopNode')
    hooks = set(re.findall(r'\*\*(\w+)\(', ast.get_docstring(skeleton)))
    methods = {n.name for n in skeleton.body if isinstance(n, ast.FunctionDef)}
    assert hooks and hooks <= methods, hooks - methods
    for module, name in LOOP_NODES.items():
        overridden = set(_functions(module)) & {f'{name}.{m}' for m in methods - {'__init__'}}
        assert {o.split('.')[1] for o in overridden} <= hooks, (module, overridden)
        assert f'{name}.configure' in overridden, module


def _hand_built_diagnostics(path):
    """Lines where ``path`` builds a diagnostic_msgs message or creates a publisher of one."""
    tree = ast.parse(path.read_text())
    names = set()  # local names of diagnostic_msgs.msg classes
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or '').startswith('diagnostic_msgs'):
            names |= {a.asname or a.name for a in node.names if a.name in DIAGNOSTIC_MESSAGES}
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        func = node.func
        called = func.id if isinstance(func, ast.Name) else getattr(func, 'attr', None)
        if isinstance(func, ast.Name) and called in names:
            found.append(f'{path.relative_to(ROOT)}:{node.lineno} {called}(...)')
        elif called == 'create_publisher' and node.args and \
                isinstance(node.args[0], ast.Name) and node.args[0].id in names:
            found.append(f'{path.relative_to(ROOT)}:{node.lineno} create_publisher')
    return found


def test_diagnostics_built_only_by_the_helper():
    """Every node publishes /diagnostics through hydro_ftc.ros.diagnostics (one publisher, one
    way to fill a status); the recorder built its DiagnosticArray by hand until issue 15."""
    found = []
    for folder in ('hydro_ftc', 'benchmarks', 'tools'):
        for path in sorted((ROOT / folder).rglob('*.py')):
            if path.relative_to(ROOT).as_posix() != DIAGNOSTICS_HELPER:
                found += _hand_built_diagnostics(path)
    assert not found, 'build /diagnostics with hydro_ftc.ros.diagnostics.Updater: ' + \
        ', '.join(found)
    assert _hand_built_diagnostics(ROOT / DIAGNOSTICS_HELPER)  # the check sees construction


PROCESS_CALLS = {'rclpy.init', 'rclpy.shutdown', 'rclpy.try_shutdown', 'signal.signal'}
"""What only the host process does (hydro_ftc/ros/host.py, with its helpers in ros/spin.py)."""
PROCESS_MODULES = ('hydro_ftc/ros/host.py', 'hydro_ftc/ros/spin.py')


def _process_global(text, name):
    """``name:line call`` of every rclpy init/shutdown, signal handler or import of spin.py's
    init/teardown/StopSignals in ``text``."""
    found = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and \
                isinstance(node.func.value, ast.Name):
            call = f'{node.func.value.id}.{node.func.attr}'
            if call in PROCESS_CALLS:
                found.append(f'{name}:{node.lineno} {call}')
        elif isinstance(node, ast.ImportFrom) and (node.module or '').endswith('spin'):
            found += [f'{name}:{node.lineno} import {a.name}' for a in node.names
                      if a.name in ('init', 'teardown', 'StopSignals')]
    return sorted(found, key=lambda f: int(f.split(':')[1].split()[0]))


def test_only_the_host_initialises_rclpy_or_handles_signals():
    """Issue 30: every node of hydro_ftc/ros/ and hydro_ftc/app/ is hosted by host.py (rclpy
    init without its handlers, the stop on a signal, the teardown); until then the monitor,
    the plot bridge and the bag player each initialised rclpy and installed signal handlers of
    their own, and so did the launcher's watcher (app/progress.py), its Interrupts
    (app/supervisor.py) and the live CLI (app/live.py)."""
    found = []
    for path in sorted([*(ROOT / 'hydro_ftc' / 'ros').glob('*.py'),
                        *(ROOT / 'hydro_ftc' / 'app').glob('*.py')]):
        name = path.relative_to(ROOT).as_posix()
        if name not in PROCESS_MODULES:
            found += _process_global(path.read_text(), name)
    assert not found, 'host the node with hydro_ftc.ros.host: ' + ', '.join(found)
    probe = ('import rclpy, signal\nrclpy.init(args=a)\nsignal.signal(s, h)\n'
             'from hydro_ftc.ros.spin import init, spin\nrclpy.try_shutdown()\n')
    assert _process_global(probe, 'x.py') == [
        'x.py:2 rclpy.init', 'x.py:3 signal.signal', 'x.py:4 import init',
        'x.py:5 rclpy.try_shutdown']


def test_followers_accept_their_state_in_one_place():
    """Issue 30 review: the controller and the detector each decoded, validated, windowed and
    ledgered /hydro/state themselves (two copies); ``LoopNode.accept_state`` is the one."""
    found = sorted(p.name for p in (ROOT / 'hydro_ftc' / 'ros').glob('*.py')
                   if 'validate(topics.STATE_RECORD' in p.read_text())
    assert found == ['loop_node.py'], found


FULLY_ANNOTATED = ('analysis', 'app', 'bag', 'campaign', 'core', 'ros')
"""Packages whose every public function and method is annotated (tools/annotation_coverage.py);
mypy.ini holds their modules to ``disallow_untyped_defs`` where every private one is too."""


@pytest.mark.parametrize('package', FULLY_ANNOTATED)
def test_public_functions_annotated(package):
    sys.path.insert(0, str(ROOT / 'tools'))
    try:
        import annotation_coverage
    finally:
        sys.path.remove(str(ROOT / 'tools'))
    done, total, missing = annotation_coverage.coverage(package)
    assert total > 0 and not missing, f'{package}: {done}/{total} annotated; not: {missing}'


LOADER = 'hydro_ftc/core/loader.py'
PARSERS = {('yaml', 'load'), ('yaml', 'safe_load'), ('yaml', 'full_load'),
           ('yaml', 'unsafe_load'), ('yaml', 'load_all'), ('yaml', 'safe_load_all'),
           ('yaml', 'parse'), ('yaml', 'compose'), ('json', 'load')}
READS = {'read_text', 'read_bytes', 'read'}


def _own_parsers(text, name):
    """Lines where the module ``text`` parses YAML itself or JSON straight from a file
    (``json.load``, ``json.loads(x.read_text())``); JSON of a message string passes."""
    found = []
    for node in ast.walk(ast.parse(text)):
        if not isinstance(node, ast.Call) or not isinstance(node.func, ast.Attribute):
            continue
        owner = node.func.value
        pair = (owner.id if isinstance(owner, ast.Name) else '', node.func.attr)
        from_file = pair == ('json', 'loads') and node.args and \
            isinstance(node.args[0], ast.Call) and \
            getattr(node.args[0].func, 'attr', None) in READS
        if pair in PARSERS or from_file:
            found.append(f'{name}:{node.lineno} {".".join(pair)}(...)')
    return found


def test_every_file_is_read_by_the_one_loader():
    """Issue 27 case 9: scenarios, specs, params.yaml, metadata.yaml, run.json, ... go through
    hydro_ftc.core.loader (size limit, regular file, no YAML aliases, one-line errors); on
    4df4187 metadata.py, qos.py, live.py, monitor_node.py, the campaign's runner and table and
    bag/schema.py each parsed by themselves."""
    found = []
    for path in sorted((ROOT / 'hydro_ftc').rglob('*.py')):
        name = path.relative_to(ROOT).as_posix()
        if name != LOADER:
            found += _own_parsers(path.read_text(), name)
    assert not found, 'read files with hydro_ftc.core.loader (load_yaml, load_json, ' \
        'yaml_document): ' + ', '.join(found)
    probe = ('yaml.safe_load(text)\nd = json.loads(Path(p).read_text())\n'
             'm = json.loads(msg.data)\nwith open(p) as f:\n    json.load(f)\n')
    assert [f.split()[0] for f in _own_parsers(probe, 'x.py')] == ['x.py:1', 'x.py:2', 'x.py:5']


LAYERS = (('core',), ('output',), ('index_page', 'graph_env'), ('bag',), ('analysis',),
          ('campaign',), ('ros',), ('app', 'docs_tables'))
"""The packages of hydro_ftc in import order (docs/architecture.md): a module imports only its
own package and the layers before it - lazy and TYPE_CHECKING imports included."""
ROS_FREE = ('core', 'output', 'index_page', 'graph_env', 'analysis', 'campaign')
"""Packages that import no ROS code (rclpy, message packages): analysis never needs rclpy."""
ROS_MODULES = ('rclpy', 'rosidl_runtime_py', 'rosidl_parser', 'rosgraph_msgs', 'std_msgs',
               'std_srvs', 'sensor_msgs', 'diagnostic_msgs', 'builtin_interfaces', 'launch',
               'launch_ros', 'rcl_interfaces')


def _imported(text, module):
    """(line, dotted name) of every import in ``text``, the source of ``module`` (a dotted
    name such as ``hydro_ftc.analysis.replay``), relative imports resolved."""
    package = module.split('.')[:-1]
    out = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package[:len(package) - node.level + 1] if node.level else []
            if node.module:
                out.append((node.lineno, '.'.join(base + [node.module])))
            else:
                out += [(node.lineno, '.'.join(base + [a.name])) for a in node.names]
    return out


def _layer_breaks(text, module):
    """The imports of ``module`` that break :data:`LAYERS` or :data:`ROS_FREE`."""
    rank = {pkg: i for i, layer in enumerate(LAYERS) for pkg in layer}
    own = module.split('.')[1]
    found = []
    for line, name in _imported(text, module):
        parts = name.split('.')
        if parts[0] == 'hydro_ftc' and len(parts) > 1 and parts[1] != own:
            if parts[1] not in rank or rank[parts[1]] >= rank[own]:
                found.append(f'{module}:{line} imports {name}')
        elif parts[0] in ROS_MODULES and own in ROS_FREE:
            found.append(f'{module}:{line} imports {name} (ROS)')
    return found


def test_each_layer_imports_only_the_layers_before_it():
    """Until issue 30 analysis/replay.py held the bag player: analysis imported app
    (PublishProgress), ros (qos) and rclpy. The player is ros/bag_player.py now."""
    found = []
    for path in sorted((ROOT / 'hydro_ftc').rglob('*.py')):
        module = '.'.join(path.relative_to(ROOT).with_suffix('').parts)
        if module.count('.') >= 2 or path.name != '__init__.py':
            found += _layer_breaks(path.read_text(), module)
    assert not found, 'import direction (docs/architecture.md, layers): ' + ', '.join(found)
    probe = ('from ..app.progress import P\nfrom ..ros import qos\nimport rclpy\n'
             'from . import plots\nfrom ..core import topics\nfrom .. import output\n')
    assert _layer_breaks(probe, 'hydro_ftc.analysis.replay') == [
        'hydro_ftc.analysis.replay:1 imports hydro_ftc.app.progress',
        'hydro_ftc.analysis.replay:2 imports hydro_ftc.ros',
        'hydro_ftc.analysis.replay:3 imports rclpy (ROS)']
    assert _layer_breaks('from .graph_env import x\n', 'hydro_ftc.index_page') == [
        'hydro_ftc.index_page:1 imports hydro_ftc.graph_env']


def test_every_test_function_asserts_something_that_can_fail():
    """No test function without an assertion, none whose only assertions are ``>= 0`` /
    ``> 0`` / ``is not None`` style (the rules and the short allow-list:
    test/assertion_shape.py)."""
    import assertion_shape
    found = assertion_shape.refusals(ROOT / 'test')
    assert not found, 'tests that cannot fail on what they name:\n' + '\n'.join(found)


CHECKER_CASES = {
    # (test body, refused with) - None: accepted
    'x = f()': 'asserts nothing',
    'x = f()\n    assert x >= 0': 'only >= 0',
    'x = f()\n    assert x > 0 and x is not None': 'only >= 0',
    'x = f()\n    assert len(x) > 0': 'only >= 0',
    'x = f()\n    assert x': 'only >= 0',
    'x = f()\n    assert all(v > 0.0 for v in x)': 'only >= 0',
    'x = f()\n    assert x != None': 'only >= 0',
    'x = f()\n    assert x == 3': None,
    'x = f()\n    assert x >= 0\n    assert x < 4': None,
    'with pytest.raises(ValueError):\n        f()': None,
    'np.testing.assert_allclose(f(), 1.0)': None,
    'check(f())': None,          # a helper of the suite that asserts for real
    'weak(f())': 'only >= 0',    # ... one whose only assertion is weak
    'nothing(f())': 'asserts nothing',
    'def inner():\n        assert f() == 2\n    inner()': None,
}
CHECKER_HELPERS = """
def check(x):
    assert x == 3

def weak(x):
    assert x is not None

def nothing(x):
    return x
"""


@pytest.mark.parametrize('body', sorted(CHECKER_CASES))
def test_assertion_checker_refuses_what_it_says(body):
    import assertion_shape
    sources = {'test_case.py': f'{CHECKER_HELPERS}\n\ndef test_it():\n    {body}\n'}
    found = assertion_shape.refusals(ROOT / 'test', sources)
    want = CHECKER_CASES[body]
    if want is None:
        assert found == []
    else:
        assert len(found) == 1 and found[0].startswith('test_case.py:') and want in found[0], \
            found


def test_assertion_checker_allow_list_names_real_tests():
    """Every entry of the allow-list is a test that exists and that the checker would refuse
    without it (no stale entry)."""
    import assertion_shape
    allowed = dict(assertion_shape.ALLOWED)
    try:
        assertion_shape.ALLOWED.clear()
        found = assertion_shape.refusals(ROOT / 'test')
    finally:
        assertion_shape.ALLOWED.update(allowed)
    refused = {tuple(f.split(' ', 1)[0].split(':')[0:1]) + (f.split(' ')[1].rstrip(':'),)
               for f in found}
    assert set(allowed) == refused
    assert all(reason for reason in allowed.values())
