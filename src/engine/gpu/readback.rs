//! What the host makes of the words a run read back (`dispatch` reads them with `device`'s
//! `read_buffer`): the refusal of results the kernel marked void, the raw statistics and states
//! converted back into the CPU's types (`StatsAccumulator::finish` does the statistics for both
//! engines, `state::from_words` the states). No `impl GpuEngine` here.

use super::abi::{STATUS_DIVERGED, STATUS_OK, STATUS_POISONED, STATUS_UNKNOWN_CODE};
use super::state;
use super::variant::Variant;
use super::{GpuError, GpuInstance, Plan, SolverCounts};
use crate::engine::stats::{SettleTolerance, Stats};
use crate::model::State;

/// What a run reads back.
pub(super) struct Output<V: Variant> {
    pub(super) stats: Vec<V::Stats>,
    pub(super) state: Option<Vec<State>>,
}

/// Refuse a batch in which an instance's result is void: a status other than ok/diverged
/// (a kernel bug), or loops cut short by the driver.
pub(super) fn refuse_void<V: Variant>(stats: &[V::Stats], adapter: &str) -> Result<(), GpuError> {
    if let Some(i) = stats
        .iter()
        .position(|s| ![STATUS_OK, STATUS_DIVERGED].contains(&V::status(s)))
    {
        let status = V::status(&stats[i]);
        let why = match status {
            STATUS_POISONED => "STATUS_POISONED: the settle pipeline reached an averaging step",
            STATUS_UNKNOWN_CODE => "STATUS_UNKNOWN_CODE: the kernel met a contact-law, drive, scheme or averaging-window code it has no case for",
            _ => "a status the host does not know",
        };
        return Err(GpuError::Device(format!(
            "instance {i} came back with status {status} ({why}); this is a vibromap bug, the results are refused"
        )));
    }
    if let Some(i) = stats.iter().position(V::loop_cut) {
        return Err(GpuError::Device(format!(
            "{} cut the kernel's loops short (instance {i}): its per-invocation loop limit was reached; lower the steps per dispatch (GpuEngine::set_max_steps_per_dispatch)",
            adapter
        )));
    }
    Ok(())
}

/// The kernel's sums finished by the CPU's code; the settle time is the detected steady state's
/// (Timing::settle_window, the kernel's `settle_push`) or the cap.
pub(super) fn finish_all<V: Variant>(
    instances: &[GpuInstance],
    plan: &Plan,
    out: Output<V>,
) -> Vec<(Stats, SolverCounts)> {
    instances
        .iter()
        .zip(&out.stats)
        .map(|(inst, s)| {
            let stats = if V::status(s) == STATUS_DIVERGED {
                Stats::diverged()
            } else {
                let acc = V::accumulator(s, plan);
                let mut st = acc.finish(inst.params.gravity, SettleTolerance::default());
                st.set_times(
                    V::settle_end(s).unwrap_or(plan.n_settle) as f64 * plan.dt,
                    acc.count as f64 * plan.dt,
                );
                st
            };
            (stats, V::counts(s))
        })
        .collect()
}

/// Instance `i` of a structure-of-arrays state buffer holding `n` instances (ξ NaN: the kernel
/// does not carry it, `state::from_words`).
pub(super) fn unflatten_soa(raw: &[f64], n: usize, i: usize, layers_total: usize) -> State {
    state::from_words(layers_total, |e| raw[e * n + i])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::gpu::state::{kernel_state, state_len};
    use crate::model::{Conveyor, Params};

    #[test]
    fn soa_round_trip() {
        let c = Conveyor::new(&Params::default());
        let mut s = c.initial_state(140.0, 1.0);
        s.feed.eta[3] = 0.5;
        s.feed.xi_dot[19] = -2.0;
        let flat = kernel_state(&s);
        assert_eq!(flat.len(), state_len(20));
        let n = 3;
        let mut raw = vec![0.0; flat.len() * n];
        for (e, v) in flat.iter().enumerate() {
            raw[e * n + 1] = *v;
        }
        let back = unflatten_soa(&raw, n, 1, 20);
        assert!(back.feed.xi.iter().all(|x| x.is_nan()), "ξ is not carried");
        let mut expected = s.clone();
        expected.feed.xi = back.feed.xi.clone();
        assert_eq!(back.body, expected.body);
        assert_eq!(back.feed.eta, expected.feed.eta);
        assert_eq!(back.feed.eta_dot, expected.feed.eta_dot);
        assert_eq!(back.feed.xi_dot, expected.feed.xi_dot);
        assert_eq!(back.feed.reaction, expected.feed.reaction);
    }
}
