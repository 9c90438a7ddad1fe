#!/usr/bin/env bash
# Create (or reuse) the project-local virtual environment .venv and install every dependency
# from the project's own pinned files. Idempotent: re-running only installs what changed.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
PY="${HYDRO_FTC_PYTHON:-}"
if [ -z "$PY" ]; then
  for cand in python3.11 python3; do
    if command -v "$cand" >/dev/null 2>&1 && "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
      PY="$cand"; break
    fi
  done
fi
[ -n "$PY" ] || { echo "bootstrap: Python 3.11 is required (the rclpy wheels are cp311 only)" >&2; exit 1; }
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
stamp=.venv/.hydro_ftc_deps
want="$(cat requirements.txt requirements-dev.txt setup.py setup.cfg package.xml | sha256sum | cut -d' ' -f1)"
t0=$SECONDS
pip_log=.venv/.hydro_ftc_pip.log
pip_install() {
  # STEP WHAT ARGS...: a line for the step, then one per package pip collects and for what it
  # installs, each with the seconds since bootstrap began; pip's whole output goes to
  # $pip_log, and when pip fails its last lines are shown (minus the notes about this
  # machine's unused local index locations)
  local step="$1" what="$2" status=0
  shift 2
  echo "bootstrap: [$step] $what ..." >&2
  .venv/bin/python -m pip install --disable-pip-version-check --progress-bar off "$@" 2>&1 \
    | while IFS= read -r line; do
        printf '%s\n' "$line" >>"$pip_log"
        case "$line" in
          Collecting*|"Installing collected packages"*|"Successfully installed"*)
            printf 'bootstrap:   %4ss  %s\n' "$((SECONDS - t0))" "${line:0:160}" >&2 ;;
        esac
      done || status=$?
  if [ "$status" -ne 0 ]; then
    echo "bootstrap: [$step] pip failed (exit $status); the end of its output ($pip_log):" >&2
    tail -n 40 "$pip_log" \
      | { grep -v -e 'is ignored: it is neither a file nor a directory' || true; } >&2
  fi
  return "$status"
}
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "bootstrap: installing the pinned dependencies into .venv (~2-3 min the first time)" >&2
  : >"$pip_log"
  pip_install 1/3 "upgrading pip" --upgrade pip
  pip_install 2/3 "requirements-dev.txt: rclpy and the ROS 2 messages, numpy, numba, matplotlib, ..." -r requirements-dev.txt
  pip_install 3/3 "hydro_ftc itself (editable)" --no-deps -e .
  echo "$want" >"$stamp"
  echo "bootstrap: dependencies installed in $((SECONDS - t0)) s (pip's output: $pip_log)" >&2
fi
# The compiled core (hydro_ftc/core/batch.py, numba): compiled here once, so that set-up pays
# it (~20-30 s) and not the first test run, campaign or simulation. numba's on-disk cache
# (batch.cache_dir(): a directory per source version) holds each function's entry under its
# source file's path and is valid only for that file's modification time and size - a fresh
# clone, a new worktree or a checkout that rewrites hydro_ftc/core/*.py compiles again. The
# stamp is exactly that key; re-running with nothing changed costs nothing.
core_stamp=.venv/.hydro_ftc_compiled_core
core_want="$({ echo "$want ${XDG_CACHE_HOME:-$HOME/.cache}"; stat -c '%n %Y %s' -- "$root"/hydro_ftc/core/*.py; } | sha256sum | cut -d' ' -f1)"
if [ ! -f "$core_stamp" ] || [ "$(head -n1 "$core_stamp")" != "$core_want" ] \
    || [ ! -d "$(sed -n 2p "$core_stamp")" ]; then
  .venv/bin/python - "$core_stamp" "$core_want" <<'PY'
import sys
import time

from hydro_ftc.core import batch
from hydro_ftc.core.params import load_scenario

stamp, want = sys.argv[1:3]
where = batch.cache_dir()
print(f'bootstrap: compiling the simulation core with numba (~20-30 s once per checkout and '
      f'source version, else loaded from {where}) ...', file=sys.stderr, flush=True)
t0 = time.monotonic()
# one sample of the default scenario: the one signature every run uses (all floats, arrays)
batch.simulate_compiled(load_scenario(overrides={'sim.duration_s': 1e-3}))
# the compiled stage steps of the nodes and simulate() (engine.step_functions): resolved when
# a holder is built, so building each once puts their entry points in the cache
from hydro_ftc.core import engine
s = load_scenario()
engine.ClosedLoop(s, compiled=True)
engine.PlantStage(s, compiled=True), engine.ControllerStage(s, compiled=True)
engine.DetectorStage(s, compiled=True)
print(f'bootstrap: compiled core ready ({time.monotonic() - t0:.1f} s)', file=sys.stderr)
with open(stamp, 'w') as f:
    f.write(f'{want}\n{where}\n')
PY
fi
