//! The CPU reference integrator: runs one instance through the measuring protocol of MODEL.md §6
//! (settle, then average) in f64 with a fixed step, and runs replicas and batches on all cores.

use super::stats::{Sample, SettleDetector, Stats, StatsAccumulator};
use crate::linear::warm_start::initial_state;
use crate::model::body::{F1, F2, PHI, X, Y};
use crate::model::{Conveyor, DriveInput, Params, State};
use rayon::prelude::*;

// The protocol's definitions moved to `engine::protocol`; re-exported so that every
// `engine::cpu::…` path keeps working.
pub use super::protocol::{
    default_dt, has_diverged, replica_phase, RunSpec, Timing, CHECK_EVERY, DEFAULT_DT_IMPLICIT,
    DEFAULT_SETTLE_WINDOW, DEFAULT_T_AVERAGE, DEFAULT_T_SETTLE, FEED_BOUND, MAX_STEPS_PER_INSTANCE,
    RUNAWAY_DISPLACEMENT,
};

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
