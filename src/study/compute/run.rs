//! Running a study: choosing the backend (GPU, or all CPU cores), splitting the grid into chunks,
//! reporting progress and handing finished chunks to the caller as they complete, and what
//! happens when the GPU fails part-way (stop, or continue on the CPU under `backend = "auto"`).

use crate::engine::cpu::CpuJob;
use crate::engine::gpu::{GpuEngine, GpuInstance, Precision};
use crate::engine::Stats;
use crate::study::compute::chunking::{Planner, Sizing};
use crate::study::definition::shard::grid_index;
use crate::study::definition::shard::ShardSpec;
use crate::study::Refusal;
use crate::study::{Backend, Instance, Study};
use serde::{Deserialize, Serialize};

/// The engine a study actually runs on: the CPU in its precision (f64, the reference, or its
/// f32 lanes), or a GPU.
pub enum Engine {
    Cpu(Precision),
    Gpu(Box<GpuEngine>),
}

/// What the manifest records about the engine.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct EngineInfo {
    pub backend: String,
    pub adapter: String,
    pub precision: Precision,
    /// Why the requested backend was not used, if it was not.
    pub fallback_reason: Option<String>,
}

impl Engine {
    pub fn info(&self, precision: Precision, fallback_reason: Option<String>) -> EngineInfo {
        match self {
            Engine::Cpu(cpu_precision) => EngineInfo {
                backend: "cpu".into(),
                adapter: format!("{} CPU threads (rayon)", rayon::current_num_threads()),
                precision: *cpu_precision,
                fallback_reason,
            },
            Engine::Gpu(g) => EngineInfo {
                backend: "gpu".into(),
                adapter: g.adapter_name(),
                precision,
                fallback_reason,
            },
        }
    }
}

/// Pick the engine for `study`'s backend. `auto` takes a hardware GPU when one works (and has
/// f64 when the study's GPU precision is f64) and otherwise falls back to the CPU (in the study's
/// CPU precision) with one warning line on stderr; `gpu` fails with the reason instead.
pub fn choose_engine(study: &Study) -> Result<(Engine, Option<String>), Refusal> {
    let (precision, cpu_precision) = (study.precision, study.cpu_precision);
    match study.backend {
        Backend::Cpu => Ok((Engine::Cpu(cpu_precision), None)),
        Backend::Gpu => {
            let g = GpuEngine::new().map_err(|e| format!("backend = \"gpu\" was requested but no GPU can be used: {e}; use backend = \"cpu\" or \"auto\""))?;
            if precision == Precision::F64 && !g.supports_f64() {
                return Err(Refusal(format!(
                    "precision = \"f64\" was requested but the adapter {} has no SHADER_F64; use precision = \"f32\" or backend = \"cpu\"",
                    g.adapter_name()
                )));
            }
            Ok((Engine::Gpu(Box::new(g)), None))
        }
        Backend::Auto => {
            let reason = match GpuEngine::new() {
                // The failure hook needs a GPU to fail; CI has only the software one.
                Ok(g) if g.is_software() && gpu_failure_hook().is_none() => format!(
                    "the only adapter is the software renderer {}",
                    g.adapter_name()
                ),
                Ok(g) if precision == Precision::F64 && !g.supports_f64() => format!(
                    "{} has no SHADER_F64 for precision = \"f64\"",
                    g.adapter_name()
                ),
                Ok(g) => return Ok((Engine::Gpu(Box::new(g)), None)),
                Err(e) => e.to_string(),
            };
            eprintln!(
                "warning: not using a GPU ({reason}); running on the CPU in {}",
                cpu_precision.name()
            );
            Ok((Engine::Cpu(cpu_precision), Some(reason)))
        }
    }
}

/// The bounds on a chunk sized by work for `engine` (`study::compute::chunking`).
pub fn chunk_sizing(engine: &Engine) -> Sizing {
    match engine {
        Engine::Cpu(_) => Sizing::cpu(rayon::current_num_threads()),
        Engine::Gpu(_) => Sizing::gpu(),
    }
}

/// Instances the engine runs at once: the first chunk of a study, the dry run's sample.
pub fn chunk_size(engine: &Engine) -> usize {
    chunk_sizing(engine).first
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
    for chunk in instances.chunks(chunk_size(engine)) {
        let stats = run_chunk(study, engine, precision, chunk, progress)?;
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
) -> anyhow::Result<Vec<Stats>> {
    match engine {
        Engine::Cpu(cpu_precision) => {
            // Lane groups of the CPU engine (`engine::cpu::run_batch`): bit-identical to
            // `Study::run_on_cpu` per instance, in input order; or its f32 lanes.
            let jobs: Vec<CpuJob> = chunk.iter().map(|inst| study.cpu_job(inst)).collect();
            Ok(match cpu_precision {
                Precision::F64 => crate::engine::cpu::run_batch(&jobs, Some(progress)),
                Precision::F32 => crate::engine::cpu::run_batch_f32(&jobs, Some(progress)),
            })
        }
        Engine::Gpu(g) => {
            let gi: Vec<GpuInstance> = chunk.iter().map(|inst| study.gpu_instance(inst)).collect();
            let mut reported = 0u64;
            let n = chunk.len() as u64;
            let mut cb = |done: u64, _total: u64| {
                progress((done - reported) * n);
                reported = done;
            };
            let out = g
                .run_protocol(&gi, &study.timing, precision, &mut cb)
                .map_err(|e| anyhow::anyhow!("GPU run failed: {e}"))?;
            Ok(out)
        }
    }
}

/// Test hook: `VIBROMAP_FAIL_GPU_AFTER_CHUNKS=N` makes every GPU chunk after the first `N` fail
/// as a lost device would, so the stop-and-resume and CPU-fallback paths can be tested on any
/// adapter. While it is set, `backend = "auto"` also accepts a software adapter (CI has only
/// lavapipe). Read here and nowhere else.
pub fn gpu_failure_hook() -> Option<usize> {
    static HOOK: std::sync::OnceLock<Option<usize>> = std::sync::OnceLock::new();
    *HOOK.get_or_init(|| {
        std::env::var("VIBROMAP_FAIL_GPU_AFTER_CHUNKS")
            .ok()
            .and_then(|v| v.trim().parse().ok())
    })
}

/// What [`spawn_worker`] computes: the chunks a [`Planner`] cuts from the journal's gaps, of
/// this directory's positions (`shard` maps them to grid indices).
pub struct WorkPlan {
    pub planner: Planner,
    pub shard: Option<ShardSpec>,
}

/// What the worker thread reports, in order.
pub enum WorkerEvent {
    /// A chunk finished: number, first position, instances and their statistics; `wall_s` is
    /// its compute time.
    Done {
        chunk: usize,
        first: usize,
        instances: Vec<Instance>,
        stats: Vec<Stats>,
        wall_s: f64,
    },
    /// The GPU failed and `backend = "auto"` allows the CPU: this chunk and all later ones run on
    /// `engine` from now on.
    FellBack {
        chunk: usize,
        reason: String,
        engine: EngineInfo,
    },
    /// The GPU failed and the study must stop; no later chunk will come.
    GpuFailed { chunk: usize, error: String },
}

/// Compute the planned chunks one after another on a background thread, so the caller's thread
/// stays free to write results and to react to signals (a signal must not wait for a chunk that
/// takes minutes). Each chunk's instances are enumerated from the grid when it starts, and its
/// size is planned from the compute time of the one before (nothing of the study's size is
/// built). Events arrive on the returned channel; it closes when the work is done. No new chunk
/// starts once `stop` is non-zero, and the channel holds at most two finished chunks, so after a
/// stop the caller has a bounded number of chunks left to save.
pub fn spawn_worker(
    study: Study,
    engine: Engine,
    precision: Precision,
    cpu_fallback: bool,
    plan: WorkPlan,
    progress: std::sync::Arc<dyn Fn(u64) + Send + Sync>,
    stop: std::sync::Arc<std::sync::atomic::AtomicUsize>,
) -> std::sync::mpsc::Receiver<WorkerEvent> {
    let (tx, rx) = std::sync::mpsc::sync_channel(2);
    std::thread::spawn(move || {
        let mut engine = engine;
        let mut gpu_chunks_done = 0usize;
        let WorkPlan { mut planner, shard } = plan;
        let mut last: Option<(usize, f64)> = None;
        while let Some((chunk, range)) = planner.next(last) {
            if stop.load(std::sync::atomic::Ordering::SeqCst) != 0 {
                return;
            }
            let first = range.start;
            let instances: Vec<Instance> = range
                .map(|p| study.instance(grid_index(shard, p)))
                .collect();
            let started = std::time::Instant::now();
            let result = match (&engine, gpu_failure_hook()) {
                (Engine::Gpu(_), Some(n)) if gpu_chunks_done >= n => {
                    Err(anyhow::anyhow!("GPU run failed: GPU device error: device lost (injected by VIBROMAP_FAIL_GPU_AFTER_CHUNKS={n})"))
                }
                _ => run_chunk(&study, &engine, precision, &instances, &*progress),
            };
            let stats = match result {
                Ok(s) => s,
                Err(e) if cpu_fallback && matches!(engine, Engine::Gpu(_)) => {
                    let reason = format!("{e:#}");
                    engine = Engine::Cpu(study.cpu_precision);
                    let info = engine.info(precision, Some(reason.clone()));
                    if tx
                        .send(WorkerEvent::FellBack {
                            chunk,
                            reason,
                            engine: info,
                        })
                        .is_err()
                    {
                        return;
                    }
                    match run_chunk(&study, &engine, precision, &instances, &*progress) {
                        Ok(s) => s,
                        Err(e) => {
                            drop(engine);
                            let _ = tx.send(WorkerEvent::GpuFailed {
                                chunk,
                                error: format!("{e:#}"),
                            });
                            return;
                        }
                    }
                }
                Err(e) => {
                    // The caller exits as soon as it hears of the failure: the device must be
                    // released first, or its teardown races the process's exit (a SIGSEGV in
                    // the Vulkan driver, seen on lavapipe under load).
                    drop(engine);
                    let _ = tx.send(WorkerEvent::GpuFailed {
                        chunk,
                        error: format!("{e:#}"),
                    });
                    return;
                }
            };
            if matches!(engine, Engine::Gpu(_)) {
                gpu_chunks_done += 1;
            }
            let wall_s = started.elapsed().as_secs_f64();
            last = Some((instances.len(), wall_s));
            if tx
                .send(WorkerEvent::Done {
                    chunk,
                    first,
                    instances,
                    stats,
                    wall_s,
                })
                .is_err()
            {
                return;
            }
        }
    });
    rx
}

/// A row's status name (kept for callers of the string; the type is [`crate::engine::Status`]).
pub fn status(s: &Stats) -> &'static str {
    crate::engine::Status::of(s).name()
}
