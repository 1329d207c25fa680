//! Running a study: choosing the backend (GPU, or all CPU cores), splitting the grid into chunks,
//! reporting progress and handing finished chunks to the caller as they complete.

use super::{Backend, Instance, Study};
use crate::engine::cpu::{run_instance, RunSpec};
use crate::engine::gpu::{GpuEngine, GpuInstance, Precision};
use crate::engine::Stats;
use rayon::prelude::*;
use serde::Serialize;

/// The engine a study actually runs on.
pub enum Engine {
    Cpu,
    Gpu(Box<GpuEngine>),
}

/// What the manifest records about the engine.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct EngineInfo {
    pub backend: &'static str,
    pub adapter: String,
    pub precision: Precision,
    /// Why the requested backend was not used, if it was not.
    pub fallback_reason: Option<String>,
}

impl Engine {
    pub fn info(&self, precision: Precision, fallback_reason: Option<String>) -> EngineInfo {
        match self {
            Engine::Cpu => EngineInfo {
                backend: "cpu",
                adapter: format!("{} CPU threads (rayon)", rayon::current_num_threads()),
                precision: Precision::F64,
                fallback_reason,
            },
            Engine::Gpu(g) => EngineInfo { backend: "gpu", adapter: g.adapter_name(), precision, fallback_reason },
        }
    }
}

/// Pick the engine for `requested`. `auto` takes a hardware GPU when one works (and has f64 when
/// f64 is asked for) and otherwise falls back to the CPU with one warning line on stderr; `gpu`
/// fails with the reason instead.
pub fn choose_engine(requested: Backend, precision: Precision) -> Result<(Engine, Option<String>), String> {
    match requested {
        Backend::Cpu => Ok((Engine::Cpu, None)),
        Backend::Gpu => {
            let g = GpuEngine::new().map_err(|e| format!("backend = \"gpu\" was requested but no GPU can be used: {e}; use backend = \"cpu\" or \"auto\""))?;
            if precision == Precision::F64 && !g.supports_f64() {
                return Err(format!(
                    "precision = \"f64\" was requested but the adapter {} has no SHADER_F64; use precision = \"f32\" or backend = \"cpu\"",
                    g.adapter_name()
                ));
            }
            Ok((Engine::Gpu(Box::new(g)), None))
        }
        Backend::Auto => {
            let reason = match GpuEngine::new() {
                Ok(g) if g.is_software() => format!("the only adapter is the software renderer {}", g.adapter_name()),
                Ok(g) if precision == Precision::F64 && !g.supports_f64() => format!("{} has no SHADER_F64 for precision = \"f64\"", g.adapter_name()),
                Ok(g) => return Ok((Engine::Gpu(Box::new(g)), None)),
                Err(e) => e.to_string(),
            };
            eprintln!("warning: not using a GPU ({reason}); running on the CPU in f64");
            Ok((Engine::Cpu, Some(reason)))
        }
    }
}

/// Instances per chunk: the unit of progress reports and of partial results on disk.
pub fn chunk_size(engine: &Engine) -> usize {
    match engine {
        Engine::Cpu => 8 * rayon::current_num_threads().max(1),
        Engine::Gpu(_) => 16_384,
    }
}

/// Run `instances` of `study` chunk by chunk; `progress(steps_done)` is called as work completes
/// and `on_chunk` receives every finished chunk in order.
pub fn run_instances(
    study: &Study,
    engine: &Engine,
    precision: Precision,
    instances: &[Instance],
    progress: &(dyn Fn(u64) + Sync),
    on_chunk: &mut dyn FnMut(&[Instance], &[Stats]) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let steps = study.timing.total_steps();
    for chunk in instances.chunks(chunk_size(engine)) {
        let stats = run_chunk(study, engine, precision, chunk, progress, steps)?;
        on_chunk(chunk, &stats)?;
    }
    Ok(())
}

fn run_chunk(
    study: &Study,
    engine: &Engine,
    precision: Precision,
    chunk: &[Instance],
    progress: &(dyn Fn(u64) + Sync),
    steps: u64,
) -> anyhow::Result<Vec<Stats>> {
    match engine {
        Engine::Cpu => Ok(chunk
            .par_iter()
            .map(|inst| {
                let spec = RunSpec::new(inst.omega_ss, study.timing);
                let s = run_instance(&study.params_for(inst), &spec, inst.phi0, None);
                progress(steps);
                s
            })
            .collect()),
        Engine::Gpu(g) => {
            let gi: Vec<GpuInstance> = chunk
                .iter()
                .map(|inst| GpuInstance { params: study.params_for(inst), omega_ss: inst.omega_ss, phi0: inst.phi0 })
                .collect();
            let mut reported = 0u64;
            let n = chunk.len() as u64;
            let mut cb = |done: u64, _total: u64| {
                progress((done - reported) * n);
                reported = done;
            };
            let out = g.run_protocol(&gi, &study.timing, precision, &mut cb).map_err(|e| anyhow::anyhow!("GPU run failed: {e}"))?;
            Ok(out)
        }
    }
}

/// A row's status.
pub fn status(s: &Stats) -> &'static str {
    if s.diverged {
        "diverged"
    } else if !s.settled {
        "unsettled"
    } else {
        "ok"
    }
}
