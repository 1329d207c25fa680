//! The GPU engine: runs many instances of the conveyor through the measuring protocol at once,
//! one instance per shader invocation (`shaders/conveyor.wgsl`), with wgpu on Vulkan.
//!
//! The kernel mirrors the CPU reference step for step (same model, scheme, initial state,
//! divergence test and statistics); the statistics it accumulates are converted back into the
//! CPU's [`StatsAccumulator`] and finished by the same Rust code. Design, dispatch sizing and the
//! measured agreement with the CPU are in docs/GPU.md.

use super::gpu_layout::{
    self, scheme_code, state_len, FLAG_CHECK, FLAG_STATS, SCHEME_EXPLICIT, SCHEME_IMPLICIT,
    STATUS_DIVERGED, STATUS_OK, STATUS_POISONED,
};
use super::protocol::{Timing, CHECK_EVERY, FEED_BOUND, RUNAWAY_DISPLACEMENT};
use super::stats::{SettleTolerance, Stats, StatsAccumulator, SteadyTolerance, N_BATCHES};
use super::wgsl_unroll::unroll;
use crate::linear::warm_start::{initial_state, Start};
use crate::model::body::BodyState;
use crate::model::column_solve::{max_passes, FALLBACK_SWEEPS};
use crate::model::conveyor::{IMPLICIT_PASSES, IMPLICIT_SKIP_TOLERANCE};
use crate::model::feed::FeedState;
use crate::model::feed::RATE_GUESS_TOLERANCE;
use crate::model::{Params, Scheme, State};
use bytemuck::Pod;
use std::collections::HashMap;
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};
use wgpu::util::DeviceExt;

/// Floating-point precision of the kernel.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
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
}

/// What can go wrong on the GPU path; every message is one line.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error("no GPU adapter: {0}")]
    NoAdapter(String),
    #[error("f64 not supported: {0}")]
    NoF64(String),
    #[error("GPU device error: {0}")]
    Device(String),
    #[error("instances do not fit one batch: {0}")]
    Mismatch(String),
    #[error("invalid GPU run: {0}")]
    Invalid(String),
}

const KERNEL_WGSL: &str = include_str!("../../shaders/conveyor.wgsl");
const PRELUDE_F32: &str = include_str!("../../shaders/real_f32.wgsl");
const PRELUDE_F64: &str = include_str!("../../shaders/real_f64.wgsl");

/// Workgroup size of the kernel (`@workgroup_size(64)`).
pub const WORKGROUP_SIZE: u32 = 64;
/// Upper bound on the steps one dispatch advances every instance by on a software adapter
/// (llvmpipe's per-invocation loop limit, docs/GPU.md; the implicit scheme is capped lower by
/// [`software_implicit_steps`]). Hardware adapters have no step cap: the wall-time target
/// alone sizes their dispatches.
pub const SOFTWARE_MAX_STEPS_PER_DISPATCH: u32 = 2000;
/// Submissions kept in flight: the next dispatch is queued before the previous one is waited
/// for, so the device does not idle through the host's round trip.
const IN_FLIGHT: usize = 2;

/// A submitted dispatch: its submission, its read-back slot, its steps and the steps done
/// once it completes.
struct InFlight {
    index: wgpu::SubmissionIndex,
    slot: usize,
    count: u32,
    done: u32,
}
/// Default wall-time target of one dispatch; the step count per dispatch adapts to it.
pub const DEFAULT_TARGET_DISPATCH: Duration = Duration::from_millis(40);
/// Instance-steps of the first dispatch of a run, before its duration has been measured.
const FIRST_DISPATCH_WORK: u64 = 1 << 18;
/// Loop iterations (back-edges of all loops together) that Mesa's llvmpipe/lavapipe lets one
/// invocation run before it silently leaves every loop (gallivm's LP_MAX_TGSI_LOOP_ITERATIONS;
/// measured: an implicit-scheme dispatch stopped after 887 steps of ~74 iterations each).
const SOFTWARE_LOOP_ITERATIONS: u64 = 65_535;

/// Most steps one dispatch of the implicit scheme may take on a software adapter: the loop
/// limit over a bound on the kernel's loop iterations per step, every column solve taking its
/// largest number of active-set passes (the loops of fixed trip count are unrolled by the
/// compiler; the PGS fallback is not covered, a cut it causes is detected and reported).
pub fn software_implicit_steps(columns: u32, layers: u32) -> u32 {
    let per_step =
        (IMPLICIT_PASSES as u64) * columns as u64 * (1 + 2 * max_passes(layers as usize) as u64)
            + 1;
    (SOFTWARE_LOOP_ITERATIONS / per_step).max(1) as u32
}

/// The full WGSL source of the kernel for one precision and feed shape: a header with the
/// shape, the scheme codes and the constants of the implicit step (taken from the Rust model so
/// that they exist once), the precision prelude (`alias real = …;` and the math functions) and
/// the kernel.
pub fn shader_source(precision: Precision, columns: u32, layers: u32) -> String {
    shader_source_with(precision, columns, layers, true)
}

/// Which kernel of a precision and feed shape: unrolled or loop form, and with the averaging
/// statistics or without (the settle pipeline, dispatched only over settling steps).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct KernelForm {
    pub unrolled: bool,
    pub averaging: bool,
}

/// [`shader_source`] with the counted loops unrolled (`engine::wgsl_unroll`: what a hardware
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
    let unrolled = form.unrolled;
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
    let kernel = if unrolled {
        unroll(KERNEL_WGSL, &bounds)
    } else {
        KERNEL_WGSL.to_string()
    };
    format!(
        "// Generated by vibromap::engine::gpu::shader_source({}, {columns}, {layers}).\n\
         const N_COLUMNS: u32 = {columns}u;\nconst N_LAYERS: u32 = {layers}u;\n\
         const SCHEME_IMPLICIT: u32 = {SCHEME_IMPLICIT}u;\nconst SCHEME_EXPLICIT: u32 = {SCHEME_EXPLICIT}u;\n\
         const COLUMN_MAX_PASSES: u32 = {}u;\nconst FALLBACK_SWEEPS: u32 = {FALLBACK_SWEEPS}u;\n\
         const RATE_GUESS_TOLERANCE = {RATE_GUESS_TOLERANCE:e};\nconst IMPLICIT_PASSES: u32 = {IMPLICIT_PASSES}u;\nconst IMPLICIT_SKIP_TOLERANCE = {IMPLICIT_SKIP_TOLERANCE:e};\n\
         const STATE_LEN: u32 = {}u;\nconst N_BATCHES: u32 = {N_BATCHES}u;\nconst WORKGROUP_SIZE: u32 = {WORKGROUP_SIZE}u;\n\
         const FLAG_STATS: u32 = {FLAG_STATS}u;\nconst FLAG_CHECK: u32 = {FLAG_CHECK}u;\n\
         const STATUS_DIVERGED: u32 = {STATUS_DIVERGED}u;\nconst STATUS_POISONED: u32 = {STATUS_POISONED}u;\n\
         const CHECK_EVERY: u32 = {CHECK_EVERY}u;\nconst RUNAWAY_DISPLACEMENT = {RUNAWAY_DISPLACEMENT:?};\nconst FEED_BOUND = {FEED_BOUND:?};\n\
         const WITH_AVERAGING: bool = {};\n\n\
         {prelude}\n{kernel}",
        precision.name(),
        max_passes(layers as usize),
        state_len((columns * layers) as usize),
        form.averaging,
    )
}

/// Which adapter [`GpuEngine::open`] takes (the `--adapter` and `--allow-software` flags).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct AdapterChoice {
    /// A substring of the adapter's name (case-insensitive); None: the best adapter.
    pub name: Option<String>,
    /// Accept a software renderer (llvmpipe/lavapipe): CI, or a deliberate CPU emulation.
    pub allow_software: bool,
}

/// The adapter a [`GpuEngine`] runs on, in words: what results, manifests and `bench` record.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct AdapterInfo {
    /// e.g. "NVIDIA H100 80GB HBM3", "llvmpipe (LLVM 15.0.6, 256 bits)".
    pub name: String,
    /// Driver name and version, e.g. "NVIDIA 550.54.15", "llvmpipe Mesa 22.3.6".
    pub driver: String,
    /// "discrete GPU", "integrated GPU", "virtual GPU", "software (CPU)" or "other device".
    pub device_type: String,
    /// "vulkan" (the only backend built in).
    pub backend: String,
    /// True for a software renderer.
    pub software: bool,
}

impl AdapterInfo {
    fn of(info: &wgpu::AdapterInfo) -> AdapterInfo {
        let driver = [info.driver.trim(), info.driver_info.trim()]
            .into_iter()
            .filter(|s| !s.is_empty())
            .collect::<Vec<_>>()
            .join(" ");
        AdapterInfo {
            name: info.name.clone(),
            driver: if driver.is_empty() {
                "unknown driver".into()
            } else {
                one_line(&driver)
            },
            device_type: device_type_words(info.device_type).into(),
            backend: info.backend.to_string(),
            software: info.device_type == wgpu::DeviceType::Cpu,
        }
    }
}

impl std::fmt::Display for AdapterInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} ({}, {}, {})",
            self.name, self.driver, self.backend, self.device_type
        )
    }
}

fn device_type_words(t: wgpu::DeviceType) -> &'static str {
    match t {
        wgpu::DeviceType::DiscreteGpu => "discrete GPU",
        wgpu::DeviceType::IntegratedGpu => "integrated GPU",
        wgpu::DeviceType::VirtualGpu => "virtual GPU",
        wgpu::DeviceType::Cpu => "software (CPU)",
        wgpu::DeviceType::Other => "other device",
    }
}

fn device_type_rank(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

fn desc_backends() -> wgpu::Backends {
    wgpu::Backends::all().with_env()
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

/// Collapse a (possibly multi-line) message into one line.
fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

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
    /// The initial state (cpu.rs run_instance starts from the same one).
    start: Start,
    read_state: bool,
}

/// A precision variant: its host structs and their conversions.
trait Variant {
    type Real: Pod;
    type Params: Pod;
    type Run: Pod;
    type Stats: Pod;
    const PRECISION: Precision;
    fn real(v: f64) -> Self::Real;
    fn to_f64(r: Self::Real) -> f64;
    fn params(i: &GpuInstance) -> Self::Params;
    fn run(plan: &Plan, n_instances: u32, first_step: u32, step_count: u32) -> Self::Run;
    fn stats_init() -> Self::Stats;
    fn status(s: &Self::Stats) -> u32;
    fn counts(s: &Self::Stats) -> SolverCounts;
    fn loop_cut(s: &Self::Stats) -> bool;
    /// The step after which averaging began, when steady state was detected before the cap.
    fn settle_end(s: &Self::Stats) -> Option<u32>;
    fn accumulator(s: &Self::Stats, steps_total: u64) -> StatsAccumulator;
}

macro_rules! variant {
    ($name:ident, $m:ident, $prec:expr) => {
        struct $name;
        impl Variant for $name {
            type Real = gpu_layout::$m::Real;
            type Params = gpu_layout::$m::GpuParams;
            type Run = gpu_layout::$m::GpuRun;
            type Stats = gpu_layout::$m::GpuStats;
            const PRECISION: Precision = $prec;
            fn real(v: f64) -> Self::Real {
                v as Self::Real
            }
            fn to_f64(r: Self::Real) -> f64 {
                r as f64
            }
            fn params(i: &GpuInstance) -> Self::Params {
                gpu_layout::$m::GpuParams::new(&i.params, i.omega_ss, i.phi0)
            }
            fn run(plan: &Plan, n_instances: u32, first_step: u32, step_count: u32) -> Self::Run {
                gpu_layout::$m::GpuRun {
                    dt: plan.dt as Self::Real,
                    unit: 1.0,
                    steady_velocity_abs: plan.steady.velocity_abs as Self::Real,
                    steady_velocity_rel: plan.steady.velocity_rel as Self::Real,
                    steady_amp_rel: plan.steady.amp_rel as Self::Real,
                    n_instances,
                    first_step,
                    step_count,
                    n_settle: plan.n_settle,
                    n_total: plan.n_total,
                    window_steps: plan.window,
                    flags: plan.flags,
                    scheme: plan.scheme,
                    settle_window_steps: plan.settle_window,
                    pad0: 0,
                }
            }
            fn stats_init() -> Self::Stats {
                gpu_layout::$m::GpuStats::new()
            }
            fn status(s: &Self::Stats) -> u32 {
                s.status
            }
            fn settle_end(s: &Self::Stats) -> Option<u32> {
                (s.settle_end != 0).then_some(s.settle_end)
            }
            fn loop_cut(s: &Self::Stats) -> bool {
                s.loop_cut != 0
            }
            fn counts(s: &Self::Stats) -> SolverCounts {
                SolverCounts {
                    solves: s.solves as u64,
                    passes: s.passes as u64,
                    fallbacks: s.fallbacks as u64,
                }
            }
            fn accumulator(s: &Self::Stats, steps_total: u64) -> StatsAccumulator {
                s.to_accumulator(steps_total)
            }
        }
    };
}

variant!(Single, single, Precision::F32);
variant!(Double, double, Precision::F64);

/// What a run reads back.
struct Output<V: Variant> {
    stats: Vec<V::Stats>,
    state: Option<Vec<State>>,
}

/// Buffers of one chunk of a batch (a chunk fits the device's storage-buffer limits).
struct Chunk {
    n: u32,
    run: wgpu::Buffer,
    state: wgpu::Buffer,
    stats: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
}

/// A wgpu device with the kernel's pipelines, cached per (precision, columns, layers).
pub struct GpuEngine {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    limits: wgpu::Limits,
    f64_supported: bool,
    bind_group_layout: wgpu::BindGroupLayout,
    pipeline_layout: wgpu::PipelineLayout,
    pipelines: Mutex<HashMap<(Precision, u32, u32, KernelForm), Arc<wgpu::ComputePipeline>>>,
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
    /// Open the best adapter (high-performance preference; a software one such as llvmpipe if
    /// nothing else exists) and a device with SHADER_F64 when the adapter has it. Library and
    /// test entry point: any adapter is accepted. Commands that must not run on a software
    /// renderer by accident open through [`GpuEngine::open`].
    pub fn new() -> Result<GpuEngine, GpuError> {
        GpuEngine::open(&AdapterChoice {
            name: None,
            allow_software: true,
        })
    }

    /// Open the adapter `choice` asks for: the first whose name contains `choice.name`
    /// (case-insensitive; hardware adapters before software ones), else the best one. A
    /// software adapter (llvmpipe/lavapipe, SwiftShader) is refused unless
    /// `choice.allow_software`, with an error naming `--allow-software` and the adapters seen.
    pub fn open(choice: &AdapterChoice) -> Result<GpuEngine, GpuError> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = wgpu::Backends::all().with_env();
        desc.flags = wgpu::InstanceFlags::empty().with_env();
        let instance = wgpu::Instance::new(desc);
        let mut adapters = pollster::block_on(instance.enumerate_adapters(desc_backends()));
        // Hardware first (discrete, integrated, virtual, other), software last.
        adapters.sort_by_key(|a| device_type_rank(a.get_info().device_type));
        let seen = || {
            let names: Vec<String> = adapters
                .iter()
                .map(|a| AdapterInfo::of(&a.get_info()).to_string())
                .collect();
            if names.is_empty() {
                "none".to_string()
            } else {
                names.join("; ")
            }
        };
        let adapter = match choice.name.as_deref().filter(|n| !n.trim().is_empty()) {
            Some(want) => {
                let w = want.to_lowercase();
                let found = adapters
                    .iter()
                    .position(|a| a.get_info().name.to_lowercase().contains(&w));
                match found {
                    Some(i) => adapters.swap_remove(i),
                    None => {
                        return Err(GpuError::NoAdapter(format!(
                            "no adapter name contains `{want}` (--adapter); adapters found: {}",
                            seen()
                        )))
                    }
                }
            }
            None if adapters.is_empty() => {
                pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
                    power_preference: wgpu::PowerPreference::HighPerformance,
                    force_fallback_adapter: false,
                    compatible_surface: None,
                    apply_limit_buckets: false,
                }))
                .map_err(|e| {
                    GpuError::NoAdapter(one_line(&format!("{e} (is a Vulkan driver installed?)")))
                })?
            }
            None => adapters.remove(0),
        };
        if adapter.get_info().device_type == wgpu::DeviceType::Cpu && !choice.allow_software {
            return Err(GpuError::NoAdapter(format!(
                "the only usable adapter is the software renderer {} (no GPU driver found?); pass --allow-software to run on it anyway",
                AdapterInfo::of(&adapter.get_info())
            )));
        }
        let info = adapter.get_info();
        let software = info.device_type == wgpu::DeviceType::Cpu;
        let f64_supported = adapter.features().contains(wgpu::Features::SHADER_F64);
        let required_features = if f64_supported {
            wgpu::Features::SHADER_F64
        } else {
            wgpu::Features::empty()
        };
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("vibromap"),
            required_features,
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| {
            GpuError::Device(one_line(&format!(
                "cannot open a device on {}: {e}",
                info.name
            )))
        })?;

        let uncaptured = Arc::new(Mutex::new(Vec::new()));
        let sink = uncaptured.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut v) = sink.lock() {
                v.push(one_line(&e.to_string()));
            }
        }));
        let lost = Arc::new(Mutex::new(None));
        let lost_sink = lost.clone();
        device.set_device_lost_callback(move |reason, msg| {
            if reason != wgpu::DeviceLostReason::Destroyed {
                if let Ok(mut l) = lost_sink.lock() {
                    *l = Some(one_line(&format!("device lost ({reason:?}): {msg}")));
                }
            }
        });

        let storage = |binding: u32, read_only: bool| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let bind_group_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("vibromap conveyor"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                },
                storage(1, true),
                storage(2, false),
                storage(3, false),
                storage(4, false),
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("vibromap conveyor"),
            bind_group_layouts: &[Some(&bind_group_layout)],
            immediate_size: 0,
        });
        Ok(GpuEngine {
            device,
            queue,
            info,
            limits,
            f64_supported,
            bind_group_layout,
            pipeline_layout,
            pipelines: Mutex::new(HashMap::new()),
            uncaptured,
            lost,
            max_steps_per_dispatch: None,
            target_dispatch: DEFAULT_TARGET_DISPATCH,
            chunk_limit: usize::MAX,
            grid_limit: u32::MAX,
            software_cap: true,
            unrolled: !software,
        })
    }

    /// Adapter name, backend and device type in words, e.g. "llvmpipe (LLVM 15.0.6, 256 bits),
    /// vulkan, software (CPU)" or "NVIDIA H100 80GB HBM3, vulkan, discrete GPU" (no debug names).
    pub fn adapter_name(&self) -> String {
        format!(
            "{}, {}, {}",
            self.info.name,
            self.info.backend,
            device_type_words(self.info.device_type)
        )
    }

    /// The adapter that runs the kernels, in words (name, driver, device type, backend).
    pub fn adapter_info(&self) -> AdapterInfo {
        AdapterInfo::of(&self.info)
    }

    /// Whether the device has SHADER_F64 (the f64 kernel can run).
    pub fn supports_f64(&self) -> bool {
        self.f64_supported
    }

    /// True for a software rasteriser (llvmpipe/lavapipe, SwiftShader): DeviceType::Cpu.
    pub fn is_software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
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

    /// The step cap of one dispatch of `scheme` for a feed shape: [`Self::max_steps_per_dispatch`],
    /// and on a software adapter the implicit scheme's loop-limit bound.
    fn steps_cap(&self, scheme: u32, columns: u32, layers: u32) -> u32 {
        let mut kmax = self.max_steps_per_dispatch().max(1);
        if scheme == SCHEME_IMPLICIT && self.is_software() && self.software_cap {
            kmax = kmax.min(software_implicit_steps(columns, layers));
        }
        kmax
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

    /// Use the unrolled kernel (the hardware adapters' one) on any adapter, or the loop form
    /// (tests run the unrolled kernel on lavapipe this way, with short dispatches).
    #[doc(hidden)]
    pub fn set_unrolled_kernel_for_tests(&mut self, on: bool) {
        self.unrolled = on;
    }

    /// Run every instance through the full protocol (MODEL.md §6, as in `engine::cpu`) with
    /// `timing.scheme` (`implicit` or `explicit`; the others are refused with
    /// [`GpuError::Invalid`]); `progress(steps_done_so_far_per_instance, total_steps)` is called
    /// after each dispatch. Returns one [`Stats`] per instance, in order ([`Stats::diverged`]
    /// for diverged ones).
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
        let scheme = gpu_scheme(timing.scheme)?;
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
            steady: SteadyTolerance::default(),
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
        let scheme = gpu_scheme(scheme)?;
        let plan = Plan {
            dt,
            n_settle: steps,
            n_total: steps,
            window: 1,
            settle_window: 0,
            steady: SteadyTolerance::default(),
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

    /// The pipeline for a precision and feed shape, compiled on first use.
    fn pipeline(
        &self,
        precision: Precision,
        columns: u32,
        layers: u32,
        averaging: bool,
    ) -> Result<Arc<wgpu::ComputePipeline>, GpuError> {
        let form = KernelForm {
            unrolled: self.unrolled,
            averaging,
        };
        let key = (precision, columns, layers, form);
        if let Some(p) = self.pipelines.lock().map_err(|_| poisoned())?.get(&key) {
            return Ok(p.clone());
        }
        let src = shader_source_form(precision, columns, layers, form);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        // Bounds checks stay; wgpu's loop bounding (an extra counter and exit in every loop) is
        // left out: every loop of the kernel has a constant or uniform trip bound.
        let mut checks = wgpu::ShaderRuntimeChecks::checked();
        checks.force_loop_bounding = false;
        // SAFETY: the kernel has no unbounded loop (each `for` runs to a constant, a uniform
        // count or COLUMN_MAX_PASSES / FALLBACK_SWEEPS), which is what the unchecked loop
        // option requires; bounds checks are kept.
        let module = unsafe {
            self.device.create_shader_module_trusted(
                wgpu::ShaderModuleDescriptor {
                    label: Some("vibromap conveyor.wgsl"),
                    source: wgpu::ShaderSource::Wgsl(src.into()),
                },
                checks,
            )
        };
        let pipeline = self
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some("vibromap conveyor"),
                layout: Some(&self.pipeline_layout),
                module: &module,
                entry_point: Some("main"),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                cache: None,
            });
        if let Some(e) = pollster::block_on(validation.pop()) {
            return Err(GpuError::Device(one_line(&format!(
                "building the {} kernel for {columns}x{layers} layers failed: {e}",
                precision.name()
            ))));
        }
        self.check_device()?;
        let pipeline = Arc::new(pipeline);
        self.pipelines
            .lock()
            .map_err(|_| poisoned())?
            .insert(key, pipeline.clone());
        Ok(pipeline)
    }

    /// Errors reported outside an error scope, and device loss.
    fn check_device(&self) -> Result<(), GpuError> {
        if let Some(l) = self.lost.lock().map_err(|_| poisoned())?.clone() {
            return Err(GpuError::Device(l));
        }
        let mut errs = self.uncaptured.lock().map_err(|_| poisoned())?;
        if !errs.is_empty() {
            let msg = errs.join("; ");
            errs.clear();
            return Err(GpuError::Device(msg));
        }
        Ok(())
    }

    fn wait(&self, index: wgpu::SubmissionIndex) -> Result<(), GpuError> {
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(index),
                timeout: None,
            })
            .map_err(|e| GpuError::Device(one_line(&format!("waiting for the GPU failed: {e}"))))?;
        self.check_device()
    }

    /// Largest number of instances one set of buffers may hold.
    fn max_chunk(
        &self,
        state_bytes: u64,
        stats_bytes: u64,
        params_bytes: u64,
        state_words: u64,
    ) -> u64 {
        let cap = self
            .limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size);
        let per = state_bytes.max(stats_bytes).max(params_bytes).max(1);
        let dim = self.workgroups_per_dimension() as u64;
        let grid = dim * dim * WORKGROUP_SIZE as u64;
        // The kernel indexes the state with 32-bit words: e * n + i < 2^32.
        let index = (u32::MAX as u64) / state_words.max(1);
        (cap / per)
            .min(grid)
            .min(index)
            .min(self.chunk_limit as u64)
            .max(1)
    }

    fn workgroups_per_dimension(&self) -> u32 {
        self.limits
            .max_compute_workgroups_per_dimension
            .min(self.grid_limit)
            .max(1)
    }

    /// Upload the batch, integrate it in dispatches of bounded length, read back the results.
    fn execute<V: Variant>(
        &self,
        instances: &[GpuInstance],
        plan: &Plan,
        progress: &mut dyn FnMut(u64, u64),
    ) -> Result<Output<V>, GpuError> {
        if V::PRECISION == Precision::F64 && !self.f64_supported {
            return Err(GpuError::NoF64(format!(
                "adapter {} lacks wgpu::Features::SHADER_F64; use --precision f32",
                self.adapter_name()
            )));
        }
        let (columns, layers) = batch_shape(instances)?;
        let layers_total = (columns * layers) as usize;
        let pipeline = self.pipeline(V::PRECISION, columns, layers, true)?;
        let settle_pipeline = self.pipeline(V::PRECISION, columns, layers, false)?;
        self.check_device()?;

        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);

        let real = std::mem::size_of::<V::Real>() as u64;
        let words = state_len(layers_total) as u64;
        let chunk_max = self.max_chunk(
            words * real,
            std::mem::size_of::<V::Stats>() as u64,
            std::mem::size_of::<V::Params>() as u64,
            words,
        ) as usize;

        let unfinished = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("vibromap unfinished"),
                contents: bytemuck::bytes_of(&0u32),
                usage: wgpu::BufferUsages::STORAGE
                    | wgpu::BufferUsages::COPY_SRC
                    | wgpu::BufferUsages::COPY_DST,
            });
        let mut chunks = Vec::new();
        for part in instances.chunks(chunk_max) {
            chunks.push(self.upload::<V>(part, plan, layers_total, &unfinished)?);
        }
        // With steady-state detection instances finish at different steps; the dispatches stop
        // once none is left (the kernel counts the unfinished ones).
        let detect = plan.settle_window > 0 && plan.flags & FLAG_STATS != 0;

        // Integrate: dispatches sized by the wall-time target, two in flight, so the device
        // never waits for the host between them.
        let total = plan.n_total;
        let n_all = instances.len() as u64;
        let kmax = self.steps_cap(plan.scheme, columns, layers);
        let staging: Vec<wgpu::Buffer> = (0..IN_FLIGHT)
            .map(|_| {
                self.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("vibromap unfinished readback"),
                    size: 4,
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                })
            })
            .collect();
        let mut k = (FIRST_DISPATCH_WORK / n_all).clamp(1, kmax as u64) as u32;
        let mut submitted: u32 = 0;
        let mut in_flight: std::collections::VecDeque<InFlight> = Default::default();
        let mut slot = 0usize;
        let mut last_done = Instant::now();
        loop {
            while submitted < total && in_flight.len() < IN_FLIGHT {
                let mut count = k.min(total - submitted);
                // Without detection the settling steps are known: they run on the settle
                // pipeline (no statistics code), and a dispatch ends where averaging begins.
                let settling = plan.flags & FLAG_STATS == 0
                    || (plan.settle_window == 0 && submitted < plan.n_settle);
                if plan.flags & FLAG_STATS != 0 && settling {
                    count = count.min(plan.n_settle - submitted);
                }
                if detect {
                    self.queue
                        .write_buffer(&unfinished, 0, bytemuck::bytes_of(&0u32));
                }
                for c in &chunks {
                    self.queue.write_buffer(
                        &c.run,
                        0,
                        bytemuck::bytes_of(&V::run(plan, c.n, submitted, count)),
                    );
                }
                let mut encoder =
                    self.device
                        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                            label: Some("vibromap steps"),
                        });
                {
                    let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: Some("vibromap steps"),
                        timestamp_writes: None,
                    });
                    pass.set_pipeline(if settling {
                        &settle_pipeline
                    } else {
                        &pipeline
                    });
                    for c in &chunks {
                        let (x, y) = self.grid(c.n);
                        pass.set_bind_group(0, &c.bind_group, &[]);
                        pass.dispatch_workgroups(x, y, 1);
                    }
                }
                if detect {
                    encoder.copy_buffer_to_buffer(&unfinished, 0, &staging[slot], 0, 4);
                }
                if in_flight.is_empty() {
                    last_done = Instant::now();
                }
                let index = self.queue.submit([encoder.finish()]);
                submitted += count;
                in_flight.push_back(InFlight {
                    index,
                    slot,
                    count,
                    done: submitted,
                });
                slot = (slot + 1) % IN_FLIGHT;
            }
            let Some(f) = in_flight.pop_front() else {
                break;
            };
            self.wait(f.index)?;
            // With the queue kept busy, the time since the previous dispatch completed is this
            // one's own duration.
            let now = Instant::now();
            let elapsed = now - last_done;
            last_done = now;
            if detect && self.map_read::<u32>(&staging[f.slot])?.first() == Some(&0) {
                // Every instance is done; what is still in flight returns at once.
                for rest in in_flight.drain(..) {
                    self.wait(rest.index)?;
                }
                progress(total as u64, total as u64);
                break;
            }
            progress(f.done as u64, total as u64);
            // Scale the next dispatch towards the target time.
            let ratio = self.target_dispatch.as_secs_f64() / elapsed.as_secs_f64().max(1e-6);
            let next = (f.count as f64 * ratio).clamp(1.0, 2.0 * f.count as f64);
            k = (next.min(u32::MAX as f64) as u32).clamp(1, kmax);
        }

        // Read back.
        let mut stats: Vec<V::Stats> = Vec::with_capacity(instances.len());
        let mut states = plan.read_state.then(Vec::new);
        for c in &chunks {
            stats.extend(self.read_buffer::<V::Stats>(&c.stats)?);
            if let Some(states) = states.as_mut() {
                let raw: Vec<V::Real> = self.read_buffer(&c.state)?;
                let raw: Vec<f64> = raw.into_iter().map(V::to_f64).collect();
                states.extend(
                    (0..c.n as usize).map(|i| unflatten_soa(&raw, c.n as usize, i, layers_total)),
                );
            }
        }
        if let Some(e) = pollster::block_on(validation.pop()) {
            return Err(GpuError::Device(one_line(&format!(
                "validation error: {e}"
            ))));
        }
        if let Some(e) = pollster::block_on(oom.pop()) {
            return Err(GpuError::Device(one_line(&format!(
                "out of GPU memory for {} instances: {e}",
                instances.len()
            ))));
        }
        self.check_device()?;
        if let Some(i) = stats
            .iter()
            .position(|s| ![STATUS_OK, STATUS_DIVERGED].contains(&V::status(s)))
        {
            return Err(GpuError::Device(format!(
                "instance {i} came back with status {} (STATUS_POISONED = {STATUS_POISONED}: the settle pipeline reached an averaging step); this is a vibromap bug, the results are refused",
                V::status(&stats[i])
            )));
        }
        if let Some(i) = stats.iter().position(V::loop_cut) {
            return Err(GpuError::Device(format!(
                "{} cut the kernel's loops short (instance {i}): its per-invocation loop limit was reached; lower the steps per dispatch (GpuEngine::set_max_steps_per_dispatch)",
                self.adapter_name()
            )));
        }
        Ok(Output {
            stats,
            state: states,
        })
    }

    /// Workgroup grid covering n instances: (x, y) with x ≤ the per-dimension limit.
    fn grid(&self, n: u32) -> (u32, u32) {
        let groups = n.div_ceil(WORKGROUP_SIZE);
        let dim = self.workgroups_per_dimension();
        let x = groups.min(dim).max(1);
        (x, groups.div_ceil(x).max(1))
    }

    fn upload<V: Variant>(
        &self,
        part: &[GpuInstance],
        plan: &Plan,
        layers_total: usize,
        unfinished: &wgpu::Buffer,
    ) -> Result<Chunk, GpuError> {
        let n = part.len();
        let params: Vec<V::Params> = part.iter().map(V::params).collect();
        let words = state_len(layers_total);
        let mut state = vec![V::real(0.0); words * n];
        for (i, inst) in part.iter().enumerate() {
            let s = initial_state(&inst.params, plan.start, inst.omega_ss, inst.phi0);
            for (e, value) in gpu_layout::kernel_state(&s).into_iter().enumerate() {
                state[e * n + i] = V::real(value);
            }
        }
        let stats = vec![V::stats_init(); n];
        let usage_rw = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_SRC
            | wgpu::BufferUsages::COPY_DST;
        let params_buf = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("vibromap params"),
                contents: bytemuck::cast_slice(&params),
                usage: wgpu::BufferUsages::STORAGE,
            });
        let state_buf = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("vibromap state"),
                contents: bytemuck::cast_slice(&state),
                usage: usage_rw,
            });
        let stats_buf = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("vibromap stats"),
                contents: bytemuck::cast_slice(&stats),
                usage: usage_rw,
            });
        let run_buf = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("vibromap run"),
                contents: bytemuck::bytes_of(&V::run(plan, n as u32, 0, 0)),
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            });
        let bind_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("vibromap conveyor"),
            layout: &self.bind_group_layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: run_buf.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: params_buf.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: state_buf.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 3,
                    resource: stats_buf.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 4,
                    resource: unfinished.as_entire_binding(),
                },
            ],
        });
        Ok(Chunk {
            n: n as u32,
            run: run_buf,
            state: state_buf,
            stats: stats_buf,
            bind_group,
        })
    }

    /// Copy a storage buffer to a mappable one and read it.
    fn read_buffer<T: Pod>(&self, buffer: &wgpu::Buffer) -> Result<Vec<T>, GpuError> {
        let size = buffer.size();
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("vibromap readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("vibromap readback"),
            });
        encoder.copy_buffer_to_buffer(buffer, 0, &staging, 0, size);
        let index = self.queue.submit([encoder.finish()]);
        self.wait(index)?;
        self.map_read(&staging)
    }

    /// Map a MAP_READ buffer whose writes have been submitted, read it and unmap it.
    fn map_read<T: Pod>(&self, staging: &wgpu::Buffer) -> Result<Vec<T>, GpuError> {
        let (tx, rx) = mpsc::channel();
        staging.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| {
                GpuError::Device(one_line(&format!("waiting for the read-back failed: {e}")))
            })?;
        self.check_device()?;
        match rx.recv_timeout(Duration::from_secs(60)) {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                return Err(GpuError::Device(one_line(&format!(
                    "mapping the results failed: {e}"
                ))))
            }
            Err(_) => {
                return Err(GpuError::Device(
                    "mapping the results never completed".into(),
                ))
            }
        }
        let data = {
            let view = staging.get_mapped_range(..).map_err(|e| {
                GpuError::Device(one_line(&format!("reading the results failed: {e}")))
            })?;
            bytemuck::pod_collect_to_vec::<u8, T>(&view)
        };
        staging.unmap();
        Ok(data)
    }
}

fn poisoned() -> GpuError {
    GpuError::Device("a GPU engine lock was poisoned by a panic in another thread".into())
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
fn batch_shape(instances: &[GpuInstance]) -> Result<(u32, u32), GpuError> {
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

/// The kernel's sums finished by the CPU's code; the settle time is the detected steady state's
/// (Timing::settle_window, the kernel's `settle_push`) or the cap.
fn finish_all<V: Variant>(
    instances: &[GpuInstance],
    plan: &Plan,
    out: Output<V>,
) -> Vec<(Stats, SolverCounts)> {
    instances
        .iter()
        .zip(&out.stats)
        .map(|(inst, s)| {
            let stats = if V::status(s) == STATUS_DIVERGED {
                Stats::diverged()
            } else {
                let mut st = V::accumulator(s, plan.window as u64)
                    .finish(inst.params.gravity, SettleTolerance::default());
                st.settle_time = V::settle_end(s).unwrap_or(plan.n_settle) as f64 * plan.dt;
                st
            };
            (stats, V::counts(s))
        })
        .collect()
}

/// Instance `i` of a structure-of-arrays state buffer holding `n` instances.
fn unflatten_soa(raw: &[f64], n: usize, i: usize, layers_total: usize) -> State {
    let at = |e: usize| raw[e * n + i];
    let mut body = BodyState::default();
    for e in 0..6 {
        body.q[e] = at(e);
        body.v[e] = at(6 + e);
    }
    let l = layers_total;
    let feed = FeedState {
        eta: (0..l).map(|j| at(12 + j)).collect(),
        eta_dot: (0..l).map(|j| at(12 + l + j)).collect(),
        // The kernel does not integrate ξ (gpu_layout::state_len): NaN, so no one mistakes it
        // for a position.
        xi: vec![f64::NAN; l],
        xi_dot: (0..l).map(|j| at(12 + 2 * l + j)).collect(),
        reaction: std::array::from_fn(|r| at(12 + 3 * l + r)),
    };
    State { body, feed }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Conveyor;

    #[test]
    fn shader_source_has_the_shape_and_the_precision() {
        let s = shader_source(Precision::F64, 5, 4);
        assert!(s.contains("const N_COLUMNS: u32 = 5u;"));
        assert!(s.contains("alias real = f64;"));
        assert!(shader_source(Precision::F32, 3, 2).contains("alias real = f32;"));
    }

    #[test]
    fn soa_round_trip() {
        let c = Conveyor::new(&Params::default());
        let mut s = c.initial_state(140.0, 1.0);
        s.feed.eta[3] = 0.5;
        s.feed.xi_dot[19] = -2.0;
        let flat = gpu_layout::kernel_state(&s);
        assert_eq!(flat.len(), state_len(20));
        let n = 3;
        let mut raw = vec![0.0; flat.len() * n];
        for (e, v) in flat.iter().enumerate() {
            raw[e * n + 1] = *v;
        }
        let back = unflatten_soa(&raw, n, 1, 20);
        assert!(back.feed.xi.iter().all(|x| x.is_nan()), "ξ is not carried");
        let mut expected = s.clone();
        expected.feed.xi = back.feed.xi.clone();
        assert_eq!(back.body, expected.body);
        assert_eq!(back.feed.eta, expected.feed.eta);
        assert_eq!(back.feed.eta_dot, expected.feed.eta_dot);
        assert_eq!(back.feed.xi_dot, expected.feed.xi_dot);
        assert_eq!(back.feed.reaction, expected.feed.reaction);
    }
}
