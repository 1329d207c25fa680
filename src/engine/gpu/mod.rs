//! The GPU engine: runs many instances of the conveyor through the measuring protocol at once,
//! one instance per shader invocation (`shaders/*.wgsl`, one file per physical piece), with wgpu on
//! Vulkan.
//!
//! The kernel mirrors the CPU reference step for step (same model, scheme, initial state,
//! divergence test and statistics); the statistics it accumulates are converted back into the
//! CPU's [`StatsAccumulator`](crate::engine::StatsAccumulator) and finished by the same Rust
//! code. This module owns the public surface (the engine, its instances, precisions and errors,
//! the protocol runs and the settings); the parts live beside it.
//!
//! Its modules, lowest first: each imports only modules of earlier rows (and this module's
//! types), so there is no import circle:
//!
//! | module | owns |
//! |---|---|
//! | `error` | [`GpuError`] and the one-line messages |
//! | [`state`] | the state vector's word order, its conversions and its generated WGSL (offsets, accessors) |
//! | [`abi`] | every code and constant shared with the kernel, and the header of WGSL constants |
//! | [`layout`] | the `#[repr(C)]` structs shared with the kernel and their generated WGSL declarations |
//! | `variant` | the two precisions as one generic engine |
//! | [`unroll`] | the unrolling of counted loops for hardware adapters |
//! | `shader` | the assembled source: generated header, prelude, `shaders/*.wgsl` in order |
//! | `device` | adapter choice, the device and its layouts, error capture, compiling and reading buffers |
//! | `readback` | refusing void results, finishing the statistics, states from the read-back words |
//! | `dispatch` | pipelines, buffers, the dispatch loop and its sizing rules |
//! | [`probe`] | one entry point per physics function, for the per-function twin tests |
//!
//! `impl GpuEngine` is in four files: here the public surface (the runs, the settings and the
//! tests' hooks), in `device` opening the adapter and the wgpu primitives every part uses
//! (compile, wait, read a buffer), in `dispatch` running a batch, in `probe` running a probe.
//!
//! Design, dispatch sizing and the measured agreement with the CPU are in docs/GPU.md.

pub mod abi;
mod device;
mod dispatch;
mod error;
pub mod layout;
pub mod probe;
mod readback;
mod shader;
pub mod state;
pub mod unroll;
mod variant;

pub use abi::WORKGROUP_SIZE;
pub use device::{AdapterChoice, AdapterInfo, DEFAULT_TARGET_DISPATCH};
pub use dispatch::{software_implicit_steps, SOFTWARE_MAX_STEPS_PER_DISPATCH};
pub use error::GpuError;
pub use shader::{
    shader_source, shader_source_form, shader_source_with, trial_forces_in_workgroup, KernelForm,
};

use crate::engine::averaging::{Averaging, Window};
use crate::engine::protocol::Timing;
use crate::engine::stats::{Stats, SteadyTolerance};
use crate::linear::warm_start::Start;
use crate::model::{Params, Scheme, State};
use abi::{scheme_code, window_code, FLAG_CHECK, FLAG_STATS};
use readback::finish_all;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use variant::{Double, Single};

/// Floating-point precision of the kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    F32,
    F64,
}

impl Precision {
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::F64 => "f64",
        }
    }
}

/// One instance of a batch: its parameters and operating point.
#[derive(Debug, Clone, PartialEq)]
pub struct GpuInstance {
    pub params: Params,
    pub omega_ss: f64,
    pub phi0: f64,
    /// The `perturbed` sampler's draws for this run (`linear::sampler`), if any: the start is
    /// built on the host, so both engines start a run from the same state.
    pub perturbation: Option<crate::linear::sampler::Perturbation>,
}

/// The kernel's code for `scheme`, or the error that names the schemes it runs.
fn gpu_scheme(scheme: Scheme) -> Result<u32, GpuError> {
    scheme_code(scheme).ok_or_else(|| {
        GpuError::Invalid(format!(
            "scheme `{}` runs on the CPU only; the GPU kernel runs `implicit` and `explicit`",
            scheme.name()
        ))
    })
}

/// What the implicit scheme's column solves took over a run of one instance (the counters of
/// feed.rs `ColumnWork`; zero for the explicit scheme).
pub use crate::model::column_solve::SolveCounts as SolverCounts;

/// The protocol of one run as the kernel sees it.
#[derive(Debug, Clone, Copy)]
struct Plan {
    dt: f64,
    n_settle: u32,
    n_total: u32,
    window: u32,
    /// Steps of one steady-state detection window (0: settle for n_settle).
    settle_window: u32,
    flags: u32,
    scheme: u32,
    /// Tolerances of the steady-state detection.
    steady: SteadyTolerance,
    /// The averaging window's rule (`Timing::averaging`): the fixed flat window, or cells and
    /// a precision target that may end it early (the kernel with WITH_CELLS).
    averaging: Averaging,
    /// `abi::window_code` of `averaging.window` (or the tests' override).
    window_code: u32,
    /// The initial state (cpu.rs run_instance starts from the same one).
    start: Start,
    read_state: bool,
}

impl Plan {
    /// Whether the averaging window is cut into cells (the kernel form with WITH_CELLS).
    fn cells(&self) -> bool {
        self.averaging.uses_cells()
    }

    /// Whether an instance may end its window before it is full (a precision target).
    fn may_stop_early(&self) -> bool {
        self.averaging.has_target()
    }

    /// The fewest averaging steps before a target may end the window (`Target::min_count` of
    /// `StatsAccumulator::with_averaging`); 0 without a target.
    fn min_count(&self) -> u32 {
        self.averaging.min_steps(self.dt).min(u32::MAX as u64) as u32
    }
}

/// Codes the engine writes over the ones it derives (tests of the kernel's `default:` arms:
/// what a variant added on the Rust side only would meet).
#[doc(hidden)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CodeOverride {
    pub contact_law: Option<u32>,
    pub drive: Option<u32>,
    pub scheme: Option<u32>,
    /// The averaging cells' window code (`GpuRun::window`, read by the kernel with cells).
    pub window: Option<u32>,
}

/// A wgpu device with the kernel's pipelines, cached per (precision, columns, layers, form).
pub struct GpuEngine {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    limits: wgpu::Limits,
    f64_supported: bool,
    bind_group_layout: wgpu::BindGroupLayout,
    pipeline_layout: wgpu::PipelineLayout,
    pipelines: Mutex<HashMap<(Precision, u32, u32, KernelForm), Arc<wgpu::ComputePipeline>>>,
    /// The probes' pipelines per (precision, columns, layers, unrolled, probe).
    probe_pipelines:
        Mutex<HashMap<(Precision, u32, u32, bool, probe::Probe), Arc<wgpu::ComputePipeline>>>,
    uncaptured: Arc<Mutex<Vec<String>>>,
    lost: Arc<Mutex<Option<String>>>,
    /// Set by tests; None: no cap on hardware, SOFTWARE_MAX_STEPS_PER_DISPATCH on software.
    max_steps_per_dispatch: Option<u32>,
    target_dispatch: Duration,
    chunk_limit: usize,
    grid_limit: u32,
    software_cap: bool,
    /// Kernels with the counted loops unrolled (default: on hardware adapters).
    unrolled: bool,
    /// Kernels with the codes a batch shares fixed in them (abi::BatchCodes; default on).
    batch_constants: bool,
    /// Codes written over the ones the instances' parameters give (tests only).
    code_override: CodeOverride,
    /// Read-backs so far, and those that found a later submission still in flight.
    reads: Mutex<(u64, u64)>,
    /// Dispatches (one per chunk) and the instance slots they covered, since the engine
    /// opened: compaction of the live instances shrinks the grid (issue 21 item 2).
    slots: Mutex<(u64, u64)>,
}

impl std::fmt::Debug for GpuEngine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuEngine")
            .field("adapter", &self.adapter_name())
            .field("f64", &self.f64_supported)
            .finish()
    }
}

impl GpuEngine {
    /// Run with these codes instead of the derived ones (tests only).
    #[doc(hidden)]
    pub fn set_code_override_for_tests(&mut self, codes: CodeOverride) {
        self.code_override = codes;
    }

    /// (read-backs, read-backs that found later work still queued) since the engine opened:
    /// with two dispatches in flight, reading one's `unfinished` counter must leave the next
    /// one running (issue 21 item 5).
    #[doc(hidden)]
    pub fn reads_overlapped_for_tests(&self) -> (u64, u64) {
        *self.reads.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// (dispatches, instance slots they covered) since the engine opened: with steady-state
    /// detection the grid covers only the instances still live at the last read-back
    /// (issue 21 item 2), so a batch whose instances finish early dispatches fewer slots.
    #[doc(hidden)]
    pub fn slots_dispatched_for_tests(&self) -> (u64, u64) {
        *self.slots.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The kernel's code for `scheme` (or the override).
    fn kernel_scheme(&self, scheme: Scheme) -> Result<u32, GpuError> {
        let code = gpu_scheme(scheme)?;
        Ok(self.code_override.scheme.unwrap_or(code))
    }

    /// Run every instance through the full protocol (MODEL.md §6, as in `engine::cpu`) with
    /// `timing.scheme` (`implicit` or `explicit`; the others are refused with
    /// [`GpuError::Invalid`]) and `timing.averaging` (the fixed flat window, or the cells of
    /// `engine::averaging`, flat or tapered, with a precision target that ends an instance's
    /// window where its cells meet it, as on the CPU);
    /// `progress(steps_done_so_far_per_instance, total_steps)` is called after each dispatch.
    /// Returns one [`Stats`] per instance, in order ([`Stats::diverged`] for diverged ones).
    pub fn run_protocol(
        &self,
        instances: &[GpuInstance],
        timing: &Timing,
        precision: Precision,
        progress: &mut dyn FnMut(u64, u64),
    ) -> Result<Vec<Stats>, GpuError> {
        Ok(self
            .run_protocol_counted(instances, timing, precision, progress)?
            .into_iter()
            .map(|(s, _)| s)
            .collect())
    }

    /// [`GpuEngine::run_protocol`] with each instance's column-solve counters (up to the step
    /// where a diverged instance stopped).
    pub fn run_protocol_counted(
        &self,
        instances: &[GpuInstance],
        timing: &Timing,
        precision: Precision,
        progress: &mut dyn FnMut(u64, u64),
    ) -> Result<Vec<(Stats, SolverCounts)>, GpuError> {
        if instances.is_empty() {
            return Ok(Vec::new());
        }
        check_dt(timing.dt)?;
        let scheme = self.kernel_scheme(timing.scheme)?;
        let window = timing.average_steps();
        if window == 0 {
            return Err(GpuError::Invalid(format!(
                "the averaging window holds no step (t_average = {} s, dt = {} s)",
                timing.t_average, timing.dt
            )));
        }
        let n_total = timing.total_steps();
        let settle_window = timing.settle_window_steps();
        if n_total > (u32::MAX / 2) as u64 || window > (u32::MAX / 16) as u64 {
            return Err(GpuError::Invalid(format!(
                "{n_total} steps are more than the kernel's 32-bit step counters allow"
            )));
        }
        let plan = Plan {
            dt: timing.dt,
            n_settle: timing.settle_steps() as u32,
            n_total: n_total as u32,
            window: window as u32,
            settle_window: settle_window as u32,
            steady: timing.steady_tolerance(),
            averaging: timing.averaging,
            window_code: self
                .code_override
                .window
                .unwrap_or(window_code(timing.averaging.window)),
            flags: FLAG_STATS | FLAG_CHECK,
            scheme,
            start: timing.start,
            read_state: false,
        };
        let stats = match precision {
            Precision::F32 => finish_all::<Single>(
                instances,
                &plan,
                self.execute::<Single>(instances, &plan, progress)?,
            ),
            Precision::F64 => finish_all::<Double>(
                instances,
                &plan,
                self.execute::<Double>(instances, &plan, progress)?,
            ),
        };
        Ok(stats)
    }

    /// For tests: integrate `steps` steps of `scheme` from the initial state (no statistics, no
    /// divergence check) and return each instance's final state, converted to f64.
    pub fn run_steps(
        &self,
        instances: &[GpuInstance],
        dt: f64,
        steps: u32,
        scheme: Scheme,
        precision: Precision,
    ) -> Result<Vec<State>, GpuError> {
        if instances.is_empty() {
            return Ok(Vec::new());
        }
        check_dt(dt)?;
        let scheme = self.kernel_scheme(scheme)?;
        let plan = Plan {
            dt,
            n_settle: steps,
            n_total: steps,
            window: 1,
            settle_window: 0,
            steady: SteadyTolerance::default(),
            averaging: Averaging::default(),
            window_code: window_code(Window::Flat),
            flags: 0,
            scheme,
            start: Start::Rest,
            read_state: true,
        };
        let mut none = |_: u64, _: u64| {};
        let state = match precision {
            Precision::F32 => self.execute::<Single>(instances, &plan, &mut none)?.state,
            Precision::F64 => self.execute::<Double>(instances, &plan, &mut none)?.state,
        };
        Ok(state.unwrap_or_default())
    }

    /// Upper bound K on the steps one dispatch advances every instance by: none on hardware
    /// adapters (u32::MAX; the wall-time target sizes the dispatches, see
    /// [`GpuEngine::set_target_dispatch_time`]), [`SOFTWARE_MAX_STEPS_PER_DISPATCH`] on software
    /// ones, or what [`GpuEngine::set_max_steps_per_dispatch`] set. Results do not depend on it.
    pub fn max_steps_per_dispatch(&self) -> u32 {
        match self.max_steps_per_dispatch {
            Some(k) => k,
            None if self.is_software() => SOFTWARE_MAX_STEPS_PER_DISPATCH,
            None => u32::MAX,
        }
    }

    pub fn set_max_steps_per_dispatch(&mut self, k: u32) {
        self.max_steps_per_dispatch = Some(k.max(1));
    }

    /// Wall-time target of one dispatch (default 40 ms): after each dispatch the next one's step
    /// count is scaled towards it (at most doubling, never above the maximum).
    pub fn set_target_dispatch_time(&mut self, t: Duration) {
        self.target_dispatch = t.max(Duration::from_millis(1));
    }

    /// Cap on the instances held by one set of buffers (default: whatever the device's
    /// storage-buffer limits allow). Larger batches are split into several buffer sets that are
    /// dispatched side by side; results do not depend on it.
    pub fn set_max_instances_per_buffer(&mut self, n: usize) {
        self.chunk_limit = n.max(1);
    }

    /// Lower the workgroups-per-dimension limit below the device's (tests of the 2-D grid that
    /// covers batches beyond 65535 workgroups).
    #[doc(hidden)]
    pub fn set_workgroups_per_dimension_for_tests(&mut self, n: u32) {
        self.grid_limit = n.max(1);
    }

    /// Switch off the software adapter's cap on implicit-scheme steps per dispatch (tests of the
    /// detection of loops cut short by llvmpipe's loop limit).
    #[doc(hidden)]
    pub fn set_software_loop_cap_for_tests(&mut self, on: bool) {
        self.software_cap = on;
    }

    /// Use the unrolled kernel (the hardware adapters' default) or the rolled loop form (the
    /// software adapters' default) on this adapter (issue 21 item 4: `bench --kernel` and the
    /// device check measure both; which one a real card favours is unmeasured). On a software
    /// adapter the unrolled kernel needs dispatches of at most ~1000 explicit steps
    /// (llvmpipe's loop limit, docs/GPU.md); a cut is reported as an error, never a result.
    pub fn set_unrolled_kernel(&mut self, on: bool) {
        self.unrolled = on;
    }

    /// Tests' name for [`GpuEngine::set_unrolled_kernel`].
    #[doc(hidden)]
    pub fn set_unrolled_kernel_for_tests(&mut self, on: bool) {
        self.set_unrolled_kernel(on);
    }

    /// Whether this engine compiles the unrolled kernel.
    pub fn unrolled(&self) -> bool {
        self.unrolled
    }

    /// Fix the codes a batch shares (scheme, drive, contact law, feed, linear contact) as
    /// constants of the kernel it runs on (`abi::BatchCodes`, the default), or compile the one
    /// kernel that reads them all (`bench --batch-constants off`, to measure what the constants
    /// are worth; the same operations either way, equal to round-off, docs/GPU.md "Batch
    /// constants").
    pub fn set_batch_constants(&mut self, on: bool) {
        self.batch_constants = on;
    }

    /// Whether this engine fixes a batch's shared codes in its kernel.
    pub fn batch_constants(&self) -> bool {
        self.batch_constants
    }
}

fn check_dt(dt: f64) -> Result<(), GpuError> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(GpuError::Invalid(format!(
            "the time step must be a finite number > 0 s, got {dt}"
        )));
    }
    Ok(())
}

/// Columns × layers shared by every instance of a batch; parameters validated.
pub(super) fn batch_shape(instances: &[GpuInstance]) -> Result<(u32, u32), GpuError> {
    let first = &instances[0].params.feed;
    for (i, inst) in instances.iter().enumerate() {
        inst.params
            .validate()
            .map_err(|e| GpuError::Invalid(format!("instance {i}: {e}")))?;
        let f = &inst.params.feed;
        if (f.columns, f.layers) != (first.columns, first.layers) {
            return Err(GpuError::Mismatch(format!(
                "instance {i} has {}x{} feed layers but instance 0 has {}x{}; a batch shares columns x layers",
                f.columns, f.layers, first.columns, first.layers
            )));
        }
        if !(inst.omega_ss.is_finite() && inst.phi0.is_finite()) {
            return Err(GpuError::Invalid(format!(
                "instance {i}: omega_ss and phi0 must be finite"
            )));
        }
    }
    Ok((first.columns, first.layers))
}
