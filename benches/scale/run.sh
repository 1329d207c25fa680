#!/usr/bin/env bash
# The issue-19 scale benchmark: run each microscopic study of make.sh with the given binary and
# print one JSON line per size: wall time, compute time (the manifest's summed chunk time),
# bookkeeping fraction, peak RSS, files and bytes in the directory, report size, chunk count.
# Usage: benches/scale/run.sh BINARY WORKDIR [SIZES...]   (sizes: 1e4 1e5 1e6 1e7; default 1e4 1e5 1e6)
# SCALE_ARGS adds options to every `study` run, e.g. SCALE_ARGS="--backend gpu --precision f32".
set -euo pipefail
bin=$(realpath "${1:?usage: run.sh BINARY WORKDIR [SIZES...]}")
work=${2:?usage: run.sh BINARY WORKDIR [SIZES...]}
shift 2
sizes=("$@")
[ ${#sizes[@]} -gt 0 ] || sizes=(1e4 1e5 1e6)
here=$(dirname "$0")
"$here/make.sh" "$work/studies"
for n in "${sizes[@]}"; do
    out="$work/out-$n"
    rm -rf "$out"
    /usr/bin/time -f '%e %M' -o "$work/time-$n" "$bin" study "$work/studies/scale-$n.toml" --out "$out" --quiet ${SCALE_ARGS:-} 2>"$work/stderr-$n" || { cat "$work/stderr-$n"; exit 1; }
    read -r wall rss_kb <"$work/time-$n"
    python3 - "$out" "$n" "$wall" "$rss_kb" <<'PY'
import json, os, sys
out, n, wall, rss = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4])
m = json.load(open(os.path.join(out, "manifest.json")))
files = sum(len(f) for _, _, f in os.walk(out))
size = sum(os.path.getsize(os.path.join(d, x)) for d, _, fs in os.walk(out) for x in fs)
chunks = len(os.listdir(os.path.join(out, "chunks")))
compute = m["wall_time_s"]
print(json.dumps({
    "instances": m["instances"], "wall_s": wall, "compute_s": round(compute, 2),
    "bookkeeping_fraction": round((wall - compute) / wall, 3), "wall_over_compute": round(wall / compute, 3),
    "peak_rss_mb": round(rss / 1024, 1), "files": files, "chunks": chunks,
    "directory_mb": round(size / 1e6, 1), "results_csv_mb": round(os.path.getsize(os.path.join(out, "results.csv")) / 1e6, 1),
    "report_mb": round(os.path.getsize(os.path.join(out, "report.html")) / 1e6, 2),
}))
PY
done
