//! The bracketing search in ω (issue 23, item 3): each design's band edges and reversal found by
//! refining where they are instead of by a dense ω grid. The generation's study runs a coarse
//! operating grid; then, round by round, every gap between neighbouring points of a curve (one
//! design, feed mass and eccentricity) that holds one of the values the metrics read — an edge of
//! the right or left band or the reversal, as `study::figures::designs` finds them on the points
//! so far — and across which v changes sign (the reversal) or s·v − threshold does (an edge of
//! the right, s = +1, or left, s = −1, band), and that is wider than the tolerance, gets two new
//! points: the false-position estimate of the root ± a quarter
//! of the tolerance. When the curve is close to linear in the gap the root falls between the two
//! and the gap is closed in one round; otherwise the bracket still shrinks to one side of the
//! estimate and the next round estimates again. The metrics are then those of
//! `study::figures::designs` over all the points, sorted in ω, so a band edge is interpolated
//! between points a tolerance apart instead of a grid step apart. Every round of a generation
//! is one engine batch over all its designs. Only the edges and the reversal are refined: a
//! peak velocity, amplitude or force inside a band is read from the points the search has.

use crate::engine::Status;
use crate::output::results::PointRow;
use serde::{Deserialize, Serialize};

/// `[bracket]` of an optimisation file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bracket {
    /// Rounds of refinement after the coarse grid (each one engine batch).
    pub rounds: u32,
    /// The width (rad/s) below which a bracket is closed.
    pub tolerance: f64,
}

/// The largest number of rounds a file may ask for.
pub const MAX_ROUNDS: u32 = 20;

fn usable(p: &PointRow) -> bool {
    p.status != Status::Diverged && p.velocity_mean.is_finite()
}

/// The ω to add to one curve (its points sorted by ω) for the next round, in increasing order;
/// empty when every bracket is closed. Only the gaps that hold one of `roots` (the band edges and
/// the reversal the metrics interpolated on these points) are refined: a sign change elsewhere
/// (v can flip back and forth above the reversal, where the response is not smooth in ω) is no
/// value the judgement reads, and chasing it would cost as much as the dense grid.
pub fn next_omegas(curve: &[&PointRow], threshold: f64, tolerance: f64, roots: &[f64]) -> Vec<f64> {
    let pts: Vec<&PointRow> = curve.iter().copied().filter(|p| usable(p)).collect();
    let h = tolerance / 4.0;
    let mut out: Vec<f64> = Vec::new();
    for w in pts.windows(2) {
        let (a, b) = (w[0], w[1]);
        let gap = b.omega_ss - a.omega_ss;
        if gap <= tolerance || !roots.iter().any(|r| *r > a.omega_ss && *r < b.omega_ss) {
            continue;
        }
        let (va, vb) = (a.velocity_mean, b.velocity_mean);
        // The functions whose sign change marks a root: v itself, and s·v − threshold.
        for (fa, fb) in [
            (va, vb),
            (va - threshold, vb - threshold),
            (-va - threshold, -vb - threshold),
        ] {
            if fa * fb >= 0.0 {
                continue;
            }
            let estimate = a.omega_ss + fa / (fa - fb) * gap;
            // Both points strictly inside the gap, h from its ends at least.
            let x = estimate.clamp(a.omega_ss + 2.0 * h, b.omega_ss - 2.0 * h);
            for x in [x - h, x + h] {
                out.push(x);
            }
        }
    }
    out.sort_by(f64::total_cmp);
    // Two roots in one gap (an edge next to the reversal) may ask for nearly the same points.
    out.dedup_by(|x, y| (*x - *y).abs() < h / 2.0);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(omega: f64, v: f64) -> PointRow {
        PointRow {
            omega_ss: omega,
            feed_mass: 20.0,
            eccentricity: 0.086,
            replicas: 1,
            status: Status::Ok,
            velocity_mean: v,
            velocity_stderr: 0.0,
            velocity_replica_min: v,
            velocity_replica_max: v,
            phidot_mean: omega,
            amp_x: 0.0,
            amp_y: 0.0,
            vibration_angle_deg: 0.0,
            elim1_amp: 0.0,
            elim2_amp: 0.0,
            throw_coefficient: 0.0,
            foundation_force_peak: 0.0,
            instance_time: 0.0,
            design: vec![],
            ensemble: None,
        }
    }

    /// Every interpolated root of v, v − threshold and −v − threshold on the points: what the
    /// metrics would read if every crossing were an edge or the reversal.
    fn crossings(curve: &[&PointRow], threshold: f64) -> Vec<f64> {
        let mut out = Vec::new();
        for w in curve.windows(2) {
            for off in [0.0, threshold, -threshold] {
                let (fa, fb) = (w[0].velocity_mean - off, w[1].velocity_mean - off);
                if fa * fb < 0.0 {
                    out.push(w[0].omega_ss + fa / (fa - fb) * (w[1].omega_ss - w[0].omega_ss));
                }
            }
        }
        out
    }

    /// Rounds of the search on a known smooth curve, v(ω) = 0.1·sin(ω − 133): its roots (the
    /// reversal at 133 + π and the edges where |v| = 0.05) are each bracketed within the
    /// tolerance after a few rounds, starting from a grid 2 rad/s apart.
    #[test]
    fn the_rounds_close_every_bracket_around_the_curves_roots() {
        let f = |w: f64| 0.1 * (w - 133.0).sin();
        let (threshold, tol) = (0.05, 0.02);
        let mut omegas: Vec<f64> = (0..=5).map(|i| 132.0 + 2.0 * i as f64).collect();
        let mut rounds = 0;
        loop {
            let pts: Vec<PointRow> = omegas.iter().map(|&w| point(w, f(w))).collect();
            let curve: Vec<&PointRow> = pts.iter().collect();
            let new = next_omegas(&curve, threshold, tol, &crossings(&curve, threshold));
            if new.is_empty() {
                break;
            }
            assert!(new.iter().all(|w| !omegas.contains(w)), "a point twice");
            omegas.extend(new);
            omegas.sort_by(f64::total_cmp);
            rounds += 1;
            assert!(rounds <= 6, "did not converge: {omegas:?}");
        }
        // Roots in [132, 142]: v = 0 at 133 + π; |v| = 0.05 at 133 + π/6, 133 + 5π/6,
        // 133 + 7π/6, 133 + 11π/6 (and v = 0 at 133 itself).
        use std::f64::consts::PI;
        let roots = [
            0.0,
            PI / 6.0,
            5.0 * PI / 6.0,
            PI,
            7.0 * PI / 6.0,
            11.0 * PI / 6.0,
        ];
        for r in roots.map(|r| 133.0 + r) {
            let below = omegas
                .iter()
                .copied()
                .filter(|w| *w <= r)
                .fold(f64::MIN, f64::max);
            let above = omegas
                .iter()
                .copied()
                .filter(|w| *w >= r)
                .fold(f64::MAX, f64::min);
            assert!(above - below <= tol, "root {r}: bracket [{below}, {above}]");
        }
        // Far fewer points than a grid at the tolerance (500 over the 10 rad/s).
        assert!(omegas.len() < 60, "{} points", omegas.len());
    }

    /// A closed bracket, a gap without a sign change and a diverged point ask for nothing.
    #[test]
    fn nothing_is_asked_where_no_root_is_open() {
        let mut pts = vec![point(130.0, 0.2), point(131.0, 0.3), point(131.01, -0.2)];
        let mut bad = point(132.0, f64::NAN);
        bad.status = Status::Diverged;
        pts.push(bad);
        pts.push(point(133.0, 0.3));
        let curve: Vec<&PointRow> = pts.iter().collect();
        // 131.01 → 133 (skipping the diverged point) changes sign: that gap is refined, the
        // others are not.
        let roots = crossings(&[&pts[0], &pts[1], &pts[2], &pts[4]], 0.05);
        let new = next_omegas(&curve, 0.05, 0.02, &roots);
        assert!(
            !new.is_empty() && new.iter().all(|w| *w > 131.01 && *w < 133.0),
            "{new:?}"
        );
        // A sign change whose gap holds no value the metrics read is left alone.
        assert!(next_omegas(&curve, 0.05, 0.02, &[130.5]).is_empty());
    }
}
