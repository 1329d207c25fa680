//! `vibromap check`: run a sample of a study on the CPU reference and on the GPU and compare the
//! statistics point by point against the tolerance justified in docs/VALIDATION.md. An
//! ensemble's sample is whole points (all K runs of each), compared in distribution
//! (`output::attractor_match`): one start may land on different coexisting attractors on the two
//! engines, so its runs cannot be compared one by one.

use super::study::load_study;
use super::usage;
use crate::engine::agreement::Tolerance;
use crate::engine::gpu::{AdapterChoice, GpuEngine, GpuInstance, Precision, SolverCounts};
use crate::engine::Stats;
use crate::output::attractor_match::compare_in_distribution;
use crate::output::results::ResultRow;
use crate::study::compute::run::status;
use crate::study::{Instance, Study};
use rayon::prelude::*;
use serde::Serialize;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Study file (TOML); without one, the embedded quick study.
    pub file: Option<PathBuf>,
    /// Number of grid instances to compare (evenly spread over the grid); for an ensemble, the
    /// number of points, each with all its K runs.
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

/// All runs of `n` points spread evenly over the grid (all of them if n ≥ the points): the
/// sample of an ensemble, which is compared in distribution point by point.
pub fn sample_points(study: &Study, n: usize) -> Vec<Instance> {
    let k = study.replicas.max(1) as usize;
    let points = study.len() / k;
    let picked: Vec<usize> = if n >= points {
        (0..points).collect()
    } else {
        (0..n).map(|i| i * points / n).collect()
    };
    picked
        .into_iter()
        .flat_map(|p| (p * k..(p + 1) * k).map(|i| study.instance(i)))
        .collect()
}

pub fn run(a: Args) -> anyhow::Result<()> {
    // Both backends run the study's own protocol, steady-state detection included (the
    // kernel's `settle_push` is the CPU detector's twin); the table shows both settle times.
    let study = load_study(a.file.as_deref())?;
    let precision = a.precision.unwrap_or(study.precision);
    if a.sample == 0 {
        return Err(usage("`--sample`: must be at least 1"));
    }
    if study.design.has_shape_axis() {
        return Err(usage(format!(
            "`FILE`: the study varies the feed's shape ({}), which a GPU batch cannot; check one shape at a time (a study with the shape in `[params.feed]`)",
            study.design_keys().join(", ")
        )));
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
    let picked = if study.ensemble.is_some() {
        sample_points(&study, a.sample)
    } else {
        sample(&study, a.sample)
    };
    eprintln!(
        "checking {} instances{} of `{}`: CPU f64 vs {} {}",
        picked.len(),
        if study.ensemble.is_some() {
            format!(
                " ({} points × {} runs, in distribution)",
                picked.len() / study.replicas.max(1) as usize,
                study.replicas
            )
        } else {
            String::new()
        },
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
    if study.ensemble.is_some() {
        let rows_of = |stats: &[Stats]| -> Vec<ResultRow> {
            picked
                .iter()
                .zip(stats)
                .map(|(i, s)| study.result_row(i, s))
                .collect()
        };
        let c = compare_in_distribution(&rows_of(&cpu), &rows_of(&gpu_stats), tol)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        if a.json {
            println!(
                "{}",
                serde_json::to_string_pretty(
                    &serde_json::json!({ "precision": precision, "scheme": study.timing.scheme, "gpu_solver": solver, "in_distribution": c })
                )?
            );
        } else {
            print!("{}", c.disagreement_table());
            println!("{}", c.summary(precision.name()));
        }
        if !c.meets_target() {
            anyhow::bail!(
                "{} of {} points differ in distribution: {:.2} % agree, below the target {} %",
                c.points - c.agreeing,
                c.points,
                100.0 * c.fraction,
                100.0 * c.target
            );
        }
        return Ok(());
    }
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
                reason: verdict.err().map(|e| e.to_string()),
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
