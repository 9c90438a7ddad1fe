#!/usr/bin/env bash
# The main job: set everything up, run the paper's Case 2 (incipient leak) through the real
# node graph (plant, controller, detector, recorder as separate ROS 2 processes, lockstep),
# then analyse the recorded bag. Results: out/case2/bag (rosbag2 + MCAP) and
# out/case2/report/report.html (metrics.json, figures).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/bootstrap.sh"
cd "$root"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
out="${1:-out/case2}"
# Nothing is deleted here: a previous main.sh run in "$out" is replaced by `run --overwrite`
# (which removes only a run hydro-ftc wrote, and refuses anything else) and `analyze --force`
# (which replaces only its own report files); a directory holding anything else is refused.
if [ -e "$out" ] && [ ! -f "$out/run.json" ] && [ -n "$(ls -A "$out" 2>/dev/null || echo x)" ]; then
  echo "main.sh: $out exists and holds no hydro-ftc run; give a new or empty directory" >&2
  exit 2
fi
.venv/bin/hydro-ftc run config/scenarios/case2.yaml --out "$out" --overwrite
.venv/bin/hydro-ftc analyze "$out/bag" --out "$out/report" --force
echo
echo "bag:     $out/bag   (.venv/bin/hydro-ftc bag info $out/bag; with a ROS 2 install also ros2 bag info)"
echo "plots:   .venv/bin/hydro-ftc bag export $out/bag --format mcap --out $out/plot, then open $out/plot/*.mcap"
echo "         in Foxglove / PlotJuggler with docs/layouts/ (docs/topics.md: Plotting in Foxglove / PlotJuggler)"
echo "report:  $out/report/report.html  (metrics: $out/report/metrics.json)"
echo "index:   file://$(cd "$out" && pwd)/index.html  (one page linking all of the above)"
