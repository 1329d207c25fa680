#!/usr/bin/env bash
# The implicit scheme per core: the numba peer (benches/peer/peer.py) beside vibromap's scalar
# reference and its lane groups, in one run, one thread each, the default 5 × 4 feed at
# 133.2 rad/s. Needs python3 with numba (PEER_PYTHON names another interpreter, e.g. a venv's).
#
#   benches/peer/run.sh [seconds]
set -euo pipefail
cd "$(dirname "$0")/../.."
secs=${1:-2}
py=${PEER_PYTHON:-python3}
json=$(mktemp --suffix=.json)
trap 'rm -f "$json"' EXIT
cargo build --release --quiet
VIBROMAP_PEER_JSON=$json cargo test --release --quiet --test it -- --ignored cpu_lanes::peer_constants >/dev/null
echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
for round in 1 2; do
  echo "-- round $round"
  for tol in 1e-9 1e-6; do
    "$py" benches/peer/peer.py "$json" "$secs" "$tol" | tail -1
  done
  # vibromap: scalar (one instance per task) and lanes (groups of four), average steps, batch
  # 1 and 4 on one thread.
  for lanes in 1 4; do
    RAYON_NUM_THREADS=1 target/release/vibromap bench --backend cpu --scheme implicit \
      --phase average --seconds "$secs" --cpu-lanes "$lanes" 2>&1 |
      awk -F'|' -v l="$lanes" '$6+0 == 1 || $6+0 == 4 { printf "vibromap --cpu-lanes %s, batch %d: %s instance-steps/s\n", l, $6, $7 }'
  done
done
echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
