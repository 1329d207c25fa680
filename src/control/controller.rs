//! The feed-forward controller of the paper's Fig. 10: from the setpoints V_SP, Dir_SP (which may
//! change in time) and the feed mass — measured, or estimated from the force transmitted to the
//! foundation — it sets ω_ss through the control law. The mass passes a first-order filter and a
//! dead zone before it reaches the law, and ω_ss is rate-limited.
//!
//! The controller runs at a fixed sample period and holds ω_ss between samples (zero-order hold).

use super::law::{ControlLaw, Direction, FitMethod, LawError};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Why a `[controller]` table is refused or the controller cannot start on its law.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    #[error("`controller.{key}`: must be > 0, got {value}")]
    NotPositive { key: String, value: f64 },
    #[error("`controller.{key}`: must be >= 0, got {value}")]
    Negative { key: &'static str, value: f64 },
    #[error(
        "`controller.setpoint_changes[{index}].at`: must be >= 0 s and in time order, got {at}"
    )]
    SetpointOrder { index: usize, at: f64 },
    /// The initial setpoint is not one the law has.
    #[error("`controller.velocity`/`direction`: {0}")]
    Setpoint(LawError),
    #[error("`controller.setpoint_changes[{index}]`: {err}")]
    SetpointChange { index: usize, err: LawError },
    #[error(transparent)]
    Law(#[from] LawError),
}

/// Where the controller's mass signal comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum MassSource {
    /// A scale: the true feed mass plus optional measurement noise.
    #[default]
    Measured,
    /// m̂ = −F̄_y / g, with F̄_y the foundation's vertical force through a first-order filter
    /// (`force_filter_tau`): the mean vertical force the suspension passes on is the feed's weight.
    FoundationForce,
}

/// A change of setpoint at time `at`; either field may be left out to keep its value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetpointChange {
    pub at: f64,
    pub velocity: Option<f64>,
    pub direction: Option<Direction>,
}

/// The `[controller]` table of a scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// Control law file; a relative path is taken from the scenario file's folder.
    pub law: PathBuf,
    #[serde(default)]
    pub method: FitMethod,
    /// V_SP, transport speed (m/s, > 0).
    pub velocity: f64,
    /// Dir_SP.
    pub direction: Direction,
    #[serde(default)]
    pub setpoint_changes: Vec<SetpointChange>,
    /// Time constant of the mass filter (s); 0 passes the mass through.
    #[serde(default = "default_mass_filter_tau")]
    pub mass_filter_tau: f64,
    /// The law's mass input moves only when the filtered mass leaves this band around it (kg).
    #[serde(default = "default_dead_zone")]
    pub dead_zone: f64,
    /// Largest |dω_ss/dt| (rad/s²).
    #[serde(default = "default_rate_limit")]
    pub rate_limit: f64,
    /// Controller sample period (s).
    #[serde(default = "default_period")]
    pub period: f64,
    #[serde(default)]
    pub mass_source: MassSource,
    /// Standard deviation of the scale's white measurement noise (kg), from a fixed-seed generator.
    #[serde(default)]
    pub measurement_noise: f64,
    /// Time constant of the foundation-force filter of `mass_source = "foundation-force"` (s).
    #[serde(default = "default_force_filter_tau")]
    pub force_filter_tau: f64,
}

fn default_mass_filter_tau() -> f64 {
    0.1
}
fn default_dead_zone() -> f64 {
    0.5
}
fn default_rate_limit() -> f64 {
    10.0
}
fn default_period() -> f64 {
    1e-3
}
fn default_force_filter_tau() -> f64 {
    DEFAULT_FORCE_FILTER_TAU
}

/// Default time constant of the foundation-force filter (s): the controller's, and that of the
/// estimate a scenario records in every run, controlled or not.
pub const DEFAULT_FORCE_FILTER_TAU: f64 = 0.5;

impl ControllerConfig {
    pub fn validate(&self) -> Result<(), ControllerError> {
        let pos = |k: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ControllerError::NotPositive {
                    key: k.to_string(),
                    value: v,
                })
            }
        };
        let nonneg = |k: &'static str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(ControllerError::Negative { key: k, value: v })
            }
        };
        pos("velocity", self.velocity)?;
        nonneg("mass_filter_tau", self.mass_filter_tau)?;
        nonneg("dead_zone", self.dead_zone)?;
        pos("rate_limit", self.rate_limit)?;
        pos("period", self.period)?;
        nonneg("measurement_noise", self.measurement_noise)?;
        pos("force_filter_tau", self.force_filter_tau)?;
        let mut last = f64::NEG_INFINITY;
        for (i, c) in self.setpoint_changes.iter().enumerate() {
            if !(c.at.is_finite() && c.at >= 0.0 && c.at >= last) {
                return Err(ControllerError::SetpointOrder { index: i, at: c.at });
            }
            if let Some(v) = c.velocity {
                pos(&format!("setpoint_changes[{i}].velocity"), v)?;
            }
            last = c.at;
        }
        Ok(())
    }

    /// (Dir_SP, V_SP) in force at time t.
    pub fn setpoint(&self, t: f64) -> (Direction, f64) {
        let (mut d, mut v) = (self.direction, self.velocity);
        for c in self.setpoint_changes.iter().filter(|c| c.at <= t) {
            d = c.direction.unwrap_or(d);
            v = c.velocity.unwrap_or(v);
        }
        (d, v)
    }
}

/// First-order low-pass y ← y + (1 − e^{−Δt/τ})(u − y): exact for a signal held over each step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirstOrderFilter {
    pub tau: f64,
    pub value: f64,
}

impl FirstOrderFilter {
    pub fn new(tau: f64, initial: f64) -> Self {
        Self {
            tau,
            value: initial,
        }
    }

    pub fn update(&mut self, input: f64, dt: f64) -> f64 {
        let gain = if self.tau > 0.0 {
            1.0 - (-dt / self.tau).exp()
        } else {
            1.0
        };
        self.value += gain * (input - self.value);
        self.value
    }
}

/// The feed mass inferred from the foundation's vertical force, m̂ = −F̄_y/g with F̄_y through a
/// first-order filter: the mean vertical force the suspension passes on is the feed's weight.
/// One type for the controller's `foundation-force` mass source and the estimate every scenario
/// records.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceMassEstimate {
    filter: FirstOrderFilter,
    gravity: f64,
}

impl ForceMassEstimate {
    /// Start as after a long run at `initial_mass`.
    pub fn new(tau: f64, initial_mass: f64, gravity: f64) -> Self {
        Self {
            filter: FirstOrderFilter::new(tau, -initial_mass * gravity),
            gravity,
        }
    }

    /// Feed the foundation's vertical force (N, as `BodyConsts::foundation_force`); called every
    /// integration step of length `dt` so the estimate sees the whole vibration, not samples of it.
    pub fn observe(&mut self, fy: f64, dt: f64) {
        self.filter.update(fy, dt);
    }

    /// The mass inferred now (kg).
    pub fn mass(&self) -> f64 {
        -self.filter.value / self.gravity
    }
}

/// The law's input moves to the filtered value only when it leaves ±`width` around the input.
pub fn dead_zone(current: f64, filtered: f64, width: f64) -> f64 {
    if (filtered - current).abs() > width {
        filtered
    } else {
        current
    }
}

/// Move `current` toward `target` by at most `max_step`.
pub fn rate_limit(current: f64, target: f64, max_step: f64) -> f64 {
    current + (target - current).clamp(-max_step, max_step)
}

/// Small deterministic normal generator for measurement noise (xorshift64* + Box–Muller), so a
/// scenario with noise gives the same result on every run and machine.
#[derive(Debug, Clone)]
pub struct Noise {
    state: u64,
    spare: Option<f64>,
}

impl Noise {
    pub fn new(seed: u64) -> Self {
        Self {
            state: seed.max(1),
            spare: None,
        }
    }

    fn uniform(&mut self) -> f64 {
        self.state ^= self.state >> 12;
        self.state ^= self.state << 25;
        self.state ^= self.state >> 27;
        let r = self.state.wrapping_mul(0x2545_F491_4F6C_DD1D);
        ((r >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    pub fn normal(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let (u1, u2) = (self.uniform(), self.uniform());
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }
}

/// What the controller did at its last sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerOutput {
    pub omega_cmd: f64,
    /// The mass signal before filtering (scale reading or force estimate), kg.
    pub mass_signal: f64,
    pub mass_filtered: f64,
    /// The mass the law was evaluated at (after the dead zone).
    pub mass_used: f64,
    /// The law's ω before the rate limit.
    pub omega_law: f64,
}

/// The running controller.
#[derive(Debug, Clone)]
pub struct FeedForwardController {
    pub config: ControllerConfig,
    law: ControlLaw,
    mass_filter: FirstOrderFilter,
    force_estimate: ForceMassEstimate,
    noise: Noise,
    mass_used: f64,
    pub out: ControllerOutput,
}

impl FeedForwardController {
    /// Start from a steady state: the filter holds `initial_mass_signal` and ω_ss is the law's
    /// value for it, as after a long run at the initial setpoint.
    pub fn new(
        config: ControllerConfig,
        law: ControlLaw,
        initial_mass_signal: f64,
        gravity: f64,
    ) -> Result<Self, ControllerError> {
        config.validate()?;
        let (d, v) = config.setpoint(0.0);
        law.check_setpoint(d, v)
            .map_err(ControllerError::Setpoint)?;
        for (i, c) in config.setpoint_changes.iter().enumerate() {
            let (d, v) = config.setpoint(c.at);
            law.check_setpoint(d, v)
                .map_err(|err| ControllerError::SetpointChange { index: i, err })?;
        }
        let omega = law.omega(d, v, initial_mass_signal, config.method)?;
        Ok(Self {
            mass_filter: FirstOrderFilter::new(config.mass_filter_tau, initial_mass_signal),
            force_estimate: ForceMassEstimate::new(
                config.force_filter_tau,
                initial_mass_signal,
                gravity,
            ),
            noise: Noise::new(0x5EED_CAFE),
            mass_used: initial_mass_signal,
            out: ControllerOutput {
                omega_cmd: omega,
                mass_signal: initial_mass_signal,
                mass_filtered: initial_mass_signal,
                mass_used: initial_mass_signal,
                omega_law: omega,
            },
            config,
            law,
        })
    }

    /// Feed the foundation's vertical force into the estimate (see [`ForceMassEstimate::observe`]).
    pub fn observe_foundation_force(&mut self, fy: f64, dt: f64) {
        self.force_estimate.observe(fy, dt);
    }

    /// The estimate of the feed mass from the foundation force.
    pub fn force_estimate(&self) -> &ForceMassEstimate {
        &self.force_estimate
    }

    /// One controller sample at time `t` with the true feed mass `true_mass`; returns ω_ss.
    pub fn sample(&mut self, t: f64, true_mass: f64) -> f64 {
        let period = self.config.period;
        let signal = match self.config.mass_source {
            MassSource::Measured => true_mass + self.config.measurement_noise * self.noise.normal(),
            MassSource::FoundationForce => self.force_estimate.mass(),
        };
        let filtered = self.mass_filter.update(signal, period);
        self.mass_used = dead_zone(self.mass_used, filtered, self.config.dead_zone);
        let (d, v) = self.config.setpoint(t);
        // Setpoints were checked at construction, so the law can always answer.
        let omega_law = self
            .law
            .omega(d, v, self.mass_used, self.config.method)
            .unwrap_or(self.out.omega_cmd);
        let omega_cmd = rate_limit(
            self.out.omega_cmd,
            omega_law,
            self.config.rate_limit * period,
        );
        self.out = ControllerOutput {
            omega_cmd,
            mass_signal: signal,
            mass_filtered: filtered,
            mass_used: self.mass_used,
            omega_law,
        };
        omega_cmd
    }
}
