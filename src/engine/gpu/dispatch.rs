//! Running a batch: its pipelines (compiled on first use and cached), its buffers (split into
//! chunks that fit the device's limits), the dispatch loop (steps per dispatch sized towards a
//! wall-time target, two submissions in flight, early stop once every instance is done), reading
//! it back, and the pure sizing rules it follows, unit-tested below.

use super::abi::{BatchCodes, FLAG_STATS, SCHEME_IMPLICIT, WORKGROUP_SIZE};
use super::error::{one_line, poisoned};
use super::readback::{refuse_void, unflatten_soa, Output};
use super::shader::{shader_source_form, KernelForm};
use super::state::{kernel_state, state_len};
use super::variant::Variant;
use super::{batch_shape, GpuEngine, GpuError, GpuInstance, Plan, Precision};
use crate::linear::warm_start::initial_state;
use crate::model::column_solve::max_passes;
use crate::model::conveyor::IMPLICIT_PASSES;
use std::sync::Arc;
use std::time::{Duration, Instant};
use wgpu::util::DeviceExt;

/// Upper bound on the steps one dispatch advances every instance by on a software adapter
/// (llvmpipe's per-invocation loop limit, docs/GPU.md; the implicit scheme is capped lower by
/// [`software_implicit_steps`]). Hardware adapters have no step cap: the wall-time target
/// alone sizes their dispatches.
pub const SOFTWARE_MAX_STEPS_PER_DISPATCH: u32 = 2000;
/// Submissions kept in flight: the next dispatch is queued before the previous one is waited
/// for, so the device does not idle through the host's round trip.
const IN_FLIGHT: usize = 2;

/// A submitted dispatch: its submission, its read-back slot, its steps and the steps done
/// once it completes.
struct InFlight {
    index: wgpu::SubmissionIndex,
    slot: usize,
    count: u32,
    done: u32,
}
/// Instance-steps of the first dispatch of a run, before its duration has been measured.
const FIRST_DISPATCH_WORK: u64 = 1 << 18;
/// Loop iterations (back-edges of all loops together) that Mesa's llvmpipe/lavapipe lets one
/// invocation run before it silently leaves every loop (gallivm's LP_MAX_TGSI_LOOP_ITERATIONS;
/// measured: an implicit-scheme dispatch stopped after 887 steps of ~74 iterations each).
pub(super) const SOFTWARE_LOOP_ITERATIONS: u64 = 65_535;

/// Most steps one dispatch of the implicit scheme may take on a software adapter: the loop
/// limit over a bound on the kernel's loop iterations per step, every column solve taking its
/// largest number of active-set passes, and both body–feed passes taken (the loops of fixed
/// trip count are unrolled by the compiler; the PGS fallback is not covered, a cut it causes is
/// detected and reported).
pub fn software_implicit_steps(columns: u32, layers: u32) -> u32 {
    // Per body–feed pass: every column's two solves at their most passes, and the pass loop's
    // own trip (shaders/step.wgsl conveyor_step_implicit); one more for the step loop.
    let per_step = (IMPLICIT_PASSES as u64)
        * (columns as u64 * (1 + 2 * max_passes(layers as usize) as u64) + 1)
        + 1;
    (SOFTWARE_LOOP_ITERATIONS / per_step).max(1) as u32
}

/// Workgroup grid (x, y) covering `n` instances with x ≤ `per_dimension` (a 2-D grid covers
/// batches beyond the per-dimension limit; the kernel linearises gid.x + gid.y · 64 · x).
pub fn grid(n: u32, per_dimension: u32) -> (u32, u32) {
    let groups = n.div_ceil(WORKGROUP_SIZE);
    let x = groups.min(per_dimension.max(1)).max(1);
    (x, groups.div_ceil(x).max(1))
}

/// What bounds the instances of one set of buffers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChunkLimits {
    /// Largest storage binding (and buffer) in bytes.
    pub binding_bytes: u64,
    /// Workgroups per grid dimension.
    pub per_dimension: u32,
    /// A cap set by the caller (`set_max_instances_per_buffer`).
    pub instances: u64,
}

/// Largest number of instances one set of buffers may hold: the largest per-instance buffer
/// row (`row_bytes`) must fit a binding, the instances a 2-D grid, and the state's 32-bit word
/// index e · n + i (`state_words` reals per instance) must not wrap.
pub fn max_chunk(limits: &ChunkLimits, row_bytes: u64, state_words: u64) -> u64 {
    let dim = limits.per_dimension.max(1) as u64;
    let grid = dim * dim * WORKGROUP_SIZE as u64;
    let index = (u32::MAX as u64) / state_words.max(1);
    (limits.binding_bytes / row_bytes.max(1))
        .min(grid)
        .min(index)
        .min(limits.instances)
        .max(1)
}

/// The step cap of one dispatch: `max_steps`, and where llvmpipe's loop limit applies (the
/// implicit scheme on a software adapter) [`software_implicit_steps`].
pub fn steps_cap(max_steps: u32, loop_limited: bool, columns: u32, layers: u32) -> u32 {
    let kmax = max_steps.max(1);
    if loop_limited {
        kmax.min(software_implicit_steps(columns, layers))
    } else {
        kmax
    }
}

/// Fewest steps a dispatch takes, wall-time target or not (unless the cap is lower): every
/// dispatch loads and stores each instance's state, parameters and statistics and costs a host
/// round trip, a few steps' worth, so a batch large enough that one step outlasts the target
/// (10⁵ instances on lavapipe) would otherwise run one step per dispatch and spend most of its
/// time there (measured: docs/GPU.md "Dispatches of bounded length").
pub const MIN_STEPS_PER_DISPATCH: u32 = 32;

/// Steps of a run's first dispatch, before any has been timed: FIRST_DISPATCH_WORK
/// instance-steps, at least MIN_STEPS_PER_DISPATCH, at most the cap.
pub fn first_steps(n_instances: u64, kmax: u32) -> u32 {
    let floor = MIN_STEPS_PER_DISPATCH.min(kmax).max(1) as u64;
    (FIRST_DISPATCH_WORK / n_instances.max(1)).clamp(floor, kmax.max(1) as u64) as u32
}

/// Steps of the dispatch after one of `count` steps that took `elapsed`: scaled towards
/// `target`, at most doubling, at least MIN_STEPS_PER_DISPATCH, at most the cap.
pub fn next_steps(count: u32, elapsed: Duration, target: Duration, kmax: u32) -> u32 {
    let ratio = target.as_secs_f64() / elapsed.as_secs_f64().max(1e-6);
    let next = (count as f64 * ratio).clamp(1.0, 2.0 * count as f64);
    let floor = MIN_STEPS_PER_DISPATCH.min(kmax).max(1);
    (next.min(u32::MAX as f64) as u32).clamp(floor, kmax.max(1))
}

/// The next submission after `submitted` steps with `k` steps wanted: its steps and whether it
/// runs on the settle pipeline. Without steady-state detection the settling steps are known:
/// they run on the settle pipeline (no statistics code), and a dispatch ends where averaging
/// begins; a run without statistics is all settling.
fn next_submission(plan: &Plan, k: u32, submitted: u32) -> (u32, bool) {
    let mut count = k.min(plan.n_total - submitted);
    let stats = plan.flags & FLAG_STATS != 0;
    let settling = !stats || (plan.settle_window == 0 && submitted < plan.n_settle);
    if stats && settling {
        count = count.min(plan.n_settle - submitted);
    }
    (count, settling)
}

/// Buffers of one chunk of a batch (a chunk fits the device's storage-buffer limits).
pub(super) struct Chunk {
    pub(super) n: u32,
    run: wgpu::Buffer,
    pub(super) state: wgpu::Buffer,
    pub(super) stats: wgpu::Buffer,
    /// The two live lists (a count word, then instance indices; shaders/instance.wgsl
    /// `LiveIn`/`LiveOut`): dispatch d reads `live[d % 2]` and appends to the other.
    live: [wgpu::Buffer; 2],
    /// `bind_groups[p]` reads `live[p]` and appends to `live[1 - p]`.
    bind_groups: [wgpu::BindGroup; 2],
}

impl GpuEngine {
    /// The step cap of one dispatch of `scheme` for a feed shape: [`Self::max_steps_per_dispatch`],
    /// and on a software adapter the implicit scheme's loop-limit bound.
    fn steps_cap(&self, scheme: u32, columns: u32, layers: u32) -> u32 {
        let loop_limited = scheme == SCHEME_IMPLICIT && self.is_software() && self.software_cap;
        steps_cap(self.max_steps_per_dispatch(), loop_limited, columns, layers)
    }

    /// Largest number of instances one set of buffers may hold.
    fn max_chunk(
        &self,
        state_bytes: u64,
        stats_bytes: u64,
        params_bytes: u64,
        state_words: u64,
    ) -> u64 {
        let limits = ChunkLimits {
            binding_bytes: self
                .limits
                .max_storage_buffer_binding_size
                .min(self.limits.max_buffer_size),
            per_dimension: self.workgroups_per_dimension(),
            instances: self.chunk_limit as u64,
        };
        max_chunk(
            &limits,
            state_bytes.max(stats_bytes).max(params_bytes),
            state_words,
        )
    }

    pub(super) fn workgroups_per_dimension(&self) -> u32 {
        self.limits
            .max_compute_workgroups_per_dimension
            .min(self.grid_limit)
            .max(1)
    }

    /// Upload the batch, integrate it in dispatches of bounded length, read back the results.
    pub(super) fn execute<V: Variant>(
        &self,
        instances: &[GpuInstance],
        plan: &Plan,
        progress: &mut dyn FnMut(u64, u64),
    ) -> Result<Output<V>, GpuError> {
        if V::PRECISION == Precision::F64 && !self.f64_supported {
            return Err(GpuError::NoF64(format!(
                "adapter {} lacks wgpu::Features::SHADER_F64; use --precision f32",
                self.adapter_name()
            )));
        }
        let (columns, layers) = batch_shape(instances)?;
        let layers_total = (columns * layers) as usize;
        // The parameters as uploaded (test overrides included), built once: the batch's codes
        // are read from them, and each chunk uploads its part.
        let params: Vec<V::Params> = instances
            .iter()
            .map(|i| {
                let mut p = V::params(i);
                V::override_codes(&mut p, &self.code_override);
                p
            })
            .collect();
        let codes = self.batch_codes::<V>(&params, plan);
        // Compiled where first dispatched: a run without statistics needs only the settle
        // pipeline, one with steady-state detection only the averaging one.
        let mut averaging_pipeline = None;
        let mut settle_pipeline = None;
        self.check_device()?;

        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);

        let real = std::mem::size_of::<V::Real>() as u64;
        let words = state_len(layers_total) as u64;
        let chunk_max = self.max_chunk(
            words * real,
            std::mem::size_of::<V::Stats>() as u64,
            std::mem::size_of::<V::Params>() as u64,
            words,
        ) as usize;

        let unfinished = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("vibromap unfinished"),
                contents: bytemuck::bytes_of(&0u32),
                usage: wgpu::BufferUsages::STORAGE
                    | wgpu::BufferUsages::COPY_SRC
                    | wgpu::BufferUsages::COPY_DST,
            });
        let mut chunks = Vec::new();
        for (part, part_params) in instances.chunks(chunk_max).zip(params.chunks(chunk_max)) {
            chunks.push(self.upload::<V>(part, part_params, plan, layers_total, &unfinished)?);
        }
        // With steady-state detection, or a precision target that ends an instance's window
        // where its cells meet it, instances finish at different steps; the dispatches stop
        // once none is left (the kernel counts the unfinished ones) and each covers only the
        // instances still live (compaction).
        let detect =
            (plan.settle_window > 0 || plan.may_stop_early()) && plan.flags & FLAG_STATS != 0;

        // Integrate: dispatches sized by the wall-time target, two in flight, so the device
        // never waits for the host between them.
        let total = plan.n_total;
        let n_all = instances.len() as u64;
        let kmax = self.steps_cap(plan.scheme, columns, layers);
        let staging: Vec<wgpu::Buffer> = (0..IN_FLIGHT)
            .map(|_| {
                self.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("vibromap unfinished readback"),
                    size: 4,
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                })
            })
            .collect();
        let mut k = first_steps(n_all, kmax);
        // Which live list the next dispatch reads (the other one it appends to), and how many
        // instances of the batch were live at the last read-back (issue 21 item 2: the grid
        // shrinks with it; without detection nothing is read and the grid stays whole).
        let mut parity = 0usize;
        let mut live_bound = u32::MAX;
        let mut submitted: u32 = 0;
        let mut in_flight: std::collections::VecDeque<InFlight> = Default::default();
        let mut slot = 0usize;
        let mut last_done = Instant::now();
        loop {
            while submitted < total && in_flight.len() < IN_FLIGHT {
                let (count, settling) = next_submission(plan, k, submitted);
                if detect {
                    self.queue
                        .write_buffer(&unfinished, 0, bytemuck::bytes_of(&0u32));
                }
                for c in &chunks {
                    self.queue.write_buffer(
                        &c.run,
                        0,
                        bytemuck::bytes_of(&V::run(plan, c.n, submitted, count)),
                    );
                }
                let mut encoder =
                    self.device
                        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                            label: Some("vibromap steps"),
                        });
                // The list this dispatch appends to starts empty; the one it reads is what the
                // previous dispatch appended (queue order).
                for c in &chunks {
                    encoder.clear_buffer(&c.live[1 - parity], 0, Some(4));
                }
                {
                    let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: Some("vibromap steps"),
                        timestamp_writes: None,
                    });
                    let (slot, averaging) = if settling {
                        (&mut settle_pipeline, false)
                    } else {
                        (&mut averaging_pipeline, true)
                    };
                    if slot.is_none() {
                        let form = KernelForm {
                            unrolled: self.unrolled,
                            averaging,
                            // The settle pipeline has no statistics: its cells are off, so one
                            // settle pipeline serves every averaging rule.
                            cells: averaging && plan.cells(),
                            codes,
                        };
                        *slot = Some(self.pipeline(V::PRECISION, columns, layers, form)?);
                    }
                    pass.set_pipeline(slot.as_deref().expect("compiled above"));
                    for c in &chunks {
                        let live = c.n.min(live_bound);
                        let (x, y) = grid(live, self.workgroups_per_dimension());
                        {
                            let mut slots = self.slots.lock().unwrap_or_else(|e| e.into_inner());
                            slots.0 += 1;
                            slots.1 += u64::from(live);
                        }
                        pass.set_bind_group(0, &c.bind_groups[parity], &[]);
                        pass.dispatch_workgroups(x, y, 1);
                    }
                }
                parity = 1 - parity;
                if detect {
                    encoder.copy_buffer_to_buffer(&unfinished, 0, &staging[slot], 0, 4);
                }
                if in_flight.is_empty() {
                    last_done = Instant::now();
                }
                let index = self.queue.submit([encoder.finish()]);
                submitted += count;
                in_flight.push_back(InFlight {
                    index,
                    slot,
                    count,
                    done: submitted,
                });
                slot = (slot + 1) % IN_FLIGHT;
            }
            let Some(f) = in_flight.pop_front() else {
                break;
            };
            self.wait(f.index.clone())?;
            // With the queue kept busy, the time since the previous dispatch completed is this
            // one's own duration.
            let now = Instant::now();
            let elapsed = now - last_done;
            last_done = now;
            if detect {
                let live = self
                    .map_read::<u32>(&staging[f.slot], f.index)?
                    .first()
                    .copied()
                    .unwrap_or(u32::MAX);
                if live == 0 {
                    // Every instance is done; what is still in flight returns at once.
                    for rest in in_flight.drain(..) {
                        self.wait(rest.index)?;
                    }
                    progress(total as u64, total as u64);
                    break;
                }
                live_bound = live_bound.min(live);
            }
            progress(f.done as u64, total as u64);
            k = next_steps(f.count, elapsed, self.target_dispatch, kmax);
        }

        let out = self.read_back::<V>(&chunks, plan.read_state, layers_total)?;
        if let Some(e) = pollster::block_on(validation.pop()) {
            return Err(GpuError::Device(one_line(&format!(
                "validation error: {e}"
            ))));
        }
        if let Some(e) = pollster::block_on(oom.pop()) {
            return Err(GpuError::Device(one_line(&format!(
                "out of GPU memory for {} instances: {e}",
                instances.len()
            ))));
        }
        self.check_device()?;
        refuse_void::<V>(&out.stats, &self.adapter_name())?;
        Ok(out)
    }

    fn upload<V: Variant>(
        &self,
        part: &[GpuInstance],
        params: &[V::Params],
        plan: &Plan,
        layers_total: usize,
        unfinished: &wgpu::Buffer,
    ) -> Result<Chunk, GpuError> {
        let n = part.len();
        let words = state_len(layers_total);
        let mut state = vec![V::real(0.0); words * n];
        for (i, inst) in part.iter().enumerate() {
            let s = initial_state(
                &inst.params,
                plan.start,
                inst.omega_ss,
                inst.phi0,
                inst.perturbation.as_ref(),
            );
            for (e, value) in kernel_state(&s).into_iter().enumerate() {
                state[e * n + i] = V::real(value);
            }
        }
        let stats = vec![V::stats_init(); n];
        let usage_rw = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_SRC
            | wgpu::BufferUsages::COPY_DST;
        let params_buf = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("vibromap params"),
                contents: bytemuck::cast_slice(params),
                usage: wgpu::BufferUsages::STORAGE,
            });
        let state_buf = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("vibromap state"),
                contents: bytemuck::cast_slice(&state),
                usage: usage_rw,
            });
        let stats_buf = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("vibromap stats"),
                contents: bytemuck::cast_slice(&stats),
                usage: usage_rw,
            });
        let run_buf = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("vibromap run"),
                contents: bytemuck::bytes_of(&V::run(plan, n as u32, 0, 0)),
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            });
        // The first dispatch reads every instance in order; the other list is written before
        // it is read.
        let first: Vec<u32> = std::iter::once(n as u32).chain(0..n as u32).collect();
        let live = [first, vec![0u32; n + 1]].map(|words| {
            self.device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("vibromap live"),
                    contents: bytemuck::cast_slice(&words),
                    usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
                })
        });
        let bind_groups = [0usize, 1].map(|p| {
            self.device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("vibromap conveyor"),
                layout: &self.bind_group_layout,
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: run_buf.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 1,
                        resource: params_buf.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 2,
                        resource: state_buf.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 3,
                        resource: stats_buf.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 4,
                        resource: unfinished.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 5,
                        resource: live[p].as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 6,
                        resource: live[1 - p].as_entire_binding(),
                    },
                ],
            })
        });
        Ok(Chunk {
            n: n as u32,
            run: run_buf,
            state: state_buf,
            stats: stats_buf,
            live,
            bind_groups,
        })
    }

    /// The codes the kernel of this batch fixes: those all its instances' parameters (as
    /// uploaded) share, or none with batch constants off.
    pub(super) fn batch_codes<V: Variant>(&self, params: &[V::Params], plan: &Plan) -> BatchCodes {
        if !self.batch_constants {
            return BatchCodes::VARIES;
        }
        BatchCodes::shared(plan.scheme, params.iter().map(V::codes))
    }

    /// The main pipeline for a precision, feed shape and kernel form, compiled on first use.
    pub(super) fn pipeline(
        &self,
        precision: Precision,
        columns: u32,
        layers: u32,
        form: KernelForm,
    ) -> Result<Arc<wgpu::ComputePipeline>, GpuError> {
        let key = (precision, columns, layers, form);
        if let Some(p) = self.pipelines.lock().map_err(|_| poisoned())?.get(&key) {
            return Ok(p.clone());
        }
        let src = shader_source_form(precision, columns, layers, form);
        let pipeline = Arc::new(self.compile(
            &src,
            "main",
            Some(&self.pipeline_layout),
            &format!(
                "the {} kernel for {columns}x{layers} layers",
                precision.name()
            ),
        )?);
        self.pipelines
            .lock()
            .map_err(|_| poisoned())?
            .insert(key, pipeline.clone());
        Ok(pipeline)
    }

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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::gpu::abi::{FLAG_CHECK, SCHEME_EXPLICIT};
    use crate::engine::stats::SteadyTolerance;
    use crate::linear::warm_start::Start;

    #[test]
    fn the_grid_covers_every_instance_within_the_per_dimension_limit() {
        for &(n, dim) in &[
            (1, 65535),
            (64, 65535),
            (65, 65535),
            (1_000_000, 65535),
            (1000, 3),
            (64 * 9, 3),
            (64 * 9 + 1, 3),
            (0, 7),
        ] {
            let (x, y) = grid(n, dim);
            assert!(
                x >= 1 && y >= 1 && x <= dim.max(1),
                "{n} on {dim}: ({x}, {y})"
            );
            let groups = n.div_ceil(WORKGROUP_SIZE);
            assert!(x * y >= groups, "{n} on {dim}: ({x}, {y}) misses instances");
            // No row of workgroups is wasted: one row fewer would not cover them.
            assert!(
                x * (y - 1) < groups.max(1),
                "{n} on {dim}: ({x}, {y}) has an empty row"
            );
        }
        assert_eq!(grid(64 * 9 + 1, 3), (3, 4));
    }

    #[test]
    fn a_chunk_respects_each_limit_and_holds_at_least_one_instance() {
        let roomy = ChunkLimits {
            binding_bytes: 1 << 40,
            per_dimension: 65535,
            instances: u64::MAX,
        };
        // The 32-bit state index binds first for huge bindings: e * n + i < 2^32.
        assert_eq!(max_chunk(&roomy, 300, 75), u32::MAX as u64 / 75);
        let binding = ChunkLimits {
            binding_bytes: 128 << 20,
            ..roomy
        };
        assert_eq!(max_chunk(&binding, 600, 75), (128 << 20) / 600);
        let grid = ChunkLimits {
            per_dimension: 2,
            ..roomy
        };
        assert_eq!(max_chunk(&grid, 600, 75), 2 * 2 * WORKGROUP_SIZE as u64);
        let capped = ChunkLimits {
            instances: 17,
            ..roomy
        };
        assert_eq!(max_chunk(&capped, 600, 75), 17);
        let tiny = ChunkLimits {
            binding_bytes: 10,
            ..roomy
        };
        assert_eq!(max_chunk(&tiny, 600, 75), 1);
    }

    #[test]
    fn the_software_cap_keeps_a_dispatch_below_llvmpipes_loop_limit() {
        for (columns, layers) in [(1, 1), (5, 4), (8, 8), (3, 64)] {
            let k = software_implicit_steps(columns, layers);
            let per_step = IMPLICIT_PASSES as u64
                * (columns as u64 * (1 + 2 * max_passes(layers as usize) as u64) + 1)
                + 1;
            assert!(k >= 1);
            assert!(
                k == 1 || k as u64 * per_step <= SOFTWARE_LOOP_ITERATIONS,
                "{columns}x{layers}"
            );
            assert_eq!(steps_cap(2000, true, columns, layers), k.min(2000));
            assert_eq!(steps_cap(2000, false, columns, layers), 2000);
        }
        assert_eq!(steps_cap(0, false, 5, 4), 1, "a cap of 0 still advances");
    }

    #[test]
    fn the_step_count_scales_towards_the_target_at_most_doubling() {
        let ms = Duration::from_millis;
        // Twice too fast: doubles; ten times too fast: still only doubles.
        assert_eq!(next_steps(100, ms(20), ms(40), u32::MAX), 200);
        assert_eq!(next_steps(100, ms(4), ms(40), u32::MAX), 200);
        // Too slow: shrinks in proportion, never below MIN_STEPS_PER_DISPATCH, nor below one
        // step where the cap is lower still.
        assert_eq!(next_steps(100, ms(80), ms(40), u32::MAX), 50);
        assert_eq!(
            next_steps(100, Duration::from_secs(1000), ms(40), u32::MAX),
            MIN_STEPS_PER_DISPATCH
        );
        assert_eq!(next_steps(100, Duration::from_secs(1000), ms(40), 5), 5);
        assert_eq!(next_steps(1, Duration::from_secs(1000), ms(40), 0), 1);
        // Never above the cap, and an unmeasurably short dispatch does not divide by zero.
        assert_eq!(next_steps(100, ms(20), ms(40), 150), 150);
        assert_eq!(
            next_steps(u32::MAX, Duration::ZERO, ms(40), u32::MAX),
            u32::MAX
        );
        assert_eq!(first_steps(1, 2000), 2000);
        assert_eq!(first_steps(1 << 20, 2000), MIN_STEPS_PER_DISPATCH);
        assert_eq!(first_steps(1 << 20, 7), 7);
        assert_eq!(first_steps(1 << 10, 2000), 256);
        assert_eq!(first_steps(0, 5), 5);
    }

    fn plan(flags: u32, n_settle: u32, n_total: u32, settle_window: u32) -> Plan {
        Plan {
            dt: 1e-4,
            n_settle,
            n_total,
            window: n_total - n_settle,
            settle_window,
            flags,
            scheme: SCHEME_EXPLICIT,
            steady: SteadyTolerance::default(),
            averaging: Default::default(),
            window_code: crate::engine::gpu::abi::WINDOW_FLAT,
            start: Start::Rest,
            read_state: false,
        }
    }

    #[test]
    fn dispatches_end_where_averaging_begins_and_never_pass_the_last_step() {
        let with_stats = plan(FLAG_STATS | FLAG_CHECK, 1000, 1500, 0);
        let mut submitted = 0;
        let mut seen = Vec::new();
        while submitted < with_stats.n_total {
            let (count, settling) = next_submission(&with_stats, 300, submitted);
            assert!(count >= 1);
            // A dispatch is all settling or all averaging.
            assert_eq!(settling, submitted < 1000);
            assert!(!settling || submitted + count <= 1000);
            submitted += count;
            seen.push(count);
        }
        assert_eq!(submitted, 1500);
        assert_eq!(seen, [300, 300, 300, 100, 300, 200]);
        // With steady-state detection the end of settling is not known: the main pipeline.
        let detecting = plan(FLAG_STATS | FLAG_CHECK, 1000, 1500, 100);
        assert_eq!(next_submission(&detecting, 300, 900), (300, false));
        // Without statistics (run_steps) everything is settling, up to the last step.
        let steps = plan(0, 700, 700, 0);
        assert_eq!(next_submission(&steps, 300, 600), (100, true));
    }
}
