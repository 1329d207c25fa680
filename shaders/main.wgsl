// The entry point: the protocol (src/engine/protocol.rs, src/engine/cpu.rs run_instance) over
// one dispatch's steps, the divergence test, and the statistics' loads and stores.

/// protocol.rs has_diverged: non-finite body, |x|, |y|, |f1|, |f2| > RUNAWAY_DISPLACEMENT, or
/// feed η, η̇ non-finite or beyond FEED_BOUND.
fn has_diverged() -> bool {
    var diverged = false;
    for (var i = 0u; i < 6u; i++) {
        diverged = diverged || !real_is_finite(q[i]) || !real_is_finite(v[i]);
    }
    let bound: real = RUNAWAY_DISPLACEMENT;
    diverged = diverged || abs(q[X]) > bound || abs(q[Y]) > bound || abs(q[F1]) > bound || abs(q[F2]) > bound;
    let feed_bound: real = FEED_BOUND;
    for (var i = 0u; i < LAYERS_TOTAL; i++) {
        diverged = diverged || !real_is_finite(eta[i]) || abs(eta[i]) > feed_bound || !real_is_finite(eta_dot[i]) || abs(eta_dot[i]) > feed_bound;
    }
    return diverged;
}

/// The averaging window is over (StatsAccumulator::done): full, or ended by its precision
/// target in an earlier dispatch (GpuStats::target_met, which only the kernel with WITH_CELLS
/// sets; one met in this dispatch is the step loop's `finished`, the loop form's private copy of
/// the sums not being stored yet).
fn averaging_done(idx: u32) -> bool {
    return (st.count >= run.window_steps) | (WITH_CELLS & (stats[idx].target_met != 0u));
}

/// Loads the loop's part of GpuStats (LoopStats: status, counters, the settle detector) into
/// `st`, in both pipelines; the averaging sums stay in storage, where stats_push updates them.
fn load_loop_stats(idx: u32) {
    st.count = stats[idx].count;
    st.status = stats[idx].status;
    st.diverged_step = stats[idx].diverged_step;
    st.solves = stats[idx].solves;
    st.passes = stats[idx].passes;
    st.fallbacks = stats[idx].fallbacks;
    st.loop_cut = stats[idx].loop_cut;
    st.settle_count = stats[idx].settle_count;
    st.settle_windows = stats[idx].settle_windows;
    st.settle_end = stats[idx].settle_end;
    st.settle_velocity_sum = stats[idx].settle_velocity_sum;
    st.settle_min = stats[idx].settle_min;
    st.settle_max = stats[idx].settle_max;
    st.settle_previous = stats[idx].settle_previous;
    st.settle_sub_sum = stats[idx].settle_sub_sum;
    st.settle_sub_mean_sum = stats[idx].settle_sub_mean_sum;
    st.settle_sub_mean_sq = stats[idx].settle_sub_mean_sq;
    st.settle_previous_stderr = stats[idx].settle_previous_stderr;
    st.settle_sub_count = stats[idx].settle_sub_count;
    st.settle_subs = stats[idx].settle_subs;
}

/// Stores `st` back into the loop's part of GpuStats.
fn store_loop_stats(idx: u32) {
    stats[idx].count = st.count;
    stats[idx].status = st.status;
    stats[idx].diverged_step = st.diverged_step;
    stats[idx].solves = st.solves;
    stats[idx].passes = st.passes;
    stats[idx].fallbacks = st.fallbacks;
    stats[idx].loop_cut = st.loop_cut;
    stats[idx].settle_count = st.settle_count;
    stats[idx].settle_windows = st.settle_windows;
    stats[idx].settle_end = st.settle_end;
    stats[idx].settle_velocity_sum = st.settle_velocity_sum;
    stats[idx].settle_min = st.settle_min;
    stats[idx].settle_max = st.settle_max;
    stats[idx].settle_previous = st.settle_previous;
    stats[idx].settle_sub_sum = st.settle_sub_sum;
    stats[idx].settle_sub_mean_sum = st.settle_sub_mean_sum;
    stats[idx].settle_sub_mean_sq = st.settle_sub_mean_sq;
    stats[idx].settle_previous_stderr = st.settle_previous_stderr;
    stats[idx].settle_sub_count = st.settle_sub_count;
    stats[idx].settle_subs = st.settle_subs;
}

/// Advances the live instance of slot gid.x + gid.y · (64 · num_workgroups.x) by
/// run.step_count steps (a 2-D grid covers batches beyond 65535 workgroups; the host sizes the
/// grid by the live count it last read, which only shrinks, so slots beyond live_in.count
/// return). Diverged and finished instances are not in the list.
@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let slot = gid.x + gid.y * nwg.x * WORKGROUP_SIZE;
    if slot >= live_in.count {
        return;
    }
    let idx = live_in.index[slot];
    if idx >= run.n_instances {
        return;
    }
    set_lane(gid);
    load_loop_stats(idx);
    let collect = (run.flags & FLAG_STATS) != 0u;
    // Diverged, or (with statistics) the averaging window is over: nothing left to do.
    if st.status != STATUS_OK || (collect && averaging_done(idx)) {
        return;
    }
    p = params[idx];
    load_state(idx);
    // `&`, not `&&`: naga lowers a short-circuit into a local bool (a word per invocation).
    if WITH_AVERAGING & collect {
        load_sums(idx);
    }
    let dt = run.dt;
    let check = (run.flags & FLAG_CHECK) != 0u;
    let detect = collect && run.settle_window_steps > 0u;
    var finished = false;
    var s = 0u;
    for (; s < run.step_count; s++) {
        let step = run.first_step + s + 1u;
        conveyor_step(dt);
        if st.status != STATUS_OK {
            // An unknown code: nothing this instance computes is a result.
            break;
        }
        // Averaging starts after settle_end steps: the cap, or the end of the first steady
        // window (cpu.rs run_instance).
        var settle_end = run.n_settle;
        if st.settle_end != 0u {
            settle_end = st.settle_end;
        }
        if collect && step > settle_end {
            // The settle pipeline (WITH_AVERAGING = false) is only dispatched over settling
            // steps; reaching an averaging step in it poisons the instance instead of skipping.
            if WITH_AVERAGING {
                // Full, or ended here by the precision target (cells_push).
                let met = stats_push(idx);
                finished = (st.count >= run.window_steps) | met;
            } else {
                st.status = STATUS_POISONED;
                break;
            }
        } else if detect && settle_push() && step < settle_end {
            st.settle_end = step;
        }
        if check && (step % CHECK_EVERY == 0u || step == run.n_total || finished) {
            if has_diverged() {
                st.status = STATUS_DIVERGED;
                st.diverged_step = step;
                break;
            }
        }
        if finished {
            break;
        }
    }
    note_loop_cut(s < run.step_count && st.status == STATUS_OK && !finished);
    if st.status == STATUS_OK && !finished && !(collect && averaging_done(idx)) {
        atomicAdd(&unfinished, 1u);
        // Appended in the order the invocations get here: within a workgroup that is mostly
        // slot order, so neighbours in ω stay neighbours (issue 21 item 1's shared skip).
        live_out.index[atomicAdd(&live_out.count, 1u)] = idx;
    }
    store_state(idx);
    // Before the loop's part: a private copy of the sums carries stale loop words.
    if WITH_AVERAGING & collect {
        store_sums(idx);
    }
    store_loop_stats(idx);
}
