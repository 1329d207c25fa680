//! The feed: columns of stacked layers (7)–(10). Owns the normal-force laws, Coulomb friction,
//! the layer accelerations and the reaction the feed puts on the trough.
//!
//! Layer (j, k) with j = 1 … n_l counted from the bottom is stored at index k·n_l + j − 1.
//! Layer j = 0 of a column is the trough surface under it.

use super::column_solve::{self, layers, BoxQp, SolveCounts, RUNTIME_LAYERS};
use super::lane::Lane;
use super::params::{ContactLaw, Params};

/// State of every layer: vertical position η and velocity η̇ (absolute, datum = trough surface
/// at rest), horizontal position ξ and velocity ξ̇.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FeedState<L = f64> {
    pub eta: Vec<L>,
    pub eta_dot: Vec<L>,
    pub xi: Vec<L>,
    pub xi_dot: Vec<L>,
    /// The feed's reaction on the trough over the last implicit step, as generalised forces on
    /// (x, y, α): the implicit step predicts the trough's end-of-step velocity with it.
    pub reaction: [L; 3],
}

impl<L: Lane> FeedState<L> {
    /// Every layer at rest with η = 0: touching, unloaded (MODEL.md §6).
    pub fn at_rest(layers_total: usize) -> Self {
        let z = vec![L::splat(0.0); layers_total];
        Self {
            eta: z.clone(),
            eta_dot: z.clone(),
            xi: z.clone(),
            xi_dot: z,
            reaction: [L::splat(0.0); 3],
        }
    }
}

/// The feed's constants (per lane in a lane group; the law and the shape are the group's).
#[derive(Debug, Clone, PartialEq)]
pub struct FeedConsts<L = f64> {
    pub law: ContactLaw,
    pub columns: usize,
    pub layers: usize,
    pub layer_mass: L,
    pub stiffness: L,
    pub exponent: L,
    pub restitution_sq: L,
    /// Dashpot coefficient c = 2ζ√(k_s m_n) of the spring-dashpot law.
    pub damping: L,
    pub friction: L,
    pub gravity: L,
    /// Lever arms s_k.
    pub arms: Vec<L>,
    pub trough_height: L,
}

impl<L: Lane> FeedConsts<L> {
    /// Every lane `c`.
    pub fn splat(c: &FeedConsts) -> Self {
        let s = L::splat;
        Self {
            law: c.law,
            columns: c.columns,
            layers: c.layers,
            layer_mass: s(c.layer_mass),
            stiffness: s(c.stiffness),
            exponent: s(c.exponent),
            restitution_sq: s(c.restitution_sq),
            damping: s(c.damping),
            friction: s(c.friction),
            gravity: s(c.gravity),
            arms: c.arms.iter().map(|&a| s(a)).collect(),
            trough_height: s(c.trough_height),
        }
    }

    /// Lane `i` becomes `c`, whose law and shape must be the group's.
    pub fn set_lane(&mut self, i: usize, c: &FeedConsts) {
        assert!(
            c.law == self.law && c.columns == self.columns && c.layers == self.layers,
            "a lane group's instances share the contact law and the feed's shape"
        );
        self.layer_mass.set_lane(i, c.layer_mass);
        self.stiffness.set_lane(i, c.stiffness);
        self.exponent.set_lane(i, c.exponent);
        self.restitution_sq.set_lane(i, c.restitution_sq);
        self.damping.set_lane(i, c.damping);
        self.friction.set_lane(i, c.friction);
        self.gravity.set_lane(i, c.gravity);
        for (a, &b) in self.arms.iter_mut().zip(&c.arms) {
            a.set_lane(i, b);
        }
        self.trough_height.set_lane(i, c.trough_height);
    }

    pub fn layers_total(&self) -> usize {
        self.columns * self.layers
    }

    /// Whether the implicit step treats the dashpot implicitly (the spring-dashpot law with a
    /// damping coefficient): a property every lane of a group shares.
    #[inline]
    pub fn implicit_dashpot(&self) -> bool {
        self.law == ContactLaw::SpringDashpot && L::all(self.damping.lgt(L::splat(0.0)))
    }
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

    /// Normal force for penetration δ > 0 and penetration rate δ̇, Eq. (8) or the spring-dashpot law.
    #[inline]
    pub fn normal_force(&self, delta: f64, delta_dot: f64) -> f64 {
        let elastic = self.elastic_force(delta);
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

/// Scratch space of the implicit feed step, sized for one column (of every lane).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ColumnWork<L: Lane = f64> {
    /// Diagonal of the column matrix L (1, 2, 2, …): the tangential problem's, and the normal
    /// problem's unless an implicit dashpot shifts it.
    chain_diag: Vec<L>,
    /// L + m_n/(c dt) I, the normal problem's diagonal under the implicit dashpot.
    dashpot_diag: Vec<L>,
    /// Off-diagonal of L (all −1).
    off: Vec<L>,
    rhs: Vec<L>,
    lo: Vec<L>,
    hi: Vec<L>,
    normal: Vec<L>,
    tangential: Vec<L>,
    /// The active set: unknowns at their lower bound, at their upper bound (neither: free).
    at_lo: Vec<L::Mask>,
    at_hi: Vec<L::Mask>,
    work: Vec<L>,
    /// Totals since creation (over every lane).
    pub counts: SolveCounts,
    /// Steps of Scheme::Implicit whose trial pass was committed (one pass instead of two), over
    /// every lane.
    pub trials_committed: u64,
    /// Every column's interface forces of the last trial pass (normal then tangential, column
    /// by column), for [`FeedConsts::commit_trial`].
    trial_forces: Vec<L>,
    /// The trial's forces kept while a second pass runs for some lanes of a group only.
    kept_forces: Vec<L>,
}

/// Which of a column's two problems a solve is for.
#[derive(Clone, Copy, PartialEq, Eq)]
enum ColumnProblem {
    Normal { dashpot: bool },
    Tangential,
}

impl<L: Lane> ColumnWork<L> {
    /// Scratch for a feed of `columns` × `layers`.
    pub fn new(columns: usize, layers: usize) -> Self {
        let z = vec![L::splat(0.0); layers];
        let chain_diag: Vec<L> = (0..layers)
            .map(|j| L::splat(if j == 0 { 1.0 } else { 2.0 }))
            .collect();
        Self {
            dashpot_diag: chain_diag.clone(),
            chain_diag,
            off: vec![L::splat(-1.0); layers.saturating_sub(1).max(1)],
            rhs: z.clone(),
            lo: z.clone(),
            hi: z.clone(),
            normal: z.clone(),
            tangential: z,
            at_lo: vec![L::mask(false); layers],
            at_hi: vec![L::mask(false); layers],
            work: vec![L::splat(0.0); 2 * layers],
            counts: SolveCounts::default(),
            trials_committed: 0,
            trial_forces: vec![L::splat(0.0); 2 * columns * layers],
            kept_forces: vec![L::splat(0.0); 2 * columns * layers],
        }
    }

    /// Solve the problem set up in rhs / lo / hi / at_lo / at_hi into `normal` or
    /// `tangential`, and count it.
    #[inline(always)]
    fn solve<const N: usize>(&mut self, problem: ColumnProblem) {
        let diag = match problem {
            ColumnProblem::Normal { dashpot: true } => &self.dashpot_diag,
            _ => &self.chain_diag,
        };
        let x = match problem {
            ColumnProblem::Normal { .. } => &mut self.normal,
            ColumnProblem::Tangential => &mut self.tangential,
        };
        let rep = column_solve::solve_lanes::<L, N>(
            &BoxQp {
                diag,
                off: &self.off,
                rhs: &self.rhs,
                lo: &self.lo,
                hi: &self.hi,
            },
            x,
            &mut self.at_lo,
            &mut self.at_hi,
            &mut self.work,
        );
        self.counts.record_lanes(rep);
    }
}

/// Start-of-step rates closer to zero than this (m/s) guess the resting / sticking branch.
pub const RATE_GUESS_TOLERANCE: f64 = 1e-9;

/// The active-set guess for an unknown from its start-of-step rate, as the masks (clearly
/// positive, clearly negative); neither (resting, sticking) guesses free.
#[inline(always)]
fn guess_from_rate<L: Lane>(rate: L) -> (L::Mask, L::Mask) {
    (
        rate.lgt(L::splat(RATE_GUESS_TOLERANCE)),
        rate.llt(L::splat(-RATE_GUESS_TOLERANCE)),
    )
}

impl<L: Lane> FeedConsts<L> {
    /// Elastic force k_s δ^p of a penetration δ > 0.
    #[inline(always)]
    pub fn elastic_force(&self, delta: L) -> L {
        if L::all(self.exponent.leq(L::splat(1.0))) {
            self.stiffness * delta
        } else {
            L::from_fn(|i| {
                let (k, e, d) = (self.stiffness.lane(i), self.exponent.lane(i), delta.lane(i));
                if e == 1.0 {
                    k * d
                } else {
                    k * d.powf(e)
                }
            })
        }
    }

    /// One implicit (Moreau–Jean type) step of every column: the normal law and Coulomb friction
    /// are solved as set-valued laws in the end-of-step velocities, column by column, to
    /// convergence; positions then follow from the new velocities. The elastic force k_s δ^p is
    /// taken at the start of the step. `trough` holds the trough's start-of-step position and its
    /// predicted end-of-step velocity. Returns the reaction on the trough as generalised forces
    /// on (x, y, α), as [`FeedConsts::forces`] does. With `commit` false the state is left as
    /// it was (a trial pass of the body–feed coupling). Every lane of a group is stepped.
    #[inline(always)]
    pub fn implicit_step(
        &self,
        s: &mut FeedState<L>,
        trough: TroughSurface<L>,
        dt: L,
        w: &mut ColumnWork<L>,
        commit: bool,
    ) -> [L; 3] {
        self.implicit_step_with_layers::<RUNTIME_LAYERS>(s, trough, dt, w, commit)
    }

    /// [`FeedConsts::implicit_step`] compiled for `N` layers per column (or for the count at
    /// run time: `column_solve::layers`); the same operations either way.
    #[inline(always)]
    pub fn implicit_step_with_layers<const N: usize>(
        &self,
        s: &mut FeedState<L>,
        trough: TroughSurface<L>,
        dt: L,
        w: &mut ColumnWork<L>,
        commit: bool,
    ) -> [L; 3] {
        let n = layers::<N>(self.layers);
        let m = self.layer_mass;
        let m_over_dt = m / dt;
        let zero = L::splat(0.0);
        let surface_xi_dot = trough.vx - self.trough_height * trough.valpha;
        let mut reaction = [zero; 3];
        // The implicit dashpot adds m/(c dt) to the diagonal (see docs/MODEL-NOTES.md).
        let dashpot = self.implicit_dashpot();
        let kappa = if dashpot {
            m / (self.damping * dt)
        } else {
            zero
        };
        if dashpot {
            for j in 0..n {
                w.dashpot_diag[j] = w.chain_diag[j] + kappa;
            }
        }
        let g_dt = self.gravity * dt;
        for (k, &arm) in self.arms.iter().enumerate() {
            let column = k * n..(k + 1) * n;
            let surface_eta = trough.y + arm * trough.alpha;
            let surface_eta_dot = trough.vy + arm * trough.valpha;
            // Normal problem: δ̇⁺ = c − (dt/m) L F with c from the contact-free prediction.
            {
                // The column's slices, cut once so that the loop indexes without bounds checks.
                let eta = &s.eta[column.clone()];
                let eta_dot = &s.eta_dot[column.clone()];
                let (rhs, lo, hi, at_lo, at_hi) = (
                    &mut w.rhs[..n],
                    &mut w.lo[..n],
                    &mut w.hi[..n],
                    &mut w.at_lo[..n],
                    &mut w.at_hi[..n],
                );
                for j in 0..n {
                    let (below_eta, below_rate_now, below_free) = if j == 0 {
                        (surface_eta, surface_eta_dot, surface_eta_dot)
                    } else {
                        (eta[j - 1], eta_dot[j - 1], eta_dot[j - 1] - g_dt)
                    };
                    let delta = below_eta - eta[j];
                    let c = below_free - (eta_dot[j] - g_dt);
                    let rate_now = below_rate_now - eta_dot[j];
                    let touching = delta.lgt(zero);
                    let elastic = L::select(touching, self.elastic_force(delta), zero);
                    rhs[j] = c * m_over_dt;
                    let (positive, negative) = guess_from_rate(rate_now);
                    if dashpot {
                        lo[j] = zero;
                        hi[j] = L::select(touching, L::splat(f64::INFINITY), zero);
                        rhs[j] = L::select(touching, kappa * elastic + c * m_over_dt, rhs[j]);
                        // Touching: free; apart: the guess from the rate.
                        at_hi[j] = L::and(L::not(touching), positive);
                        at_lo[j] = L::and(L::not(touching), negative);
                    } else {
                        if self.law == ContactLaw::SpringDashpot {
                            lo[j] = elastic;
                        } else {
                            lo[j] = L::select(touching, self.restitution_sq * elastic, zero);
                        }
                        hi[j] = elastic;
                        at_hi[j] = positive;
                        at_lo[j] = negative;
                    }
                }
            }
            w.solve::<N>(ColumnProblem::Normal { dashpot });
            // Tangential problem: slip⁺ = d + (dt/m) L T, T ∈ −μ F Sgn(slip⁺).
            {
                let xi_dot = &s.xi_dot[column.clone()];
                let (rhs, lo, hi, at_lo, at_hi, normal) = (
                    &mut w.rhs[..n],
                    &mut w.lo[..n],
                    &mut w.hi[..n],
                    &mut w.at_lo[..n],
                    &mut w.at_hi[..n],
                    &w.normal[..n],
                );
                for j in 0..n {
                    let below = if j == 0 {
                        surface_xi_dot
                    } else {
                        xi_dot[j - 1]
                    };
                    let slip_free = xi_dot[j] - below;
                    let bound = self.friction * normal[j];
                    lo[j] = -bound;
                    hi[j] = bound;
                    rhs[j] = -slip_free * m_over_dt;
                    (at_lo[j], at_hi[j]) = guess_from_rate(slip_free);
                }
            }
            w.solve::<N>(ColumnProblem::Tangential);
            let (normal, tangential) = (&w.normal[..n], &w.tangential[..n]);
            if commit {
                self.apply_column_forces::<N>(s, k, normal, tangential, dt);
            } else {
                let stored = &mut w.trial_forces[2 * k * n..2 * (k + 1) * n];
                stored[..n].copy_from_slice(normal);
                stored[n..].copy_from_slice(tangential);
            }
            reaction[0] -= tangential[0];
            reaction[1] -= normal[0];
            reaction[2] += self.trough_height * tangential[0] - arm * normal[0];
        }
        reaction
    }

    /// Commit the forces of the last trial pass ([`FeedConsts::implicit_step`] with `commit`
    /// false): the state becomes exactly what a committing pass at that pass's trough would have
    /// made of it.
    #[inline(always)]
    pub fn commit_trial(&self, s: &mut FeedState<L>, dt: L, w: &ColumnWork<L>) {
        self.commit_trial_with_layers::<RUNTIME_LAYERS>(s, dt, w)
    }

    /// [`FeedConsts::commit_trial`] compiled for `N` layers per column (as
    /// [`FeedConsts::implicit_step_with_layers`]).
    #[inline(always)]
    pub fn commit_trial_with_layers<const N: usize>(
        &self,
        s: &mut FeedState<L>,
        dt: L,
        w: &ColumnWork<L>,
    ) {
        let n = layers::<N>(self.layers);
        for k in 0..self.arms.len() {
            let stored = &w.trial_forces[2 * k * n..2 * (k + 1) * n];
            self.apply_column_forces::<N>(s, k, &stored[..n], &stored[n..], dt);
        }
    }

    /// A lane group's step where the lanes of `second` need the second pass and the others
    /// commit their trial: keeps the trial's forces, runs the second pass at `corrected` as a
    /// trial, and commits for each lane the forces its scalar step would have committed (the
    /// trial's, or the second pass's). Returns each lane's reaction (the trial's `trial` or the
    /// second pass's). Compiled for `N` layers per column (as
    /// [`FeedConsts::implicit_step_with_layers`]).
    #[inline(always)]
    pub fn second_pass_where<const N: usize>(
        &self,
        second: L::Mask,
        s: &mut FeedState<L>,
        corrected: TroughSurface<L>,
        trial: [L; 3],
        dt: L,
        w: &mut ColumnWork<L>,
    ) -> [L; 3] {
        std::mem::swap(&mut w.kept_forces, &mut w.trial_forces);
        let again = self.implicit_step_with_layers::<N>(s, corrected, dt, w, false);
        for (f, &kept) in w.trial_forces.iter_mut().zip(&w.kept_forces) {
            *f = L::select(second, *f, kept);
        }
        self.commit_trial_with_layers::<N>(s, dt, w);
        std::array::from_fn(|i| L::select(second, again[i], trial[i]))
    }

    /// New velocities of column k from its interface forces, positions from the new velocities.
    #[inline(always)]
    fn apply_column_forces<const N: usize>(
        &self,
        s: &mut FeedState<L>,
        k: usize,
        normal: &[L],
        tangential: &[L],
        dt: L,
    ) {
        let n = layers::<N>(self.layers);
        let dt_over_m = dt / self.layer_mass;
        let minus_g_dt = dt * (-self.gravity);
        let zero = L::splat(0.0);
        let column = k * n..(k + 1) * n;
        let eta = &mut s.eta[column.clone()];
        let eta_dot = &mut s.eta_dot[column.clone()];
        let xi = &mut s.xi[column.clone()];
        let xi_dot = &mut s.xi_dot[column];
        let (normal, tangential) = (&normal[..n], &tangential[..n]);
        for j in 0..n {
            let (f_above, t_above) = if j + 1 < n {
                (normal[j + 1], tangential[j + 1])
            } else {
                (zero, zero)
            };
            eta_dot[j] += minus_g_dt + dt_over_m * (normal[j] - f_above);
            xi_dot[j] += dt_over_m * (tangential[j] - t_above);
            eta[j] += eta_dot[j] * dt;
            xi[j] += xi_dot[j] * dt;
        }
    }
}

/// Motion of the trough surface that the bottom layers rest on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TroughSurface<L = f64> {
    pub y: L,
    pub vy: L,
    pub alpha: L,
    pub valpha: L,
    pub vx: L,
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

    /// A trough surface at rest at height zero, or moving as given.
    fn surface(vx: f64, vy: f64) -> TroughSurface {
        TroughSurface {
            y: 0.0,
            vy,
            alpha: 0.0,
            valpha: 0.0,
            vx,
        }
    }

    /// Committing a trial pass's forces is exactly a committing pass at the trial's trough.
    #[test]
    fn committing_the_trial_equals_a_committing_pass_at_its_trough() {
        let mut p = Params::default();
        p.feed.mass = 20.0;
        let c = FeedConsts::new(&p);
        let mut rng = Lcg(5);
        for law in [ContactLaw::Paper, ContactLaw::SpringDashpot] {
            let mut c = c.clone();
            c.law = law;
            for _ in 0..50 {
                let mut s = FeedState::at_rest(c.layers_total());
                for i in 0..s.eta.len() {
                    s.eta[i] = (rng.uniform() - 0.6) * 1e-5 - 1e-5 * (i % c.layers) as f64;
                    s.eta_dot[i] = (rng.uniform() - 0.5) * 0.2;
                    s.xi_dot[i] = (rng.uniform() - 0.5) * 0.2;
                }
                let t = surface((rng.uniform() - 0.5) * 0.3, (rng.uniform() - 0.5) * 0.3);
                let mut w = ColumnWork::new(c.columns, c.layers);
                let (mut trial, mut direct) = (s.clone(), s.clone());
                let r_trial = c.implicit_step(&mut trial, t, 3.2e-5, &mut w, false);
                assert_eq!(trial, s, "a trial pass changes nothing");
                c.commit_trial(&mut trial, 3.2e-5, &w);
                let r_direct = c.implicit_step(&mut direct, t, 3.2e-5, &mut w, true);
                assert_eq!(r_trial, r_direct);
                assert_eq!(trial, direct, "{law:?}");
            }
        }
    }

    fn one_column(law: ContactLaw, layers: u32, mass: f64) -> FeedConsts {
        let mut p = Params::default();
        p.feed.contact = law;
        p.feed.columns = 1;
        p.feed.layers = layers;
        p.feed.mass = mass;
        FeedConsts::new(&p)
    }

    use crate::model::test_rng::Lcg;

    /// End-of-step interface rates (δ̇⁺, slip⁺) of a column for given interface forces, written
    /// from the layer equations (10) directly, independently of the solver's matrix.
    fn rates(
        c: &FeedConsts,
        s: &FeedState,
        t: TroughSurface,
        dt: f64,
        normal: &[f64],
        tangential: &[f64],
    ) -> (Vec<f64>, Vec<f64>) {
        let n = c.layers;
        let m = c.layer_mass;
        let w: Vec<f64> = (0..n)
            .map(|j| {
                let above = if j + 1 < n { normal[j + 1] } else { 0.0 };
                s.eta_dot[j] + dt * (-c.gravity + (normal[j] - above) / m)
            })
            .collect();
        let u: Vec<f64> = (0..n)
            .map(|j| {
                let above = if j + 1 < n { tangential[j + 1] } else { 0.0 };
                s.xi_dot[j] + dt * (tangential[j] - above) / m
            })
            .collect();
        let rate = (0..n)
            .map(|j| if j == 0 { t.vy } else { w[j - 1] } - w[j])
            .collect();
        let slip = (0..n)
            .map(|j| u[j] - if j == 0 { t.vx } else { u[j - 1] })
            .collect();
        (rate, slip)
    }

    /// Every stick/slide/separate (and compress/restitute/rest) case of an n-layer column: the
    /// forces each case implies, kept if the case's own sign conditions hold. Returns every
    /// consistent (F, T).
    fn brute_force(
        c: &FeedConsts,
        s: &FeedState,
        t: TroughSurface,
        dt: f64,
    ) -> Vec<(Vec<f64>, Vec<f64>)> {
        use nalgebra::{DMatrix, DVector};
        let n = c.layers;
        let mut below = vec![t.y];
        below.extend_from_slice(&s.eta[..n - 1]);
        let elastic: Vec<f64> = (0..n)
            .map(|j| {
                let d = below[j] - s.eta[j];
                if d > 0.0 {
                    c.elastic_force(d)
                } else {
                    0.0
                }
            })
            .collect();
        // The affine maps F ↦ δ̇⁺ and T ↦ slip⁺, probed at unit vectors.
        let zero = vec![0.0; n];
        let (r0, s0) = rates(c, s, t, dt, &zero, &zero);
        let unit = |j: usize| {
            let mut e = vec![0.0; n];
            e[j] = 1.0;
            e
        };
        let ar = DMatrix::from_fn(n, n, |i, j| {
            rates(c, s, t, dt, &unit(j), &zero).0[i] - r0[i]
        });
        let asl = DMatrix::from_fn(n, n, |i, j| {
            rates(c, s, t, dt, &zero, &unit(j)).1[i] - s0[i]
        });
        let tol = 1e-9;
        let mut found = Vec::new();
        let cases = 3usize.pow(2 * n as u32);
        for case in 0..cases {
            let branch = |j: usize| (case / 3usize.pow(j as u32)) % 3;
            // Normal: 0 compression (F = K, δ̇⁺ ≥ 0), 1 restitution (F = R²K, δ̇⁺ ≤ 0),
            // 2 rest (δ̇⁺ = 0, R²K ≤ F ≤ K); apart (K = 0) only as F = 0.
            let mut a = DMatrix::zeros(n, n);
            let mut b = DVector::zeros(n);
            for j in 0..n {
                match branch(j) {
                    0 => {
                        a[(j, j)] = 1.0;
                        b[j] = elastic[j];
                    }
                    1 => {
                        a[(j, j)] = 1.0;
                        b[j] = c.restitution_sq * elastic[j];
                    }
                    _ => {
                        for k in 0..n {
                            a[(j, k)] = ar[(j, k)];
                        }
                        b[j] = -r0[j];
                    }
                }
            }
            let Some(f) = a.lu().solve(&b) else { continue };
            let f: Vec<f64> = f.iter().copied().collect();
            let (rate, _) = rates(c, s, t, dt, &f, &zero);
            let normal_ok = (0..n).all(|j| {
                let k = elastic[j];
                let scale = 1.0 + k;
                match branch(j) {
                    0 => rate[j] >= -tol,
                    1 => rate[j] <= tol,
                    _ => f[j] >= c.restitution_sq * k - tol * scale && f[j] <= k + tol * scale,
                }
            });
            if !normal_ok {
                continue;
            }
            // Tangential: 0 slide forward (T = −μF, slip⁺ ≥ 0), 1 slide back (T = μF,
            // slip⁺ ≤ 0), 2 stick (slip⁺ = 0, |T| ≤ μF).
            let mut a = DMatrix::zeros(n, n);
            let mut b = DVector::zeros(n);
            for j in 0..n {
                let tj = branch(n + j);
                match tj {
                    0 | 1 => {
                        a[(j, j)] = 1.0;
                        b[j] = if tj == 0 { -1.0 } else { 1.0 } * c.friction * f[j];
                    }
                    _ => {
                        for k in 0..n {
                            a[(j, k)] = asl[(j, k)];
                        }
                        b[j] = -s0[j];
                    }
                }
            }
            let Some(tt) = a.lu().solve(&b) else { continue };
            let tt: Vec<f64> = tt.iter().copied().collect();
            let (_, slip) = rates(c, s, t, dt, &f, &tt);
            let tangential_ok = (0..n).all(|j| {
                let bound = c.friction * f[j];
                match branch(n + j) {
                    0 => slip[j] >= -tol,
                    1 => slip[j] <= tol,
                    _ => tt[j].abs() <= bound + tol * (1.0 + bound),
                }
            });
            // Cases that differ only where the branches coincide (apart: K = 0; μF = 0) give
            // the same forces: keep distinct solutions only.
            let same = |(a, b): &(Vec<f64>, Vec<f64>)| {
                (0..n).all(|j| {
                    (a[j] - f[j]).abs() <= 1e-9 * (1.0 + f[j].abs())
                        && (b[j] - tt[j]).abs() <= 1e-9 * (1.0 + tt[j].abs())
                })
            };
            if tangential_ok && !found.iter().any(same) {
                found.push((f, tt));
            }
        }
        found
    }

    #[test]
    fn implicit_column_solve_equals_brute_force_enumeration() {
        let mut rng = Lcg(5);
        let dt = 4e-5;
        let mut checked = 0;
        for trial in 0..600 {
            let n = 1 + trial % 3;
            let law = if trial % 2 == 0 {
                ContactLaw::Paper
            } else {
                ContactLaw::SpringDashpot
            };
            let c = one_column(law, n as u32, 0.5 + 3.0 * rng.uniform() * n as f64);
            let mut s = FeedState::at_rest(n);
            // Penetrations of a few micrometres (some interfaces apart), rates of cm/s, some
            // exactly zero (resting, sticking).
            let mut below = 0.0;
            for j in 0..n {
                let d = 4e-6 * rng.signed() + 1e-6;
                s.eta[j] = below - d;
                below = s.eta[j];
                s.eta_dot[j] = if rng.uniform() < 0.3 {
                    0.0
                } else {
                    0.05 * rng.signed()
                };
                s.xi_dot[j] = if rng.uniform() < 0.3 {
                    0.0
                } else {
                    0.05 * rng.signed()
                };
            }
            let t = surface(0.05 * rng.signed(), 0.05 * rng.signed());
            let expected = brute_force(&c, &s, t, dt);
            if c.law == ContactLaw::SpringDashpot {
                // The dashpot law is not in the 3-branch form; it is checked by its inclusion below.
            } else {
                assert_eq!(
                    expected.len(),
                    1,
                    "trial {trial}: {} consistent cases",
                    expected.len()
                );
            }
            let mut w = ColumnWork::new(1, n);
            let before = s.clone();
            c.implicit_step(&mut s, t, dt, &mut w, true);
            assert_eq!(w.counts.fallbacks, 0);
            // Forces back from the velocity change: F_j − F_{j+1} = m (Δη̇_j/dt + g).
            let m = c.layer_mass;
            let mut normal = vec![0.0; n];
            let mut tangential = vec![0.0; n];
            for j in (0..n).rev() {
                let above = if j + 1 < n { normal[j + 1] } else { 0.0 };
                normal[j] = above + m * ((s.eta_dot[j] - before.eta_dot[j]) / dt + c.gravity);
                let above = if j + 1 < n { tangential[j + 1] } else { 0.0 };
                tangential[j] = above + m * (s.xi_dot[j] - before.xi_dot[j]) / dt;
            }
            if c.law == ContactLaw::Paper {
                let (f, tt) = &expected[0];
                for j in 0..n {
                    let scale = 1.0 + f[j].abs();
                    assert!(
                        (normal[j] - f[j]).abs() < 1e-6 * scale,
                        "trial {trial} F{j}: {} vs {}",
                        normal[j],
                        f[j]
                    );
                    assert!(
                        (tangential[j] - tt[j]).abs() < 1e-6 * scale,
                        "trial {trial} T{j}: {} vs {}",
                        tangential[j],
                        tt[j]
                    );
                }
            } else {
                // F = max(0, K + c δ̇⁺) with δ̇⁺ from the new velocities.
                let (rate, slip) = rates(&c, &before, t, dt, &normal, &tangential);
                let mut below = t.y;
                for j in 0..n {
                    let d = below - before.eta[j];
                    below = before.eta[j];
                    let want = if d > 0.0 {
                        (c.elastic_force(d) + c.damping * rate[j]).max(0.0)
                    } else {
                        0.0
                    };
                    assert!(
                        (normal[j] - want).abs() < 1e-6 * (1.0 + want),
                        "trial {trial} dashpot F{j}"
                    );
                    let bound = c.friction * normal[j];
                    assert!(tangential[j].abs() <= bound * (1.0 + 1e-9) + 1e-9);
                    if slip[j].abs() > 1e-9 {
                        assert!(
                            (tangential[j] + bound * slip[j].signum()).abs() < 1e-6 * (1.0 + bound),
                            "trial {trial} T{j} slides against its slip"
                        );
                    }
                }
            }
            checked += 1;
        }
        assert_eq!(checked, 600);
    }

    #[test]
    fn a_stacked_column_resting_on_a_still_trough_stays_exactly_still() {
        for law in [ContactLaw::Paper, ContactLaw::SpringDashpot] {
            let c = one_column(law, 4, 4.0);
            let mut s = FeedState::at_rest(4);
            let mut below = 0.0;
            for j in 0..4 {
                below -= c.static_penetration(j + 1).0;
                s.eta[j] = below;
            }
            let start = s.clone();
            let mut w = ColumnWork::new(1, 4);
            for _ in 0..100_000 {
                c.implicit_step(&mut s, surface(0.0, 0.0), 4e-5, &mut w, true);
            }
            for j in 0..4 {
                assert!(
                    s.eta_dot[j].abs() < 1e-12,
                    "{law:?}: η̇{j} = {}",
                    s.eta_dot[j]
                );
                assert_eq!(s.xi_dot[j], 0.0, "{law:?}: slip{j}");
                assert!(
                    (s.eta[j] - start.eta[j]).abs() < 1e-12,
                    "{law:?}: layer {j} moved by {}",
                    s.eta[j] - start.eta[j]
                );
            }
        }
    }

    #[test]
    fn a_block_on_an_accelerating_trough_sticks_below_mu_g_and_slides_at_the_coulomb_rate() {
        let c = one_column(ContactLaw::Paper, 1, 1.0);
        let g = c.gravity;
        let mu = c.friction;
        let dt = 4e-5;
        let steps = 5_000;
        // Horizontal trough acceleration a (and, in the second set, an upward acceleration that
        // raises the normal force to m (g + a_y)).
        for (a_x, a_y) in [(0.5, 0.0), (0.99, 0.0), (1.01, 0.0), (2.0, 0.0), (1.2, 0.5)] {
            let a = a_x * mu * g;
            let ay = a_y * g;
            let mut s = FeedState::at_rest(1);
            s.eta[0] = -c.static_penetration(1).0;
            let mut w = ColumnWork::new(1, 1);
            let mut y = 0.0;
            for i in 0..steps {
                let t_next = (i + 1) as f64 * dt;
                let t = TroughSurface {
                    y,
                    vy: ay * t_next,
                    alpha: 0.0,
                    valpha: 0.0,
                    vx: a * t_next,
                };
                c.implicit_step(&mut s, t, dt, &mut w, true);
                y += t.vy * dt;
            }
            let time = steps as f64 * dt;
            let trough = a * time;
            let limit = mu * (g + ay);
            if a <= limit {
                assert!(
                    (s.xi_dot[0] - trough).abs() < 1e-9 * trough,
                    "a = {a_x} μg: sticks, {} vs {trough}",
                    s.xi_dot[0]
                );
            } else {
                // Sliding from the first step: the block accelerates at exactly μ (g + a_y).
                let want = limit * time;
                assert!(
                    (s.xi_dot[0] - want).abs() < 2e-3 * want,
                    "a = {a_x} μg: slides at μ(g + a_y), {} vs {want}",
                    s.xi_dot[0]
                );
            }
        }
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
