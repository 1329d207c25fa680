//! Steady-state response of the linearised body (no feed) to the rotating unbalance at constant
//! speed ω, solved in the frequency domain: (K − ω² M + iωC) X = F with q(t) = Re(X e^{iωt}).

use super::modes::{linear_matrices, Mat5, N};
use crate::model::Params;
use nalgebra::{Complex, SMatrix, SVector};

/// Complex amplitudes of (x, y, α, f1, f2).
pub type Phasor = SVector<Complex<f64>, N>;

/// The response at one speed.
#[derive(Debug, Clone, PartialEq)]
pub struct FrfPoint {
    /// Vibrator speed (rad/s).
    pub omega: f64,
    /// |X| of (x, y, α, f1, f2) in m and rad; NaN where the system is singular (an undamped
    /// resonance hit exactly).
    pub amp: [f64; N],
    /// Principal axis of the body's (x, y) orbit from the horizontal, degrees in [0, 180).
    pub vibration_angle_deg: f64,
    /// The complex amplitudes themselves, for callers that need phases or other directions.
    pub phasor: [Complex<f64>; N],
}

/// Complex unbalance force on (x, y, α, f1, f2). From MODEL.md §2 with φ = ωt:
/// F_x = −m_w e ω² cos ωt = Re(−m_w e ω² e^{iωt}), F_y = m_w e ω² sin ωt = Re(−i m_w e ω² e^{iωt}).
pub fn unbalance_force(p: &Params, omega: f64) -> Phasor {
    let c = p.vibrator.mass * p.vibrator.eccentricity * omega * omega;
    let mut f = Phasor::from_element(Complex::new(0.0, 0.0));
    f[0] = Complex::new(-c, 0.0);
    f[1] = Complex::new(0.0, -c);
    f
}

/// Solve for the complex amplitudes at one speed; `None` if the dynamic stiffness is singular.
pub fn response(m: &Mat5, k: &Mat5, c: &Mat5, force: &Phasor, omega: f64) -> Option<Phasor> {
    let w2 = omega * omega;
    let d = SMatrix::<Complex<f64>, N, N>::from_fn(|i, j| {
        Complex::new(k[(i, j)] - w2 * m[(i, j)], omega * c[(i, j)])
    });
    d.lu()
        .solve(force)
        .filter(|x| x.iter().all(|z| z.re.is_finite() && z.im.is_finite()))
}

/// Principal axis of the ellipse traced by (Re(X e^{iωt}), Re(Y e^{iωt})), in [0°, 180°): the
/// orbit's covariance is ½(|X|², Re(X Ȳ), |Y|²), the same definition the time-domain statistics use.
pub fn vibration_angle_deg(x: Complex<f64>, y: Complex<f64>) -> f64 {
    let sxy = (x * y.conj()).re;
    let angle = 0.5 * (2.0 * sxy).atan2(x.norm_sqr() - y.norm_sqr()).to_degrees();
    let angle = if angle < 0.0 { angle + 180.0 } else { angle };
    // atan2 can return exactly +180° after the shift of −0°; keep the half-open interval.
    if angle >= 180.0 {
        angle - 180.0
    } else {
        angle
    }
}

/// The response at each of `omegas` (rad/s).
pub fn frf(p: &Params, omegas: &[f64]) -> Vec<FrfPoint> {
    let (m, k, c) = linear_matrices(p);
    omegas
        .iter()
        .map(|&omega| {
            let f = unbalance_force(p, omega);
            match response(&m, &k, &c, &f, omega) {
                Some(x) => FrfPoint {
                    omega,
                    amp: std::array::from_fn(|i| x[i].norm()),
                    vibration_angle_deg: vibration_angle_deg(x[0], x[1]),
                    phasor: std::array::from_fn(|i| x[i]),
                },
                None => FrfPoint {
                    omega,
                    amp: [f64::NAN; N],
                    vibration_angle_deg: f64::NAN,
                    phasor: [Complex::new(f64::NAN, f64::NAN); N],
                },
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_straight_line_orbit_has_its_own_angle() {
        // x = cos, y = cos: motion along 45°; x = cos, y = −cos: along 135°.
        let one = Complex::new(1.0, 0.0);
        assert!((vibration_angle_deg(one, one) - 45.0).abs() < 1e-12);
        assert!((vibration_angle_deg(one, -one) - 135.0).abs() < 1e-12);
        assert!((vibration_angle_deg(Complex::new(0.0, 0.0), one) - 90.0).abs() < 1e-12);
        let a = vibration_angle_deg(one, Complex::new(-1e-300, 0.0));
        assert!((0.0..180.0).contains(&a), "{a}");
    }

    #[test]
    fn far_above_all_resonances_the_body_moves_against_the_unbalance() {
        // For ω ≫ every natural frequency the springs barely matter: each eliminator stays still
        // along its own slide but is carried across it, so along u1 (and, with m1 = m2, along u2)
        // the body moves mass A − m1 and orbits opposite the unbalance with radius m_w e / (A − m1).
        let p = Params::default();
        assert_eq!(p.eliminators.m1, p.eliminators.m2);
        let pt = &frf(&p, &[1e5])[0];
        let a = p.body.mass + p.vibrator.mass + p.eliminators.m2;
        let r = p.vibrator.mass * p.vibrator.eccentricity / a;
        assert!((pt.amp[0] - r).abs() < 1e-3 * r, "{} vs {r}", pt.amp[0]);
        assert!((pt.amp[1] - r).abs() < 1e-3 * r);
    }
}
