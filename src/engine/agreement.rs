//! The agreement of two runs of one instance (CPU and GPU, or two finished studies): `Tolerance`,
//! the allowed difference between their statistics justified in docs/VALIDATION.md, used by
//! `vibromap check` and `vibromap compare`.

use super::gpu::Precision;
use super::Stats;
use serde::Serialize;

/// How two runs of one instance disagree.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Mismatch {
    /// One run diverged and the other did not; `side` names the one that did.
    #[error("diverged on {side} only")]
    DivergedOnOne { side: &'static str },
    #[error("velocity differs by {difference:.2e} m/s > {allowed:.2e}")]
    Velocity { difference: f64, allowed: f64 },
    /// An amplitude (`amp_x`, `amp_y`, `elim2_amp`) differs by more than the relative tolerance.
    #[error("{name} differs by {:.1} %", 100.0 * .relative)]
    Amplitude { name: &'static str, relative: f64 },
}

/// Allowed difference between two backends' statistics of one instance. The trajectories of a
/// bouncing feed separate after a few thousand steps, so the two runs are two samples of the same
/// statistical steady state: their mean velocities differ by a few combined standard errors, plus
/// a floor for the bias of the reduced precision.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Tolerance {
    pub sigmas: f64,
    pub velocity_abs: f64,
    pub velocity_rel: f64,
    pub amplitude_rel: f64,
}

impl Tolerance {
    pub fn for_precision(p: Precision) -> Self {
        match p {
            Precision::F64 => Tolerance {
                sigmas: 4.0,
                velocity_abs: 2e-3,
                velocity_rel: 0.02,
                amplitude_rel: 0.10,
            },
            Precision::F32 => Tolerance {
                sigmas: 4.0,
                velocity_abs: 5e-3,
                velocity_rel: 0.03,
                amplitude_rel: 0.10,
            },
        }
    }

    pub fn velocity_allowed(&self, a: &Stats, b: &Stats) -> f64 {
        self.sigmas * (a.velocity_stderr.powi(2) + b.velocity_stderr.powi(2)).sqrt()
            + self.velocity_abs
            + self.velocity_rel * 0.5 * (a.velocity_mean.abs() + b.velocity_mean.abs())
    }

    /// The allowed velocity difference that neither run can widen by itself: the sigmas and the
    /// relative floor taken from the run with the smaller standard error and speed, so that an
    /// outlier (a replica edited to 5 m/s inflates its point's spread and speed) is measured
    /// against the other run's spread, not its own. `compare` uses it; `check` keeps the
    /// combined form (both of its runs are computed fresh).
    pub fn velocity_allowed_by_the_other(&self, a: &Stats, b: &Stats) -> f64 {
        self.sigmas * std::f64::consts::SQRT_2 * a.velocity_stderr.min(b.velocity_stderr)
            + self.velocity_abs
            + self.velocity_rel * a.velocity_mean.abs().min(b.velocity_mean.abs())
    }

    /// Whether two runs of one instance agree; the reason when they do not.
    pub fn compare(&self, cpu: &Stats, gpu: &Stats) -> Result<(), Mismatch> {
        self.compare_within(cpu, gpu, self.velocity_allowed(cpu, gpu))
    }

    /// [`Tolerance::compare`] with [`Tolerance::velocity_allowed_by_the_other`].
    pub fn compare_outlier_proof(&self, a: &Stats, b: &Stats) -> Result<(), Mismatch> {
        self.compare_within(a, b, self.velocity_allowed_by_the_other(a, b))
    }

    fn compare_within(&self, cpu: &Stats, gpu: &Stats, allowed: f64) -> Result<(), Mismatch> {
        if cpu.diverged != gpu.diverged {
            return Err(Mismatch::DivergedOnOne {
                side: if cpu.diverged { "the CPU" } else { "the GPU" },
            });
        }
        if cpu.diverged {
            return Ok(());
        }
        let dv = (cpu.velocity_mean - gpu.velocity_mean).abs();
        if !(dv <= allowed) {
            return Err(Mismatch::Velocity {
                difference: dv,
                allowed,
            });
        }
        for (name, a, b) in [
            ("amp_x", cpu.amp_x, gpu.amp_x),
            ("amp_y", cpu.amp_y, gpu.amp_y),
            ("elim2_amp", cpu.elim2_amp, gpu.elim2_amp),
        ] {
            let rel = (a - b).abs() / a.abs().max(b.abs()).max(1e-9);
            if !(rel <= self.amplitude_rel) {
                return Err(Mismatch::Amplitude {
                    name,
                    relative: rel,
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats(v: f64, se: f64, amp_y: f64) -> Stats {
        let mut s = Stats::diverged();
        s.diverged = false;
        s.velocity_mean = v;
        s.velocity_stderr = se;
        s.amp_x = 1e-3;
        s.amp_y = amp_y;
        s.elim2_amp = 1e-2;
        s
    }

    #[test]
    fn the_tolerance_separates_noise_from_a_model_difference() {
        let t = Tolerance::for_precision(Precision::F64);
        let cpu = stats(0.180, 2e-4, 1.2e-3);
        assert!(
            t.compare(&cpu, &stats(0.181, 2e-4, 1.2e-3)).is_ok(),
            "within 4σ and the floor"
        );
        // 0.180 vs 0.198 is the size of the gap between the two contact laws (docs/VALIDATION.md).
        let err = t.compare(&cpu, &stats(0.198, 2e-4, 1.2e-3)).unwrap_err();
        assert!(matches!(err, Mismatch::Velocity { .. }), "{err}");
        assert!(
            err.to_string()
                .starts_with("velocity differs by 1.80e-2 m/s > "),
            "{err}"
        );
        let err = t.compare(&cpu, &stats(0.180, 2e-4, 1.5e-3)).unwrap_err();
        assert_eq!(err.to_string(), "amp_y differs by 20.0 %");
        assert!(
            t.compare(&cpu, &stats(-0.180, 2e-4, 1.2e-3)).is_err(),
            "a flipped sign is caught"
        );
    }

    #[test]
    fn divergence_on_one_backend_only_fails_and_f32_allows_more() {
        let t = Tolerance::for_precision(Precision::F64);
        let cpu = stats(0.1, 1e-4, 1e-3);
        assert_eq!(
            t.compare(&cpu, &Stats::diverged()).unwrap_err().to_string(),
            "diverged on the GPU only"
        );
        assert!(t.compare(&Stats::diverged(), &Stats::diverged()).is_ok());
        let f32 = Tolerance::for_precision(Precision::F32);
        let gpu = stats(0.106, 1e-4, 1e-3);
        assert!(t.compare(&cpu, &gpu).is_err() && f32.compare(&cpu, &gpu).is_ok());
    }
}
