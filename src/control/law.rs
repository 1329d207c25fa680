//! The control law file (`control-law.toml`) that `vibromap lookup` writes and the feed-forward
//! controller loads: for each transport direction and target velocity, the table of
//! (feed mass, ω_ss) with uncertainties and both fits of it (least-squares line, PCHIP).

use super::pchip::{Pchip, PchipError};
use super::regression::LinearFit;
use crate::model::params::format_toml_error;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Why a control law cannot be loaded or evaluated.
#[derive(Debug, thiserror::Error)]
pub enum LawError {
    #[error("`format`: this vibromap reads control-law format {LAW_FORMAT}, got {0}")]
    Format(u32),
    #[error("`curves`: the law has no curves")]
    NoCurves,
    #[error("`{key}.velocity`: must be non-zero with the sign of direction `{direction}`, got {velocity}")]
    Velocity {
        key: String,
        direction: &'static str,
        velocity: f64,
    },
    #[error("`{0}`: feed_mass, omega and omega_uncertainty must have the same length")]
    Lengths(String),
    #[error("`{key}`: {err}")]
    Curve { key: String, err: PchipError },
    /// The TOML did not parse (the parser's message, with line and column).
    #[error("{0}")]
    Toml(String),
    #[error("cannot read control law {}: {err}", path.display())]
    Read { path: PathBuf, err: std::io::Error },
    /// A law file that does not load, and why.
    #[error("{}: {err}", path.display())]
    File { path: PathBuf, err: Box<LawError> },
    #[error("the control law has no curve for direction `{0}`")]
    NoDirection(&'static str),
    #[error("the control law covers speeds {available} m/s for direction `{direction}`; {speed} m/s is outside them (run `vibromap lookup` with that target)")]
    OutsideSpeeds {
        available: String,
        direction: &'static str,
        speed: f64,
    },
}

/// Transport direction; + velocity is to the right.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Hash, PartialOrd, Ord)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    Right,
    Left,
}

impl Direction {
    pub fn sign(self) -> f64 {
        match self {
            Direction::Right => 1.0,
            Direction::Left => -1.0,
        }
    }

    pub fn of_velocity(v: f64) -> Direction {
        if v < 0.0 {
            Direction::Left
        } else {
            Direction::Right
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Direction::Right => "right",
            Direction::Left => "left",
        }
    }
}

/// Which fit of the table the controller evaluates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum FitMethod {
    /// Shape-preserving piecewise cubic Hermite through the table (the paper's choice).
    #[default]
    Pchip,
    /// The least-squares line.
    Linear,
}

/// ω_ss(feed mass) for one direction and one target velocity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LawCurve {
    pub direction: Direction,
    /// Signed target velocity (m/s).
    pub velocity: f64,
    /// Feed masses of the table, strictly increasing (kg).
    pub feed_mass: Vec<f64>,
    /// ω_ss giving `velocity` at each mass (rad/s).
    pub omega: Vec<f64>,
    /// One-standard-error uncertainty of each ω (rad/s).
    pub omega_uncertainty: Vec<f64>,
    /// Least-squares line ω = intercept + slope·mass.
    pub linear: LinearFit,
}

/// The whole file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlLawFile {
    /// Format version of this file.
    pub format: u32,
    /// What the table was made from (study name, input path).
    pub source: String,
    /// Eccentricity of the map (m).
    pub eccentricity: f64,
    /// Contact law and step of the map, so a scenario can warn when it runs another.
    pub contact: String,
    pub dt: f64,
    /// How masses outside the table are treated by the controller.
    pub outside_table: String,
    pub curves: Vec<LawCurve>,
}

pub const LAW_FORMAT: u32 = 1;

/// A loaded, checked law ready to evaluate.
#[derive(Debug, Clone)]
pub struct ControlLaw {
    pub file: ControlLawFile,
    pchips: Vec<Pchip>,
}

impl ControlLaw {
    pub fn new(file: ControlLawFile) -> Result<ControlLaw, LawError> {
        if file.format != LAW_FORMAT {
            return Err(LawError::Format(file.format));
        }
        if file.curves.is_empty() {
            return Err(LawError::NoCurves);
        }
        let mut pchips = Vec::new();
        for (i, c) in file.curves.iter().enumerate() {
            let key = format!("curves[{i}]");
            if !(c.velocity.is_finite() && c.velocity != 0.0)
                || Direction::of_velocity(c.velocity) != c.direction
            {
                return Err(LawError::Velocity {
                    key,
                    direction: c.direction.name(),
                    velocity: c.velocity,
                });
            }
            if c.omega.len() != c.feed_mass.len() || c.omega_uncertainty.len() != c.feed_mass.len()
            {
                return Err(LawError::Lengths(key));
            }
            pchips.push(
                Pchip::new(&c.feed_mass, &c.omega).map_err(|err| LawError::Curve { key, err })?,
            );
        }
        Ok(ControlLaw { file, pchips })
    }

    pub fn from_toml_str(text: &str) -> Result<ControlLaw, LawError> {
        let file: ControlLawFile =
            toml::from_str(text).map_err(|e| LawError::Toml(format_toml_error(&e)))?;
        ControlLaw::new(file)
    }

    pub fn from_file(path: &Path) -> Result<ControlLaw, LawError> {
        let text = std::fs::read_to_string(path).map_err(|err| LawError::Read {
            path: path.to_path_buf(),
            err,
        })?;
        ControlLaw::from_toml_str(&text).map_err(|err| LawError::File {
            path: path.to_path_buf(),
            err: Box::new(err),
        })
    }

    pub fn to_toml_string(&self) -> String {
        toml::to_string(&self.file).expect("a control law always serialises")
    }

    /// Target speeds (|velocity|) the law has for `dir`, ascending.
    pub fn speeds(&self, dir: Direction) -> Vec<f64> {
        let mut v: Vec<f64> = self
            .file
            .curves
            .iter()
            .filter(|c| c.direction == dir)
            .map(|c| c.velocity.abs())
            .collect();
        v.sort_by(f64::total_cmp);
        v
    }

    /// Check that `omega` can be evaluated for this setpoint (used when a scenario is loaded).
    pub fn check_setpoint(&self, dir: Direction, speed: f64) -> Result<(), LawError> {
        self.omega(
            dir,
            speed,
            self.file.curves[0].feed_mass[0],
            FitMethod::Pchip,
        )
        .map(|_| ())
    }

    fn curve_value(&self, i: usize, mass: f64, method: FitMethod) -> f64 {
        let c = &self.file.curves[i];
        // The table bounds the law: a cubic continued past its last knot can run anywhere, so a
        // mass outside the table is held at the nearest table mass.
        let m = mass.clamp(c.feed_mass[0], *c.feed_mass.last().unwrap());
        match method {
            FitMethod::Pchip => self.pchips[i].eval(m),
            FitMethod::Linear => c.linear.eval(m),
        }
    }

    /// ω_ss for direction `dir`, speed `speed` (> 0, m/s) and feed mass `mass`. A speed between two
    /// of the law's targets interpolates linearly between their curves; outside them is an error.
    pub fn omega(
        &self,
        dir: Direction,
        speed: f64,
        mass: f64,
        method: FitMethod,
    ) -> Result<f64, LawError> {
        let mut idx: Vec<usize> = (0..self.file.curves.len())
            .filter(|&i| self.file.curves[i].direction == dir)
            .collect();
        idx.sort_by(|&a, &b| {
            self.file.curves[a]
                .velocity
                .abs()
                .total_cmp(&self.file.curves[b].velocity.abs())
        });
        let speeds: Vec<f64> = idx
            .iter()
            .map(|&i| self.file.curves[i].velocity.abs())
            .collect();
        let available = || {
            speeds
                .iter()
                .map(|s| format!("{s}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        if idx.is_empty() {
            return Err(LawError::NoDirection(dir.name()));
        }
        let tol = 1e-9;
        if let Some(k) = speeds
            .iter()
            .position(|s| (s - speed).abs() <= tol * s.max(1.0))
        {
            return Ok(self.curve_value(idx[k], mass, method));
        }
        for k in 0..speeds.len().saturating_sub(1) {
            if speed > speeds[k] && speed < speeds[k + 1] {
                let w = (speed - speeds[k]) / (speeds[k + 1] - speeds[k]);
                let a = self.curve_value(idx[k], mass, method);
                let b = self.curve_value(idx[k + 1], mass, method);
                return Ok(a + w * (b - a));
            }
        }
        Err(LawError::OutsideSpeeds {
            available: available(),
            direction: dir.name(),
            speed,
        })
    }
}
