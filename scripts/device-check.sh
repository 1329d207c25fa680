#!/usr/bin/env bash
# Device check (issue 9 item 6): everything a one-GPU machine without network should measure,
# from binaries built beforehand, with every result written under $OUT as it is made.
#
#   scripts/device-check.sh build [DIR]   # here, with cargo: stripped release binary and the
#                                         # GPU test binaries into DIR (default target/device-check)
#   OUT=/some/dir scripts/device-check.sh # on the device machine, from the repository root
#
# Steps (each bounded by `timeout`, each recorded in $OUT/summary.jsonl as it ends):
#   adapter  which adapter the engine opens (refused if it is a software renderer, unless
#            ALLOW_SOFTWARE=1): $OUT/adapter.jsonl
#   tests    the GPU test binaries with VIBROMAP_REQUIRE_GPU=1 VIBROMAP_REQUIRE_GPU_F64=1:
#            $OUT/tests-*.log
#   bench    `vibromap bench --backend gpu --all-batches` up to MAX_BATCH (default 65536), both
#            precisions, both schemes, settle and average steps apart: $OUT/bench.jsonl (JSON
#            Lines, one per measurement, flushed)
#   study    the quick study (or STUDY) on the GPU: $OUT/study/ (results.csv, manifest.json, …)
#   check    `vibromap check` of SAMPLE instances of the quick study (or STUDY) at f64 and f32:
#            $OUT/check-f64.json, $OUT/check-f32.json
# Knobs (environment): OUT (required), BIN_DIR (default target/device-check), MAX_BATCH (65536),
# SECONDS_PER (bench seconds per measurement, 0.5), SCHEMES ("implicit explicit"), STUDY (default:
# the embedded quick study), SAMPLE (8), TEST_FILTER (a libtest filter for the GPU tests; empty:
# all), ALLOW_SOFTWARE (1: accept lavapipe, for CI), ADAPTER (substring of the adapter name),
# STEP_TIMEOUT (s per step, 240). Exit status: 0 when every step passed, else 1.
# On an H100 the defaults take about 3-4 minutes (unmeasured until a device is lent; the bench is
# bounded by its batch ladder: 2 precisions x 2 schemes x 2 phases x 9 batches x ~2 x 0.5 s).
set -uo pipefail
cd "$(dirname "$0")/.."

if [ "${1:-}" = build ]; then
    set -e
    dir=${2:-target/device-check}
    mkdir -p "$dir"
    cargo build --release --bin vibromap
    install -m 755 target/release/vibromap "$dir/vibromap"
    strip "$dir/vibromap"
    for t in gpu gpu_prescribed; do
        exe=$(cargo test --release --no-run --test "$t" --message-format=json 2>/dev/null |
            python3 -c 'import json,sys
for l in sys.stdin:
    m = json.loads(l)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["kind"] == ["test"]:
        print(m["executable"])')
        install -m 755 "$exe" "$dir/tests-$t"
        strip "$dir/tests-$t"
    done
    du -ch "$dir"/* | tail -n 1
    exit 0
fi

: "${OUT:?set OUT to the directory the results go to}"
bin_dir=${BIN_DIR:-target/device-check}
vm=$bin_dir/vibromap
max_batch=${MAX_BATCH:-65536}
seconds=${SECONDS_PER:-0.5}
schemes=${SCHEMES:-implicit explicit}
sample=${SAMPLE:-8}
step_timeout=${STEP_TIMEOUT:-240}
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp}
mkdir -p "$OUT"
if [ ! -x "$vm" ]; then
    echo "device-check: $vm is missing; build it first with: scripts/device-check.sh build" >&2
    exit 2
fi
gpu_args=()
[ -n "${ADAPTER:-}" ] && gpu_args+=(--adapter "$ADAPTER")
soft_args=()
[ "${ALLOW_SOFTWARE:-0}" = 1 ] && soft_args+=(--allow-software)
study_args=()
[ -n "${STUDY:-}" ] && study_args+=("$STUDY")
failed=0
started_all=$(date +%s)

log() { echo "$(date +%H:%M:%S) $*" | tee -a "$OUT/device-check.log" >&2; }
# step NAME CMD...: run CMD under the step timeout, stdout to $OUT/NAME.out unless CMD redirects
# itself, stderr to $OUT/NAME.err; one summary line per step.
step() {
    local name=$1
    shift
    log "step $name: $*"
    local t0 rc
    t0=$(date +%s.%N)
    timeout --kill-after=10 "$step_timeout" "$@" >"$OUT/$name.out" 2>"$OUT/$name.err"
    rc=$?
    local secs
    secs=$(python3 -c "import sys; print(round($(date +%s.%N) - $t0, 2))")
    printf '{"step":"%s","rc":%d,"seconds":%s}\n' "$name" "$rc" "$secs" >>"$OUT/summary.jsonl"
    if [ "$rc" -ne 0 ]; then
        failed=1
        log "step $name FAILED (rc $rc); last lines of $OUT/$name.err:"
        tail -n 5 "$OUT/$name.err" >&2
    else
        log "step $name ok (${secs} s)"
    fi
    return "$rc"
}

: >"$OUT/summary.jsonl"
log "device check: $(uname -n), binaries in $bin_dir, MAX_BATCH=$max_batch"
nvidia-smi -L >"$OUT/nvidia-smi.txt" 2>&1 || true

# 1. The adapter: one tiny measurement names it; a software renderer stops the check here.
if ! step adapter "$vm" bench --backend gpu --seconds 0.05 --max-batch 1 --scheme explicit \
    --phase average --precision f32 --json "${gpu_args[@]}" "${soft_args[@]}"; then
    log "no usable GPU adapter (see $OUT/adapter.err); stopping"
    exit 1
fi
cp "$OUT/adapter.out" "$OUT/adapter.jsonl"
log "adapter: $(head -n 1 "$OUT/adapter.jsonl")"

# 2. The GPU tests, f64 required.
for t in "$bin_dir"/tests-*; do
    [ -x "$t" ] || continue
    name=$(basename "$t")
    # shellcheck disable=SC2086
    VIBROMAP_REQUIRE_GPU=1 VIBROMAP_REQUIRE_GPU_F64=1 step "$name" "$t" --test-threads 1 ${TEST_FILTER:-}
    cat "$OUT/$name.out" "$OUT/$name.err" >"$OUT/$name.log"
done

# 3. Throughput over batch sizes, written line by line into bench.jsonl.
for scheme in $schemes; do
    step "bench-$scheme" sh -c '"$@" >>"$0"' "$OUT/bench.jsonl" \
        "$vm" bench --backend gpu --scheme "$scheme" --seconds "$seconds" --max-batch "$max_batch" \
        --all-batches --json "${gpu_args[@]}" "${soft_args[@]}"
done

# 4. A study on the GPU (f32, the study's default precision). `study --allow-software` is passed
# where this vibromap has it (backend = "gpu" refusing a software adapter, issue 9 item 5).
study_soft=()
if [ ${#soft_args[@]} -gt 0 ] && "$vm" study --help 2>/dev/null | grep -q -- --allow-software; then
    study_soft=(--allow-software)
fi
step study "$vm" study "${study_args[@]}" --out "$OUT/study" --backend gpu --force --quiet \
    "${study_soft[@]}"

# 5. CPU against GPU on a sample, both precisions.
for p in f64 f32; do
    step "check-$p" sh -c '"$@" >"$0"' "$OUT/check-$p.json" \
        "$vm" check "${study_args[@]}" --sample "$sample" --precision "$p" --json "${gpu_args[@]}"
done

log "device check done in $(($(date +%s) - started_all)) s; summary in $OUT/summary.jsonl"
exit "$failed"
