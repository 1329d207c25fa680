//! The CPU reference integrator: runs one instance through the measuring protocol of MODEL.md §6
//! (settle, then average) in f64 with a fixed step, and runs replicas and batches on all cores
//! (batches in lane groups, several instances per instruction stream: [`run_batch`]).

use super::stats::{Sample, SettleDetector, Stats, StatsAccumulator};
use crate::linear::sampler::Perturbation;
use crate::linear::warm_start::initial_state;
use crate::model::body::{F1, F2, PHI, X, Y};
use crate::model::{Conveyor, DriveInput, Params, State};
use rayon::prelude::*;
use std::sync::atomic::AtomicUsize;
use std::sync::Mutex;

pub use super::lanes::CpuJob;
use super::lanes::{work, GroupKey, Queue};
use crate::model::lane::{F32x8, F64x4, F64x4a, Lane};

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
        phi: s.body.q[PHI],
        foundation: conveyor.body.foundation_force(&s.body),
    }
}

/// Run one instance from its initial state; `observe(step, t, state)` is called after every step
/// (for time series); statistics are accumulated over the averaging window.
pub fn run_instance(
    params: &Params,
    spec: &RunSpec,
    phi0: f64,
    observe: Option<&mut dyn FnMut(u64, f64, &Conveyor, &State)>,
) -> Stats {
    run_instance_from(params, spec, phi0, None, observe)
}

/// [`run_instance`] from the start of an ensemble's run: rotor angle `phi0` and, for the
/// `perturbed` sampler, its draws.
pub fn run_instance_from(
    params: &Params,
    spec: &RunSpec,
    phi0: f64,
    perturbation: Option<&Perturbation>,
    mut observe: Option<&mut dyn FnMut(u64, f64, &Conveyor, &State)>,
) -> Stats {
    let conveyor = Conveyor::new(params);
    let mut state = initial_state(params, spec.timing.start, spec.omega_ss, phi0, perturbation);
    let mut scratch = conveyor.scratch();
    let dt = spec.timing.dt;
    let n_settle = spec.timing.settle_steps();
    let mut acc =
        StatsAccumulator::with_averaging(spec.timing.average_steps(), &spec.timing.averaging, dt);
    let input = DriveInput::constant(spec.omega_ss);
    let window = spec.timing.settle_window_steps();
    let mut detector = SettleDetector::new(window, spec.steady_tol);
    // Averaging starts after `settle_end` steps: the cap, or the end of the first steady window.
    let mut settle_end = n_settle;
    let mut n_total = spec.timing.total_steps();
    // The range is the cap; a detected steady state moves `n_total` earlier and the `break`
    // below ends the loop there.
    #[allow(clippy::mut_range_bound)]
    for step in 1..=n_total {
        conveyor.step(spec.timing.scheme, &mut state, &mut scratch, dt, input);
        if step > settle_end {
            acc.push(&sample(&conveyor, &state));
            if acc.target_met {
                // The precision target ended the window here.
                n_total = step;
            }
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
    stats.set_times(settle_end as f64 * dt, acc.count as f64 * dt);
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

/// Instances per lane group of [`run_batch`] on this CPU: 4 (f64x4), on every x86-64 and other
/// CPU alike (where the build does not target AVX, an f64x4 is two SSE2/NEON registers: the
/// four lanes still break the step's serial dependency chains).
pub fn default_lanes() -> usize {
    F64x4::LANES
}

/// Run `jobs` on all cores (rayon's pool) and return their statistics in input order, each
/// bit-identical to `run_instance(&job.params, &job.spec, job.phi0, None)` (`tests/it/cpu_lanes.rs`).
///
/// Jobs of the implicit scheme (the default) run in lane groups of [`default_lanes`] instances
/// stepped side by side through the model's one generic step; a lane whose instance finishes
/// (averaging done after its detected steady state, or diverged) takes the next job from the
/// queue at once. Jobs that cannot share a group with others (another scheme, the prescribed
/// drive) run one per task through `run_instance`; groups are formed of jobs with the same time
/// step, drive, contact law, feed shape (see `engine::lanes::GroupKey`).
///
/// `progress`, if given, is called once per finished instance with its protocol's step count
/// `spec.timing.total_steps()` (what the study's progress bar counts per instance), from any
/// worker thread.
pub fn run_batch(jobs: &[CpuJob], progress: Option<&(dyn Fn(u64) + Sync)>) -> Vec<Stats> {
    run_batch_lanes(jobs, default_lanes(), progress)
}

/// [`run_batch`] with a lane width: 1 (the scalar reference, one instance per task) or 4.
pub fn run_batch_lanes(
    jobs: &[CpuJob],
    lanes: usize,
    progress: Option<&(dyn Fn(u64) + Sync)>,
) -> Vec<Stats> {
    assert!(lanes == 1 || lanes == 4, "lane width 1 or 4, not {lanes}");
    let width = if lanes == 1 {
        Width::Scalar
    } else {
        Width::F64x4
    };
    run_batch_width(jobs, width, progress)
}

/// Instances per lane group of [`run_batch_f32`].
pub const F32_LANES: usize = F32x8::LANES;

/// [`run_batch`] in f32, the opt-in reduced precision (`vibromap bench --backend cpu
/// --precision f32`): the implicit scheme's lane groups hold eight instances of f32
/// (`model::lane::F32x8`, one AVX2 register), each lane in f32 to its end (no scalar tail).
/// Unlike the f64 lanes these do **not** equal the reference bit for bit: a bouncing feed's
/// trajectories separate, and the statistics agree within `vibromap check`'s f32 tolerance
/// (docs/VALIDATION.md, "CPU f32 lanes"; `tests/it/cpu_lanes.rs` asserts it on the quick study).
/// Jobs that no lane group can hold (another scheme, the prescribed drive) run through the
/// f64 reference, as in [`run_batch`].
pub fn run_batch_f32(jobs: &[CpuJob], progress: Option<&(dyn Fn(u64) + Sync)>) -> Vec<Stats> {
    run_batch_width(jobs, Width::F32x8, progress)
}

/// What a batch's lane groups compute in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Width {
    /// One instance per task, the reference.
    Scalar,
    /// Four f64 lanes, bit-identical to the reference.
    F64x4,
    /// Eight f32 lanes.
    F32x8,
}

impl Width {
    fn lanes(self) -> usize {
        match self {
            Width::Scalar => 1,
            Width::F64x4 => F64x4::LANES,
            Width::F32x8 => F32x8::LANES,
        }
    }
}

fn run_batch_width(
    jobs: &[CpuJob],
    width: Width,
    progress: Option<&(dyn Fn(u64) + Sync)>,
) -> Vec<Stats> {
    let lanes = width.lanes();
    let results = Mutex::new(vec![None; jobs.len()]);
    let mut scalar = Vec::new();
    let mut groups: Vec<(GroupKey, Vec<usize>)> = Vec::new();
    for (j, job) in jobs.iter().enumerate() {
        match (lanes > 1).then(|| GroupKey::of(job)).flatten() {
            None => scalar.push(j),
            Some(key) => match groups.iter_mut().find(|(k, _)| *k == key) {
                Some((_, v)) => v.push(j),
                None => groups.push((key, vec![j])),
            },
        }
    }
    scalar.par_iter().for_each(|&j| {
        let job = &jobs[j];
        let s = run_instance(&job.params, &job.spec, job.phi0, None);
        if let Some(p) = progress {
            p(job.spec.timing.total_steps());
        }
        results.lock().unwrap()[j] = Some(s);
    });
    // A freed lane's next instance starts in phase with the running lanes (`engine::lanes::work`);
    // `VIBROMAP_NO_ALIGN` set in the environment starts it at once (for measuring).
    let align = std::env::var_os("VIBROMAP_NO_ALIGN").is_none();
    // A group's queue in drive-frequency order (stable: the input order within one ω): lanes
    // driven at one ω keep one period, so lanes started in phase stay near it and touch the
    // trough at nearly the same steps, where neighbours in ω drift apart by Δω t (a lane group
    // pays for the union of its lanes' contact work; BENCHMARKS.md, issue 22 round 5).
    // `VIBROMAP_INPUT_ORDER` set in the environment keeps the input order (for measuring).
    if std::env::var_os("VIBROMAP_INPUT_ORDER").is_none() {
        for (_, order) in groups.iter_mut() {
            order.sort_by(|&a, &b| jobs[a].spec.omega_ss.total_cmp(&jobs[b].spec.omega_ss));
        }
    }
    for (_, order) in &groups {
        let threads = rayon::current_num_threads().max(1);
        // Spread a short queue over the threads before filling any group.
        let fill = order.len().div_ceil(threads).clamp(1, lanes);
        let workers = order.len().div_ceil(fill).min(threads);
        let queue = Queue {
            jobs,
            order,
            cursor: AtomicUsize::new(0),
            results: &results,
            progress,
        };
        rayon::scope(|sc| {
            for _ in 0..workers {
                sc.spawn(|_| match width {
                    Width::F32x8 => work_f32x8(&queue, fill, align),
                    _ => work_f64x4(&queue, fill, align),
                });
            }
        });
    }
    results
        .into_inner()
        .unwrap()
        .into_iter()
        .map(|s| s.expect("every job ran"))
        .collect()
}

/// One lane-group worker of four f64 lanes, the instructions chosen by the CPU at run time:
/// `wide`'s f64x4 picks its instructions when the crate is compiled (two SSE2 registers for the
/// default x86-64 target), so where the CPU has AVX2 the worker runs a second copy, compiled for
/// AVX2, of the same generic step over [`F64x4a`] (four f64 in an array, every operation lane by
/// lane: the compiler's vectoriser makes one 256-bit instruction of each). Both compute the same
/// IEEE operations lane by lane (no contraction into FMA), so the results are the same bit for
/// bit. `VIBROMAP_NO_AVX2` set in the environment keeps the portable copy (for measuring).
fn work_f64x4(queue: &Queue, fill: usize, align: bool) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") && std::env::var_os("VIBROMAP_NO_AVX2").is_none() {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { work_f64x4_avx2(queue, fill, align) };
        }
    }
    work::<F64x4>(queue, fill, true, align)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn work_f64x4_avx2(queue: &Queue, fill: usize, align: bool) {
    work::<F64x4a>(queue, fill, true, align)
}

/// One lane-group worker of eight f32 lanes, the AVX2 copy where the CPU has AVX2 (as
/// [`work_f64x4`]; `VIBROMAP_NO_AVX2` keeps the portable copy). Its last instance stays in its
/// f32 lanes (no scalar tail), so that every instance of an f32 batch is computed in f32 alone.
fn work_f32x8(queue: &Queue, fill: usize, align: bool) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") && std::env::var_os("VIBROMAP_NO_AVX2").is_none() {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { work_f32x8_avx2(queue, fill, align) };
        }
    }
    work::<F32x8>(queue, fill, false, align)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn work_f32x8_avx2(queue: &Queue, fill: usize, align: bool) {
    work::<F32x8>(queue, fill, false, align)
}
