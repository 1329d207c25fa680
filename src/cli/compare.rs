//! `vibromap compare A B`: compare two finished runs of the same study (typically an overnight
//! GPU run against a CPU run of it) row by row with the tolerance of `vibromap check`, and report
//! the fraction of points within it. Unlike `check` it simulates nothing. Runs of an ensemble
//! (`runs = K`) are compared point by point in distribution instead
//! (`output::attractor_match`): their starts may land on different coexisting attractors.

use super::usage;
use crate::engine::agreement::Tolerance;
use crate::engine::gpu::Precision;
use crate::engine::Stats;
use crate::output::attractor_match::compare_in_distribution;
use crate::output::results::{combined_points, read_results, ResultRow};
use crate::study::record::manifest::Manifest;
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Reference run: a study output directory or its results.csv (usually the CPU run).
    pub reference: PathBuf,
    /// Run to test against it: a study output directory or its results.csv.
    pub candidate: PathBuf,
    /// Tolerance to apply (default: f32 if either run's manifest says it ran in f32, on a GPU or
    /// on the CPU's f32 lanes, else f64).
    #[arg(long, value_enum)]
    pub tolerance: Option<Precision>,
    /// Smallest fraction of rows (of points, for an ensemble) that must agree for exit status 0
    /// [default: 1, or 0.99 for an ensemble, compared in distribution].
    #[arg(long)]
    pub min_fraction: Option<f64>,
    /// Compare operating points (replicas combined, their spread in the standard error) instead
    /// of single instances: where the feed has coexisting attractors, replicas of one point land
    /// on different ones and only the point's distribution is reproducible. An ensemble's points
    /// are always compared in distribution (their attractors and shares), with or without it.
    #[arg(long)]
    pub points: bool,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

fn results_path(p: &Path) -> PathBuf {
    if p.is_dir() {
        p.join("results.csv")
    } else {
        p.to_path_buf()
    }
}

/// The precision a run's manifest records (f32 for a GPU run in f32 or a CPU study on the f32
/// lanes), if there is a manifest.
fn manifest_precision(p: &Path) -> Option<Precision> {
    let dir = if p.is_dir() {
        p.to_path_buf()
    } else {
        p.parent()?.to_path_buf()
    };
    Manifest::load(&dir)
        .ok()
        .flatten()
        .map(|m| m.engine.precision)
}

#[derive(Debug, Serialize)]
struct Disagreement {
    index: usize,
    omega_ss: f64,
    feed_mass: f64,
    eccentricity: f64,
    replica: u32,
    reference_velocity: f64,
    candidate_velocity: f64,
    reason: String,
}

/// Summary of a comparison.
#[derive(Debug, Serialize)]
pub struct Comparison {
    pub rows: usize,
    pub agreeing: usize,
    pub fraction: f64,
    pub max_velocity_difference: f64,
    pub median_velocity_difference: f64,
    pub max_amp_y_relative_difference: f64,
    pub tolerance: Tolerance,
    disagreements: Vec<Disagreement>,
}

/// What is compared: one instance (a row of results.csv) or one operating point (its replicas
/// combined, index = the point's position, replica 0).
struct Entry {
    index: usize,
    omega_ss: f64,
    feed_mass: f64,
    eccentricity: f64,
    replica: u32,
    stats: Stats,
}

fn instances(rows: &[ResultRow]) -> Vec<Entry> {
    rows.iter()
        .map(|r| Entry {
            index: r.index,
            omega_ss: r.omega_ss,
            feed_mass: r.feed_mass,
            eccentricity: r.eccentricity,
            replica: r.replica,
            stats: r.stats(),
        })
        .collect()
}

fn points(rows: &[ResultRow]) -> Vec<Entry> {
    combined_points(rows)
        .into_iter()
        .enumerate()
        .map(
            |(index, ((omega_ss, feed_mass, eccentricity), _design, stats))| Entry {
                index,
                omega_ss,
                feed_mass,
                eccentricity,
                replica: 0,
                stats,
            },
        )
        .collect()
}

/// Compare two runs of one study, entry by entry.
fn compare_entries(
    reference: &[Entry],
    candidate: &[Entry],
    tol: Tolerance,
) -> Result<Comparison, String> {
    if reference.len() != candidate.len() {
        return Err(format!(
            "the runs have {} and {} rows: not the same study",
            reference.len(),
            candidate.len()
        ));
    }
    let mut agreeing = 0;
    let mut dv = Vec::with_capacity(reference.len());
    let mut max_amp = 0.0f64;
    let mut disagreements = Vec::new();
    for (a, b) in reference.iter().zip(candidate) {
        let same_point = a.index == b.index
            && a.replica == b.replica
            && a.omega_ss == b.omega_ss
            && a.feed_mass == b.feed_mass
            && a.eccentricity == b.eccentricity;
        if !same_point {
            return Err(format!(
                "row {} is a different instance in the two runs: not the same study",
                a.index
            ));
        }
        let (sa, sb) = (&a.stats, &b.stats);
        if !sa.diverged && !sb.diverged {
            dv.push((sa.velocity_mean - sb.velocity_mean).abs());
            max_amp = max_amp
                .max((sa.amp_y - sb.amp_y).abs() / sa.amp_y.abs().max(sb.amp_y.abs()).max(1e-12));
        }
        match tol.compare_outlier_proof(sa, sb) {
            Ok(()) => agreeing += 1,
            Err(reason) => disagreements.push(Disagreement {
                index: a.index,
                omega_ss: a.omega_ss,
                feed_mass: a.feed_mass,
                eccentricity: a.eccentricity,
                replica: a.replica,
                reference_velocity: sa.velocity_mean,
                candidate_velocity: sb.velocity_mean,
                reason: reason.to_string(),
            }),
        }
    }
    dv.sort_by(f64::total_cmp);
    let n = reference.len();
    Ok(Comparison {
        rows: n,
        agreeing,
        fraction: if n == 0 {
            1.0
        } else {
            agreeing as f64 / n as f64
        },
        max_velocity_difference: dv.last().copied().unwrap_or(0.0),
        median_velocity_difference: dv.get(dv.len() / 2).copied().unwrap_or(0.0),
        max_amp_y_relative_difference: max_amp,
        tolerance: tol,
        disagreements,
    })
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if let Some(f) = a.min_fraction {
        if !(0.0..=1.0).contains(&f) {
            return Err(usage(format!(
                "`--min-fraction`: must lie in [0, 1], got {f}"
            )));
        }
    }
    // Both maps verified against their records first: an edited table is not compared.
    for p in [&a.reference, &a.candidate] {
        let csv = results_path(p);
        let dir = csv.parent().map(Path::to_path_buf).unwrap_or_default();
        crate::study::record::verify::finished_map(&csv, &dir, "it is not compared")?;
    }
    // Two runs of one study only: by the fingerprints of the studies their manifests record.
    let study_of = |p: &Path| {
        let csv = results_path(p);
        let dir = csv.parent().map(Path::to_path_buf).unwrap_or_default();
        Manifest::load(&dir).ok().flatten().map(|m| m.study)
    };
    if let (Some(sa), Some(sb)) = (study_of(&a.reference), study_of(&a.candidate)) {
        let (fa, fb) = (
            crate::study::record::journal::fingerprint(&sa),
            crate::study::record::journal::fingerprint(&sb),
        );
        if fa != fb {
            return Err(usage(format!(
                "{} (study `{}`, fingerprint {fa}) and {} (study `{}`, fingerprint {fb}) are not the same study: their parameters or grids differ, so their rows are not two runs of the same instances; compare runs of one study file",
                a.reference.display(),
                sa.name,
                a.candidate.display(),
                sb.name
            )));
        }
    }
    let read = |p: &Path| {
        let csv = results_path(p);
        // A study file or another table given by mistake is named as such, not parsed as rows
        // of a results table with odd "design columns".
        let mut first = String::new();
        if let Ok(f) = std::fs::File::open(&csv) {
            use std::io::BufRead;
            let _ = std::io::BufReader::new(f).read_line(&mut first);
        }
        if csv.is_file() && !first.starts_with("index,omega_ss,") {
            return Err(usage(format!(
                "{} is not a results table (its first line is not results.csv's header `index,omega_ss,…`); give the directory of a finished study or merge, or its results.csv",
                csv.display()
            )));
        }
        Ok(read_results(&csv)?)
    };
    let (ra, rb) = (read(&a.reference)?, read(&a.candidate)?);
    if ra.is_empty() || rb.is_empty() {
        return Err(usage(format!(
            "nothing to compare: {} has {} rows and {} has {}; give the results of finished runs",
            a.reference.display(),
            ra.len(),
            a.candidate.display(),
            rb.len()
        )));
    }
    // Either manifest says whether the study is an ensemble (a loose results.csv has none; when
    // both have one, their fingerprints agree).
    let ensemble = [&a.reference, &a.candidate].iter().any(|p| {
        let csv = results_path(p);
        let dir = csv.parent().map(Path::to_path_buf).unwrap_or_default();
        Manifest::load(&dir)
            .ok()
            .flatten()
            .is_some_and(|m| m.study.ensemble.is_some())
    });
    let precision = a.tolerance.unwrap_or_else(|| {
        let f32_run = [&a.reference, &a.candidate]
            .iter()
            .any(|p| manifest_precision(p) == Some(Precision::F32));
        if f32_run {
            Precision::F32
        } else {
            Precision::F64
        }
    });
    if ensemble {
        return in_distribution(&a, &ra, &rb, precision);
    }
    let min_fraction = a.min_fraction.unwrap_or(1.0);
    let entries = if a.points { points } else { instances };
    let unit = if a.points { "points" } else { "rows" };
    let c = compare_entries(
        &entries(&ra),
        &entries(&rb),
        Tolerance::for_precision(precision),
    )
    .map_err(usage)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&c)?);
    } else {
        println!(
            "{} of {} {unit} agree ({:.2} %) under the {} tolerance; |Δv| median {:.2e}, max {:.2e} m/s; amp_y max relative difference {:.2} %",
            c.agreeing,
            c.rows,
            100.0 * c.fraction,
            precision.name(),
            c.median_velocity_difference,
            c.max_velocity_difference,
            100.0 * c.max_amp_y_relative_difference
        );
        for d in &c.disagreements {
            let replica = if a.points {
                String::new()
            } else {
                format!(", replica {}", d.replica)
            };
            println!(
                "  index {} (ω {} rad/s, {} kg, e {} m{replica}): {:+.5} vs {:+.5} m/s — {}",
                d.index,
                d.omega_ss,
                d.feed_mass,
                d.eccentricity,
                d.reference_velocity,
                d.candidate_velocity,
                d.reason
            );
        }
    }
    if c.fraction < min_fraction {
        anyhow::bail!(
            "{:.2} % of {unit} agree, fewer than --min-fraction {min_fraction}",
            100.0 * c.fraction
        );
    }
    Ok(())
}

/// An ensemble's two runs, point by point in distribution: the disagreeing points' attractors
/// and the summary; fails below `--min-fraction` (default the 99 % target).
fn in_distribution(
    a: &Args,
    ra: &[ResultRow],
    rb: &[ResultRow],
    precision: Precision,
) -> anyhow::Result<()> {
    let mut c =
        compare_in_distribution(ra, rb, Tolerance::for_precision(precision)).map_err(usage)?;
    if let Some(f) = a.min_fraction {
        c.target = f;
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&c)?);
    } else {
        print!("{}", c.disagreement_table());
        println!("{}", c.summary(precision.name()));
    }
    if !c.meets_target() {
        anyhow::bail!(
            "{:.2} % of points agree in distribution, fewer than the target {} %",
            100.0 * c.fraction,
            100.0 * c.target
        );
    }
    Ok(())
}
