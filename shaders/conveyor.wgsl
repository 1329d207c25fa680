// vibromap GPU kernel: one conveyor instance per invocation, integrated with a scheme of the
// CPU reference (src/model/conveyor.rs: Scheme::Implicit or Scheme::Explicit, chosen by
// run.scheme) through the protocol of src/engine/protocol.rs and src/engine/cpu.rs, with the
// statistics of src/engine/stats.rs accumulated on the fly.
//
// This file is written once for both precisions. `vibromap::engine::gpu::shader_source`
// prepends
//   * the header of src/engine/gpu/abi.rs (`abi::header`): the batch's feed shape (N_COLUMNS,
//     N_LAYERS), every code the host writes (SCHEME_*, CONTACT_*, DRIVE_*, FLAG_*, STATUS_*),
//     the state's layout (STATE_LEN, STATE_FEED_OFFSET, the coordinate indices X … F2), the
//     column solve's set codes and bounds (FREE, AT_LO, AT_HI, COLUMN_MAX_PASSES,
//     FALLBACK_SWEEPS), the implicit step's RATE_GUESS_TOLERANCE, IMPLICIT_PASSES and
//     IMPLICIT_SKIP_TOLERANCE, and the divergence test's CHECK_EVERY, RUNAWAY_DISPLACEMENT and
//     FEED_BOUND: each with one Rust source, none of them spelt here;
//   * a precision prelude (shaders/real_f32.wgsl or shaders/real_f64.wgsl) that defines
//     `alias real = f32|f64;`, TAU, REAL_EPSILON, REAL_UNBOUNDED, real_sin_cos, real_pow and
//     real_is_finite.
//
// The structs below are mirrored byte for byte by src/engine/gpu/layout.rs (a unit test there
// parses this file with naga and compares offsets and sizes). Each physics function is named
// after its Rust twin and does the same floating-point operations in the same order
// (tests/gpu_probe.rs runs each one alone against its twin, shaders/probe.wgsl).
//
// Every branch on a code the host writes is a `switch` whose `default:` calls unknown_code():
// a code without a case (a contact law or drive added on the Rust side only) poisons the
// instance (STATUS_UNKNOWN_CODE, a NaN result) instead of running some other case's physics.
// A function no instance of some code reaches (the body's equations under DRIVE_PRESCRIBED) has
// no case for it either.

const LAYERS_TOTAL: u32 = N_COLUMNS * N_LAYERS;

struct GpuParams {
    total_mass: real,
    unbalance: real,
    rotor_inertia: real,
    body_inertia: real,
    k_x: real,
    k_y: real,
    b_x: real,
    b_y: real,
    l1: real,
    l2: real,
    hitch: real,
    trough_height: real,
    m1: real,
    m2: real,
    k_f1: real,
    k_f2: real,
    b_f1: real,
    b_f2: real,
    c1: real,
    s1: real,
    c2: real,
    s2: real,
    breakover_torque: real,
    breakover_slip: real,
    layer_mass: real,
    stiffness: real,
    exponent: real,
    restitution_sq: real,
    damping: real,
    friction: real,
    gravity: real,
    arm_centre: real,
    column_spacing: real,
    omega_ss: real,
    phi0: real,
    vib_xs: real,
    vib_xc: real,
    vib_ys: real,
    vib_yc: real,
    contact_law: u32,
    drive: u32,
    has_feed: u32,
    pad0: u32,
}

struct GpuRun {
    dt: real,
    unit: real,
    steady_velocity_abs: real,
    steady_velocity_rel: real,
    steady_amp_rel: real,
    n_instances: u32,
    first_step: u32,
    step_count: u32,
    n_settle: u32,
    n_total: u32,
    window_steps: u32,
    flags: u32,
    scheme: u32,
    settle_window_steps: u32,
    pad0: u32,
}

struct GpuStats {
    batch_sum: array<real, N_BATCHES>,
    batch_sum_c: array<real, N_BATCHES>,
    phidot_sum: real,
    phidot_sum_c: real,
    origin_x: real,
    origin_y: real,
    sx: real,
    sy: real,
    sxx: real,
    syy: real,
    sxy: real,
    sx_c: real,
    sy_c: real,
    sxx_c: real,
    syy_c: real,
    sxy_c: real,
    min: array<real, 4>,
    max: array<real, 4>,
    y_half_min: array<real, 2>,
    y_half_max: array<real, 2>,
    foundation_peak: real,
    settle_velocity_sum: real,
    settle_min: array<real, 2>,
    settle_max: array<real, 2>,
    settle_previous: array<real, 3>,
    count: u32,
    status: u32,
    diverged_step: u32,
    solves: u32,
    passes: u32,
    fallbacks: u32,
    loop_cut: u32,
    settle_count: u32,
    settle_windows: u32,
    settle_end: u32,
}

@group(0) @binding(0) var<uniform> run: GpuRun;
@group(0) @binding(1) var<storage, read> params: array<GpuParams>;
// Structure of arrays: element e (0..STATE_LEN: q, v, η, η̇, ξ̇, reaction, the order of the CPU's
// `flatten` without ξ, which no output reads and the kernel therefore does not integrate;
// layout::state_len) of instance i lives at e * run.n_instances + i, so neighbouring
// invocations touch neighbouring words.
@group(0) @binding(2) var<storage, read_write> state: array<real>;
@group(0) @binding(3) var<storage, read_write> stats: array<GpuStats>;
// Instances of this buffer set still settling or averaging at the end of the dispatch (the host
// zeroes it before each dispatch and stops once a dispatch leaves it at zero).
@group(0) @binding(4) var<storage, read_write> unfinished: atomic<u32>;

// The instance this invocation integrates, held in private memory for a whole dispatch.
var<private> p: GpuParams;
var<private> q: array<real, 6>;
var<private> v: array<real, 6>;
var<private> eta: array<real, LAYERS_TOTAL>;
var<private> eta_dot: array<real, LAYERS_TOTAL>;
var<private> xi_dot: array<real, LAYERS_TOTAL>;
// FeedState::reaction: the feed's reaction on (x, y, α) over the last implicit step.
var<private> reaction: array<real, 3>;
// Accelerations (src/model/conveyor.rs Accelerations).
var<private> acc_body: array<real, 6>;
var<private> eta_acc: array<real, LAYERS_TOTAL>;
var<private> xi_acc: array<real, LAYERS_TOTAL>;
var<private> st: GpuStats;
// The box-constrained QP of one column (column_solve.rs BoxQp) and the solve's scratch
// (feed.rs ColumnWork): off[j] couples j and j + 1.
var<private> qp_diag: array<real, N_LAYERS>;
var<private> qp_off: array<real, N_LAYERS>;
var<private> qp_rhs: array<real, N_LAYERS>;
var<private> qp_lo: array<real, N_LAYERS>;
var<private> qp_hi: array<real, N_LAYERS>;
var<private> qp_set: array<u32, N_LAYERS>;
var<private> qp_x: array<real, N_LAYERS>;
var<private> qp_c_prime: array<real, N_LAYERS>;
var<private> qp_d_prime: array<real, N_LAYERS>;
var<private> col_normal: array<real, N_LAYERS>;
var<private> col_tangential: array<real, N_LAYERS>;
// The interface forces of the last trial pass (feed.rs ColumnWork::trial_forces), layer (j, k) at
// k·n_l + j: committed as they are when the step needs no second pass (feed_commit_trial), so
// that, as on the CPU, the second body–feed pass runs only where IMPLICIT_SKIP_TOLERANCE says so.
// Two words per layer is the least a deferred commit can keep (forces or new velocities).
var<private> trial_normal: array<real, LAYERS_TOTAL>;
var<private> trial_tangential: array<real, LAYERS_TOTAL>;

/// The `default:` arm of every switch on a host-written code: marks the instance
/// STATUS_UNKNOWN_CODE (the host refuses the batch; the step loop stops) and returns a NaN, so
/// that nothing computed from it looks like a result.
fn unknown_code() -> real {
    st.status = STATUS_UNKNOWN_CODE;
    return real(bitcast<f32>(0x7fc00000u | st.status));
}

// ---------------------------------------------------------------- body (src/model/body.rs)

/// BodyConsts::suspension_forces: rows 1–3 of (6) without the unbalance and feed terms.
fn body_suspension_forces() -> array<real, 3> {
    let x = q[X];
    let y = q[Y];
    let a = q[ALPHA];
    let vx = v[X];
    let vy = v[Y];
    let va = v[ALPHA];
    let h = p.hitch;
    let fx = 2.0 * p.k_x * (x + h * a) + 2.0 * p.b_x * (vx + h * va);
    let f_left = p.k_y * (y + p.l1 * a) + p.b_y * (vy + p.l1 * va);
    let f_right = p.k_y * (y - p.l2 * a) + p.b_y * (vy - p.l2 * va);
    return array<real, 3>(-fx, -(f_left + f_right), -fx * h - f_left * p.l1 + f_right * p.l2);
}

/// BodyConsts::foundation_force (N, horizontal and vertical).
fn body_foundation_force() -> vec2<real> {
    var force = vec2<real>(0.0, 0.0);
    switch p.drive {
        case DRIVE_MOTOR, DRIVE_KINEMATIC: {
            let f = body_suspension_forces();
            force = vec2<real>(-f[0], -f[1]);
        }
        // The prescribed drive: no suspension (BodyConsts::prescribed).
        case DRIVE_PRESCRIBED: {}
        default: {
            force.x = unknown_code();
        }
    }
    return force;
}

/// BodyConsts::unbalance_forces: centrifugal terms in rows 1–2 of (6).
fn body_unbalance_forces(phi_sin: real, phi_cos: real, phidot: real) -> vec2<real> {
    let c = p.unbalance * phidot * phidot;
    return vec2<real>(-c * phi_cos, c * phi_sin);
}

/// BodyConsts::solve: closed-form elimination of M q̈ = Q. `torque_drive` selects
/// Drive::Torque(drive_value) (motor) or Drive::Prescribed(drive_value) (kinematic φ̈).
fn body_solve(phi_sin: real, phi_cos: real, gen_force: array<real, 6>, torque_drive: bool, drive_value: real) -> array<real, 6> {
    let me = p.unbalance;
    var a11: real = p.total_mass - p.m1 * p.c1 * p.c1 - p.m2 * p.c2 * p.c2;
    var a12: real = -p.m1 * p.c1 * p.s1 - p.m2 * p.c2 * p.s2;
    var a22: real = p.total_mass - p.m1 * p.s1 * p.s1 - p.m2 * p.s2 * p.s2;
    var r1: real = gen_force[X] - p.c1 * gen_force[F1] - p.c2 * gen_force[F2];
    var r2: real = gen_force[Y] - p.s1 * gen_force[F1] - p.s2 * gen_force[F2];
    if torque_drive {
        let torque = drive_value;
        let g = me / p.rotor_inertia;
        a11 -= g * me * phi_sin * phi_sin;
        a12 -= g * me * phi_sin * phi_cos;
        a22 -= g * me * phi_cos * phi_cos;
        r1 -= g * phi_sin * torque;
        r2 -= g * phi_cos * torque;
    } else {
        let phi_ddot = drive_value;
        r1 -= me * phi_sin * phi_ddot;
        r2 -= me * phi_cos * phi_ddot;
    }
    let det = a11 * a22 - a12 * a12;
    let xdd = (r1 * a22 - r2 * a12) / det;
    let ydd = (a11 * r2 - a12 * r1) / det;
    var phidd: real = drive_value;
    if torque_drive {
        phidd = (drive_value - me * (phi_sin * xdd + phi_cos * ydd)) / p.rotor_inertia;
    }
    return array<real, 6>(
        xdd,
        ydd,
        gen_force[ALPHA] / p.body_inertia,
        phidd,
        gen_force[F1] / p.m1 - (p.c1 * xdd + p.s1 * ydd),
        gen_force[F2] / p.m2 - (p.c2 * xdd + p.s2 * ydd),
    );
}

// ------------------------------------------------ eliminators (src/model/eliminators.rs)

/// EliminatorConsts::forces: Q5, Q6.
fn eliminator_forces() -> vec2<real> {
    return vec2<real>(-p.k_f1 * q[F1] - p.b_f1 * v[F1], -p.k_f2 * q[F2] - p.b_f2 * v[F2]);
}

// ------------------------------------------------------------- motor (src/model/motor.rs)

/// MotorConsts::torque: Kloss's static characteristic (11), ω_max = (1 − s_b) ω_ss.
fn motor_torque(omega_ss: real, phidot: real) -> real {
    let slip = omega_ss - phidot;
    let breakover = p.breakover_slip * omega_ss;
    let denom = breakover * breakover + slip * slip;
    var torque: real = 0.0;
    if denom != 0.0 {
        torque = 2.0 * p.breakover_torque * slip * breakover / denom;
    }
    return torque;
}

// --------------------------------------------------------------- feed (src/model/feed.rs)

// The functions called per layer have one exit each: Mesa lowers an early return of an
// inlined call into a one-trip loop, and llvmpipe's per-invocation loop limit counts those
// (docs/GPU.md), so early returns would shorten the steps a software dispatch may take.

/// Params::column_arm: the lever arm of column k about the mass centre.
fn column_arm(k: u32) -> real {
    return (real(k) - p.arm_centre) * p.column_spacing;
}

/// sgn with sgn(0) = 0 (feed.rs `sign`).
fn sign_of(x: real) -> real {
    return select(select(real(0.0), real(-1.0), x < 0.0), real(1.0), x > 0.0);
}

/// FeedConsts::normal_force for δ > 0: Eq. (8) (`paper`) or the spring-dashpot law.
fn feed_normal_force(delta: real, delta_dot: real) -> real {
    var elastic: real;
    if p.exponent == 1.0 {
        elastic = p.stiffness * delta;
    } else {
        elastic = p.stiffness * real_pow(delta, p.exponent);
    }
    var force: real;
    switch p.contact_law {
        case CONTACT_PAPER: {
            var c_r: real;
            if delta_dot > 0.0 {
                c_r = 1.0;
            } else if delta_dot < 0.0 {
                c_r = p.restitution_sq;
            } else {
                c_r = 0.5 * (1.0 + p.restitution_sq);
            }
            force = elastic * c_r;
        }
        case CONTACT_SPRING_DASHPOT: {
            let f = elastic + p.damping * delta_dot;
            force = select(0.0, f, f > 0.0);
        }
        default: {
            force = unknown_code();
        }
    }
    return force;
}

/// FeedConsts::friction_force (9) on the upper body of a contact.
fn feed_friction_force(normal: real, slip: real) -> real {
    return -p.friction * normal * sign_of(slip);
}

/// FeedConsts::forces: layer accelerations into eta_acc / xi_acc (layer (j, k) at k·n_l + j)
/// and the reaction on the trough as generalised forces on (x, y, α).
fn feed_forces(y: real, vy: real, alpha: real, valpha: real, vx: real) -> array<real, 3> {
    let inv_m = 1.0 / p.layer_mass;
    let surface_xi_dot = vx - p.trough_height * valpha;
    var reaction = array<real, 3>(0.0, 0.0, 0.0);
    for (var k = 0u; k < N_COLUMNS; k++) {
        let arm = column_arm(k);
        let base = k * N_LAYERS;
        var below_eta: real = y + arm * alpha;
        var below_eta_dot: real = vy + arm * valpha;
        var below_xi_dot: real = surface_xi_dot;
        var normal_below: real = 0.0;
        var tangential_below: real = 0.0;
        for (var j = 0u; j < N_LAYERS; j++) {
            let i = base + j;
            let delta = below_eta - eta[i];
            var normal: real = 0.0;
            var tangential: real = 0.0;
            if delta > 0.0 {
                normal = feed_normal_force(delta, below_eta_dot - eta_dot[i]);
                tangential = feed_friction_force(normal, xi_dot[i] - below_xi_dot);
            }
            if j == 0u {
                reaction[0] -= tangential;
                reaction[1] -= normal;
                reaction[2] += p.trough_height * tangential - arm * normal;
            } else {
                eta_acc[i - 1u] = -p.gravity + (normal_below - normal) * inv_m;
                xi_acc[i - 1u] = (tangential_below - tangential) * inv_m;
            }
            normal_below = normal;
            tangential_below = tangential;
            below_eta = eta[i];
            below_eta_dot = eta_dot[i];
            below_xi_dot = xi_dot[i];
        }
        let top = base + N_LAYERS - 1u;
        eta_acc[top] = -p.gravity + normal_below * inv_m;
        xi_acc[top] = tangential_below * inv_m;
    }
    return reaction;
}

/// Conveyor::feed_mean_velocity: mean ξ̇ over all layers.
fn feed_mean_velocity() -> real {
    var s: real = 0.0;
    for (var i = 0u; i < LAYERS_TOTAL; i++) {
        s += xi_dot[i];
    }
    return s / real(LAYERS_TOTAL);
}

// ------------------------------------------------- column solve (src/model/column_solve.rs)

/// Records that a loop ended before its condition said so. Mesa's llvmpipe/lavapipe bounds the
/// loop iterations of one invocation (about 65535 back-edges, all loops together) and silently
/// leaves loops once they are spent; the host sizes software-adapter dispatches below that
/// (docs/GPU.md) and turns a recorded cut into an error instead of a wrong result.
fn note_loop_cut(cut: bool) {
    if cut {
        st.loop_cut = 1u;
    }
}

/// BoxQp::scale: (x_scale, r_scale). Bounds at ±REAL_UNBOUNDED count as infinite.
fn column_solve_scale() -> vec2<real> {
    var x_scale: real = 0.0;
    var r_scale: real = 0.0;
    var diag_max: real = qp_diag[0];
    for (var j = 0u; j < N_LAYERS; j++) {
        if abs(qp_lo[j]) < REAL_UNBOUNDED {
            x_scale = max(x_scale, abs(qp_lo[j]));
        }
        if abs(qp_hi[j]) < REAL_UNBOUNDED {
            x_scale = max(x_scale, abs(qp_hi[j]));
        }
        r_scale = max(r_scale, abs(qp_rhs[j]));
        diag_max = max(diag_max, qp_diag[j]);
    }
    x_scale = max(x_scale, r_scale / diag_max);
    r_scale = max(r_scale, x_scale * max(diag_max, 0.0));
    return vec2<real>(x_scale, r_scale);
}

/// thomas_on_free_set: Thomas' algorithm for A x = b with the rows of bound unknowns replaced
/// by x_j = bound.
fn thomas_on_free_set() {
    for (var j = 0u; j < N_LAYERS; j++) {
        var a: real = 0.0;
        var b: real = 1.0;
        var c: real = 0.0;
        var d: real;
        if qp_set[j] == FREE {
            if j > 0u {
                a = qp_off[j - 1u];
            }
            b = qp_diag[j];
            if j + 1u < N_LAYERS {
                c = qp_off[j];
            }
            d = qp_rhs[j];
        } else if qp_set[j] == AT_LO {
            d = qp_lo[j];
        } else {
            d = qp_hi[j];
        }
        var cp_prev: real = 0.0;
        var dp_prev: real = 0.0;
        if j > 0u {
            cp_prev = qp_c_prime[j - 1u];
            dp_prev = qp_d_prime[j - 1u];
        }
        let denom = b - a * cp_prev;
        qp_c_prime[j] = c / denom;
        qp_d_prime[j] = (d - a * dp_prev) / denom;
    }
    qp_x[N_LAYERS - 1u] = qp_d_prime[N_LAYERS - 1u];
    for (var jj = 1u; jj < N_LAYERS; jj++) {
        let j = N_LAYERS - 1u - jj;
        qp_x[j] = qp_d_prime[j] - qp_c_prime[j] * qp_x[j + 1u];
    }
}

/// column_solve::solve of the private QP (qp_*) into qp_x; qp_set holds the initial guess and
/// returns the final one. Returns (active-set passes, 1 if projected Gauss–Seidel finished it).
fn column_solve() -> vec2<u32> {
    // Every unknown fixed (a column in flight, or friction without normal force): no solve and
    // no pass counted, as on the CPU (the solve would return the bounds too).
    var all_fixed = true;
    for (var j = 0u; j < N_LAYERS; j++) {
        all_fixed = all_fixed && qp_lo[j] == qp_hi[j];
    }
    if all_fixed {
        qp_x = qp_lo;
        return vec2<u32>(0u, 0u);
    }
    var passes = 0u;
    let scale = column_solve_scale();
    // Relative tolerances: the KKT signs are decided beyond round-off of the solve.
    let x_tol = 64.0 * REAL_EPSILON * scale.x;
    let r_tol = 64.0 * REAL_EPSILON * scale.y;
    for (var j = 0u; j < N_LAYERS; j++) {
        if qp_lo[j] == qp_hi[j] {
            qp_set[j] = AT_LO;
        }
    }
    var pass_index = 0u;
    for (; pass_index < COLUMN_MAX_PASSES; pass_index++) {
        passes += 1u;
        thomas_on_free_set();
        var changed = false;
        for (var j = 0u; j < N_LAYERS; j++) {
            // BoxQp::residual r = A x − b at row j, written out where it is used: as a function,
// its row parameter would index qp_* with a run-time index (engine::gpu::unroll).
            var r: real = qp_diag[j] * qp_x[j] - qp_rhs[j];
            if j > 0u {
                r += qp_off[j - 1u] * qp_x[j - 1u];
            }
            if j + 1u < N_LAYERS {
                r += qp_off[j] * qp_x[j + 1u];
            }
            let fixed = qp_lo[j] == qp_hi[j];
            let at = qp_set[j];
            if at == FREE {
                if qp_x[j] < qp_lo[j] - x_tol {
                    qp_set[j] = AT_LO;
                    changed = true;
                } else if qp_x[j] > qp_hi[j] + x_tol {
                    qp_set[j] = AT_HI;
                    changed = true;
                }
            } else if at == AT_LO && !fixed {
                if r < -r_tol {
                    qp_set[j] = FREE;
                    changed = true;
                }
            } else if at == AT_HI {
                if r > r_tol {
                    qp_set[j] = FREE;
                    changed = true;
                }
            }
        }
        if !changed {
            column_clamp();
            return vec2<u32>(passes, 0u);
        }
    }
    note_loop_cut(pass_index < COLUMN_MAX_PASSES);
    projected_gauss_seidel(r_tol);
    return vec2<u32>(passes, 1u);
}

/// column_solve.rs clamp.
fn column_clamp() {
    for (var j = 0u; j < N_LAYERS; j++) {
        qp_x[j] = min(max(qp_x[j], qp_lo[j]), qp_hi[j]);
    }
}

/// column_solve.rs projected_gauss_seidel: from the current x until no unknown moves by more
/// than the tolerance.
fn projected_gauss_seidel(r_tol: real) {
    var sweep = 0u;
    var converged = false;
    for (; sweep < FALLBACK_SWEEPS; sweep++) {
        var largest: real = 0.0;
        for (var j = 0u; j < N_LAYERS; j++) {
            // BoxQp::residual r = A x − b at row j, written out where it is used: as a function,
// its row parameter would index qp_* with a run-time index (engine::gpu::unroll).
            var r: real = qp_diag[j] * qp_x[j] - qp_rhs[j];
            if j > 0u {
                r += qp_off[j - 1u] * qp_x[j - 1u];
            }
            if j + 1u < N_LAYERS {
                r += qp_off[j] * qp_x[j + 1u];
            }

            let new_x = min(max(qp_x[j] - r / qp_diag[j], qp_lo[j]), qp_hi[j]);
            largest = max(largest, abs(new_x - qp_x[j]) * qp_diag[j]);
            qp_x[j] = new_x;
        }
        if largest <= r_tol {
            converged = true;
            break;
        }
    }
    note_loop_cut(!converged && sweep < FALLBACK_SWEEPS);
}

// ------------------------------------------------ implicit feed step (src/model/feed.rs)

/// feed.rs TroughSurface: the trough's start-of-step position, predicted end-of-step velocity.
struct TroughSurface {
    y: real,
    vy: real,
    alpha: real,
    valpha: real,
    vx: real,
}

/// FeedConsts::elastic_force: k_s δ^p of a penetration δ > 0.
fn feed_elastic_force(delta: real) -> real {
    var force: real;
    if p.exponent == 1.0 {
        force = p.stiffness * delta;
    } else {
        force = p.stiffness * real_pow(delta, p.exponent);
    }
    return force;
}

/// Guess of the active set from a start-of-step rate (feed.rs RATE_GUESS_TOLERANCE).
fn rate_guess(rate: real, positive: u32, negative: u32) -> u32 {
    return select(select(FREE, negative, rate < -RATE_GUESS_TOLERANCE), positive, rate > RATE_GUESS_TOLERANCE);
}

/// FeedConsts::implicit_step: one implicit (Moreau–Jean type) step of every column, the normal
/// law and Coulomb friction solved as set-valued laws in the end-of-step velocities. With
/// `commit` false the layer state is left as it was (a trial pass). Returns the reaction on the
/// trough as generalised forces on (x, y, α); adds the solves' passes and fallbacks to st.
fn feed_implicit_step(trough: TroughSurface, dt: real, commit: bool) -> array<real, 3> {
    let m = p.layer_mass;
    let m_over_dt = m / dt;
    let dt_over_m = dt / m;
    let surface_xi_dot = trough.vx - p.trough_height * trough.valpha;
    var r = array<real, 3>(0.0, 0.0, 0.0);
    for (var j = 0u; j < N_LAYERS; j++) {
        qp_diag[j] = select(real(2.0), real(1.0), j == 0u);
        qp_off[j] = -1.0;
    }
    // The implicit dashpot adds m/(c dt) to the diagonal (see docs/MODEL-NOTES.md). The law
    // is decided here, once, not per layer: lo_factor is the lower bound of an elastic
    // contact's force as a fraction of k_s δ^p (R² under the paper's law, 1 under the
    // spring-dashpot law's; times 1 is exact, so both are the CPU's bounds).
    var dashpot = false;
    var lo_factor: real;
    switch p.contact_law {
        case CONTACT_PAPER: {
            lo_factor = p.restitution_sq;
        }
        case CONTACT_SPRING_DASHPOT: {
            dashpot = p.damping > 0.0;
            lo_factor = 1.0;
        }
        default: {
            lo_factor = unknown_code();
            // Through the reaction as well: a NaN bound need not survive the solve's min/max.
            r[0] = lo_factor;
        }
    }
    var kappa: real = 0.0;
    if dashpot {
        kappa = m / (p.damping * dt);
        for (var j = 0u; j < N_LAYERS; j++) {
            qp_diag[j] += kappa;
        }
    }
    for (var k = 0u; k < N_COLUMNS; k++) {
        let arm = column_arm(k);
        let base = k * N_LAYERS;
        let surface_eta = trough.y + arm * trough.alpha;
        let surface_eta_dot = trough.vy + arm * trough.valpha;
        // Normal problem: δ̇⁺ = c − (dt/m) L F with c from the contact-free prediction.
        for (var j = 0u; j < N_LAYERS; j++) {
            let i = base + j;
            var below_eta: real = surface_eta;
            var below_rate_now: real = surface_eta_dot;
            var below_free: real = surface_eta_dot;
            if j > 0u {
                below_eta = eta[i - 1u];
                below_rate_now = eta_dot[i - 1u];
                below_free = eta_dot[i - 1u] - p.gravity * dt;
            }
            let delta = below_eta - eta[i];
            let c = below_free - (eta_dot[i] - p.gravity * dt);
            let rate_now = below_rate_now - eta_dot[i];
            var elastic: real = 0.0;
            if delta > 0.0 {
                elastic = feed_elastic_force(delta);
            }
            if delta <= 0.0 {
                qp_lo[j] = 0.0;
                qp_hi[j] = 0.0;
                qp_rhs[j] = c * m_over_dt;
            } else if dashpot {
                qp_lo[j] = 0.0;
                qp_hi[j] = REAL_UNBOUNDED;
                qp_rhs[j] = kappa * elastic + c * m_over_dt;
            } else {
                qp_lo[j] = lo_factor * elastic;
                qp_hi[j] = elastic;
                qp_rhs[j] = c * m_over_dt;
            }
            qp_set[j] = rate_guess(rate_now, AT_HI, AT_LO);
            if dashpot && delta > 0.0 {
                qp_set[j] = FREE;
            }
        }
        var rep = column_solve();
        st.solves += 1u;
        st.passes += rep.x;
        st.fallbacks += rep.y;
        col_normal = qp_x;
        // Tangential problem: slip⁺ = d + (dt/m) L T, T ∈ −μ F Sgn(slip⁺).
        for (var j = 0u; j < N_LAYERS; j++) {
            qp_diag[j] = select(real(2.0), real(1.0), j == 0u);
        }
        for (var j = 0u; j < N_LAYERS; j++) {
            let i = base + j;
            var below: real = surface_xi_dot;
            if j > 0u {
                below = xi_dot[i - 1u];
            }
            let slip_free = xi_dot[i] - below;
            let bound = p.friction * col_normal[j];
            qp_lo[j] = -bound;
            qp_hi[j] = bound;
            qp_rhs[j] = -slip_free * m_over_dt;
            qp_set[j] = rate_guess(slip_free, AT_LO, AT_HI);
        }
        rep = column_solve();
        st.solves += 1u;
        st.passes += rep.x;
        st.fallbacks += rep.y;
        col_tangential = qp_x;
        if dashpot {
            for (var j = 0u; j < N_LAYERS; j++) {
                qp_diag[j] += kappa;
            }
        }
        // New velocities from the interface forces, positions from the new velocities
        // (feed_commit_trial does the same operations on the kept forces); a trial keeps them.
        if commit {
            for (var j = 0u; j < N_LAYERS; j++) {
                let i = base + j;
                var f_above: real = 0.0;
                var t_above: real = 0.0;
                if j + 1u < N_LAYERS {
                    f_above = col_normal[j + 1u];
                    t_above = col_tangential[j + 1u];
                }
                eta_dot[i] += dt * (-p.gravity) + dt_over_m * (col_normal[j] - f_above);
                xi_dot[i] += dt_over_m * (col_tangential[j] - t_above);
                eta[i] += eta_dot[i] * dt;
            }
        } else {
            for (var j = 0u; j < N_LAYERS; j++) {
                trial_normal[base + j] = col_normal[j];
                trial_tangential[base + j] = col_tangential[j];
            }
        }
        r[0] -= col_tangential[0];
        r[1] -= col_normal[0];
        r[2] += p.trough_height * col_tangential[0] - arm * col_normal[0];
    }
    return r;
}

/// FeedConsts::commit_trial: the state becomes what a committing pass at the last trial's
/// trough makes of it (the committing branch of feed_implicit_step, on the kept forces).
fn feed_commit_trial(dt: real) {
    let dt_over_m = dt / p.layer_mass;
    for (var k = 0u; k < N_COLUMNS; k++) {
        let base = k * N_LAYERS;
        for (var j = 0u; j < N_LAYERS; j++) {
            let i = base + j;
            var f_above: real = 0.0;
            var t_above: real = 0.0;
            if j + 1u < N_LAYERS {
                f_above = trial_normal[i + 1u];
                t_above = trial_tangential[i + 1u];
            }
            eta_dot[i] += dt * (-p.gravity) + dt_over_m * (trial_normal[i] - f_above);
            xi_dot[i] += dt_over_m * (trial_tangential[i] - t_above);
            eta[i] += eta_dot[i] * dt;
        }
    }
}

// ---------------------------------------------------- conveyor (src/model/conveyor.rs)

/// Conveyor::accelerations at the current state into acc_body / eta_acc / xi_acc.
fn conveyor_accelerations(omega_ss: real, phi_ddot: real) {
    let sc = real_sin_cos(q[PHI]);
    let phi_sin = sc.x;
    let phi_cos = sc.y;
    let susp = body_suspension_forces();
    let unb = body_unbalance_forces(phi_sin, phi_cos, v[PHI]);
    let elim = eliminator_forces();
    var feed = array<real, 3>(0.0, 0.0, 0.0);
    if p.has_feed != 0u {
        feed = feed_forces(q[Y], v[Y], q[ALPHA], v[ALPHA], v[X]);
    }
    let gen_force = array<real, 6>(
        susp[0] + unb[0] + feed[0],
        susp[1] + unb[1] + feed[1],
        susp[2] + feed[2],
        0.0,
        elim[0],
        elim[1],
    );
    switch p.drive {
        case DRIVE_MOTOR: {
            acc_body = body_solve(phi_sin, phi_cos, gen_force, true, motor_torque(omega_ss, v[PHI]));
        }
        case DRIVE_KINEMATIC: {
            acc_body = body_solve(phi_sin, phi_cos, gen_force, false, phi_ddot);
        }
        default: {
            acc_body[X] = unknown_code();
        }
    }
}

/// conveyor::wrap_angle: φ into [0, 2π) by a single ±2π.
fn wrap_angle() {
    if q[PHI] >= TAU {
        q[PHI] -= TAU;
    } else if q[PHI] < 0.0 {
        q[PHI] += TAU;
    }
}

/// advance_body's kinematic drive: φ̇ = ω_ss exactly, so round-off does not accumulate in it.
fn kinematic_phidot() {
    switch p.drive {
        case DRIVE_KINEMATIC: {
            v[PHI] = p.omega_ss;
        }
        case DRIVE_MOTOR: {}
        default: {
            v[PHI] = unknown_code();
        }
    }
}

/// Conveyor::step_symplectic_euler (Scheme::Explicit) with a constant ω_ss
/// (DriveInput::constant, so the prescribed φ̈ = (ω_ss − ω_ss)/dt is 0).
fn conveyor_step_symplectic_euler(dt: real) {
    conveyor_accelerations(p.omega_ss, 0.0);
    for (var i = 0u; i < 6u; i++) {
        v[i] += acc_body[i] * dt;
        q[i] += v[i] * dt;
    }
    kinematic_phidot();
    if p.has_feed != 0u {
        for (var i = 0u; i < LAYERS_TOTAL; i++) {
            eta_dot[i] += eta_acc[i] * dt;
            eta[i] += eta_dot[i] * dt;
            xi_dot[i] += xi_acc[i] * dt;
        }
    }
}

/// Conveyor::body_forces_without_feed: rows 1–6 of the generalised force without the feed.
fn body_forces_without_feed(phi_sin: real, phi_cos: real) -> array<real, 6> {
    let susp = body_suspension_forces();
    let unb = body_unbalance_forces(phi_sin, phi_cos, v[PHI]);
    let elim = eliminator_forces();
    return array<real, 6>(susp[0] + unb[0], susp[1] + unb[1], susp[2], 0.0, elim[0], elim[1]);
}

/// The body accelerations of step_implicit's `body_acc` closure: base forces plus a feed
/// reaction, through body_solve with the drive of the step (`torque` for the motor, the
/// prescribed φ̈ = 0 for the kinematic drive).
fn implicit_body_acc(base: array<real, 6>, rf: array<real, 3>, phi_sin: real, phi_cos: real, torque: real) -> array<real, 6> {
    var g = base;
    g[X] += rf[0];
    g[Y] += rf[1];
    g[ALPHA] += rf[2];
    var a: array<real, 6>;
    switch p.drive {
        case DRIVE_MOTOR: {
            a = body_solve(phi_sin, phi_cos, g, true, torque);
        }
        case DRIVE_KINEMATIC: {
            a = body_solve(phi_sin, phi_cos, g, false, 0.0);
        }
        default: {
            a[X] = unknown_code();
        }
    }
    return a;
}

/// step_implicit's `trough_at`: start-of-step position, end-of-step velocity predicted with
/// the body accelerations `a`.
fn trough_at(a: array<real, 6>, dt: real) -> TroughSurface {
    return TroughSurface(q[Y], v[Y] + a[Y] * dt, q[ALPHA], v[ALPHA] + a[ALPHA] * dt, v[X] + a[X] * dt);
}

/// Conveyor::surface_velocity_change: the largest change of the trough surface's velocity
/// under any column between two predictions.
fn surface_velocity_change(a: TroughSurface, b: TroughSurface) -> real {
    let dvy = b.vy - a.vy;
    let dva = b.valpha - a.valpha;
    let dvx = b.vx - a.vx;
    var change: real = 0.0;
    for (var k = 0u; k < N_COLUMNS; k++) {
        let arm = column_arm(k);
        change = max(change, abs(dvy + arm * dva));
    }
    return max(change, abs(dvx - p.trough_height * dva));
}

/// Conveyor::step_implicit with coupled = false (Scheme::Implicit) and a constant ω_ss: the
/// trial pass predicts the trough with the previous step's reaction and keeps its forces; when
/// its own reaction moves that prediction by at most IMPLICIT_SKIP_TOLERANCE under every column
/// (about 98 % of steps) they are committed as they are, otherwise a second pass solves at the
/// corrected prediction and commits. A warp takes the second pass only where one of its lanes
/// needs it; neighbouring instances differ in ω (innermost axis), so they mostly agree.
fn conveyor_step_implicit(dt: real) {
    let sc = real_sin_cos(q[PHI]);
    let phi_sin = sc.x;
    let phi_cos = sc.y;
    let base = body_forces_without_feed(phi_sin, phi_cos);
    var torque: real = 0.0;
    switch p.drive {
        case DRIVE_MOTOR: {
            torque = motor_torque(p.omega_ss, v[PHI]);
        }
        case DRIVE_KINEMATIC: {}
        default: {
            torque = unknown_code();
        }
    }
    var rf = array<real, 3>(0.0, 0.0, 0.0);
    if p.has_feed != 0u {
        let predicted = trough_at(implicit_body_acc(base, reaction, phi_sin, phi_cos, torque), dt);
        let trial = feed_implicit_step(predicted, dt, false);
        let corrected = trough_at(implicit_body_acc(base, trial, phi_sin, phi_cos, torque), dt);
        if surface_velocity_change(predicted, corrected) <= IMPLICIT_SKIP_TOLERANCE {
            feed_commit_trial(dt);
            rf = trial;
        } else {
            rf = feed_implicit_step(corrected, dt, true);
        }
        reaction = rf;
    }
    acc_body = implicit_body_acc(base, rf, phi_sin, phi_cos, torque);
    for (var i = 0u; i < 6u; i++) {
        v[i] += acc_body[i] * dt;
        q[i] += v[i] * dt;
    }
    kinematic_phidot();
}

/// Vibration::displacement: the prescribed trough's (x, y) at phase θ.
fn prescribed_displacement(theta: real) -> vec2<real> {
    let sc = real_sin_cos(theta);
    return vec2<real>(p.vib_xs * sc.x + p.vib_xc * sc.y, p.vib_ys * sc.x + p.vib_yc * sc.y);
}

/// Conveyor::step_prescribed with a constant ω_ss: the phase advances by ω dt, the trough moves
/// to its orbit's point with the step's mean velocity, the feed steps on it (implicit: one
/// committing column pass, the feed does not act back; explicit: forces at the start of the
/// step, symplectic Euler).
fn conveyor_step_prescribed(dt: real) {
    let theta = q[PHI] + 0.5 * (p.omega_ss + p.omega_ss) * dt;
    let r = prescribed_displacement(theta);
    let vx = (r.x - q[X]) / dt;
    let vy = (r.y - q[Y]) / dt;
    if p.has_feed != 0u {
        switch run.scheme {
            case SCHEME_IMPLICIT: {
                reaction = feed_implicit_step(TroughSurface(q[Y], vy, 0.0, 0.0, vx), dt, true);
            }
            case SCHEME_EXPLICIT: {
                reaction = feed_forces(q[Y], v[Y], 0.0, 0.0, v[X]);
                for (var i = 0u; i < LAYERS_TOTAL; i++) {
                    eta_dot[i] += eta_acc[i] * dt;
                    eta[i] += eta_dot[i] * dt;
                    xi_dot[i] += xi_acc[i] * dt;
                }
            }
            default: {
                reaction[0] = unknown_code();
            }
        }
    }
    for (var i = 0u; i < 6u; i++) {
        acc_body[i] = 0.0;
    }
    q[X] = r.x;
    q[Y] = r.y;
    v[X] = vx;
    v[Y] = vy;
    q[PHI] = theta;
    v[PHI] = p.omega_ss;
}

/// Conveyor::step with the scheme of run.scheme (the prescribed drive first), then wrap_angle.
fn conveyor_step(dt: real) {
    switch p.drive {
        case DRIVE_PRESCRIBED: {
            conveyor_step_prescribed(dt);
        }
        case DRIVE_MOTOR, DRIVE_KINEMATIC: {
            switch run.scheme {
                case SCHEME_IMPLICIT: {
                    conveyor_step_implicit(dt);
                }
                case SCHEME_EXPLICIT: {
                    conveyor_step_symplectic_euler(dt);
                }
                default: {
                    q[X] = unknown_code();
                }
            }
        }
        default: {
            q[X] = unknown_code();
        }
    }
    wrap_angle();
}

// ----------------------------------------------------- protocol (src/engine/protocol.rs)

/// protocol.rs has_diverged: non-finite body, |x|, |y|, |f1|, |f2| > RUNAWAY_DISPLACEMENT, or
/// feed η, η̇ non-finite or beyond FEED_BOUND.
fn has_diverged() -> bool {
    var diverged = false;
    for (var i = 0u; i < 6u; i++) {
        diverged = diverged || !real_is_finite(q[i]) || !real_is_finite(v[i]);
    }
    let bound: real = RUNAWAY_DISPLACEMENT;
    diverged = diverged || abs(q[X]) > bound || abs(q[Y]) > bound || abs(q[F1]) > bound || abs(q[F2]) > bound;
    let feed_bound: real = FEED_BOUND;
    for (var i = 0u; i < LAYERS_TOTAL; i++) {
        diverged = diverged || !real_is_finite(eta[i]) || abs(eta[i]) > feed_bound || !real_is_finite(eta_dot[i]) || abs(eta_dot[i]) > feed_bound;
    }
    return diverged;
}

// ------------------------------------------------------- statistics (src/engine/stats.rs)

/// One step of Kahan's compensated sum: returns (new sum, new compensation). `run.unit` is
/// exactly 1 but unknown to the compiler: without it Mesa folds (sum + y) - sum into y and the
/// compensation vanishes (measured: the f32 mean of a constant 133.2 came out as 133.227).
fn kahan(sum: real, comp: real, x: real) -> vec2<real> {
    let y = x - comp;
    let t = (sum + y) * run.unit;
    return vec2<real>(t, (t - sum) - y);
}

/// StatsAccumulator::push of cpu.rs `sample` at the current state.
fn stats_push() {
    // Sample
    let feed_velocity = feed_mean_velocity();
    let x = q[X];
    let y = q[Y];
    let f1 = q[F1];
    let f2 = q[F2];
    let phidot = v[PHI];
    let foundation = body_foundation_force();

    let i = st.count;
    if i == 0u {
        st.origin_x = x;
        st.origin_y = y;
    }
    // batch_of(i) = i * N_BATCHES / steps_total in integers.
    let b = (i * N_BATCHES) / run.window_steps;
    // Predicated over every batch so that the indices are constants (engine::gpu::unroll).
    for (var n = 0u; n < N_BATCHES; n++) {
        if n == b {
            let kb = kahan(st.batch_sum[n], st.batch_sum_c[n], feed_velocity);
            st.batch_sum[n] = kb.x;
            st.batch_sum_c[n] = kb.y;
        }
    }
    var k = kahan(st.phidot_sum, st.phidot_sum_c, phidot);
    st.phidot_sum = k.x;
    st.phidot_sum_c = k.y;
    let dx = x - st.origin_x;
    let dy = y - st.origin_y;
    k = kahan(st.sx, st.sx_c, dx);
    st.sx = k.x;
    st.sx_c = k.y;
    k = kahan(st.sy, st.sy_c, dy);
    st.sy = k.x;
    st.sy_c = k.y;
    k = kahan(st.sxx, st.sxx_c, dx * dx);
    st.sxx = k.x;
    st.sxx_c = k.y;
    k = kahan(st.syy, st.syy_c, dy * dy);
    st.syy = k.x;
    st.syy_c = k.y;
    k = kahan(st.sxy, st.sxy_c, dx * dy);
    st.sxy = k.x;
    st.sxy_c = k.y;
    let vals = array<real, 4>(x, y, f1, f2);
    for (var m = 0u; m < 4u; m++) {
        st.min[m] = min(st.min[m], vals[m]);
        st.max[m] = max(st.max[m], vals[m]);
    }
    let half = select(0u, 1u, 2u * i >= run.window_steps);
    for (var h = 0u; h < 2u; h++) {
        if h == half {
            st.y_half_min[h] = min(st.y_half_min[h], y);
            st.y_half_max[h] = max(st.y_half_max[h], y);
        }
    }
    let f = sqrt(foundation.x * foundation.x + foundation.y * foundation.y);
    st.foundation_peak = max(st.foundation_peak, f);
    st.count = i + 1u;
}

/// SettleDetector::push (stats.rs) of cpu.rs `sample` at the current state: true when this step
/// closes a window whose mean velocity and x, y amplitudes agree with the previous window's.
/// `settle_windows` counts closed windows (the CPU's NaN "no previous window").
fn settle_push() -> bool {
    let feed_velocity = feed_mean_velocity();
    let x = q[X];
    let y = q[Y];
    st.settle_velocity_sum += feed_velocity;
    st.settle_min[0] = min(st.settle_min[0], x);
    st.settle_max[0] = max(st.settle_max[0], x);
    st.settle_min[1] = min(st.settle_min[1], y);
    st.settle_max[1] = max(st.settle_max[1], y);
    st.settle_count += 1u;
    if st.settle_count < run.settle_window_steps {
        return false;
    }
    let velocity = st.settle_velocity_sum / real(run.settle_window_steps);
    let amp_x = 0.5 * (st.settle_max[0] - st.settle_min[0]);
    let amp_y = 0.5 * (st.settle_max[1] - st.settle_min[1]);
    let steady = st.settle_windows > 0u
        && abs(velocity - st.settle_previous[0]) <= run.steady_velocity_abs + run.steady_velocity_rel * abs(velocity)
        && abs(amp_x - st.settle_previous[1]) <= run.steady_amp_rel * amp_x
        && abs(amp_y - st.settle_previous[2]) <= run.steady_amp_rel * amp_y;
    st.settle_previous = array<real, 3>(velocity, amp_x, amp_y);
    st.settle_windows += 1u;
    st.settle_count = 0u;
    st.settle_velocity_sum = 0.0;
    st.settle_min = array<real, 2>(REAL_UNBOUNDED, REAL_UNBOUNDED);
    st.settle_max = array<real, 2>(-REAL_UNBOUNDED, -REAL_UNBOUNDED);
    return steady;
}

// ------------------------------------------------------------------------- entry point

/// The part of GpuStats the settle pipeline (WITH_AVERAGING = false) reads or writes: status,
/// counters, the settle detector. Only this part is loaded and stored there, so the averaging
/// sums (59 of its 77 words in f32, N_BATCHES = 16) are neither loaded nor kept live across its
/// step loop (issue 21 item 3); the full pipeline copies the whole struct.
fn load_settle_stats(idx: u32) {
    st.count = stats[idx].count;
    st.status = stats[idx].status;
    st.diverged_step = stats[idx].diverged_step;
    st.solves = stats[idx].solves;
    st.passes = stats[idx].passes;
    st.fallbacks = stats[idx].fallbacks;
    st.loop_cut = stats[idx].loop_cut;
    st.settle_count = stats[idx].settle_count;
    st.settle_windows = stats[idx].settle_windows;
    st.settle_end = stats[idx].settle_end;
    st.settle_velocity_sum = stats[idx].settle_velocity_sum;
    st.settle_min = stats[idx].settle_min;
    st.settle_max = stats[idx].settle_max;
    st.settle_previous = stats[idx].settle_previous;
}

fn store_settle_stats(idx: u32) {
    stats[idx].count = st.count;
    stats[idx].status = st.status;
    stats[idx].diverged_step = st.diverged_step;
    stats[idx].solves = st.solves;
    stats[idx].passes = st.passes;
    stats[idx].fallbacks = st.fallbacks;
    stats[idx].loop_cut = st.loop_cut;
    stats[idx].settle_count = st.settle_count;
    stats[idx].settle_windows = st.settle_windows;
    stats[idx].settle_end = st.settle_end;
    stats[idx].settle_velocity_sum = st.settle_velocity_sum;
    stats[idx].settle_min = st.settle_min;
    stats[idx].settle_max = st.settle_max;
    stats[idx].settle_previous = st.settle_previous;
}

fn load_state(idx: u32) {
    let n = run.n_instances;
    for (var e = 0u; e < 6u; e++) {
        q[e] = state[e * n + idx];
        v[e] = state[(6u + e) * n + idx];
    }
    for (var i = 0u; i < LAYERS_TOTAL; i++) {
        eta[i] = state[(STATE_FEED_OFFSET + i) * n + idx];
        eta_dot[i] = state[(STATE_FEED_OFFSET + LAYERS_TOTAL + i) * n + idx];
        xi_dot[i] = state[(STATE_FEED_OFFSET + 2u * LAYERS_TOTAL + i) * n + idx];
    }
    for (var r = 0u; r < 3u; r++) {
        reaction[r] = state[(STATE_FEED_OFFSET + 3u * LAYERS_TOTAL + r) * n + idx];
    }
}

fn store_state(idx: u32) {
    let n = run.n_instances;
    for (var e = 0u; e < 6u; e++) {
        state[e * n + idx] = q[e];
        state[(6u + e) * n + idx] = v[e];
    }
    for (var i = 0u; i < LAYERS_TOTAL; i++) {
        state[(STATE_FEED_OFFSET + i) * n + idx] = eta[i];
        state[(STATE_FEED_OFFSET + LAYERS_TOTAL + i) * n + idx] = eta_dot[i];
        state[(STATE_FEED_OFFSET + 2u * LAYERS_TOTAL + i) * n + idx] = xi_dot[i];
    }
    for (var r = 0u; r < 3u; r++) {
        state[(STATE_FEED_OFFSET + 3u * LAYERS_TOTAL + r) * n + idx] = reaction[r];
    }
}

/// Advances instance gid.x + gid.y · (64 · num_workgroups.x) by run.step_count steps (a 2-D
/// grid covers batches beyond 65535 workgroups). Diverged instances are frozen.
@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.x + gid.y * nwg.x * WORKGROUP_SIZE;
    if idx >= run.n_instances {
        return;
    }
    if WITH_AVERAGING {
        st = stats[idx];
    } else {
        load_settle_stats(idx);
    }
    let collect = (run.flags & FLAG_STATS) != 0u;
    // Diverged, or (with statistics) the averaging window is full: nothing left to do.
    if st.status != STATUS_OK || (collect && st.count >= run.window_steps) {
        return;
    }
    p = params[idx];
    load_state(idx);
    let dt = run.dt;
    let check = (run.flags & FLAG_CHECK) != 0u;
    let detect = collect && run.settle_window_steps > 0u;
    var finished = false;
    var s = 0u;
    for (; s < run.step_count; s++) {
        let step = run.first_step + s + 1u;
        conveyor_step(dt);
        if st.status != STATUS_OK {
            // An unknown code: nothing this instance computes is a result.
            break;
        }
        // Averaging starts after settle_end steps: the cap, or the end of the first steady
        // window (cpu.rs run_instance).
        var settle_end = run.n_settle;
        if st.settle_end != 0u {
            settle_end = st.settle_end;
        }
        if collect && step > settle_end {
            // The settle pipeline (WITH_AVERAGING = false) is only dispatched over settling
            // steps; reaching an averaging step in it poisons the instance instead of skipping.
            if WITH_AVERAGING {
                stats_push();
                finished = st.count >= run.window_steps;
            } else {
                st.status = STATUS_POISONED;
                break;
            }
        } else if detect && settle_push() && step < settle_end {
            st.settle_end = step;
        }
        if check && (step % CHECK_EVERY == 0u || step == run.n_total || finished) {
            if has_diverged() {
                st.status = STATUS_DIVERGED;
                st.diverged_step = step;
                break;
            }
        }
        if finished {
            break;
        }
    }
    note_loop_cut(s < run.step_count && st.status == STATUS_OK && !finished);
    if st.status == STATUS_OK && !finished && !(collect && st.count >= run.window_steps) {
        atomicAdd(&unfinished, 1u);
    }
    store_state(idx);
    if WITH_AVERAGING {
        stats[idx] = st;
    } else {
        store_settle_stats(idx);
    }
}
