//! The initial-condition samplers of an ensemble: how the K runs of one operating point start.
//! A run's start is a pure function of (seed, point, run index), so an ensemble's results do not
//! depend on chunking, shards, the backend or a resume.
//!
//! - `phase`: the study's start (`warm` by default) with the rotor angle of run r of K at
//!   2π r/K (what `replicas` always meant);
//! - `rest`: the cold start (body at rest, feed touching and unloaded), the rotor angle spread
//!   the same way;
//! - `perturbed`: the `phase` start, then the body's periodic response scaled by a factor drawn
//!   uniformly in [1 − body_scale, 1 + body_scale], every feed layer lifted above the layer (or
//!   trough) under it by a gap drawn uniformly in [0, layer_lift] (the lifts add up the column,
//!   so no layer starts deeper in another than at rest), and each layer's normal and tangential
//!   velocity offset by draws uniform in [−layer_velocity, +layer_velocity]. The draws come from
//!   one SplitMix64 stream per run (`crate::rng::stream` of the seed, the point and the run), in
//!   the order: body factor, then per column and per layer from the bottom: lift, normal
//!   velocity, tangential velocity.

use crate::model::feed::{FeedConsts, FeedState};
use crate::rng::{stream, SplitMix64};
use serde::{Deserialize, Serialize};

/// How the runs of an ensemble start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Sampler {
    /// The study's start, the rotor angle spread over one turn.
    #[default]
    Phase,
    /// The `phase` start with the body's response scaled and the layers lifted and set moving
    /// at random within [`PerturbationBounds`].
    Perturbed,
    /// The cold start, the rotor angle spread over one turn.
    Rest,
}

impl Sampler {
    pub fn name(self) -> &'static str {
        match self {
            Sampler::Phase => "phase",
            Sampler::Perturbed => "perturbed",
            Sampler::Rest => "rest",
        }
    }
}

/// The bounds of the `perturbed` sampler's draws.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerturbationBounds {
    /// The body's response is scaled by a factor uniform in [1 − body_scale, 1 + body_scale].
    #[serde(default = "default_body_scale")]
    pub body_scale: f64,
    /// Each layer's gap above the one under it is uniform in [0, layer_lift] (m).
    #[serde(default = "default_layer_lift")]
    pub layer_lift: f64,
    /// Each layer's normal and tangential velocities are offset uniformly within ± this (m/s).
    #[serde(default = "default_layer_velocity")]
    pub layer_velocity: f64,
}

pub const DEFAULT_BODY_SCALE: f64 = 0.5;
pub const DEFAULT_LAYER_LIFT: f64 = 1e-3;
pub const DEFAULT_LAYER_VELOCITY: f64 = 0.1;

fn default_body_scale() -> f64 {
    DEFAULT_BODY_SCALE
}
fn default_layer_lift() -> f64 {
    DEFAULT_LAYER_LIFT
}
fn default_layer_velocity() -> f64 {
    DEFAULT_LAYER_VELOCITY
}

impl Default for PerturbationBounds {
    fn default() -> Self {
        Self {
            body_scale: DEFAULT_BODY_SCALE,
            layer_lift: DEFAULT_LAYER_LIFT,
            layer_velocity: DEFAULT_LAYER_VELOCITY,
        }
    }
}

impl PerturbationBounds {
    /// `Err((key, message))`: the bound out of range, by its key under `[perturbation]`.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let checks: [(&'static str, f64, f64, &str); 3] = [
            (
                "body_scale",
                self.body_scale,
                0.99,
                "a fraction in [0, 0.99]",
            ),
            ("layer_lift", self.layer_lift, 0.05, "a gap in [0, 0.05] m"),
            (
                "layer_velocity",
                self.layer_velocity,
                5.0,
                "a speed in [0, 5] m/s",
            ),
        ];
        for (key, v, max, what) in checks {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err((key, format!("must be {what}, got {v}")));
            }
        }
        Ok(())
    }
}

/// One run's draws of the `perturbed` sampler.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Perturbation {
    pub stream: u64,
    pub bounds: PerturbationBounds,
}

impl Perturbation {
    /// Run `run` of operating point `point` (the grid index of its first run divided by K) of
    /// an ensemble seeded `seed`.
    pub fn new(seed: u64, point: u64, run: u32, bounds: PerturbationBounds) -> Self {
        Self {
            stream: stream(&[seed, point, run as u64]),
            bounds,
        }
    }

    fn rng(&self) -> SplitMix64 {
        SplitMix64::new(self.stream)
    }

    /// The factor on the body's periodic response (the stream's first draw).
    pub fn body_factor(&self) -> f64 {
        1.0 + self.bounds.body_scale * (2.0 * self.rng().unit() - 1.0)
    }

    /// Lift and set moving every layer of a resting feed (the draws after the body factor).
    pub fn apply_to_feed(&self, feed: &FeedConsts, state: &mut FeedState) {
        let mut rng = self.rng();
        rng.next_u64();
        let b = self.bounds;
        let n = feed.layers;
        for k in 0..feed.arms.len() {
            let mut lift = 0.0;
            for j in 0..n {
                let i = k * n + j;
                lift += b.layer_lift * rng.unit();
                state.eta[i] += lift;
                state.eta_dot[i] += b.layer_velocity * (2.0 * rng.unit() - 1.0);
                state.xi_dot[i] += b.layer_velocity * (2.0 * rng.unit() - 1.0);
            }
        }
    }
}

/// A study's ensemble: K runs per operating point started by one sampler (K is the study's
/// `runs`). A study that names none of the ensemble keys has none, and looks as it always did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ensemble {
    pub sampler: Sampler,
    pub seed: u64,
    /// The `perturbed` sampler's bounds (absent for the other samplers).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub perturbation: Option<PerturbationBounds>,
}

impl Ensemble {
    /// Run `run` of the point whose runs begin at grid index `point * K`: its draws, for the
    /// `perturbed` sampler.
    pub fn perturbation(&self, point: u64, run: u32) -> Option<Perturbation> {
        match (self.sampler, self.perturbation) {
            (Sampler::Perturbed, Some(bounds)) => {
                Some(Perturbation::new(self.seed, point, run, bounds))
            }
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_s_draws_depend_on_its_seed_point_and_index_only() {
        let b = PerturbationBounds::default();
        let a = Perturbation::new(1, 40, 3, b);
        assert_eq!(a, Perturbation::new(1, 40, 3, b));
        for other in [
            Perturbation::new(2, 40, 3, b),
            Perturbation::new(1, 41, 3, b),
            Perturbation::new(1, 40, 4, b),
        ] {
            assert_ne!(a.body_factor(), other.body_factor());
        }
    }

    #[test]
    fn the_body_factor_stays_within_its_bound() {
        let b = PerturbationBounds {
            body_scale: 0.3,
            ..Default::default()
        };
        let f: Vec<f64> = (0..2000)
            .map(|r| Perturbation::new(7, 0, r, b).body_factor())
            .collect();
        assert!(f.iter().all(|x| (0.7..=1.3).contains(x)));
        // Uniform: both ends are reached within a few per cent.
        assert!(f.iter().cloned().fold(f64::INFINITY, f64::min) < 0.72);
        assert!(f.iter().cloned().fold(0.0, f64::max) > 1.28);
    }

    #[test]
    fn bounds_out_of_range_are_named() {
        let bad = PerturbationBounds {
            layer_lift: -1e-3,
            ..Default::default()
        };
        assert_eq!(bad.validate().unwrap_err().0, "layer_lift");
        assert!(PerturbationBounds::default().validate().is_ok());
    }
}
