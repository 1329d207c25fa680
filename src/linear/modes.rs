//! Natural frequencies of the conveyor body: the eliminators' tuned frequencies, the paper's
//! simplified formulas (13), (18), (19) and the full linearised 5-DOF eigenproblem in
//! (x, y, α, f1, f2) with the vibrator lumped into the body. Also owns the linear M, K, C that
//! the frequency response reuses.

use crate::model::body::{BodyConsts, ALPHA, F1, F2, PHI, X, Y};
use crate::model::eliminators::EliminatorConsts;
use crate::model::Params;
use nalgebra::SMatrix;

/// A 5×5 matrix over the linear coordinates (x, y, α, f1, f2).
pub type Mat5 = SMatrix<f64, 5, 5>;

/// Number of linear coordinates.
pub const N: usize = 5;

/// Names of the linear coordinates, in matrix order.
pub const COORD_NAMES: [&str; N] = ["x", "y", "alpha", "f1", "f2"];

/// ω3 as printed in the paper's (20). Formula (13) with the Nomenclature gives 38.73 rad/s
/// (MODEL.md §7); the printed value is kept only so that reports can show the discrepancy.
pub const OMEGA3_PAPER_PRINTED: f64 = 65.46;

/// One frequency from the paper's simplified models.
#[derive(Debug, Clone, PartialEq)]
pub struct SimplifiedFrequency {
    /// ω1 … ω5, numbered by ascending value as the paper numbers them.
    pub label: String,
    /// Which formula and root produced it, e.g. "(18) −".
    pub formula: String,
    /// rad/s.
    pub omega: f64,
}

/// One mode of the full linearised body.
#[derive(Debug, Clone, PartialEq)]
pub struct Mode {
    /// Natural frequency (rad/s).
    pub omega: f64,
    /// Mass-normalised shape (vᵀ M v = 1) in (x, y, α, f1, f2), m or rad per √kg; the sign is
    /// fixed so that the dominant component is positive.
    pub shape: [f64; N],
    /// Index into [`COORD_NAMES`] of the coordinate with the largest mass-weighted amplitude.
    pub dominant: usize,
}

impl Mode {
    pub fn dominant_name(&self) -> &'static str {
        COORD_NAMES[self.dominant]
    }

    /// Direction of the body's translation (x, y) in this mode, degrees in [0, 180): with an
    /// isotropic suspension the x and y components are equal in size and only the direction
    /// (along u1 or u2) tells the translational modes apart. `None` when the body does not
    /// translate in this mode (up to round-off), where the direction would be noise.
    pub fn body_direction_deg(&self) -> Option<f64> {
        let biggest = self.shape.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        if self.shape[0].hypot(self.shape[1]) <= 1e-9 * biggest {
            return None;
        }
        let d = self.shape[1]
            .atan2(self.shape[0])
            .to_degrees()
            .rem_euclid(180.0);
        Some(if d >= 180.0 { 0.0 } else { d })
    }
}

/// Everything `vibromap modes` reports.
#[derive(Debug, Clone, PartialEq)]
pub struct ModalReport {
    /// √(k_f1/m1), √(k_f2/m2) (rad/s).
    pub tuned: [f64; 2],
    /// The five simplified frequencies sorted ascending (rad/s).
    pub simplified: Vec<SimplifiedFrequency>,
    /// [`OMEGA3_PAPER_PRINTED`].
    pub omega3_paper_printed: f64,
    /// The five modes of the full linearised body, ascending.
    pub full: Vec<Mode>,
}

/// Tuned eliminator frequencies √(k_f1/m1), √(k_f2/m2) (rad/s).
pub fn tuned_frequencies(p: &Params) -> [f64; 2] {
    EliminatorConsts::new(p).tuned_frequencies()
}

/// (13): ω3 = √((2 k_x l² + 2 k_y h²)/J_r) with l = l1 and h the trough height, as printed.
pub fn omega3_simplified(p: &Params) -> f64 {
    let b = &p.body;
    let l = b.support_left;
    let h = b.trough_height;
    ((2.0 * b.k_x * l * l + 2.0 * b.k_y * h * h) / b.inertia).sqrt()
}

/// Roots of the two-mass determinant (16)–(18): a body of mass `m_body` on a spring `k` to
/// ground carrying an absorber `m_el` on `k_el`. Returns (lower, upper) in rad/s.
pub fn two_mass_frequencies(k: f64, k_el: f64, m_body: f64, m_el: f64) -> (f64, f64) {
    let half_sum = 0.5 * ((k + k_el) / m_body + k_el / m_el);
    let disc = (half_sum * half_sum - k * k_el / (m_body * m_el))
        .max(0.0)
        .sqrt();
    ((half_sum - disc).max(0.0).sqrt(), (half_sum + disc).sqrt())
}

/// The paper's five simplified frequencies, (18) and (19) with k = k_x and (13), numbered
/// ω1 … ω5 by ascending value. The paper's own labels ω_{1,4} for (18) and ω_{2,5} for (19)
/// contradict its numbers in (20) with the Nomenclature: (18) gives 21.90 and 167.20, (19) gives
/// 21.89 and 142.18. Numbering by value is what the paper states it does, so it wins.
pub fn simplified_frequencies(p: &Params) -> Vec<SimplifiedFrequency> {
    let e = &p.eliminators;
    let k = p.body.k_x;
    let m_r = p.body.mass;
    let (w18_lo, w18_hi) = two_mass_frequencies(k, e.k_f1, m_r + e.m2, e.m1);
    let (w19_lo, w19_hi) = two_mass_frequencies(k, e.k_f2, m_r + e.m1, e.m2);
    let mut all = vec![
        ("(18) −, eliminator 1 direction", w18_lo),
        ("(19) −, eliminator 2 direction", w19_lo),
        ("(13), rotation", omega3_simplified(p)),
        ("(18) +, eliminator 1 direction", w18_hi),
        ("(19) +, eliminator 2 direction", w19_hi),
    ];
    all.sort_by(|a, b| a.1.total_cmp(&b.1));
    all.into_iter()
        .enumerate()
        .map(|(i, (formula, omega))| SimplifiedFrequency {
            label: format!("ω{}", i + 1),
            formula: formula.into(),
            omega,
        })
        .collect()
}

/// M, K, C of the linearised body in (x, y, α, f1, f2).
///
/// M is the mass matrix (4) without the φ row and column: at constant vibrator speed φ is no
/// degree of freedom, and m_w stays in A as a mass rigidly carried by the body (its φ coupling
/// terms are the unbalance force, which the frequency response applies explicitly). K and C are
/// the Hessians of V = k_x(x + Hα)² + ½k_y(y + l1α)² + ½k_y(y − l2α)² + ½k_f1 f1² + ½k_f2 f2² and of
/// the matching Rayleigh function, so that rows x, y, α equal −(suspension forces) of (6).
pub fn linear_matrices(p: &Params) -> (Mat5, Mat5, Mat5) {
    let body = BodyConsts::new(p);
    let full = body.mass_matrix(0.0);
    let keep = [X, Y, ALPHA, F1, F2];
    debug_assert!(!keep.contains(&PHI));
    let m = Mat5::from_fn(|i, j| full[keep[i]][keep[j]]);
    let k = suspension_hessian(&body, body.k_x, body.k_y, body.elim.k_f1, body.elim.k_f2);
    let c = suspension_hessian(&body, body.b_x, body.b_y, body.elim.b_f1, body.elim.b_f2);
    (m, k, c)
}

/// The same quadratic form serves stiffness and damping: only the coefficients differ.
fn suspension_hessian(b: &BodyConsts, cx: f64, cy: f64, cf1: f64, cf2: f64) -> Mat5 {
    let (h, l1, l2) = (b.hitch, b.l1, b.l2);
    let mut m = Mat5::zeros();
    // Two horizontal springs, both at hitch height H.
    m[(0, 0)] = 2.0 * cx;
    m[(0, 2)] = 2.0 * cx * h;
    m[(2, 2)] = 2.0 * cx * h * h;
    // Vertical springs at +l1 and −l2.
    m[(1, 1)] = 2.0 * cy;
    m[(1, 2)] = cy * (l1 - l2);
    m[(2, 2)] += cy * (l1 * l1 + l2 * l2);
    m[(3, 3)] = cf1;
    m[(4, 4)] = cf2;
    m[(2, 0)] = m[(0, 2)];
    m[(2, 1)] = m[(1, 2)];
    m
}

/// Solve K v = ω² M v: with M = L Lᵀ (Cholesky), the symmetric matrix L⁻¹ K L⁻ᵀ has eigenvalues
/// ω² and eigenvectors w, and v = L⁻ᵀ w is M-orthonormal. Panics only if M is not positive
/// definite, which validated parameters rule out (A − m1 − m2 = m_r + m_w > 0).
pub fn full_modes(m: &Mat5, k: &Mat5) -> Vec<Mode> {
    let chol = m
        .cholesky()
        .expect("mass matrix must be positive definite (validated parameters)");
    let l = chol.l();
    let l_inv = l
        .try_inverse()
        .expect("Cholesky factor of a positive definite matrix is invertible");
    let a = l_inv * k * l_inv.transpose();
    let a = (a + a.transpose()) * 0.5;
    let eig = a.symmetric_eigen();
    let mut modes: Vec<Mode> = (0..N)
        .map(|i| {
            let v = l_inv.transpose() * eig.eigenvectors.column(i);
            let weight = |j: usize| v[j].abs() * m[(j, j)].sqrt();
            let dominant = (0..N)
                .max_by(|&a, &b| weight(a).total_cmp(&weight(b)))
                .unwrap_or(0);
            let sign = if v[dominant] < 0.0 { -1.0 } else { 1.0 };
            Mode {
                omega: eig.eigenvalues[i].max(0.0).sqrt(),
                shape: std::array::from_fn(|j| sign * v[j]),
                dominant,
            }
        })
        .collect();
    modes.sort_by(|a, b| a.omega.total_cmp(&b.omega));
    modes
}

/// [`ModalReport::operating_resonance`] of the machine described by `p`.
pub fn operating_resonance(p: &Params) -> f64 {
    modal_report(p).operating_resonance()
}

impl ModalReport {
    /// The resonance the operating bands must stay below: the lowest full natural frequency
    /// above the lower tuned eliminator frequency (both of the paper's operating points lie just
    /// below it; ω4 ≈ 142 rad/s at the defaults). `f64::INFINITY` if there is none.
    pub fn operating_resonance(&self) -> f64 {
        let lower_tuned = self.tuned[0].min(self.tuned[1]);
        self.full
            .iter()
            .map(|m| m.omega)
            .filter(|w| *w > lower_tuned)
            .fold(f64::INFINITY, f64::min)
    }
}

/// Tuned, simplified and full natural frequencies of the machine described by `p`.
pub fn modal_report(p: &Params) -> ModalReport {
    let (m, k, _) = linear_matrices(p);
    ModalReport {
        tuned: tuned_frequencies(p),
        simplified: simplified_frequencies(p),
        omega3_paper_printed: OMEGA3_PAPER_PRINTED,
        full: full_modes(&m, &k),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_heavy_body_leaves_the_absorber_at_its_tuned_frequency() {
        // With m_body → ∞ the absorber decouples: its root tends to √(k_el/m_el), the body's to √(k/m_body).
        let (lo, hi) = two_mass_frequencies(1e3, 4e4, 1e6, 1.0);
        assert!((hi - 200.0).abs() < 1e-2, "{hi}");
        assert!((lo - (1e3f64 / 1e6).sqrt()).abs() < 1e-4, "{lo}");
    }

    #[test]
    fn decoupled_rotation_is_a_mode_of_its_own() {
        // H = 0 and l1 = l2 decouple α, so one mode is pure rotation at √(k_y(l1²+l2²)/J_r).
        let p = Params::default();
        let r = modal_report(&p);
        let b = &p.body;
        let expect =
            (b.k_y * (b.support_left.powi(2) + b.support_right.powi(2)) / b.inertia).sqrt();
        let rot = r
            .full
            .iter()
            .find(|m| m.dominant == 2)
            .expect("a rotation mode");
        assert!(
            (rot.omega - expect).abs() < 1e-9 * expect,
            "{} vs {expect}",
            rot.omega
        );
    }
}
