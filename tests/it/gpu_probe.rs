//! Per-function twin tests: every physics function of the kernel, run alone through its probe
//! entry point (`shaders/probe.wgsl`, `engine::gpu::probe`), against its Rust twin on seeded
//! random inputs, for every contact law and drive, both schemes where the function has them,
//! and both precisions.
//!
//! The machine is asymmetric on purpose (tests/common/machine.rs: h ≠ 0, H ≠ 0, l1 ≠ l2,
//! β1 = 30°, β2 = 140°, an anisotropic suspension, m1 ≠ m2): on the default machine (h = H = 0, l1 = l2, cos β1 = sin β1) a swapped cosine or a dropped lever arm
//! gives the same numbers, which is why the end-to-end tests in tests/it/gpu.rs passed such bugs
//! (docs/VALIDATION.md, "Probe twin tests catch…").
//!
//! Bounds: f64 agrees to 1e-12 of each output component's range over the cases (the twins do
//! the same operations in the same order; what is left is sin/cos and contraction round-off:
//! measured ≤ 4e-16 on tests/common/machine.rs (3e-16 on this file's earlier machine), and
//! 1.8e-13 for the prescribed step, whose trough velocity is a difference of two orbit points
//! over dt).
//! f32 runs on the inputs rounded to f32 and agrees to F32_BOUND (5e-4) of that range: a
//! penetration of ~1e-6 m is the difference of positions of ~1e-3 m, which f32 holds to
//! ~1e-10 m, so contact forces carry ~1e-4 (measured: 1.4e-4 for the paper law's 1.5e-6 m
//! penetrations); the column solves and steps to F32_SOLVE_BOUND (2e-3).
//!
//! The engine comes from the one GPU harness (tests/common/gpu.rs): without an adapter every
//! test prints "skipping: <reason>" and passes, unless VIBROMAP_REQUIRE_GPU=1, where it fails;
//! the f64 cases skip on an adapter without SHADER_F64 unless VIBROMAP_REQUIRE_GPU_F64=1.

use crate::common::gpu as gpu_harness;
use crate::common::machine;

use gpu_harness::{engine, new_engine, precisions};
use vibromap::engine::averaging::{cell_estimate, student_t975, taper_weight, Averaging, Window};
use vibromap::engine::gpu::abi::{STATUS_OK, STATUS_UNKNOWN_CODE};
use vibromap::engine::gpu::probe::{Probe, ProbeCase, ProbeResult};
use vibromap::engine::gpu::{CodeOverride, GpuEngine, GpuError, GpuInstance, Precision};
use vibromap::engine::Timing;
use vibromap::linear::warm_start::Start;
use vibromap::model::body::{BodyConsts, BodyState, Drive};
use vibromap::model::column_solve::SolveCounts;
use vibromap::model::eliminators::EliminatorConsts;
use vibromap::model::feed::{ColumnWork, FeedConsts, FeedState, TroughSurface};
use vibromap::model::motor::MotorConsts;
use vibromap::model::vibration::Vibration;
use vibromap::model::{ContactLaw, Conveyor, DriveInput, DriveKind, Params, Scheme, State};

const F64_BOUND: f64 = 1e-12;
const F32_BOUND: f64 = 5e-4;
const F32_SOLVE_BOUND: f64 = 2e-3;
/// Cases per (law, drive) combination.
const CASES: usize = 48;
const COLUMNS: u32 = 3;
const LAYERS: u32 = 3;
const LT: usize = (COLUMNS * LAYERS) as usize;
const DT: f64 = 3.2e-5;

/// SplitMix64: seeded, so every failure can be rerun exactly.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in [a, b).
    fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * ((self.next() >> 11) as f64 / (1u64 << 53) as f64)
    }
    fn signed(&mut self, s: f64) -> f64 {
        self.range(-s, s)
    }
}

/// The tests' one asymmetric machine (tests/common/machine.rs: every coupling of the body on)
/// with this file's feed: a Hertzian exponent for the spring–dashpot law, and an elliptic
/// prescribed orbit.
fn machine(law: ContactLaw, drive: DriveKind) -> Params {
    let mut p = machine::asymmetric();
    p.feed.columns = COLUMNS;
    p.feed.layers = LAYERS;
    p.feed.mass = 15.0;
    p.feed.contact = law;
    if law == ContactLaw::SpringDashpot {
        p.feed.exponent = 1.5;
        p.feed.stiffness = 1e10;
    }
    p.motor.drive = drive;
    p.vibration.amplitude = 2.5e-3;
    p.vibration.angle_deg = 25.0;
    p.vibration.amplitude_normal = 0.8e-3;
    p.vibration.phase_deg = 70.0;
    p.validate().expect("the asymmetric machine is valid");
    p
}

/// A random state of the right scale: body displacements of millimetres, φ away from the wrap,
/// layers stacked with penetrations of a few static penetrations, about a third separated.
fn random_state(rng: &mut Rng, p: &Params, omega: f64) -> State {
    let feed = FeedConsts::new(p);
    let load = p.feed.layers as f64 * feed.layer_mass * p.gravity;
    let delta = 3.0 * (load / feed.stiffness).powf(1.0 / feed.exponent);
    let mut body = BodyState::default();
    for (i, s) in [2e-3, 2e-3, 5e-3, 0.0, 3e-3, 3e-3].into_iter().enumerate() {
        body.q[i] = rng.signed(s);
        body.v[i] = rng.signed(s * 150.0);
    }
    body.q[3] = rng.range(0.5, 5.5);
    body.v[3] = omega + rng.signed(5.0);
    if p.motor.drive == DriveKind::Prescribed {
        // On its orbit, as the drive keeps it (α, f1, f2 stay 0, φ̇ = ω_ss).
        let vib = Vibration::new(p);
        let theta = body.q[3];
        body = BodyState::default();
        body.q[3] = theta;
        body.v[3] = omega;
        let r = vib.displacement(theta);
        let u = vib.velocity(theta, omega);
        body.q[0] = r[0];
        body.q[1] = r[1];
        body.v[0] = u[0];
        body.v[1] = u[1];
    }
    let mut f = FeedState::at_rest(LT);
    let n = p.feed.layers as usize;
    for k in 0..p.feed.columns as usize {
        let mut below = body.q[1] + p.column_arm(k) * body.q[2];
        for j in 0..n {
            let i = k * n + j;
            f.eta[i] = below - delta * rng.range(-0.5, 1.0);
            f.eta_dot[i] = rng.signed(0.2);
            f.xi_dot[i] = rng.signed(0.3);
            below = f.eta[i];
        }
    }
    for r in 0..3 {
        f.reaction[r] = rng.signed(300.0);
    }
    State { body, feed: f }
}

fn to_f32(x: f64) -> f64 {
    x as f32 as f64
}

/// The state as the f32 kernel sees it (rounded to f32), so that the twin computes on the same
/// inputs.
fn rounded(s: &State) -> State {
    let mut s = s.clone();
    s.body
        .q
        .iter_mut()
        .chain(s.body.v.iter_mut())
        .for_each(|x| *x = to_f32(*x));
    for v in [&mut s.feed.eta, &mut s.feed.eta_dot, &mut s.feed.xi_dot] {
        v.iter_mut().for_each(|x| *x = to_f32(*x));
    }
    s.feed.reaction.iter_mut().for_each(|x| *x = to_f32(*x));
    s
}

/// One case and its twin's results.
struct Case {
    case: ProbeCase,
    want: Vec<f64>,
}

/// Builds a case: the random state, `args` drawn from the rng, both rounded for f32; `twin`
/// computes the expected results from the (rounded) state and arguments.
fn case(
    rng: &mut Rng,
    precision: Precision,
    law: ContactLaw,
    drive: DriveKind,
    args: impl FnOnce(&mut Rng, &State, f64) -> Vec<f64>,
    twin: impl FnOnce(&Params, &State, &[f64], f64) -> Vec<f64>,
) -> Case {
    let params = machine(law, drive);
    let omega = rng.range(128.0, 142.0);
    let mut state = random_state(rng, &params, omega);
    let mut a = args(rng, &state, omega);
    let mut omega = omega;
    if precision == Precision::F32 {
        state = rounded(&state);
        a.iter_mut().for_each(|x| *x = to_f32(*x));
        omega = to_f32(omega);
    }
    let want = twin(&params, &state, &a, omega);
    Case {
        case: ProbeCase {
            instance: GpuInstance {
                params,
                omega_ss: omega,
                phi0: 0.0,
                perturbation: None,
            },
            state,
            args: a,
        },
        want,
    }
}

/// The kernel's state words of a CPU state (`state::kernel_state`: ξ left out).
fn kernel_words(s: &State) -> Vec<f64> {
    vibromap::engine::gpu::state::kernel_state(s)
}

/// Largest error of `got` against `want` over every case, per output component relative to
/// that component's largest magnitude over the cases (exactly zero components must be zero).
fn worst(got: &[ProbeResult], want: &[Vec<f64>]) -> (f64, String) {
    let width = want[0].len();
    let mut scale = vec![0.0f64; width];
    for w in want {
        for (s, x) in scale.iter_mut().zip(w) {
            *s = s.max(x.abs());
        }
    }
    let mut worst = (0.0, String::new());
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        for k in 0..width {
            let err = (g.values[k] - w[k]).abs();
            let err = if scale[k] > 0.0 { err / scale[k] } else { err };
            // NaN counts as infinitely wrong.
            if !(err <= worst.0) {
                worst = (
                    if err.is_nan() { f64::INFINITY } else { err },
                    format!(
                        "case {i}, output {k}: GPU {:e}, CPU {:e} (range {:e})",
                        g.values[k], w[k], scale[k]
                    ),
                );
            }
        }
    }
    worst
}

/// Runs `probe` on CASES cases for every contact law × drive (`drives`) and `scheme`, both
/// precisions, and checks every result against its twin within the precision's bound.
#[allow(clippy::too_many_arguments)]
fn check(
    probe: Probe,
    drives: &[DriveKind],
    schemes: &[Scheme],
    seed: u64,
    f32_bound: f64,
    args: impl Fn(&mut Rng, &State, f64) -> Vec<f64>,
    twin: impl Fn(&Params, &State, &[f64], f64, Scheme) -> Vec<f64>,
) {
    let Some(e) = engine() else { return };
    let mut failures = Vec::new();
    for precision in precisions(e) {
        let bound = match precision {
            Precision::F32 => f32_bound,
            Precision::F64 => F64_BOUND,
        };
        for &scheme in schemes {
            for law in ContactLaw::ALL {
                for &drive in drives {
                    let mut rng = Rng(seed);
                    let cases: Vec<Case> = (0..CASES)
                        .map(|_| {
                            case(&mut rng, precision, law, drive, &args, |p, s, a, w| {
                                twin(p, s, a, w, scheme)
                            })
                        })
                        .collect();
                    let probe_cases: Vec<ProbeCase> =
                        cases.iter().map(|c| c.case.clone()).collect();
                    let got = e
                        .run_probe(probe, precision, scheme, &probe_cases)
                        .unwrap_or_else(|err| panic!("{}: {err}", probe.entry()));
                    assert!(
                        got.iter().all(|g| g.status == STATUS_OK),
                        "{}: status",
                        probe.entry()
                    );
                    let want: Vec<Vec<f64>> = cases.into_iter().map(|c| c.want).collect();
                    let (err, at) = worst(&got, &want);
                    let tag = format!(
                        "{} {} {} {} {}",
                        probe.entry(),
                        precision.name(),
                        law.name(),
                        drive.name(),
                        scheme.name()
                    );
                    eprintln!("{tag}: worst relative error {err:.2e}");
                    if !(err <= bound) {
                        failures.push(format!("{tag}: {err:.3e} > {bound:e} at {at}"));
                    }
                }
            }
        }
    }
    assert!(
        failures.is_empty(),
        "GPU and CPU twins differ:\n{}",
        failures.join("\n")
    );
}

const ALL_DRIVES: [DriveKind; 3] = DriveKind::ALL;
const ONE_SCHEME: [Scheme; 1] = [Scheme::Implicit];

fn none(_: &mut Rng, _: &State, _: f64) -> Vec<f64> {
    Vec::new()
}

#[test]
fn feed_normal_force_equals_its_twin() {
    check(
        Probe::FeedNormalForce,
        &ALL_DRIVES,
        &ONE_SCHEME,
        11,
        F32_BOUND,
        |rng, _, _| {
            // δ̇ = 0 exactly in some cases: the paper law's middle branch.
            let rate = if rng.range(0.0, 1.0) < 0.2 {
                0.0
            } else {
                rng.signed(0.5)
            };
            vec![rng.range(1e-7, 2e-5), rate]
        },
        |p, _, a, _, _| vec![FeedConsts::new(p).normal_force(a[0], a[1])],
    );
}

#[test]
fn feed_elastic_force_equals_its_twin() {
    check(
        Probe::FeedElasticForce,
        &ALL_DRIVES[..1],
        &ONE_SCHEME,
        12,
        F32_BOUND,
        |rng, _, _| vec![rng.range(1e-7, 2e-5)],
        |p, _, a, _, _| vec![FeedConsts::new(p).elastic_force(a[0])],
    );
}

#[test]
fn feed_friction_force_equals_its_twin() {
    check(
        Probe::FeedFrictionForce,
        &ALL_DRIVES[..1],
        &ONE_SCHEME,
        13,
        F32_BOUND,
        |rng, _, _| {
            let slip = if rng.range(0.0, 1.0) < 0.2 {
                0.0
            } else {
                rng.signed(0.3)
            };
            vec![rng.range(0.0, 500.0), slip]
        },
        |p, _, a, _, _| vec![FeedConsts::new(p).friction_force(a[0], a[1])],
    );
}

fn surface_args(rng: &mut Rng, s: &State, _: f64) -> Vec<f64> {
    let b = &s.body;
    // The trough's start-of-step position, an end-of-step velocity near the current one.
    vec![
        b.q[1],
        b.v[1] + rng.signed(0.01),
        b.q[2],
        b.v[2] + rng.signed(0.01),
        b.v[0] + rng.signed(0.01),
    ]
}

fn surface(a: &[f64]) -> TroughSurface {
    TroughSurface {
        y: a[0],
        vy: a[1],
        alpha: a[2],
        valpha: a[3],
        vx: a[4],
    }
}

#[test]
fn feed_forces_equal_their_twin() {
    check(
        Probe::FeedForces,
        &ALL_DRIVES[..1],
        &ONE_SCHEME,
        14,
        F32_BOUND,
        surface_args,
        |p, s, a, _, _| {
            let (mut eta_acc, mut xi_acc) = (vec![0.0; LT], vec![0.0; LT]);
            let r = FeedConsts::new(p).forces(&s.feed, surface(a), &mut eta_acc, &mut xi_acc);
            [r.to_vec(), eta_acc, xi_acc].concat()
        },
    );
}

#[test]
fn feed_implicit_step_equals_its_twin_committed_and_as_a_trial() {
    for commit in [true, false] {
        check(
            Probe::FeedImplicitStep,
            &ALL_DRIVES[..1],
            &ONE_SCHEME,
            15 + commit as u64,
            F32_SOLVE_BOUND,
            |rng, s, w| {
                let mut a = surface_args(rng, s, w);
                a.extend([DT, f64::from(commit)]);
                a
            },
            |p, s, a, _, _| {
                let f = FeedConsts::new(p);
                let mut feed = s.feed.clone();
                let mut work = ColumnWork::new(COLUMNS as usize, LAYERS as usize);
                let r = f.implicit_step(&mut feed, surface(a), a[5], &mut work, a[6] != 0.0);
                let SolveCounts {
                    solves,
                    passes,
                    fallbacks,
                } = work.counts;
                [
                    r.to_vec(),
                    feed.eta,
                    feed.eta_dot,
                    feed.xi_dot,
                    vec![solves as f64, passes as f64, fallbacks as f64],
                ]
                .concat()
            },
        );
    }
}

#[test]
fn body_suspension_and_foundation_forces_equal_their_twins() {
    check(
        Probe::BodySuspensionForces,
        &ALL_DRIVES[..1],
        &ONE_SCHEME,
        17,
        F32_BOUND,
        none,
        |p, s, _, _, _| BodyConsts::new(p).suspension_forces(&s.body).to_vec(),
    );
    check(
        Probe::BodyFoundationForce,
        &ALL_DRIVES,
        &ONE_SCHEME,
        18,
        F32_BOUND,
        none,
        |p, s, _, _, _| BodyConsts::new(p).foundation_force(&s.body).to_vec(),
    );
}

#[test]
fn body_unbalance_forces_equal_their_twin() {
    check(
        Probe::BodyUnbalanceForces,
        &ALL_DRIVES[..1],
        &ONE_SCHEME,
        19,
        F32_BOUND,
        |rng, s, _| {
            let (sin, cos) = s.body.q[3].sin_cos();
            vec![sin, cos, s.body.v[3] + rng.signed(1.0)]
        },
        |p, _, a, _, _| {
            BodyConsts::new(p)
                .unbalance_forces(a[0], a[1], a[2])
                .to_vec()
        },
    );
}

#[test]
fn body_solve_equals_its_twin_for_both_drive_inputs() {
    check(
        Probe::BodySolve,
        &ALL_DRIVES[..1],
        &ONE_SCHEME,
        20,
        F32_BOUND,
        |rng, _, _| {
            let phi = rng.range(0.0, std::f64::consts::TAU);
            let (sin, cos) = phi.sin_cos();
            let mut a = vec![sin, cos];
            a.extend((0..6).map(|_| rng.signed(2e4)));
            // Torque (motor) or a prescribed φ̈ (kinematic), half the cases each.
            let torque = rng.range(0.0, 1.0) < 0.5;
            a.extend([
                f64::from(torque),
                rng.signed(if torque { 300.0 } else { 50.0 }),
            ]);
            a
        },
        |p, _, a, _, _| {
            let g: [f64; 6] = std::array::from_fn(|k| a[2 + k]);
            let drive = if a[8] != 0.0 {
                Drive::Torque(a[9])
            } else {
                Drive::Prescribed(a[9])
            };
            BodyConsts::new(p).solve(a[0], a[1], &g, drive).to_vec()
        },
    );
}

#[test]
fn eliminator_forces_equal_their_twin() {
    check(
        Probe::EliminatorForces,
        &ALL_DRIVES[..1],
        &ONE_SCHEME,
        21,
        F32_BOUND,
        none,
        |p, s, _, _, _| {
            let (q, v) = (&s.body.q, &s.body.v);
            EliminatorConsts::new(p)
                .forces([q[4], q[5]], [v[4], v[5]])
                .to_vec()
        },
    );
}

#[test]
fn motor_torque_equals_its_twin() {
    check(
        Probe::MotorTorque,
        &ALL_DRIVES[..1],
        &ONE_SCHEME,
        22,
        F32_BOUND,
        |rng, _, w| vec![w, w + rng.signed(20.0)],
        |p, _, a, _, _| vec![MotorConsts::new(p).torque(a[0], a[1])],
    );
}

#[test]
fn prescribed_displacement_equals_its_twin() {
    check(
        Probe::PrescribedDisplacement,
        &[DriveKind::Prescribed],
        &ONE_SCHEME,
        23,
        F32_BOUND,
        |rng, _, _| vec![rng.range(0.0, 40.0)],
        |p, _, a, _, _| Vibration::new(p).displacement(a[0]).to_vec(),
    );
}

#[test]
fn conveyor_accelerations_equal_their_twin() {
    // The prescribed drive never evaluates them (its trough moves on its orbit).
    check(
        Probe::ConveyorAccelerations,
        &[DriveKind::Motor, DriveKind::Kinematic],
        &ONE_SCHEME,
        24,
        F32_BOUND,
        |rng, _, w| vec![w, rng.signed(50.0)],
        |p, s, a, _, _| {
            let c = Conveyor::new(p);
            let mut out = c.scratch();
            c.accelerations(s, a[0], a[1], &mut out);
            [out.body.to_vec(), out.eta, out.xi].concat()
        },
    );
}

#[test]
fn one_conveyor_step_equals_its_twin_for_every_drive_and_scheme() {
    check(
        Probe::ConveyorStep,
        &ALL_DRIVES,
        &[Scheme::Implicit, Scheme::Explicit],
        25,
        F32_SOLVE_BOUND,
        |_, _, _| vec![DT],
        |p, s, a, w, scheme| {
            let c = Conveyor::new(p);
            let mut scratch = c.scratch();
            let mut s = s.clone();
            c.step(scheme, &mut s, &mut scratch, a[0], DriveInput::constant(w));
            kernel_words(&s)
        },
    );
}

/// The closed cells' sums of `engine::averaging::Cells` for cell means `u` (the twin tests of
/// the cells' statistic draw the means, not the sums, so that the sums are consistent).
fn cell_sums(u: &[f64]) -> Vec<f64> {
    let origin = u[0];
    let (mut sum_y, mut sum_yy, mut sum_lag, mut sum_jy, mut y_last) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (j, &uj) in u.iter().enumerate() {
        let y = uj - origin;
        sum_y += y;
        sum_yy += y * y;
        if j > 0 {
            sum_lag += y * y_last;
        }
        sum_jy += (j + 1) as f64 * y;
        y_last = y;
    }
    vec![
        u.len() as f64,
        origin,
        sum_y,
        sum_yy,
        sum_lag,
        sum_jy,
        y_last,
    ]
}

#[test]
fn the_cells_estimate_equals_its_twin() {
    check(
        Probe::CellEstimate,
        &ALL_DRIVES[..1],
        &ONE_SCHEME,
        26,
        F32_BOUND,
        |rng, _, _| {
            // 2 to 60 cells about a mean velocity, with noise, a drift and a beat of their own
            // (correlated cells: the AR(1) inflation), or all alike (no spread).
            let m = 2 + (rng.next() % 59) as usize;
            let mean = rng.signed(0.4);
            let (noise, drift, beat) = if rng.range(0.0, 1.0) < 0.1 {
                (0.0, 0.0, 0.0)
            } else {
                (rng.range(0.0, 2e-3), rng.signed(1e-4), rng.range(0.0, 1e-3))
            };
            let u: Vec<f64> = (0..m)
                .map(|j| {
                    let j = j as f64;
                    mean + noise * rng.signed(1.0) + drift * j + beat * (0.7 * j).sin()
                })
                .collect();
            cell_sums(&u)
        },
        |_, _, a, _, _| {
            let e = cell_estimate(a[0] as u32, a[1], a[2], a[3], a[4], a[5], a[6])
                .expect("two cells or more");
            vec![e.mean, e.stderr, e.first_half, e.second_half]
        },
    );
}

#[test]
fn student_t975_equals_its_twin() {
    check(
        Probe::StudentT975,
        &ALL_DRIVES[..1],
        &ONE_SCHEME,
        27,
        F32_BOUND,
        |rng, _, _| {
            // Below one degree (clamped), the few cells of a target, many, and the kernel's ∞.
            let dof = match rng.next() % 8 {
                0 => rng.range(0.0, 1.0),
                1 => 1e30,
                2..=4 => (1 + rng.next() % 12) as f64,
                _ => rng.range(1.0, 500.0),
            };
            vec![dof]
        },
        |_, _, a, _, _| vec![student_t975(a[0])],
    );
}

#[test]
fn the_taper_weight_equals_its_twin() {
    check(
        Probe::TaperWeight,
        &ALL_DRIVES[..1],
        &ONE_SCHEME,
        28,
        F32_BOUND,
        |rng, _, _| {
            // Outside, at and near the ends (weights that underflow), and inside.
            let s = match rng.next() % 8 {
                0 => rng.range(-0.5, 0.0),
                1 => [0.0, 1.0][(rng.next() % 2) as usize],
                2 => rng.range(1.0, 1.5),
                3 => rng.range(0.0, 0.02),
                _ => rng.range(0.0, 1.0),
            };
            vec![s]
        },
        |_, _, a, _, _| vec![taper_weight(a[0])],
    );
}

/// An engine of its own: the code override is per engine.
fn engine_with(codes: CodeOverride) -> Option<GpuEngine> {
    let mut e = new_engine()?;
    e.set_code_override_for_tests(codes);
    Some(e)
}

#[test]
fn an_unknown_code_poisons_the_instance_instead_of_running_a_known_branch() {
    let Some(reference) = engine() else { return };
    let unknown_law = CodeOverride {
        contact_law: Some(ContactLaw::ALL.len() as u32 + 5),
        ..Default::default()
    };
    let unknown_drive = CodeOverride {
        drive: Some(DriveKind::ALL.len() as u32 + 5),
        ..Default::default()
    };
    let unknown_scheme = CodeOverride {
        scheme: Some(7),
        ..Default::default()
    };
    for precision in precisions(reference) {
        let mut rng = Rng(30);
        let cases: Vec<ProbeCase> = (0..8)
            .map(|_| {
                case(
                    &mut rng,
                    precision,
                    ContactLaw::Paper,
                    DriveKind::Motor,
                    |_, _, _| vec![DT],
                    |_, _, _, _| Vec::new(),
                )
                .case
            })
            .collect();
        let mut normal = cases.clone();
        normal.iter_mut().for_each(|c| c.args = vec![1e-5, -0.1]);
        // The known codes give plausible, finite numbers and status ok.
        for (probe, cs) in [
            (Probe::FeedNormalForce, &normal),
            (Probe::ConveyorStep, &cases),
        ] {
            let ok = reference
                .run_probe(probe, precision, Scheme::Implicit, cs)
                .unwrap();
            assert!(ok
                .iter()
                .all(|r| r.status == STATUS_OK && r.values.iter().all(|x| x.is_finite())));
        }
        for (codes, probes) in [
            (
                unknown_law,
                vec![
                    (Probe::FeedNormalForce, &normal),
                    (Probe::FeedImplicitStep, &cases),
                    (Probe::ConveyorStep, &cases),
                ],
            ),
            (
                unknown_drive,
                vec![
                    (Probe::BodyFoundationForce, &cases),
                    (Probe::ConveyorAccelerations, &cases),
                    (Probe::ConveyorStep, &cases),
                ],
            ),
            (unknown_scheme, vec![(Probe::ConveyorStep, &cases)]),
        ] {
            let Some(e) = engine_with(codes) else { return };
            for (probe, cs) in probes {
                let mut cs = cs.clone();
                if probe == Probe::FeedImplicitStep {
                    cs.iter_mut().for_each(|c| {
                        c.args = [surface_args(&mut rng, &c.state, 0.0), vec![DT, 1.0]].concat()
                    });
                }
                let got = e
                    .run_probe(probe, precision, Scheme::Implicit, &cs)
                    .unwrap();
                for r in &got {
                    assert_eq!(
                        r.status,
                        STATUS_UNKNOWN_CODE,
                        "{codes:?} {}: status",
                        probe.entry()
                    );
                    assert!(
                        r.values.iter().any(|x| x.is_nan()),
                        "{codes:?} {}: a plausible result {:?} from an unknown code",
                        probe.entry(),
                        r.values
                    );
                }
            }
            // A protocol run refuses the batch, naming the cause.
            let timing = Timing {
                dt: DT,
                t_settle: 0.002,
                t_average: 0.002,
                scheme: Scheme::Implicit,
                start: Start::Rest,
                settle_window: 0.0,
                averaging: Default::default(),
            };
            let err = e
                .run_protocol(
                    &[cases[0].instance.clone()],
                    &timing,
                    precision,
                    &mut |_, _| {},
                )
                .expect_err("an unknown code must not give statistics");
            assert!(
                matches!(&err, GpuError::Device(m) if m.contains("STATUS_UNKNOWN_CODE")),
                "{codes:?}: {err}"
            );
        }
        // The averaging cells' window code, which the kernel with cells reads once the first
        // cell opens (a window of a few turns).
        let unknown_window = CodeOverride {
            window: Some(7),
            ..Default::default()
        };
        let Some(e) = engine_with(unknown_window) else {
            return;
        };
        let timing = Timing {
            dt: DT,
            t_settle: 0.002,
            t_average: 0.1,
            scheme: Scheme::Implicit,
            start: Start::Rest,
            settle_window: 0.0,
            averaging: Averaging {
                window: Window::Taper,
                ..Default::default()
            },
        };
        let err = e
            .run_protocol(
                &[cases[0].instance.clone()],
                &timing,
                precision,
                &mut |_, _| {},
            )
            .expect_err("an unknown window code must not give statistics");
        assert!(
            matches!(&err, GpuError::Device(m) if m.contains("STATUS_UNKNOWN_CODE")),
            "{unknown_window:?}: {err}"
        );
    }
}

/// The kernel's functions that have no probe of their own, each with the reason: what covers
/// it, or why it is no physics. A function of the kernel in neither this list nor
/// [`Probe::ALL`] (with a twin test here) fails
/// `every_kernel_function_has_a_probe_twin_or_a_stated_reason`.
const NO_PROBE: &[(&str, &str)] = &[
    // The instance and its status words.
    ("unknown_code", "the default: arm of every switch: an_unknown_code_poisons_the_instance_instead_of_running_a_known_branch"),
    ("scheme_code", "a batch constant or run.scheme: every conveyor_step probe (probe kernels fix no code), and tests/it/gpu.rs a_batch_of_mixed_codes_gives_each_instance_what_it_gets_alone"),
    ("drive_code", "a batch constant or GpuParams::drive, as scheme_code"),
    ("contact_law_code", "a batch constant or GpuParams::contact_law, as scheme_code"),
    ("has_feed", "a batch constant or GpuParams::has_feed, as scheme_code"),
    ("linear_elastic", "a batch constant or GpuParams::exponent == 1, as scheme_code"),
    ("note_loop_cut", "the loop-cut flag: tests/it/gpu.rs a_dispatch_cut_by_the_driver_loop_limit_is_an_error"),
    // Helpers of the feed and its column solve, inside the feed probes.
    ("column_arm", "Params::column_arm: through feed_forces and feed_implicit_step (the asymmetric machine's arms)"),
    ("sign_of", "feed.rs sign: through feed_friction_force"),
    ("rate_guess", "the active-set guess: through feed_implicit_step (its solves, passes and fallbacks are compared)"),
    ("column_solve_scale", "BoxQp::scale: through feed_implicit_step"),
    ("thomas_on_free_set", "through feed_implicit_step"),
    ("column_solve", "column_solve::solve: through feed_implicit_step, which returns its counters too"),
    ("column_clamp", "through feed_implicit_step"),
    ("projected_gauss_seidel", "the fallback: through feed_implicit_step (fallbacks compared)"),
    ("feed_commit_trial", "FeedConsts::commit_trial: ends every committing feed_implicit_step (commit = 1 cases), and conveyor_step's implicit step"),
    // The pieces of one step, inside the conveyor_step probe (every drive and scheme).
    ("wrap_angle", "through conveyor_step"),
    ("kinematic_phidot", "through conveyor_step (kinematic drive)"),
    ("conveyor_step_symplectic_euler", "through conveyor_step (explicit scheme)"),
    ("conveyor_step_implicit", "through conveyor_step (implicit scheme)"),
    ("conveyor_step_prescribed", "through conveyor_step (prescribed drive)"),
    ("body_forces_without_feed", "through conveyor_step (implicit scheme)"),
    ("implicit_body_acc", "through conveyor_step (implicit scheme)"),
    ("trough_at", "through conveyor_step (implicit scheme)"),
    ("surface_velocity_change", "through conveyor_step (implicit scheme: the skip test)"),
    // The protocol and the statistics, compared end to end with the CPU's.
    ("feed_mean_velocity", "Conveyor::feed_mean_velocity: through the statistics, tests/it/gpu.rs protocol_statistics_agree_with_the_cpu_on_a_tiny_study"),
    ("has_diverged", "protocol.rs has_diverged: tests/it/gpu.rs a_diverging_instance_is_flagged_and_the_rest_of_the_batch_finishes"),
    ("kahan", "through stats_push"),
    ("stats_push", "StatsAccumulator::push: tests/it/gpu.rs protocol_statistics_agree_with_the_cpu_on_a_tiny_study"),
    ("settle_push", "SettleDetector::push: tests/it/gpu.rs steady_state_detection_on_the_gpu_is_the_cpus"),
    ("cells_push", "Cells::push (it writes the instance's sums, which a probe case has not): tests/it/gpu.rs a_precision_target_ends_the_gpu_window_where_its_cells_meet_it and the_taper_window_on_the_gpu_is_the_cpus"),
    ("stats_meets_target", "StatsAccumulator::meets_target (it reads the run's target): tests/it/gpu.rs a_precision_target_ends_the_gpu_window_where_its_cells_meet_it and an_unreachable_target_runs_the_whole_window_on_the_gpu"),
    ("line_drift", "engine::averaging::line_drift: through cell_estimate (its first and second half)"),
    ("averaging_done", "plumbing: the window full or its target met, main's early return and live-list test (tests/it/gpu.rs a_precision_target_ends_the_gpu_window_where_its_cells_meet_it)"),
    // Moving words, no physics.
    ("load_loop_stats", "plumbing: the step loop's part of GpuStats, LoopStats (tests/it/gpu.rs protocol tests)"),
    ("store_loop_stats", "plumbing, as load_loop_stats"),
    ("load_sums", "plumbing: the loop form's private copy of the averaging sums (engine::gpu::shader::sums_storage_wgsl; tests/it/gpu.rs protocol tests run the loop form on software adapters, the unrolled one in the_unrolled_kernel_equals_the_cpu_reference_to_round_off)"),
    ("store_sums", "plumbing, as load_sums"),
    ("set_lane", "plumbing: the lane of the trial forces in workgroup memory (engine::gpu::shader::trial_storage_wgsl)"),
    ("load_state", "generated by engine::gpu::state: tests/it/gpu.rs f64_state_equals_the_cpu_reference_to_round_off_over_a_short_horizon reads states back"),
    ("store_state", "generated by engine::gpu::state, as load_state"),
    ("main", "the entry point: every tests/it/gpu.rs test"),
    // The precision prelude's math.
    ("real_kernel_sin", "prelude: through real_sin_cos"),
    ("real_kernel_cos", "prelude: through real_sin_cos"),
    ("real_sin_cos", "prelude: through body_unbalance_forces' callers, prescribed_displacement and conveyor_step"),
    ("real_pow", "prelude: through feed_elastic_force (the spring-dashpot machine's exponent 1.5)"),
    ("real_is_finite", "prelude: through has_diverged"),
    ("real_exp", "prelude: through taper_weight"),
];

/// Names of the functions `src` defines (`fn NAME(` outside comments).
fn wgsl_functions(src: &str) -> Vec<String> {
    let mut names = Vec::new();
    for line in src.lines() {
        let code = line.split("//").next().unwrap_or("");
        let mut rest = code;
        while let Some(at) = rest.find("fn ") {
            let boundary =
                at == 0 || !rest[..at].ends_with(|c: char| c.is_alphanumeric() || c == '_');
            let tail = &rest[at + 3..];
            let name: String = tail
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            if boundary && !name.is_empty() && tail[name.len()..].trim_start().starts_with('(') {
                names.push(name);
            }
            rest = tail;
        }
    }
    names
}

#[test]
fn every_kernel_function_has_a_probe_twin_or_a_stated_reason() {
    use vibromap::engine::gpu::probe::probe_source;
    use vibromap::engine::gpu::shader_source;
    let kernel = shader_source(Precision::F32, COLUMNS, LAYERS);
    let functions = wgsl_functions(&kernel);
    let probes = wgsl_functions(&probe_source(Precision::F32, COLUMNS, LAYERS, false));
    let twins = include_str!("gpu_probe.rs");
    let mut problems = Vec::new();
    for name in &functions {
        if functions.iter().filter(|n| *n == name).count() > 1 {
            problems.push(format!("`{name}` is defined more than once"));
        }
        let probe = Probe::ALL
            .into_iter()
            .find(|p| p.entry() == format!("probe_{name}"));
        let reason = NO_PROBE.iter().find(|(n, _)| n == name);
        match (probe, reason) {
            (Some(p), None) => {
                if !probes.contains(&p.entry().to_string()) {
                    problems.push(format!("`{name}`: shaders/probe.wgsl has no `{}`", p.entry()));
                }
                // A twin test of this file runs the probe (the list's own mentions aside).
                if twins.matches(&format!("Probe::{p:?},")).count() == 0 {
                    problems.push(format!("`{name}`: no test here runs Probe::{p:?}"));
                }
            }
            (Some(_), Some(_)) => problems.push(format!(
                "`{name}` has a probe and a reason in NO_PROBE: drop the reason"
            )),
            (None, Some((_, why))) => assert!(!why.is_empty()),
            (None, None) => problems.push(format!(
                "`{name}` has no probe twin (shaders/probe.wgsl, Probe, a test here) and no reason in NO_PROBE"
            )),
        }
    }
    for (name, _) in NO_PROBE {
        if !functions.iter().any(|f| f == name) {
            problems.push(format!(
                "NO_PROBE names `{name}`, which the kernel does not define"
            ));
        }
    }
    for p in Probe::ALL {
        let name = p.entry().strip_prefix("probe_").unwrap();
        if !functions.iter().any(|f| f == name) {
            problems.push(format!(
                "Probe::{p:?} probes `{name}`, which the kernel does not define"
            ));
        }
    }
    assert!(
        functions.len() > NO_PROBE.len(),
        "the kernel's functions were not found"
    );
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}
