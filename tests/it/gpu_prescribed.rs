//! The GPU kernel's prescribed-vibration branch (`conveyor_step_prescribed`) against the CPU's
//! `Conveyor::step_prescribed` (issue 14). The one GPU harness (tests/common/gpu.rs): without an
//! adapter it prints "skipping: <reason>" and passes, unless VIBROMAP_REQUIRE_GPU=1 (CI), where
//! it fails; the f64 comparison skips without SHADER_F64 unless VIBROMAP_REQUIRE_GPU_F64=1.

use crate::common::gpu as gpu_harness;

use gpu_harness::{engine, has_f64};
use vibromap::engine::gpu::{GpuInstance, Precision};
use vibromap::engine::{run_instance, RunSpec, Stats, Timing};
use vibromap::linear::warm_start::Start;
use vibromap::model::{ContactLaw, DriveKind, Params, Scheme};

/// A prescribed straight-line vibration of throw number Γ at β (ω_ss = 133.2 rad/s), with an
/// optional normal component (an ellipse), on a `columns` × `layers` feed.
fn instance(
    gamma: f64,
    beta: f64,
    normal: f64,
    law: ContactLaw,
    shape: (u32, u32),
    phi0: f64,
) -> GpuInstance {
    let omega: f64 = 133.2;
    let mut p = Params::default();
    p.motor.drive = DriveKind::Prescribed;
    p.vibration.amplitude = gamma * p.gravity / (omega * omega * beta.to_radians().sin());
    p.vibration.angle_deg = beta;
    p.vibration.amplitude_normal = normal;
    p.feed.contact = law;
    p.feed.columns = shape.0;
    p.feed.layers = shape.1;
    p.feed.restitution = 0.05;
    p.validate().unwrap();
    GpuInstance {
        params: p,
        omega_ss: omega,
        phi0,
        perturbation: None,
    }
}

fn timing(scheme: Scheme, dt: f64) -> Timing {
    Timing {
        dt,
        t_settle: 0.5,
        t_average: 0.5,
        scheme,
        start: Start::Warm,
        settle_window: 0.0,
        averaging: Default::default(),
    }
}

fn compare(tag: &str, g: &Stats, c: &Stats, v_tol: f64, amp_rel: f64) {
    let se = (g.velocity_stderr.powi(2) + c.velocity_stderr.powi(2)).sqrt();
    let dv = (g.velocity_mean - c.velocity_mean).abs();
    let dthrow = (g.throw_coefficient - c.throw_coefficient).abs() / c.throw_coefficient;
    eprintln!(
        "{tag}: v {:+.6} vs CPU {:+.6} (diff {:.2e} = {:.2} se), throw {:.6} vs {:.6} ({:.1e}), angle {:.4} vs {:.4}",
        g.velocity_mean,
        c.velocity_mean,
        dv,
        dv / se.max(1e-300),
        g.throw_coefficient,
        c.throw_coefficient,
        dthrow,
        g.vibration_angle_deg,
        c.vibration_angle_deg
    );
    assert!(!g.diverged && !c.diverged, "{tag}: diverged");
    assert!(
        dv <= v_tol,
        "{tag}: velocity {} vs CPU {}",
        g.velocity_mean,
        c.velocity_mean
    );
    assert!(dthrow <= amp_rel, "{tag}: throw coefficient");
    assert!(
        (g.amp_x - c.amp_x).abs() <= amp_rel * c.amp_x,
        "{tag}: amp_x"
    );
    assert!(
        (g.phidot_mean - c.phidot_mean).abs() <= 1e-5 * c.phidot_mean,
        "{tag}: phidot"
    );
    assert_eq!(g.foundation_force_peak, 0.0, "{tag}: no suspension");
}

#[test]
fn the_prescribed_vibration_on_the_gpu_equals_the_cpu() {
    let Some(e) = engine() else { return };
    // Each batch has one feed shape; both laws, both regimes, an ellipse, both schemes.
    let sets: Vec<(Scheme, f64, Vec<GpuInstance>)> = vec![
        (
            Scheme::Implicit,
            1.6e-5,
            vec![
                instance(0.7, 45.0, 0.0, ContactLaw::Paper, (1, 1), 0.0),
                instance(2.0, 30.0, 0.0, ContactLaw::Paper, (1, 1), 1.0),
                instance(1.6, 45.0, 0.0, ContactLaw::SpringDashpot, (1, 1), 2.0),
                instance(1.4, 30.0, 3e-4, ContactLaw::Paper, (1, 1), 0.5),
            ],
        ),
        (
            Scheme::Implicit,
            1.6e-5,
            vec![
                instance(1.36, 30.0, 0.0, ContactLaw::Paper, (5, 4), 0.0),
                instance(2.2, 33.0, 0.0, ContactLaw::SpringDashpot, (5, 4), 3.0),
            ],
        ),
        (
            Scheme::Explicit,
            1e-5,
            vec![
                instance(0.7, 45.0, 0.0, ContactLaw::SpringDashpot, (1, 1), 0.0),
                instance(2.0, 30.0, 0.0, ContactLaw::SpringDashpot, (1, 1), 1.0),
            ],
        ),
    ];
    for (scheme, dt, set) in sets {
        let t = timing(scheme, dt);
        let cpu: Vec<Stats> = set
            .iter()
            .map(|i| run_instance(&i.params, &RunSpec::new(i.omega_ss, t), i.phi0, None))
            .collect();
        let f32 = e
            .run_protocol(&set, &t, Precision::F32, &mut |_, _| {})
            .unwrap();
        for (k, (g, c)) in f32.iter().zip(&cpu).enumerate() {
            // f32 on a periodic (not chaotic) motion: the velocity within 3 % + 1 mm/s, the
            // orbit within 1e-4.
            let tol = 0.03 * c.velocity_mean.abs() + 1e-3;
            compare(&format!("f32 {} #{k}", scheme.name()), g, c, tol, 1e-4);
        }
        if !has_f64(e) {
            continue;
        }
        let f64 = e
            .run_protocol(&set, &t, Precision::F64, &mut |_, _| {})
            .unwrap();
        for (k, (g, c)) in f64.iter().zip(&cpu).enumerate() {
            // f64: the kernel is the CPU step to round-off (its sin/cos are the prelude's).
            // The 5 × 4 feed bounces chaotically (layers on layers): there the velocity agrees
            // statistically, within 4 combined standard errors, as in tests/it/gpu.rs.
            let se = (g.velocity_stderr.powi(2) + c.velocity_stderr.powi(2)).sqrt();
            let chaotic = set[k].params.feed.layers > 1;
            let tol = if chaotic {
                4.0 * se
            } else {
                1e-9 * c.velocity_mean.abs() + 1e-12
            };
            compare(&format!("f64 {} #{k}", scheme.name()), g, c, tol, 1e-9);
        }
    }
}
