//! The warm start of the measuring protocol (MODEL.md §6): the linear body's periodic steady
//! state at the expected rotor speed, on its static sag under the feed's weight, with every feed
//! layer resting at its static penetration and moving with the trough under it.
//!
//! The feed enters the linear model as mass rigidly carried by the trough (added to x and y and,
//! at its lever arms, to α). That is the state of a feed resting on the trough; a feed that hops
//! is carried for part of each cycle only, so the start is close to, not on, the real steady state,
//! and the protocol still settles and checks for steady state before it averages.

use super::frf::unbalance_force;
use super::modes::linear_matrices;
use super::sampler::Perturbation;
use crate::model::body::{ALPHA, F1, F2, PHI, X, Y};
use crate::model::feed::{FeedConsts, FeedState};
use crate::model::{Conveyor, DriveKind, Params, State};
use nalgebra::{Complex, SMatrix, SVector};

/// How a run starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Start {
    /// Body at rest at its unloaded equilibrium, feed touching and unloaded (the first protocol).
    Rest,
    /// The linear body's periodic steady state with the feed resting on it (this module).
    Warm,
}

impl Start {
    pub fn name(self) -> &'static str {
        match self {
            Start::Rest => "rest",
            Start::Warm => "warm",
        }
    }

    /// What a manifest written before the start was recorded used.
    pub fn legacy() -> Self {
        Start::Rest
    }
}

/// The protocol's initial state for `start` at control value ω_ss and vibrator angle φ0.
pub fn initial_state(
    params: &Params,
    start: Start,
    omega_ss: f64,
    phi0: f64,
    perturbation: Option<&Perturbation>,
) -> State {
    let conveyor = Conveyor::new(params);
    let mut state = match start {
        Start::Rest => conveyor.initial_state(omega_ss, phi0),
        Start::Warm if params.motor.drive == DriveKind::Prescribed => {
            prescribed_warm_state(&conveyor, omega_ss, phi0)
        }
        Start::Warm => {
            let scale = perturbation.map_or(1.0, |p| p.body_factor());
            warm_state(params, &conveyor, omega_ss, phi0, scale)
        }
    };
    if let Some(p) = perturbation.filter(|_| conveyor.has_feed()) {
        p.apply_to_feed(&conveyor.feed, &mut state.feed);
    }
    state
}

/// The warm start under the prescribed drive: the trough on its orbit at phase φ0, every layer
/// resting on it at its static penetration and moving with it (the feed's reaction is its
/// weight; it does not act back on a prescribed trough).
fn prescribed_warm_state(conveyor: &Conveyor, omega_ss: f64, phi0: f64) -> State {
    let mut state = conveyor.initial_state(omega_ss, phi0);
    if conveyor.has_feed() {
        let feed = &conveyor.feed;
        let weight = feed.layer_mass * feed.layers as f64 * feed.gravity;
        let reaction = [
            0.0,
            -weight * feed.arms.len() as f64,
            -weight * feed.arms.iter().sum::<f64>(),
        ];
        state.feed = resting_feed(feed, &state, reaction);
    }
    state
}

/// `response_scale` multiplies the periodic response about the sag (1: the linear steady
/// state; the `perturbed` sampler draws it).
fn warm_state(
    params: &Params,
    conveyor: &Conveyor,
    omega_ss: f64,
    phi0: f64,
    response_scale: f64,
) -> State {
    let feed = &conveyor.feed;
    let (mut m, k, c) = linear_matrices(params);
    // The resting feed as rigid mass on the trough surface at (s_k, h).
    let column_mass = feed.layer_mass * feed.layers as f64;
    let h = feed.trough_height;
    for &s in &feed.arms {
        m[(0, 0)] += column_mass;
        m[(1, 1)] += column_mass;
        m[(0, 2)] -= column_mass * h;
        m[(1, 2)] += column_mass * s;
        m[(2, 2)] += column_mass * (s * s + h * h);
    }
    m[(2, 0)] = m[(0, 2)];
    m[(2, 1)] = m[(1, 2)];

    // Static sag: K q = weight of the feed on (y, α); the machine's own weight is balanced.
    let weight = column_mass * feed.gravity;
    let mut load = SVector::<f64, 5>::zeros();
    for &s in &feed.arms {
        load[1] -= weight;
        load[2] -= weight * s;
    }
    let sag = k.lu().solve(&load).unwrap_or_else(SVector::zeros);

    // Periodic response at the rotor speed, φ = φ0 + ω t (the slip of the motor is a fraction
    // of a per cent at the operating points, so ω = ω_ss).
    let omega = omega_ss;
    let force = unbalance_force(params, omega);
    let w2 = omega * omega;
    let dynamic = SMatrix::<Complex<f64>, 5, 5>::from_fn(|i, j| {
        Complex::new(k[(i, j)] - w2 * m[(i, j)], omega * c[(i, j)])
    });
    let zero = SVector::<Complex<f64>, 5>::from_element(Complex::new(0.0, 0.0));
    let phasor = dynamic
        .lu()
        .solve(&force)
        .filter(|x| x.iter().all(|z| z.re.is_finite() && z.im.is_finite()))
        .unwrap_or(zero);
    let turn = Complex::new(phi0.cos(), phi0.sin());
    let mut state = conveyor.initial_state(omega_ss, phi0);
    let coords = [X, Y, ALPHA, F1, F2];
    for (i, &q) in coords.iter().enumerate() {
        let z = phasor[i] * turn * response_scale;
        state.body.q[q] = sag[i] + z.re;
        state.body.v[q] = (Complex::new(0.0, omega) * z).re;
    }
    state.body.q[PHI] = phi0;
    state.body.v[PHI] = omega_ss;
    if conveyor.has_feed() {
        state.feed = resting_feed(feed, &state, [0.0, load[1], load[2]]);
    }
    state
}

/// Every column resting on the trough at its static penetrations (the compression branch of
/// the paper's law: the penetration a column reaches when it is loaded from touching), every
/// layer moving with the trough surface under it; its reaction is `weight_reaction`, the feed's
/// weight as generalised forces on (x, y, α) (the static load of the sag).
fn resting_feed(feed: &FeedConsts, state: &State, weight_reaction: [f64; 3]) -> FeedState {
    let b = &state.body;
    let n = feed.layers;
    let mut s = FeedState::at_rest(feed.layers_total());
    let surface_vx = b.v[X] - feed.trough_height * b.v[ALPHA];
    for (k, &arm) in feed.arms.iter().enumerate() {
        let mut eta = b.q[Y] + arm * b.q[ALPHA];
        let eta_dot = b.v[Y] + arm * b.v[ALPHA];
        for j in 0..n {
            let i = k * n + j;
            eta -= feed.static_penetration(j + 1).0;
            s.eta[i] = eta;
            s.eta_dot[i] = eta_dot;
            s.xi_dot[i] = surface_vx;
        }
    }
    s.reaction = weight_reaction;
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{DriveInput, Scheme};

    #[test]
    fn without_unbalance_the_warm_start_is_a_state_of_rest() {
        // e = 0: no excitation, so the warm start is the static sag with the feed resting on it,
        // and the implicit step keeps it there.
        let mut p = Params::default();
        p.vibrator.eccentricity = 0.0;
        p.body.support_right = 0.4;
        let conveyor = Conveyor::new(&p);
        let mut s = initial_state(&p, Start::Warm, 133.2, 0.0, None);
        let y0 = s.body.q[Y];
        let expected_sag = -p.feed.mass * p.gravity / (2.0 * p.body.k_y);
        assert!(
            y0 < 0.0 && (y0 - expected_sag).abs() < 0.2 * expected_sag.abs(),
            "{y0}"
        );
        let mut scratch = conveyor.scratch();
        for _ in 0..2000 {
            conveyor.step(
                Scheme::Implicit,
                &mut s,
                &mut scratch,
                3.2e-5,
                DriveInput::constant(133.2),
            );
        }
        assert!((s.body.q[Y] - y0).abs() < 1e-9, "{} vs {y0}", s.body.q[Y]);
        assert!(
            s.body.v.iter().take(3).all(|v| v.abs() < 1e-6),
            "{:?}",
            s.body.v
        );
        assert!(s.feed.xi_dot.iter().all(|v| v.abs() < 1e-9));
    }
}
