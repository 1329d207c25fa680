//! The attractors of an ensemble's operating point: its runs' features, the runs grouped into
//! attractors by their own uncertainties, each attractor's share of the runs with a Wilson
//! interval, and the point's direction certainty (attractors.csv and the ensemble columns of
//! points.csv). A pure function of the point's rows, so it is the same for either engine, any
//! chunking and any resume.
//!
//! **Regular or irregular.** A run's `irregularity` is the standard error of a 1 s mean of its
//! feed velocity relative to the trough's velocity amplitude: se·√(T_avg / 1 s) / (φ̇ √(a_x² +
//! a_y²)). A regular (periodic or quasi-periodic) motion's window mean converges like 1/T, an
//! irregular one's like 1/√T, so the scaled error is small and falls with T for the first and
//! stays for the second. Over the 1 600 runs of fig9's chaotic end (32 cold starts per point)
//! and fig9's 530 runs its distribution has two modes, at 5e-4 and 8e-3, with the trough between
//! them at 1.8e-3: a run is irregular above [`IRREGULAR_ABOVE`] = 2e-3 (docs/VALIDATION.md).
//!
//! **Grouping.** The runs are sorted by velocity and cut where two neighbours differ by more
//! than [`LINK_ERRORS`] = 4 of their combined matching scales (single linkage in v). A regular
//! run's scale is its standard error (calibrated, issue 33); an irregular run's is the spread of
//! its velocity over [`IRREGULAR_SUB_WINDOW`] = 0.25 s windows, se·√(T_avg / 0.25 s), because
//! the runs of a chaotic attractor wander over it on that scale and their window means scatter by
//! it, not by their standard errors. So two motions 0.02 m/s apart with standard errors of 1e-4
//! split (0.02 is 141 combined errors), and the runs of one chaotic attractor, whose window means
//! are spread over their sub-window spread, stay one.

use crate::engine::Status;
use crate::output::results::{combined_point, point_row, PointRow, ResultRow};
use serde::Serialize;

/// A run is irregular when its [`irregularity`] exceeds this (the trough between the two modes
/// of the measured distribution).
pub const IRREGULAR_ABOVE: f64 = 2e-3;
/// Neighbouring runs (in velocity) belong to one attractor within this many combined matching
/// scales.
pub const LINK_ERRORS: f64 = 4.0;
/// The window (s) over whose length an irregular run's spread is its matching scale.
pub const IRREGULAR_SUB_WINDOW: f64 = 0.25;
/// The two-sided 95 % normal quantile of the Wilson intervals.
const Z95: f64 = 1.959_963_984_540_054;

/// The standard error of a 1 s mean of the run's velocity relative to the trough's velocity
/// amplitude (dimensionless; NaN where the run has no amplitude or no window).
pub fn irregularity(r: &ResultRow) -> f64 {
    let speed = r.phidot_mean.abs() * r.amp_x.hypot(r.amp_y);
    r.velocity_stderr * average_time(r).sqrt() / speed
}

/// The averaging window the row's run used (s); rows without it averaged the fixed 5 s.
fn average_time(r: &ResultRow) -> f64 {
    if r.average_time.is_finite() && r.average_time > 0.0 {
        r.average_time
    } else {
        crate::engine::protocol::DEFAULT_T_AVERAGE
    }
}

fn is_irregular(r: &ResultRow) -> bool {
    irregularity(r) > IRREGULAR_ABOVE
}

/// The scale within which another run of the same attractor falls (m/s).
fn matching_scale(r: &ResultRow) -> f64 {
    if is_irregular(r) {
        r.velocity_stderr * (average_time(r) / IRREGULAR_SUB_WINDOW).sqrt()
    } else {
        r.velocity_stderr
    }
}

/// Wilson's 95 % interval of a share `k` of `n`.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n) = (k as f64, n as f64);
    let p = k / n;
    let z2 = Z95 * Z95;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / (1.0 + z2 / n);
    // At k = 0 and k = n the bounds are 0 and 1 exactly (the rounding of centre ± half is not).
    let low = if k == 0.0 {
        0.0
    } else {
        (centre - half).max(0.0)
    };
    let high = if k == n {
        1.0
    } else {
        (centre + half).min(1.0)
    };
    (low, high)
}

/// One attractor of a point: the runs it holds and their features.
#[derive(Debug, Clone, PartialEq)]
pub struct Attractor {
    /// The runs (their `replica` index), in velocity order.
    pub runs: Vec<u32>,
    pub share: f64,
    pub share_low: f64,
    pub share_high: f64,
    /// Whether most of its runs are irregular.
    pub irregular: bool,
    /// Its runs that did not settle.
    pub unsettled: usize,
    /// The mean of its runs' velocity means, and its standard error (the runs' scatter and
    /// their own errors, as points.csv combines replicas).
    pub velocity_mean: f64,
    pub velocity_stderr: f64,
    pub velocity_min: f64,
    pub velocity_max: f64,
    pub phidot_mean: f64,
    pub amp_x: f64,
    pub amp_y: f64,
    pub vibration_angle_deg: f64,
    pub elim1_amp: f64,
    pub elim2_amp: f64,
    /// The median irregularity of its runs.
    pub irregularity: f64,
    /// The largest matching scale of its runs (m/s): how far beyond its velocity range another
    /// run of it may fall (`output::attractor_match` widens the range by it).
    pub matching_scale: f64,
}

/// The attractors of one point, main first (most runs; ties by velocity), and its direction
/// certainty.
#[derive(Debug, Clone, PartialEq)]
pub struct PointAttractors {
    pub attractors: Vec<Attractor>,
    /// Runs that diverged (in no attractor; the shares are of the others).
    pub diverged: usize,
    /// The share of the runs conveying in the majority's direction, and its Wilson interval.
    pub direction_certainty: f64,
    pub direction_certainty_low: f64,
    pub direction_certainty_high: f64,
}

/// Group the runs (rows) of one operating point into attractors.
pub fn attractors_of(rows: &[ResultRow]) -> PointAttractors {
    let mut runs: Vec<&ResultRow> = rows
        .iter()
        .filter(|r| r.status != Status::Diverged && r.velocity_mean.is_finite())
        .collect();
    let diverged = rows.len() - runs.len();
    runs.sort_by(|a, b| {
        a.velocity_mean
            .total_cmp(&b.velocity_mean)
            .then(a.replica.cmp(&b.replica))
    });
    let mut groups: Vec<Vec<&ResultRow>> = Vec::new();
    for r in runs.iter().copied() {
        let joins = groups.last().and_then(|g| g.last()).is_some_and(|prev| {
            let scale = matching_scale(prev).hypot(matching_scale(r));
            r.velocity_mean - prev.velocity_mean <= LINK_ERRORS * scale
        });
        if joins {
            groups.last_mut().expect("a group").push(r);
        } else {
            groups.push(vec![r]);
        }
    }
    let n = runs.len();
    let mut attractors: Vec<Attractor> = groups.iter().map(|g| attractor(g, n)).collect();
    attractors.sort_by(|a, b| {
        b.runs
            .len()
            .cmp(&a.runs.len())
            .then(a.velocity_mean.total_cmp(&b.velocity_mean))
    });
    let forward = runs.iter().filter(|r| r.velocity_mean > 0.0).count();
    let majority = forward.max(n - forward);
    let (low, high) = wilson(majority, n);
    PointAttractors {
        attractors,
        diverged,
        direction_certainty: if n > 0 {
            majority as f64 / n as f64
        } else {
            f64::NAN
        },
        direction_certainty_low: low,
        direction_certainty_high: high,
    }
}

fn attractor(g: &[&ResultRow], n: usize) -> Attractor {
    let k = g.len();
    let kf = k as f64;
    let mean = |f: fn(&ResultRow) -> f64| g.iter().map(|r| f(r)).sum::<f64>() / kf;
    let v = mean(|r| r.velocity_mean);
    let between = if k > 1 {
        g.iter().map(|r| (r.velocity_mean - v).powi(2)).sum::<f64>() / (kf - 1.0) / kf
    } else {
        0.0
    };
    let within = g.iter().map(|r| r.velocity_stderr.powi(2)).sum::<f64>() / (kf * kf);
    let mut irr: Vec<f64> = g.iter().map(|r| irregularity(r)).collect();
    irr.sort_by(f64::total_cmp);
    let median = if k % 2 == 1 {
        irr[k / 2]
    } else {
        0.5 * (irr[k / 2 - 1] + irr[k / 2])
    };
    let (low, high) = wilson(k, n);
    Attractor {
        runs: g.iter().map(|r| r.replica).collect(),
        share: kf / n as f64,
        share_low: low,
        share_high: high,
        irregular: 2 * g.iter().filter(|r| is_irregular(r)).count() > k,
        unsettled: g.iter().filter(|r| r.status == Status::Unsettled).count(),
        velocity_mean: v,
        velocity_stderr: (between + within).sqrt(),
        velocity_min: g.first().map_or(f64::NAN, |r| r.velocity_mean),
        velocity_max: g.last().map_or(f64::NAN, |r| r.velocity_mean),
        phidot_mean: mean(|r| r.phidot_mean),
        amp_x: mean(|r| r.amp_x),
        amp_y: mean(|r| r.amp_y),
        vibration_angle_deg: mean(|r| r.vibration_angle_deg),
        elim1_amp: mean(|r| r.elim1_amp),
        elim2_amp: mean(|r| r.elim2_amp),
        irregularity: median,
        matching_scale: g.iter().map(|r| matching_scale(r)).fold(0.0, f64::max),
    }
}

/// The runs `rows` of one point as its row of points.csv; for an ensemble (`ensemble`) also
/// its attractors, whose count and direction certainty the row then carries.
pub fn point_of(rows: &[ResultRow], ensemble: bool) -> (PointRow, Option<PointAttractors>) {
    let mut p = point_row(combined_point(rows));
    let found = ensemble.then(|| attractors_of(rows));
    p.ensemble = found.as_ref().map(EnsembleColumns::of);
    (p, found)
}

/// One row of attractors.csv: a point (its axes and design values) and one of its attractors.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct AttractorRow {
    pub omega_ss: f64,
    pub feed_mass: f64,
    pub eccentricity: f64,
    /// 0 is the main attractor (most runs), then by share.
    pub attractor: u32,
    /// The branch it continues along ω in its line of the map (`output::branches`): unique over
    /// the study, kept from point to point where the features match.
    #[serde(default)]
    pub branch: u32,
    pub attractors: u32,
    pub runs: u32,
    pub share: f64,
    pub share_low: f64,
    pub share_high: f64,
    pub irregular: bool,
    pub unsettled_runs: u32,
    pub velocity_mean: f64,
    pub velocity_stderr: f64,
    pub velocity_min: f64,
    pub velocity_max: f64,
    pub phidot_mean: f64,
    pub amp_x: f64,
    pub amp_y: f64,
    pub vibration_angle_deg: f64,
    pub elim1_amp: f64,
    pub elim2_amp: f64,
    pub irregularity: f64,
    /// The runs it holds (their `replica` in results.csv), separated by spaces.
    pub run_list: String,
    #[serde(skip)]
    pub design: Vec<f64>,
}

crate::output::results::design_values_field!(AttractorRow);

/// The rows of attractors.csv of one point (`rows` its runs, all of one point).
pub fn attractor_rows(rows: &[ResultRow], found: &PointAttractors) -> Vec<AttractorRow> {
    let r0 = &rows[0];
    let count = found.attractors.len() as u32;
    found
        .attractors
        .iter()
        .enumerate()
        .map(|(i, a)| AttractorRow {
            omega_ss: r0.omega_ss,
            feed_mass: r0.feed_mass,
            eccentricity: r0.eccentricity,
            attractor: i as u32,
            // The point's own order until a `BranchTracker` continues its line's branches.
            branch: i as u32,
            attractors: count,
            runs: a.runs.len() as u32,
            share: a.share,
            share_low: a.share_low,
            share_high: a.share_high,
            irregular: a.irregular,
            unsettled_runs: a.unsettled as u32,
            velocity_mean: a.velocity_mean,
            velocity_stderr: a.velocity_stderr,
            velocity_min: a.velocity_min,
            velocity_max: a.velocity_max,
            phidot_mean: a.phidot_mean,
            amp_x: a.amp_x,
            amp_y: a.amp_y,
            vibration_angle_deg: a.vibration_angle_deg,
            elim1_amp: a.elim1_amp,
            elim2_amp: a.elim2_amp,
            irregularity: a.irregularity,
            run_list: a
                .runs
                .iter()
                .map(u32::to_string)
                .collect::<Vec<_>>()
                .join(" "),
            design: r0.design.clone(),
        })
        .collect()
}

/// The ensemble columns of a point in points.csv.
#[derive(Debug, Clone, Copy, Serialize, serde::Deserialize, PartialEq)]
pub struct EnsembleColumns {
    /// How many attractors its runs fell into.
    pub attractors: u32,
    /// The main attractor's share of the runs and its mean velocity.
    pub main_share: f64,
    pub main_velocity: f64,
    pub direction_certainty: f64,
    pub direction_certainty_low: f64,
    pub direction_certainty_high: f64,
    /// The least and greatest of its attractors' mean velocities (the robust bands of
    /// designs.csv ask that every attractor conveys one way fast enough).
    pub attractor_velocity_min: f64,
    pub attractor_velocity_max: f64,
}

impl EnsembleColumns {
    pub fn of(found: &PointAttractors) -> Self {
        let main = found.attractors.first();
        Self {
            attractors: found.attractors.len() as u32,
            main_share: main.map_or(f64::NAN, |a| a.share),
            main_velocity: main.map_or(f64::NAN, |a| a.velocity_mean),
            direction_certainty: found.direction_certainty,
            direction_certainty_low: found.direction_certainty_low,
            direction_certainty_high: found.direction_certainty_high,
            attractor_velocity_min: found
                .attractors
                .iter()
                .map(|a| a.velocity_mean)
                .fold(f64::NAN, f64::min),
            attractor_velocity_max: found
                .attractors
                .iter()
                .map(|a| a.velocity_mean)
                .fold(f64::NAN, f64::max),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A run at velocity `v` with standard error `se`, a trough velocity amplitude of about
    /// 0.3 m/s (so regular below se ≈ 2.7e-4 · … on a 5 s window).
    fn run(replica: u32, v: f64, se: f64) -> ResultRow {
        ResultRow {
            index: replica as usize,
            omega_ss: 139.0,
            feed_mass: 10.0,
            eccentricity: 0.086,
            replica,
            phi0: 0.0,
            status: Status::Ok,
            velocity_mean: v,
            velocity_stderr: se,
            velocity_first_half: v,
            velocity_second_half: v,
            phidot_mean: 139.0,
            amp_x: 0.0015,
            amp_y: 0.0015,
            vibration_angle_deg: 45.0,
            elim1_amp: 0.001,
            elim2_amp: 0.001,
            throw_coefficient: 1.0,
            foundation_force_peak: 100.0,
            settled: true,
            settle_time: 2.0,
            average_time: 5.0,
            average_target_met: None,
            design: vec![],
        }
    }

    #[test]
    fn the_wilson_interval_is_the_published_one() {
        // 8 of 10: (0.4902, 0.9433) (Wilson 1927; e.g. Newcombe 1998, Table I).
        let (lo, hi) = wilson(8, 10);
        assert!(
            (lo - 0.4902).abs() < 1e-4 && (hi - 0.9433).abs() < 1e-4,
            "{lo} {hi}"
        );
        let (lo, hi) = wilson(10, 10);
        assert!(hi == 1.0 && (lo - 0.7225).abs() < 1e-4, "{lo}");
    }

    #[test]
    fn two_sharp_motions_two_hundredths_apart_split() {
        let rows: Vec<ResultRow> = (0..12)
            .map(|i| {
                let v = if i < 9 { 0.10 } else { 0.12 };
                run(i, v + 1e-5 * i as f64, 1e-4)
            })
            .collect();
        let found = attractors_of(&rows);
        assert_eq!(found.attractors.len(), 2);
        assert_eq!(found.attractors[0].runs.len(), 9);
        assert!((found.attractors[0].share - 0.75).abs() < 1e-12);
        assert!(!found.attractors[0].irregular);
        assert_eq!(found.attractors[1].runs, [9, 10, 11]);
        assert_eq!(found.direction_certainty, 1.0);
    }

    #[test]
    fn runs_of_one_irregular_attractor_stay_one() {
        // Window means spread over ±0.06 m/s with standard errors of 0.01 (irregularity ≈ 0.05):
        // their sub-window spread is 0.045, the gaps between neighbours below 4 of it.
        let rows: Vec<ResultRow> = (0..16)
            .map(|i| run(i, -0.30 + 0.008 * i as f64, 0.01))
            .collect();
        assert!(rows.iter().all(is_irregular));
        let found = attractors_of(&rows);
        assert_eq!(found.attractors.len(), 1);
        assert!(found.attractors[0].irregular);
        assert_eq!(found.attractors[0].runs.len(), 16);
    }

    #[test]
    fn the_direction_certainty_counts_the_minority_that_conveys_the_other_way() {
        let mut rows: Vec<ResultRow> = (0..14).map(|i| run(i, 0.10, 2e-4)).collect();
        rows.push(run(14, -0.16, 2e-4));
        rows.push(run(15, -0.24, 2e-4));
        let mut diverged = run(16, f64::NAN, f64::NAN);
        diverged.status = Status::Diverged;
        rows.push(diverged);
        let found = attractors_of(&rows);
        assert_eq!(found.diverged, 1);
        assert_eq!(found.attractors.len(), 3);
        assert!((found.direction_certainty - 14.0 / 16.0).abs() < 1e-12);
        let (lo, hi) = wilson(14, 16);
        assert_eq!(
            (
                found.direction_certainty_low,
                found.direction_certainty_high
            ),
            (lo, hi)
        );
        let table = attractor_rows(&rows, &found);
        assert_eq!(table[0].run_list.split(' ').count(), 14);
        assert_eq!(table[1].run_list, "15");
        assert!(table.iter().all(|r| r.attractors == 3));
    }
}
