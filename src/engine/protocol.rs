//! The measuring protocol of MODEL.md §6 as both engines run it: the time settings (`Timing`) and
//! their validation, the default steps (`default_dt`, `DEFAULT_DT_*`, the default windows), one
//! operating point (`RunSpec`), the replica phase, and the divergence test (`has_diverged`, its
//! bounds `RUNAWAY_DISPLACEMENT` and `FEED_BOUND`, `CHECK_EVERY`) whose constants
//! `engine::gpu::shader_source_with` emits into the WGSL header, so the kernel has one Rust source
//! for each. The CPU run itself is `engine::cpu`.

use super::averaging::{Averaging, AveragingError};
use super::stats::{SettleTolerance, SteadyTolerance, N_BATCHES};
use crate::linear::warm_start::Start;
use crate::model::body::{F1, F2, X, Y};
use crate::model::{ContactLaw, DriveKind, Params, Scheme, State};
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// Why a set of time settings is refused; each message names the key and a value that would do.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TimingError {
    #[error("`dt`: must be a finite time step > 0 s, got {}", crate::model::shown(.0))]
    Step(f64),
    #[error("`t_settle`: must be >= 0 s, got {}", crate::model::shown(.0))]
    Settle(f64),
    #[error("`settle_window`: must be >= 0 s (0 settles for exactly t_settle), got {}", crate::model::shown(.0))]
    SettleWindow(f64),
    #[error("`t_average`: must be > 0 s, got {}", crate::model::shown(.0))]
    Average(f64),
    #[error("`dt`: {dt:e} s over t_settle = {} s and t_average = {} s makes {steps:.3e} steps per instance, beyond the bound of {MAX_STEPS_PER_INSTANCE:e} steps per instance; use a larger `dt` (default {default_dt:e} s) or a shorter `t_settle`/`t_average`", crate::model::shown(.t_settle), crate::model::shown(.t_average))]
    TooManySteps {
        dt: f64,
        t_settle: f64,
        t_average: f64,
        steps: f64,
        default_dt: f64,
    },
    #[error("`t_average`: the window must hold at least {min} steps for the batch-means error, got {steps} (t_average = {t_average} s, dt = {dt} s)")]
    ShortAverage {
        min: usize,
        steps: u64,
        t_average: f64,
        dt: f64,
    },
    #[error(transparent)]
    Averaging(#[from] AveragingError),
    #[error("`scheme`: rk4 is not available with the prescribed drive (`motor.drive = \"prescribed\"`); use implicit (default) or explicit")]
    Rk4Prescribed,
    #[error("`dt`: {dt} s is beyond the stability limit {limit:.3e} s of the contact springs (explicit in both schemes) for contact stiffness k_s = {stiffness:e} N/m and layer mass m_n = {layer_mass} kg (2/ω_max with ω_max = 2√(k_s/m_n)); use dt <= {suggested:.1e} s (the accuracy default for the `{law}` law is {default_dt:e} s)")]
    Unstable {
        dt: f64,
        limit: f64,
        stiffness: f64,
        layer_mass: f64,
        suggested: f64,
        law: &'static str,
        default_dt: f64,
    },
    /// The body's stiffest mode, not the contact springs, sets the limit (a light or stiff
    /// eliminator, stiff suspension springs).
    #[error("`dt`: {dt} s is beyond the stability limit {limit:.3e} s set by {what} (its natural frequency bound ω_max = {omega:.3e} rad/s, limit 2/ω_max); use dt <= {suggested:.1e} s, or {fix}")]
    UnstableBody {
        dt: f64,
        limit: f64,
        what: String,
        omega: f64,
        suggested: f64,
        fix: &'static str,
    },
}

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

/// How many precision targets two consecutive settling windows may differ by, under a target.
pub const STEADY_TARGET_FACTOR: f64 = 3.0;

/// Sub-windows per settling window under a target (their spread is the window mean's error).
pub const STEADY_SUB_WINDOWS: u32 = 5;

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
    /// The averaging window's rule (`engine::averaging`): absent from JSON for the fixed flat
    /// window, so that records written before it existed read back as what they were.
    #[serde(default, skip_serializing_if = "Averaging::is_fixed_flat")]
    pub averaging: Averaging,
}

impl Timing {
    pub fn settle_steps(&self) -> u64 {
        (self.t_settle / self.dt).round() as u64
    }

    pub fn average_steps(&self) -> u64 {
        (self.t_average / self.dt).round() as u64
    }

    /// The steady-state detector's tolerance: the default, or under a precision target one whose
    /// velocity part is no looser than `STEADY_TARGET_FACTOR` times the target (two settling
    /// windows whose means differ by more than the target allows would start the average on a
    /// transient the target cannot see; docs/VALIDATION.md "Averaging to a precision").
    pub fn steady_tolerance(&self) -> SteadyTolerance {
        let d = SteadyTolerance::default();
        let a = &self.averaging;
        if !a.has_target() {
            return d;
        }
        SteadyTolerance {
            velocity_abs: d.velocity_abs.min(STEADY_TARGET_FACTOR * a.tolerance),
            velocity_rel: d.velocity_rel.min(STEADY_TARGET_FACTOR * a.rel_tolerance),
            amp_rel: d.amp_rel,
            sub_windows: STEADY_SUB_WINDOWS,
        }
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
    pub fn validate(&self, params: &Params) -> Result<(), TimingError> {
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(TimingError::Step(self.dt));
        }
        if !(self.t_settle.is_finite() && self.t_settle >= 0.0) {
            return Err(TimingError::Settle(self.t_settle));
        }
        if !(self.settle_window.is_finite() && self.settle_window >= 0.0) {
            return Err(TimingError::SettleWindow(self.settle_window));
        }
        if !(self.t_average.is_finite() && self.t_average > 0.0) {
            return Err(TimingError::Average(self.t_average));
        }
        // Before any count is rounded into a u64 (which saturates): a tiny step or a huge window
        // would otherwise run for ever.
        let steps = (self.t_settle + self.t_average) / self.dt;
        if steps > MAX_STEPS_PER_INSTANCE {
            return Err(TimingError::TooManySteps {
                dt: self.dt,
                t_settle: self.t_settle,
                t_average: self.t_average,
                steps,
                default_dt: default_dt(params.feed.contact, self.scheme),
            });
        }
        if self.average_steps() < 2 * N_BATCHES as u64 {
            return Err(TimingError::ShortAverage {
                min: 2 * N_BATCHES,
                steps: self.average_steps(),
                t_average: self.t_average,
                dt: self.dt,
            });
        }
        self.averaging.validate(self.t_average)?;
        if params.motor.drive == DriveKind::Prescribed && self.scheme == Scheme::Rk4 {
            return Err(TimingError::Rk4Prescribed);
        }
        check_stability(self.dt, self.scheme, params)
    }
}

/// Check a time step against the contact springs' stability limit for these parameters (the
/// feed's mass sets the layer mass); the message gives the limit and a step that would do.
pub fn check_stability(dt: f64, scheme: Scheme, params: &Params) -> Result<(), TimingError> {
    let limit = params.stability_limit_dt();
    if dt <= limit {
        return Ok(());
    }
    use crate::model::params::StiffestMode;
    let (mode, omega) = params.stiffest_mode();
    let e = &params.eliminators;
    let body = match mode {
        StiffestMode::Eliminator(1) => Some((
            format!(
                "eliminator 1 (k_f1 = {:e} N/m on m1 = {:e} kg)",
                e.k_f1, e.m1
            ),
            "a heavier `eliminators.m1` or a softer `eliminators.k_f1`",
        )),
        StiffestMode::Eliminator(_) => Some((
            format!(
                "eliminator 2 (k_f2 = {:e} N/m on m2 = {:e} kg)",
                e.k_f2, e.m2
            ),
            "a heavier `eliminators.m2` or a softer `eliminators.k_f2`",
        )),
        StiffestMode::Suspension => Some((
            format!(
                "the suspension (k_x = {:e}, k_y = {:e} N/m on a {:e} kg trough)",
                params.body.k_x, params.body.k_y, params.body.mass
            ),
            "softer `body.k_x`/`body.k_y` or a heavier `body.mass`",
        )),
        StiffestMode::Contact => None,
    };
    if let Some((what, fix)) = body {
        return Err(TimingError::UnstableBody {
            dt,
            limit,
            what,
            omega,
            suggested: round_down_1sig(limit * 0.5),
            fix,
        });
    }
    Err(TimingError::Unstable {
        dt,
        limit,
        stiffness: params.feed.stiffness,
        layer_mass: params.layer_mass(),
        suggested: round_down_1sig(limit * 0.5),
        law: params.feed.contact.name(),
        default_dt: default_dt(params.feed.contact, scheme),
    })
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
            steady_tol: timing.steady_tolerance(),
        }
    }
}

/// Initial vibrator angle of replica `r` of `n`: spread evenly over one turn.
pub fn replica_phase(r: u32, n: u32) -> f64 {
    TAU * r as f64 / n.max(1) as f64
}

/// Bound beyond which an instance is declared diverged (m): far outside any physical amplitude
/// (both engines; emitted into the WGSL header).
pub const RUNAWAY_DISPLACEMENT: f64 = 1.0;

/// Bound on the feed's η and η̇ beyond which an instance is declared diverged (both engines;
/// emitted into the WGSL header).
pub const FEED_BOUND: f64 = 1e3;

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
            .any(|v| !v.is_finite() || v.abs() > FEED_BOUND)
}

/// Steps between divergence checks (both engines; emitted into the WGSL header).
pub const CHECK_EVERY: u64 = 256;
