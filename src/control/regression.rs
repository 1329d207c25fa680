//! Ordinary least-squares straight line y = intercept + slope·x, the paper's "simple linear
//! regression" form of the control law.

use serde::{Deserialize, Serialize};

/// Why no line can be fitted through the given points.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RegressionError {
    #[error("regression: {x} abscissae but {y} values")]
    Lengths { x: usize, y: usize },
    #[error("regression: needs at least 2 points, got {0}")]
    TooFew(usize),
    #[error("regression: the abscissae must not all be equal")]
    EqualAbscissae,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LinearFit {
    pub slope: f64,
    pub intercept: f64,
    /// Coefficient of determination (1 for a perfect fit; 1 too when y is constant and fitted exactly).
    pub r_squared: f64,
    /// Root-mean-square residual (units of y).
    pub rms_residual: f64,
}

impl LinearFit {
    /// Fit through at least two points with distinct x.
    pub fn fit(x: &[f64], y: &[f64]) -> Result<LinearFit, RegressionError> {
        if x.len() != y.len() {
            return Err(RegressionError::Lengths {
                x: x.len(),
                y: y.len(),
            });
        }
        if x.len() < 2 {
            return Err(RegressionError::TooFew(x.len()));
        }
        let n = x.len() as f64;
        let mx = x.iter().sum::<f64>() / n;
        let my = y.iter().sum::<f64>() / n;
        let sxx: f64 = x.iter().map(|v| (v - mx).powi(2)).sum();
        let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
        let syy: f64 = y.iter().map(|v| (v - my).powi(2)).sum();
        if sxx <= 0.0 || !sxx.is_finite() {
            return Err(RegressionError::EqualAbscissae);
        }
        let slope = sxy / sxx;
        let intercept = my - slope * mx;
        let sse: f64 = x
            .iter()
            .zip(y)
            .map(|(a, b)| (b - intercept - slope * a).powi(2))
            .sum();
        let r_squared = if syy > 0.0 { 1.0 - sse / syy } else { 1.0 };
        Ok(LinearFit {
            slope,
            intercept,
            r_squared,
            rms_residual: (sse / n).sqrt(),
        })
    }

    pub fn eval(&self, x: f64) -> f64 {
        self.intercept + self.slope * x
    }
}
