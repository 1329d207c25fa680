//! `vibromap study`: run a parameter study and write results.csv, points.csv, manifest.json and
//! plots into the output directory.

use super::usage;
use crate::engine::gpu::Precision;
use crate::output::results::{combine_points, csv_bytes, write_atomic, ResultRow, RESULT_COLUMNS};
use crate::study::run::{choose_engine, run_instances, EngineInfo};
use crate::study::{Backend, Study, EMBEDDED_QUICK_STUDY};
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Study file (TOML); without one, the embedded quick study (studies/quick.toml) runs.
    pub file: Option<PathBuf>,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Override the study's backend.
    #[arg(long, value_enum)]
    pub backend: Option<Backend>,
    /// Override the study's GPU precision.
    #[arg(long, value_enum)]
    pub precision: Option<Precision>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// The manifest written next to the results.
#[derive(Debug, Serialize)]
pub struct Manifest<'a> {
    pub program: &'static str,
    pub version: &'static str,
    pub study: &'a Study,
    pub instances: usize,
    pub engine: EngineInfo,
    pub wall_time_s: f64,
    pub instance_steps: u64,
    pub instance_steps_per_s: f64,
    pub status_counts: std::collections::BTreeMap<String, usize>,
    pub files: Vec<String>,
}

pub fn load_study(file: Option<&Path>) -> anyhow::Result<Study> {
    match file {
        Some(p) => Study::from_file(p).map_err(usage),
        None => Study::from_toml_str(EMBEDDED_QUICK_STUDY, "quick").map_err(usage),
    }
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let mut study = load_study(a.file.as_deref())?;
    if let Some(b) = a.backend {
        study.backend = b;
    }
    if let Some(p) = a.precision {
        study.precision = p;
    }
    std::fs::create_dir_all(&a.out).map_err(|e| usage(format!("`--out`: cannot create {}: {e}", a.out.display())))?;
    let (engine, fallback) = choose_engine(study.backend, study.precision).map_err(usage)?;
    let info = engine.info(study.precision, fallback);
    let instances = study.instances();
    let total = study.total_steps();
    eprintln!(
        "study `{}`: {} instances × {} steps on {} ({}, {:?})",
        study.name,
        instances.len(),
        study.timing.total_steps(),
        info.backend,
        info.adapter,
        info.precision
    );
    let bar = if a.quiet { ProgressBar::hidden() } else { ProgressBar::new(total) };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {percent:>3}% {msg} ETA {eta}")
            .unwrap()
            .progress_chars("=> "),
    );
    // Finished rows go to a partial file as each chunk completes, so an interrupted run keeps them.
    let partial_path = a.out.join("results.partial.csv");
    let mut partial = std::fs::File::create(&partial_path).map_err(|e| usage(format!("`--out`: cannot write into {}: {e}", a.out.display())))?;
    writeln!(partial, "{}", RESULT_COLUMNS.join(","))?;
    let started = std::time::Instant::now();
    let mut rows: Vec<ResultRow> = Vec::with_capacity(instances.len());
    let progress = |steps: u64| bar.inc(steps);
    run_instances(&study, &engine, study.precision, &instances, &progress, &mut |chunk, stats| {
        let new: Vec<ResultRow> = chunk.iter().zip(stats).map(|(i, s)| ResultRow::new(i, s)).collect();
        let bytes = csv_bytes(&new)?;
        // Skip the header line csv_bytes writes.
        let body = bytes.iter().position(|&b| b == b'\n').map(|p| &bytes[p + 1..]).unwrap_or(&[]);
        partial.write_all(body)?;
        partial.flush()?;
        rows.extend(new);
        Ok(())
    })?;
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    drop(partial);
    let files = write_outputs(&a.out, &study, &rows, info, wall, total)?;
    let _ = std::fs::remove_file(&partial_path);
    let counts = count_status(&rows);
    eprintln!(
        "done in {wall:.1} s ({:.3e} instance-steps/s): {}",
        total as f64 / wall,
        counts.iter().map(|(k, v)| format!("{v} {k}")).collect::<Vec<_>>().join(", ")
    );
    for f in files {
        println!("{}", a.out.join(f).display());
    }
    Ok(())
}

pub fn count_status(rows: &[ResultRow]) -> std::collections::BTreeMap<String, usize> {
    let mut m = std::collections::BTreeMap::new();
    for r in rows {
        *m.entry(r.status.clone()).or_insert(0) += 1;
    }
    m
}

/// results.csv, points.csv, plots and manifest.json (last, so its presence means a complete run).
pub fn write_outputs(dir: &Path, study: &Study, rows: &[ResultRow], engine: EngineInfo, wall: f64, steps: u64) -> anyhow::Result<Vec<String>> {
    let mut files = vec!["results.csv".to_string(), "points.csv".to_string()];
    write_atomic(&dir.join("results.csv"), &csv_bytes(rows)?)?;
    let points = combine_points(rows);
    write_atomic(&dir.join("points.csv"), &csv_bytes(&points)?)?;
    files.extend(crate::output::study_plots::write(dir, study, &points).context("writing plots")?);
    files.push("manifest.json".into());
    let manifest = Manifest {
        program: "vibromap",
        version: env!("CARGO_PKG_VERSION"),
        study,
        instances: rows.len(),
        engine,
        wall_time_s: wall,
        instance_steps: steps,
        instance_steps_per_s: steps as f64 / wall.max(1e-9),
        status_counts: count_status(rows),
        files: files.clone(),
    };
    write_atomic(&dir.join("manifest.json"), serde_json::to_string_pretty(&manifest)?.as_bytes())?;
    Ok(files)
}
