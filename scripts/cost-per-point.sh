#!/usr/bin/env bash
# Cost per converged map point, old protocol against the default, in one run on one machine:
# wall time, steps and the velocity's bias against the fine-step limit (docs/VALIDATION.md §4:
# implicit scheme at 4e-6 s) at the issue's operating points, one replica each (φ0 = 0).
# Usage: scripts/cost-per-point.sh [path/to/vibromap]
set -euo pipefail
bin=${1:-target/release/vibromap}
limit() { case "$1" in 133.2) echo 0.19688 ;; 136) echo 0.24973 ;; 138) echo -0.17768 ;; esac; }
printf '| protocol | ω_ss (rad/s) | steps | wall (s) | v (m/s) | bias vs limit |\n|---|---|---|---|---|---|\n'
for w in 133.2 136 138; do
    for proto in old new; do
        if [ $proto = old ]; then
            args="--scheme explicit --start rest --settle-window 0 --dt 1.25e-6"
        else
            args=""
        fi
        out=$("$bin" simulate --omega "$w" --feed-mass 20 --replicas 1 --json $args)
        python3 - "$proto" "$w" "$(limit "$w")" "$out" <<'PY'
import json, sys
proto, w, lim, out = sys.argv[1], sys.argv[2], float(sys.argv[3]), json.loads(sys.argv[4])
v = out["velocity_mean"]
name = "old: explicit, dt 1.25e-6 s, rest start, 15 s + 5 s" if proto == "old" else "default: implicit, dt 3.2e-5 s, warm start, detection + 5 s"
print(f"| {name} | {w} | {out['steps_per_instance']} | {out['wall_time_s']:.2f} | {v:+.5f} | {100 * (v - lim) / abs(lim):+.2f} % |")
PY
    done
done
