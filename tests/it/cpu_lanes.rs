//! The CPU engine at SIMD width against the scalar reference: a lane group's step equals each
//! lane's scalar step bit for bit, also where the lanes take different branches in one group
//! (feed in flight, sliding, at an impact); and `run_batch` (lane groups, finished lanes refilled
//! from the queue) returns exactly `run_instance`'s statistics for every job, in input order.

use vibromap::engine::cpu::{
    run_batch, run_batch_f32, run_batch_lanes, run_instance, CpuJob, RunSpec, Timing,
};
use vibromap::engine::lanes::{lane_state, set_lane_state, splat_state};
use vibromap::engine::stats::Stats;
use vibromap::linear::warm_start::Start;
use vibromap::model::body::{ALPHA, PHI, X, Y};
use vibromap::model::conveyor::wrap_angle;
use vibromap::model::conveyor::Accelerations;
use vibromap::model::lane::{F64x4, F64x4a, Lane};
use vibromap::model::{ContactLaw, Conveyor, DriveInput, DriveKind, Params, Scheme, State};

const DT: f64 = 3.2e-5;

fn params(law: ContactLaw, mass: f64) -> Params {
    let mut p = Params::default();
    p.feed.contact = law;
    p.feed.mass = mass;
    p
}

/// Every number of a state, as bits.
fn bits(s: &State) -> Vec<u64> {
    s.flatten().iter().map(|v| v.to_bits()).collect()
}

/// What the feed of a state is doing under the trough: every bottom layer apart from it (in
/// flight), or some bottom layer touching and moving relative to it (sliding).
fn in_flight(c: &Conveyor, s: &State) -> bool {
    let n = c.feed.layers;
    (0..c.feed.columns).all(|k| {
        let surface = s.body.q[Y] + c.feed.arms[k] * s.body.q[ALPHA];
        (0..n).all(|j| {
            let below = if j == 0 {
                surface
            } else {
                s.feed.eta[k * n + j - 1]
            };
            below - s.feed.eta[k * n + j] <= 0.0
        })
    })
}

fn sliding(c: &Conveyor, s: &State) -> bool {
    let n = c.feed.layers;
    (0..c.feed.columns).any(|k| {
        let surface = s.body.q[Y] + c.feed.arms[k] * s.body.q[ALPHA];
        let touching = surface - s.feed.eta[k * n] > 0.0;
        let slip = s.feed.xi_dot[k * n] - (s.body.v[X] - c.feed.trough_height * s.body.v[ALPHA]);
        touching && slip.abs() > 1e-3
    })
}

/// A state of `c`'s instance from the warm start at which the next step is of the kind `want`
/// says: "flight", "sliding" or "impact" (the step needs its second pass).
fn find(c: &Conveyor, p: &Params, omega: f64, want: &str) -> State {
    let mut s = vibromap::linear::warm_start::initial_state(p, Start::Warm, omega, 0.4, None);
    let mut w = c.scratch();
    let input = DriveInput::constant(omega);
    for step in 0..200_000 {
        let before = s.clone();
        let committed = w.column.trials_committed;
        c.step(Scheme::Implicit, &mut s, &mut w, DT, input);
        if step < 3000 {
            continue;
        }
        let hit = match want {
            "flight" => in_flight(c, &before),
            "sliding" => sliding(c, &before) && w.column.trials_committed > committed,
            _ => w.column.trials_committed == committed,
        };
        if hit {
            return before;
        }
    }
    panic!("no {want} state found");
}

#[test]
fn a_lane_group_in_flight_sliding_and_at_an_impact_steps_bit_for_bit_as_its_lanes_alone() {
    mixed_group::<F64x4>();
}

#[test]
fn the_array_lanes_of_the_avx2_copy_step_bit_for_bit_as_well() {
    mixed_group::<F64x4a>();
}

fn mixed_group<L: Lane>() {
    for law in [ContactLaw::Paper, ContactLaw::SpringDashpot] {
        let lanes: Vec<(Params, f64, &str)> = vec![
            (params(law, 20.0), 133.2, "flight"),
            (params(law, 20.0), 133.2, "sliding"),
            (params(law, 30.0), 136.0, "impact"),
            (params(law, 10.0), 138.0, "sliding"),
        ];
        let conveyors: Vec<Conveyor> = lanes.iter().map(|(p, ..)| Conveyor::new(p)).collect();
        let mut scalar: Vec<State> = lanes
            .iter()
            .zip(&conveyors)
            .map(|((p, omega, want), c)| find(c, p, *omega, want))
            .collect();
        let mut group = Conveyor::<L>::splat(&conveyors[0]);
        let mut state: State<L> = splat_state(&scalar[0]);
        let mut input = DriveInput::<L>::splat(DriveInput::constant(0.0));
        for (i, ((_, omega, _), c)) in lanes.iter().zip(&conveyors).enumerate() {
            group.set_lane(i, c);
            set_lane_state(&mut state, i, &scalar[i]);
            input.omega_ss.set_lane(i, *omega);
            input.omega_ss_next.set_lane(i, *omega);
        }
        let mut scratch = group.scratch();
        let mut scalar_scratch: Vec<_> = conveyors.iter().map(|c| c.scratch()).collect();
        let dt = L::splat(DT);
        let mut mixed = 0;
        for step in 0..4000 {
            let before: Vec<u64> = scalar_scratch
                .iter()
                .map(|w| w.column.trials_committed)
                .collect();
            group.step_implicit(&mut state, &mut scratch, dt, input);
            wrap_angle(&mut state.body.q[PHI]);
            for i in 0..4 {
                conveyors[i].step(
                    Scheme::Implicit,
                    &mut scalar[i],
                    &mut scalar_scratch[i],
                    DT,
                    DriveInput::constant(lanes[i].1),
                );
                assert_eq!(
                    bits(&lane_state(&state, i)),
                    bits(&scalar[i]),
                    "{law:?}: lane {i} differs from its scalar step after {} steps",
                    step + 1
                );
            }
            let second: usize = scalar_scratch
                .iter()
                .zip(&before)
                .filter(|(w, b)| w.column.trials_committed == **b)
                .count();
            if second > 0 && second < 4 {
                mixed += 1;
            }
        }
        assert!(
            mixed > 10,
            "{law:?}: only {mixed} steps had lanes with and without the second pass"
        );
        let solves: u64 = scalar_scratch.iter().map(|w| w.column.counts.solves).sum();
        let passes: u64 = scalar_scratch.iter().map(|w| w.column.counts.passes).sum();
        // Where only some lanes need the second pass, the group solves it for all of them (and
        // keeps it only where needed): more solves than the lanes alone, never fewer.
        assert!(scratch.column.counts.solves >= solves);
        assert!(scratch.column.counts.passes >= passes);
        eprintln!(
            "{law:?}: group {} solves / {} passes, lanes alone {solves} / {passes}",
            scratch.column.counts.solves, scratch.column.counts.passes
        );
    }
}

fn timing(scheme: Scheme, start: Start, settle: f64, average: f64, window: f64) -> Timing {
    Timing {
        dt: if scheme == Scheme::Explicit {
            1.25e-6
        } else {
            DT
        },
        t_settle: settle,
        t_average: average,
        scheme,
        start,
        settle_window: window,
        averaging: Default::default(),
    }
}

fn same(a: &Stats, b: &Stats) -> bool {
    let (a, b) = (
        serde_json::to_string(a).unwrap(),
        serde_json::to_string(b).unwrap(),
    );
    a == b
}

#[test]
fn run_batch_returns_run_instance_s_statistics_bit_for_bit_in_input_order() {
    let mut jobs = Vec::new();
    // A grid as a study orders it, with settling times that differ (detection on, short
    // windows), so lanes finish at different steps and are refilled.
    for (k, law) in [ContactLaw::Paper, ContactLaw::SpringDashpot]
        .into_iter()
        .enumerate()
    {
        for mass in [10.0, 30.0] {
            for omega in [129.0, 133.2, 136.0, 138.0, 141.0] {
                for r in 0..2 {
                    let mut p = params(law, mass);
                    if r == 1 {
                        p.vibrator.eccentricity *= 1.1;
                    }
                    let t = timing(
                        Scheme::Implicit,
                        Start::Warm,
                        2.0,
                        0.1,
                        0.15 + 0.1 * k as f64,
                    );
                    jobs.push(CpuJob {
                        params: p,
                        spec: RunSpec::new(omega, t),
                        phi0: std::f64::consts::PI * r as f64,
                        perturbation: None,
                    });
                }
            }
        }
    }
    // Others a lane group cannot hold, and one of another shape: run by the scalar path, or
    // in their own group, still in input order.
    let mut p = params(ContactLaw::Paper, 20.0);
    p.motor.drive = DriveKind::Kinematic;
    jobs.insert(
        3,
        CpuJob {
            params: p,
            spec: RunSpec::new(133.2, timing(Scheme::Implicit, Start::Rest, 0.2, 0.1, 0.0)),
            phi0: 0.0,
            perturbation: None,
        },
    );
    let p = params(ContactLaw::Paper, 20.0);
    jobs.insert(
        7,
        CpuJob {
            params: p,
            spec: RunSpec::new(
                133.2,
                timing(Scheme::Explicit, Start::Warm, 0.01, 0.01, 0.0),
            ),
            phi0: 0.0,
            perturbation: None,
        },
    );
    let mut p = params(ContactLaw::Paper, 20.0);
    p.feed.layers = 2;
    p.feed.exponent = 1.5;
    jobs.insert(
        11,
        CpuJob {
            params: p,
            spec: RunSpec::new(136.0, timing(Scheme::Implicit, Start::Warm, 0.2, 0.1, 0.05)),
            phi0: 1.0,
            perturbation: None,
        },
    );
    // No steps at all.
    let p = params(ContactLaw::Paper, 20.0);
    jobs.push(CpuJob {
        params: p,
        spec: RunSpec::new(133.2, timing(Scheme::Implicit, Start::Warm, 0.0, 0.0, 0.0)),
        phi0: 0.0,
        perturbation: None,
    });

    let counted = std::sync::atomic::AtomicU64::new(0);
    let progress = |n: u64| {
        counted.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
    };
    let lanes = run_batch(&jobs, Some(&progress));
    let scalar = run_batch_lanes(&jobs, 1, None);
    assert_eq!(lanes.len(), jobs.len());
    let settle: Vec<f64> = lanes.iter().map(|s| s.settle_time).collect();
    for (j, job) in jobs.iter().enumerate() {
        let reference = run_instance(&job.params, &job.spec, job.phi0, None);
        assert!(same(&scalar[j], &reference), "job {j}: the scalar batch");
        assert!(
            same(&lanes[j], &reference),
            "job {j}: lanes {:?}\n vs reference {:?}",
            lanes[j],
            reference
        );
    }
    let want: u64 = jobs.iter().map(|j| j.spec.timing.total_steps()).sum();
    assert_eq!(counted.into_inner(), want);
    // The lanes did finish at different times (the refill was exercised).
    let distinct = settle
        .iter()
        .map(|s| s.to_bits())
        .collect::<std::collections::BTreeSet<_>>()
        .len();
    assert!(distinct > 5, "settling times {settle:?}");
}

#[test]
fn the_portable_copy_returns_the_same_statistics_too() {
    // Where the CPU has AVX2, run_batch runs its AVX2 copy; VIBROMAP_NO_AVX2 selects the
    // portable one (wide's f64x4). Either gives run_instance's statistics, so another test seeing
    // the variable meanwhile is unaffected.
    std::env::set_var("VIBROMAP_NO_AVX2", "1");
    let jobs: Vec<CpuJob> = [129.0, 133.2, 136.0, 138.0, 141.0, 134.0]
        .iter()
        .enumerate()
        .map(|(i, &omega)| CpuJob {
            params: params(ContactLaw::Paper, 10.0 + 5.0 * i as f64),
            spec: RunSpec::new(omega, timing(Scheme::Implicit, Start::Warm, 1.0, 0.1, 0.15)),
            phi0: 0.3 * i as f64,
            perturbation: None,
        })
        .collect();
    let lanes = run_batch(&jobs, None);
    std::env::remove_var("VIBROMAP_NO_AVX2");
    for (j, job) in jobs.iter().enumerate() {
        let reference = run_instance(&job.params, &job.spec, job.phi0, None);
        assert!(same(&lanes[j], &reference), "job {j}");
    }
}

/// The quick study's jobs (`studies/quick.toml`, 40 instances), in grid order.
fn quick_jobs() -> Vec<CpuJob> {
    let study = shipped_study("studies/quick.toml");
    study.instances().iter().map(|i| study.cpu_job(i)).collect()
}

/// A study file of the repository (`file` relative to its root).
fn shipped_study(file: &str) -> vibromap::study::Study {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(file);
    vibromap::study::Study::from_file(&path).unwrap()
}

/// The f32 lanes (opt-in precision) against the f64 reference on the quick study's instances,
/// with `vibromap check`'s f32 tolerance (docs/VALIDATION.md: 4σ + 5 mm/s + 3 % on the mean
/// velocity, 10 % on amp_x, amp_y and elim2_amp). Asserted where the map is reproducible, at
/// ω_ss ≤ 138.5 rad/s (both operating bands and the reversal): above it the feed has coexisting
/// attractors and round-off of any size (GPU f64 included) decides which one a run ends on
/// (VALIDATION §6), so there the differences are printed, not asserted. There the CPU's f32
/// lanes are also held to the tighter agreement docs/VALIDATION.md states for them ("CPU f32
/// lanes": |Δv| ≤ 1e-3 m/s, amplitudes within 3 %; measured 6.9e-5 m/s and 0.87 %). Also
/// asserts that no run diverged and that the f32 lanes are not the f64 ones (their results
/// differ somewhere).
#[test]
fn f32_lanes_agree_with_the_f64_reference_within_check_s_f32_tolerance() {
    use vibromap::engine::agreement::Tolerance;
    use vibromap::engine::gpu::Precision;
    let jobs = quick_jobs();
    let reference = run_batch(&jobs, None);
    let f32_lanes = run_batch_f32(&jobs, None);
    let tol = Tolerance::for_precision(Precision::F32);
    let (mut worst_dv, mut worst_amp, mut differ, mut failed) = (0.0f64, 0.0f64, 0, Vec::new());
    for (j, (a, b)) in reference.iter().zip(&f32_lanes).enumerate() {
        let omega = jobs[j].spec.omega_ss;
        assert!(!a.diverged && !b.diverged, "job {j} (ω {omega}) diverged");
        let dv = (a.velocity_mean - b.velocity_mean).abs();
        let amp = [
            (a.amp_x, b.amp_x),
            (a.amp_y, b.amp_y),
            (a.elim2_amp, b.elim2_amp),
        ]
        .iter()
        .map(|(x, y)| (x - y).abs() / x.abs().max(y.abs()).max(1e-9))
        .fold(0.0, f64::max);
        differ += (!same(a, b)) as usize;
        let verdict = tol.compare(a, b);
        eprintln!(
            "ω {omega:7.2} feed {:4.1} kg phase {:.2}: v f64 {:+.5} ± {:.5}, f32 {:+.5}: |Δv| {dv:.2e} (allowed {:.2e}); largest amplitude difference {:.2} % {}",
            jobs[j].params.feed.mass,
            jobs[j].phi0,
            a.velocity_mean,
            a.velocity_stderr,
            b.velocity_mean,
            tol.velocity_allowed(a, b),
            100.0 * amp,
            if verdict.is_ok() { "ok" } else { "DISAGREES" }
        );
        if omega <= 138.5 {
            worst_dv = worst_dv.max(dv);
            worst_amp = worst_amp.max(amp);
            if let Err(e) = verdict {
                failed.push(format!("job {j} (ω {omega}): {e}"));
            }
        }
    }
    eprintln!(
        "f32 lanes against f64 at ω ≤ 138.5 rad/s: largest |Δv| {worst_dv:.2e} m/s, largest amplitude difference {:.2} %",
        100.0 * worst_amp
    );
    assert!(failed.is_empty(), "f32 disagrees: {failed:?}");
    assert!(
        worst_dv <= 1e-3,
        "f32 mean velocity off by {worst_dv:.2e} m/s"
    );
    assert!(
        worst_amp <= 0.03,
        "f32 amplitude off by {:.2} %",
        100.0 * worst_amp
    );
    assert!(
        differ > 0,
        "the f32 lanes returned the f64 results: f32 never ran"
    );
}

/// The cost of `studies/paper-fig9.toml`'s map on this machine, scalar against lanes, through
/// the batch entry point the study calls (not part of the suite: minutes).
/// `cargo test --release --test it -- --ignored --nocapture cpu_lanes::fig9`
#[test]
#[ignore]
fn fig9_map_scalar_against_lanes() {
    for file in ["studies/quick.toml", "studies/paper-fig9.toml"] {
        study_scalar_against_lanes(file);
    }
}

/// Every `VIBROMAP_SAMPLE`-th instance of fig9 (default 5), scalar against lanes back to back
/// twice, asserting bit-identity: the quick form of `fig9_map_scalar_against_lanes`.
/// `VIBROMAP_SAMPLE=5 cargo test --release --test it -- --ignored --nocapture cpu_lanes::sample`
#[test]
#[ignore]
fn fig9_sample_scalar_against_lanes() {
    let every: usize = std::env::var("VIBROMAP_SAMPLE")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5);
    study_sample_scalar_against_lanes("studies/paper-fig9.toml", every);
}

fn study_scalar_against_lanes(file: &str) {
    study_sample_scalar_against_lanes(file, 1)
}

fn study_sample_scalar_against_lanes(file: &str, every: usize) {
    let study = shipped_study(file);
    // `VIBROMAP_RANGE=a,b`: instances a..b (neighbours in the grid) instead of every n-th.
    let range: Option<(usize, usize)> = std::env::var("VIBROMAP_RANGE").ok().map(|v| {
        let (a, b) = v.split_once(',').expect("VIBROMAP_RANGE: a,b");
        (a.trim().parse().unwrap(), b.trim().parse().unwrap())
    });
    let instances = study.instances();
    let chosen = match range {
        Some((a, b)) => &instances[a..b.min(instances.len())],
        None => &instances[..],
    };
    let jobs: Vec<CpuJob> = chosen
        .iter()
        .step_by(if range.is_some() { 1 } else { every.max(1) })
        .map(|inst| study.cpu_job(inst))
        .collect();
    let mut results = Vec::new();
    // `VIBROMAP_WIDTHS` (default "1,4,1,4"): the lane widths to run, in order (e.g. "4" alone
    // under a profiler); "f32" is the f32 lanes (eight per group), timed but, not being the
    // reference's bits, left out of the equality assertion.
    let widths: Vec<String> = std::env::var("VIBROMAP_WIDTHS")
        .unwrap_or_else(|_| "1,4,1,4".into())
        .split(',')
        .map(|w| w.trim().to_string())
        .collect();
    for width in &widths {
        let t = std::time::Instant::now();
        let cpu0 = process_cpu_seconds();
        let stats = match width.as_str() {
            "f32" => run_batch_f32(&jobs, None),
            w => run_batch_lanes(
                &jobs,
                w.parse()
                    .expect("VIBROMAP_WIDTHS: 1, 4 or f32, comma-separated"),
                None,
            ),
        };
        let wall = t.elapsed().as_secs_f64();
        let cpu = process_cpu_seconds() - cpu0;
        let steps: f64 = stats
            .iter()
            .map(|s| s.settle_time / study.timing.dt + study.timing.average_steps() as f64)
            .sum();
        eprintln!(
            "{file}: {} instances, {width} lanes, {} threads: {wall:.1} s, {:.3} s per map point, {:.3e} instance-steps/s; CPU time {cpu:.1} s, {:.3} CPU s per map point",
            jobs.len(),
            rayon::current_num_threads(),
            wall / jobs.len() as f64,
            steps / wall,
            cpu / jobs.len() as f64,
        );
        if width != "f32" {
            results.push(stats);
        }
    }
    for r in results.iter().skip(1) {
        for (a, b) in results[0].iter().zip(r) {
            assert!(same(a, b), "{file}: lanes differ from the scalar reference");
        }
    }
}

/// User + system CPU time of this process so far (s), from /proc/self/stat (Linux; 0 elsewhere):
/// on a machine shared with other work, a run's CPU time varies less than its wall time.
fn process_cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // The fields after the command name (which is in parentheses and may hold spaces).
    let rest = &stat[stat.rfind(')').map_or(0, |i| i + 2)..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    // utime and stime are fields 14 and 15 of stat(5), 12 and 13 after the state field's start.
    (ticks(11) + ticks(12)) / 100.0
}

/// fig9 through run_batch chunk by chunk, as `study::run` hands the CPU its chunks
/// (`VIBROMAP_CHUNK` instances each, default 16 = 8 × 2 threads): what the chunk size costs the
/// lanes in idle tails. `VIBROMAP_CHUNK=16 cargo test --release --test it -- --ignored
/// --nocapture cpu_lanes::fig9_in_chunks`
#[test]
#[ignore]
fn fig9_in_chunks() {
    let study = shipped_study("studies/paper-fig9.toml");
    let jobs: Vec<CpuJob> = study.instances().iter().map(|i| study.cpu_job(i)).collect();
    let chunk: usize = std::env::var("VIBROMAP_CHUNK")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(16);
    let t = std::time::Instant::now();
    let n: usize = jobs.chunks(chunk).map(|c| run_batch(c, None).len()).sum();
    let wall = t.elapsed().as_secs_f64();
    eprintln!(
        "fig9 in chunks of {chunk}: {n} instances, 4 lanes, {} threads: {wall:.1} s, {:.3} s per map point",
        rayon::current_num_threads(),
        wall / n as f64
    );
}

/// What `benches/peer/peer.py` (an independent numba implementation of the implicit scheme)
/// needs: the default conveyor's constants, the warm-start state at 133.2 rad/s and the state
/// the reference reaches from it after 1000 steps (the peer checks that it agrees), as JSON in
/// `VIBROMAP_PEER_JSON`. Run by `benches/peer/run.sh`.
#[test]
#[ignore]
fn peer_constants() {
    let Some(out) = std::env::var_os("VIBROMAP_PEER_JSON") else {
        eprintln!("VIBROMAP_PEER_JSON unset: nothing written");
        return;
    };
    let omega = 133.2;
    let p = Params::default();
    let c = Conveyor::new(&p);
    let s0 = vibromap::linear::warm_start::initial_state(&p, Start::Warm, omega, 0.0, None);
    let mut s = s0.clone();
    let mut w = c.scratch();
    let input = DriveInput::constant(omega);
    for _ in 0..1000 {
        c.step(Scheme::Implicit, &mut s, &mut w, DT, input);
    }
    assert_eq!(c.feed.law, ContactLaw::Paper);
    assert_eq!(c.drive, DriveKind::Motor);
    let (b, e, f) = (&c.body, &c.body.elim, &c.feed);
    let state = |s: &State| {
        serde_json::json!({
            "q": s.body.q, "v": s.body.v, "eta": s.feed.eta, "eta_dot": s.feed.eta_dot,
            "xi": s.feed.xi, "xi_dot": s.feed.xi_dot, "reaction": s.feed.reaction,
        })
    };
    let j = serde_json::json!({
        "dt": DT, "omega": omega, "skip_tolerance": c.skip_tolerance,
        "body": {
            "total_mass": b.total_mass, "unbalance": b.unbalance,
            "rotor_inertia": b.rotor_inertia, "body_inertia": b.body_inertia,
            "k_x": b.k_x, "k_y": b.k_y, "b_x": b.b_x, "b_y": b.b_y, "l1": b.l1, "l2": b.l2,
            "hitch": b.hitch,
        },
        "elim": {
            "m1": e.m1, "m2": e.m2, "k_f1": e.k_f1, "k_f2": e.k_f2, "b_f1": e.b_f1,
            "b_f2": e.b_f2, "c1": e.c1, "s1": e.s1, "c2": e.c2, "s2": e.s2,
        },
        "motor": {
            "breakover_torque": c.motor.breakover_torque,
            "breakover_slip": c.motor.breakover_slip,
        },
        "feed": {
            "columns": f.columns, "layers": f.layers, "layer_mass": f.layer_mass,
            "stiffness": f.stiffness, "restitution_sq": f.restitution_sq,
            "friction": f.friction, "gravity": f.gravity, "arms": f.arms,
            "trough_height": f.trough_height,
        },
        "initial": state(&s0),
        "after_1000": state(&s),
    });
    std::fs::write(out, serde_json::to_string_pretty(&j).unwrap()).unwrap();
}

/// Where a lane group's time goes on a study's instances: four instances of fig9 chosen by
/// index (`VIBROMAP_LANES_OF`, e.g. "0,1,2,3": two ω × two replicas, as the queue fills a group;
/// "0,0,0,0": one instance four times, the group in perfect lockstep) stepped `VIBROMAP_STEPS`
/// steps (default 60 000) from their initial states as one group and then one by one, with the
/// time of each and the column solves and second passes of the group against its lanes alone
/// (the cost of out-of-step lanes). Asserts that every lane ends bit-identical to its scalar run.
/// `VIBROMAP_LANES_OF=0,0,0,0 cargo test --release --test it -- --ignored --nocapture cpu_lanes::group_cost`
#[test]
#[ignore]
fn group_cost_on_fig9_instances() {
    let study = shipped_study("studies/paper-fig9.toml");
    let instances = study.instances();
    let sel: Vec<usize> = std::env::var("VIBROMAP_LANES_OF")
        .unwrap_or_else(|_| "0,1,2,3".into())
        .split(',')
        .map(|x| {
            x.trim()
                .parse()
                .expect("VIBROMAP_LANES_OF: four instance indices")
        })
        .collect();
    assert_eq!(sel.len(), 4, "VIBROMAP_LANES_OF: four instance indices");
    let steps: usize = std::env::var("VIBROMAP_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60_000);
    let dt = study.timing.dt;
    let ps: Vec<Params> = sel
        .iter()
        .map(|&j| study.params_for(&instances[j]))
        .collect();
    let omegas: Vec<f64> = sel.iter().map(|&j| instances[j].omega_ss).collect();
    let cs: Vec<Conveyor> = ps.iter().map(Conveyor::new).collect();
    let mut scalar: Vec<State> = sel
        .iter()
        .zip(&ps)
        .map(|(&j, p)| {
            let inst = &instances[j];
            vibromap::linear::warm_start::initial_state(
                p,
                study.timing.start,
                inst.omega_ss,
                inst.phi0,
                None,
            )
        })
        .collect();
    let mut group = Conveyor::<F64x4a>::splat(&cs[0]);
    let mut state: State<F64x4a> = splat_state(&scalar[0]);
    let mut input = DriveInput::<F64x4a>::splat(DriveInput::constant(0.0));
    for i in 0..4 {
        group.set_lane(i, &cs[i]);
        set_lane_state(&mut state, i, &scalar[i]);
        input.omega_ss.set_lane(i, omegas[i]);
        input.omega_ss_next.set_lane(i, omegas[i]);
    }
    let mut w = group.scratch();
    let t = std::time::Instant::now();
    for _ in 0..steps {
        group.step_implicit(&mut state, &mut w, F64x4a::splat(dt), input);
        wrap_angle(&mut state.body.q[PHI]);
    }
    let t_group = t.elapsed().as_secs_f64();
    let mut ws: Vec<_> = cs.iter().map(|c| c.scratch()).collect();
    let t = std::time::Instant::now();
    for i in 0..4 {
        for _ in 0..steps {
            let input = DriveInput::constant(omegas[i]);
            cs[i].step(Scheme::Implicit, &mut scalar[i], &mut ws[i], dt, input);
        }
    }
    let t_scalar = t.elapsed().as_secs_f64();
    for (i, s) in scalar.iter().enumerate() {
        assert_eq!(bits(&lane_state(&state, i)), bits(s), "lane {i}");
    }
    // Each pass over the feed solves two problems per column (counted once per lane), so the
    // solves beyond one pass per step are the second passes: the group's count what it ran
    // (for every lane where any lane needed one), the lanes' what each needed.
    let per_pass = 2 * cs[0].feed.columns as u64;
    let solves: u64 = ws.iter().map(|w| w.column.counts.solves).sum();
    let second_alone = (solves - 4 * steps as u64 * per_pass) / per_pass;
    let second_group = (w.column.counts.solves / 4 - steps as u64 * per_pass) / per_pass;
    let passes: u64 = ws.iter().map(|w| w.column.counts.passes).sum();
    eprintln!(
        "fig9 instances {sel:?}, {steps} steps: group {t_group:.3} s, one by one {t_scalar:.3} s, \
         lanes / scalar {:.2}×; active-set passes (lanes in a pass) group {} / alone {passes}; \
         second passes: group steps {second_group} (× 4 lanes) / lane-steps alone {second_alone}",
        t_scalar / t_group,
        w.column.counts.passes,
    );
}

/// One implicit step of `states[0]` in the form compiled for four layers and of `states[1]` in
/// the form that reads the count at run time, each with its own scratch.
fn step_both_forms<L: Lane>(
    c: &Conveyor<L>,
    states: [&mut State<L>; 2],
    scratch: &mut [Accelerations<L>; 2],
    dt: L,
    input: DriveInput<L>,
) {
    use vibromap::model::column_solve::{COMPILED_LAYERS, RUNTIME_LAYERS};
    let [compiled, run_time] = states;
    let [w_compiled, w_run_time] = scratch;
    c.step_implicit_with_layers::<COMPILED_LAYERS>(compiled, w_compiled, dt, input);
    c.step_implicit_with_layers::<RUNTIME_LAYERS>(run_time, w_run_time, dt, input);
}

/// The step compiled for the default feed's four layers and the step that reads the count
/// at run time make the same state bit for bit, under both contact laws (the spring–dashpot
/// law's implicit dashpot included), for one instance and for a lane group whose lanes touch
/// the trough at different steps (feed masses 10 to 40 kg, other phases).
#[test]
fn the_step_compiled_for_four_layers_equals_the_run_time_step_bit_for_bit() {
    use vibromap::linear::warm_start::initial_state;
    use vibromap::model::column_solve::COMPILED_LAYERS;
    for (law, dt) in [(ContactLaw::Paper, DT), (ContactLaw::SpringDashpot, 1.6e-5)] {
        let c = Conveyor::new(&params(law, 20.0));
        assert_eq!(c.feed.layers, COMPILED_LAYERS);
        let start = |mass: f64, phi0: f64| {
            initial_state(&params(law, mass), Start::Warm, 133.2, phi0, None)
        };
        let (mut compiled, mut run_time) = (start(20.0, 0.3), start(20.0, 0.3));
        let mut w = [c.scratch(), c.scratch()];
        let input = DriveInput::constant(133.2);
        for step in 0..4000 {
            step_both_forms(&c, [&mut compiled, &mut run_time], &mut w, dt, input);
            assert_eq!(
                compiled.flatten(),
                run_time.flatten(),
                "{law:?}, one instance, step {step}"
            );
        }
        assert!(w[0].column.counts.solves > 0);
        assert_eq!(w[0].column.counts, w[1].column.counts);

        let masses = [10.0, 20.0, 30.0, 40.0];
        let mut group = Conveyor::<F64x4a>::splat(&Conveyor::new(&params(law, masses[0])));
        let mut compiled = splat_state::<F64x4a>(&start(masses[0], 0.0));
        for (i, &m) in masses.iter().enumerate() {
            group.set_lane(i, &Conveyor::new(&params(law, m)));
            set_lane_state(&mut compiled, i, &start(m, 1.5 * i as f64));
        }
        let mut run_time = compiled.clone();
        let mut w = [group.scratch(), group.scratch()];
        let input = DriveInput::<F64x4a>::splat(DriveInput::constant(133.2));
        let dt = F64x4a::splat(dt);
        // Steps where the first column's bottom layer touches the trough in some lanes only.
        let mut mixed = 0;
        for step in 0..4000 {
            step_both_forms(&group, [&mut compiled, &mut run_time], &mut w, dt, input);
            for i in 0..4 {
                assert_eq!(
                    lane_state(&compiled, i).flatten(),
                    lane_state(&run_time, i).flatten(),
                    "{law:?}, lane {i}, step {step}"
                );
            }
            let b = &compiled.body;
            let arm = group.feed.arms[0];
            let touching = (0..4)
                .filter(|&i| {
                    let surface = b.q[Y].lane(i) + arm.lane(i) * b.q[ALPHA].lane(i);
                    surface > compiled.feed.eta[0].lane(i)
                })
                .count();
            mixed += usize::from(touching > 0 && touching < 4);
        }
        assert_eq!(w[0].column.counts, w[1].column.counts);
        assert!(
            mixed > 400,
            "{law:?}: the lanes touched in step, {mixed} mixed steps of 4000"
        );
    }
}
