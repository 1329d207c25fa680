#!/usr/bin/env bash
# Device check (issues 9 and 21): what a one-GPU machine without network and possibly without a
# Vulkan loader should measure, from binaries built beforehand, every result written under $OUT
# as it is made, in at most about 6 minutes.
#
#   scripts/device-check.sh build [DIR]    # here, with cargo and apt: the stripped release
#                                          # binary, the integration-test binary (its GPU
#                                          # modules) and the Vulkan loader's .debs into DIR
#                                          # (default target/device-check; target/ is ignored)
#   OUT=/some/dir scripts/device-check.sh  # on the device machine, from the repository root
#   scripts/device-check.sh --dry-run      # the same steps, bounded, on whatever adapter is
#                                          # here (lavapipe in CI); OUT defaults to
#                                          # target/device-check-dry
#
# Steps (each bounded by `timeout`, each recorded in $OUT/summary.jsonl as it ends; once the
# BUDGET is spent the remaining steps are skipped and say so):
#   loader    no libvulkan.so.1 known to ldconfig: the carried .debs are unpacked into / with
#             dpkg -x and ldconfig runs; no Vulkan ICD: VK_DRIVER_FILES points at NVIDIA's
#             (what was done: $OUT/loader.txt)
#   adapter   the adapter and driver the engine opens (a software renderer stops the check unless
#             ALLOW_SOFTWARE=1): $OUT/adapter.jsonl
#   compile   the first use of the pipelines with an empty driver shader cache (cold), then again
#             with the cache it filled (warm), f32 and f64: $OUT/compile.jsonl (phase "compile",
#             field wall_s)
#   tests     the GPU modules of the integration tests (gpu, gpu_prescribed, gpu_probe) with
#             VIBROMAP_REQUIRE_GPU=1 VIBROMAP_REQUIRE_GPU_F64=1: $OUT/tests-*.log
#   bench     `vibromap bench --backend gpu` over BATCHES (about one and two waves of an H100 at
#             8 warps per SM, up to 10^6), f32 and f64, unrolled and rolled kernel, the default
#             form without batch constants (f32, kernel "... generic"), then the CPU of this box
#             at the same phase: $OUT/bench.jsonl (JSON Lines, flushed)
#   study     real protocol end to end (steady-state detection on): the fig9 study on the GPU
#             and on this box's CPU cores, and a 10^5-instance study on the GPU:
#             $OUT/study-*/ and their wall times in summary.jsonl
#   check     `vibromap check` of SAMPLE instances of the quick study at f64 and f32:
#             $OUT/check-f64.json, $OUT/check-f32.json
# Knobs (environment): OUT, BIN_DIR (target/device-check), BATCHES
# (4096,16384,34000,68000,131072,262144,1000000), SECONDS_PER (bench seconds per measurement,
# 0.3), SCHEMES ("implicit"), KERNELS ("unrolled rolled"), FIG9_STUDY (studies/paper-fig9.toml),
# BIG_INSTANCES (100000), CHECK_STUDY (the embedded quick study), SAMPLE (8), TEST_FILTER (a
# libtest filter for the GPU tests), ALLOW_SOFTWARE (1: accept lavapipe), ADAPTER (substring of
# the adapter name), STEP_TIMEOUT (s per step, 120), BUDGET (s for the whole check, 340).
# Exit status: 0 when every step that ran passed, else 1. Times on a card are unmeasured: no
# device has been lent yet (docs/GPU.md).
set -uo pipefail
cd "$(dirname "$0")/.."

if [ "${1:-}" = build ]; then
    set -e
    dir=${2:-target/device-check}
    mkdir -p "$dir/debs"
    cargo build --release --bin vibromap
    install -m 755 target/release/vibromap "$dir/vibromap"
    strip "$dir/vibromap"
    # The integration-test binary, whose GPU modules the check runs (tests/it/main.rs).
    exe=$(cargo test --release --no-run --test it --message-format=json 2>/dev/null |
        python3 -c 'import json,sys
for l in sys.stdin:
    m = json.loads(l)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["kind"] == ["test"]:
        print(m["executable"])')
    rm -f "$dir"/tests-* # test binaries of an earlier layout (tests-gpu, tests-gpu_probe…)
    install -m 755 "$exe" "$dir/tests-it"
    strip "$dir/tests-it"
    # The Vulkan loader and its GL siblings, for a card whose image has the NVIDIA driver but no
    # loader (the device README's recipe). Best effort: without apt here the check still runs
    # where a loader exists.
    (cd "$dir/debs" && apt-get download libvulkan1 libegl1 libglvnd0 libopengl0 libgl1 libglx0 \
        libgles2 >/dev/null 2>&1) || echo "device-check build: no loader .debs (apt-get download failed)" >&2
    du -ch "$dir"/* | tail -n 1
    echo "carry: $dir (and run from the repository root)"
    exit 0
fi

dry=0
if [ "${1:-}" = --dry-run ]; then
    dry=1
    : "${OUT:=target/device-check-dry}"
    : "${ALLOW_SOFTWARE:=1}"
    : "${BATCHES:=1,16}"
    : "${SECONDS_PER:=0.05}"
    # llvmpipe compiles the unrolled kernel in about a minute per process; the GPU tests run
    # it (tests-gpu's gpu::the_unrolled_kernel_equals_the_cpu_reference_to_round_off).
    : "${KERNELS:=rolled}"
    : "${FIG9_STUDY:=scripts/device-check-tiny.toml}"
    : "${BIG_INSTANCES:=16}"
    : "${CHECK_STUDY:=scripts/device-check-tiny.toml}"
    : "${SAMPLE:=4}"
    : "${TEST_FILTER:=the_adapter}"
    : "${BUDGET:=900}"
fi
: "${OUT:?set OUT to the directory the results go to (or use --dry-run)}"
bin_dir=${BIN_DIR:-target/device-check}
vm=$bin_dir/vibromap
batches=${BATCHES:-4096,16384,34000,68000,131072,262144,1000000}
seconds=${SECONDS_PER:-0.3}
schemes=${SCHEMES:-implicit}
kernels=${KERNELS:-unrolled rolled}
fig9=${FIG9_STUDY:-studies/paper-fig9.toml}
big=${BIG_INSTANCES:-100000}
sample=${SAMPLE:-8}
step_timeout=${STEP_TIMEOUT:-120}
budget=${BUDGET:-340}
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp}
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
if [ ! -x "$vm" ]; then
    echo "device-check: $vm is missing; build it first with: scripts/device-check.sh build" >&2
    exit 2
fi
gpu_args=()
[ -n "${ADAPTER:-}" ] && gpu_args+=(--adapter "$ADAPTER")
soft_args=()
[ "${ALLOW_SOFTWARE:-0}" = 1 ] && soft_args+=(--allow-software)
check_args=()
[ -n "${CHECK_STUDY:-}" ] && check_args+=("$CHECK_STUDY")
failed=0
started_all=$(date +%s)

log() { echo "$(date +%H:%M:%S) $*" | tee -a "$OUT/device-check.log" >&2; }
# step NAME CMD...: run CMD under the step timeout, stdout to $OUT/NAME.out unless CMD redirects
# itself, stderr to $OUT/NAME.err; one summary line per step. Skipped once the budget is spent.
step() {
    local name=$1
    shift
    local left=$((budget - ($(date +%s) - started_all)))
    if [ "$left" -le 5 ]; then
        printf '{"step":"%s","rc":null,"seconds":0,"skipped":"budget of %s s spent"}\n' "$name" "$budget" >>"$OUT/summary.jsonl"
        log "step $name skipped: the budget of $budget s is spent"
        return 0
    fi
    local limit=$step_timeout
    [ "$left" -lt "$limit" ] && limit=$left
    log "step $name (≤ ${limit} s): $*"
    local t0 rc
    t0=$(date +%s.%N)
    timeout --kill-after=5 "$limit" "$@" >"$OUT/$name.out" 2>"$OUT/$name.err"
    rc=$?
    local secs
    secs=$(python3 -c "print(round($(date +%s.%N) - $t0, 2))")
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

# Files the steps append to start empty: a rerun into the same OUT measures afresh.
for f in summary.jsonl bench.jsonl bench-cpu.jsonl compile.jsonl; do : >"$OUT/$f"; done
log "device check$([ $dry = 1 ] && echo ' (dry run)'): $(uname -n), $(nproc) CPUs, binaries in $bin_dir, batches $batches, budget $budget s"
nvidia-smi -L >"$OUT/nvidia-smi.txt" 2>&1 || true

# 0. A Vulkan loader and the NVIDIA ICD, if the image lacks them.
{
    if ldconfig -p 2>/dev/null | grep -q 'libvulkan\.so\.1'; then
        echo "loader: present ($(ldconfig -p | grep -m1 'libvulkan\.so\.1'))"
    elif ls "$bin_dir"/debs/*.deb >/dev/null 2>&1; then
        for f in "$bin_dir"/debs/*.deb; do dpkg -x "$f" / && echo "unpacked $f"; done
        ldconfig && echo "ldconfig ran"
        ldconfig -p | grep 'libvulkan\.so\.1' || echo "loader still missing"
    else
        echo "loader: missing and no .debs in $bin_dir/debs (scripts/device-check.sh build brings them)"
    fi
    icds=$(ls /usr/share/vulkan/icd.d/ /etc/vulkan/icd.d/ 2>/dev/null | tr '\n' ' ')
    echo "ICDs: ${icds:-none}"
    if [ -z "${VK_DRIVER_FILES:-}" ] && ! echo "$icds" | grep -qi nvidia &&
        [ -f /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json ]; then
        echo "VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json"
    fi
} >"$OUT/loader.txt" 2>&1
if grep -q '^VK_DRIVER_FILES=' "$OUT/loader.txt"; then
    export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
    export __EGL_VENDOR_LIBRARY_FILENAMES=/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json
fi
log "$(tr '\n' ';' <"$OUT/loader.txt")"

# 1. The adapter: one tiny measurement names it; a software renderer stops the check here.
if ! step adapter "$vm" bench --backend gpu --seconds 0.05 --batches 1 --scheme explicit \
    --phase average --precision f32 --json "${gpu_args[@]}" "${soft_args[@]}"; then
    log "no usable GPU adapter (see $OUT/adapter.err); stopping"
    exit 1
fi
grep -v '"phase":"compile"' "$OUT/adapter.out" >"$OUT/adapter.jsonl"
log "adapter: $(head -n 1 "$OUT/adapter.jsonl")"
precisions="f32"
"$vm" bench --backend gpu --seconds 0.01 --batches 1 \
    --scheme explicit --phase settle --precision f64 --json "${gpu_args[@]}" "${soft_args[@]}" \
    >/dev/null 2>&1 && precisions="f32 f64"

# 2. Pipeline compile, cold (empty driver cache) then warm (the cache the first run filled).
cache=$OUT/shader-cache
rm -rf "$cache" && mkdir -p "$cache"
for temp in cold warm; do
    for p in $precisions; do
        __GL_SHADER_DISK_CACHE_PATH=$cache __GL_SHADER_DISK_CACHE_SKIP_CLEANUP=1 MESA_SHADER_CACHE_DIR=$cache \
            step "compile-$temp-$p" bash -c 'set -o pipefail; "$@" | grep "\"phase\":\"compile\"" | sed "s/\"phase\":\"compile\"/\"phase\":\"compile\",\"cache\":\"'$temp'\"/" >>"$0"' \
            "$OUT/compile.jsonl" "$vm" bench --backend gpu --seconds 0.01 --batches 1 --scheme implicit \
            --phase average --precision "$p" --json "${gpu_args[@]}" "${soft_args[@]}"
    done
done

# 3. The GPU tests, f64 required: the GPU modules of the integration-test binary, one step each.
for module in gpu gpu_prescribed gpu_probe; do
    [ -x "$bin_dir/tests-it" ] || break
    name=tests-$module
    VIBROMAP_REQUIRE_GPU=1 VIBROMAP_REQUIRE_GPU_F64=1 step "$name" "$bin_dir/tests-it" --test-threads 2 "$module::${TEST_FILTER:-}"
    cat "$OUT/$name.out" "$OUT/$name.err" >"$OUT/$name.log"
done

# 4. Throughput over the batch ladder: f32 and f64, unrolled and rolled; the CPU beside it.
for scheme in $schemes; do
    for kernel in $kernels; do
        for p in $precisions; do
            phases="settle average"
            # The rolled kernel is the alternative; its averaging phase alone says enough.
            [ "$kernel" = rolled ] && phases=average
            for phase in $phases; do
                step "bench-$scheme-$kernel-$p-$phase" sh -c '"$@" >>"$0"' "$OUT/bench.jsonl" \
                    "$vm" bench --backend gpu --scheme "$scheme" --phase "$phase" --precision "$p" \
                    --kernel "$kernel" --seconds "$seconds" --batches "$batches" --json \
                    "${gpu_args[@]}" "${soft_args[@]}"
            done
        done
    done
    # What the batch constants are worth here: the adapter's default form, f32, every code read
    # per instance (kernel "… generic" in bench.jsonl), against its line above.
    step "bench-$scheme-generic-f32-average" sh -c '"$@" >>"$0"' "$OUT/bench.jsonl" \
        "$vm" bench --backend gpu --scheme "$scheme" --phase average --precision f32 \
        --batch-constants off --seconds "$seconds" --batches "$batches" --json \
        "${gpu_args[@]}" "${soft_args[@]}"
    step "bench-$scheme-cpu" sh -c '"$@" >>"$0"' "$OUT/bench-cpu.jsonl" \
        "$vm" bench --backend cpu --scheme "$scheme" --phase average --seconds "$seconds" --json
done

# 5. The real protocol end to end (steady-state detection on): fig9 on the GPU and on this box's
# CPU cores, then a study of about BIG_INSTANCES instances on the GPU.
study_soft=()
if [ ${#soft_args[@]} -gt 0 ] && "$vm" study --help 2>/dev/null | grep -q -- --allow-software; then
    study_soft=(--allow-software)
fi
step study-fig9-gpu "$vm" study "$fig9" --out "$OUT/study-fig9-gpu" --backend gpu --force --quiet \
    "${study_soft[@]}"
step study-fig9-cpu "$vm" study "$fig9" --out "$OUT/study-fig9-cpu" --backend cpu --force --quiet
python3 - "$big" >"$OUT/study-big.toml" <<'PY'
import math, sys
n = int(sys.argv[1])
# omega x feed mass x 2 replicas = n, the fig9 bands' range.
masses = 10 if n >= 1000 else 2
omegas = max(1, math.ceil(n / (2 * masses)))
print('name = "device-check-big"')
print("replicas = 2")
print("[axes]")
print(f"omega = {{ from = 128.0, to = 141.0, steps = {omegas} }}")
print(f"feed_mass = {{ from = 10.0, to = 50.0, steps = {masses} }}")
PY
step study-big-gpu "$vm" study "$OUT/study-big.toml" --out "$OUT/study-big-gpu" --backend gpu \
    --force --quiet "${study_soft[@]}"

# 6. CPU against GPU on a sample, both precisions.
for p in $precisions; do
    step "check-$p" sh -c '"$@" >"$0"' "$OUT/check-$p.json" \
        "$vm" check "${check_args[@]}" --sample "$sample" --precision "$p" --json "${gpu_args[@]}"
done

log "device check done in $(($(date +%s) - started_all)) s; summary in $OUT/summary.jsonl"
exit "$failed"
