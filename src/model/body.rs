//! The machine body: trough + frame on its suspension, with the unbalance's inertia coupling and
//! the eliminators' reaction. Owns the mass matrix (4), the suspension and unbalance terms of the
//! force vector (6), the closed-form elimination of M q̈ = Q, the force transmitted to the
//! foundation and the body's mechanical energy.
//!
//! Generalised coordinates q = (x, y, α, φ, f1, f2); see MODEL.md §1–2.

use super::eliminators::EliminatorConsts;
use super::lane::Lane;
use super::params::Params;

pub const X: usize = 0;
pub const Y: usize = 1;
pub const ALPHA: usize = 2;
pub const PHI: usize = 3;
pub const F1: usize = 4;
pub const F2: usize = 5;

/// Position and velocity of the six generalised coordinates (of one instance, or of a lane
/// group's instances side by side: `model::lane`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BodyState<L = f64> {
    pub q: [L; 6],
    pub v: [L; 6],
}

/// Constants of the body equations derived once from [`Params`] (per lane in a lane group).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyConsts<L = f64> {
    /// A = m_r + m_w + m1 + m2.
    pub total_mass: L,
    /// m_w e.
    pub unbalance: L,
    /// I_w = m_w e² + J_w.
    pub rotor_inertia: L,
    pub body_inertia: L,
    pub k_x: L,
    pub k_y: L,
    pub b_x: L,
    pub b_y: L,
    pub l1: L,
    pub l2: L,
    pub hitch: L,
    pub trough_height: L,
    pub elim: EliminatorConsts<L>,
    /// `motor.drive = "prescribed"`: the trough's motion is given, there is no suspension, and
    /// the foundation force is reported as 0.
    pub prescribed: bool,
}

impl BodyConsts {
    pub fn new(p: &Params) -> Self {
        let e = p.vibrator.eccentricity;
        Self {
            total_mass: p.body.mass + p.vibrator.mass + p.eliminators.m1 + p.eliminators.m2,
            unbalance: p.vibrator.mass * e,
            rotor_inertia: p.vibrator.mass * e * e + p.vibrator.inertia,
            body_inertia: p.body.inertia,
            k_x: p.body.k_x,
            k_y: p.body.k_y,
            b_x: p.body.b_x,
            b_y: p.body.b_y,
            l1: p.body.support_left,
            l2: p.body.support_right,
            hitch: p.body.hitch_height,
            trough_height: p.body.trough_height,
            elim: EliminatorConsts::new(p),
            prescribed: p.motor.drive == super::params::DriveKind::Prescribed,
        }
    }

    /// The full 6×6 mass matrix (4) at vibrator angle φ (used by tests and the linear analysis;
    /// the integrator never forms it).
    pub fn mass_matrix(&self, phi: f64) -> [[f64; 6]; 6] {
        let (s, c) = phi.sin_cos();
        let a = self.total_mass;
        let me = self.unbalance;
        let el = &self.elim;
        let mut m = [[0.0; 6]; 6];
        m[X][X] = a;
        m[Y][Y] = a;
        m[ALPHA][ALPHA] = self.body_inertia;
        m[PHI][PHI] = self.rotor_inertia;
        m[F1][F1] = el.m1;
        m[F2][F2] = el.m2;
        m[X][PHI] = me * s;
        m[Y][PHI] = me * c;
        m[X][F1] = el.m1 * el.c1;
        m[Y][F1] = el.m1 * el.s1;
        m[X][F2] = el.m2 * el.c2;
        m[Y][F2] = el.m2 * el.s2;
        for i in 0..6 {
            for j in 0..i {
                m[i][j] = m[j][i];
            }
        }
        m
    }
}

impl<L: Lane> BodyConsts<L> {
    /// Lane `i` of `self` becomes `c` (a lane group's consts are gathered lane by lane).
    pub fn set_lane(&mut self, i: usize, c: &BodyConsts) {
        self.total_mass.set_lane(i, c.total_mass);
        self.unbalance.set_lane(i, c.unbalance);
        self.rotor_inertia.set_lane(i, c.rotor_inertia);
        self.body_inertia.set_lane(i, c.body_inertia);
        self.k_x.set_lane(i, c.k_x);
        self.k_y.set_lane(i, c.k_y);
        self.b_x.set_lane(i, c.b_x);
        self.b_y.set_lane(i, c.b_y);
        self.l1.set_lane(i, c.l1);
        self.l2.set_lane(i, c.l2);
        self.hitch.set_lane(i, c.hitch);
        self.trough_height.set_lane(i, c.trough_height);
        self.elim.set_lane(i, &c.elim);
        self.prescribed = c.prescribed;
    }

    /// Every lane `c`.
    pub fn splat(c: &BodyConsts) -> Self {
        let s = L::splat;
        Self {
            total_mass: s(c.total_mass),
            unbalance: s(c.unbalance),
            rotor_inertia: s(c.rotor_inertia),
            body_inertia: s(c.body_inertia),
            k_x: s(c.k_x),
            k_y: s(c.k_y),
            b_x: s(c.b_x),
            b_y: s(c.b_y),
            l1: s(c.l1),
            l2: s(c.l2),
            hitch: s(c.hitch),
            trough_height: s(c.trough_height),
            elim: EliminatorConsts::splat(&c.elim),
            prescribed: c.prescribed,
        }
    }

    /// Generalised forces of the suspension springs and dampers on (x, y, α): rows 1–3 of (6)
    /// without the unbalance and feed terms.
    #[inline(always)]
    pub fn suspension_forces(&self, s: &BodyState<L>) -> [L; 3] {
        let [x, y, a, ..] = s.q;
        let [vx, vy, va, ..] = s.v;
        let h = self.hitch;
        let two = L::splat(2.0);
        let fx = two * self.k_x * (x + h * a) + two * self.b_x * (vx + h * va);
        let f_left = self.k_y * (y + self.l1 * a) + self.b_y * (vy + self.l1 * va);
        let f_right = self.k_y * (y - self.l2 * a) + self.b_y * (vy - self.l2 * va);
        [
            -fx,
            -(f_left + f_right),
            -fx * h - f_left * self.l1 + f_right * self.l2,
        ]
    }

    /// Force the suspension transmits to the foundation (N, horizontal and vertical), relative
    /// to the static load of the empty machine; 0 under the prescribed drive (no suspension).
    #[inline(always)]
    pub fn foundation_force(&self, s: &BodyState<L>) -> [L; 2] {
        if self.prescribed {
            return [L::splat(0.0); 2];
        }
        let f = self.suspension_forces(s);
        [-f[0], -f[1]]
    }

    /// Centrifugal terms of the unbalance in rows 1–2 of (6).
    #[inline(always)]
    pub fn unbalance_forces(&self, phi_sin: L, phi_cos: L, phidot: L) -> [L; 2] {
        let c = self.unbalance * phidot * phidot;
        [-c * phi_cos, c * phi_sin]
    }

    /// Solve M q̈ = Q in closed form. `drive` is the motor torque Q4 or the prescribed φ̈.
    /// Rows 3–6 give α̈, φ̈, f̈1, f̈2 in terms of ẍ, ÿ; substituted into rows 1–2 they leave a
    /// 2×2 system (a Schur complement) for ẍ, ÿ.
    ///
    /// Always inlined, as every function the lane step calls: a separate function is compiled
    /// once, for the crate's baseline target, so the AVX2 copy of the lane engine
    /// (`engine::cpu::work_f64x4_avx2`) would run it at SSE2 width (≈ 5–7 % of its time in
    /// `perf`, issue 22 round 3).
    #[inline(always)]
    pub fn solve(&self, phi_sin: L, phi_cos: L, gen_force: &[L; 6], drive: Drive<L>) -> [L; 6] {
        let el = &self.elim;
        let me = self.unbalance;
        let (mut a11, mut a12, mut a22) = (
            self.total_mass - el.m1 * el.c1 * el.c1 - el.m2 * el.c2 * el.c2,
            -el.m1 * el.c1 * el.s1 - el.m2 * el.c2 * el.s2,
            self.total_mass - el.m1 * el.s1 * el.s1 - el.m2 * el.s2 * el.s2,
        );
        let mut r1 = gen_force[X] - el.c1 * gen_force[F1] - el.c2 * gen_force[F2];
        let mut r2 = gen_force[Y] - el.s1 * gen_force[F1] - el.s2 * gen_force[F2];
        match drive {
            Drive::Torque(torque) => {
                let g = me / self.rotor_inertia;
                a11 -= g * me * phi_sin * phi_sin;
                a12 -= g * me * phi_sin * phi_cos;
                a22 -= g * me * phi_cos * phi_cos;
                r1 -= g * phi_sin * torque;
                r2 -= g * phi_cos * torque;
            }
            Drive::Prescribed(phi_ddot) => {
                r1 -= me * phi_sin * phi_ddot;
                r2 -= me * phi_cos * phi_ddot;
            }
        }
        let det = a11 * a22 - a12 * a12;
        let xdd = (r1 * a22 - r2 * a12) / det;
        let ydd = (a11 * r2 - a12 * r1) / det;
        let phidd = match drive {
            Drive::Torque(torque) => {
                (torque - me * (phi_sin * xdd + phi_cos * ydd)) / self.rotor_inertia
            }
            Drive::Prescribed(phi_ddot) => phi_ddot,
        };
        [
            xdd,
            ydd,
            gen_force[ALPHA] / self.body_inertia,
            phidd,
            gen_force[F1] / el.m1 - (el.c1 * xdd + el.s1 * ydd),
            gen_force[F2] / el.m2 - (el.c2 * xdd + el.s2 * ydd),
        ]
    }
}

impl BodyConsts {
    /// Kinetic energy ½ q̇ᵀ M q̇ plus the potential energy of the suspension and eliminator springs.
    pub fn energy(&self, s: &BodyState) -> f64 {
        let m = self.mass_matrix(s.q[PHI]);
        let mut kinetic = 0.0;
        for i in 0..6 {
            for j in 0..6 {
                kinetic += 0.5 * s.v[i] * m[i][j] * s.v[j];
            }
        }
        let [x, y, a, _, f1, f2] = s.q;
        let potential = self.k_x * (x + self.hitch * a).powi(2)
            + 0.5 * self.k_y * (y + self.l1 * a).powi(2)
            + 0.5 * self.k_y * (y - self.l2 * a).powi(2)
            + 0.5 * self.elim.k_f1 * f1 * f1
            + 0.5 * self.elim.k_f2 * f2 * f2;
        kinetic + potential
    }
}

/// What row 4 of the body equations is given: the motor torque, or (kinematic drive) φ̈ itself.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive<L = f64> {
    Torque(L),
    Prescribed(L),
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    use crate::model::test_rng::Lcg;

    #[test]
    fn closed_form_solve_equals_a_generic_dense_solve() {
        let c = BodyConsts::new(&Params::default());
        let mut rng = Lcg(7);
        for _ in 0..200 {
            let phi = rng.signed() * 10.0;
            let q: [f64; 6] = std::array::from_fn(|_| rng.signed() * 1e3);
            let m = c.mass_matrix(phi);
            let mm = DMatrix::from_fn(6, 6, |i, j| m[i][j]);
            let expect = mm.clone().lu().solve(&DVector::from_row_slice(&q)).unwrap();
            let got = c.solve(phi.sin(), phi.cos(), &q, Drive::Torque(q[PHI]));
            for i in 0..6 {
                let scale = expect.amax();
                assert!(
                    (got[i] - expect[i]).abs() <= 1e-11 * scale,
                    "row {i}: {} vs {}",
                    got[i],
                    expect[i]
                );
            }
            // Prescribed φ̈: the generic solve of rows {1,2,3,5,6} with φ̈ moved to the right side.
            let phidd = rng.signed() * 50.0;
            let keep = [X, Y, ALPHA, F1, F2];
            let sub = DMatrix::from_fn(5, 5, |i, j| m[keep[i]][keep[j]]);
            let rhs = DVector::from_fn(5, |i, _| q[keep[i]] - m[keep[i]][PHI] * phidd);
            let expect = sub.lu().solve(&rhs).unwrap();
            let got = c.solve(phi.sin(), phi.cos(), &q, Drive::Prescribed(phidd));
            assert_eq!(got[PHI], phidd);
            for (i, &row) in keep.iter().enumerate() {
                let scale = expect.amax();
                assert!(
                    (got[row] - expect[i]).abs() <= 1e-11 * scale,
                    "kinematic row {row}"
                );
            }
        }
    }
}
