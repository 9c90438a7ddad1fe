#!/usr/bin/env bash
# The main job: set everything up, then run the paper's Case 2 (incipient fault) and write
# metrics, figures and a report under out/case2/.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/bootstrap.sh"
cd "$root"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
exec .venv/bin/hydro-ftc simulate config/scenarios/case2.yaml --out out/case2 "$@"
