//! `--dry-run`: the size of a study (or shard) and its wall time measured on the engine that would
//! run it — a short integration of a sample of its own instances, statistics included, timed
//! twice so that start-up costs do not dominate — so that an overnight run can be sized before it
//! starts. Touches no output directory.

use super::run::{choose_engine, chunk_size, run_instances, EngineInfo};
use super::shard::ShardSpec;
use super::{Instance, Study};

/// What a dry run measured.
pub struct Estimate {
    pub instances: usize,
    pub steps: u64,
    pub instance_steps: f64,
    pub info: EngineInfo,
    /// Instance-steps per second, measured.
    pub rate: f64,
    /// Instances and steps of the measured run.
    pub sample: usize,
    pub probe_steps: u64,
    /// Estimated wall time of the whole study (or shard), s.
    pub seconds: f64,
}

/// Measure `count` instances of `study` (those `shard` owns). The error of an engine that cannot
/// be used is the user's to fix (a `String`, as `choose_engine` words it); a failed integration
/// is an `anyhow` error.
pub fn estimate(
    study: &Study,
    shard: Option<ShardSpec>,
    count: usize,
    on_sized: &mut dyn FnMut(&Estimate),
) -> Result<Estimate, EstimateError> {
    let (engine, fallback) =
        choose_engine(study.backend, study.precision).map_err(EstimateError::Engine)?;
    let info = engine.info(study.precision, fallback);
    let steps = study.timing.total_steps();
    let mut e = Estimate {
        instances: count,
        steps,
        instance_steps: steps as f64 * count as f64,
        info,
        rate: 0.0,
        sample: 0,
        probe_steps: 0,
        seconds: 0.0,
    };
    on_sized(&e);
    // A short run of as many instances as the engine runs at once, from the study's own grid.
    // The grid is enumerated lazily: only the sample is built.
    let sample_len = chunk_size(&engine).min(count);
    let sample: Vec<Instance> = study
        .instances_iter()
        .filter(|i| shard.is_none_or(|s| s.owns(i.index)))
        .take(sample_len)
        .collect();
    // Time a short probe, then a run sized to about three seconds (capped at the real length).
    let measure = |probe_steps: u64| -> anyhow::Result<f64> {
        let mut probe = study.clone();
        probe.timing.t_settle = 0.0;
        probe.timing.t_average = probe_steps as f64 * study.timing.dt;
        let started = std::time::Instant::now();
        run_instances(
            &probe,
            &engine,
            study.precision,
            &sample,
            &|_| {},
            &mut |_, _| Ok(()),
        )?;
        Ok(started.elapsed().as_secs_f64().max(1e-9))
    };
    let first = 4_000u64.min(steps.max(64));
    let t_first = measure(first).map_err(EstimateError::Run)?;
    let probe_steps =
        ((3.0 / t_first) * first as f64).clamp(first as f64, steps.max(first) as f64) as u64;
    let t = if probe_steps > first {
        measure(probe_steps).map_err(EstimateError::Run)?
    } else {
        t_first
    };
    e.rate = (probe_steps * sample_len as u64) as f64 / t;
    e.sample = sample_len;
    e.probe_steps = probe_steps;
    e.seconds = e.instance_steps / e.rate;
    Ok(e)
}

#[derive(Debug, thiserror::Error)]
pub enum EstimateError {
    /// The engine cannot be used (the user's to fix).
    #[error("{0}")]
    Engine(String),
    #[error("{0:#}")]
    Run(anyhow::Error),
}
