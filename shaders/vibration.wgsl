// The prescribed trough vibration (src/model/vibration.rs Vibration).

/// Vibration::displacement: the prescribed trough's (x, y) at phase θ.
fn prescribed_displacement(theta: real) -> vec2<real> {
    let sc = real_sin_cos(theta);
    return vec2<real>(p.vib_xs * sc.x + p.vib_xc * sc.y, p.vib_ys * sc.x + p.vib_yc * sc.y);
}
