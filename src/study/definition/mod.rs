//! The study's definition, the bottom floor of `study/`: study files, parsed and validated
//! (TOML), their defaults resolved, and the grid of instances every backend runs; the axes
//! (`axes`), the design space (`design_space`) and which instances a shard owns (`shard`).

pub mod axes;
pub mod design_space;
pub mod shard;

use crate::engine::averaging::{Averaging, Window, DEFAULT_CELL_TURNS, DEFAULT_T_AVERAGE_MIN};
use crate::engine::cpu::{
    default_dt, replica_phase, run_instance_from, RunSpec, Timing, DEFAULT_SETTLE_WINDOW,
    DEFAULT_T_AVERAGE, DEFAULT_T_SETTLE,
};
use crate::engine::gpu::{GpuInstance, Precision};
use crate::engine::protocol::TimingError;
use crate::engine::Stats;
use crate::linear::sampler::{Ensemble, Perturbation, PerturbationBounds, Sampler};
use crate::linear::warm_start::Start;
use crate::model::params::{format_toml_error, ParamsError};
use crate::model::{ContactLaw, DriveKind, Params, Scheme};
pub use axes::{Axes, Axis};
pub use design_space::{DesignSpace, Sampling};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Why a study file (or a study read back from a manifest or journal) is refused. Every message
/// names the key to fix, as docs/BAD-INPUT.md quotes it.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error("cannot read study file {}: {err}", path.display())]
    Read { path: PathBuf, err: std::io::Error },
    /// Any other refusal of a file, prefixed with the file so that the user knows which one.
    #[error("{}: {err}", path.display())]
    File { path: PathBuf, err: Box<StudyError> },
    /// Not TOML, a value of the wrong type or an unknown key, in `format_toml_error`'s words
    /// (which hold the line and the suggestion; the `toml` error itself is not kept).
    #[error("{0}")]
    Toml(String),
    #[error(transparent)]
    Params(#[from] ParamsError),
    #[error(transparent)]
    Timing(#[from] TimingError),
    /// A time setting that fails for one design point only (a design axis stiffens the springs).
    #[error("{err} (at design point {point}: {values})")]
    TimingAt {
        err: TimingError,
        point: usize,
        values: String,
    },
    /// A value refused by the study's own checks: `key` is the dotted key (`axes.omega`).
    #[error("`{key}`: {message}")]
    Key { key: String, message: String },
    /// `key` is already as shown (the grid's largest factor: `axes.omega`, `replicas` or the
    /// design axes as a whole); `sizes` is "omega n × feed_mass n × …".
    #[error("{key}: the study has {total} instances ({sizes}), beyond the limit of {MAX_INSTANCES} instances per study; use fewer values, or split it into several studies")]
    TooLarge {
        key: String,
        total: u128,
        sizes: String,
    },
}

impl StudyError {
    pub(crate) fn at(key: impl Into<String>, message: impl Into<String>) -> StudyError {
        StudyError::Key {
            key: key.into(),
            message: message.into(),
        }
    }
}

/// Which engine runs a study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// A hardware GPU if there is one, else all CPU cores.
    #[default]
    Auto,
    Gpu,
    Cpu,
}

/// The most instances one study may hold (the grid times the replicas). Every instance costs a
/// row in memory and in results.csv (about 0.5 kB) and a run of the protocol; beyond this the
/// study should be split into several studies.
pub const MAX_INSTANCES: u64 = 10_000_000;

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
    /// Runs per operating point of an initial-condition ensemble (replaces `replicas`; naming
    /// it, `sampler`, `sampler_seed` or `[perturbation]` makes the study an ensemble, whose
    /// runs are grouped into attractors: attractors.csv).
    pub runs: Option<u32>,
    /// How the runs start: `phase` (default), `perturbed`, `rest` (`linear::sampler`).
    pub sampler: Option<Sampler>,
    /// The seed of the `perturbed` sampler's draws (default 1).
    pub sampler_seed: Option<u64>,
    /// The `perturbed` sampler's bounds.
    pub perturbation: Option<PerturbationBounds>,
    pub dt: Option<f64>,
    pub t_settle: Option<f64>,
    pub t_average: Option<f64>,
    /// Time-stepping scheme: `implicit` (default) or `explicit`.
    pub scheme: Option<Scheme>,
    /// Initial state: `warm` (default) or `rest`.
    pub start: Option<Start>,
    /// Steady-state detection window (s); 0 settles for exactly `t_settle`.
    pub settle_window: Option<f64>,
    /// The precision target of `velocity_mean` (m/s, its calibrated standard error): the
    /// averaging window ends once it is met, between `t_average_min` and `t_average`
    /// (`engine::averaging`). Absent or 0: the fixed window.
    pub average_tolerance: Option<f64>,
    /// The same target relative to |velocity_mean| (the larger of the two applies).
    pub average_rel_tolerance: Option<f64>,
    /// The shortest averaging window under a target (s).
    pub t_average_min: Option<f64>,
    /// The averaging window's weight: `flat` (default) or `taper`.
    pub window: Option<Window>,
    /// Rotor turns per cell of the averaging window.
    pub average_cell_turns: Option<u32>,
    /// Shorthand for `params.feed.contact`.
    pub contact: Option<ContactLaw>,
    /// Shorthand for `params.motor.drive`.
    pub drive: Option<DriveKind>,
    pub backend: Option<Backend>,
    pub precision: Option<Precision>,
    /// The CPU's precision: `f64` (default, the reference) or `f32` (the f32 lane groups, an
    /// opt-in for maps: docs/VALIDATION.md "CPU f32 lanes"; implicit scheme only).
    pub cpu_precision: Option<Precision>,
    /// How the design axes become design points: `grid` (default), `sobol`, `latin-hypercube`.
    pub sampling: Option<design_space::Sampling>,
    /// The number of sampled design points (`sobol`, `latin-hypercube`).
    pub samples: Option<u32>,
    /// The seed of the sample (default 1).
    pub seed: Option<u64>,
    /// |v| (m/s) from which a point belongs to an operating band in designs.csv (default 0.1).
    pub band_threshold: Option<f64>,
    /// The direction certainty from which an ensemble's point counts as certain in the robust
    /// metrics of designs.csv (default 0.99).
    pub certainty_level: Option<f64>,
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
    /// Runs per operating point (the ensemble's K, or the replicas).
    pub replicas: u32,
    /// The initial-condition ensemble, when the study declares one (absent from JSON
    /// otherwise, so that records written before it existed read back as what they were).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ensemble: Option<Ensemble>,
    pub timing: Timing,
    pub backend: Backend,
    /// The GPU kernel's precision.
    pub precision: Precision,
    /// The CPU engine's precision (absent from JSON when f64, so that records written before
    /// it existed read back as what they were).
    #[serde(default = "cpu_f64", skip_serializing_if = "is_f64")]
    pub cpu_precision: Precision,
    /// The design axes and their points; empty (and absent from JSON) for an operating-space
    /// study, whose one design is `params`.
    #[serde(default, skip_serializing_if = "DesignSpace::is_empty")]
    pub design: DesignSpace,
    /// The band threshold of designs.csv when the study file sets one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub band_threshold: Option<f64>,
    /// The certainty level of the robust metrics when the study file sets one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub certainty_level: Option<f64>,
}

fn cpu_f64() -> Precision {
    Precision::F64
}

fn is_f64(p: &Precision) -> bool {
    *p == Precision::F64
}

/// The runs per point and the ensemble of a study file: `runs` (or `replicas`, never both),
/// and the sampler with its seed and bounds, each checked against the others.
fn resolve_ensemble(f: &StudyFile) -> Result<(u32, Option<Ensemble>), StudyError> {
    if f.runs.is_some() && f.replicas.is_some() {
        return Err(StudyError::at(
            "runs",
            "`runs` (an ensemble) and `replicas` are the same count; give one of them",
        ));
    }
    let declared = f.runs.is_some()
        || f.sampler.is_some()
        || f.sampler_seed.is_some()
        || f.perturbation.is_some();
    let (key, count) = match f.runs {
        Some(k) => ("runs", k),
        None => ("replicas", f.replicas.unwrap_or(1)),
    };
    if count == 0 {
        return Err(StudyError::at(key, "must be at least 1"));
    }
    if !declared {
        return Ok((count, None));
    }
    let sampler = f.sampler.unwrap_or_default();
    if sampler == Sampler::Rest && f.start == Some(Start::Warm) {
        return Err(StudyError::at(
            "start",
            "sampler = \"rest\" starts every run cold; drop `start` (or use sampler = \"phase\" with start = \"warm\")",
        ));
    }
    let perturbation = match (sampler, f.perturbation) {
        (Sampler::Perturbed, bounds) => {
            let bounds = bounds.unwrap_or_default();
            bounds
                .validate()
                .map_err(|(k, msg)| StudyError::at(format!("perturbation.{k}"), msg))?;
            Some(bounds)
        }
        (_, Some(_)) => {
            return Err(StudyError::at(
                "perturbation",
                format!(
                    "bounds the `perturbed` sampler only; set sampler = \"perturbed\" or drop [perturbation] (the sampler is \"{}\")",
                    sampler.name()
                ),
            ))
        }
        (_, None) => None,
    };
    Ok((
        count,
        Some(Ensemble {
            sampler,
            seed: f.sampler_seed.unwrap_or(1),
            perturbation,
        }),
    ))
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
    /// Which of the study's design points (0 without design axes).
    #[serde(default)]
    pub design: usize,
}

/// A row of results.csv is an instance and its statistics. Defined here rather than in
/// `output::results` so that `output` (the layer below) does not depend on `study`.
impl crate::output::results::ResultRow {
    pub fn new(i: &Instance, s: &Stats) -> Self {
        Self {
            index: i.index,
            omega_ss: i.omega_ss,
            feed_mass: i.feed_mass,
            eccentricity: i.eccentricity,
            replica: i.replica,
            phi0: i.phi0,
            status: crate::engine::Status::of(s),
            velocity_mean: s.velocity_mean,
            velocity_stderr: s.velocity_stderr,
            velocity_first_half: s.velocity_first_half,
            velocity_second_half: s.velocity_second_half,
            phidot_mean: s.phidot_mean,
            amp_x: s.amp_x,
            amp_y: s.amp_y,
            vibration_angle_deg: s.vibration_angle_deg,
            elim1_amp: s.elim1_amp,
            elim2_amp: s.elim2_amp,
            throw_coefficient: s.throw_coefficient,
            foundation_force_peak: s.foundation_force_peak,
            settled: s.settled,
            settle_time: s.settle_time,
            average_time: s.average_time,
            average_target_met: s.target_met,
            design: Vec::new(),
        }
    }
}

impl Study {
    pub fn from_toml_str(text: &str, name_hint: &str) -> Result<Study, StudyError> {
        let file: StudyFile =
            toml::from_str(text).map_err(|e| StudyError::Toml(format_toml_error(&e)))?;
        Study::resolve(file, name_hint)
    }

    pub fn from_file(path: &Path) -> Result<Study, StudyError> {
        let text = std::fs::read_to_string(path).map_err(|err| StudyError::Read {
            path: path.to_path_buf(),
            err,
        })?;
        let hint = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "study".into());
        Study::from_toml_str(&text, &hint).map_err(|err| StudyError::File {
            path: path.to_path_buf(),
            err: Box::new(err),
        })
    }

    pub fn resolve(f: StudyFile, name_hint: &str) -> Result<Study, StudyError> {
        let name = f.name.clone().unwrap_or_else(|| name_hint.to_string());
        check_plain_name(&name)?;
        check_size(&f)?;
        let (replicas, ensemble) = resolve_ensemble(&f)?;
        let params = f.params.resolve_file_table(f.contact, f.drive)?;
        let axis = |a: &Option<Axis>,
                    key: &str,
                    default: f64,
                    allowed: &str,
                    ok: fn(f64) -> bool|
         -> Result<Vec<f64>, StudyError> {
            match a {
                Some(a) => {
                    a.validate(key, allowed, ok, true)?;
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
        let scheme = f.scheme.unwrap_or(Scheme::Implicit);
        if scheme == Scheme::Rk4 {
            return Err(StudyError::at("scheme", "studies run `implicit` (the default) or `explicit`; `rk4` is for `simulate` and `converge` only"));
        }
        let timing = Timing {
            dt: f.dt.unwrap_or(default_dt(params.feed.contact, scheme)),
            scheme,
            start: match ensemble.map(|e| e.sampler) {
                Some(Sampler::Rest) => Start::Rest,
                _ => f.start.unwrap_or(Start::Warm),
            },
            settle_window: f.settle_window.unwrap_or(DEFAULT_SETTLE_WINDOW),
            t_settle: f.t_settle.unwrap_or(DEFAULT_T_SETTLE),
            t_average: f.t_average.unwrap_or(DEFAULT_T_AVERAGE),
            averaging: Averaging {
                window: f.window.unwrap_or_default(),
                tolerance: f.average_tolerance.unwrap_or(0.0),
                rel_tolerance: f.average_rel_tolerance.unwrap_or(0.0),
                t_min: f.t_average_min.unwrap_or(DEFAULT_T_AVERAGE_MIN),
                cell_turns: f.average_cell_turns.unwrap_or(DEFAULT_CELL_TURNS),
            },
        };
        let backend = f.backend.unwrap_or_default();
        let design = DesignSpace::resolve(
            f.axes.design.clone(),
            f.sampling.unwrap_or_default(),
            f.samples,
            f.seed,
            &params,
            backend == Backend::Cpu,
        )?;
        // The stiffest instance (lightest feed) sets the stability limit, in every design.
        let lightest_mass = feed_mass
            .iter()
            .cloned()
            .filter(|m| *m > 0.0)
            .fold(f64::INFINITY, f64::min);
        for d in 0..design.len() {
            let mut lightest = design.apply(&params, d);
            lightest.feed.mass = if lightest_mass.is_finite() {
                lightest_mass
            } else {
                0.0
            };
            timing.validate(&lightest).map_err(|err| {
                if design.is_empty() {
                    StudyError::Timing(err)
                } else {
                    StudyError::TimingAt {
                        err,
                        point: d,
                        values: design.describe(d),
                    }
                }
            })?;
        }
        if let Some(t) = f.band_threshold {
            if !(t.is_finite() && t > 0.0) {
                return Err(StudyError::at(
                    "band_threshold",
                    format!("the |v| that counts as an operating band must be a finite speed > 0 m/s, got {t}"),
                ));
            }
        }
        if let Some(c) = f.certainty_level {
            if !(c.is_finite() && c > 0.5 && c <= 1.0) {
                return Err(StudyError::at(
                    "certainty_level",
                    format!("the share of runs that makes a direction certain must be in (0.5, 1], got {c}"),
                ));
            }
            if ensemble.is_none() {
                return Err(StudyError::at(
                    "certainty_level",
                    "applies to an ensemble's robust metrics; add `runs` and `sampler`, or drop it",
                ));
            }
        }
        let precision = f.precision.unwrap_or(Precision::F32);
        let cpu_precision = f.cpu_precision.unwrap_or(Precision::F64);
        if cpu_precision == Precision::F32 && timing.scheme != Scheme::Implicit {
            return Err(StudyError::at(
                "cpu_precision",
                "the CPU's f32 lanes run the implicit scheme only; drop `scheme` (or set it to \"implicit\"), or use cpu_precision = \"f64\"",
            ));
        }
        Ok(Study {
            name,
            description: f.description.unwrap_or_default(),
            params,
            omega,
            feed_mass,
            eccentricity,
            replicas,
            ensemble,
            timing,
            backend,
            precision,
            cpu_precision,
            design,
            band_threshold: f.band_threshold,
            certainty_level: f.certainty_level,
        })
    }

    /// The checks of a study file on a study read back from JSON (`manifest.json`,
    /// `journal.json`), which serde alone does not make: the study file this study is, written
    /// out with every value explicit, resolved again. `Err` names the key as a study file's
    /// error does.
    pub fn validate(&self) -> Result<(), StudyError> {
        let list = |v: &[f64]| Some(Axis::List(v.to_vec()));
        let file = StudyFile {
            name: Some(self.name.clone()),
            description: Some(self.description.clone()),
            params: self.params.clone(),
            axes: Axes {
                omega: list(&self.omega),
                feed_mass: list(&self.feed_mass),
                eccentricity: list(&self.eccentricity),
                design: self
                    .design
                    .keys
                    .iter()
                    .cloned()
                    .zip(self.design.axes.iter().cloned())
                    .collect(),
            },
            replicas: Some(self.replicas).filter(|_| self.ensemble.is_none()),
            runs: self.ensemble.map(|_| self.replicas),
            sampler: self.ensemble.map(|e| e.sampler),
            sampler_seed: self.ensemble.map(|e| e.seed),
            perturbation: self.ensemble.and_then(|e| e.perturbation),
            dt: Some(self.timing.dt),
            t_settle: Some(self.timing.t_settle),
            t_average: Some(self.timing.t_average),
            scheme: Some(self.timing.scheme),
            start: Some(self.timing.start),
            settle_window: Some(self.timing.settle_window),
            average_tolerance: Some(self.timing.averaging.tolerance),
            average_rel_tolerance: Some(self.timing.averaging.rel_tolerance),
            t_average_min: Some(self.timing.averaging.t_min),
            window: Some(self.timing.averaging.window),
            average_cell_turns: Some(self.timing.averaging.cell_turns),
            contact: None,
            drive: None,
            backend: Some(self.backend),
            precision: Some(self.precision),
            cpu_precision: Some(self.cpu_precision),
            sampling: Some(self.design.sampling).filter(|_| !self.design.is_empty()),
            samples: self.design.samples,
            seed: self.design.seed,
            band_threshold: self.band_threshold,
            certainty_level: self.certainty_level,
        };
        let again = Study::resolve(file, &self.name)?;
        if again.design.points != self.design.points {
            return Err(StudyError::at(
                "axes",
                "the design points are not the ones the design axes give (edited by hand?)",
            ));
        }
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.design.len()
            * self.omega.len()
            * self.feed_mass.len()
            * self.eccentricity.len()
            * self.replicas as usize
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The grid, design point outermost, then eccentricity, feed mass, ω_ss, and replica
    /// innermost; `index` is the row number.
    pub fn instances(&self) -> Vec<Instance> {
        self.instances_iter().collect()
    }

    /// The grid in the same order, one instance at a time: nothing of the size of the grid is
    /// allocated (the dry run and the size checks use it).
    pub fn instances_iter(&self) -> impl ExactSizeIterator<Item = Instance> + '_ {
        (0..self.len()).map(move |i| self.instance(i))
    }

    /// Instance `index` of the grid (`index < len()`).
    pub fn instance(&self, index: usize) -> Instance {
        let r = self.replicas as usize;
        let (nw, nm) = (self.omega.len(), self.feed_mass.len());
        let replica = (index % r) as u32;
        let w = (index / r) % nw;
        let m = (index / r / nw) % nm;
        let e = (index / r / nw / nm) % self.eccentricity.len();
        let design = index / r / nw / nm / self.eccentricity.len();
        Instance {
            index,
            omega_ss: self.omega[w],
            feed_mass: self.feed_mass[m],
            eccentricity: self.eccentricity[e],
            replica,
            phi0: replica_phase(replica, self.replicas),
            design,
        }
    }

    /// The parameters of one instance.
    pub fn params_for(&self, inst: &Instance) -> Params {
        let mut p = self.design.apply(&self.params, inst.design);
        p.feed.mass = inst.feed_mass;
        p.vibrator.eccentricity = inst.eccentricity;
        p
    }

    /// One instance through the protocol on the CPU reference.
    pub fn run_on_cpu(&self, inst: &Instance) -> Stats {
        let job = self.cpu_job(inst);
        run_instance_from(
            &job.params,
            &job.spec,
            job.phi0,
            job.perturbation.as_ref(),
            None,
        )
    }

    /// The `perturbed` sampler's draws for an instance (None for the other samplers): a pure
    /// function of the seed, the point (its first run's grid index over K) and the run.
    pub fn perturbation_of(&self, inst: &Instance) -> Option<Perturbation> {
        let point = (inst.index / self.replicas.max(1) as usize) as u64;
        self.ensemble?.perturbation(point, inst.replica)
    }

    /// One instance as the CPU engine's batch takes it (`engine::cpu::run_batch`).
    pub fn cpu_job(&self, inst: &Instance) -> crate::engine::cpu::CpuJob {
        crate::engine::cpu::CpuJob {
            params: self.params_for(inst),
            spec: RunSpec::new(inst.omega_ss, self.timing),
            phi0: inst.phi0,
            perturbation: self.perturbation_of(inst),
        }
    }

    /// One instance as the GPU engine takes it.
    pub fn gpu_instance(&self, inst: &Instance) -> GpuInstance {
        GpuInstance {
            params: self.params_for(inst),
            omega_ss: inst.omega_ss,
            phi0: inst.phi0,
            perturbation: self.perturbation_of(inst),
        }
    }

    /// An instance's row of results.csv, its design values included.
    pub fn result_row(&self, inst: &Instance, s: &Stats) -> crate::output::results::ResultRow {
        let mut row = crate::output::results::ResultRow::new(inst, s);
        row.design = self.design.point(inst.design).to_vec();
        row
    }

    /// The names of the design columns of results.csv and points.csv.
    pub fn design_keys(&self) -> &[String] {
        &self.design.keys
    }

    /// Total number of time steps over the whole grid.
    pub fn total_steps(&self) -> u64 {
        self.len() as u64 * self.timing.total_steps()
    }
}

/// A study's name becomes part of file and folder names (`lookup-<name>`, Slurm job names), so it
/// must be a plain file name: no path separators, not `.` or `..`, no control characters.
pub fn check_plain_name(name: &str) -> Result<(), StudyError> {
    let bad = name.is_empty()
        || name == "."
        || name == ".."
        || name.len() > 200
        || name
            .chars()
            .any(|c| c == '/' || c == '\\' || c.is_control());
    if bad {
        return Err(StudyError::at(
            "name",
            format!("must be a plain file name (1 to 200 bytes in UTF-8, no `/` or `\\`, no control characters, not `.` or `..`), because outputs are named after it; got {name:?}"),
        ));
    }
    Ok(())
}

/// Refuse a grid beyond [`MAX_INSTANCES`] before any of it is built, naming the count.
fn check_size(f: &StudyFile) -> Result<(), StudyError> {
    let lens = [
        ("omega", f.axes.omega.as_ref().map_or(1, Axis::len)),
        ("feed_mass", f.axes.feed_mass.as_ref().map_or(1, Axis::len)),
        (
            "eccentricity",
            f.axes.eccentricity.as_ref().map_or(1, Axis::len),
        ),
        (
            if f.runs.is_some() { "runs" } else { "replicas" },
            f.runs.or(f.replicas).unwrap_or(1) as u64,
        ),
        (
            "design",
            DesignSpace::count(&f.axes.design, f.sampling.unwrap_or_default(), f.samples)
                .clamp(1, u64::MAX as u128) as u64,
        ),
    ];
    // An empty axis counts as one: it is refused later, and must not hide a huge axis beside
    // it from this check (the huge one is built before the empty one is seen).
    let total: u128 = lens.iter().map(|(_, n)| (*n).max(1) as u128).product();
    if total > MAX_INSTANCES as u128 {
        let (worst, _) = lens.iter().max_by_key(|(_, n)| *n).unwrap();
        let key = if *worst == "replicas" || *worst == "runs" {
            format!("`{worst}`")
        } else if *worst == "design" {
            "`axes` (the design axes)".to_string()
        } else {
            format!("`axes.{worst}`")
        };
        let parts: Vec<String> = lens.iter().map(|(k, n)| format!("{k} {n}")).collect();
        return Err(StudyError::TooLarge {
            key,
            total,
            sizes: parts.join(" × "),
        });
    }
    Ok(())
}

/// The study the README's main-job command runs when no file is given.
pub const EMBEDDED_QUICK_STUDY: &str = include_str!("../../../studies/quick.toml");
