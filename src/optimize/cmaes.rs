//! CMA-ES with ask/tell batches, as in N. Hansen, "The CMA Evolution Strategy: A Tutorial"
//! (arXiv:1604.00772, 2016), with its default strategy parameters (Table 1, positive weights
//! only: no active covariance update) and the rank-μ and rank-one updates of its Fig. 6.
//!
//! The search runs in the unit cube of the normalised design variables. A candidate outside the
//! cube is evaluated at its projection onto the cube, and the squared distance it was moved is
//! added to its rank (the tutorial's "repair plus penalty" boundary handling, §B.3). Every random
//! number comes from one SplitMix64 stream per generation, seeded from the run's seed and the
//! generation number, so that a generation's candidates are a function of the seed and the
//! results told before it: a resumed run replays the same search.

use nalgebra::{DMatrix, DVector, SymmetricEigen};

pub use crate::rng::SplitMix64;

/// One candidate of a generation: where it is sampled (`y` the step before σ, for the update)
/// and where it is evaluated (`x`, projected onto the unit cube).
#[derive(Debug, Clone)]
pub struct Candidate {
    pub y: DVector<f64>,
    pub x_sampled: DVector<f64>,
    pub x: Vec<f64>,
    /// Squared distance from the sampled point to the cube (0 inside).
    pub repair: f64,
}

/// The state of the search between generations.
#[derive(Debug, Clone)]
pub struct CmaEs {
    n: usize,
    pub lambda: usize,
    mu: usize,
    weights: Vec<f64>,
    mu_eff: f64,
    c_sigma: f64,
    d_sigma: f64,
    c_c: f64,
    c_1: f64,
    c_mu: f64,
    chi_n: f64,
    pub mean: DVector<f64>,
    pub sigma: f64,
    p_sigma: DVector<f64>,
    p_c: DVector<f64>,
    c: DMatrix<f64>,
    b: DMatrix<f64>,
    d: DVector<f64>,
    pub generation: u64,
    seed: u64,
}

/// The default population of the tutorial: 4 + ⌊3 ln n⌋.
pub fn default_population(n: usize) -> usize {
    4 + (3.0 * (n as f64).ln()).floor() as usize
}

impl CmaEs {
    /// A search of `n` variables from `mean` (in the unit cube) with step `sigma`, `lambda`
    /// candidates per generation.
    pub fn new(mean: Vec<f64>, sigma: f64, lambda: usize, seed: u64) -> CmaEs {
        let n = mean.len();
        let nf = n as f64;
        let mu = lambda / 2;
        let raw: Vec<f64> = (1..=mu)
            .map(|i| ((lambda as f64 + 1.0) / 2.0).ln() - (i as f64).ln())
            .collect();
        let total: f64 = raw.iter().sum();
        let weights: Vec<f64> = raw.iter().map(|w| w / total).collect();
        let mu_eff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        let c_sigma = (mu_eff + 2.0) / (nf + mu_eff + 5.0);
        let d_sigma = 1.0 + 2.0 * (((mu_eff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + c_sigma;
        let c_c = (4.0 + mu_eff / nf) / (nf + 4.0 + 2.0 * mu_eff / nf);
        let c_1 = 2.0 / ((nf + 1.3).powi(2) + mu_eff);
        let c_mu =
            (1.0 - c_1).min(2.0 * (mu_eff - 2.0 + 1.0 / mu_eff) / ((nf + 2.0).powi(2) + mu_eff));
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        CmaEs {
            n,
            lambda,
            mu,
            weights,
            mu_eff,
            c_sigma,
            d_sigma,
            c_c,
            c_1,
            c_mu,
            chi_n,
            mean: DVector::from_vec(mean),
            sigma,
            p_sigma: DVector::zeros(n),
            p_c: DVector::zeros(n),
            c: DMatrix::identity(n, n),
            b: DMatrix::identity(n, n),
            d: DVector::from_element(n, 1.0),
            generation: 0,
            seed,
        }
    }

    /// The candidates of the current generation (the same every time it is asked).
    pub fn ask(&self) -> Vec<Candidate> {
        let mut rng =
            SplitMix64::new(self.seed ^ self.generation.wrapping_mul(0xa076_1d64_78bd_642f));
        (0..self.lambda)
            .map(|_| {
                let z = DVector::from_fn(self.n, |_, _| rng.normal());
                let y = &self.b * z.component_mul(&self.d);
                let x_sampled = &self.mean + self.sigma * &y;
                let x: Vec<f64> = x_sampled.iter().map(|v| v.clamp(0.0, 1.0)).collect();
                let repair = x_sampled.iter().zip(&x).map(|(a, b)| (a - b).powi(2)).sum();
                Candidate {
                    y,
                    x_sampled,
                    x,
                    repair,
                }
            })
            .collect()
    }

    /// Tell the generation's candidates in rank order (best first) and move to the next
    /// generation.
    pub fn tell(&mut self, ranked: &[&Candidate]) {
        assert_eq!(ranked.len(), self.lambda, "one rank per candidate");
        let n = self.n;
        let y_w: DVector<f64> = ranked[..self.mu]
            .iter()
            .zip(&self.weights)
            .fold(DVector::zeros(n), |acc, (c, w)| acc + *w * &c.y);
        self.mean += self.sigma * &y_w;
        // C^{-1/2} ⟨y⟩_w = B D^{-1} Bᵀ ⟨y⟩_w.
        let c_inv_sqrt_y = &self.b * (self.b.transpose() * &y_w).component_div(&self.d);
        self.p_sigma = (1.0 - self.c_sigma) * &self.p_sigma
            + (self.c_sigma * (2.0 - self.c_sigma) * self.mu_eff).sqrt() * c_inv_sqrt_y;
        let g = self.generation as i32 + 1;
        let ps_norm = self.p_sigma.norm();
        let h_sigma = ps_norm / (1.0 - (1.0 - self.c_sigma).powi(2 * g)).sqrt()
            < (1.4 + 2.0 / (n as f64 + 1.0)) * self.chi_n;
        let h = if h_sigma { 1.0 } else { 0.0 };
        self.p_c = (1.0 - self.c_c) * &self.p_c
            + h * (self.c_c * (2.0 - self.c_c) * self.mu_eff).sqrt() * &y_w;
        let delta_h = (1.0 - h) * self.c_c * (2.0 - self.c_c);
        let rank_mu = ranked[..self.mu]
            .iter()
            .zip(&self.weights)
            .fold(DMatrix::zeros(n, n), |acc, (c, w)| {
                acc + *w * &c.y * c.y.transpose()
            });
        self.c = (1.0 - self.c_1 - self.c_mu) * &self.c
            + self.c_1 * (&self.p_c * self.p_c.transpose() + delta_h * &self.c)
            + self.c_mu * rank_mu;
        self.sigma *= ((self.c_sigma / self.d_sigma) * (ps_norm / self.chi_n - 1.0)).exp();
        // Keep C symmetric against round-off, then B and D from its eigendecomposition.
        self.c = (&self.c + self.c.transpose()) * 0.5;
        let eig = SymmetricEigen::new(self.c.clone());
        self.b = eig.eigenvectors;
        self.d = eig.eigenvalues.map(|v| v.max(1e-300).sqrt());
        self.generation += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(f: impl Fn(&[f64]) -> f64, n: usize, generations: usize, seed: u64) -> (f64, Vec<f64>) {
        let mut es = CmaEs::new(vec![0.8; n], 0.3, default_population(n), seed);
        let mut best = (f64::INFINITY, vec![]);
        for _ in 0..generations {
            let cands = es.ask();
            let mut scored: Vec<(f64, &Candidate)> =
                cands.iter().map(|c| (f(&c.x) + c.repair, c)).collect();
            scored.sort_by(|a, b| a.0.total_cmp(&b.0));
            if scored[0].0 < best.0 {
                best = (scored[0].0, scored[0].1.x.clone());
            }
            let ranked: Vec<&Candidate> = scored.iter().map(|(_, c)| *c).collect();
            es.tell(&ranked);
        }
        best
    }

    #[test]
    fn it_finds_the_minimum_of_a_shifted_ellipsoid_inside_the_cube() {
        let f = |x: &[f64]| {
            x.iter()
                .enumerate()
                .map(|(i, v)| 10f64.powi(i as i32) * (v - 0.3).powi(2))
                .sum::<f64>()
        };
        let (fbest, xbest) = run(f, 3, 120, 7);
        assert!(fbest < 1e-8, "f = {fbest:e} at {xbest:?}");
        for v in &xbest {
            assert!((v - 0.3).abs() < 1e-3, "{xbest:?}");
        }
    }

    #[test]
    fn a_minimum_on_the_boundary_is_reached_through_the_repair() {
        // The unconstrained minimum lies at x = 1.5: the best point in the cube is x = 1.
        let (fbest, xbest) = run(|x| (x[0] - 1.5).powi(2) + (x[1] - 0.5).powi(2), 2, 60, 3);
        assert!(
            (xbest[0] - 1.0).abs() < 1e-6 && (xbest[1] - 0.5).abs() < 1e-3,
            "{xbest:?}"
        );
        assert!((fbest - 0.25).abs() < 1e-3, "{fbest}");
    }

    #[test]
    fn the_same_seed_gives_the_same_search_and_another_seed_another() {
        let f = |x: &[f64]| x.iter().map(|v| (v - 0.4).powi(2)).sum::<f64>();
        assert_eq!(run(f, 2, 10, 11), run(f, 2, 10, 11));
        assert_ne!(run(f, 2, 10, 11).1, run(f, 2, 10, 12).1);
    }

    #[test]
    fn the_normal_draws_have_the_moments_of_a_standard_normal() {
        let mut r = SplitMix64::new(5);
        let v: Vec<f64> = (0..200_000).map(|_| r.normal()).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64;
        assert!(
            mean.abs() < 0.01 && (var - 1.0).abs() < 0.01,
            "{mean} {var}"
        );
    }
}
