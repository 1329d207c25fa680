//! The figures of a study run (moved from output/study_plots.rs: they read the `Study`, so they
//! belong to the study layer): velocity against ω with one line per feed mass (the paper's Fig. 9),
//! a heat map of velocity over (ω, feed mass) with its zero contour, and, for an eccentricity
//! axis, velocity against ω per eccentricity; an ensemble adds its attractor figures
//! ([`crate::study::figures::ensemble_plots`]). Natural and tuned frequencies inside the ω range
//! are marked.

use crate::linear::modes::modal_report;
use crate::output::own::{is_figure, no_dirs, Owned};
use crate::output::plot::{HeatMap, LinePlot, Series, SeriesStyle, VMarker};
use crate::output::results::PointRow;
use crate::study::figures::assemble::View;
use crate::study::Study;
use std::path::Path;

/// Natural frequencies of the empty machine and the tuned frequencies that fall in [lo, hi].
pub fn frequency_markers(study: &Study, lo: f64, hi: f64) -> Vec<VMarker> {
    let report = modal_report(&study.params);
    let mut m: Vec<VMarker> = report
        .full
        .iter()
        .map(|mode| VMarker::new(mode.omega, format!("ω = {:.1}", mode.omega)))
        .collect();
    m.push(VMarker::new(
        report.tuned[0],
        format!("tuned 1: {:.1}", report.tuned[0]),
    ));
    m.push(VMarker::new(
        report.tuned[1],
        format!("tuned 2: {:.1}", report.tuned[1]),
    ));
    m.retain(|v| v.x >= lo && v.x <= hi);
    m
}

fn same(a: f64, b: f64) -> bool {
    a == b
}

/// Write every plot the view's axes allow into `dir/plots/`; returns the paths relative to `dir`.
pub fn write(dir: &Path, view: &View) -> anyhow::Result<Vec<String>> {
    let (study, points) = (&view.study, &view.points[..]);
    let plots = dir.join("plots");
    std::fs::create_dir_all(&plots)?;
    let mut files = Vec::new();
    let lo = study.omega.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = study
        .omega
        .iter()
        .cloned()
        .fold(f64::NEG_INFINITY, f64::max);
    let markers = frequency_markers(study, lo, hi);
    let zero = vec![(0.0, String::new())];
    let mut record = |paths: [std::path::PathBuf; 2]| {
        for p in paths {
            if let Ok(rel) = p.strip_prefix(dir) {
                files.push(rel.to_string_lossy().into_owned());
            }
        }
    };
    if !study.design.is_empty() {
        crate::study::figures::design_plots::write(&plots, study, points, &mut record)?;
        return Ok(files);
    }
    if study.omega.len() < 2 {
        return Ok(files);
    }
    let multi_e = study.eccentricity.len() > 1;
    for &e in &study.eccentricity {
        let suffix = if multi_e {
            format!("_e{e}")
        } else {
            String::new()
        };
        let series: Vec<Series> = study
            .feed_mass
            .iter()
            .map(|&m| velocity_series(points, m, e, format!("{m} kg")))
            .collect();
        if series
            .iter()
            .any(|s| s.points.iter().any(|(_, y)| y.is_finite()))
        {
            record(
                LinePlot {
                    title: &format!("Transport velocity, e = {e} m ({})", study.name),
                    x_label: "ω_ss (rad/s)",
                    y_label: "transport velocity (m/s)",
                    series: &series,
                    markers: &markers,
                    hlines: &zero,
                    ..Default::default()
                }
                .write(&plots.join(format!("velocity_vs_omega{suffix}")))?,
            );
        }
        if study.feed_mass.len() > 1 {
            let values: Vec<Vec<f64>> = study
                .feed_mass
                .iter()
                .map(|&m| {
                    study
                        .omega
                        .iter()
                        .map(|&w| {
                            points
                                .iter()
                                .find(|p| {
                                    same(p.omega_ss, w)
                                        && same(p.feed_mass, m)
                                        && same(p.eccentricity, e)
                                })
                                .map_or(f64::NAN, |p| p.velocity_mean)
                        })
                        .collect()
                })
                .collect();
            record(
                HeatMap {
                    title: &format!("Transport velocity over (ω, feed mass), e = {e} m"),
                    x_label: "ω_ss (rad/s)",
                    y_label: "feed mass (kg)",
                    xs: &study.omega,
                    ys: &study.feed_mass,
                    values: &values,
                    colorbar_label: "velocity (m/s)",
                    zero_contour: true,
                    markers: &markers,
                    level_contours: &[],
                    ..Default::default()
                }
                .write(&plots.join(format!("velocity_map{suffix}")))?,
            );
        }
    }
    if multi_e {
        for &m in &study.feed_mass {
            let series: Vec<Series> = study
                .eccentricity
                .iter()
                .map(|&e| velocity_series(points, m, e, format!("e = {e} m")))
                .collect();
            record(
                LinePlot {
                    title: &format!("Transport velocity by eccentricity, feed {m} kg"),
                    x_label: "ω_ss (rad/s)",
                    y_label: "transport velocity (m/s)",
                    series: &series,
                    markers: &markers,
                    hlines: &zero,
                    ..Default::default()
                }
                .write(&plots.join(format!("velocity_by_eccentricity_m{m}")))?,
            );
        }
    }
    if study.ensemble.is_some() {
        crate::study::figures::ensemble_plots::write(
            &plots,
            study,
            points,
            &view.attractors,
            &view.runs,
            &markers,
            &mut record,
        )?;
    }
    Ok(files)
}

/// Velocity against ω_ss, with batch-means error bars, of the points at feed mass `m` and
/// eccentricity `e`.
fn velocity_series(points: &[PointRow], m: f64, e: f64, label: String) -> Series {
    let rows: Vec<&PointRow> = points
        .iter()
        .filter(|p| same(p.feed_mass, m) && same(p.eccentricity, e))
        .collect();
    Series::new(
        label,
        rows.iter().map(|p| (p.omega_ss, p.velocity_mean)).collect(),
        SeriesStyle::LineWithPoints,
    )
    .with_errors(rows.iter().map(|p| p.velocity_stderr).collect())
}

/// The plots `vibromap study` and `vibromap merge` write into `plots/`
/// ([`crate::study::figures::plots::write`]).
pub fn is_study_plot(name: &str) -> bool {
    let number = |n: &str| {
        !n.is_empty()
            && n.bytes().any(|b| b.is_ascii_digit())
            && n.bytes()
                .all(|b| b.is_ascii_digit() || b"+-.eE".contains(&b))
    };
    let axis_suffix = |rest: &str| rest.is_empty() || rest.strip_prefix("_e").is_some_and(number);
    // `10` or `10_e0.086`: a feed mass, and the eccentricity of a study with several.
    let mass_suffix = |rest: &str| match rest.split_once("_e") {
        Some((m, e)) => number(m) && number(e),
        None => number(rest),
    };
    is_figure(name, |s| {
        s.strip_prefix("velocity_vs_omega").is_some_and(axis_suffix)
            || s.strip_prefix("velocity_map").is_some_and(axis_suffix)
            || s.strip_prefix("certainty_map").is_some_and(axis_suffix)
            || ["runs_by_attractor_m", "basin_shares_m"]
                .iter()
                .any(|p| s.strip_prefix(p).is_some_and(mass_suffix))
            || s.strip_prefix("velocity_by_eccentricity_m")
                .is_some_and(number)
            || s.strip_prefix("design_").is_some_and(|rest| {
                ["velocity_map_", "reversal_vs_", "bands_vs_"]
                    .iter()
                    .any(|p| rest.strip_prefix(p).is_some_and(|k| !k.is_empty()))
            })
    })
}

/// `plots/`.
pub static PLOTS: Owned = Owned {
    files: is_study_plot,
    dirs: no_dirs,
};
