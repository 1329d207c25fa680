//! The time-varying run of a scenario on the CPU reference integrator: ω_ss from the open-loop
//! schedule or the feed-forward controller, the scheduled feed-mass steps (`apply_feed_mass`),
//! the divergence check, and the recorded time series (`Record`, one row of series.csv).
//!
//! A feed-mass step is modelled in one place, [`apply_feed_mass`]: every layer's mass changes at
//! once and every layer keeps its position and velocity (feed poured in already moving with the
//! bed, spread evenly over all layers). The contacts then find their new static penetration.

use super::file::{Input, Scenario};
use crate::control::controller::{
    ControllerError, FeedForwardController, FirstOrderFilter, ForceMassEstimate,
    DEFAULT_FORCE_FILTER_TAU,
};
use crate::engine::protocol::{has_diverged, CHECK_EVERY};
use crate::model::body::{F1, F2, PHI, X, Y};
use crate::model::{Conveyor, DriveInput, Params, State};
use serde::Serialize;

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
pub fn run(sc: &Scenario, progress: &dyn Fn(u64)) -> Result<ScenarioRun, ControllerError> {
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
    // The recorded mass from the foundation force is the controller's own estimate (the one a
    // `foundation-force` controller acts on) and, open-loop, this one at the default filter.
    let mut force_estimate = ForceMassEstimate::new(DEFAULT_FORCE_FILTER_TAU, mass_now, g);
    let mut velocity_filter = FirstOrderFilter::new(sc.velocity_filter_tau, 0.0);
    let report_every = 100_000u64;
    let hold = DriveInput::constant(omega0);
    let after_step = |c: &Conveyor,
                      s: &State,
                      ff: &mut ForceMassEstimate,
                      vf: &mut FirstOrderFilter,
                      ctl: &mut Option<FeedForwardController>| {
        let fy = c.body.foundation_force(&s.body)[1];
        match ctl.as_mut() {
            Some(ctl) => ctl.observe_foundation_force(fy, dt),
            None => ff.observe(fy, dt),
        }
        vf.update(c.feed_mean_velocity(s), dt)
    };
    let n_warm = sc.warmup_steps();
    for i in 1..=n_warm {
        conveyor.step(sc.scheme, &mut state, &mut scratch, dt, hold);
        after_step(
            &conveyor,
            &state,
            &mut force_estimate,
            &mut velocity_filter,
            &mut controller,
        );
        if i % CHECK_EVERY == 0 && has_diverged(&state) {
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
                ff: &ForceMassEstimate| {
        let (f_s2, f_f2) = force_components(c, s);
        let b = &s.body;
        let (measured, used, from_force) = match ctl {
            Some(k) => (
                k.out.mass_signal,
                k.out.mass_used,
                k.force_estimate().mass(),
            ),
            None => (mass, f64::NAN, ff.mass()),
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
            mass_from_force: from_force,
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
        &force_estimate,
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
                    ctl.sample(t_prev, mass_now);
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
            &mut force_estimate,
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
                &force_estimate,
            ));
            interval_sum = 0.0;
            interval_n = 0;
        }
        if i % CHECK_EVERY == 0 && has_diverged(&state) {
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
