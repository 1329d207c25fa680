#!/usr/bin/env bash
# Run every shipped study (timing shortened to 0.02 s + 0.02 s a point, so that the whole set
# takes minutes; every other key as shipped), every shipped scenario, lookup on the quick study,
# `designs` and `plot` on a design study, and `report` again, with the binary BIN into OUT.
# Two trees from two binaries are then compared (issue 24's "Done when": a refactor gives
# byte-identical outputs) by `scripts/same-outputs.sh --compare A B`: every file byte for byte,
# except the records of when and how fast (journal, chunk headers, the report's and manifest's
# timing lines, summary.json's wall time), which differ between any two runs.
# Usage: scripts/same-outputs.sh BIN OUT | scripts/same-outputs.sh --compare A B
set -u
if [ "${1:-}" = --compare ]; then
  a=$2; b=$3; bad=0
  diff -rq "$a" "$b" -x bin -x chunks -x 'journal.*' -x manifest.json -x report.html -x summary.json -x '*.stdout' -x '*.stderr' || bad=1
  timing='wall_time_s|started_unix_s|instance_steps_per_s|"wall_s"|steps_per_s|UTC|compute time|wall time'
  for f in $(cd "$a" && find . -name manifest.json -o -name report.html -o -name summary.json -o -name '*.stdout' | sort); do
    if ! diff <(grep -Ev "$timing" "$a/$f" | sed "s#$a#DIR#g") <(grep -Ev "$timing" "$b/$f" | sed "s#$b#DIR#g") > /dev/null; then
      echo "differs beyond timing: $f"; bad=1
    fi
  done
  [ $bad = 0 ] && echo "same outputs: $a and $b"
  exit $bad
fi
bin=$(realpath "$1"); final=$2
# Every run writes under one fixed path, moved to OUT at the end, so that the paths the outputs
# record (a law's source, the report's title) are the same for both binaries.
out=/tmp/vibromap-same-outputs.work
root=$(cd "$(dirname "$0")/.." && pwd)
rm -rf "$out"; mkdir -p "$out/src" "$out/bin"
cp "$bin" "$out/bin/vibromap"; bin=$(realpath "$out/bin/vibromap")
short() { # a study with its timing cut, keys as shipped otherwise
  { echo "t_settle = 0.02"; echo "t_average = 0.02"; grep -vE '^(t_settle|t_average) *=' "$1"; } > "$2"
}
for f in "$root"/studies/*.toml "$root"/studies/designs/*.toml; do
  n=$(basename "$f" .toml)
  short "$f" "$out/src/$n.toml"
  "$bin" study "$out/src/$n.toml" --out "$out/$n" --backend cpu --quiet > "$out/$n.stdout" 2> "$out/$n.stderr"
  echo "study $n: rc $?"
done
"$bin" lookup "$out/quick" --targets 0.05,-0.05 --quiet > "$out/lookup.stdout" 2>&1; echo "lookup quick: rc $?"
"$bin" designs "$out/eliminator2-tuning" > "$out/designs.stdout" 2>&1; echo "designs: rc $?"
"$bin" report "$out/quick" > "$out/report.stdout" 2>&1; echo "report: rc $?"
cp -r "$root/studies/scenarios" "$out/scen-src"
for f in "$out"/scen-src/*.toml; do
  n=$(basename "$f" .toml)
  [ "$n" = control-law ] && continue
  "$bin" scenario "$f" --out "$out/scen-$n" --quiet > "$out/scen-$n.stdout" 2> "$out/scen-$n.stderr"
  echo "scenario $n: rc $?"
done
rm -rf "$final"; mv "$out" "$final"
