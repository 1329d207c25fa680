//! The probes: one compute entry point per physics function of the kernel
//! (`shaders/probe.wgsl`, appended to the kernel itself, so the functions probed are the ones a
//! study runs), dispatched on cases the caller chooses and read back as f64. They exist for the
//! per-function twin tests (`tests/it/gpu_probe.rs`), which compare each function with its Rust
//! twin on random inputs and an asymmetric machine: an end-to-end run on the default machine
//! (h = H = 0, l1 = l2, cos β1 = sin β1) cannot see a swapped cosine or a dropped lever arm.

use super::abi::{self, scheme_code, BatchCodes, WORKGROUP_SIZE};
use super::error::poisoned;
use super::shader::{generate, with_kernel, KernelForm};
use super::state::{self, kernel_state, state_len};
use super::variant::{Double, Single, Variant};
use super::{batch_shape, GpuEngine, GpuError, GpuInstance, Plan, Precision};
use crate::engine::stats::SteadyTolerance;
use crate::linear::warm_start::Start;
use crate::model::{Scheme, State};
use std::sync::Arc;
use wgpu::util::DeviceExt;

const PROBE_WGSL: &str = include_str!("../../../shaders/probe.wgsl");

/// Arguments after the state in one case's input row.
pub const PROBE_ARGS: usize = 12;

/// One physics function of the kernel, and its entry point `probe_<name>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Probe {
    /// `feed_normal_force(δ = arg 0, δ̇ = arg 1)` → F.
    FeedNormalForce,
    /// `feed_elastic_force(δ = arg 0)` → k_s δ^p.
    FeedElasticForce,
    /// `feed_friction_force(F = arg 0, slip = arg 1)` → T.
    FeedFrictionForce,
    /// `feed_forces(y, ẏ, α, α̇, ẋ = args 0–4)` at the state → reaction (3), η̈, ξ̈.
    FeedForces,
    /// `feed_implicit_step(trough = args 0–4, dt = arg 5, commit = arg 6 ≠ 0)` at the state →
    /// reaction (3), η, η̇, ξ̇ after the step, solves, passes, fallbacks.
    FeedImplicitStep,
    /// `body_suspension_forces()` at the state → (3).
    BodySuspensionForces,
    /// `body_foundation_force()` at the state → (2).
    BodyFoundationForce,
    /// `body_unbalance_forces(sin φ, cos φ, φ̇ = args 0–2)` → (2).
    BodyUnbalanceForces,
    /// `body_solve(sin φ, cos φ = args 0–1, Q = args 2–7, torque drive = arg 8 ≠ 0, drive
    /// value = arg 9)` → q̈ (6).
    BodySolve,
    /// `eliminator_forces()` at the state → (Q5, Q6).
    EliminatorForces,
    /// `motor_torque(ω_ss = arg 0, φ̇ = arg 1)` → M_el.
    MotorTorque,
    /// `prescribed_displacement(θ = arg 0)` → (x, y).
    PrescribedDisplacement,
    /// `conveyor_accelerations(ω_ss = arg 0, φ̈ = arg 1)` at the state → q̈ (6), η̈, ξ̈.
    ConveyorAccelerations,
    /// `conveyor_step(dt = arg 0)` with the run's scheme → the state after the step.
    ConveyorStep,
    /// `cell_estimate(m = arg 0, origin, Σ y, Σ y², Σ y·y_prev, Σ j·y, y_last = args 1–6)` →
    /// mean, stderr, first half, second half.
    CellEstimate,
    /// `student_t975(ν = arg 0)` → t.
    StudentT975,
    /// `taper_weight(s = arg 0)` → w.
    TaperWeight,
}

impl Probe {
    pub const ALL: [Probe; 17] = [
        Probe::FeedNormalForce,
        Probe::FeedElasticForce,
        Probe::FeedFrictionForce,
        Probe::FeedForces,
        Probe::FeedImplicitStep,
        Probe::BodySuspensionForces,
        Probe::BodyFoundationForce,
        Probe::BodyUnbalanceForces,
        Probe::BodySolve,
        Probe::EliminatorForces,
        Probe::MotorTorque,
        Probe::PrescribedDisplacement,
        Probe::ConveyorAccelerations,
        Probe::ConveyorStep,
        Probe::CellEstimate,
        Probe::StudentT975,
        Probe::TaperWeight,
    ];

    /// The WGSL entry point.
    pub fn entry(self) -> &'static str {
        match self {
            Probe::FeedNormalForce => "probe_feed_normal_force",
            Probe::FeedElasticForce => "probe_feed_elastic_force",
            Probe::FeedFrictionForce => "probe_feed_friction_force",
            Probe::FeedForces => "probe_feed_forces",
            Probe::FeedImplicitStep => "probe_feed_implicit_step",
            Probe::BodySuspensionForces => "probe_body_suspension_forces",
            Probe::BodyFoundationForce => "probe_body_foundation_force",
            Probe::BodyUnbalanceForces => "probe_body_unbalance_forces",
            Probe::BodySolve => "probe_body_solve",
            Probe::EliminatorForces => "probe_eliminator_forces",
            Probe::MotorTorque => "probe_motor_torque",
            Probe::PrescribedDisplacement => "probe_prescribed_displacement",
            Probe::ConveyorAccelerations => "probe_conveyor_accelerations",
            Probe::ConveyorStep => "probe_conveyor_step",
            Probe::CellEstimate => "probe_cell_estimate",
            Probe::StudentT975 => "probe_student_t975",
            Probe::TaperWeight => "probe_taper_weight",
        }
    }

    /// Whether the entry point reads the run uniform (binding 0; only the step reads the
    /// scheme there), so that its derived bind-group layout has it.
    fn uses_run(self) -> bool {
        self == Probe::ConveyorStep
    }
}

/// Reals in one case's input row: the state, then [`PROBE_ARGS`] arguments.
pub fn probe_in_len(layers_total: usize) -> usize {
    state_len(layers_total) + PROBE_ARGS
}

/// Reals in one case's output row; the last one is the instance's status.
pub fn probe_out_len(layers_total: usize) -> usize {
    state_len(layers_total) + 8
}

/// The kernel with the probe entry points, for one precision, feed shape and loop form.
pub fn probe_source(precision: Precision, columns: u32, layers: u32, unrolled: bool) -> String {
    let lt = (columns * layers) as usize;
    let consts = format!(
        "const PROBE_ARGS: u32 = {PROBE_ARGS}u;\nconst PROBE_IN: u32 = {}u;\nconst PROBE_OUT: u32 = {}u;\n",
        probe_in_len(lt),
        probe_out_len(lt)
    );
    generate(
        precision,
        columns,
        layers,
        KernelForm {
            unrolled,
            averaging: true,
            cells: true,
            codes: BatchCodes::VARIES,
        },
        &with_kernel(&format!("{}\n{PROBE_WGSL}", state::wgsl_row_accessors())),
        "probe_source",
        &consts,
    )
}

/// One case of a probe: the instance (its parameters become `GpuParams` exactly as in a run),
/// the state the function sees and its arguments (at most [`PROBE_ARGS`]).
#[derive(Debug, Clone)]
pub struct ProbeCase {
    pub instance: GpuInstance,
    pub state: State,
    pub args: Vec<f64>,
}

/// What one case returned: the result words (the function's results first, the rest zero) and
/// the instance's status word (`abi::STATUS_*`).
#[derive(Debug, Clone, PartialEq)]
pub struct ProbeResult {
    pub values: Vec<f64>,
    pub status: u32,
}

impl GpuEngine {
    /// Run `probe` on every case (one invocation each) in `precision`, with `scheme` in the run
    /// uniform, on the kernel form this engine compiles. Every case shares the feed shape.
    pub fn run_probe(
        &self,
        probe: Probe,
        precision: Precision,
        scheme: Scheme,
        cases: &[ProbeCase],
    ) -> Result<Vec<ProbeResult>, GpuError> {
        if cases.is_empty() {
            return Ok(Vec::new());
        }
        let scheme = match self.code_override.scheme {
            Some(code) => code,
            None => scheme_code(scheme).ok_or_else(|| {
                GpuError::Invalid(format!("scheme `{}` has no kernel code", scheme.name()))
            })?,
        };
        match precision {
            Precision::F32 => self.probe::<Single>(probe, scheme, cases),
            Precision::F64 => self.probe::<Double>(probe, scheme, cases),
        }
    }

    fn probe<V: Variant>(
        &self,
        probe: Probe,
        scheme: u32,
        cases: &[ProbeCase],
    ) -> Result<Vec<ProbeResult>, GpuError> {
        if V::PRECISION == Precision::F64 && !self.f64_supported {
            return Err(GpuError::NoF64(format!(
                "adapter {} lacks wgpu::Features::SHADER_F64",
                self.adapter_name()
            )));
        }
        let instances: Vec<GpuInstance> = cases.iter().map(|c| c.instance.clone()).collect();
        let (columns, layers) = batch_shape(&instances)?;
        let lt = (columns * layers) as usize;
        let n = cases.len();
        let (in_len, out_len) = (probe_in_len(lt), probe_out_len(lt));
        let mut input = vec![V::real(0.0); n * in_len];
        for (i, c) in cases.iter().enumerate() {
            let state = kernel_state(&c.state);
            if state.len() != state_len(lt) || c.args.len() > PROBE_ARGS {
                return Err(GpuError::Mismatch(format!(
                    "probe case {i}: a state of {} reals for {lt} layers, {} arguments (at most {PROBE_ARGS})",
                    state.len(),
                    c.args.len()
                )));
            }
            for (k, x) in state.iter().chain(&c.args).enumerate() {
                input[i * in_len + k] = V::real(*x);
            }
        }
        let params: Vec<V::Params> = instances
            .iter()
            .map(|i| {
                let mut p = V::params(i);
                V::override_codes(&mut p, &self.code_override);
                p
            })
            .collect();
        let plan = Plan {
            dt: 1.0,
            n_settle: 0,
            n_total: 0,
            window: 1,
            settle_window: 0,
            flags: 0,
            scheme,
            steady: SteadyTolerance::default(),
            averaging: Default::default(),
            window_code: abi::WINDOW_FLAT,
            start: Start::Rest,
            read_state: false,
        };
        let pipeline = self.probe_pipeline(V::PRECISION, columns, layers, probe)?;
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let init = |label: &str, contents: &[u8], usage: wgpu::BufferUsages| {
            self.device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(label),
                    contents,
                    usage,
                })
        };
        let storage = wgpu::BufferUsages::STORAGE;
        let params_buf = init(
            "vibromap probe params",
            bytemuck::cast_slice(&params),
            storage,
        );
        let in_buf = init("vibromap probe in", bytemuck::cast_slice(&input), storage);
        let out_buf = init(
            "vibromap probe out",
            bytemuck::cast_slice(&vec![V::real(0.0); n * out_len]),
            storage | wgpu::BufferUsages::COPY_SRC,
        );
        let run_buf = init(
            "vibromap probe run",
            bytemuck::bytes_of(&V::run(&plan, n as u32, 0, 0)),
            wgpu::BufferUsages::UNIFORM,
        );
        let mut entries = vec![
            wgpu::BindGroupEntry {
                binding: 1,
                resource: params_buf.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 5,
                resource: in_buf.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 6,
                resource: out_buf.as_entire_binding(),
            },
        ];
        if probe.uses_run() {
            entries.push(wgpu::BindGroupEntry {
                binding: 0,
                resource: run_buf.as_entire_binding(),
            });
        }
        let bind_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("vibromap probe"),
            layout: &pipeline.get_bind_group_layout(0),
            entries: &entries,
        });
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("vibromap probe"),
            });
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("vibromap probe"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&pipeline);
            pass.set_bind_group(0, &bind_group, &[]);
            pass.dispatch_workgroups((n as u32).div_ceil(WORKGROUP_SIZE), 1, 1);
        }
        let index = self.queue.submit([encoder.finish()]);
        self.wait(index)?;
        let raw: Vec<V::Real> = self.read_buffer(&out_buf)?;
        if let Some(e) = pollster::block_on(validation.pop()) {
            return Err(GpuError::Device(format!("probe {}: {e}", probe.entry())));
        }
        Ok(raw
            .chunks(out_len)
            .map(|row| {
                let row: Vec<f64> = row.iter().map(|&r| V::to_f64(r)).collect();
                ProbeResult {
                    status: row[out_len - 1] as u32,
                    values: row[..out_len - 1].to_vec(),
                }
            })
            .collect())
    }

    /// The pipeline of one probe entry point, compiled on first use (layout derived from the
    /// bindings it uses).
    fn probe_pipeline(
        &self,
        precision: Precision,
        columns: u32,
        layers: u32,
        probe: Probe,
    ) -> Result<Arc<wgpu::ComputePipeline>, GpuError> {
        let key = (precision, columns, layers, self.unrolled(), probe);
        if let Some(p) = self
            .probe_pipelines
            .lock()
            .map_err(|_| poisoned())?
            .get(&key)
        {
            return Ok(p.clone());
        }
        let src = probe_source(precision, columns, layers, self.unrolled());
        let pipeline = Arc::new(self.compile(
            &src,
            probe.entry(),
            None,
            &format!("the {} probe {}", precision.name(), probe.entry()),
        )?);
        self.probe_pipelines
            .lock()
            .map_err(|_| poisoned())?
            .insert(key, pipeline.clone());
        Ok(pipeline)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use wgpu::naga;

    #[test]
    fn the_probe_module_validates_with_every_entry_point_for_both_precisions_and_forms() {
        for precision in [Precision::F32, Precision::F64] {
            for unrolled in [false, true] {
                let src = probe_source(precision, 3, 2, unrolled);
                let module = naga::front::wgsl::parse_str(&src)
                    .unwrap_or_else(|e| panic!("{}", e.emit_to_string(&src)));
                naga::valid::Validator::new(
                    naga::valid::ValidationFlags::all(),
                    naga::valid::Capabilities::all(),
                )
                .validate(&module)
                .unwrap_or_else(|e| panic!("{precision:?}: {}", e.emit_to_string(&src)));
                let entries: Vec<&str> = module
                    .entry_points
                    .iter()
                    .map(|e| e.name.as_str())
                    .collect();
                for probe in Probe::ALL {
                    assert!(entries.contains(&probe.entry()), "{}", probe.entry());
                }
            }
        }
    }

    #[test]
    fn an_output_row_holds_every_probes_results_and_the_status() {
        for lt in [1, 6, 20] {
            let widest = [3 + 3 * lt + 3, 6 + 2 * lt, state_len(lt), 3 + 2 * lt];
            assert!(widest.iter().all(|&w| w < probe_out_len(lt)));
        }
    }
}
