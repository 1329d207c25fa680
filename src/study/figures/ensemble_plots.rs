//! An ensemble's figures in plots/, beside the velocity figures of its combined points: per
//! eccentricity the map of the direction certainty over (ω, feed mass) with the region below
//! [`CERTAIN_AT`] outlined (`certainty_map`), and per feed mass every run's velocity against ω
//! coloured by its attractor (`runs_by_attractor_m…`) and the main and second attractors' shares
//! of the runs with their Wilson intervals (`basin_shares_m…`). The names and wording the report's
//! Attractors section shares with them live here too.

use crate::output::attractors::{wilson, AttractorRow};
use crate::output::plot::{HeatMap, LinePlot, Series, SeriesStyle, VMarker};
use crate::output::results::PointRow;
use crate::study::figures::assemble::RunDot;
use crate::study::Study;
use std::path::{Path, PathBuf};

/// A point is taken as certain of its direction from this share of its runs conveying one way
/// (with fewer than 100 runs: all of them); the maps outline the points below it.
pub const CERTAIN_AT: f64 = 0.99;

/// The certainty's colour bar: the majority's share lies in [0.5, 1] by definition.
pub const CERTAINTY_RANGE: (f64, f64) = (0.5, 1.0);

/// The attractor classes the figures colour apart, by attractor id (0 the main one).
pub const CLASSES: [&str; 3] = ["main attractor", "second attractor", "other attractors"];

/// The class of an attractor id: 0 main, 1 second, 2 and above other.
pub fn class_of(attractor: u32) -> usize {
    (attractor as usize).min(CLASSES.len() - 1)
}

/// `_e0.086` when the study has several eccentricities, else nothing: the stems' axis suffix.
pub fn e_suffix(study: &Study, e: f64) -> String {
    if study.eccentricity.len() > 1 {
        format!("_e{e}")
    } else {
        String::new()
    }
}

/// The point of `points` at (ω, mass, e), by exact axis values (they are the study's own).
pub fn point_at(points: &[PointRow], w: f64, m: f64, e: f64) -> Option<&PointRow> {
    points
        .iter()
        .find(|p| p.omega_ss == w && p.feed_mass == m && p.eccentricity == e)
}

/// Attractor `id` of the point at (ω, mass, e).
pub fn attractor_at(
    rows: &[AttractorRow],
    w: f64,
    m: f64,
    e: f64,
    id: u32,
) -> Option<&AttractorRow> {
    rows.iter()
        .find(|a| a.omega_ss == w && a.feed_mass == m && a.eccentricity == e && a.attractor == id)
}

/// The runs the shares of a point are of (those that did not diverge), from its main attractor.
fn runs_counted(main: &AttractorRow) -> usize {
    (main.runs as f64 / main.share).round() as usize
}

/// The share of attractor `id` at a point, with its Wilson interval: where the point has no
/// such attractor, 0 with the interval of 0 runs out of those counted (how large a share its
/// runs could have missed).
pub fn share_of(rows: &[AttractorRow], w: f64, m: f64, e: f64, id: u32) -> Option<(f64, f64, f64)> {
    let main = attractor_at(rows, w, m, e, 0)?;
    Some(match attractor_at(rows, w, m, e, id) {
        Some(a) => (a.share, a.share_low, a.share_high),
        None => {
            let (lo, hi) = wilson(0, runs_counted(main));
            (0.0, lo, hi)
        }
    })
}

/// Write the ensemble figures of the view's study into `plots`; `record` receives each written
/// pair of paths.
pub fn write(
    plots: &Path,
    study: &Study,
    points: &[PointRow],
    attractors: &[AttractorRow],
    runs: &[RunDot],
    markers: &[VMarker],
    record: &mut dyn FnMut([PathBuf; 2]),
) -> anyhow::Result<()> {
    let zero = vec![(0.0, String::new())];
    for &e in &study.eccentricity {
        let suffix = e_suffix(study, e);
        let values: Vec<Vec<f64>> = study
            .feed_mass
            .iter()
            .map(|&m| {
                study
                    .omega
                    .iter()
                    .map(|&w| {
                        point_at(points, w, m, e)
                            .and_then(|p| p.ensemble)
                            .map_or(f64::NAN, |c| c.direction_certainty)
                    })
                    .collect()
            })
            .collect();
        if values.iter().flatten().any(|v| v.is_finite()) {
            record(
                HeatMap {
                    title: &format!(
                        "Direction certainty over (ω, feed mass), e = {e} m; black: {CERTAIN_AT}"
                    ),
                    x_label: "ω_ss (rad/s)",
                    y_label: "feed mass (kg)",
                    xs: &study.omega,
                    ys: &study.feed_mass,
                    values: &values,
                    colorbar_label: "share of runs conveying the majority's way",
                    zero_contour: true,
                    markers,
                    level_contours: &[],
                    centre: CERTAIN_AT,
                    range: Some(CERTAINTY_RANGE),
                }
                .write(&plots.join(format!("certainty_map{suffix}")))?,
            );
        }
        for &m in &study.feed_mass {
            let here: Vec<&RunDot> = runs
                .iter()
                .filter(|r| r.feed_mass == m && r.eccentricity == e)
                .collect();
            let diverged = here.iter().filter(|r| r.attractor.is_none()).count();
            let series: Vec<Series> = CLASSES
                .iter()
                .enumerate()
                .map(|(k, label)| {
                    let dots: Vec<(f64, f64)> = here
                        .iter()
                        .filter(|r| r.attractor.is_some_and(|a| class_of(a) == k))
                        .map(|r| (r.omega_ss, r.velocity))
                        .collect();
                    // An empty class keeps its place (its colour) but no legend entry.
                    let label = if dots.is_empty() { "" } else { label };
                    Series::new(label, dots, SeriesStyle::Points)
                })
                .collect();
            if series.iter().all(|s| s.points.is_empty()) {
                continue;
            }
            let not_drawn = if diverged > 0 {
                format!(" ({diverged} diverged runs not drawn)")
            } else {
                String::new()
            };
            record(
                LinePlot {
                    title: &format!("Every run's velocity by attractor, feed {m} kg{not_drawn}"),
                    x_label: "ω_ss (rad/s)",
                    y_label: "transport velocity (m/s)",
                    series: &series,
                    markers,
                    hlines: &zero,
                    ..Default::default()
                }
                .write(&plots.join(format!("runs_by_attractor_m{m}{suffix}")))?,
            );
            let shares: Vec<Series> = [0u32, 1]
                .iter()
                .map(|&id| {
                    let (xy, bounds): (Vec<(f64, f64)>, Vec<(f64, f64)>) = study
                        .omega
                        .iter()
                        .filter_map(|&w| {
                            share_of(attractors, w, m, e, id).map(|(s, lo, hi)| ((w, s), (lo, hi)))
                        })
                        .unzip();
                    Series::new(CLASSES[id as usize], xy, SeriesStyle::LineWithPoints)
                        .with_bounds(bounds)
                })
                .collect();
            if shares[0].points.is_empty() {
                continue;
            }
            record(
                LinePlot {
                    title: &format!(
                        "Basin shares of the runs, feed {m} kg (95 % Wilson intervals)"
                    ),
                    x_label: "ω_ss (rad/s)",
                    y_label: "share of the runs",
                    series: &shares,
                    markers,
                    hlines: &[(0.0, String::new()), (1.0, String::new())],
                    ..Default::default()
                }
                .write(&plots.join(format!("basin_shares_m{m}{suffix}")))?,
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attractor_ids_fall_into_three_classes() {
        assert_eq!([0, 1, 2, 7].map(class_of), [0, 1, 2, 2]);
    }
}
