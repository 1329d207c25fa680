//! `--dry-run`: the size of a study (or shard) and its wall time measured on the engine that would
//! run it — a short integration of a sample of its own instances, statistics included, timed
//! twice so that start-up costs do not dominate — so that an overnight run can be sized before it
//! starts. Touches no output directory.

use crate::study::compute::run::{choose_engine, chunk_size, run_instances, EngineInfo};
use crate::study::definition::shard::ShardSpec;
use crate::study::error::EstimateError;
use crate::study::{Instance, Study};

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
    /// Estimated compute time of the whole study (or shard), s.
    pub seconds: f64,
    /// Estimated time outside the engine (chunk commits, results.csv, points.csv, the other
    /// outputs), s, from the same sample's rows written and assembled in a temporary directory.
    pub bookkeeping_s: f64,
    /// Chunks the run would commit (sized by work at the measured rate).
    pub chunks: usize,
    /// Bytes the output directory would hold (chunks, results.csv, points.csv, the rest).
    pub output_bytes: f64,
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
    let (engine, fallback) = choose_engine(study).map_err(|r| EstimateError::Engine(r.0))?;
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
        bookkeeping_s: 0.0,
        chunks: 0,
        output_bytes: 0.0,
    };
    on_sized(&e);
    // A short run of as many instances as the engine runs at once, from the study's own grid.
    // The grid is enumerated lazily: only the sample is built.
    let take = |n: usize| -> Vec<Instance> {
        study
            .instances_iter()
            .filter(|i| shard.is_none_or(|s| s.owns(i.index)))
            .take(n)
            .collect()
    };
    let mut sample = take(chunk_size(&engine).min(count));
    // Time a short probe, then a run sized to about three seconds (capped at the real length).
    let measure = |probe_steps: u64, sample: &[Instance]| -> anyhow::Result<f64> {
        let mut probe = study.clone();
        probe.timing.t_settle = 0.0;
        probe.timing.t_average = probe_steps as f64 * study.timing.dt;
        let started = std::time::Instant::now();
        run_instances(
            &probe,
            &engine,
            study.precision,
            sample,
            &|_| {},
            &mut |_, _| Ok(()),
        )?;
        Ok(started.elapsed().as_secs_f64().max(1e-9))
    };
    let first = 4_000u64.min(steps.max(64));
    let t_first = measure(first, &sample).map_err(EstimateError::Run)?;
    let probe_steps =
        ((3.0 / t_first) * first as f64).clamp(first as f64, steps.max(first) as f64) as u64;
    let mut t = if probe_steps > first {
        measure(probe_steps, &sample).map_err(EstimateError::Run)?
    } else {
        t_first
    };
    // A protocol of few steps runs the whole sample in milliseconds, where the start of each
    // instance (its warm start) and of the threads weigh: more instances, to about a second.
    if probe_steps >= steps && t < 1.0 && sample.len() < count {
        let n = ((sample.len() as f64 / t.max(1e-3)) as usize)
            .clamp(sample.len(), 1 << 16)
            .min(count);
        sample = take(n);
        t = measure(probe_steps, &sample).map_err(EstimateError::Run)?;
    }
    let sample_len = sample.len();
    e.rate = (probe_steps * sample_len as u64) as f64 / t;
    e.sample = sample_len;
    e.probe_steps = probe_steps;
    e.seconds = e.instance_steps / e.rate;
    let per_instance_s = e.seconds / count.max(1) as f64;
    e.chunks = planned_chunks(&engine, count, per_instance_s);
    let (per_row_s, per_commit_s, bytes_per_row) =
        bookkeeping_sample(study, shard, &sample).map_err(EstimateError::Run)?;
    e.bookkeeping_s = per_row_s * count as f64 + per_commit_s * e.chunks as f64;
    // Rows twice (the chunks and results.csv), points.csv about once per replica group, and a
    // bounded rest (figures, report, manifest).
    let points = count as f64 / study.replicas.max(1) as f64;
    e.output_bytes = bytes_per_row * (2.0 * count as f64 + points) + 20e6;
    Ok(e)
}

/// How many chunks a run of `count` instances at `per_instance_s` commits.
fn planned_chunks(
    engine: &crate::study::compute::run::Engine,
    count: usize,
    per_instance_s: f64,
) -> usize {
    let mut planner = crate::study::compute::chunking::Planner::new(
        None,
        crate::study::compute::run::chunk_sizing(engine),
        count,
        vec![0..count],
        0,
    );
    let mut last = None;
    let mut n = 0;
    while let Some((_, r)) = planner.next(last) {
        last = Some((r.len(), r.len() as f64 * per_instance_s));
        n += 1;
    }
    n
}

/// The bookkeeping of the sample's rows, measured in a temporary directory: seconds per row
/// (the chunk file, reading it back, results.csv and points.csv), seconds per commit (a chunk's
/// atomic write and log line, less its rows), bytes per row of results.csv.
fn bookkeeping_sample(
    study: &Study,
    shard: Option<ShardSpec>,
    sample: &[Instance],
) -> anyhow::Result<(f64, f64, f64)> {
    use crate::study::record::journal::{Journal, Session};
    let tmp = tempdir_for_estimate()?;
    let dir = tmp.as_path();
    std::fs::create_dir_all(dir.join(crate::study::record::chunks::CHUNK_DIR))?;
    // Rows of the sample's instances (statistics of a diverged run: the same columns, and
    // numbers that print no shorter than real ones would).
    let mut stats = crate::engine::Stats::diverged();
    stats.diverged = false;
    for (k, v) in [
        &mut stats.velocity_mean,
        &mut stats.velocity_stderr,
        &mut stats.velocity_first_half,
        &mut stats.velocity_second_half,
        &mut stats.phidot_mean,
        &mut stats.amp_x,
        &mut stats.amp_y,
        &mut stats.vibration_angle_deg,
        &mut stats.elim1_amp,
        &mut stats.elim2_amp,
        &mut stats.throw_coefficient,
        &mut stats.foundation_force_peak,
        &mut stats.settle_time,
    ]
    .into_iter()
    .enumerate()
    {
        *v = 0.123_456_789_012_345_6 * (k + 1) as f64;
    }
    let target = 4096usize;
    let rows: Vec<crate::output::results::ResultRow> = (0..target)
        .map(|k| study.result_row(&sample[k % sample.len().max(1)], &stats))
        .collect();
    let len = study.len();
    let mut j = Journal::new(study, shard, shard.map_or(len, |s| s.count(len)), None);
    j.push_session(Session {
        started_unix_s: 0,
        engine: crate::study::compute::run::Engine::Cpu(crate::engine::gpu::Precision::F64)
            .info(crate::engine::gpu::Precision::F64, None),
    });
    j.save(dir)?;
    // Commits: one tiny chunk each, so that their cost is the fsyncs, not the rows.
    let started = std::time::Instant::now();
    let commits = 8;
    for c in 0..commits {
        j.record_chunk(dir, c, c, &rows[..1], 0, 0.0)?;
    }
    let per_commit_s = started.elapsed().as_secs_f64() / commits as f64;
    let started = std::time::Instant::now();
    let body = crate::output::results::results_csv(study.design_keys(), &rows)?;
    std::fs::write(dir.join("rows.csv"), &body)?;
    let back = crate::output::results::parse_results(
        csv::Reader::from_reader(body.as_slice()),
        "the sample",
    )?;
    let mut sorted = back.1;
    sorted.iter_mut().enumerate().for_each(|(i, r)| r.index = i);
    let mut source =
        |sink: &mut dyn FnMut(Vec<crate::output::results::ResultRow>) -> anyhow::Result<()>| {
            sink(sorted.clone())
        };
    crate::study::figures::assemble::assemble(dir, study, true, &mut source, &|| false)?;
    let per_row_s = started.elapsed().as_secs_f64() / target as f64;
    Ok((per_row_s, per_commit_s, body.len() as f64 / target as f64))
}

/// A fresh directory under the system's temporary directory, removed when dropped.
struct TempDir(std::path::PathBuf);

impl TempDir {
    fn as_path(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn tempdir_for_estimate() -> std::io::Result<TempDir> {
    let p = std::env::temp_dir().join(format!("vibromap-estimate-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p)?;
    Ok(TempDir(p))
}

/// Free bytes on the file system that holds `path` (or its nearest existing ancestor).
pub fn free_bytes(path: &std::path::Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let mut p = path.to_path_buf();
    while !p.exists() {
        if !p.pop() {
            p = std::path::PathBuf::from(".");
            break;
        }
    }
    if p.as_os_str().is_empty() {
        p = std::path::PathBuf::from(".");
    }
    let c = std::ffi::CString::new(p.as_os_str().as_bytes()).ok()?;
    // SAFETY: statvfs fills the struct we own; the path is a valid C string.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
        return None;
    }
    Some(st.f_bavail as u64 * st.f_frsize as u64)
}
