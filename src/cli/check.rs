//! `vibromap check`: run a sample of a study on the CPU reference and on the GPU and compare the
//! statistics point by point against the tolerance justified in docs/VALIDATION.md.

use super::study::load_study;
use super::usage;
use crate::engine::gpu::{AdapterChoice, GpuEngine, GpuInstance, Precision, SolverCounts};
use crate::engine::Stats;
use crate::study::run::status;
use crate::study::{Instance, Study};
use rayon::prelude::*;
use serde::Serialize;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Study file (TOML); without one, the embedded quick study.
    pub file: Option<PathBuf>,
    /// Number of grid instances to compare (evenly spread over the grid).
    #[arg(long, default_value_t = 8)]
    pub sample: usize,
    /// GPU precision to check (default: the study's).
    #[arg(long, value_enum)]
    pub precision: Option<Precision>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Use the GPU adapter whose name contains this (case-insensitive), e.g. `H100`. Without
    /// it the best adapter is taken, hardware before software; check compares against any
    /// adapter, a software one included, and names it.
    #[arg(long)]
    pub adapter: Option<String>,
}

/// Allowed difference between two backends' statistics of one instance. The trajectories of a
/// bouncing feed separate after a few thousand steps, so the two runs are two samples of the same
/// statistical steady state: their mean velocities differ by a few combined standard errors, plus
/// a floor for the bias of the reduced precision.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Tolerance {
    pub sigmas: f64,
    pub velocity_abs: f64,
    pub velocity_rel: f64,
    pub amplitude_rel: f64,
}

impl Tolerance {
    pub fn for_precision(p: Precision) -> Self {
        match p {
            Precision::F64 => Tolerance {
                sigmas: 4.0,
                velocity_abs: 2e-3,
                velocity_rel: 0.02,
                amplitude_rel: 0.10,
            },
            Precision::F32 => Tolerance {
                sigmas: 4.0,
                velocity_abs: 5e-3,
                velocity_rel: 0.03,
                amplitude_rel: 0.10,
            },
        }
    }

    pub fn velocity_allowed(&self, a: &Stats, b: &Stats) -> f64 {
        self.sigmas * (a.velocity_stderr.powi(2) + b.velocity_stderr.powi(2)).sqrt()
            + self.velocity_abs
            + self.velocity_rel * 0.5 * (a.velocity_mean.abs() + b.velocity_mean.abs())
    }

    /// Whether two runs of one instance agree; the reason when they do not.
    pub fn compare(&self, cpu: &Stats, gpu: &Stats) -> Result<(), String> {
        if cpu.diverged != gpu.diverged {
            return Err(format!(
                "diverged on {} only",
                if cpu.diverged { "the CPU" } else { "the GPU" }
            ));
        }
        if cpu.diverged {
            return Ok(());
        }
        let dv = (cpu.velocity_mean - gpu.velocity_mean).abs();
        let allowed = self.velocity_allowed(cpu, gpu);
        if !(dv <= allowed) {
            return Err(format!("velocity differs by {dv:.2e} m/s > {allowed:.2e}"));
        }
        for (name, a, b) in [
            ("amp_x", cpu.amp_x, gpu.amp_x),
            ("amp_y", cpu.amp_y, gpu.amp_y),
            ("elim2_amp", cpu.elim2_amp, gpu.elim2_amp),
        ] {
            let rel = (a - b).abs() / a.abs().max(b.abs()).max(1e-9);
            if !(rel <= self.amplitude_rel) {
                return Err(format!("{name} differs by {:.1} %", 100.0 * rel));
            }
        }
        Ok(())
    }
}

#[derive(Debug, Serialize)]
struct Row {
    index: usize,
    omega_ss: f64,
    feed_mass: f64,
    eccentricity: f64,
    replica: u32,
    cpu: Stats,
    gpu: Stats,
    allowed_velocity_difference: f64,
    ok: bool,
    reason: Option<String>,
}

/// `n` instances spread evenly over the grid (all of them if n ≥ the grid).
pub fn sample(study: &Study, n: usize) -> Vec<Instance> {
    let all = study.instances();
    if n >= all.len() {
        return all;
    }
    (0..n).map(|i| all[i * all.len() / n]).collect()
}

pub fn run(a: Args) -> anyhow::Result<()> {
    // Both backends run the study's own protocol, steady-state detection included (the
    // kernel's `settle_push` is the CPU detector's twin); the table shows both settle times.
    let study = load_study(a.file.as_deref())?;
    let precision = a.precision.unwrap_or(study.precision);
    if a.sample == 0 {
        return Err(usage("`--sample`: must be at least 1"));
    }
    let gpu = GpuEngine::open(&AdapterChoice {
        name: a.adapter.clone(),
        allow_software: true,
    })
    .map_err(|e| {
        usage(format!(
            "check needs a GPU adapter to compare against the CPU: {e}"
        ))
    })?;
    if precision == Precision::F64 && !gpu.supports_f64() {
        return Err(usage(format!(
            "{} has no SHADER_F64; use --precision f32",
            gpu.adapter_name()
        )));
    }
    let picked = sample(&study, a.sample);
    eprintln!(
        "checking {} instances of `{}`: CPU f64 vs {} {}",
        picked.len(),
        study.name,
        gpu.adapter_name(),
        precision.name()
    );
    let started = std::time::Instant::now();
    let cpu: Vec<Stats> = picked.par_iter().map(|i| study.run_on_cpu(i)).collect();
    eprintln!("CPU run: {:.1} s", started.elapsed().as_secs_f64());
    let gi: Vec<GpuInstance> = picked.iter().map(|i| study.gpu_instance(i)).collect();
    let started = std::time::Instant::now();
    let counted = gpu
        .run_protocol_counted(&gi, &study.timing, precision, &mut |_, _| {})
        .map_err(|e| anyhow::anyhow!("GPU run failed: {e}"))?;
    let solver = counted
        .iter()
        .fold(SolverCounts::default(), |a, (_, c)| a.merge(*c));
    eprintln!(
        "GPU run: {:.1} s, scheme {}{}",
        started.elapsed().as_secs_f64(),
        study.timing.scheme.name(),
        if solver.solves > 0 {
            format!(
                ", {} column solves, {:.2} active-set passes each, {} fallbacks to Gauss-Seidel",
                solver.solves,
                solver.passes as f64 / solver.solves as f64,
                solver.fallbacks
            )
        } else {
            String::new()
        }
    );
    let gpu_stats: Vec<Stats> = counted.into_iter().map(|(s, _)| s).collect();
    let tol = Tolerance::for_precision(precision);
    let rows: Vec<Row> = picked
        .iter()
        .zip(cpu)
        .zip(gpu_stats)
        .map(|((i, c), g)| {
            let verdict = tol.compare(&c, &g);
            Row {
                index: i.index,
                omega_ss: i.omega_ss,
                feed_mass: i.feed_mass,
                eccentricity: i.eccentricity,
                replica: i.replica,
                allowed_velocity_difference: tol.velocity_allowed(&c, &g),
                cpu: c,
                gpu: g,
                ok: verdict.is_ok(),
                reason: verdict.err(),
            }
        })
        .collect();
    let failed = rows.iter().filter(|r| !r.ok).count();
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(
                &serde_json::json!({ "precision": precision, "scheme": study.timing.scheme, "tolerance": tol, "gpu_solver": solver, "rows": rows, "failed": failed })
            )?
        );
    } else {
        println!("| index | ω_ss | feed (kg) | e (m) | v CPU (m/s) | v GPU (m/s) | |Δv| | allowed | amp_y CPU/GPU (mm) | settled CPU/GPU (s) | status CPU/GPU | verdict |");
        println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
        for r in &rows {
            println!(
                "| {} | {} | {} | {} | {:+.5} ± {:.5} | {:+.5} ± {:.5} | {:.2e} | {:.2e} | {:.4}/{:.4} | {:.2}/{:.2} | {}/{} | {} |",
                r.index,
                r.omega_ss,
                r.feed_mass,
                r.eccentricity,
                r.cpu.velocity_mean,
                r.cpu.velocity_stderr,
                r.gpu.velocity_mean,
                r.gpu.velocity_stderr,
                (r.cpu.velocity_mean - r.gpu.velocity_mean).abs(),
                r.allowed_velocity_difference,
                r.cpu.amp_y * 1e3,
                r.gpu.amp_y * 1e3,
                r.cpu.settle_time,
                r.gpu.settle_time,
                status(&r.cpu),
                status(&r.gpu),
                r.reason.as_deref().unwrap_or("ok")
            );
        }
        println!(
            "solver (GPU, all instances): {} column solves, {} active-set passes, {} fallbacks",
            solver.solves, solver.passes, solver.fallbacks
        );
        println!(
            "{} of {} points within tolerance",
            rows.len() - failed,
            rows.len()
        );
    }
    if failed > 0 {
        anyhow::bail!(
            "{failed} of {} points differ beyond the tolerance",
            rows.len()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats(v: f64, se: f64, amp_y: f64) -> Stats {
        let mut s = Stats::diverged();
        s.diverged = false;
        s.velocity_mean = v;
        s.velocity_stderr = se;
        s.amp_x = 1e-3;
        s.amp_y = amp_y;
        s.elim2_amp = 1e-2;
        s
    }

    #[test]
    fn the_tolerance_separates_noise_from_a_model_difference() {
        let t = Tolerance::for_precision(Precision::F64);
        let cpu = stats(0.180, 2e-4, 1.2e-3);
        assert!(
            t.compare(&cpu, &stats(0.181, 2e-4, 1.2e-3)).is_ok(),
            "within 4σ and the floor"
        );
        // 0.180 vs 0.198 is the size of the gap between the two contact laws (docs/VALIDATION.md).
        let err = t.compare(&cpu, &stats(0.198, 2e-4, 1.2e-3)).unwrap_err();
        assert!(err.contains("velocity differs"), "{err}");
        let err = t.compare(&cpu, &stats(0.180, 2e-4, 1.5e-3)).unwrap_err();
        assert!(err.contains("amp_y"), "{err}");
        assert!(
            t.compare(&cpu, &stats(-0.180, 2e-4, 1.2e-3)).is_err(),
            "a flipped sign is caught"
        );
    }

    #[test]
    fn divergence_on_one_backend_only_fails_and_f32_allows_more() {
        let t = Tolerance::for_precision(Precision::F64);
        let cpu = stats(0.1, 1e-4, 1e-3);
        assert!(t
            .compare(&cpu, &Stats::diverged())
            .unwrap_err()
            .contains("GPU"));
        assert!(t.compare(&Stats::diverged(), &Stats::diverged()).is_ok());
        let f32 = Tolerance::for_precision(Precision::F32);
        let gpu = stats(0.106, 1e-4, 1e-3);
        assert!(t.compare(&cpu, &gpu).is_err() && f32.compare(&cpu, &gpu).is_ok());
    }
}
