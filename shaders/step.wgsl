// The step (src/model/conveyor.rs Conveyor): the assembled equations of motion and the
// schemes the kernel runs.

/// Conveyor::accelerations at the current state into acc_body / eta_acc / xi_acc.
fn conveyor_accelerations(omega_ss: real, phi_ddot: real) {
    let sc = real_sin_cos(q[PHI]);
    let phi_sin = sc.x;
    let phi_cos = sc.y;
    let susp = body_suspension_forces();
    let unb = body_unbalance_forces(phi_sin, phi_cos, v[PHI]);
    let elim = eliminator_forces();
    var feed = array<real, 3>(0.0, 0.0, 0.0);
    if has_feed() {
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
    switch drive_code() {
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
    switch drive_code() {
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
    if has_feed() {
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
    switch drive_code() {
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
    switch drive_code() {
        case DRIVE_MOTOR: {
            torque = motor_torque(p.omega_ss, v[PHI]);
        }
        case DRIVE_KINEMATIC: {}
        default: {
            torque = unknown_code();
        }
    }
    var rf = array<real, 3>(0.0, 0.0, 0.0);
    if has_feed() {
        // At most IMPLICIT_PASSES trips: the trial, predicted with the previous step's
        // reaction, then where needed the corrected pass, predicted with the trial's (which the
        // trial's check computed too: the same value again). A loop, not an `if`: llvmpipe
        // (Mesa 22.3) runs both sides of an `if` under a mask, so an `if` cost every lane the
        // second pass; a loop it leaves once no lane goes round again, so a SIMD group pays the
        // second pass only when one of its lanes needs it (as a warp on a card). `reaction`
        // carries the prediction's force, so the loop keeps no trough of its own. Both passes
        // leave their forces in trial_*; one commit follows.
        var body_feed_pass = 1u;
        var done = false;
        loop {
            let trough = trough_at(implicit_body_acc(base, reaction, phi_sin, phi_cos, torque), dt);
            rf = feed_implicit_step(trough, dt, false);
            let corrected = trough_at(implicit_body_acc(base, rf, phi_sin, phi_cos, torque), dt);
            // `|`, not `||`: naga lowers a short-circuit into a local bool (main.wgsl).
            done = (body_feed_pass >= IMPLICIT_PASSES)
                | (surface_velocity_change(trough, corrected) <= IMPLICIT_SKIP_TOLERANCE);
            if done {
                break;
            }
            reaction = rf;
            body_feed_pass += 1u;
        }
        note_loop_cut(!done);
        feed_commit_trial(dt);
        reaction = rf;
    }
    acc_body = implicit_body_acc(base, rf, phi_sin, phi_cos, torque);
    for (var i = 0u; i < 6u; i++) {
        v[i] += acc_body[i] * dt;
        q[i] += v[i] * dt;
    }
    kinematic_phidot();
}

/// Conveyor::feed_mean_velocity: mean ξ̇ over all layers.
fn feed_mean_velocity() -> real {
    var s: real = 0.0;
    for (var i = 0u; i < LAYERS_TOTAL; i++) {
        s += xi_dot[i];
    }
    return s / real(LAYERS_TOTAL);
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
    if has_feed() {
        switch scheme_code() {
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
    switch drive_code() {
        case DRIVE_PRESCRIBED: {
            conveyor_step_prescribed(dt);
        }
        case DRIVE_MOTOR, DRIVE_KINEMATIC: {
            switch scheme_code() {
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
