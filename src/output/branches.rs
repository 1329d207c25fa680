//! Continuation of attractors along ω (issue 35 item 1): the attractors of neighbouring points
//! of one line of the map (one design, eccentricity and feed mass; ω ascending, as the grid
//! runs) are matched by feature distance, so that an attractor keeps its `branch` id along the
//! line, and branches appear, end and overlap where the machine's motions do. The model is
//! Attractors.jl's `global_continuation` with matching by feature distance; here the matching is
//! one-to-one and greedy (the closest pair first), so it is a pure function of the two points.
//!
//! **Distance.** Between attractor a (at ω_a) and b (at ω_b, the next point of the line):
//! d² = (Δv / s_v)² + (Δa_x / s_x)² + (Δa_y / s_y)², with
//! s_v = [`VELOCITY_RATE`]·|Δω| + the half-ranges of both attractors' run velocities (an
//! irregular attractor is wide) + 4 combined standard errors, and s_x, s_y =
//! [`AMPLITUDE_RATE`]·|Δω| of the mean of the two amplitudes. Pairs with d ≤ 1 may match, the
//! closest first. The rates bound how fast one motion's features change with ω: measured on
//! fig9's left band (137–141 rad/s, the points' means between neighbours 0.25 rad/s apart), v
//! changes by at most 1.7 m/s per rad/s (median 0.4) and the amplitudes by at most 2.8 of their
//! size per rad/s (median 0.3–0.6); the rates are set above both maxima, so at fig9's resolution
//! nearly every pair may match and the closest-first rule decides (as Attractors.jl's default,
//! an unbounded threshold, does), while a finer ω grid tightens the match in proportion. The
//! amplitudes tell apart two motions whose velocities cross, which velocity alone cannot.

use crate::output::attractors::AttractorRow;

/// How fast one branch's velocity may change with ω ((m/s) per (rad/s)).
pub const VELOCITY_RATE: f64 = 2.0;
/// How fast one branch's trough amplitudes may change with ω (relative, per rad/s).
pub const AMPLITUDE_RATE: f64 = 3.0;

/// The feature distance of two attractors at neighbouring points (1: the edge of a match).
pub fn distance(a: &AttractorRow, b: &AttractorRow) -> f64 {
    let step = (b.omega_ss - a.omega_ss).abs();
    let half = |r: &AttractorRow| 0.5 * (r.velocity_max - r.velocity_min).abs();
    let s_v =
        VELOCITY_RATE * step + half(a) + half(b) + 4.0 * a.velocity_stderr.hypot(b.velocity_stderr);
    let rel = |x: f64, y: f64| {
        let s = AMPLITUDE_RATE * step * 0.5 * (x.abs() + y.abs());
        if s > 0.0 {
            (x - y) / s
        } else {
            0.0
        }
    };
    let dv = (a.velocity_mean - b.velocity_mean) / s_v;
    (dv * dv + rel(a.amp_x, b.amp_x).powi(2) + rel(a.amp_y, b.amp_y).powi(2)).sqrt()
}

/// Assigns branch ids point by point, in grid order. Ids are unique over the study: a branch
/// that ends is never resumed by a later attractor of its line.
#[derive(Debug, Default)]
pub struct BranchTracker {
    line: Option<(f64, f64, Vec<f64>)>,
    previous: Vec<AttractorRow>,
    next_id: u32,
}

impl BranchTracker {
    /// Set the `branch` of the attractors of the next point (all of one point).
    pub fn assign(&mut self, point: &mut [AttractorRow]) {
        let Some(first) = point.first() else {
            return;
        };
        let line = (first.eccentricity, first.feed_mass, first.design.clone());
        if self.line.as_ref() != Some(&line) {
            self.previous.clear();
            self.line = Some(line);
        }
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (i, a) in self.previous.iter().enumerate() {
            for (j, b) in point.iter().enumerate() {
                let d = distance(a, b);
                if d <= 1.0 {
                    pairs.push((d, i, j));
                }
            }
        }
        pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
        let mut taken_prev = vec![false; self.previous.len()];
        let mut matched: Vec<Option<u32>> = vec![None; point.len()];
        for (_, i, j) in pairs {
            if !taken_prev[i] && matched[j].is_none() {
                taken_prev[i] = true;
                matched[j] = Some(self.previous[i].branch);
            }
        }
        for (row, m) in point.iter_mut().zip(matched) {
            row.branch = m.unwrap_or_else(|| {
                let id = self.next_id;
                self.next_id += 1;
                id
            });
        }
        self.previous = point.to_vec();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn attractor(omega: f64, v: f64, amp_x: f64) -> AttractorRow {
        AttractorRow {
            omega_ss: omega,
            feed_mass: 20.0,
            eccentricity: 0.086,
            attractor: 0,
            branch: u32::MAX,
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
            phidot_mean: omega,
            amp_x,
            amp_y: 1e-3,
            vibration_angle_deg: 45.0,
            elim1_amp: 0.0,
            elim2_amp: 0.0,
            irregularity: 1e-4,
            run_list: String::new(),
            design: vec![],
        }
    }

    fn track(points: Vec<Vec<AttractorRow>>) -> Vec<Vec<(f64, u32)>> {
        let mut t = BranchTracker::default();
        points
            .into_iter()
            .map(|mut p| {
                t.assign(&mut p);
                p.iter().map(|a| (a.velocity_mean, a.branch)).collect()
            })
            .collect()
    }

    #[test]
    fn two_branches_whose_velocities_cross_keep_their_ids_by_their_amplitudes() {
        // A rises 0.10 → 0.16 at 1 mm, B falls 0.16 → 0.10 at 2 mm: at the crossing their
        // velocities are 0.02 apart, closer than each one's step.
        let points: Vec<Vec<AttractorRow>> = (0..4)
            .map(|i| {
                let w = 139.0 + 0.25 * i as f64;
                vec![
                    attractor(w, 0.10 + 0.02 * i as f64, 1e-3),
                    attractor(w, 0.16 - 0.02 * i as f64, 2e-3),
                ]
            })
            .collect();
        let ids = track(points);
        for p in &ids {
            // A (rising) is listed first at every point.
            assert_eq!((p[0].1, p[1].1), (0, 1), "{ids:?}");
        }
    }

    #[test]
    fn a_branch_that_ends_is_not_resumed_and_a_new_one_gets_a_new_id() {
        let w = |i: usize| 139.0 + 0.25 * i as f64;
        let points = vec![
            vec![attractor(w(0), -0.30, 1e-3), attractor(w(0), 0.10, 2e-3)],
            vec![attractor(w(1), -0.31, 1e-3), attractor(w(1), 0.11, 2e-3)],
            // B ends here: only A goes on.
            vec![attractor(w(2), -0.32, 1e-3)],
            // A motion near where B was appears: a new branch, not B again.
            vec![attractor(w(3), -0.33, 1e-3), attractor(w(3), 0.12, 2e-3)],
            // A jumps by 1 m/s within 0.25 rad/s (beyond 2 m/s per rad/s): A ends and a new
            // branch begins.
            vec![attractor(w(4), 0.12, 2e-3), attractor(w(4), -1.33, 1e-3)],
        ];
        let ids = track(points);
        assert_eq!(ids[0], [(-0.30, 0), (0.10, 1)]);
        assert_eq!(ids[1], [(-0.31, 0), (0.11, 1)]);
        assert_eq!(ids[2], [(-0.32, 0)]);
        assert_eq!(ids[3], [(-0.33, 0), (0.12, 2)]);
        assert_eq!(ids[4], [(0.12, 2), (-1.33, 3)]);
    }

    #[test]
    fn a_new_line_of_the_map_starts_new_branches() {
        let mut t = BranchTracker::default();
        let mut a = vec![attractor(139.0, 0.1, 1e-3)];
        t.assign(&mut a);
        let mut b = vec![attractor(139.0, 0.1, 1e-3)];
        b[0].feed_mass = 30.0;
        t.assign(&mut b);
        assert_eq!((a[0].branch, b[0].branch), (0, 1));
    }
}
