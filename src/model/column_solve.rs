//! The per-column problem of the implicit feed step: a strictly convex quadratic programme
//! with box constraints and a tridiagonal matrix,
//!
//!   minimise ½ xᵀA x − bᵀx  subject to  lo ≤ x ≤ hi,
//!
//! whose optimality conditions are exactly the set-valued contact laws of one column solved in
//! the end-of-step velocities (a mixed LCP). A is a Stieltjes matrix (symmetric positive
//! definite, off-diagonal ≤ 0): the interface graph of a column is a chain, so A couples each
//! interface with its two neighbours only.
//!
//! The solver is a primal–dual active-set method: guess which unknowns sit at a bound, solve the
//! tridiagonal system of the rest (Thomas' algorithm; bound rows become identity rows), move the
//! unknowns that violate their bound or whose multiplier has the wrong sign, repeat. For M-matrices
//! it settles in a few passes from a good guess; a pass limit guards it, and projected
//! Gauss–Seidel to a tolerance finishes the rare problem that reaches the limit. The same algorithm
//! is written in WGSL as `column_solve` in shaders/column_solve.wgsl.

use super::lane::Lane;

/// Where an unknown sits in the active-set guess.
pub const FREE: u8 = 0;
pub const AT_LO: u8 = 1;
pub const AT_HI: u8 = 2;

/// The layer count a column solve and the feed step are compiled for: 0 takes it from the
/// problem at run time; [`COMPILED_LAYERS`] fixes it, so that every loop over a column's
/// unknowns has a known trip count and unrolls (`Conveyor::step_implicit` picks it where the feed
/// has that many layers). The operations and their order are the same either way, so the
/// results are the same bit for bit.
pub const RUNTIME_LAYERS: usize = 0;

/// The layer count compiled in for the default feed (5 × 4): with it the lane step runs 1.3×
/// and the scalar step 1.1× faster than with the count read at run time (BENCHMARKS.md, issue
/// 22 round 6), because loops of unknown trip count over four-lane vectors are vectorised across
/// the loop, not across the lanes.
pub const COMPILED_LAYERS: usize = 4;

/// `N`, or `n` where `N` is [`RUNTIME_LAYERS`].
#[inline(always)]
pub fn layers<const N: usize>(n: usize) -> usize {
    if N == RUNTIME_LAYERS {
        n
    } else {
        debug_assert_eq!(n, N, "a feed step compiled for {N} layers run on {n}");
        N
    }
}

/// Largest number of active-set passes before projected Gauss–Seidel takes over.
pub fn max_passes(n: usize) -> usize {
    2 * n + 4
}

/// Sweeps of the fallback projected Gauss–Seidel.
pub const FALLBACK_SWEEPS: usize = 200;

/// What one solve took.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SolveReport {
    /// Active-set passes (tridiagonal solves).
    pub passes: u32,
    /// True when the pass limit was reached and projected Gauss–Seidel finished the solve.
    pub fallback: bool,
}

/// Totals over many solves: how many, their active-set passes, how many needed the fallback.
/// The CPU's column scratch and the GPU kernel's per-instance counters both report these.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct SolveCounts {
    pub solves: u64,
    pub passes: u64,
    pub fallbacks: u64,
}

impl SolveCounts {
    pub fn record(&mut self, report: SolveReport) {
        self.solves += 1;
        self.passes += report.passes as u64;
        self.fallbacks += report.fallback as u64;
    }

    /// Count a lane group's solve: one solve per lane.
    pub fn record_lanes(&mut self, report: LaneSolveReport) {
        self.solves += report.lanes as u64;
        self.passes += report.passes as u64;
        self.fallbacks += report.fallbacks as u64;
    }

    /// The totals of both.
    pub fn merge(self, other: SolveCounts) -> SolveCounts {
        SolveCounts {
            solves: self.solves + other.solves,
            passes: self.passes + other.passes,
            fallbacks: self.fallbacks + other.fallbacks,
        }
    }
}

/// One box-constrained tridiagonal QP of size n = `diag.len()` (per lane in a lane group: every
/// lane its own problem of the same size). `off[j]` couples j and j + 1 (length n − 1, or n
/// with the last entry ignored).
pub struct BoxQp<'a, L = f64> {
    pub diag: &'a [L],
    pub off: &'a [L],
    pub rhs: &'a [L],
    pub lo: &'a [L],
    pub hi: &'a [L],
}

impl<L: Lane> BoxQp<'_, L> {
    pub fn len(&self) -> usize {
        self.diag.len()
    }

    pub fn is_empty(&self) -> bool {
        self.diag.is_empty()
    }

    /// Residual r = A x − b at row j (the gradient of the objective).
    #[inline(always)]
    pub fn residual(&self, x: &[L], j: usize) -> L {
        self.residual_of::<RUNTIME_LAYERS>(x, j)
    }

    /// [`BoxQp::residual`] with the size compiled in (see [`layers`]).
    #[inline(always)]
    fn residual_of<const N: usize>(&self, x: &[L], j: usize) -> L {
        let n = layers::<N>(self.len());
        let mut r = self.diag[j] * x[j] - self.rhs[j];
        if j > 0 {
            r += self.off[j - 1] * x[j - 1];
        }
        if j + 1 < n {
            r += self.off[j] * x[j + 1];
        }
        r
    }

    /// Scale of the problem's numbers, for the tolerances, in one pass: the largest finite
    /// bound or right side over the smallest diagonal (≥ 1 for the column matrices), and that
    /// times the largest diagonal for the residuals.
    #[inline(always)]
    fn scale<const N: usize>(&self) -> (L, L) {
        let zero = L::splat(0.0);
        let mut bound = zero;
        let mut rhs = zero;
        let mut d_min = L::splat(f64::INFINITY);
        let mut d_max = zero;
        for j in 0..layers::<N>(self.len()) {
            let (lo, hi) = (self.lo[j].abs(), self.hi[j].abs());
            bound = L::select(lo.is_finite(), bound.max(lo), bound);
            bound = L::select(hi.is_finite(), bound.max(hi), bound);
            rhs = rhs.max(self.rhs[j].abs());
            d_min = d_min.min(self.diag[j]);
            d_max = d_max.max(self.diag[j]);
        }
        let x_scale = bound.max(rhs / d_min);
        (x_scale, rhs.max(x_scale * d_max))
    }
}

/// Solve `qp` into `x`. `set` holds the initial active-set guess (FREE / AT_LO / AT_HI per
/// unknown) and returns the final one; `work` needs 2n entries. Unknowns with lo == hi are fixed.
/// (The scalar form of [`solve_lanes`], which the model uses.)
pub fn solve(qp: &BoxQp, x: &mut [f64], set: &mut [u8], work: &mut [f64]) -> SolveReport {
    let n = qp.len();
    let mut at_lo: Vec<bool> = set.iter().map(|&c| c == AT_LO).collect();
    let mut at_hi: Vec<bool> = set.iter().map(|&c| c == AT_HI).collect();
    let rep = solve_lanes::<f64, RUNTIME_LAYERS>(qp, x, &mut at_lo[..n], &mut at_hi[..n], work);
    for j in 0..n {
        set[j] = if at_lo[j] {
            AT_LO
        } else if at_hi[j] {
            AT_HI
        } else {
            FREE
        };
    }
    SolveReport {
        passes: rep.passes,
        fallback: rep.fallbacks > 0,
    }
}

/// What one lane group's solve took, summed over its lanes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LaneSolveReport {
    /// Lanes solved.
    pub lanes: u32,
    /// Active-set passes over the lanes (a lane's passes end where its active set settles).
    pub passes: u32,
    /// Lanes that reached the pass limit and were finished by projected Gauss–Seidel.
    pub fallbacks: u32,
}

/// [`solve`] for every lane of a lane group at once: the active set as two masks per unknown
/// (`at_lo`, `at_hi`; neither = free). The passes run, masked, until every lane's active set
/// has settled; a lane whose set has settled repeats its last pass exactly (same set, same
/// Thomas solve), so each lane's result is bit for bit the scalar solve's of its problem.
/// `N`: the problem's size compiled in, or [`RUNTIME_LAYERS`] (see [`layers`]).
#[inline(always)]
pub fn solve_lanes<L: Lane, const N: usize>(
    qp: &BoxQp<L>,
    x: &mut [L],
    at_lo: &mut [L::Mask],
    at_hi: &mut [L::Mask],
    work: &mut [L],
) -> LaneSolveReport {
    let n = layers::<N>(qp.len());
    let mut report = LaneSolveReport {
        lanes: L::LANES as u32,
        ..Default::default()
    };
    if n == 0 {
        return report;
    }
    // Every slice cut to n once, so that the loops below index without bounds checks.
    let (lo, hi) = (&qp.lo[..n], &qp.hi[..n]);
    let (x, at_lo, at_hi) = (&mut x[..n], &mut at_lo[..n], &mut at_hi[..n]);
    // Every unknown fixed (a column in flight, or friction without normal force): no solve.
    let mut all_fixed = L::mask(true);
    for j in 0..n {
        all_fixed = L::and(all_fixed, lo[j].leq(hi[j]));
    }
    if L::all(all_fixed) {
        x.copy_from_slice(lo);
        return report;
    }
    let (x_scale, r_scale) = qp.scale::<N>();
    // Relative tolerances: the KKT signs are decided beyond round-off of the solve (in the
    // lanes' own arithmetic: f32 lanes round 2^29 times coarser than f64).
    let eps = L::splat(64.0 * L::EPSILON);
    let x_tol = eps * x_scale;
    let r_tol = eps * r_scale;
    for j in 0..n {
        let fixed = lo[j].leq(hi[j]);
        at_lo[j] = L::or(at_lo[j], fixed);
        at_hi[j] = L::and(at_hi[j], L::not(fixed));
    }
    let (c_prime, d_prime) = work[..2 * n].split_at_mut(n);
    let mut active = L::not(all_fixed);
    for _ in 0..max_passes(n) {
        report.passes += L::count(active);
        thomas_on_free_set::<L, N>(qp, at_lo, at_hi, x, c_prime, d_prime);
        let mut changed = L::mask(false);
        for j in 0..n {
            let fixed = lo[j].leq(hi[j]);
            let (l, h) = (at_lo[j], at_hi[j]);
            let bound = L::or(l, h);
            let free = L::not(bound);
            let to_lo = L::and(free, x[j].llt(lo[j] - x_tol));
            let to_hi = L::and(L::and(free, L::not(to_lo)), x[j].lgt(hi[j] + x_tol));
            // The multiplier of a bound unknown (the residual), where any lane has one.
            let (lo_free, hi_free) = if L::any(bound) {
                let r = qp.residual_of::<N>(x, j);
                (
                    L::and(L::and(l, L::not(fixed)), r.llt(-r_tol)),
                    L::and(h, r.lgt(r_tol)),
                )
            } else {
                (L::mask(false), L::mask(false))
            };
            at_lo[j] = L::or(L::and(l, L::not(lo_free)), to_lo);
            at_hi[j] = L::or(L::and(h, L::not(hi_free)), to_hi);
            changed = L::or(changed, L::or(L::or(to_lo, to_hi), L::or(lo_free, hi_free)));
        }
        active = L::and(changed, L::not(all_fixed));
        if !L::any(active) {
            break;
        }
    }
    // `active` now holds the lanes that reached the pass limit.
    if L::any(active) {
        report.fallbacks = L::count(active);
        projected_gauss_seidel(qp, x, r_tol, active);
    }
    for j in 0..n {
        let clamped = x[j].max(lo[j]).min(hi[j]);
        x[j] = L::select(all_fixed, lo[j], L::select(active, x[j], clamped));
    }
    report
}

/// Thomas' algorithm for A x = b with the rows of bound unknowns replaced by x_j = bound.
#[inline(always)]
fn thomas_on_free_set<L: Lane, const N: usize>(
    qp: &BoxQp<L>,
    at_lo: &[L::Mask],
    at_hi: &[L::Mask],
    x: &mut [L],
    c_prime: &mut [L],
    d_prime: &mut [L],
) {
    let n = layers::<N>(qp.len());
    let (diag, rhs, lo, hi) = (&qp.diag[..n], &qp.rhs[..n], &qp.lo[..n], &qp.hi[..n]);
    let (at_lo, at_hi) = (&at_lo[..n], &at_hi[..n]);
    let (x, c_prime, d_prime) = (&mut x[..n], &mut c_prime[..n], &mut d_prime[..n]);
    let off = &qp.off[..n - 1];
    let (zero, one) = (L::splat(0.0), L::splat(1.0));
    let (mut cp_prev, mut dp_prev) = (zero, zero);
    for j in 0..n {
        let free = L::not(L::or(at_lo[j], at_hi[j]));
        let a = if j > 0 {
            L::select(free, off[j - 1], zero)
        } else {
            zero
        };
        let b = L::select(free, diag[j], one);
        let c = if j + 1 < n {
            L::select(free, off[j], zero)
        } else {
            zero
        };
        let d = L::select(free, rhs[j], L::select(at_lo[j], lo[j], hi[j]));
        let denom = b - a * cp_prev;
        cp_prev = c / denom;
        dp_prev = (d - a * dp_prev) / denom;
        c_prime[j] = cp_prev;
        d_prime[j] = dp_prev;
    }
    x[n - 1] = d_prime[n - 1];
    for j in (0..n - 1).rev() {
        x[j] = d_prime[j] - c_prime[j] * x[j + 1];
    }
}

/// Projected Gauss–Seidel from the current x until no unknown moves by more than the tolerance,
/// in the lanes of `on` only.
fn projected_gauss_seidel<L: Lane>(qp: &BoxQp<L>, x: &mut [L], r_tol: L, mut on: L::Mask) {
    let n = qp.len();
    for _ in 0..FALLBACK_SWEEPS {
        let mut largest = L::splat(0.0);
        for j in 0..n {
            let r = qp.residual(x, j);
            let new = (x[j] - r / qp.diag[j]).max(qp.lo[j]).min(qp.hi[j]);
            largest = largest.max((new - x[j]).abs() * qp.diag[j]);
            x[j] = L::select(on, new, x[j]);
        }
        on = L::and(on, L::not(largest.lle(r_tol)));
        if !L::any(on) {
            break;
        }
    }
}

/// How far `x` is from satisfying the optimality conditions, in units of the residual: the
/// largest bound violation (times the diagonal) or wrong-signed multiplier. Zero means exact.
pub fn kkt_violation(qp: &BoxQp, x: &[f64]) -> f64 {
    let mut worst: f64 = 0.0;
    for j in 0..qp.len() {
        let d = qp.diag[j];
        worst = worst.max((qp.lo[j] - x[j]).max(x[j] - qp.hi[j]).max(0.0) * d);
        let r = qp.residual(x, j);
        let at_lo = x[j] <= qp.lo[j];
        let at_hi = x[j] >= qp.hi[j];
        let wrong = match (at_lo, at_hi) {
            (true, true) => 0.0,
            (true, false) => (-r).max(0.0),
            (false, true) => r.max(0.0),
            (false, false) => r.abs(),
        };
        worst = worst.max(wrong);
    }
    worst
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::model::test_rng::Lcg;

    /// The column matrix L of an n-layer chain on a trough plus a diagonal shift.
    fn chain(n: usize, shift: f64) -> (Vec<f64>, Vec<f64>) {
        let diag = (0..n)
            .map(|j| if j == 0 { 1.0 } else { 2.0 } + shift)
            .collect();
        (diag, vec![-1.0; n.saturating_sub(1)])
    }

    #[test]
    fn active_set_solution_satisfies_the_optimality_conditions_on_random_problems() {
        let mut rng = Lcg(11);
        for trial in 0..20_000 {
            let n = 1 + trial % 6;
            let (diag, off) = chain(
                n,
                if trial % 3 == 0 {
                    rng.uniform() * 3.0
                } else {
                    0.0
                },
            );
            let rhs: Vec<f64> = (0..n).map(|_| (rng.uniform() - 0.5) * 200.0).collect();
            let lo: Vec<f64> = (0..n).map(|_| rng.uniform() * 20.0 - 5.0).collect();
            let hi: Vec<f64> = lo
                .iter()
                .map(|l| {
                    let r = rng.uniform();
                    if r < 0.1 {
                        *l
                    } else if r < 0.2 {
                        f64::INFINITY
                    } else {
                        l + r * 40.0
                    }
                })
                .collect();
            let qp = BoxQp {
                diag: &diag,
                off: &off,
                rhs: &rhs,
                lo: &lo,
                hi: &hi,
            };
            let mut x = vec![0.0; n];
            let mut set = vec![FREE; n];
            let mut work = vec![0.0; 2 * n];
            let rep = solve(&qp, &mut x, &mut set, &mut work);
            assert!(!rep.fallback, "trial {trial} needed the fallback");
            let v = kkt_violation(&qp, &x);
            assert!(v < 1e-9, "trial {trial}: KKT violation {v}, x = {x:?}");
        }
    }
}
