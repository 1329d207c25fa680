#!/usr/bin/env bash
# Issue 23 example (b): CMA-ES (studies/optimize/bands.toml) against the Sobol' baseline
# (bands-sobol.toml, the same judgement of as many designs) over seeds, and the table of
# docs/VALIDATION.md §12.
#   benches/optimize/compare-sobol.sh BIN OUT [SEEDS...]   (default seeds: 1 2 3)
# Each run is `BIN optimize FILE --out OUT/NAME-seedS` with the file's seed replaced; a run
# already finished there is kept (optimize says "nothing to do"), so the script can be re-run
# after an interruption (it resumes the unfinished run). Prints one row per run: the best
# feasible objective (band_width_min, rad/s), the generation that found it, feasible designs,
# evaluations (operating points judged) and wall time.
set -euo pipefail
bin=$(realpath "$1"); out=$2; shift 2
seeds=("${@:-1 2 3}")
[ $# -eq 0 ] && seeds=(1 2 3)
here=$(cd "$(dirname "$0")/../.." && pwd)
mkdir -p "$out"
for seed in "${seeds[@]}"; do
  for name in bands bands-sobol; do
    dir="$out/$name-seed$seed"
    sed "s/^seed = 1$/seed = $seed/" "$here/studies/optimize/$name.toml" > "$out/$name-seed$seed.toml"
    start=$(date +%s.%N)
    flags=(--quiet)
    [ -f "$dir/optimize.toml" ] && [ ! -f "$dir/best.toml" ] && flags+=(--resume)
    "$bin" optimize "$out/$name-seed$seed.toml" --out "$dir" "${flags[@]}" > "$out/$name-seed$seed.log" 2>&1 || true
    end=$(date +%s.%N)
    echo "$name seed $seed: $(echo "$end - $start" | bc) s" >> "$out/times.txt"
  done
done
python3 - "$out" "${seeds[@]}" <<'PY'
import csv, sys, os
out, seeds = sys.argv[1], sys.argv[2:]
print("| seed | search | best band_width_min (rad/s) | found in generation | feasible designs | evaluations |")
print("|---|---|---|---|---|---|")
for s in seeds:
    for name, label in (("bands", "CMA-ES"), ("bands-sobol", "Sobol'")):
        p = os.path.join(out, f"{name}-seed{s}", "history.csv")
        if not os.path.exists(p):
            print(f"| {s} | {label} | (not run) | | | |"); continue
        rows = list(csv.DictReader(open(p)))
        feas = [r for r in rows if r["feasible"] == "true"]
        evals = sum(int(r["points"]) for r in rows)
        if feas:
            b = max(feas, key=lambda r: float(r["objective"]))
            print(f"| {s} | {label} | {float(b['objective']):.3f} | {b['generation']} | {len(feas)} of {len(rows)} | {evals} |")
        else:
            print(f"| {s} | {label} | none feasible | | 0 of {len(rows)} | {evals} |")
PY
