//! Two runs of one ensemble compared in distribution (issue 34 item 4): the attractors of each
//! point on one side matched to those on the other, and the shares of the runs they hold
//! compared within their intervals. Where the feed has coexisting attractors (137.5–141 rad/s),
//! one start can land on different attractors in an f32 GPU run and an f64 CPU run, so runs
//! compared one by one cannot agree there; what both engines must reproduce is which attractors
//! a point has and how often its starts reach each.
//!
//! **Matching.** Two attractors, one of each side, match when the gap between their velocity
//! ranges [min, max] is at most the per-instance tolerance with each attractor's matching scale
//! (its runs' largest: the standard error of a regular run, the 0.25 s sub-window spread of an
//! irregular one, `output::attractors`) in place of a standard error:
//! `sigmas · √(s_a² + s_b²) + velocity_abs + velocity_rel · min(|v_a|, |v_b|)`. The sigmas are
//! the tolerance's 4, the same as the grouping's `LINK_ERRORS`, so two runs that the grouping
//! would join on one side are matched across sides; the floors are the precision's bias
//! (docs/VALIDATION.md), which a run of the other engine may add to any run. Matching is
//! transitive: the attractors joined through matches form one group, so an attractor that one
//! side splits in two (a chaotic one whose runs happened to leave a gap) is compared with the
//! sum of the two. An attractor, or group, found on one side only has share 0 (k = 0 of n) on
//! the other. Runs that diverged form a group of their own.
//!
//! **Shares.** A group holding k_a of the n_a runs on one side and k_b of n_b on the other
//! agrees when |p_a − p_b| ≤ √(h_a² + h_b²), h being each side's Wilson 95 % half-width on the
//! side facing the other (for p_a > p_b: h_a = p_a − low_a, h_b = high_b − p_b). That is 0
//! lying within Newcombe's hybrid score interval for a difference of two proportions (Newcombe
//! 1998, method 10), which keeps its coverage at k = 0 and k = n, where a Wald interval collapses
//! to a width of 0 (31 of 32 against 32 of 32 would fail it). It treats the two sides as
//! independent samples; both engines run the same K starts, so their shares are positively
//! correlated and the interval is wider than a paired one: it errs towards agreeing, and the
//! 5 % of false disagreements an independent test makes per multi-attractor group is an upper
//! bound. At K = 32, 16/16 against 29/3 fails (a difference of 0.41 against 0.22 allowed),
//! 31/1 against 32/0 passes (0.03 against 0.11).
//!
//! **Target.** A point agrees when all its groups do, and two runs of a study agree in
//! distribution when at least [`TARGET_FRACTION`] = 99 % of the points do: most points have one
//! attractor and agree exactly, so the few false disagreements of the multi-attractor points
//! (at most 5 % of each of their groups) stay below 1 % of a map like fig9's.

use crate::engine::agreement::Tolerance;
use crate::output::attractors::{attractors_of, wilson, Attractor, PointAttractors};
use crate::output::results::{group_points, same_point, ResultRow};
use serde::Serialize;
use std::fmt::Write as _;

/// The fraction of points that must agree in distribution.
pub const TARGET_FRACTION: f64 = 0.99;

/// One side of a group: the attractors it holds (their positions in the side's
/// `PointAttractors`, main first) and the share of the side's runs they hold.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Side {
    pub attractors: Vec<usize>,
    pub runs: usize,
    /// All runs of the point on this side, diverged included.
    pub of: usize,
    pub share: f64,
    pub share_low: f64,
    pub share_high: f64,
    /// The velocity range of the group's runs (NaN for an empty side or the diverged group).
    pub velocity_min: f64,
    pub velocity_max: f64,
    pub irregular: bool,
}

/// Attractors matched across the two sides (either side possibly empty), or the diverged runs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Group {
    pub reference: Side,
    pub candidate: Side,
    pub diverged: bool,
    /// |p_a − p_b| and the allowed √(h_a² + h_b²).
    pub difference: f64,
    pub allowed: f64,
    pub agrees: bool,
}

/// The verdict on one point.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PointMatch {
    pub groups: Vec<Group>,
    pub agrees: bool,
}

/// The velocity gap two attractors of the two sides may have and still be one (m/s).
pub fn velocity_allowed(a: &Attractor, b: &Attractor, tol: &Tolerance) -> f64 {
    let scale = |x: &Attractor| {
        if x.matching_scale.is_finite() {
            x.matching_scale
        } else {
            0.0
        }
    };
    tol.sigmas * scale(a).hypot(scale(b))
        + tol.velocity_abs
        + tol.velocity_rel * a.velocity_mean.abs().min(b.velocity_mean.abs())
}

/// Whether attractor `a` of one side and `b` of the other are one attractor.
pub fn attractors_match(a: &Attractor, b: &Attractor, tol: &Tolerance) -> bool {
    let gap = (b.velocity_min - a.velocity_max).max(a.velocity_min - b.velocity_max);
    gap <= velocity_allowed(a, b, tol)
}

/// Whether a share of `ka` of `na` agrees with `kb` of `nb`: (|p_a − p_b|, the allowed).
pub fn shares_agree(ka: usize, na: usize, kb: usize, nb: usize) -> (f64, f64, bool) {
    let p = |k: usize, n: usize| if n == 0 { 0.0 } else { k as f64 / n as f64 };
    let (pa, pb) = (p(ka, na), p(kb, nb));
    let (la, ha) = wilson(ka, na);
    let (lb, hb) = wilson(kb, nb);
    let allowed = if pa >= pb {
        (pa - la).hypot(hb - pb)
    } else {
        (ha - pa).hypot(pb - lb)
    };
    let difference = (pa - pb).abs();
    (difference, allowed, difference <= allowed)
}

fn find(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

fn side(found: &PointAttractors, members: Vec<usize>) -> Side {
    let runs = members
        .iter()
        .map(|&i| found.attractors[i].runs.len())
        .sum();
    side_holding(found, members, runs)
}

/// A side holding `runs` of the point's runs, in the attractors `members` (none for the
/// diverged runs).
fn side_holding(found: &PointAttractors, members: Vec<usize>, runs: usize) -> Side {
    let of = found.diverged + found.attractors.iter().map(|a| a.runs.len()).sum::<usize>();
    let (share_low, share_high) = wilson(runs, of);
    let held = || members.iter().map(|&i| &found.attractors[i]);
    let irregular_runs: usize = held().filter(|a| a.irregular).map(|a| a.runs.len()).sum();
    Side {
        runs,
        of,
        share: if of == 0 {
            0.0
        } else {
            runs as f64 / of as f64
        },
        share_low,
        share_high,
        velocity_min: held().map(|a| a.velocity_min).fold(f64::NAN, f64::min),
        velocity_max: held().map(|a| a.velocity_max).fold(f64::NAN, f64::max),
        irregular: 2 * irregular_runs > runs,
        attractors: members,
    }
}

fn group(reference: Side, candidate: Side, diverged: bool) -> Group {
    let (difference, allowed, agrees) =
        shares_agree(reference.runs, reference.of, candidate.runs, candidate.of);
    Group {
        reference,
        candidate,
        diverged,
        difference,
        allowed,
        agrees,
    }
}

/// Compare the attractors of one point in two runs (`a` the reference, `b` the candidate).
pub fn match_point(a: &PointAttractors, b: &PointAttractors, tol: &Tolerance) -> PointMatch {
    let (na, nb) = (a.attractors.len(), b.attractors.len());
    let mut parent: Vec<usize> = (0..na + nb).collect();
    for (i, x) in a.attractors.iter().enumerate() {
        for (j, y) in b.attractors.iter().enumerate() {
            if attractors_match(x, y, tol) {
                let (ri, rj) = (find(&mut parent, i), find(&mut parent, na + j));
                parent[ri.max(rj)] = ri.min(rj);
            }
        }
    }
    // Groups in the order of their first attractor: the reference's main first.
    let mut roots: Vec<usize> = Vec::new();
    let mut members: Vec<(Vec<usize>, Vec<usize>)> = Vec::new();
    for node in 0..na + nb {
        let root = find(&mut parent, node);
        let g = match roots.iter().position(|&r| r == root) {
            Some(g) => g,
            None => {
                roots.push(root);
                members.push((Vec::new(), Vec::new()));
                roots.len() - 1
            }
        };
        if node < na {
            members[g].0.push(node);
        } else {
            members[g].1.push(node - na);
        }
    }
    let mut groups: Vec<Group> = members
        .into_iter()
        .map(|(ra, rb)| group(side(a, ra), side(b, rb), false))
        .collect();
    if a.diverged > 0 || b.diverged > 0 {
        let diverged = |found: &PointAttractors| side_holding(found, Vec::new(), found.diverged);
        groups.push(group(diverged(a), diverged(b), true));
    }
    PointMatch {
        agrees: groups.iter().all(|g| g.agrees),
        groups,
    }
}

/// One point of a comparison in distribution.
#[derive(Debug, Clone, Serialize)]
pub struct PointVerdict {
    /// The point's position in the grid (its first run's row over K).
    pub point: usize,
    pub omega_ss: f64,
    pub feed_mass: f64,
    pub eccentricity: f64,
    pub design: Vec<f64>,
    #[serde(flatten)]
    pub verdict: PointMatch,
}

/// Two runs of an ensemble compared point by point in distribution.
#[derive(Debug, Clone, Serialize)]
pub struct DistributionComparison {
    pub points: usize,
    pub agreeing: usize,
    pub fraction: f64,
    pub target: f64,
    /// Points where either side found more than one attractor (the only ones that can
    /// disagree without a bias).
    pub points_with_several_attractors: usize,
    pub tolerance: Tolerance,
    pub disagreements: Vec<PointVerdict>,
}

impl DistributionComparison {
    pub fn meets_target(&self) -> bool {
        self.fraction >= self.target
    }

    /// "N of M points agree in distribution (x %)", the target and the precision's tolerance.
    pub fn summary(&self, tolerance_name: &str) -> String {
        format!(
            "{} of {} points agree in distribution ({:.2} %; target ≥ {} %) under the {tolerance_name} tolerance; {} points have several attractors on either side",
            self.agreeing,
            self.points,
            100.0 * self.fraction,
            100.0 * self.target,
            self.points_with_several_attractors
        )
    }

    /// A table of the disagreeing points, one line per group of attractors (empty when all
    /// agree).
    pub fn disagreement_table(&self) -> String {
        let mut t = String::new();
        if self.disagreements.is_empty() {
            return t;
        }
        t.push_str("| point | ω_ss | feed (kg) | e (m) | attractor | v reference (m/s) | runs reference | v candidate (m/s) | runs candidate | |Δp| | allowed | verdict |\n");
        t.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        let range = |s: &Side, diverged: bool| {
            if diverged {
                "diverged".to_string()
            } else if s.runs == 0 {
                "—".to_string()
            } else {
                format!(
                    "{:+.4} … {:+.4}{}",
                    s.velocity_min,
                    s.velocity_max,
                    if s.irregular { " (irregular)" } else { "" }
                )
            }
        };
        for p in &self.disagreements {
            for (i, g) in p.verdict.groups.iter().enumerate() {
                let _ = writeln!(
                    t,
                    "| {} | {} | {} | {} | {} | {} | {}/{} | {} | {}/{} | {:.3} | {:.3} | {} |",
                    p.point,
                    p.omega_ss,
                    p.feed_mass,
                    p.eccentricity,
                    if g.diverged {
                        "-".to_string()
                    } else {
                        i.to_string()
                    },
                    range(&g.reference, g.diverged),
                    g.reference.runs,
                    g.reference.of,
                    range(&g.candidate, g.diverged),
                    g.candidate.runs,
                    g.candidate.of,
                    g.difference,
                    g.allowed,
                    if g.agrees { "ok" } else { "differs" }
                );
            }
        }
        t
    }
}

/// Compare two runs of one ensemble (`reference`, `candidate`: their rows, points in the same
/// order) point by point; an error names how they are not two runs of one study.
pub fn compare_in_distribution(
    reference: &[ResultRow],
    candidate: &[ResultRow],
    tol: Tolerance,
) -> Result<DistributionComparison, String> {
    let (pa, pb) = (group_points(reference), group_points(candidate));
    if pa.len() != pb.len() {
        return Err(format!(
            "the runs have {} and {} points: not the same study",
            pa.len(),
            pb.len()
        ));
    }
    let mut agreeing = 0;
    let mut several = 0;
    let mut disagreements = Vec::new();
    for (point, (ra, rb)) in pa.iter().zip(&pb).enumerate() {
        if !same_point(&ra[0], &rb[0]) || ra.len() != rb.len() {
            return Err(format!(
                "point {point} (ω {} rad/s, {} kg) has {} runs in one run and {} at (ω {} rad/s, {} kg) in the other: not the same study",
                ra[0].omega_ss,
                ra[0].feed_mass,
                ra.len(),
                rb.len(),
                rb[0].omega_ss,
                rb[0].feed_mass
            ));
        }
        let (fa, fb) = (attractors_of(ra), attractors_of(rb));
        if fa.attractors.len() > 1 || fb.attractors.len() > 1 {
            several += 1;
        }
        let verdict = match_point(&fa, &fb, &tol);
        if verdict.agrees {
            agreeing += 1;
        } else {
            disagreements.push(PointVerdict {
                point,
                omega_ss: ra[0].omega_ss,
                feed_mass: ra[0].feed_mass,
                eccentricity: ra[0].eccentricity,
                design: ra[0].design.clone(),
                verdict,
            });
        }
    }
    let n = pa.len();
    Ok(DistributionComparison {
        points: n,
        agreeing,
        fraction: if n == 0 {
            1.0
        } else {
            agreeing as f64 / n as f64
        },
        target: TARGET_FRACTION,
        points_with_several_attractors: several,
        tolerance: tol,
        disagreements,
    })
}
