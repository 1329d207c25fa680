//! Getting results off the device: buffers copied to mappable ones and read, the raw
//! statistics and states converted back into the CPU's types (`StatsAccumulator::finish` does
//! the statistics for both engines), and the refusal of results the kernel marked void.

use super::abi::{STATUS_DIVERGED, STATUS_OK, STATUS_POISONED, STATUS_UNKNOWN_CODE};
use super::device::one_line;
use super::dispatch::Chunk;
use super::state;
use super::variant::Variant;
use super::{GpuEngine, GpuError, GpuInstance, Plan, SolverCounts};
use crate::engine::stats::{SettleTolerance, Stats};
use crate::model::State;
use bytemuck::Pod;
use std::sync::mpsc;
use std::time::Duration;

/// What a run reads back.
pub(super) struct Output<V: Variant> {
    pub(super) stats: Vec<V::Stats>,
    pub(super) state: Option<Vec<State>>,
}

impl GpuEngine {
    /// Every chunk's statistics, and with `read_state` its final states, in instance order.
    pub(super) fn read_back<V: Variant>(
        &self,
        chunks: &[Chunk],
        read_state: bool,
        layers_total: usize,
    ) -> Result<Output<V>, GpuError> {
        let mut stats: Vec<V::Stats> = Vec::new();
        let mut states = read_state.then(Vec::new);
        for c in chunks {
            stats.extend(self.read_buffer::<V::Stats>(&c.stats)?);
            if let Some(states) = states.as_mut() {
                let raw: Vec<V::Real> = self.read_buffer(&c.state)?;
                let raw: Vec<f64> = raw.into_iter().map(V::to_f64).collect();
                states.extend(
                    (0..c.n as usize).map(|i| unflatten_soa(&raw, c.n as usize, i, layers_total)),
                );
            }
        }
        Ok(Output {
            stats,
            state: states,
        })
    }

    /// Refuse a batch in which an instance's result is void: a status other than ok/diverged
    /// (a kernel bug), or loops cut short by the driver.
    pub(super) fn refuse_void<V: Variant>(&self, stats: &[V::Stats]) -> Result<(), GpuError> {
        if let Some(i) = stats
            .iter()
            .position(|s| ![STATUS_OK, STATUS_DIVERGED].contains(&V::status(s)))
        {
            let status = V::status(&stats[i]);
            let why = match status {
                STATUS_POISONED => "STATUS_POISONED: the settle pipeline reached an averaging step",
                STATUS_UNKNOWN_CODE => "STATUS_UNKNOWN_CODE: the kernel met a contact-law, drive or scheme code it has no case for",
                _ => "a status the host does not know",
            };
            return Err(GpuError::Device(format!(
                "instance {i} came back with status {status} ({why}); this is a vibromap bug, the results are refused"
            )));
        }
        if let Some(i) = stats.iter().position(V::loop_cut) {
            return Err(GpuError::Device(format!(
                "{} cut the kernel's loops short (instance {i}): its per-invocation loop limit was reached; lower the steps per dispatch (GpuEngine::set_max_steps_per_dispatch)",
                self.adapter_name()
            )));
        }
        Ok(())
    }

    /// Copy a storage buffer to a mappable one and read it.
    pub(super) fn read_buffer<T: Pod>(&self, buffer: &wgpu::Buffer) -> Result<Vec<T>, GpuError> {
        let size = buffer.size();
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("vibromap readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("vibromap readback"),
            });
        encoder.copy_buffer_to_buffer(buffer, 0, &staging, 0, size);
        let index = self.queue.submit([encoder.finish()]);
        self.map_read(&staging, index)
    }

    /// Map a MAP_READ buffer written by submission `index`, read it and unmap it. Waits for
    /// that submission only: `PollType::wait_indefinitely()` waits for the latest one, which in
    /// the dispatch loop is the dispatch queued behind this one, and so emptied the queue at
    /// every read (issue 21 item 5). Counts the reads that found later work still queued
    /// ([`GpuEngine::reads_overlapped_for_tests`]).
    pub(super) fn map_read<T: Pod>(
        &self,
        staging: &wgpu::Buffer,
        index: wgpu::SubmissionIndex,
    ) -> Result<Vec<T>, GpuError> {
        let (tx, rx) = mpsc::channel();
        staging.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        let status = self
            .device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(index),
                timeout: None,
            })
            .map_err(|e| {
                GpuError::Device(one_line(&format!("waiting for the read-back failed: {e}")))
            })?;
        {
            let mut reads = self.reads.lock().unwrap_or_else(|e| e.into_inner());
            reads.0 += 1;
            reads.1 += u64::from(!status.is_queue_empty());
        }
        self.check_device()?;
        match rx.recv_timeout(Duration::from_secs(60)) {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                return Err(GpuError::Device(one_line(&format!(
                    "mapping the results failed: {e}"
                ))))
            }
            Err(_) => {
                return Err(GpuError::Device(
                    "mapping the results never completed".into(),
                ))
            }
        }
        let data = {
            let view = staging.get_mapped_range(..).map_err(|e| {
                GpuError::Device(one_line(&format!("reading the results failed: {e}")))
            })?;
            bytemuck::pod_collect_to_vec::<u8, T>(&view)
        };
        staging.unmap();
        Ok(data)
    }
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
                let mut st = V::accumulator(s, plan.window as u64)
                    .finish(inst.params.gravity, SettleTolerance::default());
                st.settle_time = V::settle_end(s).unwrap_or(plan.n_settle) as f64 * plan.dt;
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
