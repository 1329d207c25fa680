#!/usr/bin/env bash
# The issue-19 kill check at full size: run a scale study, SIGKILL it after KILL_AFTER seconds,
# resume it, and compare results.csv, points.csv and designs.csv with an uninterrupted run's.
# Usage: benches/scale/kill-check.sh BINARY STUDY REFERENCE_DIR WORKDIR [KILL_AFTER]
set -euo pipefail
bin=$(realpath "$1"); study=$2; ref=$3; work=$4; after=${5:-100}
rm -rf "$work"; mkdir -p "$work"
"$bin" study "$study" --out "$work/k" --quiet 2>"$work/first.log" &
pid=$!
sleep "$after"
kill -9 "$pid"; wait "$pid" 2>/dev/null || true
done_before=$(python3 -c "import json,sys; print(sum(json.loads(l)['count'] for l in open('$work/k/journal.log') if l.endswith('\n')))")
echo "killed after ${after} s with ${done_before} instances in journal.log ($(wc -l <"$work/k/journal.log") chunks)"
/usr/bin/time -f '%e s resume' "$bin" study "$study" --out "$work/k" --resume --quiet 2>&1 | grep -v '^$' | tail -3
for f in results.csv points.csv designs.csv designs_by_mass.csv; do
    if cmp -s "$ref/$f" "$work/k/$f"; then echo "same $f"; else echo "DIFFERS $f"; exit 1; fi
done
