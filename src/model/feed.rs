//! The feed: columns of stacked layers (7)–(10). Owns the normal-force laws, Coulomb friction,
//! the layer accelerations and the reaction the feed puts on the trough.
//!
//! Layer (j, k) with j = 1 … n_l counted from the bottom is stored at index k·n_l + j − 1.
//! Layer j = 0 of a column is the trough surface under it.

use super::column_solve::{self, BoxQp, AT_HI, AT_LO, FREE};
use super::params::{ContactLaw, Params};

/// State of every layer: vertical position η and velocity η̇ (absolute, datum = trough surface
/// at rest), horizontal position ξ and velocity ξ̇.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FeedState {
    pub eta: Vec<f64>,
    pub eta_dot: Vec<f64>,
    pub xi: Vec<f64>,
    pub xi_dot: Vec<f64>,
    /// The feed's reaction on the trough over the last implicit step, as generalised forces on
    /// (x, y, α): the implicit step predicts the trough's end-of-step velocity with it.
    pub reaction: [f64; 3],
}

impl FeedState {
    /// Every layer at rest with η = 0: touching, unloaded (MODEL.md §6).
    pub fn at_rest(layers_total: usize) -> Self {
        let z = vec![0.0; layers_total];
        Self {
            eta: z.clone(),
            eta_dot: z.clone(),
            xi: z.clone(),
            xi_dot: z,
            reaction: [0.0; 3],
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct FeedConsts {
    pub law: ContactLaw,
    pub columns: usize,
    pub layers: usize,
    pub layer_mass: f64,
    pub stiffness: f64,
    pub exponent: f64,
    pub restitution_sq: f64,
    /// Dashpot coefficient c = 2ζ√(k_s m_n) of the spring-dashpot law.
    pub damping: f64,
    pub friction: f64,
    pub gravity: f64,
    /// Lever arms s_k.
    pub arms: Vec<f64>,
    pub trough_height: f64,
}

/// Damping ratio that gives restitution R for a linear spring-dashpot contact.
pub fn damping_ratio(restitution: f64) -> f64 {
    let l = restitution.ln();
    -l / (std::f64::consts::PI.powi(2) + l * l).sqrt()
}

impl FeedConsts {
    pub fn new(p: &Params) -> Self {
        let f = &p.feed;
        let mut c = Self {
            law: f.contact,
            columns: f.columns as usize,
            layers: f.layers as usize,
            layer_mass: 0.0,
            stiffness: f.stiffness,
            exponent: f.exponent,
            restitution_sq: f.restitution * f.restitution,
            damping: 0.0,
            friction: f.friction,
            gravity: p.gravity,
            arms: (0..f.columns as usize).map(|k| p.column_arm(k)).collect(),
            trough_height: p.body.trough_height,
        };
        c.set_total_mass(f.mass, f.restitution);
        c
    }

    /// Change the feed mass (a scenario's mass step); layers keep their velocities.
    pub fn set_total_mass(&mut self, total: f64, restitution: f64) {
        self.layer_mass = total / (self.columns * self.layers) as f64;
        self.damping = 2.0 * damping_ratio(restitution) * (self.stiffness * self.layer_mass).sqrt();
    }

    pub fn layers_total(&self) -> usize {
        self.columns * self.layers
    }

    /// Normal force for penetration δ > 0 and penetration rate δ̇, Eq. (8) or the spring-dashpot law.
    #[inline]
    pub fn normal_force(&self, delta: f64, delta_dot: f64) -> f64 {
        let elastic = if self.exponent == 1.0 {
            self.stiffness * delta
        } else {
            self.stiffness * delta.powf(self.exponent)
        };
        match self.law {
            ContactLaw::Paper => {
                let c_r = if delta_dot > 0.0 {
                    1.0
                } else if delta_dot < 0.0 {
                    self.restitution_sq
                } else {
                    0.5 * (1.0 + self.restitution_sq)
                };
                elastic * c_r
            }
            ContactLaw::SpringDashpot => (elastic + self.damping * delta_dot).max(0.0),
        }
    }

    /// Friction (9) on the upper body of a contact: T = −μ F sgn(ξ̇_upper − ξ̇_lower).
    #[inline]
    pub fn friction_force(&self, normal: f64, slip: f64) -> f64 {
        -self.friction * normal * sign(slip)
    }

    /// Layer accelerations (η̈, ξ̈ written into `eta_acc`, `xi_acc`) and the total reaction on the
    /// trough as generalised forces on (x, y, α). `trough` is (y, ẏ, α, α̇, ẋ).
    #[inline]
    pub fn forces(
        &self,
        s: &FeedState,
        trough: TroughSurface,
        eta_acc: &mut [f64],
        xi_acc: &mut [f64],
    ) -> [f64; 3] {
        let n_l = self.layers;
        let inv_m = 1.0 / self.layer_mass;
        let surface_xi_dot = trough.vx - self.trough_height * trough.valpha;
        let mut reaction = [0.0; 3];
        for (k, &arm) in self.arms.iter().enumerate() {
            let base = k * n_l;
            let mut below_eta = trough.y + arm * trough.alpha;
            let mut below_eta_dot = trough.vy + arm * trough.valpha;
            let mut below_xi_dot = surface_xi_dot;
            // Force from the contact below, carried up the column.
            let mut normal_below = 0.0;
            let mut tangential_below = 0.0;
            for j in 0..n_l {
                let i = base + j;
                let delta = below_eta - s.eta[i];
                let (normal, tangential) = if delta > 0.0 {
                    let n = self.normal_force(delta, below_eta_dot - s.eta_dot[i]);
                    (n, self.friction_force(n, s.xi_dot[i] - below_xi_dot))
                } else {
                    (0.0, 0.0)
                };
                if j == 0 {
                    reaction[0] -= tangential;
                    reaction[1] -= normal;
                    reaction[2] += self.trough_height * tangential - arm * normal;
                } else {
                    eta_acc[i - 1] = -self.gravity + (normal_below - normal) * inv_m;
                    xi_acc[i - 1] = (tangential_below - tangential) * inv_m;
                }
                normal_below = normal;
                tangential_below = tangential;
                below_eta = s.eta[i];
                below_eta_dot = s.eta_dot[i];
                below_xi_dot = s.xi_dot[i];
            }
            let top = base + n_l - 1;
            eta_acc[top] = -self.gravity + normal_below * inv_m;
            xi_acc[top] = tangential_below * inv_m;
        }
        reaction
    }

    /// Static penetration of contact j (1 = trough/bottom layer) of a column at rest under the
    /// weight of the n_l − j + 1 layers it carries, as the range of penetrations at which the
    /// column can rest. The spring-dashpot law has one, k_s δ^p = W. Under the paper's law resting
    /// contact is a sliding mode on δ̇ = 0: the force can take any value between the restitution
    /// branch R² k_s δ^p and the compression branch k_s δ^p, so any δ with
    /// k_s δ^p ≤ W ≤ k_s δ^p / R² is a state of rest; which one the column reaches depends on how
    /// it got there (MODEL.md §7).
    pub fn static_penetration(&self, j: usize) -> (f64, f64) {
        let load = (self.layers - j + 1) as f64 * self.layer_mass * self.gravity;
        let at = |force_per_unit: f64| (load / force_per_unit).powf(1.0 / self.exponent);
        match self.law {
            ContactLaw::Paper => (at(self.stiffness), at(self.stiffness * self.restitution_sq)),
            ContactLaw::SpringDashpot => (at(self.stiffness), at(self.stiffness)),
        }
    }
}

/// Scratch space of the implicit feed step, sized for one column.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ColumnWork {
    diag: Vec<f64>,
    off: Vec<f64>,
    rhs: Vec<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    normal: Vec<f64>,
    tangential: Vec<f64>,
    set: Vec<u8>,
    work: Vec<f64>,
    /// Elastic force k_s δ^p of each interface at the start of the step (0 when apart).
    elastic: Vec<f64>,
    /// Totals since creation: column solves, active-set passes, fallbacks to Gauss–Seidel.
    pub solves: u64,
    pub passes: u64,
    pub fallbacks: u64,
}

impl ColumnWork {
    pub fn new(layers: usize) -> Self {
        let z = vec![0.0; layers];
        Self {
            diag: z.clone(),
            off: vec![0.0; layers.saturating_sub(1).max(1)],
            rhs: z.clone(),
            lo: z.clone(),
            hi: z.clone(),
            normal: z.clone(),
            tangential: z.clone(),
            set: vec![0; layers],
            work: vec![0.0; 2 * layers],
            elastic: z,
            solves: 0,
            passes: 0,
            fallbacks: 0,
        }
    }
}

/// Start-of-step rates closer to zero than this (m/s) guess the resting / sticking branch.
const RATE_GUESS_TOLERANCE: f64 = 1e-9;

impl FeedConsts {
    /// Elastic force k_s δ^p of a penetration δ > 0.
    #[inline]
    pub fn elastic_force(&self, delta: f64) -> f64 {
        if self.exponent == 1.0 {
            self.stiffness * delta
        } else {
            self.stiffness * delta.powf(self.exponent)
        }
    }

    /// One implicit (Moreau–Jean type) step of every column: the normal law and Coulomb friction
    /// are solved as set-valued laws in the end-of-step velocities, column by column, to
    /// convergence; positions then follow from the new velocities. The elastic force k_s δ^p is
    /// taken at the start of the step. `trough` holds the trough's start-of-step position and its
    /// predicted end-of-step velocity. Returns the reaction on the trough as generalised forces
    /// on (x, y, α), as [`FeedConsts::forces`] does. With `commit` false the state is left as
    /// it was (a trial pass of the body–feed coupling).
    pub fn implicit_step(
        &self,
        s: &mut FeedState,
        trough: TroughSurface,
        dt: f64,
        w: &mut ColumnWork,
        commit: bool,
    ) -> [f64; 3] {
        let n = self.layers;
        let m = self.layer_mass;
        let m_over_dt = m / dt;
        let dt_over_m = dt / m;
        let surface_xi_dot = trough.vx - self.trough_height * trough.valpha;
        let mut reaction = [0.0; 3];
        for j in 0..n {
            w.diag[j] = if j == 0 { 1.0 } else { 2.0 };
            if j + 1 < n {
                w.off[j] = -1.0;
            }
        }
        // The implicit dashpot adds m/(c dt) to the diagonal (see docs/MODEL-NOTES.md).
        let dashpot = self.law == ContactLaw::SpringDashpot && self.damping > 0.0;
        let kappa = if dashpot { m / (self.damping * dt) } else { 0.0 };
        if dashpot {
            for j in 0..n {
                w.diag[j] += kappa;
            }
        }
        for (k, &arm) in self.arms.iter().enumerate() {
            let base = k * n;
            let surface_eta = trough.y + arm * trough.alpha;
            let surface_eta_dot = trough.vy + arm * trough.valpha;
            // Normal problem: δ̇⁺ = c − (dt/m) L F with c from the contact-free prediction.
            for j in 0..n {
                let i = base + j;
                let (below_eta, below_rate_now, below_free) = if j == 0 {
                    (surface_eta, surface_eta_dot, surface_eta_dot)
                } else {
                    (
                        s.eta[i - 1],
                        s.eta_dot[i - 1],
                        s.eta_dot[i - 1] - self.gravity * dt,
                    )
                };
                let delta = below_eta - s.eta[i];
                let c = below_free - (s.eta_dot[i] - self.gravity * dt);
                let rate_now = below_rate_now - s.eta_dot[i];
                let elastic = if delta > 0.0 {
                    self.elastic_force(delta)
                } else {
                    0.0
                };
                w.elastic[j] = elastic;
                if delta <= 0.0 {
                    w.lo[j] = 0.0;
                    w.hi[j] = 0.0;
                    w.rhs[j] = c * m_over_dt;
                } else if dashpot {
                    w.lo[j] = 0.0;
                    w.hi[j] = f64::INFINITY;
                    w.rhs[j] = kappa * elastic + c * m_over_dt;
                } else if self.law == ContactLaw::SpringDashpot {
                    w.lo[j] = elastic;
                    w.hi[j] = elastic;
                    w.rhs[j] = c * m_over_dt;
                } else {
                    w.lo[j] = self.restitution_sq * elastic;
                    w.hi[j] = elastic;
                    w.rhs[j] = c * m_over_dt;
                }
                w.set[j] = if rate_now > RATE_GUESS_TOLERANCE {
                    AT_HI
                } else if rate_now < -RATE_GUESS_TOLERANCE {
                    AT_LO
                } else {
                    FREE
                };
                if dashpot && delta > 0.0 {
                    w.set[j] = FREE;
                }
            }
            let rep = column_solve::solve(
                &BoxQp {
                    diag: &w.diag,
                    off: &w.off,
                    rhs: &w.rhs,
                    lo: &w.lo,
                    hi: &w.hi,
                },
                &mut w.normal,
                &mut w.set,
                &mut w.work,
            );
            w.solves += 1;
            w.passes += rep.passes as u64;
            w.fallbacks += rep.fallback as u64;
            // Tangential problem: slip⁺ = d + (dt/m) L T, T ∈ −μ F Sgn(slip⁺).
            for j in 0..n {
                w.diag[j] = if j == 0 { 1.0 } else { 2.0 };
            }
            for j in 0..n {
                let i = base + j;
                let below = if j == 0 {
                    surface_xi_dot
                } else {
                    s.xi_dot[i - 1]
                };
                let slip_free = s.xi_dot[i] - below;
                let bound = self.friction * w.normal[j];
                w.lo[j] = -bound;
                w.hi[j] = bound;
                w.rhs[j] = -slip_free * m_over_dt;
                w.set[j] = if slip_free > RATE_GUESS_TOLERANCE {
                    AT_LO
                } else if slip_free < -RATE_GUESS_TOLERANCE {
                    AT_HI
                } else {
                    FREE
                };
            }
            let rep = column_solve::solve(
                &BoxQp {
                    diag: &w.diag,
                    off: &w.off,
                    rhs: &w.rhs,
                    lo: &w.lo,
                    hi: &w.hi,
                },
                &mut w.tangential,
                &mut w.set,
                &mut w.work,
            );
            w.solves += 1;
            w.passes += rep.passes as u64;
            w.fallbacks += rep.fallback as u64;
            if dashpot {
                for j in 0..n {
                    w.diag[j] += kappa;
                }
            }
            // New velocities from the interface forces, positions from the new velocities.
            for j in 0..n {
                if !commit {
                    break;
                }
                let i = base + j;
                let (f_above, t_above) = if j + 1 < n {
                    (w.normal[j + 1], w.tangential[j + 1])
                } else {
                    (0.0, 0.0)
                };
                s.eta_dot[i] += dt * (-self.gravity) + dt_over_m * (w.normal[j] - f_above);
                s.xi_dot[i] += dt_over_m * (w.tangential[j] - t_above);
                s.eta[i] += s.eta_dot[i] * dt;
                s.xi[i] += s.xi_dot[i] * dt;
            }
            reaction[0] -= w.tangential[0];
            reaction[1] -= w.normal[0];
            reaction[2] += self.trough_height * w.tangential[0] - arm * w.normal[0];
        }
        reaction
    }
}

/// Motion of the trough surface that the bottom layers rest on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TroughSurface {
    pub y: f64,
    pub vy: f64,
    pub alpha: f64,
    pub valpha: f64,
    pub vx: f64,
}

/// sgn with sgn(0) = 0, as in (8) and (9).
#[inline]
pub fn sign(v: f64) -> f64 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_law_factors_follow_the_sign_of_the_penetration_rate() {
        let c = FeedConsts::new(&Params::default());
        let r2 = 0.05f64 * 0.05;
        assert_eq!(c.normal_force(1e-6, 1.0), 1e8 * 1e-6);
        assert!((c.normal_force(1e-6, -1.0) - 1e8 * 1e-6 * r2).abs() < 1e-12);
        assert!((c.normal_force(1e-6, 0.0) - 1e8 * 1e-6 * (1.0 + r2) / 2.0).abs() < 1e-12);
    }

    #[test]
    fn spring_dashpot_never_pulls() {
        let mut p = Params::default();
        p.feed.contact = ContactLaw::SpringDashpot;
        let c = FeedConsts::new(&p);
        assert_eq!(c.normal_force(1e-6, -1e3), 0.0);
        assert!(c.normal_force(1e-6, 0.0) > 0.0);
        // ζ for R = 0.05
        assert!((damping_ratio(0.05) - 0.6901).abs() < 1e-3);
        assert_eq!(damping_ratio(1.0), 0.0);
    }
}
