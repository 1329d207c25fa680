// Probe entry points: one per physics function of the kernel, appended to the kernel (the
// same source, header and prelude: `vibromap::engine::gpu::probe::probe_source`) so that each
// function runs alone on inputs the host chooses and its result is compared with its Rust twin
// (tests/gpu_probe.rs). Nothing here is dispatched by a study.
//
// Row i of probe_in is one case: the instance's state in the kernel's word order (STATE_LEN
// reals, engine::gpu::state::kernel_state; read by the generated load_state_row) followed by
// PROBE_ARGS arguments; row i of probe_out receives the function's results from word 0 and, in
// its last word, the instance's status (STATUS_UNKNOWN_CODE where a switch met a code it has no
// case for).
// PROBE_IN and PROBE_OUT (the row lengths) and PROBE_ARGS come from the generated probe header,
// load_state_row and put_state (the state in and out of a row) from engine::gpu::state.

@group(0) @binding(5) var<storage, read> probe_in: array<real>;
@group(0) @binding(6) var<storage, read_write> probe_out: array<real>;

var<private> probe_row: u32;

/// Loads case gid.x into the private instance; false past the last case.
fn probe_begin(gid: vec3<u32>) -> bool {
    let idx = gid.x;
    if idx >= arrayLength(&probe_out) / PROBE_OUT {
        return false;
    }
    probe_row = idx;
    set_lane(gid);
    p = params[idx];
    load_state_row(idx * PROBE_IN);
    return true;
}

/// Argument k of the current case.
fn arg(k: u32) -> real {
    return probe_in[probe_row * PROBE_IN + STATE_LEN + k];
}

/// Result word k of the current case.
fn put(k: u32, x: real) {
    probe_out[probe_row * PROBE_OUT + k] = x;
}

fn probe_end() {
    put(PROBE_OUT - 1u, real(st.status));
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn probe_feed_normal_force(@builtin(global_invocation_id) gid: vec3<u32>) {
    if probe_begin(gid) {
        put(0u, feed_normal_force(arg(0u), arg(1u)));
        probe_end();
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn probe_feed_elastic_force(@builtin(global_invocation_id) gid: vec3<u32>) {
    if probe_begin(gid) {
        put(0u, feed_elastic_force(arg(0u)));
        probe_end();
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn probe_feed_friction_force(@builtin(global_invocation_id) gid: vec3<u32>) {
    if probe_begin(gid) {
        put(0u, feed_friction_force(arg(0u), arg(1u)));
        probe_end();
    }
}

/// feed_forces(y, ẏ, α, α̇, ẋ): the reaction, then η̈ and ξ̈ of every layer.
@compute @workgroup_size(WORKGROUP_SIZE)
fn probe_feed_forces(@builtin(global_invocation_id) gid: vec3<u32>) {
    if probe_begin(gid) {
        let r = feed_forces(arg(0u), arg(1u), arg(2u), arg(3u), arg(4u));
        for (var k = 0u; k < 3u; k++) {
            put(k, r[k]);
        }
        for (var i = 0u; i < LAYERS_TOTAL; i++) {
            put(3u + i, eta_acc[i]);
            put(3u + LAYERS_TOTAL + i, xi_acc[i]);
        }
        probe_end();
    }
}

/// feed_implicit_step(TroughSurface(args 0–4), dt = arg 5, commit = arg 6 != 0): the reaction,
/// then η, η̇, ξ̇ of every layer after the step, then the solves, passes and fallbacks.
@compute @workgroup_size(WORKGROUP_SIZE)
fn probe_feed_implicit_step(@builtin(global_invocation_id) gid: vec3<u32>) {
    if probe_begin(gid) {
        let trough = TroughSurface(arg(0u), arg(1u), arg(2u), arg(3u), arg(4u));
        let r = feed_implicit_step(trough, arg(5u), arg(6u) != 0.0);
        for (var k = 0u; k < 3u; k++) {
            put(k, r[k]);
        }
        for (var i = 0u; i < LAYERS_TOTAL; i++) {
            put(3u + i, eta[i]);
            put(3u + LAYERS_TOTAL + i, eta_dot[i]);
            put(3u + 2u * LAYERS_TOTAL + i, xi_dot[i]);
        }
        put(3u + 3u * LAYERS_TOTAL, real(st.solves));
        put(4u + 3u * LAYERS_TOTAL, real(st.passes));
        put(5u + 3u * LAYERS_TOTAL, real(st.fallbacks));
        probe_end();
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn probe_body_suspension_forces(@builtin(global_invocation_id) gid: vec3<u32>) {
    if probe_begin(gid) {
        let f = body_suspension_forces();
        for (var k = 0u; k < 3u; k++) {
            put(k, f[k]);
        }
        probe_end();
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn probe_body_foundation_force(@builtin(global_invocation_id) gid: vec3<u32>) {
    if probe_begin(gid) {
        let f = body_foundation_force();
        put(0u, f.x);
        put(1u, f.y);
        probe_end();
    }
}

/// body_unbalance_forces(sin φ = arg 0, cos φ = arg 1, φ̇ = arg 2).
@compute @workgroup_size(WORKGROUP_SIZE)
fn probe_body_unbalance_forces(@builtin(global_invocation_id) gid: vec3<u32>) {
    if probe_begin(gid) {
        let f = body_unbalance_forces(arg(0u), arg(1u), arg(2u));
        put(0u, f.x);
        put(1u, f.y);
        probe_end();
    }
}

/// body_solve(sin φ = arg 0, cos φ = arg 1, Q = args 2–7, torque drive = arg 8 != 0,
/// drive value = arg 9).
@compute @workgroup_size(WORKGROUP_SIZE)
fn probe_body_solve(@builtin(global_invocation_id) gid: vec3<u32>) {
    if probe_begin(gid) {
        var g: array<real, 6>;
        for (var k = 0u; k < 6u; k++) {
            g[k] = arg(2u + k);
        }
        let a = body_solve(arg(0u), arg(1u), g, arg(8u) != 0.0, arg(9u));
        for (var k = 0u; k < 6u; k++) {
            put(k, a[k]);
        }
        probe_end();
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn probe_eliminator_forces(@builtin(global_invocation_id) gid: vec3<u32>) {
    if probe_begin(gid) {
        let f = eliminator_forces();
        put(0u, f.x);
        put(1u, f.y);
        probe_end();
    }
}

/// motor_torque(ω_ss = arg 0, φ̇ = arg 1).
@compute @workgroup_size(WORKGROUP_SIZE)
fn probe_motor_torque(@builtin(global_invocation_id) gid: vec3<u32>) {
    if probe_begin(gid) {
        put(0u, motor_torque(arg(0u), arg(1u)));
        probe_end();
    }
}

/// prescribed_displacement(θ = arg 0).
@compute @workgroup_size(WORKGROUP_SIZE)
fn probe_prescribed_displacement(@builtin(global_invocation_id) gid: vec3<u32>) {
    if probe_begin(gid) {
        let r = prescribed_displacement(arg(0u));
        put(0u, r.x);
        put(1u, r.y);
        probe_end();
    }
}

/// conveyor_accelerations(ω_ss = arg 0, φ̈ = arg 1): the body's six, then η̈ and ξ̈.
@compute @workgroup_size(WORKGROUP_SIZE)
fn probe_conveyor_accelerations(@builtin(global_invocation_id) gid: vec3<u32>) {
    if probe_begin(gid) {
        conveyor_accelerations(arg(0u), arg(1u));
        for (var k = 0u; k < 6u; k++) {
            put(k, acc_body[k]);
        }
        for (var i = 0u; i < LAYERS_TOTAL; i++) {
            put(6u + i, eta_acc[i]);
            put(6u + LAYERS_TOTAL + i, xi_acc[i]);
        }
        probe_end();
    }
}

/// conveyor_step(dt = arg 0) with run.scheme: the state after the step.
@compute @workgroup_size(WORKGROUP_SIZE)
fn probe_conveyor_step(@builtin(global_invocation_id) gid: vec3<u32>) {
    if probe_begin(gid) {
        conveyor_step(arg(0u));
        put_state(0u);
        probe_end();
    }
}

/// cell_estimate(m = arg 0, origin, Σ y, Σ y², Σ y·y_prev, Σ j·y, y_last = args 1–6): the mean,
/// its standard error, the fitted line's first and second half.
@compute @workgroup_size(WORKGROUP_SIZE)
fn probe_cell_estimate(@builtin(global_invocation_id) gid: vec3<u32>) {
    if probe_begin(gid) {
        let e = cell_estimate(u32(arg(0u)), arg(1u), arg(2u), arg(3u), arg(4u), arg(5u), arg(6u));
        put(0u, e.x);
        put(1u, e.y);
        put(2u, e.z);
        put(3u, e.w);
        probe_end();
    }
}

/// student_t975(ν = arg 0).
@compute @workgroup_size(WORKGROUP_SIZE)
fn probe_student_t975(@builtin(global_invocation_id) gid: vec3<u32>) {
    if probe_begin(gid) {
        put(0u, student_t975(arg(0u)));
        probe_end();
    }
}

/// taper_weight(s = arg 0).
@compute @workgroup_size(WORKGROUP_SIZE)
fn probe_taper_weight(@builtin(global_invocation_id) gid: vec3<u32>) {
    if probe_begin(gid) {
        put(0u, taper_weight(arg(0u)));
        probe_end();
    }
}
