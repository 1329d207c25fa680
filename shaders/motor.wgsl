// The motor (src/model/motor.rs MotorConsts).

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
