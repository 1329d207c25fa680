//! The figures of a study with design axes, in place of the operating-space figures (which
//! would draw several machines as one curve): for each design key of a grid, the velocity map
//! over (ω_ss, key) per feed mass with its zero contour (the reversal) and the band threshold's
//! level sets; for every design key, the reversal frequency (simulated and linear FRF) and the
//! two band widths against the key, one series per feed mass (points only when the design is
//! sampled, since the other keys vary between points).

use crate::output::plot::{HeatMap, LinePlot, Series, SeriesStyle};
use crate::output::results::PointRow;
use crate::study::figures::designs::{self, MassMetrics};
use crate::study::{Sampling, Study};
use std::path::{Path, PathBuf};

/// A design key as it may stand in a file name (`eliminators.k_f2` → `eliminators-k_f2`).
pub fn file_key(key: &str) -> String {
    key.replace('.', "-")
}

/// Write the design figures into `plots`; `record` receives each written path.
pub fn write(
    plots: &Path,
    study: &Study,
    points: &[PointRow],
    record: &mut dyn FnMut([PathBuf; 2]),
) -> anyhow::Result<()> {
    let threshold = designs::threshold_of(study);
    let grid = study.design.sampling == Sampling::Grid;
    let multi_e = study.eccentricity.len() > 1;
    let metrics = if designs::applies(study) {
        designs::metrics(study, points, threshold)
    } else {
        Vec::new()
    };
    for (k, key) in study.design.keys.iter().enumerate() {
        let mut values: Vec<f64> = study.design.points.iter().map(|p| p[k]).collect();
        values.sort_by(f64::total_cmp);
        values.dedup();
        if values.len() < 2 {
            continue;
        }
        if grid && study.omega.len() >= 2 {
            // The slice with every other design key at its first value.
            let first: Vec<f64> = study.design.points[0].clone();
            let on_slice = |p: &PointRow| {
                p.design
                    .iter()
                    .enumerate()
                    .all(|(j, v)| j == k || *v == first[j])
            };
            let others: Vec<String> = study
                .design
                .keys
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != k)
                .map(|(j, key)| format!("{key} = {}", first[j]))
                .collect();
            for &e in &study.eccentricity {
                for &m in &study.feed_mass {
                    let cells: Vec<Vec<f64>> = values
                        .iter()
                        .map(|&d| {
                            study
                                .omega
                                .iter()
                                .map(|&w| {
                                    points
                                        .iter()
                                        .find(|p| {
                                            p.omega_ss == w
                                                && p.feed_mass == m
                                                && p.eccentricity == e
                                                && p.design[k] == d
                                                && on_slice(p)
                                        })
                                        .map_or(f64::NAN, |p| p.velocity_mean)
                                })
                                .collect()
                        })
                        .collect();
                    let mut title = format!("Transport velocity over (ω, {key}), {m} kg");
                    if multi_e {
                        title += &format!(", e = {e} m");
                    }
                    if !others.is_empty() {
                        title += &format!(" ({})", others.join(", "));
                    }
                    let e_suffix = if multi_e {
                        format!("_e{e}")
                    } else {
                        String::new()
                    };
                    record(
                        HeatMap {
                            title: &title,
                            x_label: "ω_ss (rad/s)",
                            y_label: key,
                            xs: &study.omega,
                            ys: &values,
                            values: &cells,
                            colorbar_label: &format!(
                                "velocity (m/s); thin lines: ±{threshold} m/s"
                            ),
                            zero_contour: true,
                            level_contours: &[threshold, -threshold],
                            ..Default::default()
                        }
                        .write(&plots.join(format!(
                            "design_velocity_map_{}_m{m}{e_suffix}",
                            file_key(key)
                        )))?,
                    );
                }
            }
        }
        if metrics.is_empty() {
            continue;
        }
        let style = if grid {
            SeriesStyle::LineWithPoints
        } else {
            SeriesStyle::Points
        };
        let series_of = |what: &dyn Fn(&MassMetrics) -> Option<f64>, name: &str| -> Vec<Series> {
            let mut out = Vec::new();
            for &e in &study.eccentricity {
                for &m in &study.feed_mass {
                    let mut pts: Vec<(f64, f64)> = metrics
                        .iter()
                        .filter(|x| x.feed_mass == m && x.eccentricity == e)
                        .map(|x| (x.design[k], what(x).unwrap_or(f64::NAN)))
                        .collect();
                    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                    let label = if multi_e {
                        format!("{name}, {m} kg, e = {e} m")
                    } else {
                        format!("{name}, {m} kg")
                    };
                    out.push(Series::new(label, pts, style));
                }
            }
            out
        };
        let mut reversal = series_of(&|x| x.reversal_omega, "map");
        // The linear model has no feed: its reversal and resonance are the same for every mass.
        let linear = |what: &dyn Fn(&MassMetrics) -> Option<f64>, name: &str| {
            let mut all = series_of(what, name);
            all.truncate(1);
            for s in &mut all {
                s.label = name.to_string();
            }
            all
        };
        reversal.extend(linear(&|x| x.frf_reversal_omega, "linear FRF"));
        reversal.extend(linear(&|x| Some(x.resonance_omega), "resonance (linear)"));
        record(
            LinePlot {
                title: &format!("Reversal frequency against {key} ({})", study.name),
                x_label: key,
                y_label: "ω_ss (rad/s)",
                series: &reversal,
                ..Default::default()
            }
            .write(&plots.join(format!("design_reversal_vs_{}", file_key(key))))?,
        );
        let width = |b: Option<designs::Band>| Some(b.map_or(0.0, |b| b.width()));
        let mut bands = series_of(&|x| width(x.right), "right band");
        bands.extend(series_of(&|x| width(x.left), "left band"));
        record(
            LinePlot {
                title: &format!("Operating band widths (|v| ≥ {threshold} m/s) against {key}"),
                x_label: key,
                y_label: "band width (rad/s)",
                series: &bands,
                ..Default::default()
            }
            .write(&plots.join(format!("design_bands_vs_{}", file_key(key))))?,
        );
    }
    Ok(())
}
