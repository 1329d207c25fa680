//! The wgpu side of the engine that is not the kernel: choosing and opening an adapter (the
//! engine's defaults, [`DEFAULT_TARGET_DISPATCH`]), the device with its bind-group and pipeline
//! layouts, the adapter in words, the capture of validation errors and device loss into
//! one-line [`GpuError`]s, and the primitives every other part uses: compiling a pipeline,
//! waiting for a submission, reading a buffer back.

use super::error::{one_line, poisoned};
use super::{CodeOverride, GpuEngine, GpuError};
use bytemuck::Pod;
use std::collections::HashMap;
use std::sync::{mpsc, Arc, Mutex};
use std::time::Duration;

/// Default wall-time target of one dispatch; the step count per dispatch adapts to it.
pub const DEFAULT_TARGET_DISPATCH: Duration = Duration::from_millis(40);

/// Which adapter [`GpuEngine::open`] takes (the `--adapter` and `--allow-software` flags).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct AdapterChoice {
    /// A substring of the adapter's name (case-insensitive); None: the best adapter.
    pub name: Option<String>,
    /// Accept a software renderer (llvmpipe/lavapipe): CI, or a deliberate CPU emulation.
    pub allow_software: bool,
}

/// The adapter a [`GpuEngine`] runs on, in words: what results, manifests and `bench` record.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct AdapterInfo {
    /// e.g. "NVIDIA H100 80GB HBM3", "llvmpipe (LLVM 15.0.6, 256 bits)".
    pub name: String,
    /// Driver name and version, e.g. "NVIDIA 550.54.15", "llvmpipe Mesa 22.3.6".
    pub driver: String,
    /// "discrete GPU", "integrated GPU", "virtual GPU", "software (CPU)" or "other device".
    pub device_type: String,
    /// "vulkan" (the only backend built in).
    pub backend: String,
    /// True for a software renderer.
    pub software: bool,
}

impl AdapterInfo {
    fn of(info: &wgpu::AdapterInfo) -> AdapterInfo {
        let driver = [info.driver.trim(), info.driver_info.trim()]
            .into_iter()
            .filter(|s| !s.is_empty())
            .collect::<Vec<_>>()
            .join(" ");
        AdapterInfo {
            name: info.name.clone(),
            driver: if driver.is_empty() {
                "unknown driver".into()
            } else {
                one_line(&driver)
            },
            device_type: device_type_words(info.device_type).into(),
            backend: info.backend.to_string(),
            software: info.device_type == wgpu::DeviceType::Cpu,
        }
    }
}

impl std::fmt::Display for AdapterInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} ({}, {}, {})",
            self.name, self.driver, self.backend, self.device_type
        )
    }
}

fn device_type_words(t: wgpu::DeviceType) -> &'static str {
    match t {
        wgpu::DeviceType::DiscreteGpu => "discrete GPU",
        wgpu::DeviceType::IntegratedGpu => "integrated GPU",
        wgpu::DeviceType::VirtualGpu => "virtual GPU",
        wgpu::DeviceType::Cpu => "software (CPU)",
        wgpu::DeviceType::Other => "other device",
    }
}

fn device_type_rank(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

fn desc_backends() -> wgpu::Backends {
    wgpu::Backends::all().with_env()
}

impl GpuEngine {
    /// Open the best adapter (high-performance preference; a software one such as llvmpipe if
    /// nothing else exists) and a device with SHADER_F64 when the adapter has it. Library and
    /// test entry point: any adapter is accepted. Commands that must not run on a software
    /// renderer by accident open through [`GpuEngine::open`].
    pub fn new() -> Result<GpuEngine, GpuError> {
        GpuEngine::open(&AdapterChoice {
            name: None,
            allow_software: true,
        })
    }

    /// Open the adapter `choice` asks for: the first whose name contains `choice.name`
    /// (case-insensitive; hardware adapters before software ones), else the best one. A
    /// software adapter (llvmpipe/lavapipe, SwiftShader) is refused unless
    /// `choice.allow_software`, with an error naming `--allow-software` and the adapters seen.
    pub fn open(choice: &AdapterChoice) -> Result<GpuEngine, GpuError> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = wgpu::Backends::all().with_env();
        desc.flags = wgpu::InstanceFlags::empty().with_env();
        let instance = wgpu::Instance::new(desc);
        let mut adapters = pollster::block_on(instance.enumerate_adapters(desc_backends()));
        // Hardware first (discrete, integrated, virtual, other), software last.
        adapters.sort_by_key(|a| device_type_rank(a.get_info().device_type));
        let seen = || {
            let names: Vec<String> = adapters
                .iter()
                .map(|a| AdapterInfo::of(&a.get_info()).to_string())
                .collect();
            if names.is_empty() {
                "none".to_string()
            } else {
                names.join("; ")
            }
        };
        let adapter = match choice.name.as_deref().filter(|n| !n.trim().is_empty()) {
            Some(want) => {
                let w = want.to_lowercase();
                let found = adapters
                    .iter()
                    .position(|a| a.get_info().name.to_lowercase().contains(&w));
                match found {
                    Some(i) => adapters.swap_remove(i),
                    None => {
                        return Err(GpuError::NoAdapter(format!(
                            "no adapter name contains `{want}` (--adapter); adapters found: {}",
                            seen()
                        )))
                    }
                }
            }
            None if adapters.is_empty() => {
                pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
                    power_preference: wgpu::PowerPreference::HighPerformance,
                    force_fallback_adapter: false,
                    compatible_surface: None,
                    apply_limit_buckets: false,
                }))
                .map_err(|e| {
                    GpuError::NoAdapter(one_line(&format!("{e} (is a Vulkan driver installed?)")))
                })?
            }
            None => adapters.remove(0),
        };
        if adapter.get_info().device_type == wgpu::DeviceType::Cpu && !choice.allow_software {
            return Err(GpuError::NoAdapter(format!(
                "the only usable adapter is the software renderer {} (no GPU driver found?); pass --allow-software to run on it anyway",
                AdapterInfo::of(&adapter.get_info())
            )));
        }
        let info = adapter.get_info();
        let unrolled = super::shader::unrolled_by_default(info.device_type);
        let f64_supported = adapter.features().contains(wgpu::Features::SHADER_F64);
        let required_features = if f64_supported {
            wgpu::Features::SHADER_F64
        } else {
            wgpu::Features::empty()
        };
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("vibromap"),
            required_features,
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| {
            GpuError::Device(one_line(&format!(
                "cannot open a device on {}: {e}",
                info.name
            )))
        })?;

        let uncaptured = Arc::new(Mutex::new(Vec::new()));
        let sink = uncaptured.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut v) = sink.lock() {
                v.push(one_line(&e.to_string()));
            }
        }));
        let lost = Arc::new(Mutex::new(None));
        let lost_sink = lost.clone();
        device.set_device_lost_callback(move |reason, msg| {
            if reason != wgpu::DeviceLostReason::Destroyed {
                if let Ok(mut l) = lost_sink.lock() {
                    *l = Some(one_line(&format!("device lost ({reason:?}): {msg}")));
                }
            }
        });

        let storage = |binding: u32, read_only: bool| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let bind_group_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("vibromap conveyor"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                },
                storage(1, true),
                storage(2, false),
                storage(3, false),
                storage(4, false),
                // The live lists: read this dispatch's, append to the next one's.
                storage(5, true),
                storage(6, false),
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("vibromap conveyor"),
            bind_group_layouts: &[Some(&bind_group_layout)],
            immediate_size: 0,
        });
        Ok(GpuEngine {
            device,
            queue,
            info,
            limits,
            f64_supported,
            bind_group_layout,
            pipeline_layout,
            pipelines: Mutex::new(HashMap::new()),
            probe_pipelines: Mutex::new(HashMap::new()),
            uncaptured,
            lost,
            max_steps_per_dispatch: None,
            target_dispatch: DEFAULT_TARGET_DISPATCH,
            chunk_limit: usize::MAX,
            grid_limit: u32::MAX,
            software_cap: true,
            unrolled,
            batch_constants: true,
            reads: Mutex::new((0, 0)),
            slots: Mutex::new((0, 0)),
            code_override: CodeOverride::default(),
        })
    }

    /// Adapter name, backend and device type in words, e.g. "llvmpipe (LLVM 15.0.6, 256 bits),
    /// vulkan, software (CPU)" or "NVIDIA H100 80GB HBM3, vulkan, discrete GPU" (no debug names).
    pub fn adapter_name(&self) -> String {
        format!(
            "{}, {}, {}",
            self.info.name,
            self.info.backend,
            device_type_words(self.info.device_type)
        )
    }

    /// The adapter that runs the kernels, in words (name, driver, device type, backend).
    pub fn adapter_info(&self) -> AdapterInfo {
        AdapterInfo::of(&self.info)
    }

    /// Whether the device has SHADER_F64 (the f64 kernel can run).
    pub fn supports_f64(&self) -> bool {
        self.f64_supported
    }

    /// True for a software rasteriser (llvmpipe/lavapipe, SwiftShader): DeviceType::Cpu.
    pub fn is_software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// Errors reported outside an error scope, and device loss.
    pub(super) fn check_device(&self) -> Result<(), GpuError> {
        if let Some(l) = self.lost.lock().map_err(|_| poisoned())?.clone() {
            return Err(GpuError::Device(l));
        }
        let mut errs = self.uncaptured.lock().map_err(|_| poisoned())?;
        if !errs.is_empty() {
            let msg = errs.join("; ");
            errs.clear();
            return Err(GpuError::Device(msg));
        }
        Ok(())
    }

    pub(super) fn wait(&self, index: wgpu::SubmissionIndex) -> Result<(), GpuError> {
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(index),
                timeout: None,
            })
            .map_err(|e| GpuError::Device(one_line(&format!("waiting for the GPU failed: {e}"))))?;
        self.check_device()
    }

    /// Compile `entry` of `src` into a compute pipeline; `layout` None derives the layout from
    /// the bindings the entry point uses (the probes').
    pub(super) fn compile(
        &self,
        src: &str,
        entry: &str,
        layout: Option<&wgpu::PipelineLayout>,
        what: &str,
    ) -> Result<wgpu::ComputePipeline, GpuError> {
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        // Bounds checks stay; wgpu's loop bounding (an extra counter and exit in every loop) is
        // left out: every loop of the kernel has a constant or uniform trip bound.
        let mut checks = wgpu::ShaderRuntimeChecks::checked();
        checks.force_loop_bounding = false;
        // SAFETY: the kernel has no unbounded loop (each `for` runs to a constant, a uniform
        // count or COLUMN_MAX_PASSES / FALLBACK_SWEEPS), which is what the unchecked loop
        // option requires; bounds checks are kept.
        let module = unsafe {
            self.device.create_shader_module_trusted(
                wgpu::ShaderModuleDescriptor {
                    label: Some("vibromap kernel"),
                    source: wgpu::ShaderSource::Wgsl(src.into()),
                },
                checks,
            )
        };
        let pipeline = self
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some("vibromap conveyor"),
                layout,
                module: &module,
                entry_point: Some(entry),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                cache: None,
            });
        if let Some(e) = pollster::block_on(validation.pop()) {
            return Err(GpuError::Device(one_line(&format!(
                "building {what} failed: {e}"
            ))));
        }
        self.check_device()?;
        Ok(pipeline)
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
