// The body (src/model/body.rs BodyConsts): suspension, foundation, unbalance and the
// closed-form solve of the mass matrix.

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
    switch drive_code() {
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
