//! Scenarios: time-varying runs of the CPU reference integrator (`studies/scenarios/*.toml`).
//! Owns the scenario file format, the time-stepping loop with scheduled or controller-set ω_ss
//! and scheduled feed-mass steps, the recorded time series and the summary of each event.
//!
//! A feed-mass step is modelled in one place, [`apply_feed_mass`]: every layer's mass changes at
//! once and every layer keeps its position and velocity (feed poured in already moving with the
//! bed, spread evenly over all layers). The contacts then find their new static penetration.

use super::controller::{ControllerConfig, FeedForwardController, FirstOrderFilter};
use super::law::{ControlLaw, Direction};
use super::schedule::Schedule;
use crate::engine::cpu::{default_dt, has_diverged, MAX_STEPS_PER_INSTANCE};
use crate::model::body::{F1, F2, PHI, X, Y};
use crate::model::params::format_toml_error;
use crate::model::{ContactLaw, Conveyor, DriveInput, DriveKind, Params, Scheme, State};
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

fn positive(key: &str, v: f64) -> Result<(), String> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(format!("`{key}`: must be > 0, got {v}"))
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
    ) -> Result<Scenario, String> {
        let f: ScenarioFile = toml::from_str(text).map_err(|e| format_toml_error(&e))?;
        Scenario::resolve(f, name_hint, base, law_override)
    }

    pub fn from_file(path: &Path, law_override: Option<&Path>) -> Result<Scenario, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read scenario file {}: {e}", path.display()))?;
        let hint = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "scenario".into());
        let base = path.parent().unwrap_or(Path::new("."));
        Scenario::from_toml_str(&text, &hint, base, law_override)
            .map_err(|e| format!("{}: {e}", path.display()))
    }

    pub fn resolve(
        f: ScenarioFile,
        name_hint: &str,
        base: &Path,
        law_override: Option<&Path>,
    ) -> Result<Scenario, String> {
        let params = f.params.resolve_file_table(f.contact, f.drive)?;
        positive("duration", f.duration)?;
        if !(f.warmup.is_finite() && f.warmup >= 0.0) {
            return Err(format!("`warmup`: must be >= 0 s, got {}", f.warmup));
        }
        let scheme = f.scheme.unwrap_or(Scheme::Implicit);
        let dt = f.dt.unwrap_or(default_dt(params.feed.contact, scheme));
        positive("dt", dt)?;
        let record_every = f.record_every.unwrap_or(1e-3);
        positive("record_every", record_every)?;
        if record_every < dt {
            return Err(format!(
                "`record_every`: must be at least one step (dt = {dt} s), got {record_every}"
            ));
        }
        // Bounds before anything is counted into a u64 or allocated: the run's steps (as for a
        // study instance) and the records kept in memory for the series and plots.
        let steps = (f.duration + f.warmup) / dt;
        if steps > MAX_STEPS_PER_INSTANCE {
            return Err(format!(
                "`dt`: {dt:e} s over warmup = {} s and duration = {} s makes {steps:.3e} steps, beyond the bound of {MAX_STEPS_PER_INSTANCE:e} steps per run; use a larger `dt` or a shorter `duration`/`warmup`",
                f.warmup, f.duration
            ));
        }
        let records = f.duration / record_every;
        if records > MAX_RECORDS as f64 {
            return Err(format!(
                "`record_every`: {record_every} s over duration = {} s makes {records:.3e} records, beyond the limit of {MAX_RECORDS} records held for the series and plots; record less often or shorten `duration`",
                f.duration
            ));
        }
        let velocity_filter_tau = f.velocity_filter_tau.unwrap_or(0.5);
        positive("velocity_filter_tau", velocity_filter_tau)?;
        let summary_window = f.summary_window.unwrap_or(1.0);
        positive("summary_window", summary_window)?;
        let feed_mass = f
            .feed_mass
            .unwrap_or_else(|| Schedule::constant(params.feed.mass));
        feed_mass.validate("feed_mass", "a mass >= 0 kg", |m| m >= 0.0, true)?;
        if let Some(t) = &f.target_velocity {
            t.validate("target_velocity", "a finite velocity", |_| true, false)?;
        }
        let input = match (f.omega, f.controller) {
            (Some(_), Some(_)) => return Err("`omega` and `controller`: give one of them — an open-loop ω_ss schedule or a controller — not both".into()),
            (None, None) => return Err("missing `omega` or `controller`: a scenario needs an ω_ss schedule or a controller".into()),
            (Some(s), None) => {
                s.validate("omega", "a frequency > 0 rad/s", |w| w > 0.0, false)?;
                Input::OpenLoop(s)
            }
            (None, Some(mut config)) => {
                if let Some(p) = law_override {
                    config.law = p.to_path_buf();
                }
                config.validate()?;
                let law_path = if config.law.is_absolute() || law_override.is_some() { config.law.clone() } else { base.join(&config.law) };
                let law = ControlLaw::from_file(&law_path).map_err(|e| format!("`controller.law`: {e}"))?;
                Input::Controlled { config, law, law_path }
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
        let limit = p.stability_limit_dt();
        if dt > limit {
            return Err(format!("`dt`: {dt} s is beyond the explicit scheme's stability limit {limit:.3e} s for the lightest feed mass {} kg", p.feed.mass));
        }
        let zoom = f.zoom.unwrap_or_else(|| {
            let w = 0.2f64.min(f.duration / 4.0);
            vec![
                [0.3 * f.duration, 0.3 * f.duration + w],
                [0.8 * f.duration, 0.8 * f.duration + w],
            ]
        });
        for (i, z) in zoom.iter().enumerate() {
            if !(z[0].is_finite() && z[1].is_finite() && z[0] < z[1]) {
                return Err(format!(
                    "`zoom[{i}]`: must be [from, to] with from < to, got {z:?}"
                ));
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

/// Change the feed mass of a running conveyor (see the module comment for the physics).
pub fn apply_feed_mass(conveyor: &mut Conveyor, params: &Params, total: f64) {
    conveyor.feed.set_total_mass(total, params.feed.restitution);
}

/// One row of series.csv.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Record {
    pub t: f64,
    /// ω_ss command (rad/s).
    pub omega_cmd: f64,
    /// φ̇ (rad/s).
    pub phidot: f64,
    /// Mean ξ̇ over all layers at this instant (m/s).
    pub feed_velocity: f64,
    /// Time average of the mean ξ̇ since the previous row (m/s).
    pub feed_velocity_interval: f64,
    /// The mean ξ̇ through the first-order recursive filter (m/s).
    pub feed_velocity_avg: f64,
    /// Mean ξ over all layers (m).
    pub feed_displacement: f64,
    pub x: f64,
    pub y: f64,
    /// Trough velocities ẋ, ẏ (m/s).
    pub vx: f64,
    pub vy: f64,
    /// Force of eliminator 2's suspension on the trough along u2, k_f2 f2 + b_f2 ḟ2 (N).
    pub f_s2: f64,
    /// Centrifugal force of the unbalance projected on u2 (N).
    pub f_f2: f64,
    /// Vertical force transmitted to the foundation, relative to the empty machine's weight (N).
    pub foundation_fy: f64,
    pub mass_true: f64,
    /// The controller's mass signal (scale reading or force estimate); the true mass open-loop.
    pub mass_measured: f64,
    /// The mass the law was evaluated at, after filter and dead zone (NaN open-loop).
    pub mass_used: f64,
    /// Feed mass inferred from the foundation force, −F̄_y/g through a first-order filter.
    pub mass_from_force: f64,
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct ScenarioRun {
    pub records: Vec<Record>,
    /// Time at which the state became non-finite or ran away, if it did.
    pub diverged_at: Option<f64>,
    pub steps: u64,
}

/// Default time constant of the foundation-force estimate recorded in every run (s).
pub const FORCE_FILTER_TAU: f64 = 0.5;

fn force_components(conveyor: &Conveyor, s: &State) -> (f64, f64) {
    let b = &s.body;
    let el = &conveyor.body.elim;
    // The suspension pushes the eliminator with `forces(..)` and the trough with the opposite.
    let f_s2 = -el.forces([b.q[F1], b.q[F2]], [b.v[F1], b.v[F2]])[1];
    let (sin, cos) = b.q[PHI].sin_cos();
    let u = conveyor.body.unbalance_forces(sin, cos, b.v[PHI]);
    (f_s2, u[0] * el.c2 + u[1] * el.s2)
}

/// Run the scenario; `progress(steps)` is called now and then with the steps done since the last call.
pub fn run(sc: &Scenario, progress: &dyn Fn(u64)) -> Result<ScenarioRun, String> {
    let p = &sc.params;
    let g = p.gravity;
    let dt = sc.dt;
    let mut mass_now = sc.feed_mass.initial;
    let mut params = p.clone();
    params.feed.mass = mass_now;
    let mut conveyor = Conveyor::new(&params);
    let mut controller = match &sc.input {
        Input::Controlled { config, law, .. } => Some(FeedForwardController::new(
            config.clone(),
            law.clone(),
            mass_now,
            g,
        )?),
        Input::OpenLoop(_) => None,
    };
    let omega0 = match (&sc.input, &controller) {
        (Input::OpenLoop(s), _) => s.value(0.0),
        (_, Some(c)) => c.out.omega_cmd,
        _ => unreachable!("a controlled scenario always has a controller"),
    };
    let mut state = conveyor.initial_state(omega0, sc.phi0);
    let mut scratch = conveyor.scratch();
    let force_tau = controller
        .as_ref()
        .map(|c| c.config.force_filter_tau)
        .unwrap_or(FORCE_FILTER_TAU);
    let mut force_filter = FirstOrderFilter::new(force_tau, -mass_now * g);
    let mut velocity_filter = FirstOrderFilter::new(sc.velocity_filter_tau, 0.0);
    let report_every = 100_000u64;
    let hold = DriveInput::constant(omega0);
    let after_step = |c: &Conveyor,
                      s: &State,
                      ff: &mut FirstOrderFilter,
                      vf: &mut FirstOrderFilter,
                      ctl: &mut Option<FeedForwardController>| {
        let fy = c.body.foundation_force(&s.body)[1];
        ff.update(fy, dt);
        if let Some(ctl) = ctl.as_mut() {
            ctl.observe_foundation_force(fy, dt);
        }
        vf.update(c.feed_mean_velocity(s), dt)
    };
    let n_warm = sc.warmup_steps();
    for i in 1..=n_warm {
        conveyor.step(sc.scheme, &mut state, &mut scratch, dt, hold);
        after_step(
            &conveyor,
            &state,
            &mut force_filter,
            &mut velocity_filter,
            &mut controller,
        );
        if i % 256 == 0 && has_diverged(&state) {
            return Ok(ScenarioRun {
                records: vec![],
                diverged_at: Some(-sc.warmup + i as f64 * dt),
                steps: i,
            });
        }
        if i % report_every == 0 {
            progress(report_every);
        }
    }
    let record_steps = ((sc.record_every / dt).round() as u64).max(1);
    let n = sc.steps();
    let mut records = Vec::with_capacity((n / record_steps + 2) as usize);
    let make = |t: f64,
                c: &Conveyor,
                s: &State,
                omega: f64,
                interval: f64,
                avg: f64,
                mass: f64,
                ctl: &Option<FeedForwardController>,
                ff: &FirstOrderFilter| {
        let (f_s2, f_f2) = force_components(c, s);
        let b = &s.body;
        let (measured, used) = match ctl {
            Some(k) => (k.out.mass_signal, k.out.mass_used),
            None => (mass, f64::NAN),
        };
        Record {
            t,
            omega_cmd: omega,
            phidot: b.v[PHI],
            feed_velocity: c.feed_mean_velocity(s),
            feed_velocity_interval: interval,
            feed_velocity_avg: avg,
            feed_displacement: c.feed_mean_displacement(s),
            x: b.q[X],
            y: b.q[Y],
            vx: b.v[X],
            vy: b.v[Y],
            f_s2,
            f_f2,
            foundation_fy: c.body.foundation_force(b)[1],
            mass_true: mass,
            mass_measured: measured,
            mass_used: used,
            mass_from_force: -ff.value / g,
        }
    };
    let v0 = conveyor.feed_mean_velocity(&state);
    records.push(make(
        0.0,
        &conveyor,
        &state,
        omega0,
        v0,
        velocity_filter.value,
        mass_now,
        &controller,
        &force_filter,
    ));
    let mut omega_end = omega0;
    let mut next_sample = 0.0f64;
    let mut interval_sum = 0.0;
    let mut interval_n = 0u64;
    let mut done_since = n_warm % report_every;
    for i in 1..=n {
        let t_prev = (i - 1) as f64 * dt;
        let t = i as f64 * dt;
        let m = sc.feed_mass.value(t_prev);
        if m != mass_now {
            mass_now = m;
            apply_feed_mass(&mut conveyor, p, m);
        }
        let input = match (&sc.input, controller.as_mut()) {
            (Input::OpenLoop(s), _) => DriveInput {
                omega_ss: s.value(t_prev),
                omega_ss_next: s.value(t),
            },
            (_, Some(ctl)) => {
                // Half a step of tolerance keeps round-off in t from skipping or doubling a sample.
                if t_prev + 0.5 * dt >= next_sample {
                    ctl.sample(t_prev, mass_now, g);
                    next_sample += ctl.config.period;
                }
                DriveInput {
                    omega_ss: omega_end,
                    omega_ss_next: ctl.out.omega_cmd,
                }
            }
            _ => unreachable!("a controlled scenario always has a controller"),
        };
        omega_end = input.omega_ss_next;
        conveyor.step(sc.scheme, &mut state, &mut scratch, dt, input);
        let avg = after_step(
            &conveyor,
            &state,
            &mut force_filter,
            &mut velocity_filter,
            &mut controller,
        );
        interval_sum += conveyor.feed_mean_velocity(&state);
        interval_n += 1;
        if i % record_steps == 0 || i == n {
            let interval = interval_sum / interval_n as f64;
            records.push(make(
                t,
                &conveyor,
                &state,
                omega_end,
                interval,
                avg,
                sc.feed_mass.value(t),
                &controller,
                &force_filter,
            ));
            interval_sum = 0.0;
            interval_n = 0;
        }
        if i % 256 == 0 && has_diverged(&state) {
            return Ok(ScenarioRun {
                records,
                diverged_at: Some(t),
                steps: n_warm + i,
            });
        }
        done_since += 1;
        if done_since == report_every {
            progress(report_every);
            done_since = 0;
        }
    }
    progress(done_since);
    Ok(ScenarioRun {
        records,
        diverged_at: None,
        steps: n_warm + n,
    })
}

/// One event (a change of ω_ss, feed mass or setpoint) and what the run did around it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EventSummary {
    pub kind: String,
    pub description: String,
    pub start: f64,
    pub end: f64,
    /// End of the segment the "after" values are measured at: the next event or the run's end.
    pub segment_end: f64,
    /// Mean feed velocity over the window before `start` and over the window ending at `segment_end` (m/s).
    pub velocity_before: f64,
    pub velocity_after: f64,
    pub target_before: Option<f64>,
    pub target_after: Option<f64>,
    pub error_before: Option<f64>,
    pub error_after: Option<f64>,
    pub omega_before: f64,
    pub omega_after: f64,
    pub reversed: bool,
    /// From `start` to the last sign change of the filtered average velocity (s).
    pub time_to_reverse: Option<f64>,
    /// From `start` until the filtered average stays within 10 % of the change of
    /// the mean velocity around `velocity_after` (s).
    pub time_to_90pct: Option<f64>,
    /// Steady amplitudes (half peak-to-peak over 0.1-s pieces, averaged) before the event, and
    /// the largest piece from `start` to `segment_end` (m).
    pub amp_x_before: f64,
    pub amp_y_before: f64,
    pub amp_x_peak_after_start: f64,
    pub amp_y_peak_after_start: f64,
    /// Steady amplitudes over the last window of the segment (m).
    pub amp_x_after: f64,
    pub amp_y_after: f64,
    /// Peak over the larger of the steady amplitudes before and after: above 1 means the change
    /// itself shook the machine more than either operating point does.
    pub amp_x_ratio: f64,
    pub amp_y_ratio: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    pub name: String,
    pub description: String,
    pub mode: &'static str,
    pub law: Option<String>,
    pub duration: f64,
    pub warmup: f64,
    pub dt: f64,
    pub scheme: &'static str,
    pub contact: &'static str,
    pub drive: &'static str,
    pub steps: u64,
    pub wall_time_s: f64,
    pub diverged_at: Option<f64>,
    pub velocity_filter_tau: f64,
    pub summary_window: f64,
    /// Mean feed velocity over the first and the last summary window (m/s).
    pub velocity_first_window: f64,
    pub velocity_last_window: f64,
    /// Mean error m̂ − m of the foundation-force mass estimate over the last window (kg).
    pub force_estimate_error_last_window: f64,
    pub events: Vec<EventSummary>,
}

const AMP_PIECE: f64 = 0.1;

fn window<'a>(r: &'a [Record], from: f64, to: f64) -> impl Iterator<Item = &'a Record> + 'a {
    r.iter().filter(move |x| x.t > from && x.t <= to)
}

fn mean_of(it: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = it.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// Half peak-to-peak of x and y in consecutive pieces of AMP_PIECE seconds over [from, to].
fn amplitude_pieces(r: &[Record], from: f64, to: f64) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut a = from;
    while a + AMP_PIECE <= to + 1e-9 {
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for s in window(r, a, a + AMP_PIECE) {
            x0 = x0.min(s.x);
            x1 = x1.max(s.x);
            y0 = y0.min(s.y);
            y1 = y1.max(s.y);
        }
        if x1 >= x0 {
            out.push((0.5 * (x1 - x0), 0.5 * (y1 - y0)));
        }
        a += AMP_PIECE;
    }
    out
}

/// Every change of the inputs, in time order: (kind, description, start, end).
pub fn events(sc: &Scenario) -> Vec<(String, String, f64, f64)> {
    let mut ev = Vec::new();
    if let Input::OpenLoop(s) = &sc.input {
        let mut from = s.initial;
        for c in &s.changes {
            let how = if c.over > 0.0 {
                format!("ramp over {} s", c.over)
            } else {
                "step".into()
            };
            ev.push((
                "omega".to_string(),
                format!("ω_ss {from} → {} rad/s, {how}", c.to),
                c.at,
                c.at + c.over,
            ));
            from = c.to;
        }
    }
    let mut from = sc.feed_mass.initial;
    for c in &sc.feed_mass.changes {
        ev.push((
            "feed-mass".to_string(),
            format!("feed mass {from} → {} kg, step", c.to),
            c.at,
            c.at,
        ));
        from = c.to;
    }
    if let Input::Controlled { config, .. } = &sc.input {
        for c in &config.setpoint_changes {
            let (d, v) = config.setpoint(c.at);
            ev.push((
                "setpoint".to_string(),
                format!("setpoint → {v} m/s to the {}", d.name()),
                c.at,
                c.at,
            ));
        }
    }
    ev.retain(|e| e.2 < sc.duration);
    ev.sort_by(|a, b| a.2.total_cmp(&b.2));
    ev
}

/// Summarise a run: each event's before/after velocities and errors, reversal times and peak amplitudes.
pub fn summarise(sc: &Scenario, run: &ScenarioRun, wall: f64) -> Summary {
    let r = &run.records;
    let w = sc.summary_window;
    let end_t = r.last().map(|x| x.t).unwrap_or(0.0);
    let ev = events(sc);
    let mut out = Vec::new();
    for (k, (kind, description, start, end)) in ev.iter().enumerate() {
        let seg_end = ev.get(k + 1).map(|e| e.2).unwrap_or(end_t).min(end_t);
        let before =
            mean_of(window(r, (start - w).max(0.0), *start).map(|x| x.feed_velocity_interval));
        let after =
            mean_of(window(r, (seg_end - w).max(*end), seg_end).map(|x| x.feed_velocity_interval));
        let omega_before = r
            .iter()
            .rev()
            .find(|x| x.t <= *start)
            .map(|x| x.omega_cmd)
            .unwrap_or(f64::NAN);
        let omega_after = r
            .iter()
            .rev()
            .find(|x| x.t <= seg_end)
            .map(|x| x.omega_cmd)
            .unwrap_or(f64::NAN);
        let tb = sc.target_at((start - 1e-9).max(0.0));
        let ta = sc.target_at(seg_end);
        let reversed = before.signum() != after.signum() && before.is_finite() && after.is_finite();
        let seg: Vec<&Record> = window(r, *start, seg_end).collect();
        let time_to_reverse = if reversed {
            let last_wrong = seg
                .iter()
                .rposition(|x| x.feed_velocity_avg.signum() != after.signum());
            match last_wrong {
                Some(i) if i + 1 < seg.len() => Some(seg[i + 1].t - start),
                Some(_) => None,
                None => Some(0.0),
            }
        } else {
            None
        };
        let band = 0.1 * (after - before).abs();
        let time_to_90pct = if band > 0.0 {
            match seg
                .iter()
                .rposition(|x| (x.feed_velocity_avg - after).abs() > band)
            {
                Some(i) if i + 1 < seg.len() => Some(seg[i + 1].t - start),
                Some(_) => None,
                None => Some(0.0),
            }
        } else {
            None
        };
        let pieces_before = amplitude_pieces(r, (start - w).max(0.0), *start);
        let pieces_after = amplitude_pieces(r, *start, seg_end);
        let ax_b = mean_of(pieces_before.iter().map(|p| p.0));
        let ay_b = mean_of(pieces_before.iter().map(|p| p.1));
        let ax_p = pieces_after.iter().map(|p| p.0).fold(f64::NAN, f64::max);
        let ay_p = pieces_after.iter().map(|p| p.1).fold(f64::NAN, f64::max);
        let pieces_end = amplitude_pieces(r, (seg_end - w).max(*end), seg_end);
        let ax_a = mean_of(pieces_end.iter().map(|p| p.0));
        let ay_a = mean_of(pieces_end.iter().map(|p| p.1));
        out.push(EventSummary {
            kind: kind.clone(),
            description: description.clone(),
            start: *start,
            end: *end,
            segment_end: seg_end,
            velocity_before: before,
            velocity_after: after,
            target_before: tb,
            target_after: ta,
            error_before: tb.map(|t| before - t),
            error_after: ta.map(|t| after - t),
            omega_before,
            omega_after,
            reversed,
            time_to_reverse,
            time_to_90pct,
            amp_x_before: ax_b,
            amp_y_before: ay_b,
            amp_x_peak_after_start: ax_p,
            amp_y_peak_after_start: ay_p,
            amp_x_after: ax_a,
            amp_y_after: ay_a,
            amp_x_ratio: ax_p / ax_b.max(ax_a),
            amp_y_ratio: ay_p / ay_b.max(ay_a),
        });
    }
    let (mode, law) = match &sc.input {
        Input::OpenLoop(_) => ("open-loop", None),
        Input::Controlled { law_path, .. } => {
            ("feed-forward", Some(law_path.display().to_string()))
        }
    };
    Summary {
        name: sc.name.clone(),
        description: sc.description.clone(),
        mode,
        law,
        duration: sc.duration,
        warmup: sc.warmup,
        dt: sc.dt,
        scheme: sc.scheme.name(),
        contact: sc.params.feed.contact.name(),
        drive: sc.params.motor.drive.name(),
        steps: run.steps,
        wall_time_s: wall,
        diverged_at: run.diverged_at,
        velocity_filter_tau: sc.velocity_filter_tau,
        summary_window: w,
        velocity_first_window: mean_of(window(r, 0.0, w).map(|x| x.feed_velocity_interval)),
        velocity_last_window: mean_of(
            window(r, end_t - w, end_t).map(|x| x.feed_velocity_interval),
        ),
        force_estimate_error_last_window: mean_of(
            window(r, end_t - w, end_t).map(|x| x.mass_from_force - x.mass_true),
        ),
        events: out,
    }
}

/// Direction of a signed velocity, for messages.
pub fn direction_name(v: f64) -> &'static str {
    Direction::of_velocity(v).name()
}
