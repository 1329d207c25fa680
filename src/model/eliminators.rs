//! The two Frahm eliminators: their geometry (directions u1, u2), tuned frequencies and the
//! spring–damper forces of rows 5–6 of (6).

use super::lane::Lane;
use super::params::Params;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EliminatorConsts<L = f64> {
    pub m1: L,
    pub m2: L,
    pub k_f1: L,
    pub k_f2: L,
    pub b_f1: L,
    pub b_f2: L,
    /// cos β1, sin β1, cos β2, sin β2.
    pub c1: L,
    pub s1: L,
    pub c2: L,
    pub s2: L,
}

impl<L: Lane> EliminatorConsts<L> {
    /// Lane `i` becomes `e`.
    pub fn set_lane(&mut self, i: usize, e: &EliminatorConsts) {
        self.m1.set_lane(i, e.m1);
        self.m2.set_lane(i, e.m2);
        self.k_f1.set_lane(i, e.k_f1);
        self.k_f2.set_lane(i, e.k_f2);
        self.b_f1.set_lane(i, e.b_f1);
        self.b_f2.set_lane(i, e.b_f2);
        self.c1.set_lane(i, e.c1);
        self.s1.set_lane(i, e.s1);
        self.c2.set_lane(i, e.c2);
        self.s2.set_lane(i, e.s2);
    }

    /// Every lane `e`.
    pub fn splat(e: &EliminatorConsts) -> Self {
        let s = L::splat;
        Self {
            m1: s(e.m1),
            m2: s(e.m2),
            k_f1: s(e.k_f1),
            k_f2: s(e.k_f2),
            b_f1: s(e.b_f1),
            b_f2: s(e.b_f2),
            c1: s(e.c1),
            s1: s(e.s1),
            c2: s(e.c2),
            s2: s(e.s2),
        }
    }

    /// Q5, Q6: spring and damper forces along u1 and u2 on the eliminator masses.
    #[inline]
    pub fn forces(&self, f: [L; 2], fdot: [L; 2]) -> [L; 2] {
        [
            -self.k_f1 * f[0] - self.b_f1 * fdot[0],
            -self.k_f2 * f[1] - self.b_f2 * fdot[1],
        ]
    }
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

    /// Tuned frequencies √(k_f1/m1), √(k_f2/m2) (rad/s).
    pub fn tuned_frequencies(&self) -> [f64; 2] {
        [(self.k_f1 / self.m1).sqrt(), (self.k_f2 / self.m2).sqrt()]
    }
}
