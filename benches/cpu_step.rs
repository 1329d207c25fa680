//! Criterion benches of the CPU reference step: one step of one conveyor with the default 5 × 4
//! feed under both contact laws and both schemes (each at its default step), the statistics push that follows it in the protocol, and the
//! bare body (no feed) to show what the feed costs. Throughput is reported per instance-step.
//!
//! `cargo bench --bench cpu_step`; results in BENCHMARKS.md.

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use vibromap::engine::cpu::sample;
use vibromap::engine::stats::StatsAccumulator;
use vibromap::model::{ContactLaw, Conveyor, DriveInput, Params, Scheme};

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

criterion_group!(benches, bench_steps);
criterion_main!(benches);
