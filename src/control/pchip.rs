//! Shape-preserving piecewise cubic Hermite interpolation (Fritsch–Carlson), the curve of MATLAB
//! `pchip` and SciPy `PchipInterpolator`: the same interior derivatives (weighted harmonic mean of
//! the neighbouring secants, zero at local extrema), the same three-point end-point formula with
//! its two corrections, and the same extrapolation (the end cubics continued).

use serde::{Deserialize, Serialize};

/// Why a PCHIP cannot be built through the given points.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PchipError {
    #[error("pchip: {x} abscissae but {y} values")]
    Lengths { x: usize, y: usize },
    #[error("pchip: needs at least 2 points, got {0}")]
    TooFew(usize),
    #[error("pchip: every point must be finite")]
    NotFinite,
    #[error("pchip: abscissae must be strictly increasing, got {0} then {1}")]
    NotIncreasing(f64, f64),
}

/// A PCHIP interpolant through (`x[i]`, `y[i]`) with strictly increasing x.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pchip {
    x: Vec<f64>,
    y: Vec<f64>,
    /// dy/dx at every knot.
    d: Vec<f64>,
}

impl Pchip {
    /// Build the interpolant. Needs at least two knots, finite values and strictly increasing x.
    pub fn new(x: &[f64], y: &[f64]) -> Result<Pchip, PchipError> {
        if x.len() != y.len() {
            return Err(PchipError::Lengths {
                x: x.len(),
                y: y.len(),
            });
        }
        if x.len() < 2 {
            return Err(PchipError::TooFew(x.len()));
        }
        if x.iter().chain(y).any(|v| !v.is_finite()) {
            return Err(PchipError::NotFinite);
        }
        if let Some(w) = x.windows(2).find(|w| w[1] <= w[0]) {
            return Err(PchipError::NotIncreasing(w[0], w[1]));
        }
        Ok(Pchip {
            x: x.to_vec(),
            y: y.to_vec(),
            d: derivatives(x, y),
        })
    }

    pub fn knots(&self) -> (&[f64], &[f64]) {
        (&self.x, &self.y)
    }

    pub fn derivatives(&self) -> &[f64] {
        &self.d
    }

    /// Value at `t`; outside the knots the first or last cubic is continued, as SciPy does.
    pub fn eval(&self, t: f64) -> f64 {
        let n = self.x.len();
        // Interval k holds [x[k], x[k+1]]; points outside use the end intervals.
        let k = match self.x.partition_point(|&xi| xi <= t) {
            0 => 0,
            p if p >= n => n - 2,
            p => p - 1,
        };
        hermite(
            self.x[k],
            self.x[k + 1],
            self.y[k],
            self.y[k + 1],
            self.d[k],
            self.d[k + 1],
            t,
        )
    }
}

fn hermite(x0: f64, x1: f64, y0: f64, y1: f64, d0: f64, d1: f64, t: f64) -> f64 {
    let h = x1 - x0;
    let s = (t - x0) / h;
    let s2 = s * s;
    let s3 = s2 * s;
    let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
    let h10 = s3 - 2.0 * s2 + s;
    let h01 = -2.0 * s3 + 3.0 * s2;
    let h11 = s3 - s2;
    h00 * y0 + h10 * h * d0 + h01 * y1 + h11 * h * d1
}

fn sign(v: f64) -> i32 {
    if v > 0.0 {
        1
    } else if v < 0.0 {
        -1
    } else {
        0
    }
}

/// Knot derivatives exactly as SciPy's `PchipInterpolator._find_derivatives`.
fn derivatives(x: &[f64], y: &[f64]) -> Vec<f64> {
    let n = x.len();
    let h: Vec<f64> = x.windows(2).map(|w| w[1] - w[0]).collect();
    let m: Vec<f64> = (0..n - 1).map(|k| (y[k + 1] - y[k]) / h[k]).collect();
    if n == 2 {
        return vec![m[0], m[0]];
    }
    let mut d = vec![0.0; n];
    for k in 1..n - 1 {
        let (ml, mr) = (m[k - 1], m[k]);
        if sign(ml) != sign(mr) || ml == 0.0 || mr == 0.0 {
            d[k] = 0.0; // a local extremum or a flat piece: no overshoot
        } else {
            let w1 = 2.0 * h[k] + h[k - 1];
            let w2 = h[k] + 2.0 * h[k - 1];
            d[k] = (w1 + w2) / (w1 / ml + w2 / mr);
        }
    }
    d[0] = end_derivative(h[0], h[1], m[0], m[1]);
    d[n - 1] = end_derivative(h[n - 2], h[n - 3], m[n - 2], m[n - 3]);
    d
}

/// One-sided three-point estimate at an end, set to zero if it points against the end secant and
/// limited to three times that secant when the data turn (keeps the end piece monotone).
fn end_derivative(h0: f64, h1: f64, m0: f64, m1: f64) -> f64 {
    let d = ((2.0 * h0 + h1) * m0 - h0 * m1) / (h0 + h1);
    if sign(d) != sign(m0) {
        0.0
    } else if sign(m0) != sign(m1) && d.abs() > 3.0 * m0.abs() {
        3.0 * m0
    } else {
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_points_give_the_straight_line() {
        let p = Pchip::new(&[1.0, 3.0], &[2.0, 6.0]).unwrap();
        assert_eq!(p.eval(2.0), 4.0);
        assert_eq!(p.eval(4.0), 8.0);
    }

    #[test]
    fn bad_knots_are_rejected() {
        assert!(Pchip::new(&[0.0, 0.0], &[1.0, 2.0]).is_err());
        assert!(Pchip::new(&[0.0], &[1.0]).is_err());
        assert!(Pchip::new(&[0.0, 1.0], &[1.0, f64::NAN]).is_err());
    }
}
