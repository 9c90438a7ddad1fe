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
pip_install() {
  # pip's own output, minus the notes about this machine's unused local index locations
  .venv/bin/python -m pip install --disable-pip-version-check -q "$@" 2>&1 \
    | { grep -v -e 'is ignored: it is neither a file nor a directory' || true; }
  return "${PIPESTATUS[0]}"
}
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "bootstrap: installing the pinned dependencies into .venv ..." >&2
  pip_install --upgrade pip >/dev/null
  pip_install -r requirements-dev.txt
  pip_install --no-deps -e . >/dev/null
  echo "$want" > "$stamp"
fi
