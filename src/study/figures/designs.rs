//! The design metrics a machine designer ranks by, per design point of a finished study
//! (everything but ω_ss and the feed mass fixed): the right and left operating bands (where
//! |v| ≥ the threshold and the velocity keeps its sign across replicas), the reversal frequency
//! between them, the peak velocity, trough amplitude and foundation force inside each band, the
//! margin of the left band to the resonance of that design, and the reversal the linear
//! frequency response predicts (where the orbit's direction changes side) to check against.
//! `designs_by_mass.csv` holds one row per design point, eccentricity and feed mass;
//! `designs.csv` one row per design point and eccentricity with each metric's least and greatest
//! value over the feed masses (the spread a robust design keeps small).

use crate::output::own::{no_dirs, Owned};
use crate::study::Study;

/// The tables `vibromap designs DIR` writes (into `DIR/designs` by default).
pub static OUTPUTS: Owned = Owned {
    files: |n| matches!(n, "designs.csv" | "designs_by_mass.csv"),
    dirs: no_dirs,
};
use crate::engine::Status;
use crate::linear::frf::frf;
use crate::linear::modes::operating_resonance;
use crate::output::results::{
    append_columns, csv_bytes, csv_with_design, design_values_field, PointRow,
};
use crate::output::table::TableError;
use serde::Serialize;

/// |v| (m/s) from which a point belongs to an operating band, unless the study sets
/// `band_threshold` or `designs --threshold` is given.
pub const DEFAULT_BAND_THRESHOLD: f64 = 0.1;

/// One operating band: a run of consecutive ω of one sign with |v| ≥ the threshold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Band {
    /// Ends (rad/s), interpolated to where |v| crosses the threshold where a neighbour lies
    /// outside the band; the grid's end where the band reaches it.
    pub from: f64,
    pub to: f64,
    /// The velocity of largest size inside (signed, m/s).
    pub peak_velocity: f64,
    /// The largest trough amplitude √(A_x² + A_y²) inside (m).
    pub amp_max: f64,
    /// The largest foundation force inside (N).
    pub foundation_force_max: f64,
}

impl Band {
    pub fn width(&self) -> f64 {
        self.to - self.from
    }
}

/// The metrics of one design point, eccentricity and feed mass.
#[derive(Debug, Clone, PartialEq)]
pub struct MassMetrics {
    pub design_point: usize,
    pub design: Vec<f64>,
    pub eccentricity: f64,
    pub feed_mass: f64,
    pub points: usize,
    pub unsettled: usize,
    pub diverged: usize,
    pub right: Option<Band>,
    pub left: Option<Band>,
    /// The zero crossing of v(ω) between the two bands (rad/s).
    pub reversal_omega: Option<f64>,
    /// Where the linear FRF's direction changes ([`frf_direction_changes`]; the change nearest
    /// the simulated reversal, else the first in the map's ω range).
    pub frf_reversal_omega: Option<f64>,
    /// [`operating_resonance`] of the design (rad/s).
    pub resonance_omega: f64,
    /// An ensemble's answers from the certain part of the curve.
    pub robust: Option<RobustMetrics>,
}

/// The bands and the reversal of an ensemble's curve, taken from its certain points only: a
/// point belongs to a robust band when every one of its attractors conveys one way at |v| ≥ the
/// threshold and its direction certainty is at least the level (default
/// [`DEFAULT_CERTAINTY_LEVEL`]). A robust band's ends are its outermost robust grid points (not
/// interpolated: whether the machine is certain between two grid points is not known).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobustMetrics {
    pub right: Option<(f64, f64)>,
    pub left: Option<(f64, f64)>,
    /// Around the map's reversal, the nearest grid point below it whose direction (the lower
    /// band's) is certain and the nearest above it whose direction (the other) is certain: the
    /// reversal is somewhere in this interval, whichever attractor the machine is on.
    pub reversal_uncertain: Option<(f64, f64)>,
}

/// The direction certainty from which a point counts as certain.
pub const DEFAULT_CERTAINTY_LEVEL: f64 = 0.99;

fn robust_metrics(
    curve: &[&PointRow],
    threshold: f64,
    level: f64,
    reversal: Option<f64>,
) -> Option<RobustMetrics> {
    let certain = |p: &PointRow, sign: f64| {
        p.status != Status::Diverged
            && p.ensemble
                .is_some_and(|e| e.direction_certainty >= level && sign * p.velocity_mean > 0.0)
    };
    let robust = |p: &PointRow, sign: f64| {
        certain(p, sign)
            && p.ensemble.is_some_and(|e| {
                let slowest = if sign > 0.0 {
                    e.attractor_velocity_min
                } else {
                    -e.attractor_velocity_max
                };
                slowest >= threshold
            })
    };
    curve.first()?.ensemble?;
    let band = |sign: f64| -> Option<(f64, f64)> {
        let mut best: Option<((f64, f64), f64)> = None;
        for (i, j) in runs_where(curve, |p| robust(p, sign)) {
            let b = (curve[i].omega_ss, curve[j].omega_ss);
            // The widest wins; between equally wide ones the faster, as for the plain bands.
            let peak = curve[i..=j]
                .iter()
                .map(|p| sign * p.velocity_mean)
                .fold(f64::NEG_INFINITY, f64::max);
            if best.is_none_or(|((f, t), best_peak)| {
                b.1 - b.0 > t - f || (b.1 - b.0 == t - f && peak > best_peak)
            }) {
                best = Some((b, peak));
            }
        }
        best.map(|(b, _)| b)
    };
    let (right, left) = (band(1.0), band(-1.0));
    // Around the map's reversal: the nearest certain point on each side that conveys that
    // side's way (the lower band's sign below, the other above).
    let reversal_uncertain = reversal.and_then(|z| {
        let below = curve
            .iter()
            .rev()
            .find(|p| p.omega_ss <= z && p.velocity_mean != 0.0)?;
        let low_sign = below.velocity_mean.signum();
        let from = curve
            .iter()
            .filter(|p| p.omega_ss <= z && certain(p, low_sign))
            .map(|p| p.omega_ss)
            .fold(f64::NAN, f64::max);
        let to = curve
            .iter()
            .filter(|p| p.omega_ss >= z && certain(p, -low_sign))
            .map(|p| p.omega_ss)
            .fold(f64::NAN, f64::min);
        (from.is_finite() && to.is_finite()).then_some((from, to))
    });
    Some(RobustMetrics {
        right,
        left,
        reversal_uncertain,
    })
}

impl MassMetrics {
    /// Distance (rad/s) from the left band's nearer end to the resonance; negative when the band
    /// contains it.
    pub fn left_margin_to_resonance(&self) -> Option<f64> {
        let b = self.left?;
        let r = self.resonance_omega;
        Some(if r >= b.to {
            r - b.to
        } else if r <= b.from {
            b.from - r
        } else {
            -(r - b.from).min(b.to - r)
        })
    }
}

/// The runs of consecutive points of `curve` for which `inside` holds, as (first, last) indices.
fn runs_where(curve: &[&PointRow], inside: impl Fn(&PointRow) -> bool) -> Vec<(usize, usize)> {
    let mut runs = Vec::new();
    let mut i = 0;
    while i < curve.len() {
        if !inside(curve[i]) {
            i += 1;
            continue;
        }
        let mut j = i;
        while j + 1 < curve.len() && inside(curve[j + 1]) {
            j += 1;
        }
        runs.push((i, j));
        i = j + 1;
    }
    runs
}

/// The bands of one feed mass's curve (points sorted by ω).
fn bands(curve: &[&PointRow], threshold: f64) -> (Option<Band>, Option<Band>) {
    let band_of = |sign: f64| -> Option<Band> {
        let inside = |p: &PointRow| {
            p.status != Status::Diverged
                && sign * p.velocity_mean >= threshold
                && sign * p.velocity_replica_min > 0.0
                && sign * p.velocity_replica_max > 0.0
        };
        // Every run of consecutive points inside; the widest wins (ties: the faster).
        let mut best: Option<Band> = None;
        for (i, j) in runs_where(curve, inside) {
            let edge = |inner: &PointRow, outer: Option<&&PointRow>| match outer {
                Some(o) if o.status != Status::Diverged && o.velocity_mean.is_finite() => {
                    let (vi, vo) = (sign * inner.velocity_mean, sign * o.velocity_mean);
                    if vi > vo {
                        o.omega_ss + (threshold - vo) / (vi - vo) * (inner.omega_ss - o.omega_ss)
                    } else {
                        inner.omega_ss
                    }
                }
                _ => inner.omega_ss,
            };
            let run = &curve[i..=j];
            let peak = run
                .iter()
                .map(|p| p.velocity_mean)
                .max_by(|a, b| (sign * a).total_cmp(&(sign * b)))
                .unwrap();
            let band = Band {
                from: edge(curve[i], i.checked_sub(1).and_then(|k| curve.get(k))),
                to: edge(curve[j], curve.get(j + 1)),
                peak_velocity: peak,
                amp_max: run
                    .iter()
                    .map(|p| p.amp_x.hypot(p.amp_y))
                    .fold(0.0, f64::max),
                foundation_force_max: run
                    .iter()
                    .map(|p| p.foundation_force_peak)
                    .fold(0.0, f64::max),
            };
            let better = best.is_none_or(|b| {
                band.width() > b.width()
                    || (band.width() == b.width()
                        && sign * band.peak_velocity > sign * b.peak_velocity)
            });
            if better {
                best = Some(band);
            }
        }
        best
    };
    (band_of(1.0), band_of(-1.0))
}

/// The first sign change of v(ω) from the end of the lower band towards the upper one,
/// interpolated linearly.
fn reversal(curve: &[&PointRow], right: Band, left: Band) -> Option<f64> {
    let (lo_end, hi_start) = if right.to <= left.from {
        (right.to, left.from)
    } else {
        (left.to, right.from)
    };
    let usable = |p: &&&PointRow| p.status != Status::Diverged && p.velocity_mean.is_finite();
    let between: Vec<&&PointRow> = curve
        .iter()
        .filter(|p| p.omega_ss >= lo_end - 1e-9 && p.omega_ss <= hi_start + 1e-9)
        .filter(usable)
        .collect();
    // Include the band points next to the gap so that a crossing right at an edge is found.
    let last_before = curve.iter().filter(usable).rfind(|p| p.omega_ss < lo_end);
    let first_after = curve.iter().filter(usable).find(|p| p.omega_ss > hi_start);
    let seq: Vec<&&PointRow> = last_before
        .into_iter()
        .chain(between)
        .chain(first_after)
        .collect();
    seq.windows(2).find_map(|w| {
        let (a, b) = (w[0], w[1]);
        let (va, vb) = (a.velocity_mean, b.velocity_mean);
        if va == 0.0 {
            return Some(a.omega_ss);
        }
        (va * vb < 0.0).then(|| a.omega_ss + va / (va - vb) * (b.omega_ss - a.omega_ss))
    })
}

/// Where the linear response's vibration direction changes side: the orbit's angle θ (from the
/// horizontal, in [0°, 180°)) conveys right for θ < 90° and left for θ > 90°, so the direction
/// changes where sin 2θ changes sign — through the vertical (90°) or the horizontal (the wrap
/// 0°/180°; at the defaults the orbit turns through the horizontal near 136.6 rad/s).
pub fn frf_direction_changes(p: &crate::model::Params, lo: f64, hi: f64) -> Vec<f64> {
    let n = 800;
    let omegas: Vec<f64> = (0..=n)
        .map(|i| lo + (hi - lo) * i as f64 / n as f64)
        .collect();
    let side = |deg: f64| (2.0 * deg.to_radians()).sin();
    frf(p, &omegas)
        .windows(2)
        .filter_map(|w| {
            let (a, b) = (
                side(w[0].vibration_angle_deg),
                side(w[1].vibration_angle_deg),
            );
            (a * b < 0.0).then(|| w[0].omega + a / (a - b) * (w[1].omega - w[0].omega))
        })
        .collect()
}

/// The metrics of every design point × eccentricity × feed mass of a study's points.
pub fn metrics(study: &Study, points: &[PointRow], threshold: f64) -> Vec<MassMetrics> {
    let mut groups: Vec<(usize, f64, f64, Vec<&PointRow>)> = Vec::new();
    for p in points {
        // Points come in grid order, so a point nearly always joins the last group: checked
        // first, which keeps a map of any size linear.
        if let Some(g) = groups.last_mut().filter(|(_, e, m, g)| {
            *e == p.eccentricity && *m == p.feed_mass && g[0].design == p.design
        }) {
            g.3.push(p);
            continue;
        }
        let d = design_index(study, &p.design);
        match groups
            .iter_mut()
            .find(|(gd, e, m, _)| *gd == d && *e == p.eccentricity && *m == p.feed_mass)
        {
            Some(g) => g.3.push(p),
            None => groups.push((d, p.eccentricity, p.feed_mass, vec![p])),
        }
    }
    let (lo, hi) = study
        .omega
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), w| {
            (a.min(*w), b.max(*w))
        });
    groups
        .into_iter()
        .map(|(d, e, m, mut curve)| {
            curve.sort_by(|a, b| a.omega_ss.total_cmp(&b.omega_ss));
            let (right, left) = bands(&curve, threshold);
            let reversal_omega = match (right, left) {
                (Some(r), Some(l)) => reversal(&curve, r, l),
                _ => None,
            };
            let mut params = study.design.apply(&study.params, d);
            params.feed.mass = m;
            params.vibrator.eccentricity = e;
            let crossings = frf_direction_changes(&params, lo, hi);
            let frf_reversal_omega = match reversal_omega {
                Some(r) => crossings
                    .iter()
                    .cloned()
                    .min_by(|a, b| (a - r).abs().total_cmp(&(b - r).abs())),
                None => crossings.first().cloned(),
            };
            MassMetrics {
                design_point: d,
                design: study.design.point(d).to_vec(),
                eccentricity: e,
                feed_mass: m,
                points: curve.len(),
                unsettled: curve
                    .iter()
                    .filter(|p| p.status == Status::Unsettled)
                    .count(),
                diverged: curve
                    .iter()
                    .filter(|p| p.status == Status::Diverged)
                    .count(),
                right,
                left,
                reversal_omega,
                frf_reversal_omega,
                resonance_omega: operating_resonance(&params),
                robust: robust_metrics(
                    &curve,
                    threshold,
                    certainty_level_of(study),
                    reversal_omega,
                ),
            }
        })
        .collect()
}

fn design_index(study: &Study, values: &[f64]) -> usize {
    if study.design.is_empty() {
        return 0;
    }
    study
        .design
        .points
        .iter()
        .position(|p| p.as_slice() == values)
        .unwrap_or(usize::MAX)
}

/// A row of designs_by_mass.csv. Absent quantities (no band, no crossing) are empty cells.
#[derive(Debug, Serialize)]
struct ByMassRow {
    design_point: usize,
    eccentricity: f64,
    feed_mass: f64,
    threshold: f64,
    points: usize,
    unsettled: usize,
    diverged: usize,
    reversal_omega: Option<f64>,
    frf_reversal_omega: Option<f64>,
    resonance_omega: f64,
    right_band_from: Option<f64>,
    right_band_to: Option<f64>,
    right_band_width: f64,
    right_peak_velocity: Option<f64>,
    right_amp_max: Option<f64>,
    right_foundation_force_max: Option<f64>,
    left_band_from: Option<f64>,
    left_band_to: Option<f64>,
    left_band_width: f64,
    left_peak_velocity: Option<f64>,
    left_amp_max: Option<f64>,
    left_foundation_force_max: Option<f64>,
    left_margin_to_resonance: Option<f64>,
    #[serde(skip)]
    design: Vec<f64>,
}

/// A row of designs.csv: each metric's least and greatest value over the feed masses.
#[derive(Debug, Serialize)]
struct DesignRow {
    design_point: usize,
    eccentricity: f64,
    feed_masses: usize,
    threshold: f64,
    unsettled: usize,
    diverged: usize,
    /// Feed masses whose curve has both bands and a reversal between them.
    reversing_masses: usize,
    reversal_omega_min: Option<f64>,
    reversal_omega_max: Option<f64>,
    frf_reversal_omega_min: Option<f64>,
    frf_reversal_omega_max: Option<f64>,
    resonance_omega: f64,
    right_band_width_min: f64,
    right_band_width_max: f64,
    right_peak_velocity_min: Option<f64>,
    right_peak_velocity_max: Option<f64>,
    right_amp_max: Option<f64>,
    right_foundation_force_max: Option<f64>,
    left_band_width_min: f64,
    left_band_width_max: f64,
    left_peak_velocity_min: Option<f64>,
    left_peak_velocity_max: Option<f64>,
    left_amp_max: Option<f64>,
    left_foundation_force_max: Option<f64>,
    left_margin_to_resonance_min: Option<f64>,
    left_margin_to_resonance_max: Option<f64>,
    #[serde(skip)]
    design: Vec<f64>,
}

design_values_field!(ByMassRow, DesignRow);

fn min_max(v: impl Iterator<Item = Option<f64>>) -> (Option<f64>, Option<f64>) {
    v.flatten().fold((None, None), |(lo, hi), x| {
        (
            Some(lo.map_or(x, |l: f64| l.min(x))),
            Some(hi.map_or(x, |h: f64| h.max(x))),
        )
    })
}

/// The two tables as CSV bytes: (designs.csv, designs_by_mass.csv).
pub fn tables(
    study: &Study,
    metrics: &[MassMetrics],
    threshold: f64,
) -> Result<(Vec<u8>, Vec<u8>), TableError> {
    let width = |b: Option<Band>| b.map_or(0.0, |b| b.width());
    let by_mass: Vec<ByMassRow> = metrics
        .iter()
        .map(|m| ByMassRow {
            design_point: m.design_point,
            eccentricity: m.eccentricity,
            feed_mass: m.feed_mass,
            threshold,
            points: m.points,
            unsettled: m.unsettled,
            diverged: m.diverged,
            reversal_omega: m.reversal_omega,
            frf_reversal_omega: m.frf_reversal_omega,
            resonance_omega: m.resonance_omega,
            right_band_from: m.right.map(|b| b.from),
            right_band_to: m.right.map(|b| b.to),
            right_band_width: width(m.right),
            right_peak_velocity: m.right.map(|b| b.peak_velocity),
            right_amp_max: m.right.map(|b| b.amp_max),
            right_foundation_force_max: m.right.map(|b| b.foundation_force_max),
            left_band_from: m.left.map(|b| b.from),
            left_band_to: m.left.map(|b| b.to),
            left_band_width: width(m.left),
            left_peak_velocity: m.left.map(|b| b.peak_velocity),
            left_amp_max: m.left.map(|b| b.amp_max),
            left_foundation_force_max: m.left.map(|b| b.foundation_force_max),
            left_margin_to_resonance: m.left_margin_to_resonance(),
            design: m.design.clone(),
        })
        .collect();
    let mut groups: Vec<Vec<&MassMetrics>> = Vec::new();
    for m in metrics {
        match groups
            .iter_mut()
            .find(|g| g[0].design_point == m.design_point && g[0].eccentricity == m.eccentricity)
        {
            Some(g) => g.push(m),
            None => groups.push(vec![m]),
        }
    }
    let designs: Vec<DesignRow> = groups
        .iter()
        .map(|g| {
            let mm = |f: &dyn Fn(&MassMetrics) -> Option<f64>| min_max(g.iter().map(|m| f(m)));
            let widths = |f: &dyn Fn(&MassMetrics) -> Option<Band>| {
                let (lo, hi) = min_max(g.iter().map(|m| Some(width(f(m)))));
                (lo.unwrap_or(0.0), hi.unwrap_or(0.0))
            };
            let (rev_lo, rev_hi) = mm(&|m| m.reversal_omega);
            let (frf_lo, frf_hi) = mm(&|m| m.frf_reversal_omega);
            let (rw_lo, rw_hi) = widths(&|m| m.right);
            let (lw_lo, lw_hi) = widths(&|m| m.left);
            let (rp_lo, rp_hi) = mm(&|m| m.right.map(|b| b.peak_velocity));
            let (lp_lo, lp_hi) = mm(&|m| m.left.map(|b| b.peak_velocity));
            let (mg_lo, mg_hi) = mm(&|m| m.left_margin_to_resonance());
            DesignRow {
                design_point: g[0].design_point,
                eccentricity: g[0].eccentricity,
                feed_masses: g.len(),
                threshold,
                unsettled: g.iter().map(|m| m.unsettled).sum(),
                diverged: g.iter().map(|m| m.diverged).sum(),
                reversing_masses: g.iter().filter(|m| m.reversal_omega.is_some()).count(),
                reversal_omega_min: rev_lo,
                reversal_omega_max: rev_hi,
                frf_reversal_omega_min: frf_lo,
                frf_reversal_omega_max: frf_hi,
                resonance_omega: g[0].resonance_omega,
                right_band_width_min: rw_lo,
                right_band_width_max: rw_hi,
                right_peak_velocity_min: rp_lo,
                right_peak_velocity_max: rp_hi,
                right_amp_max: mm(&|m| m.right.map(|b| b.amp_max)).1,
                right_foundation_force_max: mm(&|m| m.right.map(|b| b.foundation_force_max)).1,
                left_band_width_min: lw_lo,
                left_band_width_max: lw_hi,
                left_peak_velocity_min: lp_lo,
                left_peak_velocity_max: lp_hi,
                left_amp_max: mm(&|m| m.left.map(|b| b.amp_max)).1,
                left_foundation_force_max: mm(&|m| m.left.map(|b| b.foundation_force_max)).1,
                left_margin_to_resonance_min: mg_lo,
                left_margin_to_resonance_max: mg_hi,
                design: g[0].design.clone(),
            }
        })
        .collect();
    let keys = study.design_keys();
    let designs_csv = csv_with_design(keys, &designs, "design_point")?;
    let by_mass_csv = csv_with_design(keys, &by_mass, "design_point")?;
    if study.ensemble.is_none() || metrics.is_empty() {
        return Ok((designs_csv, by_mass_csv));
    }
    let level = certainty_level_of(study);
    let robust_by_mass: Vec<RobustByMass> = metrics
        .iter()
        .map(|m| RobustByMass::of(m.robust, level))
        .collect();
    let robust_designs: Vec<RobustDesign> =
        groups.iter().map(|g| RobustDesign::of(g, level)).collect();
    Ok((
        append_columns(&designs_csv, &csv_bytes(&robust_designs)?)?,
        append_columns(&by_mass_csv, &csv_bytes(&robust_by_mass)?)?,
    ))
}

/// designs_by_mass.csv's robust columns (an ensemble's).
#[derive(Debug, Serialize)]
struct RobustByMass {
    certainty_level: f64,
    right_band_robust_from: Option<f64>,
    right_band_robust_to: Option<f64>,
    right_band_robust_width: f64,
    left_band_robust_from: Option<f64>,
    left_band_robust_to: Option<f64>,
    left_band_robust_width: f64,
    reversal_uncertain_from: Option<f64>,
    reversal_uncertain_to: Option<f64>,
}

fn robust_width(b: Option<(f64, f64)>) -> f64 {
    b.map_or(0.0, |(f, t)| t - f)
}

impl RobustByMass {
    fn of(r: Option<RobustMetrics>, level: f64) -> Self {
        let r = r.unwrap_or(RobustMetrics {
            right: None,
            left: None,
            reversal_uncertain: None,
        });
        Self {
            certainty_level: level,
            right_band_robust_from: r.right.map(|b| b.0),
            right_band_robust_to: r.right.map(|b| b.1),
            right_band_robust_width: robust_width(r.right),
            left_band_robust_from: r.left.map(|b| b.0),
            left_band_robust_to: r.left.map(|b| b.1),
            left_band_robust_width: robust_width(r.left),
            reversal_uncertain_from: r.reversal_uncertain.map(|b| b.0),
            reversal_uncertain_to: r.reversal_uncertain.map(|b| b.1),
        }
    }
}

/// designs.csv's robust columns: each as least and greatest over the feed masses.
#[derive(Debug, Serialize)]
struct RobustDesign {
    certainty_level: f64,
    right_band_robust_width_min: f64,
    right_band_robust_width_max: f64,
    left_band_robust_width_min: f64,
    left_band_robust_width_max: f64,
    reversal_uncertain_from_min: Option<f64>,
    reversal_uncertain_to_max: Option<f64>,
}

impl RobustDesign {
    fn of(g: &[&MassMetrics], level: f64) -> Self {
        let widths = |f: &dyn Fn(&RobustMetrics) -> Option<(f64, f64)>| {
            let (lo, hi) = min_max(
                g.iter()
                    .map(|m| Some(m.robust.map_or(0.0, |r| robust_width(f(&r))))),
            );
            (lo.unwrap_or(0.0), hi.unwrap_or(0.0))
        };
        let (rl, rh) = widths(&|r| r.right);
        let (ll, lh) = widths(&|r| r.left);
        let unc = |k: usize| {
            min_max(g.iter().map(|m| {
                m.robust
                    .and_then(|r| r.reversal_uncertain)
                    .map(|b| if k == 0 { b.0 } else { b.1 })
            }))
        };
        Self {
            certainty_level: level,
            right_band_robust_width_min: rl,
            right_band_robust_width_max: rh,
            left_band_robust_width_min: ll,
            left_band_robust_width_max: lh,
            reversal_uncertain_from_min: unc(0).0,
            reversal_uncertain_to_max: unc(1).1,
        }
    }
}

/// Whether a study's map can have bands and a reversal: an ω axis of at least three values.
pub fn applies(study: &Study) -> bool {
    study.omega.len() >= 3
}

/// The certainty level a study's robust metrics use.
pub fn certainty_level_of(study: &Study) -> f64 {
    study.certainty_level.unwrap_or(DEFAULT_CERTAINTY_LEVEL)
}

/// The threshold a study's designs.csv uses.
pub fn threshold_of(study: &Study) -> f64 {
    study.band_threshold.unwrap_or(DEFAULT_BAND_THRESHOLD)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(omega: f64, v: f64) -> PointRow {
        PointRow {
            omega_ss: omega,
            feed_mass: 20.0,
            eccentricity: 0.086,
            replicas: 2,
            status: Status::Ok,
            velocity_mean: v,
            velocity_stderr: 0.001,
            velocity_replica_min: v - 0.001,
            velocity_replica_max: v + 0.001,
            phidot_mean: omega,
            amp_x: 0.001,
            amp_y: 0.002,
            vibration_angle_deg: 45.0,
            elim1_amp: 0.0,
            elim2_amp: 0.0,
            throw_coefficient: 1.0,
            foundation_force_peak: 100.0 * omega,
            instance_time: 0.0,
            design: vec![],
            ensemble: None,
        }
    }

    /// An ensemble's point: its runs all one way unless `certainty` says otherwise, its
    /// attractors' means spanning [lo, hi].
    fn ensemble_point(omega: f64, v: f64, certainty: f64, lo: f64, hi: f64) -> PointRow {
        let mut p = point(omega, v);
        p.ensemble = Some(crate::output::attractors::EnsembleColumns {
            attractors: if lo == hi { 1 } else { 2 },
            main_share: 1.0,
            main_velocity: v,
            direction_certainty: certainty,
            direction_certainty_low: 0.0,
            direction_certainty_high: 1.0,
            attractor_velocity_min: lo,
            attractor_velocity_max: hi,
        });
        p
    }

    /// Right band 130–133 certain; 134 conveys right but a second attractor is slow; 135 is
    /// uncertain (certainty 0.8); left band 136–140, where 138 holds an attractor at −0.05: the
    /// robust bands are 130–133 and 136–137 (139–140 is as wide and as fast: the first wins), the plain left band 136–140, and the reversal is between 134 and 136.
    #[test]
    fn robust_bands_and_the_reversal_s_uncertain_interval_come_from_the_certain_points() {
        let e = |w: f64, v: f64, c: f64, lo: f64, hi: f64| ensemble_point(w, v, c, lo, hi);
        let curve_owned = vec![
            e(130.0, 0.20, 1.0, 0.19, 0.21),
            e(131.0, 0.25, 1.0, 0.25, 0.25),
            e(132.0, 0.25, 1.0, 0.25, 0.25),
            e(133.0, 0.20, 1.0, 0.20, 0.20),
            e(134.0, 0.15, 1.0, 0.05, 0.16),
            e(135.0, 0.02, 0.8, -0.1, 0.1),
            e(136.0, -0.20, 1.0, -0.20, -0.20),
            e(137.0, -0.30, 1.0, -0.30, -0.30),
            e(138.0, -0.30, 1.0, -0.31, -0.05),
            e(139.0, -0.30, 1.0, -0.30, -0.30),
            e(140.0, -0.30, 1.0, -0.30, -0.30),
        ];
        let curve: Vec<&PointRow> = curve_owned.iter().collect();
        let (right, left) = bands(&curve, 0.1);
        let z = reversal(&curve, right.unwrap(), left.unwrap());
        assert!(z.is_some_and(|z| z > 135.0 && z < 136.0), "{z:?}");
        let r = robust_metrics(&curve, 0.1, 0.99, z).unwrap();
        assert_eq!(r.right, Some((130.0, 133.0)));
        assert_eq!(r.left, Some((136.0, 137.0)));
        assert_eq!(r.reversal_uncertain, Some((134.0, 136.0)));
        let (_, left) = bands(&curve, 0.1);
        assert!(
            left.unwrap().width() > 3.9,
            "the plain band ignores the slow attractor"
        );
        // A level of 0.75 takes 135 as certain (right): the interval closes to 135–136.
        let r = robust_metrics(&curve, 0.1, 0.75, z).unwrap();
        assert_eq!(r.reversal_uncertain, Some((135.0, 136.0)));
        // Without an ensemble there are no robust metrics.
        let plain: Vec<PointRow> = (0..5).map(|i| point(130.0 + i as f64, 0.2)).collect();
        assert!(robust_metrics(&plain.iter().collect::<Vec<_>>(), 0.1, 0.99, None).is_none());
    }

    /// A curve with a right band 131–134, a reversal at 135.5 and a left band 137–139: the ends
    /// interpolate to where |v| crosses 0.1, the reversal to where v crosses 0.
    #[test]
    fn bands_and_reversal_of_a_known_curve() {
        let v = [
            (130.0, 0.05),
            (131.0, 0.15),
            (132.0, 0.30),
            (133.0, 0.25),
            (134.0, 0.15),
            (135.0, 0.05),
            (136.0, -0.05),
            (137.0, -0.20),
            (138.0, -0.30),
            (139.0, -0.15),
            (140.0, 0.05),
        ];
        let pts: Vec<PointRow> = v.iter().map(|(w, v)| point(*w, *v)).collect();
        let curve: Vec<&PointRow> = pts.iter().collect();
        let (r, l) = bands(&curve, 0.1);
        let (r, l) = (r.unwrap(), l.unwrap());
        assert!(
            (r.from - 130.5).abs() < 1e-12 && (r.to - 134.5).abs() < 1e-12,
            "{r:?}"
        );
        assert_eq!(r.peak_velocity, 0.30);
        assert!((l.from - (136.0 + 1.0 / 3.0)).abs() < 1e-12, "{l:?}");
        assert!((l.to - 139.25).abs() < 1e-12, "{l:?}");
        assert_eq!(l.peak_velocity, -0.30);
        assert_eq!(l.foundation_force_max, 13_900.0);
        let rev = reversal(&curve, r, l).unwrap();
        assert!((rev - 135.5).abs() < 1e-12, "{rev}");
    }

    /// A point whose replicas disagree in sign is not in a band, which splits it.
    #[test]
    fn a_point_whose_replicas_disagree_in_sign_breaks_the_band() {
        let mut pts: Vec<PointRow> = [(131.0, 0.2), (132.0, 0.2), (133.0, 0.2), (134.0, 0.2)]
            .iter()
            .map(|(w, v)| point(*w, *v))
            .collect();
        pts[1].velocity_replica_min = -0.1;
        let curve: Vec<&PointRow> = pts.iter().collect();
        let (r, l) = bands(&curve, 0.1);
        assert_eq!((r.unwrap().from, r.unwrap().to), (133.0, 134.0));
        assert!(l.is_none());
    }

    /// At the defaults the linear response turns from one diagonal to the other between the two
    /// operating points (the paper's reversal lies between 133 and 138 rad/s).
    #[test]
    fn the_linear_response_reverses_between_the_operating_points() {
        let c = frf_direction_changes(&crate::model::Params::default(), 128.0, 141.0);
        assert_eq!(c.len(), 1, "{c:?}");
        assert!((136.0..137.0).contains(&c[0]), "{c:?}");
    }
}
