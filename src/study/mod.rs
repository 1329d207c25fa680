//! Study files: parsing and validating a parameter study (TOML), resolving its defaults and
//! expanding it into the grid of instances every backend runs.

pub mod journal;
pub mod run;
pub mod shard;

use crate::engine::cpu::{
    default_dt, replica_phase, run_instance, RunSpec, Timing, DEFAULT_SETTLE_WINDOW,
    DEFAULT_T_AVERAGE, DEFAULT_T_SETTLE,
};
use crate::engine::gpu::{GpuInstance, Precision};
use crate::engine::Stats;
use crate::linear::warm_start::Start;
use crate::model::params::format_toml_error;
use crate::model::{ContactLaw, DriveKind, Params, Scheme};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Which engine runs a study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum, Default)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// A hardware GPU if there is one, else all CPU cores.
    #[default]
    Auto,
    Gpu,
    Cpu,
}

/// One axis of the grid: an explicit list, or `{ from, to, steps }` evenly spaced (ends included).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Axis {
    List(Vec<f64>),
    Range { from: f64, to: f64, steps: u32 },
}

impl Axis {
    pub fn values(&self) -> Vec<f64> {
        match self {
            Axis::List(v) => v.clone(),
            Axis::Range { from, to, steps } => match steps {
                0 => vec![],
                1 => vec![*from],
                n => (0..*n)
                    .map(|i| from + (to - from) * i as f64 / (*n - 1) as f64)
                    .collect(),
            },
        }
    }

    fn validate(&self, key: &str, allowed: &str, ok: fn(f64) -> bool) -> Result<(), String> {
        if let Axis::Range { from, to, steps } = self {
            if *steps == 0 {
                return Err(format!("`axes.{key}.steps`: must be at least 1"));
            }
            if !(from.is_finite() && to.is_finite()) {
                return Err(format!("`axes.{key}`: `from` and `to` must be finite"));
            }
        }
        let v = self.values();
        if v.is_empty() {
            return Err(format!("`axes.{key}`: the axis is empty; give at least one value or leave the axis out to use the default"));
        }
        if let Some(bad) = v.iter().find(|x| !x.is_finite() || !ok(**x)) {
            return Err(format!(
                "`axes.{key}`: every value must be {allowed}, got {bad}"
            ));
        }
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Axes {
    /// ω_ss (rad/s).
    pub omega: Option<Axis>,
    /// Feed mass (kg).
    pub feed_mass: Option<Axis>,
    /// Vibrator eccentricity (m).
    pub eccentricity: Option<Axis>,
}

/// A study file as written.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyFile {
    pub name: Option<String>,
    pub description: Option<String>,
    /// Parameter overrides (the same keys as `simulate --config`).
    #[serde(default)]
    pub params: Params,
    #[serde(default)]
    pub axes: Axes,
    pub replicas: Option<u32>,
    pub dt: Option<f64>,
    pub t_settle: Option<f64>,
    pub t_average: Option<f64>,
    /// Time-stepping scheme: `implicit` (default) or `explicit`.
    pub scheme: Option<Scheme>,
    /// Initial state: `warm` (default) or `rest`.
    pub start: Option<Start>,
    /// Steady-state detection window (s); 0 settles for exactly `t_settle`.
    pub settle_window: Option<f64>,
    /// Shorthand for `params.feed.contact`.
    pub contact: Option<ContactLaw>,
    /// Shorthand for `params.motor.drive`.
    pub drive: Option<DriveKind>,
    pub backend: Option<Backend>,
    pub precision: Option<Precision>,
}

/// A study with every default resolved and every value validated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Study {
    pub name: String,
    pub description: String,
    pub params: Params,
    pub omega: Vec<f64>,
    pub feed_mass: Vec<f64>,
    pub eccentricity: Vec<f64>,
    pub replicas: u32,
    pub timing: Timing,
    pub backend: Backend,
    pub precision: Precision,
}

/// Default ω_ss when a study leaves the axis out: the right-moving operating point of Table 1.
pub const DEFAULT_OMEGA: f64 = 133.2;

/// One instance of the grid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Instance {
    pub index: usize,
    pub omega_ss: f64,
    pub feed_mass: f64,
    pub eccentricity: f64,
    pub replica: u32,
    pub phi0: f64,
}

impl Study {
    pub fn from_toml_str(text: &str, name_hint: &str) -> Result<Study, String> {
        let file: StudyFile = toml::from_str(text).map_err(|e| {
            let s = format_toml_error(&e);
            if s.contains("untagged enum Axis") {
                s.replace(
                    "data did not match any variant of untagged enum Axis",
                    "an axis must be a list of numbers or { from = …, to = …, steps = … }",
                )
            } else {
                s
            }
        })?;
        Study::resolve(file, name_hint)
    }

    pub fn from_file(path: &Path) -> Result<Study, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read study file {}: {e}", path.display()))?;
        let hint = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "study".into());
        Study::from_toml_str(&text, &hint).map_err(|e| format!("{}: {e}", path.display()))
    }

    pub fn resolve(f: StudyFile, name_hint: &str) -> Result<Study, String> {
        let params = f.params.resolve_file_table(f.contact, f.drive)?;
        let axis = |a: &Option<Axis>,
                    key: &str,
                    default: f64,
                    allowed: &str,
                    ok: fn(f64) -> bool|
         -> Result<Vec<f64>, String> {
            match a {
                Some(a) => {
                    a.validate(key, allowed, ok)?;
                    Ok(a.values())
                }
                None => Ok(vec![default]),
            }
        };
        let omega = axis(
            &f.axes.omega,
            "omega",
            DEFAULT_OMEGA,
            "a frequency > 0 rad/s",
            |x| x > 0.0,
        )?;
        let feed_mass = axis(
            &f.axes.feed_mass,
            "feed_mass",
            params.feed.mass,
            "a mass >= 0 kg",
            |x| x >= 0.0,
        )?;
        let eccentricity = axis(
            &f.axes.eccentricity,
            "eccentricity",
            params.vibrator.eccentricity,
            "an eccentricity >= 0 m",
            |x| x >= 0.0,
        )?;
        let replicas = f.replicas.unwrap_or(1);
        if replicas == 0 {
            return Err("`replicas`: must be at least 1".into());
        }
        let scheme = f.scheme.unwrap_or(Scheme::Implicit);
        if scheme == Scheme::Rk4 {
            return Err("`scheme`: studies run `implicit` (the default) or `explicit`; `rk4` is for `simulate` and `converge` only".into());
        }
        let timing = Timing {
            dt: f.dt.unwrap_or(default_dt(params.feed.contact, scheme)),
            scheme,
            start: f.start.unwrap_or(Start::Warm),
            settle_window: f.settle_window.unwrap_or(DEFAULT_SETTLE_WINDOW),
            t_settle: f.t_settle.unwrap_or(DEFAULT_T_SETTLE),
            t_average: f.t_average.unwrap_or(DEFAULT_T_AVERAGE),
        };
        // The stiffest instance (lightest feed) sets the stability limit.
        let mut lightest = params.clone();
        lightest.feed.mass = feed_mass
            .iter()
            .cloned()
            .filter(|m| *m > 0.0)
            .fold(f64::INFINITY, f64::min);
        if !lightest.feed.mass.is_finite() {
            lightest.feed.mass = 0.0;
        }
        timing.validate(&lightest)?;
        let precision = f.precision.unwrap_or(Precision::F32);
        Ok(Study {
            name: f.name.unwrap_or_else(|| name_hint.to_string()),
            description: f.description.unwrap_or_default(),
            params,
            omega,
            feed_mass,
            eccentricity,
            replicas,
            timing,
            backend: f.backend.unwrap_or_default(),
            precision,
        })
    }

    pub fn len(&self) -> usize {
        self.omega.len() * self.feed_mass.len() * self.eccentricity.len() * self.replicas as usize
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The grid, eccentricity outermost and replica innermost; `index` is the row number.
    pub fn instances(&self) -> Vec<Instance> {
        let mut out = Vec::with_capacity(self.len());
        for &e in &self.eccentricity {
            for &m in &self.feed_mass {
                for &w in &self.omega {
                    for r in 0..self.replicas {
                        out.push(Instance {
                            index: out.len(),
                            omega_ss: w,
                            feed_mass: m,
                            eccentricity: e,
                            replica: r,
                            phi0: replica_phase(r, self.replicas),
                        });
                    }
                }
            }
        }
        out
    }

    /// The parameters of one instance.
    pub fn params_for(&self, inst: &Instance) -> Params {
        let mut p = self.params.clone();
        p.feed.mass = inst.feed_mass;
        p.vibrator.eccentricity = inst.eccentricity;
        p
    }

    /// One instance through the protocol on the CPU reference.
    pub fn run_on_cpu(&self, inst: &Instance) -> Stats {
        run_instance(
            &self.params_for(inst),
            &RunSpec::new(inst.omega_ss, self.timing),
            inst.phi0,
            None,
        )
    }

    /// One instance as the GPU engine takes it.
    pub fn gpu_instance(&self, inst: &Instance) -> GpuInstance {
        GpuInstance {
            params: self.params_for(inst),
            omega_ss: inst.omega_ss,
            phi0: inst.phi0,
        }
    }

    /// Total number of time steps over the whole grid.
    pub fn total_steps(&self) -> u64 {
        self.len() as u64 * self.timing.total_steps()
    }
}

/// The study the README's main-job command runs when no file is given.
pub const EMBEDDED_QUICK_STUDY: &str = include_str!("../../studies/quick.toml");
