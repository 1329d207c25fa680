// vibromap GPU kernel: one conveyor instance per invocation, integrated with the scheme of the
// CPU reference (src/model/conveyor.rs, symplectic Euler) through the protocol of
// src/engine/cpu.rs, with the statistics of src/engine/stats.rs accumulated on the fly.
//
// This file is written once for both precisions. `vibromap::engine::gpu::shader_source`
// prepends
//   * a header with the batch's feed shape: `const N_COLUMNS: u32 = …u; const N_LAYERS: u32 = …u;`
//   * a precision prelude (shaders/real_f32.wgsl or shaders/real_f64.wgsl) that defines
//     `alias real = f32|f64;`, TAU, real_sin_cos, real_pow and real_is_finite.
//
// The structs below are mirrored byte for byte by src/engine/gpu_layout.rs (a unit test there
// parses this file with naga and compares offsets and sizes). Each physics function is named
// after its Rust twin and does the same floating-point operations in the same order.

const LAYERS_TOTAL: u32 = N_COLUMNS * N_LAYERS;
const STATE_LEN: u32 = 15u + 4u * LAYERS_TOTAL;
const N_BATCHES: u32 = 16u;
/// Steps between divergence checks (src/engine/cpu.rs CHECK_EVERY).
const CHECK_EVERY: u32 = 256u;
/// src/engine/cpu.rs RUNAWAY_DISPLACEMENT (m) and the feed bound of has_diverged.
const RUNAWAY_DISPLACEMENT = 1.0;
const FEED_BOUND = 1e3;

const FLAG_STATS: u32 = 1u;
const FLAG_CHECK: u32 = 2u;
const STATUS_DIVERGED: u32 = 1u;

// Generalised coordinates q = (x, y, α, φ, f1, f2) (src/model/body.rs).
const X: u32 = 0u;
const Y: u32 = 1u;
const ALPHA: u32 = 2u;
const PHI: u32 = 3u;
const F1: u32 = 4u;
const F2: u32 = 5u;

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
    contact_law: u32,
    drive: u32,
    has_feed: u32,
    pad0: u32,
}

struct GpuRun {
    dt: real,
    unit: real,
    n_instances: u32,
    first_step: u32,
    step_count: u32,
    n_settle: u32,
    n_total: u32,
    window_steps: u32,
    flags: u32,
    pad0: u32,
}

struct GpuStats {
    batch_sum: array<real, 16>,
    batch_sum_c: array<real, 16>,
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
    count: u32,
    status: u32,
    diverged_step: u32,
    pad0: u32,
}

@group(0) @binding(0) var<uniform> run: GpuRun;
@group(0) @binding(1) var<storage, read> params: array<GpuParams>;
// Structure of arrays: element e (0..STATE_LEN, the order of the CPU's `flatten`: q, v, η, η̇,
// ξ, ξ̇) of instance i lives at e * run.n_instances + i, so neighbouring invocations touch
// neighbouring words.
@group(0) @binding(2) var<storage, read_write> state: array<real>;
@group(0) @binding(3) var<storage, read_write> stats: array<GpuStats>;

// The instance this invocation integrates, held in private memory for a whole dispatch.
var<private> p: GpuParams;
var<private> q: array<real, 6>;
var<private> v: array<real, 6>;
var<private> eta: array<real, LAYERS_TOTAL>;
var<private> eta_dot: array<real, LAYERS_TOTAL>;
var<private> xi: array<real, LAYERS_TOTAL>;
var<private> xi_dot: array<real, LAYERS_TOTAL>;
// Accelerations (src/model/conveyor.rs Accelerations).
var<private> acc_body: array<real, 6>;
var<private> eta_acc: array<real, LAYERS_TOTAL>;
var<private> xi_acc: array<real, LAYERS_TOTAL>;
var<private> st: GpuStats;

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
    let f = body_suspension_forces();
    return vec2<real>(-f[0], -f[1]);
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
    if denom == 0.0 {
        return 0.0;
    }
    return 2.0 * p.breakover_torque * slip * breakover / denom;
}

// --------------------------------------------------------------- feed (src/model/feed.rs)

/// sgn with sgn(0) = 0 (feed.rs `sign`).
fn sign_of(x: real) -> real {
    if x > 0.0 {
        return 1.0;
    } else if x < 0.0 {
        return -1.0;
    }
    return 0.0;
}

/// FeedConsts::normal_force for δ > 0: Eq. (8) (`paper`) or the spring-dashpot law.
fn feed_normal_force(delta: real, delta_dot: real) -> real {
    var elastic: real;
    if p.exponent == 1.0 {
        elastic = p.stiffness * delta;
    } else {
        elastic = p.stiffness * real_pow(delta, p.exponent);
    }
    if p.contact_law == 0u {
        var c_r: real;
        if delta_dot > 0.0 {
            c_r = 1.0;
        } else if delta_dot < 0.0 {
            c_r = p.restitution_sq;
        } else {
            c_r = 0.5 * (1.0 + p.restitution_sq);
        }
        return elastic * c_r;
    }
    let f = elastic + p.damping * delta_dot;
    return select(0.0, f, f > 0.0);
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
        // Params::column_arm.
        let arm = (real(k) - p.arm_centre) * p.column_spacing;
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
    if p.drive == 0u {
        acc_body = body_solve(phi_sin, phi_cos, gen_force, true, motor_torque(omega_ss, v[PHI]));
    } else {
        acc_body = body_solve(phi_sin, phi_cos, gen_force, false, phi_ddot);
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

/// Conveyor::step with Scheme::SymplecticEuler and a constant ω_ss (DriveInput::constant, so
/// the prescribed φ̈ = (ω_ss − ω_ss)/dt is 0), then wrap_angle.
fn conveyor_step(dt: real) {
    conveyor_accelerations(p.omega_ss, 0.0);
    for (var i = 0u; i < 6u; i++) {
        v[i] += acc_body[i] * dt;
        q[i] += v[i] * dt;
    }
    if p.drive == 1u {
        v[PHI] = p.omega_ss;
    }
    if p.has_feed != 0u {
        for (var i = 0u; i < LAYERS_TOTAL; i++) {
            eta_dot[i] += eta_acc[i] * dt;
            eta[i] += eta_dot[i] * dt;
            xi_dot[i] += xi_acc[i] * dt;
            xi[i] += xi_dot[i] * dt;
        }
    }
    wrap_angle();
}

// ---------------------------------------------------------- protocol (src/engine/cpu.rs)

/// cpu.rs has_diverged: non-finite body, |x|, |y|, |f1|, |f2| > 1 m, or feed η, η̇ non-finite
/// or beyond 1e3.
fn has_diverged() -> bool {
    for (var i = 0u; i < 6u; i++) {
        if !real_is_finite(q[i]) || !real_is_finite(v[i]) {
            return true;
        }
    }
    let bound: real = RUNAWAY_DISPLACEMENT;
    if abs(q[X]) > bound || abs(q[Y]) > bound || abs(q[F1]) > bound || abs(q[F2]) > bound {
        return true;
    }
    let feed_bound: real = FEED_BOUND;
    for (var i = 0u; i < LAYERS_TOTAL; i++) {
        if !real_is_finite(eta[i]) || abs(eta[i]) > feed_bound || !real_is_finite(eta_dot[i]) || abs(eta_dot[i]) > feed_bound {
            return true;
        }
    }
    return false;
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
    var k = kahan(st.batch_sum[b], st.batch_sum_c[b], feed_velocity);
    st.batch_sum[b] = k.x;
    st.batch_sum_c[b] = k.y;
    k = kahan(st.phidot_sum, st.phidot_sum_c, phidot);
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
    st.y_half_min[half] = min(st.y_half_min[half], y);
    st.y_half_max[half] = max(st.y_half_max[half], y);
    let f = sqrt(foundation.x * foundation.x + foundation.y * foundation.y);
    st.foundation_peak = max(st.foundation_peak, f);
    st.count = i + 1u;
}

// ------------------------------------------------------------------------- entry point

fn load_state(idx: u32) {
    let n = run.n_instances;
    for (var e = 0u; e < 6u; e++) {
        q[e] = state[e * n + idx];
        v[e] = state[(6u + e) * n + idx];
    }
    for (var i = 0u; i < LAYERS_TOTAL; i++) {
        eta[i] = state[(12u + i) * n + idx];
        eta_dot[i] = state[(12u + LAYERS_TOTAL + i) * n + idx];
        xi[i] = state[(12u + 2u * LAYERS_TOTAL + i) * n + idx];
        xi_dot[i] = state[(12u + 3u * LAYERS_TOTAL + i) * n + idx];
    }
}

fn store_state(idx: u32) {
    let n = run.n_instances;
    for (var e = 0u; e < 6u; e++) {
        state[e * n + idx] = q[e];
        state[(6u + e) * n + idx] = v[e];
    }
    for (var i = 0u; i < LAYERS_TOTAL; i++) {
        state[(12u + i) * n + idx] = eta[i];
        state[(12u + LAYERS_TOTAL + i) * n + idx] = eta_dot[i];
        state[(12u + 2u * LAYERS_TOTAL + i) * n + idx] = xi[i];
        state[(12u + 3u * LAYERS_TOTAL + i) * n + idx] = xi_dot[i];
    }
}

/// Advances instance gid.x + gid.y · (64 · num_workgroups.x) by run.step_count steps (a 2-D
/// grid covers batches beyond 65535 workgroups). Diverged instances are frozen.
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.x + gid.y * nwg.x * 64u;
    if idx >= run.n_instances {
        return;
    }
    st = stats[idx];
    if st.status != 0u {
        return;
    }
    p = params[idx];
    load_state(idx);
    let dt = run.dt;
    let collect = (run.flags & FLAG_STATS) != 0u;
    let check = (run.flags & FLAG_CHECK) != 0u;
    for (var s = 0u; s < run.step_count; s++) {
        let step = run.first_step + s + 1u;
        conveyor_step(dt);
        if collect && step > run.n_settle {
            stats_push();
        }
        if check && (step % CHECK_EVERY == 0u || step == run.n_total) {
            if has_diverged() {
                st.status = STATUS_DIVERGED;
                st.diverged_step = step;
                break;
            }
        }
    }
    store_state(idx);
    stats[idx] = st;
}
