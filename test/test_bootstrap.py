"""scripts/bootstrap.sh shows progress during the first install (issue 28 section 3): a line
per step and per package pip collects, each with the elapsed seconds; pip's whole output in a
log, its end shown when pip fails; a second run with nothing changed prints nothing and runs
no pip (idempotent). Run against a copy of the project's set-up files with a stand-in
``.venv/bin/python`` that answers as pip does (no network, no real install)."""
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
STUB = r'''#!/usr/bin/env bash
echo "$*" >> "$(dirname "$0")/../calls.log"
if [ "$1" = -m ] && [ "$2" = pip ]; then
  case "$*" in
    *requirements-dev.txt*)
      printf 'Collecting numpy==1.26.4 (from -r requirements.txt (line 2))\n'
      printf '  Using cached numpy-1.26.4-cp311-cp311-manylinux.whl (18.3 MB)\n'
      printf 'Collecting ros-jazzy-rclpy==7.1.6 (from -r requirements.txt (line 1))\n'
      if [ -n "${FAKE_PIP_RC:-}" ]; then
        printf 'ERROR: Could not find a version that satisfies the requirement x==9\n' >&2
        exit "$FAKE_PIP_RC"
      fi
      printf 'Installing collected packages: numpy, ros-jazzy-rclpy\n'
      printf 'Successfully installed numpy-1.26.4 ros-jazzy-rclpy-7.1.6\n' ;;
    *) printf 'Requirement already satisfied: pip\n' ;;
  esac
  exit 0
fi
if [ "$1" = - ]; then   # the compile step: write its stamp as the real one does
  cat > /dev/null
  printf '%s\n%s\n' "$3" "$(dirname "$0")" > "$2"
fi
exit 0
'''


@pytest.fixture
def project(tmp_path):
    p = tmp_path / 'proj'
    (p / 'scripts').mkdir(parents=True)
    shutil.copy(ROOT / 'scripts' / 'bootstrap.sh', p / 'scripts' / 'bootstrap.sh')
    for name in ('requirements.txt', 'requirements-dev.txt', 'setup.py', 'setup.cfg',
                 'package.xml'):
        shutil.copy(ROOT / name, p / name)
    (p / 'hydro_ftc' / 'core').mkdir(parents=True)
    (p / 'hydro_ftc' / 'core' / 'batch.py').write_text('# stand-in\n')
    (p / '.venv' / 'bin').mkdir(parents=True)
    stub = p / '.venv' / 'bin' / 'python'
    stub.write_text(STUB)
    stub.chmod(0o755)
    return p


def _bootstrap(project, **env):
    full = {**os.environ, 'HYDRO_FTC_PYTHON': sys.executable,
            'XDG_CACHE_HOME': str(project / 'cache'), **env}
    res = subprocess.run(['bash', str(project / 'scripts' / 'bootstrap.sh')], env=full,
                         capture_output=True, text=True)
    calls = (project / '.venv' / 'calls.log')
    text = calls.read_text() if calls.exists() else ''
    calls.unlink(missing_ok=True)
    return res, text.splitlines()


def test_first_install_shows_each_step_and_package_with_elapsed_time(project):
    res, calls = _bootstrap(project)
    assert res.returncode == 0, res.stderr
    err = res.stderr
    for step in ('[1/3] upgrading pip', '[2/3] requirements-dev.txt', '[3/3] hydro_ftc itself'):
        assert f'bootstrap: {step}' in err, err
    assert re.search(r'^bootstrap: +\d+s  Collecting numpy==1\.26\.4', err, re.M), err
    assert re.search(r'^bootstrap: +\d+s  Collecting ros-jazzy-rclpy==7\.1\.6', err, re.M), err
    assert re.search(r'^bootstrap: +\d+s  Installing collected packages: numpy', err, re.M)
    assert re.search(r'^bootstrap: dependencies installed in \d+ s', err, re.M), err
    assert 'Using cached' not in err                     # the details are in the log only
    log = (project / '.venv' / '.hydro_ftc_pip.log').read_text()
    assert 'Using cached numpy' in log and 'Requirement already satisfied: pip' in log
    assert sum(c.startswith('-m pip install') for c in calls) == 3
    # idempotent: nothing changed, nothing printed, no pip run
    res, calls = _bootstrap(project)
    assert res.returncode == 0 and res.stderr == '', res.stderr
    assert not any(c.startswith('-m pip') for c in calls), calls


def test_a_failed_install_shows_the_end_of_pips_output_and_stamps_nothing(project):
    assert _bootstrap(project)[0].returncode == 0
    stamp = (project / '.venv' / '.hydro_ftc_deps').read_text()
    with open(project / 'requirements-dev.txt', 'a') as f:
        f.write('# a changed pin\n')
    res, _ = _bootstrap(project, FAKE_PIP_RC='1')
    assert res.returncode == 1, res.stderr
    assert 'bootstrap: [2/3] pip failed (exit 1)' in res.stderr
    assert 'ERROR: Could not find a version that satisfies the requirement x==9' in res.stderr
    assert '[3/3]' not in res.stderr
    assert (project / '.venv' / '.hydro_ftc_deps').read_text() == stamp   # retried next time
    res, calls = _bootstrap(project)
    assert res.returncode == 0 and '[3/3]' in res.stderr, res.stderr
    assert (project / '.venv' / '.hydro_ftc_deps').read_text() != stamp
