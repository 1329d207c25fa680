#!/usr/bin/env bash
# Issue 23 item 3: the bracketing search in ω against the dense grid, on example (a).
#   benches/optimize/bracket-vs-grid.sh BIN OUT [micro|real]
# Runs studies/optimize/reversal-k_f2.toml (0.25 rad/s grid) and reversal-k_f2-bracket.toml
# (1 rad/s grid + bracketing to 0.02 rad/s) with the same seed; `micro` (the default) first
# swaps in the microscopic protocol of tests/it/optimize.rs (2 × 2 feed, 0.05 s + 0.05 s,
# spring-dashpot, band threshold 2 mm/s, seed 3), `real` keeps the files' (default) protocol.
# Prints the evaluations of each and, where the two searches judged the same designs, the
# largest and mean difference of each metric between them.
set -euo pipefail
bin=$(realpath "$1"); out=$2; mode=${3:-micro}
here=$(cd "$(dirname "$0")/../.." && pwd)
mkdir -p "$out"
for f in reversal-k_f2 reversal-k_f2-bracket; do
  python3 - "$here/studies/optimize/$f.toml" "$out/$f.toml" "$mode" <<'PY'
import sys
src, dst, mode = sys.argv[1:]
t = open(src).read()
if mode == "micro":
    t = t.replace("[operating]\nreplicas = 1\n", "[operating]\nreplicas = 1\ndt = 1e-5\nt_settle = 0.05\nt_average = 0.05\ncontact = \"spring-dashpot\"\nbackend = \"cpu\"\nband_threshold = 0.002\n[operating.params.feed]\ncolumns = 2\nlayers = 2\n")
    t = t.replace("seed = 1", "seed = 3").replace("reversal_target = 137.0\n", "reversal_target = 137.0\n[constraints]\nunsettled_share = { max = 1.0 }\n")
open(dst, "w").write(t)
PY
  [ -f "$out/$f/best.toml" ] || { /usr/bin/time -f "$f: %e s wall, %M KB peak" "$bin" optimize "$out/$f.toml" --out "$out/$f" --quiet --force 2>&1 | tail -1; }
done
python3 - "$out" <<'PY'
import csv, sys, os
out = sys.argv[1]
g = list(csv.DictReader(open(os.path.join(out, "reversal-k_f2/history.csv"))))
b = list(csv.DictReader(open(os.path.join(out, "reversal-k_f2-bracket/history.csv"))))
eg, eb = (sum(int(r["points"]) for r in h) for h in (g, b))
print(f"evaluations: grid {eg}, bracket {eb} ({eb / eg:.0%})")
for name, h in (("grid", g), ("bracket", b)):
    bm = list(csv.DictReader(open(os.path.join(out, ("reversal-k_f2" if name == "grid" else "reversal-k_f2-bracket"), "best/designs_by_mass.csv"))))
    feas = [r for r in h if r["feasible"] == "true"]
    best = max(feas, key=lambda r: float(r["objective"])) if feas else None
    print(f"{name}: best k_f2 {best['eliminators.k_f2'] if best else '-'}, its reversal in the search {best['reversal_omega_mean'] if best else '-'}, on the fine sweep {bm[0]['reversal_omega']}")
same = [(x, y) for x, y in zip(g, b) if x["eliminators.k_f2"] == y["eliminators.k_f2"]]
print(f"designs judged by both: {len(same)} of {len(g)}")
for k in ["reversal_omega_mean", "right_band_width_min", "left_band_width_min", "right_peak_velocity_min", "left_peak_velocity_min", "amp_max", "foundation_force_max"]:
    d = [abs(float(x[k]) - float(y[k])) for x, y in same if x[k].lower() != "nan" and y[k].lower() != "nan"]
    if d:
        print(f"  {k}: max |Δ| {max(d):.4g}, mean {sum(d) / len(d):.4g} over {len(d)}")
PY
