//! The scenario file (`studies/scenarios/*.toml`): its format as written (`ScenarioFile`), and
//! the checked, defaults-resolved `Scenario` the run and the summary read, with the velocity
//! the summary compares against (`target_at`, `target_levels`).

use crate::control::controller::{ControllerConfig, ControllerError};
use crate::control::law::{ControlLaw, LawError};
use crate::control::schedule::{Schedule, ScheduleError};
use crate::engine::protocol::{check_stability, default_dt, TimingError, MAX_STEPS_PER_INSTANCE};
use crate::model::params::{format_toml_error, ParamsError};
use crate::model::{ContactLaw, DriveKind, Params, Scheme};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A scenario file as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    pub name: Option<String>,
    pub description: Option<String>,
    /// Recorded length of the run (s).
    pub duration: f64,
    /// Time run before t = 0 at the initial inputs, not recorded (s): the slow suspension modes
    /// need ≈ 15 s to settle, the same as a map point's t_settle.
    #[serde(default)]
    pub warmup: f64,
    /// Time step (s); default that of the contact law and scheme.
    pub dt: Option<f64>,
    /// Time-stepping scheme: `implicit` (default) or `explicit`.
    pub scheme: Option<Scheme>,
    /// Shorthand for `params.feed.contact`.
    pub contact: Option<ContactLaw>,
    /// Shorthand for `params.motor.drive`.
    pub drive: Option<DriveKind>,
    #[serde(default)]
    pub params: Params,
    /// Initial vibrator angle (rad).
    #[serde(default)]
    pub phi0: f64,
    /// Sampling interval of the time series (s).
    pub record_every: Option<f64>,
    /// Time constant of the first-order recursive filter that averages the feed velocity (s).
    pub velocity_filter_tau: Option<f64>,
    /// Length of the windows the summary averages over before and after each event (s).
    pub summary_window: Option<f64>,
    /// Zoomed windows [from, to] of the force plot (the paper's Fig. 14b, c).
    pub zoom: Option<Vec<[f64; 2]>>,
    /// Feed mass (kg), steps only; default constant `params.feed.mass`.
    pub feed_mass: Option<Schedule>,
    /// ω_ss command of an open-loop run (rad/s).
    pub omega: Option<Schedule>,
    /// A closed-loop run: the feed-forward controller sets ω_ss.
    pub controller: Option<ControllerConfig>,
    /// Velocity the open-loop operator intends (m/s), only for the summary's errors.
    pub target_velocity: Option<Schedule>,
}

/// What sets ω_ss.
// One value per scenario: the size difference of the variants costs nothing worth a Box.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum Input {
    OpenLoop(Schedule),
    Controlled {
        config: ControllerConfig,
        law: ControlLaw,
        law_path: PathBuf,
    },
}

/// A scenario with defaults resolved and everything checked.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub name: String,
    pub description: String,
    pub params: Params,
    pub duration: f64,
    pub warmup: f64,
    pub dt: f64,
    pub scheme: Scheme,
    pub phi0: f64,
    pub record_every: f64,
    pub velocity_filter_tau: f64,
    pub summary_window: f64,
    pub zoom: Vec<[f64; 2]>,
    pub feed_mass: Schedule,
    pub input: Input,
    pub target_velocity: Option<Schedule>,
}

/// Why a scenario file is refused; the message names the key and, where there is one, the fix.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The TOML did not parse (the parser's message, with line and column).
    #[error("{0}")]
    Toml(String),
    #[error("cannot read scenario file {}: {err}", path.display())]
    Read { path: PathBuf, err: std::io::Error },
    /// A scenario file that does not load, and why.
    #[error("{}: {err}", path.display())]
    File {
        path: PathBuf,
        err: Box<ScenarioError>,
    },
    #[error(transparent)]
    Params(#[from] ParamsError),
    #[error("`{key}`: must be > 0, got {value}")]
    NotPositive { key: &'static str, value: f64 },
    #[error("`warmup`: must be >= 0 s, got {0}")]
    Warmup(f64),
    #[error("`record_every`: must be at least one step (dt = {dt} s), got {record_every}")]
    RecordBelowStep { dt: f64, record_every: f64 },
    #[error("`dt`: {dt:e} s over warmup = {} s and duration = {} s makes {steps:.3e} steps, beyond the bound of {MAX_STEPS_PER_INSTANCE:e} steps per run; use a larger `dt` or a shorter `duration`/`warmup`", crate::model::shown(.warmup), crate::model::shown(.duration))]
    TooManySteps {
        dt: f64,
        warmup: f64,
        duration: f64,
        steps: f64,
    },
    #[error("`record_every`: {record_every} s over duration = {} s makes {records:.3e} records, beyond the limit of {MAX_RECORDS} records held for the series and plots; record less often or shorten `duration`", crate::model::shown(.duration))]
    TooManyRecords {
        record_every: f64,
        duration: f64,
        records: f64,
    },
    #[error(transparent)]
    Schedule(#[from] ScheduleError),
    #[error("`omega` and `controller`: give one of them — an open-loop ω_ss schedule or a controller — not both")]
    BothInputs,
    #[error("missing `omega` or `controller`: a scenario needs an ω_ss schedule or a controller")]
    NoInput,
    #[error(transparent)]
    Controller(#[from] ControllerError),
    #[error("`controller.law`: {0}")]
    Law(LawError),
    /// The step is beyond the stability limit of the lightest feed mass the schedule reaches.
    #[error("{err}; the lightest feed mass of the schedule, {mass} kg, sets the limit")]
    Stability { err: TimingError, mass: f64 },
    #[error("`zoom[{index}]`: must be [from, to] with from < to, got {zoom:?}")]
    Zoom { index: usize, zoom: [f64; 2] },
    /// A change that starts when the recorded run is over would never be applied.
    #[error("`{key}.at`: {at} s is not before the end of the run (duration = {duration} s), so the change would never happen; move it inside the run or lengthen `duration`")]
    AfterEnd { key: String, at: f64, duration: f64 },
    #[error("`--law`: the scenario runs the open-loop `omega` schedule and has no [controller], so a control law would not be used; drop --law, or give the scenario a [controller] table in place of `omega`")]
    LawWithoutController,
}

/// Refuse a change of `schedule` (key `key`) that starts at or after `duration`.
fn within_run(key: &str, schedule: &Schedule, duration: f64) -> Result<(), ScenarioError> {
    match schedule.changes.iter().position(|c| c.at >= duration) {
        Some(i) => Err(ScenarioError::AfterEnd {
            key: format!("{key}.changes[{i}]"),
            at: schedule.changes[i].at,
            duration,
        }),
        None => Ok(()),
    }
}

fn positive(key: &'static str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ScenarioError::NotPositive { key, value: v })
    }
}

/// The most records one scenario keeps (each a row of the time series, held until written).
pub const MAX_RECORDS: u64 = 10_000_000;

impl Scenario {
    /// Parse and check a scenario; `base` is the folder relative law paths start from and
    /// `law_override` replaces the controller's law file.
    pub fn from_toml_str(
        text: &str,
        name_hint: &str,
        base: &Path,
        law_override: Option<&Path>,
    ) -> Result<Scenario, ScenarioError> {
        let f: ScenarioFile =
            toml::from_str(text).map_err(|e| ScenarioError::Toml(format_toml_error(&e)))?;
        Scenario::resolve(f, name_hint, base, law_override)
    }

    pub fn from_file(path: &Path, law_override: Option<&Path>) -> Result<Scenario, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|err| ScenarioError::Read {
            path: path.to_path_buf(),
            err,
        })?;
        let hint = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "scenario".into());
        let base = path.parent().unwrap_or(Path::new("."));
        Scenario::from_toml_str(&text, &hint, base, law_override).map_err(|err| {
            ScenarioError::File {
                path: path.to_path_buf(),
                err: Box::new(err),
            }
        })
    }

    pub fn resolve(
        f: ScenarioFile,
        name_hint: &str,
        base: &Path,
        law_override: Option<&Path>,
    ) -> Result<Scenario, ScenarioError> {
        let params = f
            .params
            .resolve_file_table(f.contact, f.drive)
            .map_err(ScenarioError::Params)?;
        positive("duration", f.duration)?;
        if !(f.warmup.is_finite() && f.warmup >= 0.0) {
            return Err(ScenarioError::Warmup(f.warmup));
        }
        let scheme = f.scheme.unwrap_or(Scheme::Implicit);
        let dt = f.dt.unwrap_or(default_dt(params.feed.contact, scheme));
        positive("dt", dt)?;
        let record_every = f.record_every.unwrap_or(1e-3);
        positive("record_every", record_every)?;
        if record_every < dt {
            return Err(ScenarioError::RecordBelowStep { dt, record_every });
        }
        // Bounds before anything is counted into a u64 or allocated: the run's steps (as for a
        // study instance) and the records kept in memory for the series and plots.
        let steps = (f.duration + f.warmup) / dt;
        if steps > MAX_STEPS_PER_INSTANCE {
            return Err(ScenarioError::TooManySteps {
                dt,
                warmup: f.warmup,
                duration: f.duration,
                steps,
            });
        }
        let records = f.duration / record_every;
        if records > MAX_RECORDS as f64 {
            return Err(ScenarioError::TooManyRecords {
                record_every,
                duration: f.duration,
                records,
            });
        }
        let velocity_filter_tau = f.velocity_filter_tau.unwrap_or(0.5);
        positive("velocity_filter_tau", velocity_filter_tau)?;
        let summary_window = f.summary_window.unwrap_or(1.0);
        positive("summary_window", summary_window)?;
        let feed_mass = f
            .feed_mass
            .unwrap_or_else(|| Schedule::constant(params.feed.mass));
        feed_mass.validate("feed_mass", "a mass >= 0 kg", |m| m >= 0.0, true)?;
        within_run("feed_mass", &feed_mass, f.duration)?;
        if let Some(t) = &f.target_velocity {
            t.validate("target_velocity", "a finite velocity", |_| true, false)?;
            within_run("target_velocity", t, f.duration)?;
        }
        let input = match (f.omega, f.controller) {
            (Some(_), Some(_)) => return Err(ScenarioError::BothInputs),
            (None, None) => return Err(ScenarioError::NoInput),
            (Some(_), None) if law_override.is_some() => {
                return Err(ScenarioError::LawWithoutController)
            }
            (Some(s), None) => {
                s.validate("omega", "a frequency > 0 rad/s", |w| w > 0.0, false)?;
                within_run("omega", &s, f.duration)?;
                Input::OpenLoop(s)
            }
            (None, Some(mut config)) => {
                if let Some(p) = law_override {
                    config.law = p.to_path_buf();
                }
                config.validate()?;
                let law_path = if config.law.is_absolute() || law_override.is_some() {
                    config.law.clone()
                } else {
                    base.join(&config.law)
                };
                let law = ControlLaw::from_file(&law_path).map_err(ScenarioError::Law)?;
                Input::Controlled {
                    config,
                    law,
                    law_path,
                }
            }
        };
        // The lightest feed in the schedule has the stiffest contacts and sets the stability limit.
        let lightest = [feed_mass.min()]
            .into_iter()
            .chain(feed_mass.changes.iter().map(|c| c.to))
            .filter(|m| *m > 0.0)
            .fold(f64::INFINITY, f64::min);
        let mut p = params.clone();
        p.feed.mass = if lightest.is_finite() { lightest } else { 0.0 };
        check_stability(dt, scheme, &p).map_err(|err| ScenarioError::Stability {
            err,
            mass: p.feed.mass,
        })?;
        let zoom = f.zoom.unwrap_or_else(|| {
            let w = 0.2f64.min(f.duration / 4.0);
            vec![
                [0.3 * f.duration, 0.3 * f.duration + w],
                [0.8 * f.duration, 0.8 * f.duration + w],
            ]
        });
        for (i, z) in zoom.iter().enumerate() {
            if !(z[0].is_finite() && z[1].is_finite() && z[0] < z[1]) {
                return Err(ScenarioError::Zoom { index: i, zoom: *z });
            }
        }
        Ok(Scenario {
            name: f.name.unwrap_or_else(|| name_hint.to_string()),
            description: f.description.unwrap_or_default(),
            params,
            duration: f.duration,
            warmup: f.warmup,
            dt,
            scheme,
            phi0: f.phi0,
            record_every,
            velocity_filter_tau,
            summary_window,
            zoom,
            feed_mass,
            input,
            target_velocity: f.target_velocity,
        })
    }

    pub fn steps(&self) -> u64 {
        (self.duration / self.dt).round() as u64
    }

    pub fn warmup_steps(&self) -> u64 {
        (self.warmup / self.dt).round() as u64
    }

    /// The velocity the summary compares against at time t: the controller's signed setpoint, or
    /// the open-loop `target_velocity`.
    pub fn target_at(&self, t: f64) -> Option<f64> {
        match &self.input {
            Input::Controlled { config, .. } => {
                let (d, v) = config.setpoint(t);
                Some(d.sign() * v)
            }
            Input::OpenLoop(_) => self.target_velocity.as_ref().map(|s| s.value(t)),
        }
    }
}

impl Scenario {
    /// The distinct velocities the summary compares against (the levels between changes).
    pub fn target_levels(&self) -> Vec<f64> {
        let mut v: Vec<f64> = match &self.input {
            Input::Controlled { config, .. } => std::iter::once(0.0)
                .chain(config.setpoint_changes.iter().map(|c| c.at))
                .map(|t| {
                    let (d, v) = config.setpoint(t);
                    d.sign() * v
                })
                .collect(),
            Input::OpenLoop(_) => match &self.target_velocity {
                Some(s) => std::iter::once(s.initial)
                    .chain(s.changes.iter().map(|c| c.to))
                    .collect(),
                None => vec![],
            },
        };
        v.sort_by(f64::total_cmp);
        v.dedup();
        v
    }
}
