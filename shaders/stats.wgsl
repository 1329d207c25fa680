// The statistics (src/engine/stats.rs StatsAccumulator, SettleDetector), accumulated on the fly.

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
/// The same operations on the same values in both forms.
fn stats_push(idx: u32) {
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
    if st.settle_count < run.settle_window_steps {
        return false;
    }
    let velocity = st.settle_velocity_sum / real(run.settle_window_steps);
    let amp_x = 0.5 * (st.settle_max[0] - st.settle_min[0]);
    let amp_y = 0.5 * (st.settle_max[1] - st.settle_min[1]);
    let steady = st.settle_windows > 0u
        && abs(velocity - st.settle_previous[0]) <= run.steady_velocity_abs + run.steady_velocity_rel * abs(velocity)
        && abs(amp_x - st.settle_previous[1]) <= run.steady_amp_rel * amp_x
        && abs(amp_y - st.settle_previous[2]) <= run.steady_amp_rel * amp_y;
    st.settle_previous = array<real, 3>(velocity, amp_x, amp_y);
    st.settle_windows += 1u;
    st.settle_count = 0u;
    st.settle_velocity_sum = 0.0;
    st.settle_min = array<real, 2>(REAL_UNBOUNDED, REAL_UNBOUNDED);
    st.settle_max = array<real, 2>(-REAL_UNBOUNDED, -REAL_UNBOUNDED);
    return steady;
}
