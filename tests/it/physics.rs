//! Physical sanity of the reference model: energy, a resting feed column, free fall.

use vibromap::model::body::{ALPHA, F1, F2, X, Y};
use vibromap::model::feed::FeedState;
use vibromap::model::{ContactLaw, Conveyor, DriveInput, DriveKind, Params, Scheme};

/// The body without feed, motor or damping, kinematically held at φ̇ = 0, from a displaced state.
fn free_body(damped: bool) -> (Conveyor, vibromap::model::State) {
    let mut p = Params::default();
    p.feed.mass = 0.0;
    p.motor.drive = DriveKind::Kinematic;
    if !damped {
        p.body.b_x = 0.0;
        p.body.b_y = 0.0;
        p.eliminators.b_f1 = 0.0;
        p.eliminators.b_f2 = 0.0;
    }
    let c = Conveyor::new(&p);
    let mut s = c.initial_state(0.0, 0.3);
    s.body.q[X] = 1e-3;
    s.body.q[Y] = -0.5e-3;
    s.body.q[ALPHA] = 1e-3;
    s.body.q[F1] = 2e-3;
    s.body.q[F2] = -1e-3;
    (c, s)
}

#[test]
fn undamped_unforced_body_conserves_energy_over_many_periods() {
    let (c, mut s) = free_body(false);
    let mut scratch = c.scratch();
    let dt = 1e-5;
    let e0 = c.body.energy(&s.body);
    // 100 periods of the slowest mode (≈ 21.9 rad/s).
    let steps = (100.0 * std::f64::consts::TAU / 21.9 / dt) as usize;
    let (mut max_dev, mut early, mut late) = (0.0f64, 0.0, 0.0);
    let window = steps / 10;
    for n in 0..steps {
        c.step(
            Scheme::Explicit,
            &mut s,
            &mut scratch,
            dt,
            DriveInput::constant(0.0),
        );
        let e = c.body.energy(&s.body);
        max_dev = max_dev.max((e - e0).abs() / e0);
        if n < window {
            early += e / window as f64;
        } else if n >= steps - window {
            late += e / window as f64;
        }
    }
    // Symplectic Euler conserves a modified energy: the error oscillates with amplitude
    // O(ω_max dt) ≈ 167 rad/s · 1e-5 s and does not drift.
    assert!(max_dev < 2e-3, "energy deviation {max_dev}");
    assert!(
        ((late - early) / e0).abs() < 1e-4,
        "secular energy drift {}",
        (late - early) / e0
    );
}

#[test]
fn damped_body_loses_energy_monotonically() {
    let (c, mut s) = free_body(true);
    let mut scratch = c.scratch();
    let dt = 1e-5;
    let mut last = c.body.energy(&s.body);
    let e0 = last;
    // Sampled every 0.1 s: the decay over a sample (≥ 3 %) dwarfs the O(ω dt) oscillation of the
    // discrete energy.
    for _ in 0..100 {
        for _ in 0..10_000 {
            c.step(
                Scheme::Explicit,
                &mut s,
                &mut scratch,
                dt,
                DriveInput::constant(0.0),
            );
        }
        let e = c.body.energy(&s.body);
        assert!(e < last, "energy rose from {last} to {e}");
        last = e;
    }
    assert!(
        last < 0.2 * e0,
        "damping removed too little energy: {last} of {e0}"
    );
}

/// One column of 4 layers, 4 kg, on a still trough, stepped by the shipped integrator: the
/// prescribed drive (the feed on a trough that does not feel it) with a zero vibration, so that
/// `Conveyor::step` runs the explicit feed step (`Scheme::Explicit`) on a trough at rest.
fn one_column(law: ContactLaw) -> Conveyor {
    let mut p = Params::default();
    p.feed.columns = 1;
    p.feed.layers = 4;
    p.feed.mass = 4.0;
    p.feed.contact = law;
    p.motor.drive = DriveKind::Prescribed;
    p.vibration.amplitude = 0.0;
    p.vibration.amplitude_normal = 0.0;
    Conveyor::new(&p)
}

/// Step the feed `feed` for `seconds` with `Conveyor::step`, calling `observe` after each step.
fn settle_column(
    seconds: f64,
    dt: f64,
    feed: FeedState,
    c: &Conveyor,
    observe: &mut dyn FnMut(f64, &FeedState),
) -> FeedState {
    let mut s = c.initial_state(0.0, 0.0);
    s.feed = feed;
    let mut scratch = c.scratch();
    for step in 0..(seconds / dt) as usize {
        c.step(
            Scheme::Explicit,
            &mut s,
            &mut scratch,
            dt,
            DriveInput::constant(0.0),
        );
        assert_eq!(
            (s.body.q[X], s.body.q[Y], s.body.q[ALPHA]),
            (0.0, 0.0, 0.0),
            "the trough moved"
        );
        observe((step + 1) as f64 * dt, &s.feed);
    }
    s.feed
}

#[test]
fn a_feed_column_on_a_still_trough_comes_to_rest_at_its_static_penetration() {
    for law in [ContactLaw::SpringDashpot, ContactLaw::Paper] {
        let c = one_column(law);
        let feed = settle_column(0.5, 1e-6, FeedState::at_rest(4), &c, &mut |_, _| {});
        for j in 1..=4 {
            let below = if j == 1 { 0.0 } else { feed.eta[j - 2] };
            let delta = below - feed.eta[j - 1];
            let (lo, hi) = c.feed.static_penetration(j);
            let slack = 0.02 * lo;
            assert!(
                delta >= lo - slack && delta <= hi + slack,
                "{law:?} contact {j}: δ = {delta:e} outside [{lo:e}, {hi:e}]"
            );
            if law == ContactLaw::SpringDashpot {
                assert!(
                    (delta - lo).abs() < 1e-3 * lo,
                    "spring-dashpot contact {j}: δ = {delta:e}, k_s δ = W gives {lo:e}"
                );
            }
            assert!(
                feed.eta_dot[j - 1].abs() < 1e-4,
                "{law:?} layer {j} still moving at {}",
                feed.eta_dot[j - 1]
            );
            assert_eq!(
                feed.xi_dot[j - 1],
                0.0,
                "no horizontal motion without a horizontal cause"
            );
        }
    }
}

#[test]
fn a_lifted_layer_falls_freely_until_contact() {
    let law = ContactLaw::SpringDashpot;
    let c = one_column(law);
    let rest = settle_column(0.3, 1e-6, FeedState::at_rest(4), &c, &mut |_, _| {});
    let mut lifted = rest.clone();
    let lift = 5e-3;
    lifted.eta[3] += lift;
    let top0 = lifted.eta[3];
    let below = rest.eta[2];
    let g = 9.81;
    let dt = 1e-6;
    let expected_contact = (2.0 * (top0 - below) / g).sqrt();
    let mut contact_at = None;
    settle_column(0.05, dt, lifted, &c, &mut |t, f| {
        if contact_at.is_none() {
            if f.eta[3] < f.eta[2] {
                contact_at = Some(t);
            } else {
                let free = top0 - 0.5 * g * t * t;
                // Symplectic Euler's free fall lags the exact parabola by g dt t / 2.
                assert!(
                    (f.eta[3] - free).abs() <= g * dt * t + 1e-12,
                    "t = {t}: η = {} vs {free}",
                    f.eta[3]
                );
                assert!(
                    (f.eta_dot[3] + g * t).abs() < 1e-9 + g * dt,
                    "free-fall velocity"
                );
            }
        }
    });
    let t = contact_at.expect("the layer never reached the one below");
    assert!(
        (t - expected_contact).abs() < 2e-5,
        "contact at {t} s, expected {expected_contact} s"
    );
}

/// The shipped protocol (`engine::run_instance`: warm start, implicit scheme) at the defaults
/// (20 kg): below eliminator 2's tuned frequency the feed goes right, above it left
/// (docs/MODEL-NOTES.md: +0.197 m/s at 133.2 rad/s, −0.177 m/s at 138 rad/s over 15 s). The
/// bands are wide enough for the short protocol's averaging but exclude a reversed direction,
/// a stalled feed and a doubled or halved speed.
#[test]
fn motor_runs_below_synchronism_and_the_feed_goes_right_at_133_and_left_at_138_rad_s() {
    let p = Params::default();
    for (omega, lo, hi) in [(133.2, 0.15, 0.25), (138.0, -0.23, -0.13)] {
        let spec = vibromap::engine::RunSpec::new(
            omega,
            vibromap::engine::Timing {
                dt: 1e-5,
                t_settle: 1.0,
                t_average: 0.5,
                scheme: Scheme::Implicit,
                start: vibromap::linear::warm_start::Start::Warm,
                settle_window: 0.0,
                averaging: Default::default(),
            },
        );
        let s = vibromap::engine::run_instance(&p, &spec, 0.0, None);
        assert!(!s.diverged, "ω_ss = {omega}: diverged");
        assert!(
            s.phidot_mean < omega && s.phidot_mean > 0.99 * omega,
            "ω_ss = {omega}: φ̇ = {}",
            s.phidot_mean
        );
        assert!(
            s.velocity_mean > lo && s.velocity_mean < hi,
            "ω_ss = {omega}: transport velocity {} m/s outside ({lo}, {hi}) (the direction is \
             the sign: right > 0 at 133.2 rad/s, left < 0 at 138 rad/s)",
            s.velocity_mean
        );
        assert!(s.amp_x > 1e-4 && s.amp_y > 1e-4);
    }
}
