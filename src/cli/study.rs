//! `vibromap study`: run a parameter study (or one shard of it) into an output directory, durably:
//! every finished chunk is saved with a journal entry, `--resume` continues after a crash, kill or
//! signal, and results.csv, points.csv, manifest.json and plots are written once all is done.
//! The directory layout and the journal are described in `study::journal`.

use super::usage;
use crate::engine::gpu::Precision;
use crate::output::own;
use crate::output::results::{combine_points, csv_bytes, write_atomic, ResultRow};
use crate::study::journal::{
    recover, Damage, FileSum, Journal, OutputSum, Session, CHUNK_DIR, JOURNAL_FILE, LOCK_FILE,
    OUTPUT_FILES,
};
use crate::study::run::{
    choose_engine, chunk_size, spawn_worker, ChunkJob, EngineInfo, WorkerEvent,
};
use crate::study::shard::ShardSpec;
use crate::study::{Backend, Study, EMBEDDED_QUICK_STUDY};
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Study file (TOML); without one, the embedded quick study (studies/quick.toml) runs.
    pub file: Option<PathBuf>,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Override the study's backend.
    #[arg(long, value_enum)]
    pub backend: Option<Backend>,
    /// Override the study's GPU precision.
    #[arg(long, value_enum)]
    pub precision: Option<Precision>,
    /// Continue the study already in `--out` (from its journal); starts it when `--out` is empty.
    #[arg(long, conflicts_with = "force")]
    pub resume: bool,
    /// With `--resume`: compute again the chunks whose files are missing or damaged, and assemble
    /// results.csv again, instead of refusing.
    #[arg(long, requires = "resume")]
    pub repair: bool,
    /// Delete the study outputs already in `--out` (journal, chunks, results, plots) and start over.
    #[arg(long)]
    pub force: bool,
    /// Run only shard K of N (round-robin over the grid index); combine with `vibromap merge`.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<ShardSpec>,
    /// Instances per chunk, the unit of saved progress (default: 8 per CPU thread, 16384 on a GPU).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub chunk_size: Option<u64>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Print what the study (or shard) would run and an estimate of its wall time on the chosen
    /// engine, from a few seconds of real integration; touch nothing in `--out`.
    #[arg(long)]
    pub dry_run: bool,
}

/// The manifest written next to the results.
#[derive(Debug, Serialize)]
pub struct Manifest<'a> {
    pub program: &'static str,
    pub version: &'static str,
    pub study: &'a Study,
    pub instances: usize,
    pub engine: EngineInfo,
    /// Compute time summed over chunks (and shards): what the rows cost, whatever the
    /// interruptions.
    pub wall_time_s: f64,
    pub instance_steps: u64,
    pub instance_steps_per_s: f64,
    pub status_counts: std::collections::BTreeMap<String, usize>,
    pub files: Vec<String>,
    /// Set when this directory holds one shard of the study.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shard: Option<ShardSpec>,
    /// Each invocation that worked on this directory and its engine.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub sessions: Vec<Session>,
    /// Set by `vibromap merge`: the shards combined.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub shards: Vec<ShardRecord>,
}

/// One shard as the merged manifest records it.
#[derive(Debug, Clone, Serialize)]
pub struct ShardRecord {
    pub dir: String,
    pub shard: ShardSpec,
    pub instances: usize,
    pub wall_time_s: f64,
    pub sessions: Vec<Session>,
}

/// How a run came to have its rows: the manifest fields that are not the rows themselves.
pub struct RunRecord {
    pub engine: EngineInfo,
    pub wall_time_s: f64,
    pub shard: Option<ShardSpec>,
    pub sessions: Vec<Session>,
    pub shards: Vec<ShardRecord>,
}

pub fn load_study(file: Option<&Path>) -> anyhow::Result<Study> {
    match file {
        Some(p) => Study::from_file(p).map_err(usage),
        None => Study::from_toml_str(EMBEDDED_QUICK_STUDY, "quick").map_err(usage),
    }
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let mut study = load_study(a.file.as_deref())?;
    if let Some(b) = a.backend {
        study.backend = b;
    }
    if let Some(p) = a.precision {
        study.precision = p;
    }
    let resume_cmd = resume_command(&a);
    let count = a.shard.map_or(study.len(), |s| s.count(study.len()));
    if count == 0 {
        return Err(usage(format!("`--shard {}`: the study has only {} instances, so this shard has none; use at most {} shards", a.shard.unwrap(), study.len(), study.len())));
    }
    if a.dry_run {
        return dry_run(&study, a.shard, count);
    }
    let all = study.instances();
    let mine = match a.shard {
        Some(s) => s.select(&all),
        None => all,
    };
    std::fs::create_dir_all(&a.out)
        .map_err(|e| usage(format!("`--out`: cannot create {}: {e}", a.out.display())))?;
    let _lock = lock_directory(&a.out)?;
    let existing = open_existing(&a, &study, &mine)?;
    // The directory is ours now (locked, and approved above): a kill -9 may have left temporary
    // and partial files of our naming in it, which no later step would replace.
    own::sweep_leftovers(&a.out).map_err(|e| {
        usage(format!(
            "`--out`: cannot remove leftover temporary files in {}: {e}",
            a.out.display()
        ))
    })?;
    if let Some(j) = existing
        .as_ref()
        .filter(|j| j.all_chunks_done() && j.results.is_some())
    {
        eprintln!(
            "nothing to do: {} holds the finished study `{}` ({} instances); --force computes it again",
            a.out.display(),
            j.study.name,
            j.instances
        );
        return Ok(());
    }

    // Signals only set a flag; the loop below notices within a tenth of a second. A second
    // signal exits at once: every file on disk is complete at any instant, so that is safe too.
    let signal = Arc::new(AtomicUsize::new(0));
    let signalled = Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register_conditional_shutdown(sig, 128 + sig, signalled.clone())
            .and_then(|_| signal_hook::flag::register(sig, signalled.clone()))
            .and_then(|_| signal_hook::flag::register_usize(sig, signal.clone(), sig as usize))
            .context("installing signal handlers")?;
    }

    let (engine, fallback) = choose_engine(study.backend, study.precision).map_err(usage)?;
    let info = engine.info(study.precision, fallback);
    let mut journal = match existing {
        Some(j) => {
            ensure_chunk_dir(&a.out).map_err(|e| {
                usage(format!(
                    "`--out`: cannot write into {}: {e}",
                    a.out.display()
                ))
            })?;
            if a.chunk_size.is_some_and(|c| c as usize != j.chunk_size) {
                eprintln!(
                    "note: keeping the journal's chunk size {} (a resumed study keeps its chunks)",
                    j.chunk_size
                );
            }
            j
        }
        None => {
            let cs = a
                .chunk_size
                .map(|c| c as usize)
                .unwrap_or_else(|| chunk_size(&engine));
            let j = Journal::new(&study, a.shard, mine.len(), cs);
            start_directory(&a.out, &j)?;
            j
        }
    };
    journal.sessions.push(Session {
        started_unix_s: unix_now(),
        engine: info.clone(),
    });
    let mut session = journal.sessions.len() - 1;
    let missing = journal.missing_chunks();
    let steps = study.timing.total_steps();
    let left: usize = missing.iter().map(|&c| journal.chunk_range(c).len()).sum();
    let what = match a.shard {
        Some(s) => format!(
            "shard {s} of study `{}`: {} of its {} instances",
            study.name,
            mine.len(),
            study.len()
        ),
        None => format!("study `{}`: {} instances", study.name, mine.len()),
    };
    eprintln!(
        "{what} × {steps} steps on {} ({}, {})",
        info.backend,
        info.adapter,
        info.precision.name()
    );
    if journal.instances_done() > 0 {
        eprintln!(
            "resuming: {} of {} instances already done, {left} to go",
            journal.instances_done(),
            journal.instances
        );
    }

    if !missing.is_empty() {
        let bar = if a.quiet {
            ProgressBar::hidden()
        } else {
            ProgressBar::new(left as u64 * steps)
        };
        bar.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {percent:>3}% {msg} ETA {eta}",
            )
            .unwrap()
            .progress_chars("=> "),
        );
        let jobs: Vec<ChunkJob> = missing
            .iter()
            .map(|&c| ChunkJob {
                chunk: c,
                instances: mine[journal.chunk_range(c)].to_vec(),
            })
            .collect();
        let progress_bar = bar.clone();
        let events = spawn_worker(
            study.clone(),
            engine,
            study.precision,
            study.backend == Backend::Auto,
            jobs,
            Arc::new(move |s| progress_bar.inc(s)),
            signal.clone(),
        );
        let out = a.out.clone();
        let mut handle = |ev: WorkerEvent, journal: &mut Journal| -> anyhow::Result<()> {
            match ev {
                WorkerEvent::Done {
                    chunk,
                    instances,
                    stats,
                    wall_s,
                } => {
                    let rows: Vec<ResultRow> = instances
                        .iter()
                        .zip(&stats)
                        .map(|(i, s)| ResultRow::new(i, s))
                        .collect();
                    journal
                        .record_chunk(&out, chunk, &rows, session, wall_s)
                        .map_err(|e| write_failure(e, &out, journal, &resume_cmd))
                }
                WorkerEvent::FellBack {
                    chunk,
                    reason,
                    engine,
                } => {
                    bar.suspend(|| eprintln!("warning: the GPU failed at chunk {chunk} ({reason}); running this chunk and the rest on the CPU in f64"));
                    journal.sessions.push(Session {
                        started_unix_s: unix_now(),
                        engine,
                    });
                    session = journal.sessions.len() - 1;
                    Ok(())
                }
                WorkerEvent::GpuFailed { chunk, error } => {
                    bar.abandon();
                    Err(anyhow::anyhow!(
                        "the GPU failed on chunk {chunk} ({error}); {} of {} instances are saved in {}; resume on the CPU with `{resume_cmd} --backend cpu`, or with `{resume_cmd}` once the GPU works again",
                        journal.instances_done(),
                        journal.instances,
                        out.display()
                    ))
                }
            }
        };
        loop {
            // The worker also stops on a signal, so a closed channel is checked for one too.
            let worker_done = match events.recv_timeout(Duration::from_millis(100)) {
                Ok(ev) => {
                    handle(ev, &mut journal)?;
                    false
                }
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => false,
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => true,
            };
            let sig = signal.load(Ordering::SeqCst);
            if sig != 0 {
                // Keep what already finished; only the chunk being computed is dropped (the
                // worker starts no new one once `signal` is set).
                while let Ok(ev) = events.try_recv() {
                    handle(ev, &mut journal)?;
                }
                bar.abandon();
                let name = if sig == signal_hook::consts::SIGINT as usize {
                    "SIGINT"
                } else {
                    "SIGTERM"
                };
                eprintln!(
                    "interrupted by {name}: {} of {} instances are saved in {} (the chunk in flight was dropped); resume with `{resume_cmd}`",
                    journal.instances_done(),
                    journal.instances,
                    a.out.display()
                );
                std::process::exit(128 + sig as i32);
            }
            if worker_done {
                break;
            }
        }
        bar.finish_and_clear();
        anyhow::ensure!(journal.all_chunks_done(), "the study's worker thread stopped before every chunk was done; resume with `{resume_cmd}`");
    }

    let rows = journal.read_rows(&a.out)?;
    let wall: f64 = journal.chunks.iter().map(|c| c.wall_s).sum();
    let record = RunRecord {
        engine: info,
        wall_time_s: wall,
        shard: a.shard,
        sessions: journal.sessions.clone(),
        shards: Vec::new(),
    };
    // A signal during the final write phase stops it between two files (each written
    // atomically), leaves the journal without `results` and exits 128 + signal: `--resume`
    // writes the outputs again from the chunks. A second signal exits at once (see above); the
    // temporary files that may leave are swept by the next run.
    let stopped = || signal.load(Ordering::SeqCst) != 0;
    let exit_on_signal = |when: &str| {
        let sig = signal.load(Ordering::SeqCst);
        if sig != 0 {
            let name = if sig == signal_hook::consts::SIGINT as usize {
                "SIGINT"
            } else {
                "SIGTERM"
            };
            eprintln!("interrupted by {name} {when}");
            std::process::exit(128 + sig as i32);
        }
    };
    let written = write_outputs(&a.out, &study, &rows, record, &stopped);
    exit_on_signal(&format!(
        "while writing the outputs: all {} instances are saved in {}, and every file there is complete; write the outputs with `{resume_cmd}`",
        rows.len(),
        a.out.display()
    ));
    let (files, results, outputs) =
        written.map_err(|e| write_failure(e, &a.out, &journal, &resume_cmd))?;
    journal.results = Some(results);
    journal.outputs = outputs;
    journal
        .save(&a.out)
        .map_err(|e| write_failure(e, &a.out, &journal, &resume_cmd))?;
    exit_on_signal(&format!(
        "after the outputs were written: the study is complete in {}",
        a.out.display()
    ));
    let counts = count_status(&rows);
    eprintln!(
        "done: {} instances, {wall:.1} s of compute ({:.3e} instance-steps/s): {}",
        rows.len(),
        (rows.len() as u64 * steps) as f64 / wall.max(1e-9),
        counts
            .iter()
            .map(|(k, v)| format!("{v} {k}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    for f in files {
        println!("{}", a.out.join(f).display());
    }
    Ok(())
}

/// Decide what `--out` may be used for: the journal to continue, `None` to start afresh (after
/// clearing it under `--force`), or a refusal that names the flag that would help. Nothing is
/// modified unless the run may go ahead.
fn open_existing(
    a: &Args,
    study: &Study,
    mine: &[crate::study::Instance],
) -> anyhow::Result<Option<Journal>> {
    let dir = &a.out;
    let shown = dir.display();
    if a.force {
        own::clear_study_outputs(dir)
            .map_err(|e| usage(format!("`--force`: cannot clear {shown}: {e}")))?;
        return Ok(None);
    }
    let has_chunks = std::fs::read_dir(dir.join(CHUNK_DIR)).is_ok_and(|rd| {
        rd.filter_map(|e| e.ok())
            .any(|e| e.file_name().to_str().is_some_and(own::is_chunk_file))
    });
    let journal = match Journal::load(dir) {
        Ok(j) => j,
        Err(e) if a.repair => return rebuild_journal(a, study, mine, &e).map(Some),
        Err(e) => {
            return Err(usage(format!(
                "`--out`: {e}; rerun with --resume --repair to rebuild it from the chunk files that verify against the study, or use --force to start the study over in {shown}"
            )))
        }
    };
    let Some(mut j) = journal else {
        if has_chunks {
            if a.repair {
                return rebuild_journal(
                    a,
                    study,
                    mine,
                    &format!("{shown}/{JOURNAL_FILE} is missing"),
                )
                .map(Some);
            }
            return Err(usage(format!(
                "`--out`: {shown} holds chunk files but no {JOURNAL_FILE}; rerun with --resume --repair to rebuild the journal from the chunk files that verify against the study, or use --force to start over"
            )));
        }
        if let Some(f) = OUTPUT_FILES
            .iter()
            .chain(&["results.partial.csv", CHUNK_DIR])
            .find(|f| dir.join(f).exists() && !is_empty_dir(&dir.join(f)))
        {
            return Err(usage(format!(
                "`--out`: {shown} already holds study outputs ({f}) but no {JOURNAL_FILE}, so they cannot be continued; use --force to overwrite them or choose another --out"
            )));
        }
        return Ok(None);
    };
    let progress = format!("{} of {} instances done", j.instances_done(), j.instances);
    let held = match j.shard {
        Some(s) => format!("shard {s} of study `{}`", j.study.name),
        None => format!("study `{}`", j.study.name),
    };
    let same = j.version == env!("CARGO_PKG_VERSION")
        && j.fingerprint == crate::study::journal::fingerprint(study)
        && j.shard == a.shard;
    if !a.resume {
        // Running a finished study again into its own directory is a no-op, not an error, so
        // that the README's command can be repeated.
        if same && j.all_chunks_done() && j.results.is_some() {
            let damage = j.verify(dir);
            if damage.is_empty() {
                return Ok(Some(j));
            }
            return Err(usage(damage_message(dir, &j, &damage).replacen(
                "`--resume`",
                "`--out`",
                1,
            )));
        }
        let msg = if same {
            format!("`--out`: {shown} already holds {held} ({progress}); use --resume to continue it or --force to start over")
        } else {
            format!("`--out`: {shown} already holds another study ({held}, {progress}); use --force to overwrite it, or --resume with that study's own file to continue it")
        };
        return Err(usage(msg));
    }
    if j.version != env!("CARGO_PKG_VERSION") {
        return Err(usage(format!(
            "`--resume`: {shown} holds {held} started by vibromap {}, this is {}; finish it with that version, or use --force to start over",
            j.version,
            env!("CARGO_PKG_VERSION")
        )));
    }
    if j.fingerprint != crate::study::journal::fingerprint(study) {
        return Err(usage(format!(
            "`--resume`: {shown} holds another study ({held}, {progress}) than the one given; resume it with its own study file, or use --force to overwrite it"
        )));
    }
    if j.shard != a.shard {
        let given = a
            .shard
            .map(|s| format!("--shard {s}"))
            .unwrap_or_else(|| "no --shard".into());
        let want = j
            .shard
            .map(|s| format!("--shard {s}"))
            .unwrap_or_else(|| "no --shard".into());
        return Err(usage(format!(
            "`--resume`: {shown} holds {held}, but the command has {given}; resume it with {want}"
        )));
    }
    let damage = j.verify(dir);
    if !damage.is_empty() {
        if !a.repair {
            return Err(usage(damage_message(dir, &j, &damage)));
        }
        let lost: usize = damage
            .iter()
            .filter_map(|d| d.chunk)
            .map(|c| j.chunk_range(c).len())
            .sum();
        eprintln!("repairing: {} damaged file(s); computing {lost} instances again and writing results.csv and the other outputs again", damage.len());
        j.drop_damaged(&damage);
        j.save(dir)
            .map_err(|e| usage(format!("`--out`: cannot write into {shown}: {e:#}")))?;
    }
    Ok(Some(j))
}

/// `--resume --repair` on a directory whose journal is missing (with chunk files beside it) or
/// unusable: a journal rebuilt from the chunk files that verify against `study`, saved, and a
/// report of what was recovered. Refused when no chunk file verifies and some were written for
/// another study, so that a wrong study file does not overwrite another study's chunks.
fn rebuild_journal(
    a: &Args,
    study: &Study,
    mine: &[crate::study::Instance],
    why: &str,
) -> anyhow::Result<Journal> {
    let dir = &a.out;
    let default_cs = a
        .chunk_size
        .map(|c| c as usize)
        .unwrap_or_else(|| 8 * rayon::current_num_threads().max(1));
    let r = recover(dir, study, a.shard, mine, default_cs);
    if r.recovered == 0 && r.foreign {
        return Err(usage(format!(
            "`--repair`: {why}, and none of the {} chunk files in {} belongs to this study ({}); rerun with that study's own file and --shard, or use --force to start over",
            r.files,
            dir.display(),
            r.rejected
                .first()
                .map(|(f, w)| format!("{f}: {w}"))
                .unwrap_or_default()
        )));
    }
    let j = r.journal;
    let done = j.instances_done();
    let mut msg = format!(
        "repairing: {why}; rebuilt it from {}/{CHUNK_DIR}: recovered {} of {} chunk files ({done} of {} instances)",
        dir.display(),
        r.recovered,
        r.files,
        j.instances
    );
    if !r.rejected.is_empty() {
        let list: Vec<String> = r
            .rejected
            .iter()
            .map(|(f, w)| format!("{f} ({w})"))
            .collect();
        msg.push_str(&format!("; not recovered: {}", list.join(", ")));
    }
    if done == j.instances {
        msg.push_str("; nothing needs computing");
    } else {
        msg.push_str(&format!(
            "; computing {} instances again",
            j.instances - done
        ));
    }
    eprintln!("{msg}");
    j.save(dir).map_err(|e| {
        usage(format!(
            "`--out`: cannot write into {}: {e:#}",
            dir.display()
        ))
    })?;
    Ok(j)
}

fn damage_message(dir: &Path, j: &Journal, damage: &[Damage]) -> String {
    let list: Vec<String> = damage
        .iter()
        .map(|d| format!("{} ({})", d.file, d.what))
        .collect();
    let lost: usize = damage
        .iter()
        .filter_map(|d| d.chunk)
        .map(|c| j.chunk_range(c).len())
        .sum();
    let fix = if lost > 0 {
        format!("rerun with --resume --repair to compute those {lost} instances again and keep the other {}", j.instances_done() - lost)
    } else if damage.len() == 1 {
        "rerun with --resume --repair to assemble it again from the chunks (nothing needs computing)".to_string()
    } else {
        "rerun with --resume --repair to assemble them again from the chunks (nothing needs computing)".to_string()
    };
    format!("`--resume`: {} holds damaged files: {}; nothing was changed; {fix}, or use --force to start over", dir.display(), list.join(", "))
}

/// Hold an exclusive lock on `dir` for the life of the process, so that two runs (a requeued
/// Slurm task next to its predecessor, two terminals) cannot interleave their journals. The
/// kernel releases a `flock` when the process dies, even by `kill -9`, so no stale lock remains.
fn lock_directory(dir: &Path) -> anyhow::Result<std::fs::File> {
    use std::os::unix::io::AsRawFd;
    let path = dir.join(LOCK_FILE);
    let f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(|e| usage(format!("`--out`: cannot write into {}: {e}", dir.display())))?;
    // SAFETY: flock on a descriptor we own; no memory is involved.
    if unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        return Err(usage(format!(
            "`--out`: {} is in use by another running `vibromap study` (it holds {}); wait for it to finish or stop it first",
            dir.display(),
            path.display()
        )));
    }
    Ok(f)
}

/// Create the journal and the chunk directory of a fresh study; failures here mean `--out`
/// cannot be written.
fn start_directory(dir: &Path, j: &Journal) -> anyhow::Result<()> {
    let cannot = |e: &dyn std::fmt::Display| {
        usage(format!("`--out`: cannot write into {}: {e}", dir.display()))
    };
    // The journal first: a kill right after it leaves a directory that `--resume` continues,
    // where a kill after creating chunks/ alone would leave outputs without a journal.
    j.save(dir).map_err(|e| cannot(&format!("{e:#}")))?;
    ensure_chunk_dir(dir).map_err(|e| cannot(&e))
}

/// chunks/ exists (and its creation is durable) before the first chunk is written into it.
fn ensure_chunk_dir(dir: &Path) -> std::io::Result<()> {
    let chunks = dir.join(CHUNK_DIR);
    if !chunks.is_dir() {
        std::fs::create_dir_all(&chunks)?;
        std::fs::File::open(dir)?.sync_all()?;
    }
    Ok(())
}

fn is_empty_dir(p: &Path) -> bool {
    std::fs::read_dir(p).is_ok_and(|mut d| d.next().is_none())
}

/// A failed write into the output directory: a usage error (exit status 2) that says whether the
/// disk is full, what is saved and how to go on.
fn write_failure(e: anyhow::Error, dir: &Path, j: &Journal, resume_cmd: &str) -> anyhow::Error {
    let os = e
        .chain()
        .find_map(|c| c.downcast_ref::<std::io::Error>())
        .and_then(|io| io.raw_os_error());
    // The way out depends on the cause: room for a full disk, rights for a refused write.
    let (why, fix) = match os {
        Some(28) | Some(122) => ("the disk is full", "make room"),
        Some(27) => (
            "a file-size limit was reached",
            "raise the limit or make room",
        ),
        Some(13) | Some(1) => (
            "permission denied",
            "make the directory and its files writable for this user",
        ),
        Some(30) => ("the file system is read-only", "remount it writable"),
        _ => ("a write failed", "fix the cause"),
    };
    usage(format!(
        "`--out`: cannot write into {}: {why} ({e:#}); {} of {} instances are saved there; {fix} and resume with `{resume_cmd}`",
        dir.display(),
        j.instances_done(),
        j.instances
    ))
}

/// The command that continues this run, for messages.
fn resume_command(a: &Args) -> String {
    let mut parts = vec!["vibromap".to_string(), "study".to_string()];
    if let Some(f) = &a.file {
        parts.push(shell_word(&f.display().to_string()));
    }
    parts.push("--out".into());
    parts.push(shell_word(&a.out.display().to_string()));
    if let Some(s) = a.shard {
        parts.push(format!("--shard {s}"));
    }
    parts.push("--resume".into());
    parts.join(" ")
}

pub fn shell_word(s: &str) -> String {
    if s.chars()
        .all(|c| c.is_ascii_alphanumeric() || "/._-+=:,".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

fn unix_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

pub fn count_status(rows: &[ResultRow]) -> std::collections::BTreeMap<String, usize> {
    let mut m = std::collections::BTreeMap::new();
    for r in rows {
        *m.entry(r.status.name().to_string()).or_insert(0) += 1;
    }
    m
}

/// Written outputs: the files (relative to the directory), results.csv's sum and the sums of the
/// other files.
pub type Written = (Vec<String>, FileSum, Vec<OutputSum>);

/// results.csv, then (for a whole study, not a shard) points.csv and plots, then manifest.json
/// (last, so its presence means a complete run). Every file is written atomically; study plots
/// of an earlier run that this one does not draw are removed. `stop()` is asked before each
/// step: when it holds, the phase ends there with an error and every file on disk is complete.
/// Returns the files written, results.csv's sum and the sums of the others.
pub fn write_outputs(
    dir: &Path,
    study: &Study,
    rows: &[ResultRow],
    record: RunRecord,
    stop: &dyn Fn() -> bool,
) -> anyhow::Result<Written> {
    let check = || -> anyhow::Result<()> {
        anyhow::ensure!(!stop(), "interrupted while writing the outputs");
        Ok(())
    };
    let mut files = vec!["results.csv".to_string()];
    let mut sums = Vec::new();
    check()?;
    let results = csv_bytes(rows)?;
    write_atomic(&dir.join("results.csv"), &results)?;
    if record.shard.is_none() {
        check()?;
        files.push("points.csv".into());
        let points = csv_bytes(&combine_points(rows))?;
        write_atomic(&dir.join("points.csv"), &points)?;
        sums.push(OutputSum {
            file: "points.csv".into(),
            sum: FileSum::of(&points),
        });
        check()?;
        let plots = crate::study::plots::write(dir, study, &combine_points(rows))
            .context("writing plots")?;
        own::remove_stale_plots(&dir.join("plots"), &plots, own::is_study_plot)
            .context("removing the plots of an earlier run")?;
        for p in &plots {
            sums.push(OutputSum::of_file(dir, p)?);
        }
        files.extend(plots);
    }
    check()?;
    files.push("manifest.json".into());
    let steps = rows.len() as u64 * study.timing.total_steps();
    let manifest = Manifest {
        program: "vibromap",
        version: env!("CARGO_PKG_VERSION"),
        study,
        instances: rows.len(),
        engine: record.engine,
        wall_time_s: record.wall_time_s,
        instance_steps: steps,
        instance_steps_per_s: steps as f64 / record.wall_time_s.max(1e-9),
        status_counts: count_status(rows),
        files: files.clone(),
        shard: record.shard,
        sessions: record.sessions,
        shards: record.shards,
    };
    let manifest = serde_json::to_string_pretty(&manifest)?;
    write_atomic(&dir.join("manifest.json"), manifest.as_bytes())?;
    sums.push(OutputSum {
        file: "manifest.json".into(),
        sum: FileSum::of(manifest.as_bytes()),
    });
    Ok((files, FileSum::of(&results), sums))
}

/// `--dry-run`: the size of the work and its cost measured on the engine that would run it (a
/// short integration of a sample of the instances, statistics included), so an overnight run can
/// be sized before it starts.
fn dry_run(study: &Study, shard: Option<ShardSpec>, count: usize) -> anyhow::Result<()> {
    let (engine, fallback) = choose_engine(study.backend, study.precision).map_err(usage)?;
    let info = engine.info(study.precision, fallback);
    let steps = study.timing.total_steps();
    let instance_steps = steps as f64 * count as f64;
    println!(
        "study `{}`: {} instances × {} steps = {:.3e} instance-steps",
        study.name, count, steps, instance_steps
    );
    println!(
        "engine: {} ({}, {})",
        info.backend,
        info.adapter,
        info.precision.name()
    );
    // A short run of as many instances as the engine runs at once, from the study's own grid.
    // The grid is enumerated lazily: only the sample is built.
    let sample_len = crate::study::run::chunk_size(&engine).min(count);
    let sample: Vec<crate::study::Instance> = study
        .instances_iter()
        .filter(|i| shard.is_none_or(|s| s.owns(i.index)))
        .take(sample_len)
        .collect();
    // Time a short probe, then a run sized to about three seconds (capped at the real length),
    // so that start-up costs do not dominate the rate.
    let measure = |probe_steps: u64| -> anyhow::Result<f64> {
        let mut probe = study.clone();
        probe.timing.t_settle = 0.0;
        probe.timing.t_average = probe_steps as f64 * study.timing.dt;
        let started = std::time::Instant::now();
        crate::study::run::run_instances(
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
    let t_first = measure(first)?;
    let probe_steps =
        ((3.0 / t_first) * first as f64).clamp(first as f64, steps.max(first) as f64) as u64;
    let t = if probe_steps > first {
        measure(probe_steps)?
    } else {
        t_first
    };
    let rate = (probe_steps * sample_len as u64) as f64 / t;
    let seconds = instance_steps / rate;
    println!(
        "measured {:.3e} instance-steps/s on {} instances × {} steps; estimated wall time {:.0} s ({:.1} h)",
        rate,
        sample_len,
        probe_steps,
        seconds,
        seconds / 3600.0
    );
    Ok(())
}
