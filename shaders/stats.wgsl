// The statistics (src/engine/stats.rs StatsAccumulator, SettleDetector), accumulated on the fly,
// and the averaging cells with their precision target (src/engine/averaging.rs Cells,
// cell_estimate; StatsAccumulator::meets_target), in the kernel with WITH_CELLS.

/// One step of Kahan's compensated sum: returns (new sum, new compensation). `run.unit` is
/// exactly 1 but unknown to the compiler: without it Mesa folds (sum + y) - sum into y and the
/// compensation vanishes (measured: the f32 mean of a constant 133.2 came out as 133.227).
fn kahan(sum: real, comp: real, x: real) -> vec2<real> {
    let y = x - comp;
    let t = (sum + y) * run.unit;
    return vec2<real>(t, (t - sum) - y);
}

/// StatsAccumulator::push of cpu.rs `sample` at the current state, into instance idx's averaging
/// sums (issue 21 item 3). In the unrolled kernel (hardware adapters) they are its GpuStats in
/// the `stats` binding: each sum is read, compensated and written back in turn, so one Kahan
/// pair is live at a time and none is carried through the step loop (st, LoopStats, holds only
/// the count); storage may be indexed at run time without costing registers, so the batch and
/// the half-window are indexed directly. In the loop form (software adapters) they are a
/// private copy, loaded once per dispatch and stored at its end (load_sums, store_sums): on
/// llvmpipe every access to the binding is a per-lane gather or scatter, and those cost 35 % of
/// an averaging step (docs/GPU.md "Batch constants"), while its private memory is memory anyway.
/// The same operations on the same values in both forms. With WITH_CELLS the step goes on into
/// cells_push; returns true where that met the precision target (the window ends at this step,
/// as `acc.target_met` ends cpu.rs run_instance's), always false for the fixed flat window.
fn stats_push(idx: u32) -> bool {
    // The averaging sums: instance idx's GpuStats in the `stats` binding, or its private copy
    // in the loop form (engine::gpu::shader::private_sums_pointer rewrites this line).
    let sums = &stats[idx];
    // Sample
    let feed_velocity = feed_mean_velocity();
    let x = q[X];
    let y = q[Y];
    let phidot = v[PHI];

    let i = st.count;
    if i == 0u {
        (*sums).origin_x = x;
        (*sums).origin_y = y;
    }
    // batch_of(i) = i * N_BATCHES / steps_total in integers (< N_BATCHES: i < steps_total).
    let b = (i * N_BATCHES) / run.window_steps;
    var k = kahan((*sums).batch_sum[b], (*sums).batch_sum_c[b], feed_velocity);
    (*sums).batch_sum[b] = k.x;
    (*sums).batch_sum_c[b] = k.y;
    k = kahan((*sums).phidot_sum, (*sums).phidot_sum_c, phidot);
    (*sums).phidot_sum = k.x;
    (*sums).phidot_sum_c = k.y;
    let dx = x - (*sums).origin_x;
    let dy = y - (*sums).origin_y;
    k = kahan((*sums).sx, (*sums).sx_c, dx);
    (*sums).sx = k.x;
    (*sums).sx_c = k.y;
    k = kahan((*sums).sy, (*sums).sy_c, dy);
    (*sums).sy = k.x;
    (*sums).sy_c = k.y;
    k = kahan((*sums).sxx, (*sums).sxx_c, dx * dx);
    (*sums).sxx = k.x;
    (*sums).sxx_c = k.y;
    k = kahan((*sums).syy, (*sums).syy_c, dy * dy);
    (*sums).syy = k.x;
    (*sums).syy_c = k.y;
    k = kahan((*sums).sxy, (*sums).sxy_c, dx * dy);
    (*sums).sxy = k.x;
    (*sums).sxy_c = k.y;
    // Extremes of x, y, f1, f2 (StatsAccumulator's min/max order).
    (*sums).min[0] = min((*sums).min[0], x);
    (*sums).max[0] = max((*sums).max[0], x);
    (*sums).min[1] = min((*sums).min[1], y);
    (*sums).max[1] = max((*sums).max[1], y);
    (*sums).min[2] = min((*sums).min[2], q[F1]);
    (*sums).max[2] = max((*sums).max[2], q[F1]);
    (*sums).min[3] = min((*sums).min[3], q[F2]);
    (*sums).max[3] = max((*sums).max[3], q[F2]);
    let half = select(0u, 1u, 2u * i >= run.window_steps);
    (*sums).y_half_min[half] = min((*sums).y_half_min[half], y);
    (*sums).y_half_max[half] = max((*sums).y_half_max[half], y);
    let foundation = body_foundation_force();
    let f = sqrt(foundation.x * foundation.x + foundation.y * foundation.y);
    (*sums).foundation_peak = max((*sums).foundation_peak, f);
    st.count = i + 1u;
    // A constant: the fixed flat window's kernel has no cells code to run (llvmpipe would run
    // it under a mask), and its arithmetic is what it was before cells existed.
    if WITH_CELLS {
        return cells_push(idx, feed_velocity, y, q[PHI], st.count);
    }
    return false;
}

/// Cells::push (src/engine/averaging.rs) of one averaging step, into instance idx's cells (in
/// the averaging sums' storage, as stats_push's: the `stats` binding, or the loop form's private
/// copy): the mean feed velocity `feed_velocity`, the body's `y` and the rotor angle `phi` in
/// [0, 2π) after the step (wrap_angle keeps it there, as the CPU's), `count` the window's steps
/// so far with this one. A turn begins where φ moves by more than π in one step; the first wrap
/// opens the first cell, and `run.cell_turns` wraps later a cell closes (Cells::close, here
/// inline). Where a cell closes and the run has a target, StatsAccumulator::meets_target decides
/// (stats_meets_target), and a met target marks the instance (GpuStats::target_met) and returns
/// true. The open cell's Σ w·v and Σ w are Kahan sums (a cell holds thousands of steps); the
/// closed cells' sums hold a few hundred terms at most and are plain.
fn cells_push(idx: u32, feed_velocity: real, y: real, phi: real, count: u32) -> bool {
    // The averaging sums, as in stats_push (engine::gpu::shader::private_sums_pointer rewrites
    // this line too).
    let sums = &stats[idx];
    // The window's first step has no step before it (the CPU's NaN last_phi): no wrap.
    let wrapped = (count > 1u) & (abs(phi - (*sums).cell_last_phi) > 0.5 * TAU);
    (*sums).cell_last_phi = phi;
    var closed = false;
    if wrapped {
        if (*sums).cell_open != 0u {
            (*sums).cell_turns += 1u;
            if (*sums).cell_turns == run.cell_turns {
                // Cells::close: the cell's mean, its half peak-to-peak y, the closed cells' sums
                // about the first cell's mean.
                let u = ((*sums).cell_wv - (*sums).cell_wv_c) / ((*sums).cell_w - (*sums).cell_w_c);
                let amp = 0.5 * ((*sums).cell_y_max - (*sums).cell_y_min);
                if (*sums).cell_m == 0u {
                    (*sums).cell_origin = u;
                }
                let yc = u - (*sums).cell_origin;
                let m = (*sums).cell_m + 1u;
                (*sums).cell_m = m;
                (*sums).cell_sum_y += yc;
                (*sums).cell_sum_yy += yc * yc;
                if m > 1u {
                    (*sums).cell_sum_lag += yc * (*sums).cell_y_last;
                }
                (*sums).cell_sum_jy += real(m) * yc;
                (*sums).cell_y_last = yc;
                (*sums).cell_sum_amp += amp;
                (*sums).cell_sum_jamp += real(m) * amp;
                (*sums).cell_turns = 0u;
                (*sums).cell_wv = 0.0;
                (*sums).cell_wv_c = 0.0;
                (*sums).cell_w = 0.0;
                (*sums).cell_w_c = 0.0;
                (*sums).cell_y_min = REAL_UNBOUNDED;
                (*sums).cell_y_max = -REAL_UNBOUNDED;
                closed = true;
            }
        } else {
            (*sums).cell_open = 1u;
        }
    }
    if (*sums).cell_open != 0u {
        var weight: real;
        switch run.window {
            case WINDOW_FLAT: {
                weight = 1.0;
            }
            case WINDOW_TAPER: {
                weight = taper_weight((real((*sums).cell_turns) + phi / TAU) / real(run.cell_turns));
            }
            default: {
                weight = unknown_code();
            }
        }
        var k = kahan((*sums).cell_wv, (*sums).cell_wv_c, weight * feed_velocity);
        (*sums).cell_wv = k.x;
        (*sums).cell_wv_c = k.y;
        k = kahan((*sums).cell_w, (*sums).cell_w_c, weight);
        (*sums).cell_w = k.x;
        (*sums).cell_w_c = k.y;
        (*sums).cell_y_min = min((*sums).cell_y_min, y);
        (*sums).cell_y_max = max((*sums).cell_y_max, y);
    }
    if closed & (run.has_target != 0u) {
        if stats_meets_target((*sums).cell_m, count, (*sums).cell_origin, (*sums).cell_sum_y, (*sums).cell_sum_yy, (*sums).cell_sum_lag, (*sums).cell_sum_jy, (*sums).cell_y_last) {
            (*sums).target_met = 1u;
            return true;
        }
    }
    return false;
}

/// StatsAccumulator::meets_target (src/engine/stats.rs) where a cell closed: from MIN_CELLS
/// cells and run.min_count averaging steps on, the cells' calibrated standard error
/// (cell_estimate) at most max(run.tolerance, run.rel_tolerance · |mean|).
fn stats_meets_target(m: u32, count: u32, origin: real, sum_y: real, sum_yy: real, sum_lag: real, sum_jy: real, y_last: real) -> bool {
    if (m < MIN_CELLS) | (count < run.min_count) {
        return false;
    }
    let e = cell_estimate(m, origin, sum_y, sum_yy, sum_lag, sum_jy, y_last);
    return e.y <= max(run.tolerance, run.rel_tolerance * abs(e.x));
}

/// engine::averaging::cell_estimate for m >= 2 closed cells (every caller has MIN_CELLS): the
/// mean, its calibrated standard error (Student's t of m − 1 degrees of freedom over its limit,
/// the AR(1) inflation (1 + r)/(1 − r) of the lag-1 correlation r clamped to
/// [0, MAX_CELL_CORRELATION]) and the fitted line's means over the first and the second half,
/// as (mean, stderr, first_half, second_half). The same operations in the same order as the
/// Rust function; the host finishes a run's statistics with the Rust one on these sums.
fn cell_estimate(m: u32, origin: real, sum_y: real, sum_yy: real, sum_lag: real, sum_jy: real, y_last: real) -> vec4<real> {
    let n = real(m);
    let ybar = sum_y / n;
    let ss = max(sum_yy - n * ybar * ybar, 0.0);
    let variance = ss / (n - 1.0);
    // Σ_{j≥2} (y_j − ȳ)(y_{j−1} − ȳ), with y_1 = 0.
    let lag = sum_lag - ybar * (2.0 * sum_y - y_last) + (n - 1.0) * ybar * ybar;
    let r = clamp(select(0.0, lag / ss, ss > 0.0), 0.0, MAX_CELL_CORRELATION);
    let inflation = (1.0 + r) / (1.0 - r);
    // Student's t at ∞ is its limit z: REAL_UNBOUNDED stands for ∞ (the terms in 1/ν vanish).
    let t = student_t975(n - 1.0) / student_t975(REAL_UNBOUNDED);
    let stderr = t * sqrt(variance * inflation / n);
    let drift = line_drift(m, sum_y, sum_jy);
    let mean = origin + ybar;
    return vec4<real>(mean, stderr, mean - drift / 2.0, mean + drift / 2.0);
}

/// engine::averaging::line_drift: slope·m/2 of the least-squares line of x_j over j = 1..m from
/// Σ x_j and Σ j x_j; 0 below two cells.
fn line_drift(m: u32, sum_x: real, sum_jx: real) -> real {
    if m < 2u {
        return 0.0;
    }
    let n = real(m);
    let slope = (sum_jx - 0.5 * (n + 1.0) * sum_x) / (n * (n * n - 1.0) / 12.0);
    return slope * n / 2.0;
}

/// engine::averaging::student_t975: the two-sided 95 % quantile of Student's t with `dof`
/// degrees of freedom by the Cornish–Fisher expansion in 1/ν to its fourth term (one closed
/// form, no table).
fn student_t975(dof: real) -> real {
    let z: real = 1.959963984540054;
    let z2 = z * z;
    let nu = max(dof, 1.0);
    let g1 = z * (z2 + 1.0) / 4.0;
    let g2 = z * ((5.0 * z2 + 16.0) * z2 + 3.0) / 96.0;
    let g3 = z * (((3.0 * z2 + 19.0) * z2 + 17.0) * z2 - 15.0) / 384.0;
    let g4 = z * ((((79.0 * z2 + 776.0) * z2 + 1482.0) * z2 - 1920.0) * z2 - 945.0) / 92160.0;
    return z + (g1 + (g2 + (g3 + g4 / nu) / nu) / nu) / nu;
}

/// engine::averaging::taper_weight: exp(−1/(s(1−s))) inside (0, 1), 0 at and outside its ends.
fn taper_weight(s: real) -> real {
    if (s > 0.0) & (s < 1.0) {
        return real_exp(-1.0 / (s * (1.0 - s)));
    }
    return 0.0;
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
    // Sub-windows (SettleDetector::sub_len): their means' spread is the window mean's error.
    var sub_len = 0u;
    if run.steady_sub_windows > 0u {
        sub_len = max(run.settle_window_steps / run.steady_sub_windows, 1u);
        st.settle_sub_sum += feed_velocity;
        st.settle_sub_count += 1u;
        if st.settle_sub_count == sub_len {
            let m = st.settle_sub_sum / real(sub_len);
            st.settle_sub_mean_sum += m;
            st.settle_sub_mean_sq += m * m;
            st.settle_subs += 1u;
            st.settle_sub_sum = 0.0;
            st.settle_sub_count = 0u;
        }
    }
    if st.settle_count < run.settle_window_steps {
        return false;
    }
    // SettleDetector::window_stderr, and three combined errors of the two windows' means.
    var stderr: real = 0.0;
    if st.settle_subs >= 2u {
        let n = real(st.settle_subs);
        let mean = st.settle_sub_mean_sum / n;
        let var_ = max((st.settle_sub_mean_sq - n * mean * mean) / (n - 1.0), 0.0);
        stderr = sqrt(var_ / n);
    }
    let noise = 3.0 * sqrt(stderr * stderr + st.settle_previous_stderr * st.settle_previous_stderr);
    st.settle_previous_stderr = stderr;
    let velocity = st.settle_velocity_sum / real(run.settle_window_steps);
    let amp_x = 0.5 * (st.settle_max[0] - st.settle_min[0]);
    let amp_y = 0.5 * (st.settle_max[1] - st.settle_min[1]);
    let steady = st.settle_windows > 0u
        && abs(velocity - st.settle_previous[0]) <= run.steady_velocity_abs + run.steady_velocity_rel * abs(velocity) + noise
        && abs(amp_x - st.settle_previous[1]) <= run.steady_amp_rel * amp_x
        && abs(amp_y - st.settle_previous[2]) <= run.steady_amp_rel * amp_y;
    st.settle_previous = array<real, 3>(velocity, amp_x, amp_y);
    st.settle_windows += 1u;
    st.settle_count = 0u;
    st.settle_velocity_sum = 0.0;
    st.settle_min = array<real, 2>(REAL_UNBOUNDED, REAL_UNBOUNDED);
    st.settle_max = array<real, 2>(-REAL_UNBOUNDED, -REAL_UNBOUNDED);
    st.settle_sub_sum = 0.0;
    st.settle_sub_count = 0u;
    st.settle_subs = 0u;
    st.settle_sub_mean_sum = 0.0;
    st.settle_sub_mean_sq = 0.0;
    return steady;
}
