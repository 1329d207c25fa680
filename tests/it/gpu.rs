//! The GPU engine against the CPU reference (docs/GPU.md gives the measured numbers).
//!
//! Every test gets its engine from the one GPU harness (tests/common/gpu.rs: the binary's
//! engine, opened once, or one of its own for a test that changes its settings): without an
//! adapter it prints "skipping: <reason>" and passes, unless VIBROMAP_REQUIRE_GPU=1 (CI), where
//! it fails; the f64 parts skip on adapters without SHADER_F64 unless VIBROMAP_REQUIRE_GPU_F64=1.
//! Any Vulkan driver will do; Mesa's lavapipe (llvmpipe, a CPU implementation) runs all of this.
//!
//! Every twin test runs both schemes the kernel implements: `Scheme::Implicit` (the default) and
//! `Scheme::Explicit`, each at its own step (SCHEMES).

use crate::common::gpu as gpu_harness;
use crate::common::machine;

use gpu_harness::{engine, has_f64, new_engine};
use std::f64::consts::TAU;
use vibromap::engine::averaging::{Averaging, Window};
use vibromap::engine::cpu::DEFAULT_DT_IMPLICIT;
use vibromap::engine::gpu::GpuError;
use vibromap::engine::gpu::{GpuEngine, GpuInstance, Precision};
use vibromap::engine::{run_instance, RunSpec, Stats, Timing};
use vibromap::model::{ContactLaw, Conveyor, DriveInput, DriveKind, Params, Scheme, State};

fn instance(
    omega: f64,
    feed_mass: f64,
    law: ContactLaw,
    drive: DriveKind,
    phi0: f64,
) -> GpuInstance {
    let mut p = Params::default();
    p.feed.mass = feed_mass;
    p.feed.contact = law;
    p.motor.drive = drive;
    GpuInstance {
        params: p,
        omega_ss: omega,
        phi0,
        perturbation: None,
    }
}

/// The tests' one asymmetric machine (tests/common/machine.rs: h ≠ 0, H ≠ 0, l1 ≠ l2, an
/// anisotropic suspension, eliminator angles other than 45°/135°, unequal eliminator masses), so
/// that swapped or dropped terms cannot pass; the instance's feed is kept.
fn asymmetric(mut i: GpuInstance) -> GpuInstance {
    machine::make_asymmetric(&mut i.params);
    i.params
        .validate()
        .expect("the asymmetric machine is valid");
    i
}

/// The tests' Hertzian contact (p = 1.5, the spring-dashpot law, a stiffness for it) under
/// `drive`.
fn hertzian(drive: DriveKind) -> GpuInstance {
    let mut i = instance(135.0, 20.0, ContactLaw::SpringDashpot, drive, 0.7);
    i.params.feed.exponent = 1.5;
    i.params.feed.stiffness = 1e10;
    i
}

/// Both contact laws, both drives, both feed masses, non-zero φ0, p = 1.5, an empty trough and
/// an asymmetric body.
fn short_horizon_set() -> Vec<GpuInstance> {
    let mut v = vec![
        instance(133.2, 10.0, ContactLaw::Paper, DriveKind::Motor, 0.0),
        instance(
            138.0,
            20.0,
            ContactLaw::SpringDashpot,
            DriveKind::Motor,
            1.3,
        ),
        instance(133.2, 20.0, ContactLaw::Paper, DriveKind::Kinematic, 2.5),
        instance(
            138.0,
            10.0,
            ContactLaw::SpringDashpot,
            DriveKind::Kinematic,
            4.0,
        ),
        instance(140.0, 0.0, ContactLaw::Paper, DriveKind::Motor, 5.5),
    ];
    v.push(hertzian(DriveKind::Motor));
    v.push(asymmetric(instance(
        134.0,
        15.0,
        ContactLaw::Paper,
        DriveKind::Motor,
        3.3,
    )));
    v.push(asymmetric(instance(
        137.0,
        15.0,
        ContactLaw::SpringDashpot,
        DriveKind::Kinematic,
        0.4,
    )));
    v
}

/// The schemes the kernel runs, each with its step and the steps of the short horizon
/// (30 ms, a few vibration periods with the feed taking off and landing).
const SCHEMES: [(Scheme, f64, u32); 2] = [
    (Scheme::Implicit, DEFAULT_DT_IMPLICIT, 940),
    (Scheme::Explicit, DT, 3000),
];

fn cpu_steps(inst: &GpuInstance, scheme: Scheme, dt: f64, steps: u32) -> State {
    let c = Conveyor::new(&inst.params);
    let mut s = c.initial_state(inst.omega_ss, inst.phi0);
    let mut scratch = c.scratch();
    for _ in 0..steps {
        c.step(
            scheme,
            &mut s,
            &mut scratch,
            dt,
            DriveInput::constant(inst.omega_ss),
        );
    }
    s
}

/// Largest normalised difference between two states, per group: |a − b| / max(|b|, floor)
/// with floors 1e-4 (m, rad) for positions and 1e-2 (m/s, rad/s) for velocities; φ is
/// compared modulo 2π and relative to 2π. Returns (body positions, body velocities, φ, φ̇, feed).
fn state_error(g: &State, c: &State) -> [f64; 5] {
    let rel = |a: f64, b: f64, floor: f64| (a - b).abs() / b.abs().max(floor);
    let mut e = [0.0f64; 5];
    for k in [0, 1, 2, 4, 5] {
        e[0] = e[0].max(rel(g.body.q[k], c.body.q[k], 1e-4));
        e[1] = e[1].max(rel(g.body.v[k], c.body.v[k], 1e-2));
    }
    let dphi = (g.body.q[3] - c.body.q[3]).rem_euclid(TAU);
    e[2] = dphi.min(TAU - dphi) / TAU;
    e[3] = rel(g.body.v[3], c.body.v[3], 1e-2);
    let (gf, cf) = (&g.feed, &c.feed);
    for j in 0..cf.eta.len() {
        e[4] = e[4]
            .max(rel(gf.eta[j], cf.eta[j], 1e-4))
            .max(rel(gf.eta_dot[j], cf.eta_dot[j], 1e-2))
            .max(rel(gf.xi_dot[j], cf.xi_dot[j], 1e-2));
        // ξ is not integrated on the GPU (no output reads it): the state says so with NaN.
        assert!(
            gf.xi[j].is_nan(),
            "the GPU returned a ξ it does not integrate"
        );
    }
    // The implicit step's reaction (N, N·m), with a floor of 1 N.
    for r in 0..3 {
        e[4] = e[4].max(rel(gf.reaction[r], cf.reaction[r], 1.0));
    }
    e
}

/// Largest difference normalised by the scale of the quantity over the batch's CPU states:
/// (body positions / max body displacement, body velocities / max body velocity, φ̇ relative).
fn scaled_error(g: &State, c: &State) -> [f64; 3] {
    let pos = [0, 1, 4, 5];
    let qs = pos.iter().map(|&k| c.body.q[k].abs()).fold(0.0, f64::max);
    let vs = pos.iter().map(|&k| c.body.v[k].abs()).fold(0.0, f64::max);
    let eq = pos
        .iter()
        .map(|&k| (g.body.q[k] - c.body.q[k]).abs())
        .fold(0.0, f64::max)
        / qs;
    let ev = pos
        .iter()
        .map(|&k| (g.body.v[k] - c.body.v[k]).abs())
        .fold(0.0, f64::max)
        / vs;
    [
        eq,
        ev,
        (g.body.v[3] - c.body.v[3]).abs() / c.body.v[3].abs(),
    ]
}

/// Step of the explicit scheme in these tests.
const DT: f64 = 1e-5;

#[test]
fn f64_state_equals_the_cpu_reference_to_round_off_over_a_short_horizon() {
    let Some(e) = engine() else { return };
    if !has_f64(e) {
        return;
    }
    let set = short_horizon_set();
    for (scheme, dt, steps) in SCHEMES {
        let gpu = e
            .run_steps(&set, dt, steps, scheme, Precision::F64)
            .unwrap();
        let mut worst = [0.0f64; 5];
        for (i, inst) in set.iter().enumerate() {
            let cpu = cpu_steps(inst, scheme, dt, steps);
            let err = state_error(&gpu[i], &cpu);
            eprintln!(
                "f64 {} instance {i}: body q {:.1e}, body v {:.1e}, phi {:.1e}, phidot {:.1e}, feed {:.1e}",
                scheme.name(), err[0], err[1], err[2], err[3], err[4]
            );
            for k in 0..5 {
                worst[k] = worst[k].max(err[k]);
            }
        }
        // Measured on llvmpipe: ≤ 1e-13 in every group (docs/GPU.md).
        for (k, name) in ["body positions", "body velocities", "phi", "phidot", "feed"]
            .iter()
            .enumerate()
        {
            assert!(
                worst[k] < 1e-9,
                "f64 {} {name}: relative difference {:.2e} > 1e-9",
                scheme.name(),
                worst[k]
            );
        }
    }
}

#[test]
fn f32_state_stays_within_its_bound_over_a_short_horizon() {
    let Some(e) = engine() else { return };
    let set = short_horizon_set();
    for (scheme, dt, steps) in SCHEMES {
        let gpu = e
            .run_steps(&set, dt, steps, scheme, Precision::F32)
            .unwrap();
        let mut worst = [0.0f64; 4];
        for (i, inst) in set.iter().enumerate() {
            let cpu = cpu_steps(inst, scheme, dt, steps);
            let s = scaled_error(&gpu[i], &cpu);
            let phi = state_error(&gpu[i], &cpu)[2] * TAU;
            eprintln!(
                "f32 {} instance {i}: body q {:.1e}, body v {:.1e} (of their scales), phidot {:.1e}, phi {:.1e} rad",
                scheme.name(), s[0], s[1], s[2], phi
            );
            for k in 0..3 {
                worst[k] = worst[k].max(s[k]);
            }
            worst[3] = worst[3].max(phi);
        }
        // Measured on llvmpipe (docs/GPU.md), explicit: ≤ 5e-5, 2e-4, 6e-6 and 3e-4 rad;
        // implicit: ≤ 5e-5, 2e-4, 6e-6 and 3e-4 rad; bounds 10x that.
        let name = scheme.name();
        assert!(
            worst[0] < 5e-4,
            "f32 {name} body positions off by {:.2e} of their scale",
            worst[0]
        );
        assert!(
            worst[1] < 2e-3,
            "f32 {name} body velocities off by {:.2e} of their scale",
            worst[1]
        );
        assert!(
            worst[2] < 6e-5,
            "f32 {name} phidot off by {:.2e} relative",
            worst[2]
        );
        assert!(
            worst[3] < 3e-3,
            "f32 {name} phi off by {:.2e} rad",
            worst[3]
        );
    }
}

/// The protocol with `t_settle` = `t_average` = `t` s for `scheme` at its step of SCHEMES,
/// from rest and without steady-state detection (what the kernel runs).
fn timing(scheme: Scheme, t: f64) -> Timing {
    let dt = SCHEMES.iter().find(|s| s.0 == scheme).unwrap().1;
    Timing {
        dt,
        t_settle: t,
        t_average: t,
        scheme,
        start: vibromap::linear::warm_start::Start::Rest,
        settle_window: 0.0,
        averaging: Default::default(),
    }
}

/// The tiny protocol: 0.2 s + 0.2 s.
fn tiny_timing(scheme: Scheme) -> Timing {
    timing(scheme, 0.2)
}

fn tiny_study() -> Vec<GpuInstance> {
    let mut v = vec![
        instance(133.2, 10.0, ContactLaw::Paper, DriveKind::Motor, 0.0),
        instance(
            138.0,
            20.0,
            ContactLaw::SpringDashpot,
            DriveKind::Motor,
            1.3,
        ),
        instance(133.2, 20.0, ContactLaw::Paper, DriveKind::Kinematic, 2.5),
        instance(
            138.0,
            10.0,
            ContactLaw::SpringDashpot,
            DriveKind::Kinematic,
            4.0,
        ),
    ];
    v.push(asymmetric(instance(
        134.0,
        15.0,
        ContactLaw::Paper,
        DriveKind::Motor,
        3.3,
    )));
    v
}

fn cpu_stats(set: &[GpuInstance], timing: &Timing) -> Vec<Stats> {
    set.iter()
        .map(|i| run_instance(&i.params, &RunSpec::new(i.omega_ss, *timing), i.phi0, None))
        .collect()
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

/// Statistics of a trajectory that has left the CPU's (the feed contacts are discontinuous and
/// the motion with impacts is chaotic: a 1e-12 rad change of φ0 moves the CPU's own
/// velocity_mean by up to 1.5 combined standard errors over this window). The velocity must
/// agree within 4 combined batch-means standard errors, the amplitudes within `amp_rel`.
fn assert_statistically_equal(tag: &str, g: &Stats, c: &Stats, amp_rel: f64, phidot_rel: f64) {
    assert!(!g.diverged && !c.diverged, "{tag}: diverged");
    let se = (g.velocity_stderr.powi(2) + c.velocity_stderr.powi(2)).sqrt();
    let dv = (g.velocity_mean - c.velocity_mean).abs();
    eprintln!(
        "{tag}: velocity {:+.5} vs {:+.5} (diff {:.2} se), amp_x {:.1e}, amp_y {:.1e}, elim {:.1e}/{:.1e}, phidot {:.1e}, foundation {:.1e}, angle {:.3} deg",
        g.velocity_mean,
        c.velocity_mean,
        dv / se,
        rel(g.amp_x, c.amp_x),
        rel(g.amp_y, c.amp_y),
        rel(g.elim1_amp, c.elim1_amp),
        rel(g.elim2_amp, c.elim2_amp),
        rel(g.phidot_mean, c.phidot_mean),
        rel(g.foundation_force_peak, c.foundation_force_peak),
        (g.vibration_angle_deg - c.vibration_angle_deg).abs()
    );
    assert!(
        dv <= 4.0 * se,
        "{tag}: velocity_mean {} vs CPU {} differs by {:.1} standard errors",
        g.velocity_mean,
        c.velocity_mean,
        dv / se
    );
    for (name, a, b) in [
        ("amp_x", g.amp_x, c.amp_x),
        ("amp_y", g.amp_y, c.amp_y),
        ("elim1_amp", g.elim1_amp, c.elim1_amp),
        ("elim2_amp", g.elim2_amp, c.elim2_amp),
        (
            "foundation_force_peak",
            g.foundation_force_peak,
            c.foundation_force_peak,
        ),
    ] {
        assert!(
            rel(a, b) <= amp_rel,
            "{tag}: {name} {a} vs CPU {b} (relative {:.1e} > {amp_rel:.0e})",
            rel(a, b)
        );
    }
    assert!(
        rel(g.phidot_mean, c.phidot_mean) <= phidot_rel,
        "{tag}: phidot_mean {} vs CPU {}",
        g.phidot_mean,
        c.phidot_mean
    );
    assert!(
        (g.vibration_angle_deg - c.vibration_angle_deg).abs() <= 2.0,
        "{tag}: vibration angle {} vs {}",
        g.vibration_angle_deg,
        c.vibration_angle_deg
    );
}

#[test]
fn protocol_statistics_agree_with_the_cpu_on_a_tiny_study() {
    let Some(e) = engine() else { return };
    for (scheme, _, _) in SCHEMES {
        protocol_statistics_agree(e, scheme);
    }
}

fn protocol_statistics_agree(e: &GpuEngine, scheme: Scheme) {
    let name = scheme.name();
    let timing = tiny_timing(scheme);
    let set = tiny_study();
    let cpu = cpu_stats(&set, &timing);
    let mut calls = Vec::new();
    let f32 = e
        .run_protocol(&set, &timing, Precision::F32, &mut |done, total| {
            calls.push((done, total))
        })
        .unwrap();
    assert_eq!(
        calls.last(),
        Some(&(timing.total_steps(), timing.total_steps())),
        "progress ends at the total"
    );
    assert!(
        calls.windows(2).all(|w| w[0].0 < w[1].0),
        "progress is monotonic"
    );
    // f32: amplitudes within 2 %, phidot within 5e-5 (docs/GPU.md), except the explicit
    // scheme's amplitudes, within 5 %: on the asymmetric machine (tests/common/machine.rs,
    // instance 4) its impacting motion over this 0.2 s window is chaotic enough that the CPU's
    // own amp_x moves by 0.4 % for a 1e-9 rad change of φ0 and by 2.1 % for 1e-4 rad, and f32's
    // rounding of the inputs and of every step is a larger perturbation than either: measured
    // f32 3.5 % (f64 0.2 %, and the implicit scheme's f32 2e-5, on the same instance).
    let f32_amp = if scheme == Scheme::Explicit {
        0.05
    } else {
        0.02
    };
    for (i, (g, c)) in f32.iter().zip(&cpu).enumerate() {
        assert_statistically_equal(&format!("f32 {name} instance {i}"), g, c, f32_amp, 5e-5);
    }
    if !has_f64(e) {
        return;
    }
    let f64 = e
        .run_protocol(&set, &timing, Precision::F64, &mut |_, _| {})
        .unwrap();
    for (i, (g, c)) in f64.iter().zip(&cpu).enumerate() {
        assert_statistically_equal(&format!("f64 {name} instance {i}"), g, c, 0.02, 1e-5);
    }
}

/// Without feed the dynamics is smooth, round-off stays round-off, and the f64 statistics over
/// the whole protocol equal the CPU's to ~1e-12.
#[test]
fn f64_protocol_equals_the_cpu_to_round_off_for_smooth_dynamics() {
    let Some(e) = engine() else { return };
    for (scheme, _, _) in SCHEMES {
        smooth_protocol_agrees(e, scheme);
    }
}

fn smooth_protocol_agrees(e: &GpuEngine, scheme: Scheme) {
    let name = scheme.name();
    let timing = tiny_timing(scheme);
    let set = vec![
        instance(133.2, 0.0, ContactLaw::Paper, DriveKind::Motor, 0.5),
        instance(150.0, 0.0, ContactLaw::Paper, DriveKind::Kinematic, 5.0),
        asymmetric(instance(
            140.0,
            0.0,
            ContactLaw::Paper,
            DriveKind::Motor,
            2.0,
        )),
    ];
    let cpu = cpu_stats(&set, &timing);
    let f32 = e
        .run_protocol(&set, &timing, Precision::F32, &mut |_, _| {})
        .unwrap();
    for (i, (g, c)) in f32.iter().zip(&cpu).enumerate() {
        let worst = [
            rel(g.amp_x, c.amp_x),
            rel(g.amp_y, c.amp_y),
            rel(g.elim1_amp, c.elim1_amp),
            rel(g.elim2_amp, c.elim2_amp),
            rel(g.foundation_force_peak, c.foundation_force_peak),
        ]
        .into_iter()
        .fold(0.0, f64::max);
        eprintln!(
            "f32 {name} smooth instance {i}: amplitudes {worst:.1e}, phidot {:.1e}",
            rel(g.phidot_mean, c.phidot_mean)
        );
        assert!(
            worst < 1e-3 && rel(g.phidot_mean, c.phidot_mean) < 1e-5,
            "f32 {name} smooth instance {i}: {g:?} vs {c:?}"
        );
        assert_eq!(g.velocity_mean, 0.0);
    }
    if !has_f64(e) {
        return;
    }
    let f64 = e
        .run_protocol(&set, &timing, Precision::F64, &mut |_, _| {})
        .unwrap();
    for (i, (g, c)) in f64.iter().zip(&cpu).enumerate() {
        let fields = [
            ("phidot_mean", g.phidot_mean, c.phidot_mean),
            ("amp_x", g.amp_x, c.amp_x),
            ("amp_y", g.amp_y, c.amp_y),
            (
                "vibration_angle_deg",
                g.vibration_angle_deg,
                c.vibration_angle_deg,
            ),
            ("elim1_amp", g.elim1_amp, c.elim1_amp),
            ("elim2_amp", g.elim2_amp, c.elim2_amp),
            (
                "throw_coefficient",
                g.throw_coefficient,
                c.throw_coefficient,
            ),
            (
                "foundation_force_peak",
                g.foundation_force_peak,
                c.foundation_force_peak,
            ),
        ];
        let worst = fields
            .iter()
            .map(|(_, a, b)| rel(*a, *b))
            .fold(0.0, f64::max);
        eprintln!("f64 {name} smooth instance {i}: largest relative difference {worst:.1e}");
        for (field, a, b) in fields {
            assert!(
                rel(a, b) < 1e-9,
                "f64 {name} smooth instance {i}: {field} {a} vs CPU {b}"
            );
        }
        assert_eq!(g.settled, c.settled);
    }
}

#[test]
fn a_diverging_instance_is_flagged_and_the_rest_of_the_batch_finishes() {
    let Some(e) = engine() else { return };
    for (scheme, _, _) in SCHEMES {
        diverging_instance_is_flagged(e, scheme);
    }
}

fn diverging_instance_is_flagged(e: &GpuEngine, scheme: Scheme) {
    let timing = timing(scheme, 0.02);
    let mut set = vec![
        instance(133.2, 10.0, ContactLaw::Paper, DriveKind::Motor, 0.0),
        instance(
            138.0,
            20.0,
            ContactLaw::SpringDashpot,
            DriveKind::Kinematic,
            1.0,
        ),
        instance(133.2, 10.0, ContactLaw::Paper, DriveKind::Kinematic, 0.0),
        instance(138.0, 20.0, ContactLaw::Paper, DriveKind::Kinematic, 1.0),
    ];
    // k_s = 1e14 N/m puts the contact frequency at 2e7 rad/s, ω dt = 200 ≫ 2: the explicit
    // scheme blows the feed up to ±∞ and NaN within a few hundred steps.
    set[1].params.feed.stiffness = 1e14;
    // 100 m of eccentricity: the body swings by ~3 m, beyond the 1 m runaway bound.
    set[3].params.vibrator.eccentricity = 100.0;
    let cpu = cpu_stats(&set, &timing);
    let diverged: Vec<bool> = cpu.iter().map(|s| s.diverged).collect();
    assert_eq!(
        diverged,
        [false, true, false, true],
        "{}: the CPU reference diverges on instances 1 and 3",
        scheme.name()
    );
    for precision in [Precision::F32, Precision::F64] {
        if precision == Precision::F64 && !e.supports_f64() {
            continue;
        }
        let st = e
            .run_protocol(&set, &timing, precision, &mut |_, _| {})
            .unwrap();
        for i in [1, 3] {
            assert!(
                st[i].diverged && st[i].velocity_mean.is_nan(),
                "{precision:?} {}: instance {i} must be flagged diverged",
                scheme.name()
            );
        }
        for i in [0, 2] {
            assert!(
                !st[i].diverged,
                "{precision:?} {}: instance {i} diverged",
                scheme.name()
            );
            assert!(
                st[i].velocity_mean.is_finite() && st[i].amp_y > 0.0,
                "{precision:?}: instance {i}: {:?}",
                st[i]
            );
        }
    }
}

/// Results depend neither on the steps per dispatch, nor on how the batch is split into buffer
/// sets, nor on the shape of the workgroup grid (the 2-D grid that covers > 65535 workgroups).
#[test]
fn dispatch_length_buffer_split_and_grid_shape_do_not_change_results() {
    let Some(_) = engine() else { return };
    for (scheme, _, _) in SCHEMES {
        let Some(e) = new_engine() else { return };
        dispatching_does_not_change_results(e, scheme);
    }
}

fn dispatching_does_not_change_results(mut e: GpuEngine, scheme: Scheme) {
    let timing = timing(scheme, 0.01);
    let set: Vec<GpuInstance> = (0..300)
        .map(|i| {
            let law = if i % 2 == 0 {
                ContactLaw::Paper
            } else {
                ContactLaw::SpringDashpot
            };
            instance(
                130.0 + 0.05 * i as f64,
                5.0 + (i % 7) as f64,
                law,
                DriveKind::Motor,
                0.01 * i as f64,
            )
        })
        .collect();
    let reference = e
        .run_protocol(&set, &timing, Precision::F32, &mut |_, _| {})
        .unwrap();
    e.set_max_steps_per_dispatch(333);
    e.set_max_instances_per_buffer(70);
    e.set_workgroups_per_dimension_for_tests(1);
    let mut dispatches = 0;
    let split = e
        .run_protocol(&set, &timing, Precision::F32, &mut |_, _| dispatches += 1)
        .unwrap();
    assert!(
        dispatches as u64 >= timing.total_steps().div_ceil(333),
        "{} steps in dispatches of at most 333 steps",
        timing.total_steps()
    );
    e.set_max_instances_per_buffer(usize::MAX);
    e.set_workgroups_per_dimension_for_tests(2);
    let grid = e
        .run_protocol(&set, &timing, Precision::F32, &mut |_, _| {})
        .unwrap();
    for i in 0..set.len() {
        let name = scheme.name();
        assert_eq!(
            reference[i], split[i],
            "{name} instance {i}: split run differs"
        );
        assert_eq!(
            reference[i], grid[i],
            "{name} instance {i}: 2-D grid run differs"
        );
    }
}

#[test]
fn batches_must_share_the_feed_shape_and_f64_needs_the_feature() {
    let Some(e) = engine() else { return };
    let mut set = tiny_study();
    set[2].params.feed.layers = 3;
    let err = e
        .run_protocol(
            &set,
            &tiny_timing(Scheme::Implicit),
            Precision::F32,
            &mut |_, _| {},
        )
        .unwrap_err();
    assert!(err.to_string().contains("columns x layers"), "{err}");
    assert!(!err.to_string().contains('\n'));
    if !e.supports_f64() {
        let err = e
            .run_steps(&tiny_study(), DT, 1, Scheme::Implicit, Precision::F64)
            .unwrap_err();
        assert!(
            matches!(err, vibromap::engine::gpu::GpuError::NoF64(_)),
            "{err}"
        );
    }
}

#[test]
fn schemes_the_kernel_lacks_are_refused() {
    let Some(e) = engine() else { return };
    for scheme in [Scheme::ImplicitCoupled, Scheme::Rk4] {
        let mut t = tiny_timing(Scheme::Implicit);
        t.scheme = scheme;
        let err = e
            .run_protocol(&tiny_study(), &t, Precision::F32, &mut |_, _| {})
            .unwrap_err();
        assert!(matches!(err, GpuError::Invalid(_)), "{err}");
        assert!(err.to_string().contains(scheme.name()), "{err}");
        let err = e
            .run_steps(&tiny_study(), DT, 1, scheme, Precision::F32)
            .unwrap_err();
        assert!(matches!(err, GpuError::Invalid(_)), "{err}");
    }
}

/// llvmpipe (lavapipe) leaves every loop of an invocation once ~65535 iterations are spent:
/// the engine keeps implicit-scheme dispatches on software adapters below that, and a dispatch
/// that was cut anyway is an error, never a silently shortened run.
#[test]
fn a_dispatch_cut_by_the_driver_loop_limit_is_an_error() {
    let Some(_) = engine() else { return };
    let Some(mut e) = new_engine() else { return };
    if !e.is_software() {
        eprintln!("skipping: {} has no loop limit", e.adapter_name());
        return;
    }
    let set = tiny_study();
    let steps = 2000;
    let capped = e
        .run_steps(
            &set,
            DEFAULT_DT_IMPLICIT,
            steps,
            Scheme::Implicit,
            Precision::F32,
        )
        .unwrap();
    e.set_software_loop_cap_for_tests(false);
    let err = e
        .run_steps(
            &set,
            DEFAULT_DT_IMPLICIT,
            steps,
            Scheme::Implicit,
            Precision::F32,
        )
        .unwrap_err();
    assert!(
        matches!(err, GpuError::Device(_)) && err.to_string().contains("loop"),
        "{err}"
    );
    assert_eq!(capped.len(), set.len());
}

/// The kernel's steady-state detection (`settle_push`) is the CPU's SettleDetector: on smooth
/// dynamics (no feed) the f64 kernel detects at exactly the CPU's step and its statistics equal
/// the CPU's to round-off; f32 detects within one window; the dispatches stop once every
/// instance has finished instead of running to the cap; with a feed the GPU detects before the
/// cap too and its statistics agree.
#[test]
fn steady_state_detection_on_the_gpu_is_the_cpus() {
    let Some(_) = engine() else { return };
    let Some(mut e) = new_engine() else { return };
    e.set_max_steps_per_dispatch(200);
    let timing = Timing {
        dt: DEFAULT_DT_IMPLICIT,
        t_settle: 2.0,
        t_average: 0.1,
        scheme: Scheme::Implicit,
        start: vibromap::linear::warm_start::Start::Warm,
        settle_window: 0.05,
        averaging: Default::default(),
    };
    let smooth = vec![
        instance(133.2, 0.0, ContactLaw::Paper, DriveKind::Motor, 0.5),
        instance(150.0, 0.0, ContactLaw::Paper, DriveKind::Kinematic, 5.0),
        asymmetric(instance(
            140.0,
            0.0,
            ContactLaw::Paper,
            DriveKind::Motor,
            2.0,
        )),
    ];
    let cpu = cpu_stats(&smooth, &timing);
    for (i, c) in cpu.iter().enumerate() {
        assert!(
            c.settle_time < timing.t_settle - 0.5,
            "precondition: CPU instance {i} detects steady state well before the cap ({} s)",
            c.settle_time
        );
    }
    let mut calls = Vec::new();
    let f32 = e
        .run_protocol(&smooth, &timing, Precision::F32, &mut |done, total| {
            calls.push((done, total))
        })
        .unwrap();
    let total = timing.total_steps();
    assert_eq!(
        calls.last(),
        Some(&(total, total)),
        "progress ends at the total"
    );
    // The dispatch before the final progress call already ended past the last instance's
    // window: the run stopped there instead of going on to the cap.
    let latest = f32
        .iter()
        .chain(&cpu)
        .map(|s| s.settle_time)
        .fold(0.0, f64::max)
        + timing.t_average;
    let latest_step = (latest / timing.dt).round() as u64;
    let before_last = calls[calls.len() - 2].0;
    assert!(
        before_last < total && before_last <= latest_step + 200,
        "dispatches went on to step {before_last} of {total} for runs that all end by step {latest_step}"
    );
    for (i, (g, c)) in f32.iter().zip(&cpu).enumerate() {
        assert!(
            (g.settle_time - c.settle_time).abs() <= timing.settle_window + 1e-9,
            "f32 smooth instance {i}: settled at {} s, CPU at {} s",
            g.settle_time,
            c.settle_time
        );
        assert!(
            rel(g.amp_y, c.amp_y) < 1e-3 && rel(g.phidot_mean, c.phidot_mean) < 1e-5,
            "f32 smooth instance {i}: {g:?} vs {c:?}"
        );
    }
    if has_f64(&e) {
        let f64 = e
            .run_protocol(&smooth, &timing, Precision::F64, &mut |_, _| {})
            .unwrap();
        for (i, (g, c)) in f64.iter().zip(&cpu).enumerate() {
            assert_eq!(
                g.settle_time, c.settle_time,
                "f64 smooth instance {i}: detection step"
            );
            for (field, a, b) in [
                ("amp_x", g.amp_x, c.amp_x),
                ("amp_y", g.amp_y, c.amp_y),
                ("phidot_mean", g.phidot_mean, c.phidot_mean),
                ("elim2_amp", g.elim2_amp, c.elim2_amp),
            ] {
                assert!(
                    rel(a, b) < 1e-9,
                    "f64 smooth instance {i}: {field} {a} vs CPU {b}"
                );
            }
        }
    }
    // With a feed: both detect before the cap and agree statistically.
    let fed = vec![instance(
        133.2,
        20.0,
        ContactLaw::Paper,
        DriveKind::Motor,
        0.0,
    )];
    let timing = Timing {
        t_settle: 3.0,
        t_average: 0.5,
        settle_window: 0.25,
        ..timing
    };
    let c = &cpu_stats(&fed, &timing)[0];
    let g = &e
        .run_protocol(&fed, &timing, Precision::F32, &mut |_, _| {})
        .unwrap()[0];
    eprintln!(
        "with feed: CPU settled at {} s, GPU f32 at {} s",
        c.settle_time, g.settle_time
    );
    assert!(c.settle_time < timing.t_settle && g.settle_time < timing.t_settle);
    assert_statistically_equal("f32 with feed, detected", g, c, 0.02, 5e-5);
}

/// Issue 21 item 5: reading one dispatch's `unfinished` counter waits for that submission, not
/// the latest, so the dispatch queued behind it is still running when the read returns (before,
/// `wait_indefinitely()` emptied the queue at every read: the overlap of two in flight was lost
/// whenever steady-state detection was on).
#[test]
fn with_detection_the_next_dispatch_stays_in_flight_while_one_is_read() {
    let Some(_) = engine() else { return };
    let Some(mut e) = new_engine() else { return };
    e.set_max_steps_per_dispatch(100);
    let timing = Timing {
        dt: DEFAULT_DT_IMPLICIT,
        t_settle: 0.2,
        t_average: 0.05,
        scheme: Scheme::Implicit,
        start: vibromap::linear::warm_start::Start::Warm,
        settle_window: 0.1,
        averaging: Default::default(),
    };
    let batch: Vec<GpuInstance> = (0..64)
        .map(|i| {
            instance(
                120.0 + i as f64,
                20.0,
                ContactLaw::Paper,
                DriveKind::Motor,
                0.0,
            )
        })
        .collect();
    let (before, _) = e.reads_overlapped_for_tests();
    e.run_protocol(&batch, &timing, Precision::F32, &mut |_, _| {})
        .unwrap();
    let (reads, overlapped) = e.reads_overlapped_for_tests();
    let reads = reads - before;
    eprintln!("{overlapped} of {reads} read-backs found the next dispatch still in flight");
    // ~80 dispatches of 100 steps, each read while its successor runs; the last one and the
    // final statistics find the queue empty.
    assert!(reads >= 40, "only {reads} read-backs");
    assert!(
        overlapped * 4 >= reads * 3,
        "only {overlapped} of {reads} read-backs left a dispatch in flight"
    );
}

/// Issue 21 item 2: with steady-state detection each dispatch covers only the instances still
/// live at the last read-back (the kernel appends every unfinished instance to the next
/// dispatch's list), and no result changes. The slots dispatched are exactly the live counts
/// that the instances' own end steps give at each read dispatch's boundary (two in flight:
/// dispatch d is sized by the read of dispatch d − 2), and the same batch reversed (every
/// instance in another lane, another workgroup, another place in the lists) and instances run
/// alone give bit-identical statistics.
#[test]
fn compaction_dispatches_only_live_instances_and_changes_no_result() {
    let Some(_) = engine() else { return };
    let Some(mut e) = new_engine() else { return };
    e.set_max_steps_per_dispatch(150);
    let timing = Timing {
        dt: DEFAULT_DT_IMPLICIT,
        t_settle: 0.6,
        t_average: 0.05,
        scheme: Scheme::Implicit,
        start: vibromap::linear::warm_start::Start::Warm,
        settle_window: 0.05,
        averaging: Default::default(),
    };
    // Feed-free instances settle within a few windows, fed ones later or at the cap.
    let batch: Vec<GpuInstance> = (0..96)
        .map(|i| {
            let feed = if i % 3 == 0 { 0.0 } else { 20.0 };
            instance(
                126.0 + 0.2 * i as f64,
                feed,
                ContactLaw::Paper,
                DriveKind::Motor,
                0.0,
            )
        })
        .collect();
    let n = batch.len() as u64;
    let (dispatches_before, slots_before) = e.slots_dispatched_for_tests();
    let mut done = Vec::new();
    let stats = e
        .run_protocol(&batch, &timing, Precision::F32, &mut |d, _| done.push(d))
        .unwrap();
    let (dispatches, slots) = e.slots_dispatched_for_tests();
    let (dispatches, slots) = (dispatches - dispatches_before, slots - slots_before);
    let window = timing.average_steps();
    let end: Vec<u64> = stats
        .iter()
        .map(|s| {
            assert!(!s.diverged);
            (s.settle_time / timing.dt).round() as u64 + window
        })
        .collect();
    let latest = *end.iter().max().unwrap();
    assert!(
        end.iter().filter(|&&x| 2 * x < latest).count() as u64 >= n / 4,
        "precondition: a quarter of the instances end before half of the run, ends {end:?}"
    );
    // The progress calls give the boundary of every dispatch read before the one that found
    // none live (that one reports the total).
    let boundaries = &done[..done.len() - 1];
    let live_after = |j: usize| end.iter().filter(|&&x| x > boundaries[j]).count() as u64;
    let expected: u64 = (0..dispatches as usize)
        .map(|d| if d < 2 { n } else { live_after(d - 2).min(n) })
        .sum();
    assert_eq!(
        slots, expected,
        "{dispatches} dispatches, boundaries {boundaries:?}, ends {end:?}"
    );
    assert!(
        slots * 10 < dispatches * n * 9,
        "compaction saved less than a tenth: {slots} slots in {dispatches} dispatches of {n}"
    );
    eprintln!(
        "{slots} instance slots in {dispatches} dispatches of {n} instances ({:.2} of the full grid)",
        slots as f64 / (dispatches * n) as f64
    );

    let reversed: Vec<GpuInstance> = batch.iter().rev().cloned().collect();
    let back = e
        .run_protocol(&reversed, &timing, Precision::F32, &mut |_, _| {})
        .unwrap();
    for (i, s) in stats.iter().enumerate() {
        assert_eq!(
            s,
            &back[batch.len() - 1 - i],
            "instance {i} differs in the reversed batch"
        );
    }
    for i in [0, 1, 95] {
        let alone = e
            .run_protocol(&batch[i..=i], &timing, Precision::F32, &mut |_, _| {})
            .unwrap();
        assert_eq!(stats[i], alone[0], "instance {i} differs when run alone");
    }
}

/// The batch constants (engine::gpu::abi::BatchCodes: the codes a batch shares are constants of
/// its kernel) change no result beyond round-off. A batch whose instances differ in every code
/// (drive, contact law, feed, linear or Hertzian contact) runs the kernel that reads them all;
/// each instance alone runs one with all of its codes fixed; with the constants off, the one
/// alone runs the generic kernel again. The kernels' text differs only by the arms removed, but
/// a compiler may contract or order the remaining operations differently once they are gone
/// (on lavapipe these states are the same bit for bit; in the 10⁵-instance scale study one row
/// in 10⁵ differs at 3e-8, docs/GPU.md "Batch constants"), so the bound is f32 round-off.
/// Computing the shared codes wrongly (each instance given the first one's) fails here by
/// orders of magnitude (checked).
#[test]
fn a_batch_of_mixed_codes_gives_each_instance_what_it_gets_alone() {
    let Some(_) = engine() else { return };
    let Some(mut e) = new_engine() else { return };
    let set = [
        instance(133.2, 10.0, ContactLaw::Paper, DriveKind::Motor, 0.3),
        hertzian(DriveKind::Kinematic),
        instance(140.0, 0.0, ContactLaw::Paper, DriveKind::Motor, 5.5),
    ];
    let same = |tag: &str, a: &State, b: &State| {
        let err = state_error(a, b);
        // Debug prints every f64 exactly (and ξ's NaN as NaN).
        let bitwise = format!("{a:?}") == format!("{b:?}");
        eprintln!(
            "{tag}: largest relative difference {:.1e}, bit for bit: {bitwise}",
            err.iter().fold(0.0f64, |a, &b| a.max(b))
        );
        assert!(err.iter().all(|&x| x < 1e-4), "{tag}: {err:?}");
    };
    let steps = 300;
    for (scheme, dt, _) in SCHEMES {
        let mixed = e
            .run_steps(&set, dt, steps, scheme, Precision::F32)
            .unwrap();
        for (i, inst) in set.iter().enumerate() {
            let alone = e
                .run_steps(
                    std::slice::from_ref(inst),
                    dt,
                    steps,
                    scheme,
                    Precision::F32,
                )
                .unwrap();
            same(
                &format!(
                    "{} instance {i}: in the mixed batch and alone",
                    scheme.name()
                ),
                &mixed[i],
                &alone[0],
            );
        }
        e.set_batch_constants(false);
        let generic = e
            .run_steps(&set[1..2], dt, steps, scheme, Precision::F32)
            .unwrap();
        e.set_batch_constants(true);
        same(
            &format!("{} instance 1: alone with the constants off", scheme.name()),
            &mixed[1],
            &generic[0],
        );
    }
}

/// The unrolled kernel (what hardware adapters run, engine::wgsl_unroll) on this adapter, with
/// dispatches short enough for llvmpipe's loop limit: f64 equals the CPU to round-off over the
/// short horizon for both schemes, as the loop form does. In f32 its trial forces live in
/// workgroup memory, one lane per invocation (engine::gpu::trial_forces_in_workgroup; only this
/// form has them there): it stays within the loop form's f32 bounds of
/// f32_state_stays_within_its_bound_over_a_short_horizon. That shows the workgroup form runs
/// and integrates correctly; it does not show that each invocation has its own lane: measured on
/// lavapipe with `lane` forced to 0, this test still passed and the feed state equalled the loop
/// form's in 7 of the 8 implicit instances (with no barrier between an invocation's stores and
/// its loads, LLVM may forward each lane's stored values, so the shared words are not read back).
#[test]
fn the_unrolled_kernel_equals_the_cpu_reference_to_round_off() {
    let Some(_) = engine() else { return };
    let Some(mut e) = new_engine() else { return };
    e.set_unrolled_kernel_for_tests(true);
    e.set_max_steps_per_dispatch(200);
    let set = short_horizon_set();
    assert!(vibromap::engine::gpu::trial_forces_in_workgroup(
        Precision::F32,
        set[0].params.feed.columns * set[0].params.feed.layers
    ));
    for (scheme, dt, steps) in SCHEMES {
        let gpu = e
            .run_steps(&set, dt, steps, scheme, Precision::F32)
            .unwrap();
        for (i, inst) in set.iter().enumerate() {
            let cpu = cpu_steps(inst, scheme, dt, steps);
            let s = scaled_error(&gpu[i], &cpu);
            let phi = state_error(&gpu[i], &cpu)[2] * TAU;
            assert!(
                s[0] < 5e-4 && s[1] < 2e-3 && s[2] < 6e-5 && phi < 3e-3,
                "unrolled f32 {} instance {i}: body q {:.1e}, v {:.1e}, phidot {:.1e}, phi {phi:.1e} rad",
                scheme.name(),
                s[0],
                s[1],
                s[2]
            );
        }
    }
    if !has_f64(&e) {
        return;
    }
    for (scheme, dt, steps) in SCHEMES {
        let gpu = e
            .run_steps(&set, dt, steps, scheme, Precision::F64)
            .unwrap();
        for (i, inst) in set.iter().enumerate() {
            let err = state_error(&gpu[i], &cpu_steps(inst, scheme, dt, steps));
            assert!(
                err.iter().all(|&x| x < 1e-9),
                "unrolled f64 {} instance {i}: errors {err:?}",
                scheme.name()
            );
        }
    }
}

/// The unrolled kernel keeps the averaging sums in the `stats` binding, the loop form a private
/// copy per dispatch (engine::gpu::shader::sums_storage_wgsl): the unrolled kernel's protocol
/// statistics agree with the CPU's within the f32 bounds of
/// protocol_statistics_agree_with_the_cpu_on_a_tiny_study, as the loop form's do there.
#[test]
fn the_unrolled_kernels_statistics_agree_with_the_cpu() {
    let Some(_) = engine() else { return };
    let Some(mut e) = new_engine() else { return };
    e.set_unrolled_kernel_for_tests(true);
    e.set_max_steps_per_dispatch(200);
    let timing = tiny_timing(Scheme::Implicit);
    let study = tiny_study();
    let set = [study[0].clone(), study[4].clone()];
    let cpu = cpu_stats(&set, &timing);
    let gpu = e
        .run_protocol(&set, &timing, Precision::F32, &mut |_, _| {})
        .unwrap();
    for (i, (g, c)) in gpu.iter().zip(&cpu).enumerate() {
        assert_statistically_equal(&format!("unrolled f32 instance {i}"), g, c, 0.02, 5e-5);
    }
}

/// The averaging cells' protocol (engine::averaging, issue 33) at a regular point of the
/// default machine: ω_ss = 133.2 rad/s, 20 kg of feed, the paper's law and the motor, from the
/// warm start, settled for `t_settle` without detection, then averaged over at most `t_average`
/// under `averaging`.
fn cells_timing(t_settle: f64, t_average: f64, averaging: Averaging) -> Timing {
    Timing {
        dt: DEFAULT_DT_IMPLICIT,
        t_settle,
        t_average,
        scheme: Scheme::Implicit,
        start: vibromap::linear::warm_start::Start::Warm,
        settle_window: 0.0,
        averaging,
    }
}

fn regular_point() -> GpuInstance {
    instance(133.2, 20.0, ContactLaw::Paper, DriveKind::Motor, 0.0)
}

/// A precision target of `tolerance` m/s on flat cells of 4 turns, from 0.3 s on.
fn flat_target(tolerance: f64) -> Averaging {
    Averaging {
        window: Window::Flat,
        tolerance,
        rel_tolerance: 0.0,
        t_min: 0.3,
        cell_turns: 4,
    }
}

/// The cells' statistics of the GPU against the CPU's: f32 within 3 combined standard errors
/// (the cells' own, calibrated) and its stated error within a quarter of the CPU's; f64 equal
/// to 1e-7 (velocity) and 1e-6 (its error) over these short windows, where the trajectories
/// differ by round-off grown over 1-2 s of impacts (measured on lavapipe: 3e-10 relative after
/// 1.8 s, 2e-5 after 3 s). Both report the window and the target's outcome as the CPU does
/// (f64 to the step; f32 may close its cells in a turn of its own).
fn assert_cells_agree(tag: &str, precision: Precision, g: &Stats, c: &Stats) {
    let se = (g.velocity_stderr.powi(2) + c.velocity_stderr.powi(2)).sqrt();
    let dv = (g.velocity_mean - c.velocity_mean).abs();
    eprintln!(
        "{tag}: velocity {:.6} ± {:.2e} vs CPU {:.6} ± {:.2e} ({:.2} se, relative {:.1e}), average_time {} vs {} s, target_met {:?} vs {:?}",
        g.velocity_mean,
        g.velocity_stderr,
        c.velocity_mean,
        c.velocity_stderr,
        dv / se,
        rel(g.velocity_mean, c.velocity_mean),
        g.average_time,
        c.average_time,
        g.target_met,
        c.target_met
    );
    assert!(!g.diverged, "{tag}: diverged");
    assert_eq!(g.target_met, c.target_met, "{tag}: target_met");
    match precision {
        Precision::F32 => {
            assert!(
                dv <= 3.0 * se,
                "{tag}: {:.1} combined standard errors apart",
                dv / se
            );
            assert!(
                rel(g.velocity_stderr, c.velocity_stderr) < 0.25,
                "{tag}: stderr {} vs CPU {}",
                g.velocity_stderr,
                c.velocity_stderr
            );
        }
        Precision::F64 => {
            assert_eq!(g.average_time, c.average_time, "{tag}: average_time");
            assert!(
                rel(g.velocity_mean, c.velocity_mean) < 1e-7
                    && rel(g.velocity_stderr, c.velocity_stderr) < 1e-6,
                "{tag}: {g:?} vs CPU {c:?}"
            );
        }
    }
}

/// Issue 33 on the GPU: a precision target ends the averaging window where the cells meet it.
/// At the regular point the CPU reference meets 4e-4 m/s after about 0.8 s of the 2 s window
/// (MIN_CELLS = 4 cells of 4 turns, 0.19 s each, after the first partial turn); the GPU meets it
/// too, after t_min and before the window's end, its statistics agree (assert_cells_agree), and
/// its dispatches stop there instead of running on to the cap (a run with a target reads the
/// live count, as one with detection does; the instance left the live list).
#[test]
fn a_precision_target_ends_the_gpu_window_where_its_cells_meet_it() {
    let Some(e) = engine() else { return };
    let timing = cells_timing(1.0, 2.0, flat_target(4e-4));
    let set = [regular_point()];
    let c = &cpu_stats(&set, &timing)[0];
    assert!(
        c.target_met == Some(true) && c.average_time < timing.t_average - 0.5,
        "precondition: the CPU meets the target well before the window's end: {c:?}"
    );
    let total = timing.total_steps();
    for precision in gpu_harness::precisions(e) {
        let mut calls = Vec::new();
        let g = &e
            .run_protocol(&set, &timing, precision, &mut |done, total| {
                calls.push((done, total))
            })
            .unwrap()[0];
        let tag = format!("{} target 4e-4", precision.name());
        assert_cells_agree(&tag, precision, g, c);
        assert!(
            g.average_time >= timing.averaging.t_min && g.average_time < timing.t_average,
            "{tag}: averaged {} s",
            g.average_time
        );
        // The dispatch before the final progress call ended before the instance stopped: the
        // one that found it finished was the last.
        let stop = timing.settle_steps() + (g.average_time / timing.dt).round() as u64;
        assert_eq!(
            calls.last(),
            Some(&(total, total)),
            "{tag}: progress ends at the total"
        );
        let before_last = calls[calls.len() - 2].0;
        assert!(
            before_last < stop,
            "{tag}: dispatches went on to step {before_last} of {total} for a run that stopped at step {stop}"
        );
    }
}

/// A target the cells cannot meet (1e-12 m/s) leaves the window as long as it is, and both
/// engines say the target was not met (`target_met = Some(false)`), with the cells' statistics.
#[test]
fn an_unreachable_target_runs_the_whole_window_on_the_gpu() {
    let Some(e) = engine() else { return };
    let timing = cells_timing(0.5, 1.0, flat_target(1e-12));
    let set = [regular_point()];
    let c = &cpu_stats(&set, &timing)[0];
    assert_eq!(c.target_met, Some(false), "precondition: {c:?}");
    let window = timing.average_steps() as f64 * timing.dt;
    assert_eq!(c.average_time, window);
    for precision in gpu_harness::precisions(e) {
        let g = &e
            .run_protocol(&set, &timing, precision, &mut |_, _| {})
            .unwrap()[0];
        let tag = format!("{} target 1e-12", precision.name());
        assert_cells_agree(&tag, precision, g, c);
        assert_eq!(g.average_time, window, "{tag}: the whole window");
    }
}

/// The taper (cells weighted by exp(−1/(s(1−s))), no target): the GPU's cells are the CPU's,
/// over the whole window.
#[test]
fn the_taper_window_on_the_gpu_is_the_cpus() {
    let Some(e) = engine() else { return };
    let taper = Averaging {
        window: Window::Taper,
        ..Averaging::default()
    };
    let timing = cells_timing(0.5, 1.0, taper);
    let set = [regular_point()];
    let c = &cpu_stats(&set, &timing)[0];
    assert_eq!(c.target_met, None);
    // Precondition: the cells' error, not the batch means' (which the fixed window gives).
    let flat = &cpu_stats(&set, &cells_timing(0.5, 1.0, Averaging::default()))[0];
    assert!(
        rel(c.velocity_stderr, flat.velocity_stderr) > 0.1,
        "precondition: the taper's cells state their own error: {} vs {}",
        c.velocity_stderr,
        flat.velocity_stderr
    );
    for precision in gpu_harness::precisions(e) {
        let g = &e
            .run_protocol(&set, &timing, precision, &mut |_, _| {})
            .unwrap()[0];
        let tag = format!("{} taper", precision.name());
        assert_cells_agree(&tag, precision, g, c);
        assert_eq!(g.average_time, c.average_time, "{tag}: the whole window");
    }
}

/// The unrolled kernel (hardware adapters) keeps the cells in the `stats` binding, the loop
/// form in its private copy of the sums (engine::gpu::shader::sums_storage_wgsl): the unrolled
/// kernel meets the target of a_precision_target_ends_the_gpu_window_where_its_cells_meet_it
/// as the CPU does (dispatches short enough for llvmpipe's loop limit). f64 stops at the CPU's
/// step: a window that ran on to the end of the dispatch in which it met its target (the live
/// list alone dropping it) passes the f32 comparison and fails there (checked).
#[test]
fn the_unrolled_kernel_stops_on_the_target_as_the_cpu() {
    let Some(_) = engine() else { return };
    let Some(mut e) = new_engine() else { return };
    e.set_unrolled_kernel_for_tests(true);
    e.set_max_steps_per_dispatch(200);
    let timing = cells_timing(1.0, 2.0, flat_target(4e-4));
    let set = [regular_point()];
    let c = &cpu_stats(&set, &timing)[0];
    for precision in gpu_harness::precisions(&e) {
        let g = &e
            .run_protocol(&set, &timing, precision, &mut |_, _| {})
            .unwrap()[0];
        let tag = format!("unrolled {} target 4e-4", precision.name());
        assert_cells_agree(&tag, precision, g, c);
        assert!(g.average_time < timing.t_average, "{tag}: {g:?}");
    }
}

/// The adapter is named in words in normal output, not with Rust debug names (issue 12).
#[test]
fn the_adapter_is_named_in_words() {
    let Some(e) = engine() else { return };
    let name = e.adapter_name();
    assert!(
        !name.contains("Cpu)") && !name.contains("Vulkan,"),
        "{name}"
    );
    if e.is_software() {
        assert!(name.ends_with(", software (CPU)"), "{name}");
    }
}

/// `--adapter` picks by name, a name no adapter has is refused naming the flag and the adapters
/// found, and a software adapter is refused without `--allow-software` (issue 9 item 5).
#[test]
fn the_adapter_is_chosen_by_name_and_software_needs_permission() {
    use vibromap::engine::gpu::AdapterChoice;
    let Some(e) = engine() else { return };
    let info = e.adapter_info();
    assert!(!info.name.is_empty() && !info.driver.is_empty(), "{info:?}");
    assert_eq!(info.software, e.is_software());
    let shown = info.to_string();
    assert!(
        shown.contains(&info.driver) && shown.contains(&info.device_type),
        "{shown}"
    );

    let err = GpuEngine::open(&AdapterChoice {
        name: Some("no-such-adapter-xyz".into()),
        allow_software: true,
    })
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("`no-such-adapter-xyz` (--adapter)") && err.contains(&info.name),
        "{err}"
    );

    // A substring of the adapter's name, in another case, finds it.
    let part: String = info.name.chars().take(6).collect::<String>().to_uppercase();
    let picked = GpuEngine::open(&AdapterChoice {
        name: Some(part.clone()),
        allow_software: true,
    })
    .unwrap_or_else(|e| panic!("--adapter {part}: {e}"));
    assert!(
        picked.adapter_info().name.to_uppercase().contains(&part),
        "{:?}",
        picked.adapter_info()
    );

    if info.software {
        let err = GpuEngine::open(&AdapterChoice {
            name: Some(info.name.clone()),
            allow_software: false,
        })
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("software renderer") && err.contains("--allow-software"),
            "{err}"
        );
    }
}

/// Under a target the steady-state detector judges its windows with their own errors (five
/// sub-windows each, `SteadyTolerance::sub_windows`) and a velocity tolerance of three targets
/// (`Timing::steady_tolerance`); the kernel's `settle_push` is its twin: f64 settles at the
/// CPU's step, f32 within a window of it. At 139.5 rad/s, 10 kg (irregular) the sub-windows
/// are what lets the detector close.
#[test]
fn the_gpu_settles_under_a_target_where_the_cpu_does() {
    let Some(e) = engine() else { return };
    let mut timing = cells_timing(4.0, 1.0, flat_target(2e-4));
    timing.settle_window = 0.25;
    let set = [
        regular_point(),
        instance(139.5, 10.0, ContactLaw::Paper, DriveKind::Motor, 0.0),
    ];
    let c = cpu_stats(&set, &timing);
    let without = {
        let mut spec = RunSpec::new(139.5, timing);
        spec.steady_tol.sub_windows = 0;
        run_instance(&set[1].params, &spec, 0.0, None)
    };
    assert!(
        c[1].settle_time < without.settle_time,
        "precondition: the sub-windows let the irregular point settle earlier ({} s) than without them ({} s)",
        c[1].settle_time,
        without.settle_time
    );
    for precision in gpu_harness::precisions(e) {
        let g = e
            .run_protocol(&set, &timing, precision, &mut |_, _| {})
            .unwrap();
        for (k, (g, c)) in g.iter().zip(&c).enumerate() {
            let tag = format!("{} point {k}", precision.name());
            match precision {
                Precision::F64 => assert_eq!(g.settle_time, c.settle_time, "{tag}"),
                Precision::F32 => assert!(
                    (g.settle_time - c.settle_time).abs() <= timing.settle_window + 1e-9,
                    "{tag}: settled {} s against the CPU's {} s",
                    g.settle_time,
                    c.settle_time
                ),
            }
        }
    }
}
