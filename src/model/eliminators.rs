//! The two Frahm eliminators: their geometry (directions u1, u2), tuned frequencies and the
//! spring–damper forces of rows 5–6 of (6).

use super::params::Params;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EliminatorConsts {
    pub m1: f64,
    pub m2: f64,
    pub k_f1: f64,
    pub k_f2: f64,
    pub b_f1: f64,
    pub b_f2: f64,
    /// cos β1, sin β1, cos β2, sin β2.
    pub c1: f64,
    pub s1: f64,
    pub c2: f64,
    pub s2: f64,
}

impl EliminatorConsts {
    pub fn new(p: &Params) -> Self {
        let e = &p.eliminators;
        let (s1, c1) = e.beta1_deg.to_radians().sin_cos();
        let (s2, c2) = e.beta2_deg.to_radians().sin_cos();
        Self {
            m1: e.m1,
            m2: e.m2,
            k_f1: e.k_f1,
            k_f2: e.k_f2,
            b_f1: e.b_f1,
            b_f2: e.b_f2,
            c1,
            s1,
            c2,
            s2,
        }
    }

    /// Q5, Q6: spring and damper forces along u1 and u2 on the eliminator masses.
    #[inline]
    pub fn forces(&self, f: [f64; 2], fdot: [f64; 2]) -> [f64; 2] {
        [
            -self.k_f1 * f[0] - self.b_f1 * fdot[0],
            -self.k_f2 * f[1] - self.b_f2 * fdot[1],
        ]
    }

    /// Tuned frequencies √(k_f1/m1), √(k_f2/m2) (rad/s).
    pub fn tuned_frequencies(&self) -> [f64; 2] {
        [(self.k_f1 / self.m1).sqrt(), (self.k_f2 / self.m2).sqrt()]
    }
}
