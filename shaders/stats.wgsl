// The statistics (src/engine/stats.rs StatsAccumulator, SettleDetector), accumulated on the fly.

/// One step of Kahan's compensated sum: returns (new sum, new compensation). `run.unit` is
/// exactly 1 but unknown to the compiler: without it Mesa folds (sum + y) - sum into y and the
/// compensation vanishes (measured: the f32 mean of a constant 133.2 came out as 133.227).
fn kahan(sum: real, comp: real, x: real) -> vec2<real> {
    let y = x - comp;
    let t = (sum + y) * run.unit;
    return vec2<real>(t, (t - sum) - y);
}

/// StatsAccumulator::push of cpu.rs `sample` at the current state, into instance idx's GpuStats
/// in storage (issue 21 item 3): each sum is read, compensated and written back in turn, so one
/// Kahan pair is live at a time and none is carried through the step loop (st, LoopStats, holds
/// only the count). Storage may be indexed at run time without costing registers, so the batch
/// and the half-window are indexed directly (the private struct needed a predicated pass over
/// every batch to keep its indices constants). The same operations as before on the same
/// values: the results did not change.
fn stats_push(idx: u32) {
    // Sample
    let feed_velocity = feed_mean_velocity();
    let x = q[X];
    let y = q[Y];
    let phidot = v[PHI];

    let i = st.count;
    if i == 0u {
        stats[idx].origin_x = x;
        stats[idx].origin_y = y;
    }
    // batch_of(i) = i * N_BATCHES / steps_total in integers (< N_BATCHES: i < steps_total).
    let b = (i * N_BATCHES) / run.window_steps;
    var k = kahan(stats[idx].batch_sum[b], stats[idx].batch_sum_c[b], feed_velocity);
    stats[idx].batch_sum[b] = k.x;
    stats[idx].batch_sum_c[b] = k.y;
    k = kahan(stats[idx].phidot_sum, stats[idx].phidot_sum_c, phidot);
    stats[idx].phidot_sum = k.x;
    stats[idx].phidot_sum_c = k.y;
    let dx = x - stats[idx].origin_x;
    let dy = y - stats[idx].origin_y;
    k = kahan(stats[idx].sx, stats[idx].sx_c, dx);
    stats[idx].sx = k.x;
    stats[idx].sx_c = k.y;
    k = kahan(stats[idx].sy, stats[idx].sy_c, dy);
    stats[idx].sy = k.x;
    stats[idx].sy_c = k.y;
    k = kahan(stats[idx].sxx, stats[idx].sxx_c, dx * dx);
    stats[idx].sxx = k.x;
    stats[idx].sxx_c = k.y;
    k = kahan(stats[idx].syy, stats[idx].syy_c, dy * dy);
    stats[idx].syy = k.x;
    stats[idx].syy_c = k.y;
    k = kahan(stats[idx].sxy, stats[idx].sxy_c, dx * dy);
    stats[idx].sxy = k.x;
    stats[idx].sxy_c = k.y;
    // Extremes of x, y, f1, f2 (StatsAccumulator's min/max order).
    stats[idx].min[0] = min(stats[idx].min[0], x);
    stats[idx].max[0] = max(stats[idx].max[0], x);
    stats[idx].min[1] = min(stats[idx].min[1], y);
    stats[idx].max[1] = max(stats[idx].max[1], y);
    stats[idx].min[2] = min(stats[idx].min[2], q[F1]);
    stats[idx].max[2] = max(stats[idx].max[2], q[F1]);
    stats[idx].min[3] = min(stats[idx].min[3], q[F2]);
    stats[idx].max[3] = max(stats[idx].max[3], q[F2]);
    let half = select(0u, 1u, 2u * i >= run.window_steps);
    stats[idx].y_half_min[half] = min(stats[idx].y_half_min[half], y);
    stats[idx].y_half_max[half] = max(stats[idx].y_half_max[half], y);
    let foundation = body_foundation_force();
    let f = sqrt(foundation.x * foundation.x + foundation.y * foundation.y);
    stats[idx].foundation_peak = max(stats[idx].foundation_peak, f);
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
