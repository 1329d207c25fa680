// The statistics (src/engine/stats.rs StatsAccumulator, SettleDetector), accumulated on the fly.

/// One step of Kahan's compensated sum: returns (new sum, new compensation). `run.unit` is
/// exactly 1 but unknown to the compiler: without it Mesa folds (sum + y) - sum into y and the
/// compensation vanishes (measured: the f32 mean of a constant 133.2 came out as 133.227).
fn kahan(sum: real, comp: real, x: real) -> vec2<real> {
    let y = x - comp;
    let t = (sum + y) * run.unit;
    return vec2<real>(t, (t - sum) - y);
}

/// StatsAccumulator::push of cpu.rs `sample` at the current state.
fn stats_push() {
    // Sample
    let feed_velocity = feed_mean_velocity();
    let x = q[X];
    let y = q[Y];
    let f1 = q[F1];
    let f2 = q[F2];
    let phidot = v[PHI];
    let foundation = body_foundation_force();

    let i = st.count;
    if i == 0u {
        st.origin_x = x;
        st.origin_y = y;
    }
    // batch_of(i) = i * N_BATCHES / steps_total in integers.
    let b = (i * N_BATCHES) / run.window_steps;
    // Predicated over every batch so that the indices are constants (engine::gpu::unroll).
    for (var n = 0u; n < N_BATCHES; n++) {
        if n == b {
            let kb = kahan(st.batch_sum[n], st.batch_sum_c[n], feed_velocity);
            st.batch_sum[n] = kb.x;
            st.batch_sum_c[n] = kb.y;
        }
    }
    var k = kahan(st.phidot_sum, st.phidot_sum_c, phidot);
    st.phidot_sum = k.x;
    st.phidot_sum_c = k.y;
    let dx = x - st.origin_x;
    let dy = y - st.origin_y;
    k = kahan(st.sx, st.sx_c, dx);
    st.sx = k.x;
    st.sx_c = k.y;
    k = kahan(st.sy, st.sy_c, dy);
    st.sy = k.x;
    st.sy_c = k.y;
    k = kahan(st.sxx, st.sxx_c, dx * dx);
    st.sxx = k.x;
    st.sxx_c = k.y;
    k = kahan(st.syy, st.syy_c, dy * dy);
    st.syy = k.x;
    st.syy_c = k.y;
    k = kahan(st.sxy, st.sxy_c, dx * dy);
    st.sxy = k.x;
    st.sxy_c = k.y;
    let vals = array<real, 4>(x, y, f1, f2);
    for (var m = 0u; m < 4u; m++) {
        st.min[m] = min(st.min[m], vals[m]);
        st.max[m] = max(st.max[m], vals[m]);
    }
    let half = select(0u, 1u, 2u * i >= run.window_steps);
    for (var h = 0u; h < 2u; h++) {
        if h == half {
            st.y_half_min[h] = min(st.y_half_min[h], y);
            st.y_half_max[h] = max(st.y_half_max[h], y);
        }
    }
    let f = sqrt(foundation.x * foundation.x + foundation.y * foundation.y);
    st.foundation_peak = max(st.foundation_peak, f);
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
