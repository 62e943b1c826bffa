#!/usr/bin/env bash
# The paper's Experiments 1-3, open and closed loop, on a simulated rig; then one report.
# Usage: scripts/campaign.sh [PLANT] [LAPS] [PLANT_MESH] [OUT_DIR]
#   PLANT: virtual (full FEM robot, default) or reduced; LAPS: laps per trajectory / repetitions of
#   the exp1 table (default: the protocol's 10); PLANT_MESH: mesh preset of the plant (default: medium, the experiments' mesh).
set -euo pipefail
cd "$(dirname "$0")/.."
plant=${1:-virtual}; laps=${2:-}; mesh=${3:-medium}; out=${4:-logs/campaign-$plant}
mkdir -p "$out"
lapflag=(); [ -n "$laps" ] && lapflag=(--laps "$laps")
for exp in exp1 exp2 exp3; do
  for loop in open closed; do
    f="$out/$exp-$loop.mcap"
    [ -f "$f" ] && { echo "skip $f (exists)"; continue; }
    /usr/bin/time -f "$exp $loop: %e s" .venv/bin/softbot run "$exp" --"$loop"-loop --plant "$plant" \
      --mesh "$mesh" "${lapflag[@]}" --out "$f" --no-progress --json > "$out/$exp-$loop.json"
  done
done
.venv/bin/softbot report "$out"/*.mcap --out "reports/campaign-$plant" --json > "$out/report.json"
