//! Criterion benches of the CPU reference step: one step of one conveyor with the default 5 × 4
//! feed under both contact laws and both schemes (each at its default step), the statistics push that follows it in the protocol, and the
//! bare body (no feed) to show what the feed costs. Throughput is reported per instance-step.
//!
//! `cargo bench -p vibromap-benches --bench cpu_step` (a package of its own: benches/Cargo.toml);
//! results in BENCHMARKS.md.

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use vibromap::engine::cpu::sample;
use vibromap::engine::lanes::{set_lane_state, splat_state};
use vibromap::engine::stats::StatsAccumulator;
use vibromap::model::body::PHI;
use vibromap::model::conveyor::{wrap_angle, Accelerations};
use vibromap::model::lane::{F64x4, F64x4a, Lane};
use vibromap::model::{ContactLaw, Conveyor, DriveInput, Params, Scheme, State};

/// Steps per measured iteration: long enough that the timer's overhead is negligible.
const STEPS: u64 = 10_000;

/// A conveyor brought to its vibrating regime, so the bench measures contact events and not
/// the first steps from rest.
fn warmed(p: &Params, dt: f64, scheme: Scheme) -> (Conveyor, vibromap::model::State) {
    let c = Conveyor::new(p);
    let mut s = c.initial_state(133.2, 0.0);
    let mut scratch = c.scratch();
    for _ in 0..(0.5 / dt) as u64 {
        c.step(
            scheme,
            &mut s,
            &mut scratch,
            dt,
            DriveInput::constant(133.2),
        );
    }
    (c, s)
}

fn bench_steps(cr: &mut Criterion) {
    let mut group = cr.benchmark_group("cpu_step");
    group.throughput(Throughput::Elements(STEPS));
    group.sample_size(20);
    for (name, scheme, law, dt, feed_mass) in [
        (
            "implicit_paper_law_5x4_feed",
            Scheme::Implicit,
            ContactLaw::Paper,
            3.2e-5,
            20.0,
        ),
        (
            "implicit_spring_dashpot_5x4_feed",
            Scheme::Implicit,
            ContactLaw::SpringDashpot,
            1.6e-5,
            20.0,
        ),
        (
            "explicit_paper_law_5x4_feed",
            Scheme::Explicit,
            ContactLaw::Paper,
            1.25e-6,
            20.0,
        ),
        (
            "explicit_spring_dashpot_5x4_feed",
            Scheme::Explicit,
            ContactLaw::SpringDashpot,
            1e-5,
            20.0,
        ),
        (
            "body_only",
            Scheme::Explicit,
            ContactLaw::Paper,
            1.25e-6,
            0.0,
        ),
    ] {
        let mut p = Params::default();
        p.feed.contact = law;
        p.feed.mass = feed_mass;
        let (c, s0) = warmed(&p, dt, scheme);
        let mut scratch = c.scratch();
        group.bench_function(name, |b| {
            let mut s = s0.clone();
            b.iter(|| {
                for _ in 0..STEPS {
                    c.step(
                        scheme,
                        &mut s,
                        &mut scratch,
                        dt,
                        DriveInput::constant(133.2),
                    );
                }
                black_box(&s);
            })
        });
    }
    // The protocol's per-step cost on top of the step: sampling and accumulating statistics.
    let p = Params::default();
    let (c, s0) = warmed(&p, 1.25e-6, Scheme::Explicit);
    let mut scratch = c.scratch();
    group.bench_function("paper_law_5x4_feed_with_statistics", |b| {
        let mut s = s0.clone();
        let mut acc = StatsAccumulator::new(STEPS);
        b.iter(|| {
            acc = StatsAccumulator::new(STEPS);
            for _ in 0..STEPS {
                c.step(
                    Scheme::Explicit,
                    &mut s,
                    &mut scratch,
                    1.25e-6,
                    DriveInput::constant(133.2),
                );
                acc.push(&sample(&c, &s));
            }
            black_box(&acc);
        })
    });
    group.finish();
}

/// The implicit step of a lane group of four instances (four phases of the warmed conveyor),
/// in both lane types; throughput counts instance-steps (4 per group step). Compare with
/// `cpu_step/implicit_paper_law_5x4_feed` (one instance).
fn bench_lanes(cr: &mut Criterion) {
    let mut group = cr.benchmark_group("cpu_lanes");
    group.throughput(Throughput::Elements(4 * STEPS));
    group.sample_size(20);
    let p = Params::default();
    let dt = 3.2e-5;
    let (c, s0) = warmed(&p, dt, Scheme::Implicit);
    // Four different states: the warmed one and 1, 2, 3 thousand steps further.
    let mut states = vec![s0.clone()];
    let mut scratch = c.scratch();
    for _ in 1..4 {
        let mut s = states.last().unwrap().clone();
        for _ in 0..1000 {
            c.step(
                Scheme::Implicit,
                &mut s,
                &mut scratch,
                dt,
                DriveInput::constant(133.2),
            );
        }
        states.push(s);
    }
    fn group_of<L: Lane>(c: &Conveyor, states: &[State]) -> (Conveyor<L>, State<L>) {
        let mut s = splat_state::<L>(&states[0]);
        for (i, t) in states.iter().enumerate().take(L::LANES) {
            set_lane_state(&mut s, i, t);
        }
        (Conveyor::<L>::splat(c), s)
    }
    let (c4, s4) = group_of::<F64x4>(&c, &states);
    let mut w4 = c4.scratch();
    group.bench_function("implicit_paper_law_5x4_feed_wide_f64x4", |b| {
        let mut s = s4.clone();
        let input = DriveInput::splat(DriveInput::constant(133.2));
        b.iter(|| {
            for _ in 0..STEPS {
                c4.step_implicit(&mut s, &mut w4, F64x4::splat(dt), input);
                wrap_angle(&mut s.body.q[PHI]);
            }
            black_box(&s);
        })
    });
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        #[target_feature(enable = "avx2")]
        unsafe fn steps(
            c: &Conveyor<F64x4a>,
            s: &mut State<F64x4a>,
            w: &mut Accelerations<F64x4a>,
            dt: f64,
        ) {
            let input = DriveInput::splat(DriveInput::constant(133.2));
            for _ in 0..STEPS {
                c.step_implicit(s, w, F64x4a::splat(dt), input);
                wrap_angle(&mut s.body.q[PHI]);
            }
        }
        let (ca, sa) = group_of::<F64x4a>(&c, &states);
        let mut wa = ca.scratch();
        group.bench_function("implicit_paper_law_5x4_feed_avx2_f64x4a", |b| {
            let mut s = sa.clone();
            b.iter(|| {
                // SAFETY: the CPU has AVX2 (checked above).
                unsafe { steps(&ca, &mut s, &mut wa, dt) };
                black_box(&s);
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_steps, bench_lanes);
criterion_main!(benches);
