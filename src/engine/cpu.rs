//! The CPU reference integrator: runs one instance through the measuring protocol of MODEL.md §6
//! (settle, then average) in f64 with a fixed step, and runs replicas and batches on all cores.

use super::stats::{
    Sample, SettleDetector, SettleTolerance, Stats, StatsAccumulator, SteadyTolerance, N_BATCHES,
};
use crate::linear::warm_start::{initial_state, Start};
use crate::model::body::{F1, F2, PHI, X, Y};
use crate::model::{ContactLaw, Conveyor, DriveInput, DriveKind, Params, Scheme, State};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// Default time step for each contact law and scheme, chosen from `vibromap converge`
/// (docs/VALIDATION.md §4).
pub fn default_dt(law: ContactLaw, scheme: Scheme) -> f64 {
    match (scheme, law) {
        (Scheme::Implicit | Scheme::ImplicitCoupled, ContactLaw::Paper) => DEFAULT_DT_IMPLICIT,
        // The dashpot's explicit spring part converges more slowly at 136 rad/s (VALIDATION §4).
        (Scheme::Implicit | Scheme::ImplicitCoupled, ContactLaw::SpringDashpot) => {
            DEFAULT_DT_IMPLICIT / 2.0
        }
        (_, ContactLaw::Paper) => 1.25e-6,
        (_, ContactLaw::SpringDashpot) => 1e-5,
    }
}

/// Default step of the implicit scheme under the paper's law (half of it for spring-dashpot).
pub const DEFAULT_DT_IMPLICIT: f64 = 3.2e-5;

/// Settling and averaging windows, chosen from the settling measurement in docs/VALIDATION.md:
/// the slow suspension modes (≈ 22 rad/s, decay rate ≈ 0.3 1/s) set the settling time.
pub const DEFAULT_T_SETTLE: f64 = 15.0;
/// Window of the steady-state detection (s).
pub const DEFAULT_SETTLE_WINDOW: f64 = 0.5;
pub const DEFAULT_T_AVERAGE: f64 = 5.0;

/// The most time steps one instance (or one `simulate` replica) may take: settling cap plus
/// averaging window. At the implicit scheme's ~10⁶ steps/s per core this is hours per instance;
/// beyond it a step or window is a typo (`dt = 1e-300` would otherwise saturate the count and
/// run for ever).
pub const MAX_STEPS_PER_INSTANCE: f64 = 1e10;

/// Time settings of the protocol.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// Time step (s).
    pub dt: f64,
    /// Time integrated before statistics start (s).
    pub t_settle: f64,
    /// Length of the averaging window (s).
    pub t_average: f64,
    /// Time-stepping scheme (manifests written before it was recorded ran `explicit`).
    #[serde(default = "Scheme::legacy")]
    pub scheme: Scheme,
    /// Initial state (manifests written before it was recorded started at rest).
    #[serde(default = "Start::legacy")]
    pub start: Start,
    /// Length of the steady-state detection windows (s); 0 settles for exactly t_settle, which
    /// is otherwise the cap on settling.
    #[serde(default)]
    pub settle_window: f64,
}

impl Timing {
    pub fn settle_steps(&self) -> u64 {
        (self.t_settle / self.dt).round() as u64
    }

    pub fn average_steps(&self) -> u64 {
        (self.t_average / self.dt).round() as u64
    }

    /// The most steps a run can take: the settling cap plus the averaging window.
    pub fn total_steps(&self) -> u64 {
        self.settle_steps() + self.average_steps()
    }

    /// Steps of one detection window (0: no detection).
    pub fn settle_window_steps(&self) -> u64 {
        (self.settle_window / self.dt).round() as u64
    }

    /// Check the time settings against each other and against the contact springs' stability
    /// limit for these parameters; the message names the key and a value that would do.
    pub fn validate(&self, params: &Params) -> Result<(), String> {
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(format!(
                "`dt`: must be a finite time step > 0 s, got {}",
                self.dt
            ));
        }
        if !(self.t_settle.is_finite() && self.t_settle >= 0.0) {
            return Err(format!("`t_settle`: must be >= 0 s, got {}", self.t_settle));
        }
        if !(self.settle_window.is_finite() && self.settle_window >= 0.0) {
            return Err(format!(
                "`settle_window`: must be >= 0 s (0 settles for exactly t_settle), got {}",
                self.settle_window
            ));
        }
        if !(self.t_average.is_finite() && self.t_average > 0.0) {
            return Err(format!(
                "`t_average`: must be > 0 s, got {}",
                self.t_average
            ));
        }
        // Before any count is rounded into a u64 (which saturates): a tiny step or a huge window
        // would otherwise run for ever.
        let steps = (self.t_settle + self.t_average) / self.dt;
        if steps > MAX_STEPS_PER_INSTANCE {
            return Err(format!(
                "`dt`: {:e} s over t_settle = {} s and t_average = {} s makes {:.3e} steps per instance, beyond the bound of {:e} steps per instance; use a larger `dt` (default {:e} s) or a shorter `t_settle`/`t_average`",
                self.dt,
                self.t_settle,
                self.t_average,
                steps,
                MAX_STEPS_PER_INSTANCE,
                default_dt(params.feed.contact, self.scheme)
            ));
        }
        if self.average_steps() < 2 * N_BATCHES as u64 {
            return Err(format!(
                "`t_average`: the window must hold at least {} steps for the batch-means error, got {} (t_average = {} s, dt = {} s)",
                2 * N_BATCHES,
                self.average_steps(),
                self.t_average,
                self.dt
            ));
        }
        if params.motor.drive == DriveKind::Prescribed && self.scheme == Scheme::Rk4 {
            return Err(
                "`scheme`: rk4 is not available with the prescribed drive (`motor.drive = \"prescribed\"`); use implicit (default) or explicit".into(),
            );
        }
        let limit = params.stability_limit_dt();
        if self.dt > limit {
            return Err(format!(
                "`dt`: {} s is beyond the stability limit {:.3e} s of the contact springs (explicit in both schemes) for contact stiffness k_s = {:e} N/m and layer mass m_n = {} kg (2/ω_max with ω_max = 2√(k_s/m_n)); use dt <= {:.1e} s (the accuracy default for the `{}` law is {:e} s)",
                self.dt,
                limit,
                params.feed.stiffness,
                params.layer_mass(),
                round_down_1sig(limit * 0.5),
                params.feed.contact.name(),
                default_dt(params.feed.contact, self.scheme)
            ));
        }
        Ok(())
    }
}

fn round_down_1sig(v: f64) -> f64 {
    let p = 10f64.powf(v.log10().floor());
    (v / p).floor() * p
}

/// One operating point run through the protocol.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunSpec {
    pub omega_ss: f64,
    pub timing: Timing,
    pub settle_tol: SettleTolerance,
    pub steady_tol: SteadyTolerance,
}

impl RunSpec {
    pub fn new(omega_ss: f64, timing: Timing) -> Self {
        Self {
            omega_ss,
            timing,
            settle_tol: SettleTolerance::default(),
            steady_tol: SteadyTolerance::default(),
        }
    }
}

/// Initial vibrator angle of replica `r` of `n`: spread evenly over one turn.
pub fn replica_phase(r: u32, n: u32) -> f64 {
    TAU * r as f64 / n.max(1) as f64
}

/// What the protocol observes of a state.
#[inline]
pub fn sample(conveyor: &Conveyor, s: &State) -> Sample {
    Sample {
        feed_velocity: conveyor.feed_mean_velocity(s),
        x: s.body.q[X],
        y: s.body.q[Y],
        f1: s.body.q[F1],
        f2: s.body.q[F2],
        phidot: s.body.v[PHI],
        foundation: conveyor.body.foundation_force(&s.body),
    }
}

/// Bound beyond which an instance is declared diverged (m): far outside any physical amplitude.
pub const RUNAWAY_DISPLACEMENT: f64 = 1.0;

/// True when the state is non-finite or has run away.
pub fn has_diverged(s: &State) -> bool {
    let b = &s.body;
    let body_bad = b.q.iter().chain(b.v.iter()).any(|v| !v.is_finite())
        || [X, Y, F1, F2]
            .iter()
            .any(|&i| b.q[i].abs() > RUNAWAY_DISPLACEMENT);
    body_bad
        || s.feed
            .eta
            .iter()
            .chain(s.feed.eta_dot.iter())
            .any(|v| !v.is_finite() || v.abs() > 1e3)
}

/// Steps between divergence checks.
const CHECK_EVERY: u64 = 256;

/// Run one instance from its initial state; `observe(step, t, state)` is called after every step
/// (for time series); statistics are accumulated over the averaging window.
pub fn run_instance(
    params: &Params,
    spec: &RunSpec,
    phi0: f64,
    mut observe: Option<&mut dyn FnMut(u64, f64, &Conveyor, &State)>,
) -> Stats {
    let conveyor = Conveyor::new(params);
    let mut state = initial_state(params, spec.timing.start, spec.omega_ss, phi0);
    let mut scratch = conveyor.scratch();
    let dt = spec.timing.dt;
    let n_settle = spec.timing.settle_steps();
    let mut acc = StatsAccumulator::new(spec.timing.average_steps());
    let input = DriveInput::constant(spec.omega_ss);
    let window = spec.timing.settle_window_steps();
    let mut detector = SettleDetector::new(window, spec.steady_tol);
    // Averaging starts after `settle_end` steps: the cap, or the end of the first steady window.
    let mut settle_end = n_settle;
    let mut n_total = spec.timing.total_steps();
    for step in 1..=n_total {
        conveyor.step(spec.timing.scheme, &mut state, &mut scratch, dt, input);
        if step > settle_end {
            acc.push(&sample(&conveyor, &state));
        } else if window > 0 && detector.push(&sample(&conveyor, &state)) && step < settle_end {
            settle_end = step;
            n_total = step + spec.timing.average_steps();
        }
        if let Some(f) = observe.as_mut() {
            f(step, step as f64 * dt, &conveyor, &state);
        }
        if step % CHECK_EVERY == 0 && has_diverged(&state) {
            return Stats::diverged();
        }
        if step == n_total {
            break;
        }
    }
    if has_diverged(&state) {
        return Stats::diverged();
    }
    let mut stats = acc.finish(params.gravity, spec.settle_tol);
    stats.settle_time = settle_end as f64 * dt;
    stats
}

/// Run `replicas` instances of one operating point in parallel and combine them.
pub fn run_replicas(params: &Params, spec: &RunSpec, replicas: u32) -> (Stats, Vec<Stats>) {
    let runs: Vec<Stats> = (0..replicas)
        .into_par_iter()
        .map(|r| run_instance(params, spec, replica_phase(r, replicas), None))
        .collect();
    (Stats::combine(&runs), runs)
}
