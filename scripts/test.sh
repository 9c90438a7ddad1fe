#!/usr/bin/env bash
# The test suite: set everything up, lint (ruff), type-check (mypy), then run pytest in the venv.
# Arguments go to pytest (e.g. ./scripts/test.sh -m 'not graph and not slow' for the quick run).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/bootstrap.sh"
cd "$root"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
if [ "$#" -eq 0 ]; then  # the whole suite: lint (ruff.toml), type check (mypy.ini), every test
  .venv/bin/python -m ruff check .
  .venv/bin/python -m mypy  # the whole package (files = hydro_ftc in mypy.ini)
fi
exec .venv/bin/python -m pytest -q "$@"
