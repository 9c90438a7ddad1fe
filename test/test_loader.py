"""The one loader of every file the project reads (hydro_ftc.core.loader; issue 27 case 9):
YAML aliases refused, a size limit, only regular files, a spec's ``base`` checked to be a
scenario file in ``--dry-run`` too, and errors of one line that quote no file content and no
non-scalar value."""
import os
import resource
import subprocess
import sys
import threading

import pytest
import yaml

from hydro_ftc.bag.metadata import BagFormatError, read_metadata_file
from hydro_ftc.bag.qos import normalize_profiles
from hydro_ftc.campaign.spec import SpecError, load_spec
from hydro_ftc.core import loader
from hydro_ftc.core.params import ParameterError, load_scenario, load_yaml_file, parse_assignment

from conftest import ROOT

HANG_S = 120  # against hangs only (a FIFO opened for reading blocks until a writer comes)
MEMORY_LIMIT = 1024 * 2 ** 20
"""Address space of a ``campaign --dry-run`` child (1 GiB; it needs ~0.3 GiB): main 4df4187
took 2.16 GB and 41 s for the 8-level bomb, and wrote a 722 MB error message."""
SECRET = 'root:$6$not-a-real-hash-SECRET:20228:0:99999:7:::'


def bomb(levels, width=10):
    """``&a0 [0.0 x width]``, each level ``width`` aliases of the one below: ~0.5 KB of YAML
    that expands to ``width ** levels`` floats (10^8 for 8 x 10)."""
    inner = '&a0 [' + ', '.join(['0.0'] * width) + ']'
    for i in range(1, levels):
        inner = f'&a{i} [{inner}, ' + ', '.join([f'*a{i - 1}'] * (width - 1)) + ']'
    return inner


def _write(path, text):
    path.write_text(text)
    return path


PEAK_AT_EXIT = (
    "import atexit, os, sys\n"
    "def _peak():\n"
    "    with open('/proc/self/status') as fh:\n"
    "        kb = next(line for line in fh if line.startswith('VmHWM')).split()[1]\n"
    "    with open(os.environ['HYDRO_TEST_PEAK_FILE'], 'w') as out:\n"
    "        out.write(kb)\n"
    "atexit.register(_peak)\n")
"""Prepended to a ``-c`` child: at its exit it writes its own peak resident memory (kB, the
VmHWM of /proc/self/status). Not the ``ru_maxrss`` of ``wait4``: Linux carries a process's
high-water mark across ``exec``, so that figure is the forking pytest worker's when the worker
is the bigger (a worker at 543 MB failed this file's bomb test in CI)."""


def _limited(argv, tmp_path):
    """``argv`` (``[python, '-c', code, ...]`` or ``[python, '-m', module, ...]``) in a child
    process limited to MEMORY_LIMIT of address space (a reader that reads /dev/zero or a
    64 GiB file must not take the machine's memory with it; main 4df4187 did); the
    CompletedProcess and the child's own peak resident memory in bytes (:data:`PEAK_AT_EXIT`;
    None if it wrote none)."""
    def limit_memory():
        resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))
    python, flag, target, *rest = argv
    code = target if flag == '-c' else (
        f'import runpy\nsys.argv = [{target!r}] + sys.argv[1:]\n'
        f'runpy.run_module({target!r}, run_name="__main__", alter_sys=True)\n')
    peak_file = tmp_path / 'peak_kb'
    env = dict(os.environ, HYDRO_TEST_PEAK_FILE=str(peak_file))
    with open(tmp_path / 'stdout', 'w+') as out, open(tmp_path / 'stderr', 'w+') as err:
        proc = subprocess.Popen([python, '-c', PEAK_AT_EXIT + code, *rest], cwd=ROOT,
                                stdout=out, stderr=err, preexec_fn=limit_memory, env=env)
        guard = threading.Timer(HANG_S, proc.kill)
        guard.start()
        try:
            proc.wait()
        finally:
            guard.cancel()
        out.seek(0)
        err.seek(0)
        res = subprocess.CompletedProcess(argv, proc.returncode, out.read(), err.read())
    peak = int(peak_file.read_text()) * 1024 if peak_file.exists() else None
    return res, peak


def _dry_run(spec, tmp_path):
    """``hydro-ftc campaign SPEC --dry-run`` under :func:`_limited`."""
    return _limited([sys.executable, '-m', 'hydro_ftc.app.cli', 'campaign', str(spec),
                     '--dry-run', '--out', str(tmp_path / 'out')], tmp_path)


def _load_in_child(call, path, tmp_path):
    """The error line of ``hydro_ftc...CALL(path)`` run under :func:`_limited` ('' if none)."""
    module, func = call.rsplit('.', 1)
    code = (f'import sys\nfrom {module} import {func}\ntry:\n    {func}(sys.argv[1])\n'
            f'except Exception as exc:\n    print(type(exc).__name__ + ": " + str(exc))\n')
    res, _ = _limited([sys.executable, '-c', code, str(path)], tmp_path)
    assert res.returncode == 0, (res.returncode, res.stderr[-2000:])
    return res.stdout.strip()


def _one_line(text, limit=400):
    lines = text.strip().splitlines()
    assert len(lines) == 1 and len(lines[0]) < limit, text[:2000]
    return lines[0]


@pytest.mark.parametrize('form', ['grid', 'choice'])
def test_an_alias_bomb_in_a_spec_is_refused_at_once_in_one_line(tmp_path, form):
    value = bomb(8)
    text = (f'name: bomb\ngrid:\n  fault.ct: {value}\n' if form == 'grid' else
            f'name: bomb\nrandom:\n  n: 2\n  params:\n    fault.ct: {{choice: {value}}}\n')
    spec = _write(tmp_path / 'bomb.yaml', text)
    assert spec.stat().st_size < 600
    res, peak = _dry_run(spec, tmp_path)
    assert res.returncode == 2, res.stderr[:2000]
    line = _one_line(res.stderr)
    assert str(spec) in line and 'YAML aliases and merge keys are not allowed' in line
    assert ('line 3' if form == 'grid' else 'line 5') in line, line
    assert '0.0, 0.0' not in line and 'Traceback' not in res.stderr
    assert peak is not None and peak < MEMORY_LIMIT // 2, peak   # the child's own
    assert not (tmp_path / 'out').exists()


@pytest.mark.parametrize('text', [
    '&x [1, *x]\n',                              # recursive
    'a: &x {b: 1}\nc: *x\n',                     # shared
    'a: &x {b: 1}\nc: {<<: *x}\n',               # a merge key is an alias too
])
def test_every_alias_is_refused_by_the_loader(tmp_path, text):
    with pytest.raises(yaml.YAMLError, match='aliases'):
        loader.yaml_document(text)
    with pytest.raises(ParameterError, match=r'^\S+a\.yaml: not valid YAML: an alias .* line'):
        load_yaml_file(_write(tmp_path / 'a.yaml', text))


def test_an_anchor_without_an_alias_and_an_inline_merge_are_read():
    assert loader.yaml_document('a: &x {b: 1}\nc: {<<: {d: 2}, e: 3}\n') == \
        {'a': {'b': 1}, 'c': {'d': 2, 'e': 3}}
    assert loader.yaml_document('x: 1e-7') == {'x': 1e-07}     # YAML 1.2 floats, as before


def test_libyaml_and_the_python_parser_read_every_shipped_file_alike(monkeypatch):
    files = sorted((ROOT / 'config').rglob('*.yaml')) + sorted((ROOT / 'hydro_ftc').rglob(
        '*.yaml'))
    assert len(files) > 5 and loader._Loader is not loader._PyLoader   # libyaml installed
    fast = [loader.load_yaml(f) for f in files]
    monkeypatch.setattr(loader, '_Loader', loader._PyLoader)
    assert [loader.load_yaml(f) for f in files] == fast
    assert loader.yaml_document('a: 1e5\nb: [2.0e-3]') == {'a': 1e5, 'b': [2e-3]}
    with pytest.raises(yaml.YAMLError, match='anchored at line 1, column 4'):
        loader.yaml_document('a: &x [1]\nb: *x\n')


def test_alias_values_of_the_command_line_and_a_bags_qos_string_are_refused():
    with pytest.raises(ParameterError, match="--set: key 'fault.ct': cannot parse value"):
        parse_assignment('fault.ct=[&a [1.0], *a]')
    with pytest.raises(ValueError, match='offered_qos_profiles: not valid YAML: .*aliases'):
        normalize_profiles('- &p {depth: 1}\n- *p\n')


@pytest.mark.parametrize('base', ['/etc/shadow', 'secret', 'secret.yaml'])
def test_a_base_that_is_not_a_scenario_is_refused_in_dry_run_and_never_quoted(tmp_path, base):
    (tmp_path / 'secret').write_text(SECRET + '\nbin:*:20228:0:99999:7:::\n')
    (tmp_path / 'secret.yaml').write_text(SECRET + '\npassword: hunter2-SECRET\n')
    if base == '/etc/shadow' and not os.path.isfile(base):
        pytest.skip('no /etc/shadow here')
    spec = _write(tmp_path / 'spec.yaml', f'name: s\nbase: {base}\n')
    res, _ = _dry_run(spec, tmp_path)
    assert res.returncode == 2, res.stderr
    line = _one_line(res.stderr)
    assert f"{spec}: key 'base'" in line, line
    assert 'not a scenario file' in line or 'has no ros__parameters' in line, line
    assert 'SECRET' not in line and 'root:' not in line and 'hunter2' not in line, line
    if base == '/etc/shadow':
        assert '.yaml or .yml' in line     # refused unread


def test_a_base_scenario_with_a_bad_value_is_refused_before_running(tmp_path):
    _write(tmp_path / 'base.yaml', '/**:\n  ros__parameters:\n    fault: {ct: -1.0}\n')
    with pytest.raises(SpecError, match=r"key 'base': .*base.yaml: key 'fault.ct': value -1.0 "
                                        r"outside the allowed range"):
        load_spec(_write(tmp_path / 'spec.yaml', 'name: s\nbase: base.yaml\n'))


def test_a_huge_file_is_refused_without_reading_it(tmp_path):
    big = tmp_path / 'big.yaml'
    with open(big, 'wb') as fh:              # sparse: 64 GiB that take no disk
        fh.truncate(64 * 2 ** 30)
    assert _load_in_child('hydro_ftc.campaign.spec.load_spec', big, tmp_path) == \
        f'SpecError: {big}: 68,719,476,736 bytes; a campaign spec may have at most 1 MiB'
    assert 'at most 1 MiB' in _load_in_child('hydro_ftc.core.params.load_scenario', big,
                                             tmp_path)
    bag = tmp_path / 'bag'
    bag.mkdir()
    with open(bag / 'metadata.yaml', 'wb') as fh:
        fh.truncate(17 * 2 ** 20)
    with pytest.raises(BagFormatError, match='a rosbag2 metadata file may have at most 16 MiB'):
        read_metadata_file(bag)


def test_a_device_a_fifo_or_a_directory_is_not_read(tmp_path):
    """``/dev/zero`` never ends and a FIFO blocks the open: main 4df4187 read the first until
    memory ran out and hung on the second (each tried in a child limited to 1 GiB)."""
    (tmp_path / 'zero.yaml').symlink_to('/dev/zero')
    os.mkfifo(tmp_path / 'fifo.yaml')
    (tmp_path / 'dir.yaml').mkdir()
    for name, kind in (('zero.yaml', 'a device'), ('fifo.yaml', 'a FIFO'),
                       ('dir.yaml', 'a directory')):
        line = _load_in_child('hydro_ftc.core.params.load_yaml_file', tmp_path / name, tmp_path)
        assert line == (f'ParameterError: {tmp_path / name}: cannot read: it is {kind}, not a '
                        f'parameter file (a regular file)'), line


def test_json_inputs_go_through_the_same_reader(tmp_path):
    os.mkfifo(tmp_path / 'run.json')
    assert 'a FIFO' in _load_in_child('hydro_ftc.core.loader.load_json', tmp_path / 'run.json',
                                      tmp_path)
    _write(tmp_path / 'deep.json', '[' * 100_000 + ']' * 100_000)
    with pytest.raises(loader.InputError, match='deep.json: not valid JSON: nested too deeply'):
        loader.load_json(tmp_path / 'deep.json')
    _write(tmp_path / 'bad.json', '{"a": [1, 2,\n')
    with pytest.raises(loader.InputError, match=r'bad.json: not valid JSON: .* at line 2'):
        loader.load_json(tmp_path / 'bad.json')


@pytest.mark.parametrize('body', [
    'name: x\ngrid:\n  fault.ct: [[1.0e-7, 2.0e-7, 3.0e-7]]\n',
    'name: x\nrandom: {n: 2, params: {fault.ct: {choice: [{a: 1.0e-7, b: 2.0e-7}]}}}\n',
    'name: x\nset: {design.controller: ' + 'nrc' * 5000 + '}\n',
    'name: x\ngrid: [1.0e-7, 2.0e-7, 3.0e-7]\n',
    'name: x\npoints: [[1.0e-7, 2.0e-7, 3.0e-7]]\n',
])
def test_spec_errors_show_no_non_scalar_value_and_stay_short(tmp_path, body):
    with pytest.raises(SpecError) as err:
        load_spec(_write(tmp_path / 'spec.yaml', body))
    text = _one_line(str(err.value), 300)
    assert '2e-07' not in text and 'nrcnrcnrcnrcnrcnrcnrcnrc' not in text, text
    assert str(tmp_path / 'spec.yaml') in text


def test_keys_that_are_not_names_are_not_quoted(tmp_path):
    path = _write(tmp_path / 's.yaml', SECRET + '\n')    # parses as {SECRET[:-1]: None}
    with pytest.raises(ParameterError) as err:
        load_scenario(path)
    assert 'SECRET' not in str(err.value) and 'not a name' in str(err.value)
    with pytest.raises(ParameterError, match=r"key 'fault.cT' is not a hydro_ftc parameter; "
                                             r"did you mean 'fault.ct'"):
        load_scenario(_write(tmp_path / 't.yaml', '/**:\n  ros__parameters:\n'
                                                  '    fault: {cT: 1.0e-7}\n'))


def test_describe_shows_scalars_and_only_the_size_of_the_rest():
    shared = [0.0] * 10
    huge = [shared] * 10 ** 6                       # what an alias bomb builds
    assert loader.describe(huge) == 'a list of 1000000 items'
    assert loader.describe({'a': 1}) == 'a mapping of 1 key'
    assert loader.describe(-1.5) == '-1.5' and loader.describe('nrc') == "'nrc'"
    assert loader.describe('x' * 1000) == 'a string of 1000 characters'
    assert loader.describe('x\ny') == "'x\\ny'"

    assert loader.describe(10 ** 50) == '<51-digit integer>'
    assert loader.describe(-10 ** 5000) == '-<~5001-digit integer>'
    assert loader.describe_key('fault.ct') == "'fault.ct'"
    assert loader.describe_key('root:x:1') == '<a key of 8 characters that is not a name>'


def test_a_long_base_path_that_does_not_exist_is_still_named(tmp_path):
    """A path is no content: a missing base is shown in full (up to 400 characters), not as
    "a string of N characters" (how ccadccc showed any string longer than 58)."""
    base = str(tmp_path / ('d' * 80) / 'nowhere.yaml')
    with pytest.raises(SpecError, match=f"key 'base': scenario file '{base}' not found"):
        load_spec(_write(tmp_path / 'spec.yaml', f'name: s\nbase: {base}\n'))
