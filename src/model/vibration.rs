//! The prescribed trough vibration of `motor.drive = "prescribed"` (issue 14): the trough moves
//! harmonically at ω_ss along the orbit of the `[vibration]` table, without rotation, and the
//! feed rides on it without acting back. This is the setting of the point-mass theory of
//! vibratory conveying (throw number Γ = A ω² sin β / g), so the layered feed can be held against
//! it independently of the machine's dynamics.
//!
//! The phase θ = ω_ss t + φ0 is kept in the body's φ coordinate (φ̇ = ω_ss); the trough's
//! displacement is the body's (x, y), α, f1 and f2 stay 0.

use super::params::Params;

/// The trough displacement as x = xs sin θ + xc cos θ, y = ys sin θ + yc cos θ.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vibration {
    /// [xs, xc, ys, yc] (m), `VibrationParams::coefficients`.
    pub coefficients: [f64; 4],
}

impl Vibration {
    pub fn new(p: &Params) -> Self {
        Self {
            coefficients: p.vibration.coefficients(),
        }
    }

    /// The trough's displacement (x, y) at phase θ.
    #[inline]
    pub fn displacement(&self, theta: f64) -> [f64; 2] {
        let (s, c) = theta.sin_cos();
        let [xs, xc, ys, yc] = self.coefficients;
        [xs * s + xc * c, ys * s + yc * c]
    }

    /// The trough's velocity (ẋ, ẏ) at phase θ and frequency ω (the initial state's).
    #[inline]
    pub fn velocity(&self, theta: f64, omega: f64) -> [f64; 2] {
        let (s, c) = theta.sin_cos();
        let [xs, xc, ys, yc] = self.coefficients;
        [omega * (xs * c - xc * s), omega * (ys * c - yc * s)]
    }
}
