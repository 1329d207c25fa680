//! `vibromap bench`: instance-steps per second of each available backend and precision over a
//! range of batch sizes, and the batch size where the throughput saturates, for the implicit
//! scheme (the default) and the explicit one, the protocol's two kinds of step measured apart:
//! `settle` steps (integration and the divergence test, no statistics) and `average` steps
//! (statistics included). One instance-step is one time step of one conveyor with the default
//! 5 × 4 feed at the scheme's default step.
//!
//! A GPU measurement's rate is the device's: the steps done between the first and the last
//! completed dispatch over the time between them, so neither the upload, the pipeline's first
//! use nor the read-back counts (the wall time including them is reported beside it). Every
//! measurement is written as it is made (`--json`: one JSON line each, flushed), naming the
//! adapter, its driver and its device type, so a run cut short keeps what it measured.

use super::usage;
use crate::engine::cpu::{
    default_dt, default_lanes, run_batch_f32, run_batch_lanes, CpuJob, RunSpec, Timing, F32_LANES,
};
use crate::engine::gpu::{AdapterChoice, GpuEngine, GpuInstance, Precision};
use crate::model::{Params, Scheme};
use serde::Serialize;
use std::io::Write;
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Only this backend.
    #[arg(long, value_enum)]
    pub backend: Option<BenchBackend>,
    /// Time budget per measurement (s).
    #[arg(long, default_value_t = 2.0)]
    pub seconds: f64,
    /// Largest GPU batch to try (batches go 1, 4, 16, … and end with this one).
    #[arg(long, default_value_t = 1 << 20)]
    pub max_batch: usize,
    /// Measure every batch up to --max-batch instead of stopping once the throughput saturates.
    #[arg(long)]
    pub all_batches: bool,
    /// Print one JSON object per measurement (JSON Lines, flushed as each is made) instead of a
    /// table.
    #[arg(long)]
    pub json: bool,
    /// Only this scheme (default: implicit and explicit).
    #[arg(long, value_enum)]
    pub scheme: Option<Scheme>,
    /// Only this kind of step (default: both, measured apart).
    #[arg(long, value_enum)]
    pub phase: Option<Phase>,
    /// Only this GPU precision (default: f32, and f64 where the adapter has it). With
    /// `--backend cpu`, `f32` measures the CPU's f32 lanes (eight instances per lane group,
    /// implicit scheme only) instead of its f64 ones.
    #[arg(long, value_enum)]
    pub precision: Option<Precision>,
    /// Use the GPU adapter whose name contains this (case-insensitive), e.g. `H100`.
    #[arg(long)]
    pub adapter: Option<String>,
    /// Accept a software adapter (llvmpipe/lavapipe) as the GPU.
    #[arg(long)]
    pub allow_software: bool,
    /// CPU lane width: 4 (lane groups, `engine::cpu::run_batch`, the default) or 1 (the scalar
    /// reference, one instance per task).
    #[arg(long)]
    pub cpu_lanes: Option<usize>,
    /// The GPU batches to measure, e.g. `4096,34000,68000,1000000` (instead of the ×4 ladder of
    /// `--max-batch`; every one is measured). 34 000 and 68 000 are one and two waves of an H100
    /// at 8 warps per SM: a ladder through them shows the occupancy.
    #[arg(long, value_delimiter = ',')]
    pub batches: Vec<usize>,
    /// The GPU kernel's counted loops: unrolled (the default on hardware adapters) or rolled
    /// (the default on software ones).
    #[arg(long, value_enum)]
    pub kernel: Option<KernelLoops>,
    /// Fix the codes the bench batch shares (scheme, drive, contact law, feed) as constants of
    /// the GPU kernel (`on`, what every run does) or read them per instance (`off`: the generic
    /// kernel a batch of mixed codes runs), to measure what the constants are worth.
    #[arg(long, value_enum, default_value_t = OnOff::On)]
    pub batch_constants: OnOff,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OnOff {
    On,
    Off,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum KernelLoops {
    Rolled,
    Unrolled,
}

/// The kernel's loop form, and `generic` where the batch constants are off.
fn kernel_name(g: &GpuEngine) -> String {
    let loops = if g.unrolled() { "unrolled" } else { "rolled" };
    if g.batch_constants() {
        loops.to_string()
    } else {
        format!("{loops} generic")
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BenchBackend {
    Cpu,
    Gpu,
}

/// The protocol's two kinds of step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Phase {
    /// Settling: integration and the divergence test, no statistics.
    Settle,
    /// Averaging: integration, divergence test and the statistics.
    Average,
}

impl Phase {
    pub fn name(self) -> &'static str {
        match self {
            Phase::Settle => "settle",
            Phase::Average => "average",
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Measurement {
    pub backend: String,
    pub precision: String,
    pub scheme: String,
    pub phase: String,
    pub batch: usize,
    /// Steps per instance of the measured run.
    pub steps: u64,
    /// Time the rate is computed over (GPU: between the first and last completed dispatch).
    pub seconds: f64,
    /// Instance-steps per second over `seconds`.
    pub instance_steps_per_s: f64,
    /// Wall time of the whole run, setup and read-back included.
    pub wall_s: f64,
    /// Instance-steps per second over `wall_s`.
    pub wall_instance_steps_per_s: f64,
    /// The adapter's name (CPU: the thread count).
    pub adapter: String,
    pub driver: String,
    pub device_type: String,
    /// The GPU kernel's loops (`rolled` or `unrolled`; empty for the CPU).
    pub kernel: String,
}

const OMEGA: f64 = 133.2;

/// The largest `--max-batch` (16 Mi instances; the GPU buffers of one batch must fit the device).
pub const MAX_BATCH: usize = 1 << 24;
/// Most steps per instance of one measurement (the kernel's step counters are 32-bit).
const MAX_STEPS: u64 = 100_000_000;

fn timing(scheme: Scheme, phase: Phase, steps: u64) -> Timing {
    let dt = default_dt(Params::default().feed.contact, scheme);
    let (t_settle, t_average) = match phase {
        // One averaging step: the protocol needs a window.
        Phase::Settle => (steps as f64 * dt, dt),
        Phase::Average => (0.0, steps as f64 * dt),
    };
    Timing {
        dt,
        t_settle,
        t_average,
        scheme,
        start: crate::linear::warm_start::Start::Rest,
        settle_window: 0.0,
        averaging: Default::default(),
    }
}

/// One timed run: the steps and seconds its rate is computed over, and its wall time.
#[derive(Debug, Clone, Copy)]
struct Timed {
    steps: u64,
    seconds: f64,
    /// Steps per instance of the whole run and its wall time.
    total: u64,
    wall: f64,
}

/// `lanes`: 1 or 4 (f64), or `F32_LANES` for the f32 lanes.
fn cpu_measure(scheme: Scheme, phase: Phase, batch: usize, steps: u64, lanes: usize) -> Timed {
    let p = Params::default();
    let t = timing(scheme, phase, steps);
    let total = t.total_steps();
    let spec = RunSpec::new(OMEGA, t);
    let jobs: Vec<CpuJob> = (0..batch)
        .map(|i| CpuJob {
            params: p.clone(),
            spec,
            phi0: i as f64 * 0.1,
            perturbation: None,
        })
        .collect();
    let started = Instant::now();
    let stats = if lanes == F32_LANES {
        run_batch_f32(&jobs, None)
    } else {
        run_batch_lanes(&jobs, lanes, None)
    };
    let v: Vec<f64> = stats.into_iter().map(|s| s.velocity_mean).collect();
    std::hint::black_box(v);
    let wall = started.elapsed().as_secs_f64();
    Timed {
        steps: total,
        seconds: wall,
        total,
        wall,
    }
}

fn gpu_measure(
    g: &GpuEngine,
    scheme: Scheme,
    phase: Phase,
    precision: Precision,
    batch: usize,
    steps: u64,
) -> anyhow::Result<Timed> {
    let inst: Vec<GpuInstance> = (0..batch)
        .map(|i| GpuInstance {
            params: Params::default(),
            omega_ss: OMEGA,
            phi0: i as f64 * 0.1,
            perturbation: None,
        })
        .collect();
    let t = timing(scheme, phase, steps);
    let total = t.total_steps();
    let mut first: Option<(Instant, u64)> = None;
    let mut last: Option<(Instant, u64)> = None;
    let started = Instant::now();
    // The settle phase's one averaging step runs in a dispatch of its own: it is left out.
    let upto = match phase {
        Phase::Settle => t.settle_steps(),
        Phase::Average => total,
    };
    g.run_protocol(&inst, &t, precision, &mut |done, _| {
        if done > upto {
            return;
        }
        let now = (Instant::now(), done);
        if first.is_none() {
            first = Some(now);
        } else {
            last = Some(now);
        }
    })
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    let wall = started.elapsed().as_secs_f64();
    Ok(match (first, last) {
        (Some((t0, s0)), Some((t1, s1))) if s1 > s0 && t1 > t0 => Timed {
            steps: s1 - s0,
            seconds: (t1 - t0).as_secs_f64(),
            total,
            wall,
        },
        // One dispatch: only the wall time is known.
        _ => Timed {
            steps: total,
            seconds: wall,
            total,
            wall,
        },
    })
}

/// Run `measure(steps)` once short to calibrate, then with the step count that fills `seconds`.
/// The probe shrinks with the batch (at least 16 steps), so no batch size makes a bound cross
/// another (the old `clamp(2000, 5e8 / batch)` panicked above 250 000 instances).
fn calibrated(
    seconds: f64,
    batch: usize,
    mut measure: impl FnMut(u64) -> anyhow::Result<Timed>,
) -> anyhow::Result<Timed> {
    let probe = ((1u64 << 20) / batch.max(1) as u64).clamp(16, 2000);
    let t = measure(probe)?;
    let steps = calibrated_steps(seconds, probe, t.wall);
    if steps <= probe * 2 {
        return Ok(t);
    }
    measure(steps)
}

/// Steps that fill `seconds` at the rate a probe of `probe` steps took `wall` seconds, within
/// [probe, MAX_STEPS].
fn calibrated_steps(seconds: f64, probe: u64, wall: f64) -> u64 {
    let steps = (seconds / wall.max(1e-6)) * probe as f64;
    if steps.is_finite() {
        steps.max(probe as f64).min(MAX_STEPS.max(probe) as f64) as u64
    } else {
        probe
    }
}

/// The batch sizes of the GPU ladder: 1, 4, 16, … below `max`, then `max`.
fn gpu_batches(max: usize) -> Vec<usize> {
    let mut v = Vec::new();
    let mut b = 1usize;
    while b < max {
        v.push(b);
        b = b.saturating_mul(4);
    }
    v.push(max);
    v
}

/// Writes each measurement as it is made: a JSON line on stdout (flushed) or a line on stderr.
struct Sink {
    json: bool,
    all: Vec<Measurement>,
}

impl Sink {
    fn say(&mut self, m: Measurement) -> anyhow::Result<()> {
        if self.json {
            let mut out = std::io::stdout().lock();
            writeln!(out, "{}", serde_json::to_string(&m)?)?;
            out.flush()?;
        } else {
            eprintln!(
                "{:>4} {:>4} {:>8} {:>7} batch {:>8}: {:.3e} instance-steps/s ({} steps in {:.2} s; wall {:.2} s) on {}",
                m.backend,
                m.precision,
                m.scheme,
                m.phase,
                m.batch,
                m.instance_steps_per_s,
                m.steps,
                m.seconds,
                m.wall_s,
                m.adapter
            );
        }
        self.all.push(m);
        Ok(())
    }
}

/// The longest time budget of one measurement: a bench of many batches runs many of them.
pub const MAX_SECONDS: f64 = 3600.0;

pub fn run(a: Args) -> anyhow::Result<()> {
    if !(a.seconds.is_finite() && a.seconds > 0.0 && a.seconds <= MAX_SECONDS) {
        return Err(usage(format!(
            "`--seconds`: must be a finite time > 0 s and at most {MAX_SECONDS} s (an hour per measurement), got {}",
            a.seconds
        )));
    }
    if let Some(&b) = a.batches.iter().find(|&&b| b == 0 || b > MAX_BATCH) {
        return Err(usage(format!(
            "`--batches`: each must be at least 1 and at most {MAX_BATCH} instances, got {b}"
        )));
    }
    if a.max_batch == 0 || a.max_batch > MAX_BATCH {
        return Err(usage(format!(
            "`--max-batch`: must be at least 1 and at most {MAX_BATCH} instances, got {}",
            a.max_batch
        )));
    }
    let schemes: Vec<Scheme> = match a.scheme {
        None => vec![Scheme::Implicit, Scheme::Explicit],
        Some(s @ (Scheme::Implicit | Scheme::Explicit)) => vec![s],
        Some(s) => {
            return Err(usage(format!(
                "`--scheme`: {} is for validation only and runs on the CPU only; bench measures implicit and explicit",
                s.name()
            )))
        }
    };
    if a.backend == Some(BenchBackend::Cpu) && a.adapter.is_some() {
        return Err(usage(
            "`--adapter` chooses the GPU; with `--backend cpu` drop it",
        ));
    }
    // `--precision f32` is the GPU's unless the CPU alone is measured: then its f32 lanes.
    let cpu_f32 = a.backend == Some(BenchBackend::Cpu) && a.precision == Some(Precision::F32);
    let phases: Vec<Phase> = match a.phase {
        None => vec![Phase::Settle, Phase::Average],
        Some(p) => vec![p],
    };
    // Open the GPU first: a refused adapter is named before minutes of CPU measurements.
    let gpu = if a.backend != Some(BenchBackend::Cpu) {
        let choice = AdapterChoice {
            name: a.adapter.clone(),
            allow_software: a.allow_software,
        };
        match GpuEngine::open(&choice) {
            Ok(mut g) => {
                g.set_batch_constants(a.batch_constants == OnOff::On);
                if let Some(k) = a.kernel {
                    g.set_unrolled_kernel(k == KernelLoops::Unrolled);
                    // llvmpipe's loop limit cuts the unrolled explicit step loop between 1000
                    // and 2000 steps per dispatch (docs/GPU.md).
                    if g.is_software() && g.unrolled() {
                        g.set_max_steps_per_dispatch(500);
                    }
                }
                Some(g)
            }
            Err(e) if a.backend == Some(BenchBackend::Gpu) || a.adapter.is_some() => {
                return Err(usage(format!("no GPU to benchmark: {e}")))
            }
            Err(e) => {
                eprintln!("warning: no GPU to benchmark ({e}); CPU figures only");
                None
            }
        }
    } else {
        None
    };
    let mut sink = Sink {
        json: a.json,
        all: Vec::new(),
    };
    if a.backend != Some(BenchBackend::Gpu) {
        let threads = rayon::current_num_threads();
        let lanes = if cpu_f32 {
            match a.cpu_lanes {
                None => F32_LANES,
                Some(l) if l == F32_LANES => l,
                Some(l) => return Err(usage(format!("`--cpu-lanes {l}` with `--precision f32`: the CPU's f32 lanes are groups of {F32_LANES} (the scalar reference is f64 only)"))),
            }
        } else {
            let lanes = a.cpu_lanes.unwrap_or_else(default_lanes);
            if lanes != 1 && lanes != 4 {
                return Err(usage(format!("`--cpu-lanes`: 1 or 4, got {lanes}")));
            }
            lanes
        };
        if cpu_f32 && a.scheme == Some(Scheme::Explicit) {
            return Err(usage(
                "`--precision f32` on the CPU: its f32 lanes run the implicit scheme only; use --scheme implicit",
            ));
        }
        let cpu_precision = if cpu_f32 { "f32" } else { "f64" };
        for &scheme in &schemes {
            if cpu_f32 && scheme != Scheme::Implicit {
                continue;
            }
            for &phase in &phases {
                let mut b = 1;
                while b <= 16 * threads {
                    let t = calibrated(a.seconds, b, |s| {
                        Ok(cpu_measure(scheme, phase, b, s, lanes))
                    })?;
                    sink.say(Measurement {
                        backend: "cpu".into(),
                        precision: cpu_precision.into(),
                        scheme: scheme.name().into(),
                        phase: phase.name().into(),
                        batch: b,
                        steps: t.steps,
                        seconds: t.seconds,
                        instance_steps_per_s: (b as u64 * t.steps) as f64 / t.seconds,
                        wall_s: t.wall,
                        wall_instance_steps_per_s: (b as u64 * t.total) as f64 / t.wall,
                        adapter: format!("{threads} CPU threads (rayon), {lanes} lanes"),
                        driver: "vibromap CPU reference".into(),
                        device_type: "cpu".into(),
                        kernel: String::new(),
                    })?;
                    b *= 2;
                }
            }
        }
    }
    if let Some(g) = &gpu {
        let info = g.adapter_info();
        let precisions: Vec<Precision> = match a.precision {
            Some(Precision::F64) if !g.supports_f64() => {
                return Err(usage(format!(
                    "`--precision f64`: {} has no SHADER_F64; use --precision f32",
                    info
                )))
            }
            Some(p) => vec![p],
            None if g.supports_f64() => vec![Precision::F32, Precision::F64],
            None => vec![Precision::F32],
        };
        let kernel = kernel_name(g);
        let ladder = if a.batches.is_empty() {
            gpu_batches(a.max_batch)
        } else {
            a.batches.clone()
        };
        let all_batches = a.all_batches || !a.batches.is_empty();
        for &precision in &precisions {
            for &scheme in &schemes {
                // Compile the pipelines outside the measurement; the first use (both pipelines
                // compiled, then 64 steps of one instance) is reported as phase `compile`: cold
                // or warm depending on the driver's shader cache.
                let t = gpu_measure(g, scheme, Phase::Average, precision, 1, 64)?;
                sink.say(Measurement {
                    backend: "gpu".into(),
                    precision: precision.name().into(),
                    scheme: scheme.name().into(),
                    phase: "compile".into(),
                    batch: 1,
                    steps: t.total,
                    seconds: t.wall,
                    instance_steps_per_s: t.total as f64 / t.wall,
                    wall_s: t.wall,
                    wall_instance_steps_per_s: t.total as f64 / t.wall,
                    adapter: info.name.clone(),
                    driver: info.driver.clone(),
                    device_type: info.device_type.clone(),
                    kernel: kernel.clone(),
                })?;
                for &phase in &phases {
                    let mut best = 0.0f64;
                    for &b in &ladder {
                        let r = calibrated(a.seconds, b, |s| {
                            gpu_measure(g, scheme, phase, precision, b, s)
                        });
                        let t = match r {
                            Ok(t) => t,
                            Err(e) => {
                                eprintln!(
                                    "gpu {} {} {} batch {b}: {e}; stopping this series here",
                                    precision.name(),
                                    scheme.name(),
                                    phase.name()
                                );
                                break;
                            }
                        };
                        let rate = (b as u64 * t.steps) as f64 / t.seconds;
                        sink.say(Measurement {
                            backend: "gpu".into(),
                            precision: precision.name().into(),
                            scheme: scheme.name().into(),
                            phase: phase.name().into(),
                            batch: b,
                            steps: t.steps,
                            seconds: t.seconds,
                            instance_steps_per_s: rate,
                            wall_s: t.wall,
                            wall_instance_steps_per_s: (b as u64 * t.total) as f64 / t.wall,
                            adapter: info.name.clone(),
                            driver: info.driver.clone(),
                            device_type: info.device_type.clone(),
                            kernel: kernel.clone(),
                        })?;
                        // Past saturation a 4× larger batch gains little: stop at < 10 %.
                        if !all_batches && b >= 4096 && rate < 1.1 * best {
                            break;
                        }
                        best = best.max(rate);
                    }
                }
            }
        }
    }
    if !a.json {
        let out = &sink.all;
        println!("| backend | precision | scheme | phase | batch | instance-steps/s | wall instance-steps/s | adapter |");
        println!("|---|---|---|---|---|---|---|---|");
        for m in out {
            println!(
                "| {} | {} | {} | {}{} | {} | {:.3e} | {:.3e} | {} ({}, {}) |",
                m.backend,
                m.precision,
                m.scheme,
                m.phase,
                if m.kernel.is_empty() {
                    String::new()
                } else {
                    format!(" ({})", m.kernel)
                },
                m.batch,
                m.instance_steps_per_s,
                m.wall_instance_steps_per_s,
                m.adapter,
                m.driver,
                m.device_type
            );
        }
        for scheme in &schemes {
            for phase in &phases {
                for (backend, precision) in [
                    ("cpu", "f64"),
                    ("cpu", "f32"),
                    ("gpu", "f32"),
                    ("gpu", "f64"),
                ] {
                    if let Some(s) =
                        saturation(out, backend, precision, scheme.name(), phase.name())
                    {
                        println!("{backend} {precision} {} {}: saturates at batch {} ({:.3e} instance-steps/s, ≥ 90 % of the best)", scheme.name(), phase.name(), s.batch, s.instance_steps_per_s);
                    }
                }
            }
        }
    }
    Ok(())
}

/// The smallest batch reaching 90 % of the best throughput of a backend, precision, scheme and
/// phase.
pub fn saturation<'a>(
    all: &'a [Measurement],
    backend: &str,
    precision: &str,
    scheme: &str,
    phase: &str,
) -> Option<&'a Measurement> {
    let rows: Vec<&Measurement> = all
        .iter()
        .filter(|m| {
            m.backend == backend
                && m.precision == precision
                && m.scheme == scheme
                && m.phase == phase
        })
        .collect();
    let best = rows
        .iter()
        .map(|m| m.instance_steps_per_s)
        .fold(0.0, f64::max);
    rows.into_iter()
        .find(|m| m.instance_steps_per_s >= 0.9 * best)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_calibration_never_panics_and_stays_in_bounds() {
        for batch in [1usize, 2, 1000, 250_001, 262_144, 1 << 20, MAX_BATCH] {
            let probe = ((1u64 << 20) / batch as u64).clamp(16, 2000);
            for wall in [0.0, 1e-9, 1e-3, 1.0, 1e6, f64::INFINITY, f64::NAN] {
                let s = calibrated_steps(2.0, probe, wall);
                assert!(
                    s >= probe && s <= MAX_STEPS,
                    "batch {batch} wall {wall}: {s}"
                );
            }
        }
    }

    #[test]
    fn the_gpu_ladder_ends_at_the_largest_batch() {
        assert_eq!(gpu_batches(1), vec![1]);
        assert_eq!(gpu_batches(16), vec![1, 4, 16]);
        assert_eq!(gpu_batches(100), vec![1, 4, 16, 64, 100]);
        assert_eq!(*gpu_batches(MAX_BATCH).last().unwrap(), MAX_BATCH);
    }

    #[test]
    fn settle_and_average_phases_have_the_asked_steps() {
        let s = timing(Scheme::Implicit, Phase::Settle, 1000);
        assert_eq!(s.settle_steps(), 1000);
        assert_eq!(s.average_steps(), 1);
        let a = timing(Scheme::Implicit, Phase::Average, 1000);
        assert_eq!(a.settle_steps(), 0);
        assert_eq!(a.average_steps(), 1000);
    }
}
