// The column solve (src/model/column_solve.rs): the box-constrained QP of one column by an
// active-set method on Thomas' algorithm, projected Gauss–Seidel as the fallback.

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
