//! An ensemble's figures in plots/, beside the velocity figures of its combined points: per
//! eccentricity the map of the direction certainty over (ω, feed mass) with the region below
//! [`CERTAIN_AT`] outlined (`certainty_map`), and per feed mass every run's velocity against ω
//! coloured by its attractor (`runs_by_attractor_m…`) and the main and second attractors' shares
//! of the runs with their Wilson intervals (`basin_shares_m…`). The runs figures draw each branch
//! (`output::branches`) as a grey line through its attractors' mean velocities, so a reader can
//! follow a motion along ω through the dots. The names and wording the report's Attractors
//! section shares with them live here too.

use crate::output::attractors::{wilson, AttractorRow};
use crate::output::plot::{HeatMap, LinePlot, Series, SeriesStyle, VMarker, PALETTE};
use crate::output::results::PointRow;
use crate::study::figures::assemble::RunDot;
use crate::study::Study;
use plotters::style::RGBColor;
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

/// The branch lines' colour: neutral, so the dots keep the attractor colours.
pub const BRANCH_GREY: RGBColor = RGBColor(150, 150, 150);

/// One branch of a line of the map as drawn: its attractors' mean velocities, ω ascending.
#[derive(Debug, Clone, PartialEq)]
pub struct BranchLine {
    pub branch: u32,
    /// (ω, velocity_mean), at least two.
    pub points: Vec<(f64, f64)>,
}

/// The branches among the attractors at (mass, e) that have at least two points to join, by
/// branch id; a branch with one point is only its dot. Ids are unique over the study, so one id
/// never mixes two designs' lines.
pub fn branch_lines(rows: &[AttractorRow], m: f64, e: f64) -> Vec<BranchLine> {
    let mut by_id: std::collections::BTreeMap<u32, Vec<(f64, f64)>> = Default::default();
    for a in rows
        .iter()
        .filter(|a| a.feed_mass == m && a.eccentricity == e)
        .filter(|a| a.omega_ss.is_finite() && a.velocity_mean.is_finite())
    {
        by_id
            .entry(a.branch)
            .or_default()
            .push((a.omega_ss, a.velocity_mean));
    }
    by_id
        .into_iter()
        .filter(|(_, p)| p.len() >= 2)
        .map(|(branch, mut points)| {
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            BranchLine { branch, points }
        })
        .collect()
}

/// The branch of the attractor that holds run `r` at its point; `None` for a diverged run.
pub fn branch_of(rows: &[AttractorRow], r: &RunDot) -> Option<u32> {
    let id = r.attractor?;
    rows.iter()
        .find(|a| {
            a.omega_ss == r.omega_ss
                && a.feed_mass == r.feed_mass
                && a.eccentricity == r.eccentricity
                && a.design == r.design
                && a.attractor == id
        })
        .map(|a| a.branch)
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
            let branches = branch_lines(attractors, m, e);
            // The branches first, so the dots are drawn over them.
            let mut series: Vec<Series> = branches
                .iter()
                .map(|b| {
                    Series::line(format!("b{}", b.branch), b.points.clone())
                        .with_colour(BRANCH_GREY)
                        .labelled_on_line()
                })
                .collect();
            series.extend(CLASSES.iter().enumerate().map(|(k, label)| {
                let dots: Vec<(f64, f64)> = here
                    .iter()
                    .filter(|r| r.attractor.is_some_and(|a| class_of(a) == k))
                    .map(|r| (r.omega_ss, r.velocity))
                    .collect();
                // An empty class keeps its place (its colour) but no legend entry.
                let label = if dots.is_empty() { "" } else { label };
                Series::new(label, dots, SeriesStyle::Points).with_colour(PALETTE[k])
            }));
            if series.iter().all(|s| s.points.is_empty()) {
                continue;
            }
            if !branches.is_empty() {
                series.push(Series::line("branch N: bN", Vec::new()).with_colour(BRANCH_GREY));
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

    fn row(w: f64, m: f64, attractor: u32, branch: u32, v: f64) -> AttractorRow {
        AttractorRow {
            omega_ss: w,
            feed_mass: m,
            eccentricity: 0.086,
            attractor,
            branch,
            attractors: 1,
            runs: 8,
            share: 1.0,
            share_low: 0.7,
            share_high: 1.0,
            irregular: false,
            unsettled_runs: 0,
            velocity_mean: v,
            velocity_stderr: 1e-4,
            velocity_min: v,
            velocity_max: v,
            phidot_mean: w,
            amp_x: 1e-3,
            amp_y: 1e-3,
            vibration_angle_deg: 45.0,
            elim1_amp: 0.0,
            elim2_amp: 0.0,
            irregularity: 1e-4,
            run_list: String::new(),
            design: vec![],
        }
    }

    #[test]
    fn a_branch_is_a_line_from_two_points_in_omega_order_per_mass() {
        let rows = [
            row(2.0, 10.0, 0, 0, 0.2),
            row(1.0, 10.0, 0, 0, 0.1),
            row(1.0, 10.0, 1, 1, -0.1),
            row(3.0, 10.0, 0, 0, f64::NAN),
            row(1.0, 20.0, 0, 2, 0.3),
            row(2.0, 20.0, 0, 2, 0.4),
        ];
        assert_eq!(
            branch_lines(&rows, 10.0, 0.086),
            [BranchLine {
                branch: 0,
                points: vec![(1.0, 0.1), (2.0, 0.2)],
            }]
        );
        assert_eq!(branch_lines(&rows, 20.0, 0.086)[0].branch, 2);
        assert!(branch_lines(&rows, 10.0, 0.1).is_empty());
    }

    #[test]
    fn attractor_ids_fall_into_three_classes() {
        assert_eq!([0, 1, 2, 7].map(class_of), [0, 1, 2, 2]);
    }
}
