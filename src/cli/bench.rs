//! `vibromap bench`: instance-steps per second of each available backend and precision over a
//! range of batch sizes, and the batch size where the throughput saturates, for the implicit
//! scheme (the default) and the explicit one. One instance-step is one time step of one conveyor
//! with the default 5 × 4 feed, statistics included, at the scheme's default step (the cost of a
//! step does not depend on its length, but the feed's motion, and so the implicit solve's passes,
//! do a little).

use super::usage;
use crate::engine::cpu::{default_dt, run_instance, RunSpec, Timing};
use crate::engine::gpu::{GpuEngine, GpuInstance, Precision};
use crate::model::{Params, Scheme};
use rayon::prelude::*;
use serde::Serialize;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Only this backend.
    #[arg(long, value_enum)]
    pub backend: Option<BenchBackend>,
    /// Time budget per measurement (s).
    #[arg(long, default_value_t = 2.0)]
    pub seconds: f64,
    /// Largest GPU batch to try.
    #[arg(long, default_value_t = 1 << 20)]
    pub max_batch: usize,
    /// Print one JSON list instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Only this scheme (default: implicit and explicit).
    #[arg(long, value_enum)]
    pub scheme: Option<Scheme>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BenchBackend {
    Cpu,
    Gpu,
}

#[derive(Debug, Clone, Serialize)]
pub struct Measurement {
    pub backend: String,
    pub precision: String,
    pub scheme: String,
    pub batch: usize,
    pub steps: u64,
    pub seconds: f64,
    pub instance_steps_per_s: f64,
    pub adapter: String,
}

const OMEGA: f64 = 133.2;

/// The largest `--max-batch` (16 Mi instances; the GPU buffers of one batch must fit the device).
pub const MAX_BATCH: usize = 1 << 24;

fn timing(scheme: Scheme, steps: u64) -> Timing {
    let dt = default_dt(Params::default().feed.contact, scheme);
    Timing {
        dt,
        t_settle: 0.0,
        t_average: steps as f64 * dt,
        scheme,
        start: crate::linear::warm_start::Start::Rest,
        settle_window: 0.0,
    }
}

fn cpu_measure(scheme: Scheme, batch: usize, steps: u64) -> f64 {
    let p = Params::default();
    let spec = RunSpec::new(OMEGA, timing(scheme, steps));
    let t = std::time::Instant::now();
    let v: Vec<f64> = (0..batch)
        .into_par_iter()
        .map(|i| run_instance(&p, &spec, i as f64 * 0.1, None).velocity_mean)
        .collect();
    std::hint::black_box(v);
    t.elapsed().as_secs_f64()
}

fn gpu_measure(
    g: &GpuEngine,
    scheme: Scheme,
    precision: Precision,
    batch: usize,
    steps: u64,
) -> anyhow::Result<f64> {
    let inst: Vec<GpuInstance> = (0..batch)
        .map(|i| GpuInstance {
            params: Params::default(),
            omega_ss: OMEGA,
            phi0: i as f64 * 0.1,
        })
        .collect();
    let t = std::time::Instant::now();
    g.run_protocol(&inst, &timing(scheme, steps), precision, &mut |_, _| {})
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(t.elapsed().as_secs_f64())
}

/// Run `measure(steps)` once short to calibrate, then with the step count that fills `seconds`.
fn calibrated(
    seconds: f64,
    batch: usize,
    mut measure: impl FnMut(u64) -> anyhow::Result<f64>,
) -> anyhow::Result<(u64, f64)> {
    let probe = 2_000u64;
    let t = measure(probe)?.max(1e-6);
    let steps = ((seconds / t) * probe as f64)
        .clamp(probe as f64, 5e8 / batch as f64)
        .max(probe as f64) as u64;
    if steps <= probe * 2 {
        return Ok((probe, t));
    }
    Ok((steps, measure(steps)?))
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if !(a.seconds.is_finite() && a.seconds > 0.0) {
        return Err(usage(format!(
            "`--seconds`: must be a finite time > 0 s, got {}",
            a.seconds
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
    let mut out: Vec<Measurement> = Vec::new();
    let mut say = |m: Measurement, json: bool| {
        if !json {
            eprintln!(
                "{:>4} {:>4} {:>8} batch {:>8}: {:.3e} instance-steps/s ({} steps in {:.2} s)",
                m.backend,
                m.precision,
                m.scheme,
                m.batch,
                m.instance_steps_per_s,
                m.steps,
                m.seconds
            );
        }
        out.push(m);
    };
    if a.backend != Some(BenchBackend::Gpu) {
        let threads = rayon::current_num_threads();
        for &scheme in &schemes {
            let mut b = 1;
            while b <= 16 * threads {
                let (steps, secs) = calibrated(a.seconds, b, |s| Ok(cpu_measure(scheme, b, s)))?;
                say(
                    Measurement {
                        backend: "cpu".into(),
                        precision: "f64".into(),
                        scheme: scheme.name().into(),
                        batch: b,
                        steps,
                        seconds: secs,
                        instance_steps_per_s: (b as u64 * steps) as f64 / secs,
                        adapter: format!("{threads} threads"),
                    },
                    a.json,
                );
                b *= 2;
            }
        }
    }
    if a.backend != Some(BenchBackend::Cpu) {
        match GpuEngine::new() {
            Err(e) => {
                if a.backend == Some(BenchBackend::Gpu) {
                    return Err(usage(format!("no GPU to benchmark: {e}")));
                }
                eprintln!("warning: no GPU to benchmark ({e}); CPU figures only");
            }
            Ok(g) => {
                let mut precisions = vec![Precision::F32];
                if g.supports_f64() {
                    precisions.push(Precision::F64);
                }
                for (precision, scheme) in precisions
                    .iter()
                    .flat_map(|&p| schemes.iter().map(move |&s| (p, s)))
                {
                    // Compile the pipeline outside the measurement.
                    gpu_measure(&g, scheme, precision, 1, 64)?;
                    let mut b = 1usize;
                    let mut best = 0.0f64;
                    while b <= a.max_batch {
                        let r =
                            calibrated(a.seconds, b, |s| gpu_measure(&g, scheme, precision, b, s));
                        let (steps, secs) = match r {
                            Ok(v) => v,
                            Err(e) => {
                                eprintln!("batch {b}: {e}; stopping here");
                                break;
                            }
                        };
                        let rate = (b as u64 * steps) as f64 / secs;
                        say(
                            Measurement {
                                backend: "gpu".into(),
                                precision: precision.name().into(),
                                scheme: scheme.name().into(),
                                batch: b,
                                steps,
                                seconds: secs,
                                instance_steps_per_s: rate,
                                adapter: g.adapter_name(),
                            },
                            a.json,
                        );
                        // Past saturation a 4× larger batch gains little; stop once two in a row gain < 10 %.
                        if b >= 4096 && rate < 1.1 * best {
                            break;
                        }
                        best = best.max(rate);
                        b *= 4;
                    }
                }
            }
        }
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!("| backend | precision | scheme | batch | instance-steps/s | adapter |");
        println!("|---|---|---|---|---|---|");
        for m in &out {
            println!(
                "| {} | {} | {} | {} | {:.3e} | {} |",
                m.backend, m.precision, m.scheme, m.batch, m.instance_steps_per_s, m.adapter
            );
        }
        for scheme in &schemes {
            for (backend, precision) in [("cpu", "f64"), ("gpu", "f32"), ("gpu", "f64")] {
                if let Some(s) = saturation(&out, backend, precision, scheme.name()) {
                    println!("{backend} {precision} {}: saturates at batch {} ({:.3e} instance-steps/s, ≥ 90 % of the best)", scheme.name(), s.batch, s.instance_steps_per_s);
                }
            }
        }
    }
    Ok(())
}

/// The smallest batch reaching 90 % of the best throughput of a backend, precision and scheme.
pub fn saturation<'a>(
    all: &'a [Measurement],
    backend: &str,
    precision: &str,
    scheme: &str,
) -> Option<&'a Measurement> {
    let rows: Vec<&Measurement> = all
        .iter()
        .filter(|m| m.backend == backend && m.precision == precision && m.scheme == scheme)
        .collect();
    let best = rows
        .iter()
        .map(|m| m.instance_steps_per_s)
        .fold(0.0, f64::max);
    rows.into_iter()
        .find(|m| m.instance_steps_per_s >= 0.9 * best)
}
