//! The induction motor driving the vibrator: Kloss's static torque characteristic (11), with the
//! break-over frequency tied to the synchronous one by the break-over slip (MODEL.md §4).

use super::lane::Lane;
use super::params::Params;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorConsts<L = f64> {
    pub breakover_torque: L,
    pub breakover_slip: L,
}

impl MotorConsts {
    pub fn new(p: &Params) -> Self {
        Self {
            breakover_torque: p.motor.breakover_torque,
            breakover_slip: p.motor.breakover_slip,
        }
    }
}

impl<L: Lane> MotorConsts<L> {
    /// Lane `i` becomes `m`.
    pub fn set_lane(&mut self, i: usize, m: &MotorConsts) {
        self.breakover_torque.set_lane(i, m.breakover_torque);
        self.breakover_slip.set_lane(i, m.breakover_slip);
    }

    /// Every lane `m`.
    pub fn splat(m: &MotorConsts) -> Self {
        Self {
            breakover_torque: L::splat(m.breakover_torque),
            breakover_slip: L::splat(m.breakover_slip),
        }
    }

    /// M_el = 2 M_max (ω_ss − φ̇)(ω_ss − ω_max) / ((ω_ss − ω_max)² + (ω_ss − φ̇)²), with
    /// ω_max = (1 − s_b) ω_ss (0 where the denominator is 0).
    #[inline]
    pub fn torque(&self, omega_ss: L, phidot: L) -> L {
        let slip = omega_ss - phidot;
        let breakover = self.breakover_slip * omega_ss;
        let denom = breakover * breakover + slip * slip;
        let zero = L::splat(0.0);
        L::select(
            denom.leq(zero),
            zero,
            L::splat(2.0) * self.breakover_torque * slip * breakover / denom,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kloss_torque_peaks_at_breakover_and_vanishes_at_synchronism() {
        let m = MotorConsts::new(&Params::default());
        let w = 150.0;
        assert_eq!(m.torque(w, w), 0.0);
        let wb = (1.0 - m.breakover_slip) * w;
        assert!((m.torque(w, wb) - m.breakover_torque).abs() < 1e-12);
        assert!(m.torque(w, wb + 0.5) < m.breakover_torque);
        assert!(m.torque(w, wb - 0.5) < m.breakover_torque);
        assert!(m.torque(w, w + 1.0) < 0.0, "generator above synchronism");
    }
}
