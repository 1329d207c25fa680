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
//! is written in WGSL as `column_solve` in shaders/conveyor.wgsl.

/// Where an unknown sits in the active-set guess.
pub const FREE: u8 = 0;
pub const AT_LO: u8 = 1;
pub const AT_HI: u8 = 2;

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

    /// The totals of both.
    pub fn merge(self, other: SolveCounts) -> SolveCounts {
        SolveCounts {
            solves: self.solves + other.solves,
            passes: self.passes + other.passes,
            fallbacks: self.fallbacks + other.fallbacks,
        }
    }
}

/// One box-constrained tridiagonal QP of size n = `diag.len()`. `off[j]` couples j and j + 1
/// (length n − 1, or n with the last entry ignored).
pub struct BoxQp<'a> {
    pub diag: &'a [f64],
    pub off: &'a [f64],
    pub rhs: &'a [f64],
    pub lo: &'a [f64],
    pub hi: &'a [f64],
}

impl BoxQp<'_> {
    pub fn len(&self) -> usize {
        self.diag.len()
    }

    pub fn is_empty(&self) -> bool {
        self.diag.is_empty()
    }

    /// Residual r = A x − b at row j (the gradient of the objective).
    #[inline]
    pub fn residual(&self, x: &[f64], j: usize) -> f64 {
        let n = self.len();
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
    fn scale(&self) -> (f64, f64) {
        let mut bound: f64 = 0.0;
        let mut rhs: f64 = 0.0;
        let mut d_min = f64::INFINITY;
        let mut d_max: f64 = 0.0;
        for j in 0..self.len() {
            let (lo, hi) = (self.lo[j].abs(), self.hi[j].abs());
            if lo.is_finite() {
                bound = bound.max(lo);
            }
            if hi.is_finite() {
                bound = bound.max(hi);
            }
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
pub fn solve(qp: &BoxQp, x: &mut [f64], set: &mut [u8], work: &mut [f64]) -> SolveReport {
    let n = qp.len();
    let mut report = SolveReport::default();
    if n == 0 {
        return report;
    }
    // Every slice cut to n once, so that the loops below index without bounds checks.
    let (lo, hi) = (&qp.lo[..n], &qp.hi[..n]);
    let (x, set) = (&mut x[..n], &mut set[..n]);
    // Every unknown fixed (a column in flight, or friction without normal force): no solve.
    if lo.iter().zip(hi).all(|(l, h)| l == h) {
        x.copy_from_slice(lo);
        return report;
    }
    let (x_scale, r_scale) = qp.scale();
    // Relative tolerances: the KKT signs are decided beyond round-off of the solve.
    let x_tol = 64.0 * f64::EPSILON * x_scale;
    let r_tol = 64.0 * f64::EPSILON * r_scale;
    for j in 0..n {
        if lo[j] == hi[j] {
            set[j] = AT_LO;
        }
    }
    let (c_prime, d_prime) = work[..2 * n].split_at_mut(n);
    for _ in 0..max_passes(n) {
        report.passes += 1;
        thomas_on_free_set(qp, set, x, c_prime, d_prime);
        let mut changed = false;
        for j in 0..n {
            let fixed = lo[j] == hi[j];
            match set[j] {
                FREE => {
                    if x[j] < lo[j] - x_tol {
                        set[j] = AT_LO;
                        changed = true;
                    } else if x[j] > hi[j] + x_tol {
                        set[j] = AT_HI;
                        changed = true;
                    }
                }
                AT_LO if !fixed => {
                    if qp.residual(x, j) < -r_tol {
                        set[j] = FREE;
                        changed = true;
                    }
                }
                AT_HI => {
                    if qp.residual(x, j) > r_tol {
                        set[j] = FREE;
                        changed = true;
                    }
                }
                _ => {}
            }
        }
        if !changed {
            clamp(qp, x);
            return report;
        }
    }
    report.fallback = true;
    projected_gauss_seidel(qp, x, r_tol);
    report
}

/// Thomas' algorithm for A x = b with the rows of bound unknowns replaced by x_j = bound.
fn thomas_on_free_set(
    qp: &BoxQp,
    set: &[u8],
    x: &mut [f64],
    c_prime: &mut [f64],
    d_prime: &mut [f64],
) {
    let n = qp.len();
    let (diag, rhs, lo, hi) = (&qp.diag[..n], &qp.rhs[..n], &qp.lo[..n], &qp.hi[..n]);
    let (set, x, c_prime, d_prime) = (&set[..n], &mut x[..n], &mut c_prime[..n], &mut d_prime[..n]);
    let off = &qp.off[..n - 1];
    let (mut cp_prev, mut dp_prev) = (0.0, 0.0);
    for j in 0..n {
        let (a, b, c, d) = match set[j] {
            FREE => (
                if j > 0 { off[j - 1] } else { 0.0 },
                diag[j],
                if j + 1 < n { off[j] } else { 0.0 },
                rhs[j],
            ),
            AT_LO => (0.0, 1.0, 0.0, lo[j]),
            _ => (0.0, 1.0, 0.0, hi[j]),
        };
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

fn clamp(qp: &BoxQp, x: &mut [f64]) {
    let n = qp.len();
    for ((x, lo), hi) in x[..n].iter_mut().zip(&qp.lo[..n]).zip(&qp.hi[..n]) {
        *x = x.max(*lo).min(*hi);
    }
}

/// Projected Gauss–Seidel from the current x until no unknown moves by more than the tolerance.
fn projected_gauss_seidel(qp: &BoxQp, x: &mut [f64], r_tol: f64) {
    let n = qp.len();
    for _ in 0..FALLBACK_SWEEPS {
        let mut largest: f64 = 0.0;
        for j in 0..n {
            let r = qp.residual(x, j);
            let new = (x[j] - r / qp.diag[j]).max(qp.lo[j]).min(qp.hi[j]);
            largest = largest.max((new - x[j]).abs() * qp.diag[j]);
            x[j] = new;
        }
        if largest <= r_tol {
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
