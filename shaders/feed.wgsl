// The feed contact (src/model/feed.rs FeedConsts): the contact laws, the explicit forces and
// the implicit column step.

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
    let elastic = feed_elastic_force(delta);
    var force: real;
    switch contact_law_code() {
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
    if linear_elastic() {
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
    switch contact_law_code() {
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
        // The interface forces are kept; a committing pass applies them once every column is
        // solved (feed_commit_trial, the one commit loop: no column reads another's layers, so
        // this is the CPU's per-column commit), a trial leaves the state as it was.
        for (var j = 0u; j < N_LAYERS; j++) {
            trial_normal[base + j][lane] = col_normal[j];
            trial_tangential[base + j][lane] = col_tangential[j];
        }
        r[0] -= col_tangential[0];
        r[1] -= col_normal[0];
        r[2] += p.trough_height * col_tangential[0] - arm * col_normal[0];
    }
    if commit {
        feed_commit_trial(dt);
    }
    return r;
}

/// FeedConsts::commit_trial (apply_column_forces of every column): new velocities from the
/// kept interface forces of the last pass, positions from the new velocities. A committing
/// feed_implicit_step ends with it; after a trial the state becomes what a committing pass at
/// that trial's trough would have made of it.
fn feed_commit_trial(dt: real) {
    let dt_over_m = dt / p.layer_mass;
    for (var k = 0u; k < N_COLUMNS; k++) {
        let base = k * N_LAYERS;
        for (var j = 0u; j < N_LAYERS; j++) {
            let i = base + j;
            var f_above: real = 0.0;
            var t_above: real = 0.0;
            if j + 1u < N_LAYERS {
                f_above = trial_normal[i + 1u][lane];
                t_above = trial_tangential[i + 1u][lane];
            }
            eta_dot[i] += dt * (-p.gravity) + dt_over_m * (trial_normal[i][lane] - f_above);
            xi_dot[i] += dt_over_m * (trial_tangential[i][lane] - t_above);
            eta[i] += eta_dot[i] * dt;
        }
    }
}
