//! The CPU engine at SIMD width: lane groups of instances stepped side by side through the
//! model's one generic implicit step (`model::lane`), each lane running the protocol of
//! [`super::cpu::run_instance`] with its own steady-state detection, statistics and divergence
//! test, and a finished lane refilled from the queue at once (so that a settled instance does not
//! idle its lane while the others average).
//!
//! Each lane computes exactly what the scalar reference computes for its instance (the same
//! operations in the same order, lane by lane), so the results are bit-identical to
//! `run_instance`'s; `tests/it/cpu_lanes.rs` checks it.

use super::protocol::{has_diverged, RunSpec, CHECK_EVERY};
use super::stats::{Sample, SettleDetector, Stats, StatsAccumulator};
use crate::linear::sampler::Perturbation;
use crate::linear::warm_start::initial_state;
use crate::model::body::{BodyState, F1, F2, PHI, X, Y};
use crate::model::conveyor::wrap_angle;
use crate::model::feed::FeedState;
use crate::model::lane::Lane;
use crate::model::{Conveyor, DriveInput, Params, State};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// One instance of a batch: its parameters, operating point and protocol, and initial phase.
#[derive(Debug, Clone, PartialEq)]
pub struct CpuJob {
    pub params: Params,
    pub spec: RunSpec,
    pub phi0: f64,
    /// The `perturbed` sampler's draws for this run (`linear::sampler`), if any.
    pub perturbation: Option<Perturbation>,
}

/// The protocol's bookkeeping of one lane's instance (what `run_instance` keeps in locals).
struct LaneRun {
    job: usize,
    step: u64,
    settle_end: u64,
    n_total: u64,
    window: u64,
    acc: StatsAccumulator,
    detector: SettleDetector,
    gravity: f64,
    spec: RunSpec,
}

/// One lane's instance, ready to run: its constants, initial state, input and bookkeeping.
struct Loaded {
    conveyor: Conveyor,
    state: State,
    run: LaneRun,
}

fn load(jobs: &[CpuJob], j: usize) -> Loaded {
    let job = &jobs[j];
    let spec = job.spec;
    let conveyor = Conveyor::new(&job.params);
    let state = initial_state(
        &job.params,
        spec.timing.start,
        spec.omega_ss,
        job.phi0,
        job.perturbation.as_ref(),
    );
    let window = spec.timing.settle_window_steps();
    Loaded {
        conveyor,
        state,
        run: LaneRun {
            job: j,
            step: 0,
            settle_end: spec.timing.settle_steps(),
            n_total: spec.timing.total_steps(),
            window,
            acc: StatsAccumulator::with_averaging(
                spec.timing.average_steps(),
                &spec.timing.averaging,
                spec.timing.dt,
            ),
            detector: SettleDetector::new(window, spec.steady_tol),
            gravity: job.params.gravity,
            spec,
        },
    }
}

/// The protocol's end of a run (as `run_instance`'s).
fn finish(run: LaneRun, diverged: bool) -> Stats {
    if diverged {
        return Stats::diverged();
    }
    let mut stats = run.acc.finish(run.gravity, run.spec.settle_tol);
    let dt = run.spec.timing.dt;
    stats.set_times(run.settle_end as f64 * dt, run.acc.count as f64 * dt);
    stats
}

/// Lane `i` of a lane group's state as one instance's.
pub fn lane_state<L: Lane>(s: &State<L>, i: usize) -> State {
    let v = |x: &[L]| x.iter().map(|x| x.lane(i)).collect::<Vec<f64>>();
    State {
        body: BodyState {
            q: std::array::from_fn(|k| s.body.q[k].lane(i)),
            v: std::array::from_fn(|k| s.body.v[k].lane(i)),
        },
        feed: FeedState {
            eta: v(&s.feed.eta),
            eta_dot: v(&s.feed.eta_dot),
            xi: v(&s.feed.xi),
            xi_dot: v(&s.feed.xi_dot),
            reaction: std::array::from_fn(|k| s.feed.reaction[k].lane(i)),
        },
    }
}

/// Lane `i` of a lane group's state becomes `t`.
pub fn set_lane_state<L: Lane>(s: &mut State<L>, i: usize, t: &State) {
    for k in 0..6 {
        s.body.q[k].set_lane(i, t.body.q[k]);
        s.body.v[k].set_lane(i, t.body.v[k]);
    }
    let set = |x: &mut [L], y: &[f64]| {
        for (a, &b) in x.iter_mut().zip(y) {
            a.set_lane(i, b);
        }
    };
    set(&mut s.feed.eta, &t.feed.eta);
    set(&mut s.feed.eta_dot, &t.feed.eta_dot);
    set(&mut s.feed.xi, &t.feed.xi);
    set(&mut s.feed.xi_dot, &t.feed.xi_dot);
    for k in 0..3 {
        s.feed.reaction[k].set_lane(i, t.feed.reaction[k]);
    }
}

/// Every lane `t`.
pub fn splat_state<L: Lane>(t: &State) -> State<L> {
    let v = |x: &[f64]| x.iter().map(|&x| L::splat(x)).collect::<Vec<L>>();
    State {
        body: BodyState {
            q: t.body.q.map(L::splat),
            v: t.body.v.map(L::splat),
        },
        feed: FeedState {
            eta: v(&t.feed.eta),
            eta_dot: v(&t.feed.eta_dot),
            xi: v(&t.feed.xi),
            xi_dot: v(&t.feed.xi_dot),
            reaction: t.feed.reaction.map(L::splat),
        },
    }
}

/// The jobs a lane group may hold together: the same step and everything the generic step
/// branches on for the whole group (drive, contact law, feed shape, feed present, implicit
/// dashpot, skip tolerance). Jobs with another scheme or the prescribed drive have no key: the
/// scalar reference runs them.
#[derive(Debug, Clone, PartialEq)]
pub struct GroupKey {
    dt: u64,
    drive: crate::model::DriveKind,
    law: crate::model::ContactLaw,
    columns: usize,
    layers: usize,
    has_feed: bool,
    dashpot: bool,
    skip_tolerance: u64,
}

impl GroupKey {
    pub fn of(job: &CpuJob) -> Option<GroupKey> {
        use crate::model::{DriveKind, Scheme};
        if job.spec.timing.scheme != Scheme::Implicit
            || job.params.motor.drive == DriveKind::Prescribed
        {
            return None;
        }
        let c = Conveyor::new(&job.params);
        Some(GroupKey {
            dt: job.spec.timing.dt.to_bits(),
            drive: c.drive,
            law: c.feed.law,
            columns: c.feed.columns,
            layers: c.feed.layers,
            has_feed: c.has_feed(),
            dashpot: c.feed.implicit_dashpot(),
            skip_tolerance: c.skip_tolerance.to_bits(),
        })
    }
}

/// What a worker shares with the others: the jobs of one group, the queue's cursor, the results
/// and the progress callback.
pub(crate) struct Queue<'a> {
    pub jobs: &'a [CpuJob],
    pub order: &'a [usize],
    pub cursor: AtomicUsize,
    pub results: &'a Mutex<Vec<Option<Stats>>>,
    pub progress: Option<&'a (dyn Fn(u64) + Sync)>,
}

impl Queue<'_> {
    fn next(&self) -> Option<usize> {
        let k = self.cursor.fetch_add(1, Ordering::Relaxed);
        self.order.get(k).copied()
    }

    /// The next job with at least one step, loaded; jobs without steps finish on the way (as
    /// `run_instance`'s empty loop).
    fn next_loaded(&self) -> Option<Loaded> {
        while let Some(j) = self.next() {
            let l = load(self.jobs, j);
            if l.run.n_total == 0 {
                self.done(l.run, false);
            } else {
                return Some(l);
            }
        }
        None
    }

    fn is_empty(&self) -> bool {
        self.cursor.load(Ordering::Relaxed) >= self.order.len()
    }

    fn done(&self, run: LaneRun, diverged: bool) {
        let steps = run.spec.timing.total_steps();
        let job = run.job;
        let stats = finish(run, diverged);
        self.results.lock().unwrap()[job] = Some(stats);
        if let Some(p) = self.progress {
            p(steps);
        }
    }
}

/// One worker: a lane group of `L::LANES` lanes (at most `fill` filled at the start) pulling jobs
/// from `queue` until it is empty and every lane has finished. Once the queue is empty and only
/// one lane is left, that lane goes on at scalar width (`switch_to_scalar`).
///
/// A lane group pays for the union of its lanes' contact work: a column's active-set passes run
/// while any lane has that column in contact, until the last lane's set has settled, and the
/// second body–feed pass whenever any lane needs it. Lanes whose troughs move in phase touch
/// and leave the trough at the same steps, so a new instance does not start at once in a freed
/// lane: it waits (the lane repeating a running lane meanwhile, which costs no extra solver
/// work) until a running lane's rotor angle φ passes the new instance's initial φ, at most
/// [`MAX_ALIGN_PERIODS`] periods of its drive. The instance's own steps are unchanged (its
/// trajectory depends on its initial state only), so its results stay bit-identical.
#[inline(always)]
pub(crate) fn work<L: Lane>(queue: &Queue, fill: usize, switch_to_scalar: bool, align: bool) {
    let mut runs: Vec<Option<LaneRun>> = (0..L::LANES).map(|_| None).collect();
    // Loaded instances waiting for their lane's start, with the group steps waited so far.
    let mut pending: Vec<Option<(Loaded, u64)>> = (0..L::LANES).map(|_| None).collect();
    let Some(l) = queue.next_loaded() else {
        return;
    };
    // Every lane starts as a copy of the first instance; the others wait in `pending`.
    let mut conveyor = Conveyor::<L>::splat(&l.conveyor);
    let mut state = splat_state::<L>(&l.state);
    let mut input = DriveInput::<L>::splat(DriveInput::constant(l.run.spec.omega_ss));
    let dt_scalar = l.run.spec.timing.dt;
    runs[0] = Some(l.run);
    for slot in pending.iter_mut().take(fill.clamp(1, L::LANES)).skip(1) {
        let Some(l) = queue.next_loaded() else { break };
        *slot = Some((l, 0));
    }
    // Lanes without an instance repeat a running lane's (any finite work will do; a copy
    // costs no extra solver passes).
    let copy_into_idle = |runs: &[Option<LaneRun>],
                          conveyor: &mut Conveyor<L>,
                          state: &mut State<L>,
                          input: &mut DriveInput<L>| {
        let Some(src) = runs.iter().position(|r| r.is_some()) else {
            return;
        };
        let (c, s) = (lane_conveyor(conveyor, src), lane_state(state, src));
        for i in 0..L::LANES {
            if runs[i].is_none() {
                conveyor.set_lane(i, &c);
                set_lane_state(state, i, &s);
                input.omega_ss.set_lane(i, input.omega_ss.lane(src));
                input
                    .omega_ss_next
                    .set_lane(i, input.omega_ss_next.lane(src));
            }
        }
    };
    let dt = L::splat(dt_scalar);
    let mut scratch = conveyor.scratch();
    loop {
        if pending.iter().any(Option::is_some) {
            let started = start_aligned(
                &mut runs,
                &mut pending,
                &mut conveyor,
                &mut state,
                &mut input,
                dt_scalar,
                align,
            );
            if started {
                copy_into_idle(&runs, &mut conveyor, &mut state, &mut input);
            }
        }
        let active = runs.iter().filter(|r| r.is_some()).count();
        if active == 0 {
            return;
        }
        let waiting = pending.iter().any(Option::is_some);
        if switch_to_scalar && L::LANES > 1 && active == 1 && !waiting && queue.is_empty() {
            let i = runs.iter().position(|r| r.is_some()).unwrap();
            let run = runs[i].take().unwrap();
            let c = lane_conveyor(&conveyor, i);
            let s = lane_state(&state, i);
            let input = DriveInput::constant(input.omega_ss.lane(i));
            return continue_scalar(queue, c, s, input, run);
        }
        conveyor.step_implicit(&mut state, &mut scratch, dt, input);
        wrap_angle(&mut state.body.q[PHI]);
        let feed_velocity = conveyor.feed_mean_velocity(&state);
        let foundation = conveyor.body.foundation_force(&state.body);
        let mut finished = false;
        for i in 0..L::LANES {
            let Some(run) = runs[i].as_mut() else {
                continue;
            };
            run.step += 1;
            let step = run.step;
            let b = &state.body;
            let sample = Sample {
                feed_velocity: feed_velocity.lane(i),
                x: b.q[X].lane(i),
                y: b.q[Y].lane(i),
                f1: b.q[F1].lane(i),
                f2: b.q[F2].lane(i),
                phidot: b.v[PHI].lane(i),
                phi: b.q[PHI].lane(i),
                foundation: [foundation[0].lane(i), foundation[1].lane(i)],
            };
            if step > run.settle_end {
                run.acc.push(&sample);
                if run.acc.target_met {
                    run.n_total = step;
                }
            } else if run.window > 0 && run.detector.push(&sample) && step < run.settle_end {
                run.settle_end = step;
                run.n_total = step + run.spec.timing.average_steps();
            }
            let check = step % CHECK_EVERY == 0 || step == run.n_total;
            let outcome = if check {
                let diverged = has_diverged(&lane_state(&state, i));
                if diverged {
                    Some(true)
                } else if step == run.n_total {
                    Some(false)
                } else {
                    None
                }
            } else {
                None
            };
            if let Some(diverged) = outcome {
                let run = runs[i].take().unwrap();
                queue.done(run, diverged);
                // The lane's next instance waits for its start in phase.
                if let Some(l) = queue.next_loaded() {
                    pending[i] = Some((l, 0));
                }
                finished = true;
            }
        }
        if finished {
            copy_into_idle(&runs, &mut conveyor, &mut state, &mut input);
        }
        for (_, waited) in pending.iter_mut().flatten() {
            *waited += 1;
        }
    }
}

/// The longest a loaded instance waits for its start in phase with a running lane, in periods
/// of its drive (2π/ω_ss): one period always holds a step in phase; the bound covers a running
/// lane whose rotor is slower (spinning up from rest).
pub const MAX_ALIGN_PERIODS: f64 = 1.5;

/// Start every pending instance whose initial rotor angle a running lane's angle has just
/// passed (within that lane's advance over one step), or that has waited its longest; with no
/// lane running, the first pending instance starts at once; with `align` false, every pending
/// instance starts at once (the engine before the alignment, for measuring). Returns whether
/// any started.
fn start_aligned<L: Lane>(
    runs: &mut [Option<LaneRun>],
    pending: &mut [Option<(Loaded, u64)>],
    conveyor: &mut Conveyor<L>,
    state: &mut State<L>,
    input: &mut DriveInput<L>,
    dt: f64,
    align: bool,
) -> bool {
    use std::f64::consts::TAU;
    let mut started = false;
    for i in 0..L::LANES {
        let Some((l, waited)) = pending[i].as_ref() else {
            continue;
        };
        let reference = runs.iter().position(|r| r.is_some());
        let start = match reference {
            None => true,
            Some(r) => {
                let phi_ref = state.body.q[PHI].lane(r);
                let advance = state.body.v[PHI].lane(r).abs() * dt;
                let behind = (phi_ref - l.state.body.q[PHI]).rem_euclid(TAU);
                // No bound without a drive frequency: start at once.
                let longest = MAX_ALIGN_PERIODS * TAU / (l.run.spec.omega_ss.abs() * dt);
                let longest = if longest.is_finite() { longest } else { 0.0 };
                let longest = if align { longest } else { 0.0 };
                behind < advance || *waited as f64 >= longest
            }
        };
        if start {
            let (l, _) = pending[i].take().unwrap();
            conveyor.set_lane(i, &l.conveyor);
            set_lane_state(state, i, &l.state);
            input.omega_ss.set_lane(i, l.run.spec.omega_ss);
            input.omega_ss_next.set_lane(i, l.run.spec.omega_ss);
            runs[i] = Some(l.run);
            started = true;
        }
    }
    started
}

/// The rest of one lane's instance at scalar width (the tail of a worker's queue).
fn continue_scalar(
    queue: &Queue,
    conveyor: Conveyor,
    s: State,
    input: DriveInput,
    mut run: LaneRun,
) {
    let mut state = s;
    let dt = run.spec.timing.dt;
    let mut scratch = conveyor.scratch();
    loop {
        conveyor.step_implicit(&mut state, &mut scratch, dt, input);
        wrap_angle(&mut state.body.q[PHI]);
        run.step += 1;
        let step = run.step;
        let sample = super::cpu::sample(&conveyor, &state);
        if step > run.settle_end {
            run.acc.push(&sample);
            if run.acc.target_met {
                run.n_total = step;
            }
        } else if run.window > 0 && run.detector.push(&sample) && step < run.settle_end {
            run.settle_end = step;
            run.n_total = step + run.spec.timing.average_steps();
        }
        if (step.is_multiple_of(CHECK_EVERY) || step == run.n_total) && has_diverged(&state) {
            return queue.done(run, true);
        }
        if step == run.n_total {
            return queue.done(run, false);
        }
    }
}

/// Lane `i` of a lane group's constants as one instance's.
fn lane_conveyor<L: Lane>(c: &Conveyor<L>, i: usize) -> Conveyor {
    use crate::model::body::BodyConsts;
    use crate::model::eliminators::EliminatorConsts;
    use crate::model::feed::FeedConsts;
    use crate::model::motor::MotorConsts;
    let (b, e, f) = (&c.body, &c.body.elim, &c.feed);
    Conveyor {
        body: BodyConsts {
            total_mass: b.total_mass.lane(i),
            unbalance: b.unbalance.lane(i),
            rotor_inertia: b.rotor_inertia.lane(i),
            body_inertia: b.body_inertia.lane(i),
            k_x: b.k_x.lane(i),
            k_y: b.k_y.lane(i),
            b_x: b.b_x.lane(i),
            b_y: b.b_y.lane(i),
            l1: b.l1.lane(i),
            l2: b.l2.lane(i),
            hitch: b.hitch.lane(i),
            trough_height: b.trough_height.lane(i),
            elim: EliminatorConsts {
                m1: e.m1.lane(i),
                m2: e.m2.lane(i),
                k_f1: e.k_f1.lane(i),
                k_f2: e.k_f2.lane(i),
                b_f1: e.b_f1.lane(i),
                b_f2: e.b_f2.lane(i),
                c1: e.c1.lane(i),
                s1: e.s1.lane(i),
                c2: e.c2.lane(i),
                s2: e.s2.lane(i),
            },
            prescribed: b.prescribed,
        },
        motor: MotorConsts {
            breakover_torque: c.motor.breakover_torque.lane(i),
            breakover_slip: c.motor.breakover_slip.lane(i),
        },
        feed: FeedConsts {
            law: f.law,
            columns: f.columns,
            layers: f.layers,
            layer_mass: f.layer_mass.lane(i),
            stiffness: f.stiffness.lane(i),
            exponent: f.exponent.lane(i),
            restitution_sq: f.restitution_sq.lane(i),
            damping: f.damping.lane(i),
            friction: f.friction.lane(i),
            gravity: f.gravity.lane(i),
            arms: f.arms.iter().map(|a| a.lane(i)).collect(),
            trough_height: f.trough_height.lane(i),
        },
        drive: c.drive,
        vibration: c.vibration,
        skip_tolerance: c.skip_tolerance,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::protocol::Timing;
    use crate::linear::warm_start::Start;
    use crate::model::lane::F64x4a;
    use crate::model::Scheme;
    use std::f64::consts::TAU;

    const DT: f64 = 3.2e-5;

    fn jobs() -> Vec<CpuJob> {
        let timing = Timing {
            dt: DT,
            t_settle: 1.0,
            t_average: 0.1,
            scheme: Scheme::Implicit,
            start: Start::Warm,
            settle_window: 0.0,
            averaging: Default::default(),
        };
        [0.0, 2.0]
            .iter()
            .map(|&phi0| CpuJob {
                params: Params::default(),
                spec: RunSpec::new(133.2, timing),
                phi0,
                perturbation: None,
            })
            .collect()
    }

    /// A group whose lane 0 runs job `running` with its rotor at `phi`, lanes 1–3 repeating it,
    /// and job `waiting` pending in lane 1 after `waited` steps.
    fn group(
        jobs: &[CpuJob],
        (running, waiting): (usize, usize),
        phi: f64,
        waited: u64,
    ) -> (
        Vec<Option<LaneRun>>,
        Vec<Option<(Loaded, u64)>>,
        Conveyor<F64x4a>,
        State<F64x4a>,
        DriveInput<F64x4a>,
    ) {
        let l0 = load(jobs, running);
        let l1 = load(jobs, waiting);
        assert_eq!(l1.state.body.q[PHI], jobs[waiting].phi0);
        let c = Conveyor::splat(&l0.conveyor);
        let mut s: State<F64x4a> = splat_state(&l0.state);
        s.body.q[PHI] = F64x4a::splat(phi);
        let input = DriveInput::splat(DriveInput::constant(133.2));
        let runs = vec![Some(l0.run), None, None, None];
        let pending = vec![None, Some((l1, waited)), None, None];
        (runs, pending, c, s, input)
    }

    #[test]
    fn a_pending_instance_starts_when_a_running_lane_s_angle_passes_its_own() {
        let jobs = jobs();
        // Below the warm start's φ̇ (the motor's slip), so within the reference's advance.
        let advance = 133.0 * DT;
        // (running job, pending job, the running lane's φ, whether the pending one starts): job
        // 1 starts at φ = 2, job 0 at φ = 0 (across the wrap at 2π).
        let cases = [
            (0, 1, 2.0 - 0.1 * advance, false),
            (0, 1, 2.0 + TAU / 2.0, false),
            (0, 1, 2.0 + 2.0 * advance, false),
            (0, 1, 2.0 + 0.5 * advance, true),
            (0, 1, 2.0 + 0.9 * advance, true),
            (1, 0, TAU - 0.5 * advance, false),
            (1, 0, 0.5 * advance, true),
        ];
        for (running, waiting, phi, starts) in cases {
            let (mut runs, mut pending, mut c, mut s, mut input) =
                group(&jobs, (running, waiting), phi, 0);
            let started = start_aligned(
                &mut runs,
                &mut pending,
                &mut c,
                &mut s,
                &mut input,
                DT,
                true,
            );
            assert_eq!(started, starts, "job {waiting} at the running φ = {phi}");
            assert_eq!(runs[1].is_some(), starts);
            assert_eq!(pending[1].is_none(), starts);
            // Lane 0 is untouched.
            assert_eq!(s.body.q[PHI].lane(0), phi);
            if starts {
                // The lane holds the instance's own constants, state and drive.
                assert_eq!(runs[1].as_ref().map(|r| r.job), Some(waiting));
                let want = load(&jobs, waiting).state;
                assert_eq!(lane_state(&s, 1).flatten(), want.flatten());
                assert_eq!(input.omega_ss.lane(1), 133.2);
            }
        }
    }

    #[test]
    fn a_pending_instance_waits_at_most_its_bound_and_not_at_all_unaligned_or_alone() {
        let jobs = jobs();
        let longest = MAX_ALIGN_PERIODS * TAU / (133.2 * DT);
        let out_of_phase = 2.0 + TAU / 2.0;
        let start = |waited: u64, align: bool, lane0_running: bool| {
            let (mut runs, mut pending, mut c, mut s, mut input) =
                group(&jobs, (0, 1), out_of_phase, waited);
            if !lane0_running {
                runs[0] = None;
            }
            start_aligned(
                &mut runs,
                &mut pending,
                &mut c,
                &mut s,
                &mut input,
                DT,
                align,
            )
        };
        assert!(!start(longest.floor() as u64, true, true));
        assert!(start(longest.ceil() as u64, true, true));
        assert!(start(0, false, true), "without alignment: at once");
        assert!(start(0, true, false), "no lane running: at once");
    }
}
