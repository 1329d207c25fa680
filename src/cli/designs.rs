//! `vibromap designs`: the design metrics of a finished study (or merge) recomputed, e.g. with
//! another band threshold, without running anything again. The tables themselves are
//! `study::figures::designs`'; this module holds the arguments, the checks and the printout.

use super::usage;
use crate::output::results::{read_results_with_keys, write_atomic};
use crate::study::figures::designs;
use clap::Parser;
use std::path::PathBuf;

#[derive(Parser, Debug)]
pub struct Args {
    /// A finished study or merge directory (its results.csv is verified against the journal or
    /// merge record first).
    pub dir: PathBuf,
    /// |v| (m/s) from which a point belongs to an operating band [default: the study's
    /// `band_threshold`, else 0.1].
    #[arg(long, allow_hyphen_values = true)]
    pub threshold: Option<f64>,
    /// Folder for designs.csv and designs_by_mass.csv [default: DIR/designs].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let csv = a.dir.join("results.csv");
    let study = super::lookup::finished_study(&a.dir, "no design table is computed from it")?;
    if !designs::applies(&study) {
        return Err(usage(format!(
            "`DIR`: the study has {} value{} of ω_ss; the operating bands and the reversal need an `omega` axis of at least 3 values",
            study.omega.len(),
            if study.omega.len() == 1 { "" } else { "s" }
        )));
    }
    let threshold = a.threshold.unwrap_or(designs::threshold_of(&study));
    if !(threshold.is_finite() && threshold > 0.0) {
        return Err(usage(format!(
            "`--threshold`: must be a finite speed > 0 m/s, got {threshold}"
        )));
    }
    let (keys, rows) = read_results_with_keys(&csv)?;
    if keys != study.design_keys() {
        return Err(usage(format!(
            "`DIR`: results.csv has the design columns [{}], its manifest's study [{}]",
            keys.join(", "),
            study.design_keys().join(", ")
        )));
    }
    let points = crate::output::results::combine_points(&rows);
    let metrics = designs::metrics(&study, &points, threshold);
    let (per_design, by_mass) = designs::tables(&study, &metrics, threshold)?;
    let out = a.out.clone().unwrap_or_else(|| a.dir.join("designs"));
    crate::output::own::claim(&out, crate::output::own::OutputKind::Designs)?;
    std::fs::create_dir_all(&out)
        .map_err(|e| usage(format!("`--out`: cannot create {}: {e}", out.display())))?;
    write_atomic(&out.join("designs.csv"), &per_design)?;
    write_atomic(&out.join("designs_by_mass.csv"), &by_mass)?;
    let show = |x: Option<f64>| x.map_or("—".to_string(), |x| format!("{x:.2}"));
    println!(
        "band threshold {threshold} m/s; per design point, eccentricity and feed mass: reversal ω (FRF) · right band width · left band width · left band to resonance (rad/s)"
    );
    for m in &metrics {
        let design = study.design.describe(m.design_point);
        println!(
            "  {}e = {} m, m = {} kg: {} ({}) · {:.2} · {:.2} · {}",
            if design.is_empty() {
                String::new()
            } else {
                format!("{design}, ")
            },
            m.eccentricity,
            m.feed_mass,
            show(m.reversal_omega),
            show(m.frf_reversal_omega),
            m.right.map_or(0.0, |b| b.width()),
            m.left.map_or(0.0, |b| b.width()),
            show(m.left_margin_to_resonance()),
        );
    }
    println!("{}", out.join("designs.csv").display());
    println!("{}", out.join("designs_by_mass.csv").display());
    Ok(())
}
