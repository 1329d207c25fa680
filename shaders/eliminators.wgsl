// The eliminators (src/model/eliminators.rs EliminatorConsts).

/// EliminatorConsts::forces: Q5, Q6.
fn eliminator_forces() -> vec2<real> {
    return vec2<real>(-p.k_f1 * q[F1] - p.b_f1 * v[F1], -p.k_f2 * q[F2] - p.b_f2 * v[F2]);
}
