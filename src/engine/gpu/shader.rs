//! The kernel's WGSL as the device gets it: the generated constants (`abi::header`), the
//! precision prelude, the generated structs (`layout`) and state layout (`state`), and the
//! kernel's files ([`KERNEL_FILES`], `shaders/*.wgsl` in a fixed order), unrolled or not
//! (`unroll`, over the assembled source), and the compiled pipelines, cached per
//! precision, feed shape and [`KernelForm`].

use super::abi::{self, BatchCodes};
use super::layout;
use super::state;
use super::unroll::unroll;
use super::Precision;
use crate::engine::stats::N_BATCHES;
use std::collections::HashMap;

/// The kernel's files, one per physical piece (as the model's modules), in the order they are
/// concatenated: the private instance first, the entry point last.
pub const KERNEL_FILES: [(&str, &str); 10] = [
    (
        "instance.wgsl",
        include_str!("../../../shaders/instance.wgsl"),
    ),
    ("body.wgsl", include_str!("../../../shaders/body.wgsl")),
    (
        "eliminators.wgsl",
        include_str!("../../../shaders/eliminators.wgsl"),
    ),
    ("motor.wgsl", include_str!("../../../shaders/motor.wgsl")),
    (
        "vibration.wgsl",
        include_str!("../../../shaders/vibration.wgsl"),
    ),
    ("feed.wgsl", include_str!("../../../shaders/feed.wgsl")),
    (
        "column_solve.wgsl",
        include_str!("../../../shaders/column_solve.wgsl"),
    ),
    ("step.wgsl", include_str!("../../../shaders/step.wgsl")),
    ("stats.wgsl", include_str!("../../../shaders/stats.wgsl")),
    ("main.wgsl", include_str!("../../../shaders/main.wgsl")),
];
const PRELUDE_F32: &str = include_str!("../../../shaders/real_f32.wgsl");
const PRELUDE_F64: &str = include_str!("../../../shaders/real_f64.wgsl");

/// The full WGSL source of the kernel for one precision and feed shape: the constants
/// (`abi::header`, one Rust source each), the precision prelude (`alias real = …;` and the math
/// functions), the structs (`layout`), the state's layout and accessors (`state`) and the
/// kernel.
pub fn shader_source(precision: Precision, columns: u32, layers: u32) -> String {
    shader_source_with(precision, columns, layers, true)
}

/// Which kernel of a precision and feed shape: unrolled or loop form, with the averaging
/// statistics or without (the settle pipeline, dispatched only over settling steps), with the
/// averaging cells and the precision target (`cells`, `engine::averaging`: WITH_CELLS) or the
/// fixed flat window, and the codes its batch shares fixed in it (`abi::BatchCodes`;
/// [`BatchCodes::VARIES`] fixes none).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct KernelForm {
    pub unrolled: bool,
    pub averaging: bool,
    pub cells: bool,
    pub codes: BatchCodes,
}

/// Whether an adapter of this type gets the unrolled kernel unless told otherwise
/// (`GpuEngine::set_unrolled_kernel`, `bench --kernel`; issue 21 item 4). A software renderer
/// (llvmpipe/lavapipe, SwiftShader: `DeviceType::Cpu`) gets the loop form, which is what
/// lavapipe favours, measured: its per-invocation loop limit cuts the unrolled explicit step
/// loop between 1000 and 2000 steps per dispatch, and its first compile of the unrolled kernel
/// took 55 s against 18.5 s cold and 3.9 s warm for the loop form (f32 5 × 4). Every other
/// adapter gets the unrolled kernel, which is what the estimate favours: a GPU compiler keeps a
/// private array in registers only when every index into it is a constant (docs/GPU.md
/// "Registers by construction"); what it costs in instruction cache is for a card to say, and
/// no card has measured either form yet, so no vendor is told apart.
pub fn unrolled_by_default(device_type: wgpu::DeviceType) -> bool {
    device_type != wgpu::DeviceType::Cpu
}

/// [`shader_source`] with the counted loops unrolled (`engine::gpu::unroll`: what a hardware
/// adapter gets, so that the instance's arrays stay in registers) or left as loops (what a
/// software adapter gets: llvmpipe unrolls them itself, and its per-invocation loop limit cuts
/// the unrolled kernel's step loop at half the steps per dispatch, docs/GPU.md).
pub fn shader_source_with(
    precision: Precision,
    columns: u32,
    layers: u32,
    unrolled: bool,
) -> String {
    shader_source_form(
        precision,
        columns,
        layers,
        KernelForm {
            unrolled,
            averaging: true,
            cells: false,
            codes: BatchCodes::VARIES,
        },
    )
}

/// [`shader_source_with`] for any [`KernelForm`].
pub fn shader_source_form(
    precision: Precision,
    columns: u32,
    layers: u32,
    form: KernelForm,
) -> String {
    generate(
        precision,
        columns,
        layers,
        form,
        &kernel_wgsl(),
        "shader_source",
        "",
    )
}

/// The workgroup storage every adapter offers: WebGPU's guaranteed minimum and wgpu's default
/// `max_compute_workgroup_storage_size` (Vulkan's minimum `maxComputeSharedMemorySize` too).
pub const GUARANTEED_WORKGROUP_BYTES: u32 = 16384;

/// Whether the trial interface forces (2 · layers words per invocation, live from the first
/// column's solve to the commit, so across the column solves' peak) live in workgroup memory
/// laid out `[word][lane]` instead of private memory (issue 21 item 3): where a workgroup's
/// share, 2 · layers · WORKGROUP_SIZE reals, fits the storage every adapter has, so that the
/// choice depends on the precision and the shape only, never on the device. f32 5 × 4: 10 KiB;
/// f64 5 × 4 needs 20 KiB and keeps them private. Applied to the unrolled kernel only
/// (`generate`).
pub fn trial_forces_in_workgroup(precision: Precision, layers_total: u32) -> bool {
    let real_bytes = match precision {
        Precision::F32 => 4,
        Precision::F64 => 8,
    };
    2 * layers_total * abi::WORKGROUP_SIZE * real_bytes <= GUARANTEED_WORKGROUP_BYTES
}

/// The trial forces' storage and `set_lane`. The kernel indexes them `trial_normal[i][lane]`
/// in both forms: in workgroup memory word i of every lane is contiguous ([word][lane], so the
/// lanes of a warp touch consecutive banks), `lane` is the invocation's index in its workgroup
/// (the grid is 1-D within a workgroup of WORKGROUP_SIZE × 1 × 1); in private memory the inner
/// array has one element and `lane` is the constant 0, so every index stays a constant.
fn trial_storage_wgsl(in_workgroup: bool) -> String {
    if in_workgroup {
        "var<workgroup> trial_normal: array<array<real, WORKGROUP_SIZE>, LAYERS_TOTAL>;
         var<workgroup> trial_tangential: array<array<real, WORKGROUP_SIZE>, LAYERS_TOTAL>;
         var<private> lane: u32;
         fn set_lane(gid: vec3<u32>) {
    lane = gid.x % WORKGROUP_SIZE;
}
"
        .to_string()
    } else {
        "var<private> trial_normal: array<array<real, 1>, LAYERS_TOTAL>;
         var<private> trial_tangential: array<array<real, 1>, LAYERS_TOTAL>;
         const lane: u32 = 0u;
         fn set_lane(gid: vec3<u32>) {}
"
        .to_string()
    }
}

/// Where stats_push keeps the averaging sums (shaders/stats.wgsl): in the `stats` binding
/// (`private` false, the unrolled kernel: no registers for them on a card) or in a private copy
/// of the instance's GpuStats, loaded once per dispatch and stored at its end (the loop form:
/// on llvmpipe every access to the binding is a per-lane gather or scatter, 35 % of an
/// averaging step, and private memory is memory there anyway). Returns the declarations and
/// load_sums / store_sums; `private_sums_pointer` rewrites the pointer line of stats_push and
/// of cells_push, the two functions that touch the sums.
fn sums_storage_wgsl(private: bool) -> &'static str {
    if private {
        "var<private> private_sums: GpuStats;
fn load_sums(idx: u32) {
    private_sums = stats[idx];
}
fn store_sums(idx: u32) {
    stats[idx] = private_sums;
}
"
    } else {
        "fn load_sums(idx: u32) {}
fn store_sums(idx: u32) {}
"
    }
}

/// The pointer to the sums, as shaders/stats.wgsl spells it in stats_push and cells_push.
const SUMS_POINTER_LINE: &str = "let sums = &stats[idx];";

/// Functions of shaders/stats.wgsl that spell [`SUMS_POINTER_LINE`], once each.
const SUMS_POINTER_USES: usize = 2;

/// `src` with the sums of stats_push and cells_push in the private copy (`sums_storage_wgsl`).
fn private_sums_pointer(src: &str) -> String {
    assert_eq!(
        src.matches(SUMS_POINTER_LINE).count(),
        SUMS_POINTER_USES,
        "shaders/stats.wgsl spells the sums' pointer once in stats_push and once in cells_push, as {SUMS_POINTER_LINE:?}"
    );
    src.replace(SUMS_POINTER_LINE, "let sums = &private_sums;")
}

/// `body` (the kernel, or the kernel and more entry points over its functions: the probes)
/// behind the header, `extra_header` and the prelude; `by` names the generating function.
pub(super) fn generate(
    precision: Precision,
    columns: u32,
    layers: u32,
    form: KernelForm,
    body: &str,
    by: &str,
    extra_header: &str,
) -> String {
    let prelude = match precision {
        Precision::F32 => PRELUDE_F32,
        Precision::F64 => PRELUDE_F64,
    };
    let bounds = HashMap::from([
        ("N_LAYERS", layers),
        ("N_COLUMNS", columns),
        ("LAYERS_TOTAL", columns * layers),
        ("N_BATCHES", N_BATCHES as u32),
    ]);
    let structs = match precision {
        Precision::F32 => layout::single::wgsl(),
        Precision::F64 => layout::double::wgsl(),
    };
    let src = format!(
        "// Generated by vibromap::engine::gpu::{by}({}, {columns}, {layers}).\n{}{extra_header}\n{prelude}\n{structs}\n{}\n{}\n{}\n{body}",
        precision.name(),
        abi::header(columns, layers, form.averaging, form.cells, form.codes),
        state::wgsl((columns * layers) as usize),
        // The unrolled kernel only: there the private arrays are registers on a card, and the
        // move lowers the peak; the loop form (software renderers) indexes them at run time, so
        // they are memory anyway, and on lavapipe workgroup memory cost 1.2-1.5x the time
        // (BENCHMARKS.md "Round 4").
        trial_storage_wgsl(form.unrolled && trial_forces_in_workgroup(precision, columns * layers)),
        sums_storage_wgsl(!form.unrolled),
    );
    // The constants and the prelude hold no loop: the pass unrolls the generated accessors and
    // the kernel.
    if form.unrolled {
        unroll(&src, &bounds)
    } else {
        private_sums_pointer(&src)
    }
}

/// The kernel's files concatenated in [`KERNEL_FILES`] order, each behind a line naming it.
pub fn kernel_wgsl() -> String {
    let mut s = String::new();
    for (name, text) in KERNEL_FILES {
        s.push_str(&format!("// ---- shaders/{name}\n{text}\n"));
    }
    s
}

/// The kernel's source with `extra` appended (the probe entry points of `probe.rs`).
pub(super) fn with_kernel(extra: &str) -> String {
    format!("{}\n{extra}", kernel_wgsl())
}

#[cfg(test)]
mod tests {
    use super::*;

    const PROBE: &str = include_str!("../../../shaders/probe.wgsl");

    #[test]
    fn software_renderers_get_the_loop_form_and_every_other_adapter_the_unrolled_kernel() {
        use wgpu::DeviceType::*;
        assert!(!unrolled_by_default(Cpu));
        for t in [DiscreteGpu, IntegratedGpu, VirtualGpu, Other] {
            assert!(unrolled_by_default(t), "{t:?}");
        }
    }

    #[test]
    fn the_header_declares_every_constant_once_and_the_kernel_defines_none_of_them() {
        let h = abi::header(5, 4, true, true, BatchCodes::VARIES);
        for line in h.lines() {
            let name = line
                .strip_prefix("const ")
                .and_then(|l| l.split([':', ' ']).next())
                .expect("a const declaration");
            assert_eq!(
                h.matches(&format!("const {name}:")).count()
                    + h.matches(&format!("const {name} =")).count(),
                1,
                "{name} declared once"
            );
            // The kernel (which the header is prepended to) must not define it again.
            for (file, text) in KERNEL_FILES.into_iter().chain([("probe.wgsl", PROBE)]) {
                assert!(
                    !text.contains(&format!("const {name}:"))
                        && !text.contains(&format!("const {name} =")),
                    "shaders/{file} defines {name} itself; it has one Rust source in abi.rs"
                );
            }
        }
        assert!(h.contains("const WITH_AVERAGING: bool = true;"));
        assert!(h.contains("const WITH_CELLS: bool = true;"));
        assert!(abi::header(5, 4, false, true, BatchCodes::VARIES)
            .contains("const WITH_CELLS: bool = false;"));
        assert!(h.contains("const LAYERS_TOTAL: u32 = 20u;"));
    }

    #[test]
    fn the_structs_and_the_state_layout_are_generated_not_written() {
        for (file, text) in KERNEL_FILES.into_iter().chain([("probe.wgsl", PROBE)]) {
            for name in ["GpuParams", "GpuRun", "GpuStats"] {
                assert!(
                    !text.contains(&format!("struct {name}")),
                    "shaders/{file} declares {name}; layout.rs generates it"
                );
            }
            assert!(
                !text.contains("const STATE_"),
                "shaders/{file} spells a state offset; state.rs generates them"
            );
            for f in [
                "fn load_state(",
                "fn store_state(",
                "fn load_state_row(",
                "fn put_state(",
            ] {
                assert!(
                    !text.contains(f),
                    "{file} writes {f}; state.rs generates it"
                );
            }
        }
        let s = shader_source(Precision::F32, 5, 4);
        assert!(s.contains("const STATE_LEN: u32 = 75u;"));
        assert!(s.contains("struct GpuStats {\n    batch_sum: array<real, 16>,"));
    }

    #[test]
    fn the_unrolled_kernel_keeps_the_trial_forces_in_workgroup_memory_where_they_fit_every_adapter()
    {
        // 2 · 20 · 64 · 4 B = 10 KiB for f32 5 × 4; f64 needs 20 KiB, over the guaranteed 16.
        assert!(trial_forces_in_workgroup(Precision::F32, 20));
        assert!(trial_forces_in_workgroup(Precision::F32, 32));
        assert!(!trial_forces_in_workgroup(Precision::F32, 33));
        assert!(!trial_forces_in_workgroup(Precision::F64, 20));
        assert!(trial_forces_in_workgroup(Precision::F64, 16));
        let f32_src = shader_source(Precision::F32, 5, 4);
        assert!(f32_src.contains(
            "var<workgroup> trial_normal: array<array<real, WORKGROUP_SIZE>, LAYERS_TOTAL>;"
        ));
        let f64_src = shader_source(Precision::F64, 5, 4);
        assert!(f64_src.contains("var<private> trial_normal: array<array<real, 1>, LAYERS_TOTAL>;"));
        assert!(f64_src.contains("const lane: u32 = 0u;"));
        let rolled = shader_source_with(Precision::F32, 5, 4, false);
        assert!(rolled.contains("var<private> trial_normal: array<array<real, 1>, LAYERS_TOTAL>;"));
    }

    #[test]
    fn shader_source_has_the_shape_and_the_precision() {
        let s = shader_source(Precision::F64, 5, 4);
        assert!(s.contains("const N_COLUMNS: u32 = 5u;"));
        assert!(s.contains("alias real = f64;"));
        assert!(shader_source(Precision::F32, 3, 2).contains("alias real = f32;"));
    }
}
