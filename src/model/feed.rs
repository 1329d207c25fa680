//! The feed: columns of stacked layers (7)–(10). Owns the normal-force laws, Coulomb friction,
//! the layer accelerations and the reaction the feed puts on the trough.
//!
//! Layer (j, k) with j = 1 … n_l counted from the bottom is stored at index k·n_l + j − 1.
//! Layer j = 0 of a column is the trough surface under it.

use super::params::{ContactLaw, Params};

/// State of every layer: vertical position η and velocity η̇ (absolute, datum = trough surface
/// at rest), horizontal position ξ and velocity ξ̇.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FeedState {
    pub eta: Vec<f64>,
    pub eta_dot: Vec<f64>,
    pub xi: Vec<f64>,
    pub xi_dot: Vec<f64>,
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
