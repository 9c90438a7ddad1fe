"""`colcon build` installs what `ros2 run hydro_ftc <node>` needs (colcon-core + colcon-ros)."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest


ROOT = Path(__file__).resolve().parent.parent
EXECUTABLES = ('plant', 'controller', 'detector', 'recorder', 'graph', 'monitor', 'plot_bridge',
               'adapter',
               'hydro-ftc')


def _package_files():
    out = subprocess.run(['git', 'ls-files'], cwd=ROOT, capture_output=True, text=True)
    files = out.stdout.split() if out.returncode == 0 else []
    return files or [str(p.relative_to(ROOT)) for p in ROOT.rglob('*') if p.is_file()
                     and '.venv' not in p.parts and '.git' not in p.parts]


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory):
    colcon = Path(sys.executable).parent / 'colcon'
    if not colcon.exists():
        pytest.fail('colcon is missing from the venv: requirements-dev.txt pins colcon-core')
    ws = tmp_path_factory.mktemp('ws')
    for rel in _package_files():
        dst = ws / 'src' / 'hydro_ftc' / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, dst)
    res = subprocess.run([str(colcon), 'build', '--base-paths', 'src'], cwd=ws,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    return ws / 'install' / 'hydro_ftc'


def test_executables_installed_where_ros2_run_looks(colcon_install):
    lib = colcon_install / 'lib' / 'hydro_ftc'
    for name in EXECUTABLES:
        exe = lib / name
        assert exe.is_file() and os.access(exe, os.X_OK), exe


def test_ament_index_marker_and_share_files(colcon_install):
    share = colcon_install / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'hydro_ftc').is_file()
    assert (share / 'hydro_ftc' / 'package.xml').is_file()
    assert (share / 'hydro_ftc' / 'config' / 'hydro_ftc.yaml').is_file()
    for folder in ('scenarios', 'campaigns', 'mappings'):  # every YAML the checkout has
        installed = share / 'hydro_ftc' / 'config' / folder
        shipped = ROOT / 'config' / folder
        assert sorted(p.relative_to(installed) for p in installed.rglob('*.yaml')) == \
            sorted(p.relative_to(shipped) for p in shipped.rglob('*.yaml')), folder
    assert (share / 'hydro_ftc' / 'launch' / 'hydro_ftc.launch.py').is_file()


def test_installed_package_finds_its_config(colcon_install):
    site = next(colcon_install.glob('lib/python3*/site-packages'))
    env = dict(os.environ, PYTHONPATH=str(site))
    code = ('import hydro_ftc.core.params as p, sys; print(p.package_root())')
    res = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                         cwd=colcon_install)
    assert res.returncode == 0, res.stderr
    assert Path(res.stdout.strip()) == colcon_install / 'share' / 'hydro_ftc'
