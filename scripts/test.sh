#!/usr/bin/env bash
# The test suite: set everything up, lint (ruff), type-check (mypy), then run pytest in the venv.
# Arguments go to pytest (e.g. ./scripts/test.sh -m 'not graph and not slow' -n auto for the quick
# run: pytest-xdist, one worker per core, each test file on one worker - setup.cfg --dist loadfile).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/bootstrap.sh"
cd "$root"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
# Bytecode kept under .venv, never beside the sources: this VM and the CI machine set
# PYTHONDONTWRITEBYTECODE=1, with which pytest re-rewrites every test module and its plugins'
# (hypothesis) on every run and each CLI subprocess compiles hydro_ftc again - 4.8 s of CPU
# per xdist worker's collection instead of 1.9 s (docs/notes.md §4 "Tests"). With a
# prefix the source tree stays free of __pycache__ as before; .venv is rebuilt with it.
export PYTHONPYCACHEPREFIX="${PYTHONPYCACHEPREFIX:-$root/.venv/pycache}"
unset PYTHONDONTWRITEBYTECODE
if [ "$#" -eq 0 ]; then  # the whole suite: lint (ruff.toml), type check (mypy.ini), every test
  .venv/bin/python -m ruff check .
  .venv/bin/python -m mypy  # the whole package (files = hydro_ftc in mypy.ini)
  # the tests without ROS processes on every core; then the graph tests one at a time (they
  # start node processes and some measure a loaded host on purpose: nothing else beside them)
  status=0
  .venv/bin/python -m pytest -q -m 'not graph' -n auto || status=$?
  # one re-run of a failed graph test (was two until the lost-sample repair waited 3 s for a
  # heartbeat; a second failure fails CI, and every re-run is listed in the summary with the
  # first attempt's traceback and assertion message: docs/notes.md §4 "Tests"); the 40 slowest
  # graph tests are listed with their times (where the phase's wall time goes)
  .venv/bin/python -m pytest -q -m graph --reruns 1 --reruns-delay 5 -rR \
    --rerun-show-tracebacks --durations=40 --durations-min=1 || status=$?
  exit "$status"
fi
exec .venv/bin/python -m pytest -q "$@"
