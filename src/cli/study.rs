//! `vibromap study`: the command line of a durable study run — its arguments, the signal handlers
//! (Ctrl-C / SIGTERM stop between chunks, a second one exits at once), the progress bar and what is
//! printed. The run itself is the library's: `study::dir` (the output directory's lock and the
//! `--force`/`--resume`/`--repair` policy), `study::session` (chunks, journal, write phase),
//! `study::manifest` and `study::estimate` (`--dry-run`).

use super::usage;
use crate::engine::gpu::Precision;
use crate::study::definition::shard::ShardSpec;
use crate::study::dir::{write_failure, Mode, OutputDir};
use crate::study::error::RunError;
use crate::study::estimate::estimate;
use crate::study::session::{Event, Outcome, Run, Stopped};
use crate::study::{Backend, Study, EMBEDDED_QUICK_STUDY};
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicUsize;
use std::sync::Arc;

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
    /// Override the study's CPU precision: f64 (the reference) or f32 (the CPU's f32 lanes,
    /// opt-in for maps, implicit scheme only; agreement in docs/VALIDATION.md "CPU f32 lanes").
    #[arg(long, value_enum)]
    pub cpu_precision: Option<Precision>,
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
    /// Instances per chunk, the unit of saved progress (default: sized by work, about 20 s of
    /// compute per chunk and at most about 2048 chunks per study).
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

/// A study run as the other commands ask for one (`lookup` runs its map through this).
pub struct Request {
    /// The study file, for the resume command in messages (`None`: the embedded quick study).
    pub file: Option<PathBuf>,
    pub study: Study,
    pub out: PathBuf,
    pub mode: Mode,
    pub shard: Option<ShardSpec>,
    pub chunk_size: Option<usize>,
    pub quiet: bool,
}

impl Request {
    /// `--resume` of `file`'s study into `out`: continue it, or start it when `out` is empty.
    pub fn resume(file: &Path, study: Study, out: &Path, quiet: bool) -> Request {
        Request {
            file: Some(file.to_path_buf()),
            study,
            out: out.to_path_buf(),
            mode: Mode::Resume { repair: false },
            shard: None,
            chunk_size: None,
            quiet,
        }
    }
}

pub fn load_study(file: Option<&Path>) -> anyhow::Result<Study> {
    match file {
        Some(p) => Ok(Study::from_file(p)?),
        None => Ok(Study::from_toml_str(EMBEDDED_QUICK_STUDY, "quick")?),
    }
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let mut study = load_study(a.file.as_deref())?;
    if a.backend == Some(Backend::Cpu) && a.precision == Some(Precision::F32) {
        // The study's precision is the GPU's; the CPU's has its own option, so say so instead
        // of running f64 silently.
        return Err(usage(
            "`--precision f32` with `--backend cpu`: --precision is the GPU kernel's; for the CPU's f32 lanes use --cpu-precision f32",
        ));
    }
    if let Some(b) = a.backend {
        study.backend = b;
    }
    if let Some(p) = a.precision {
        study.precision = p;
    }
    if let Some(p) = a.cpu_precision {
        study.cpu_precision = p;
    }
    if a.backend.is_some() || a.precision.is_some() || a.cpu_precision.is_some() {
        // The overrides must give a study the file could have said: a shape axis under
        // `--backend auto` or `gpu` computed everything and then failed in the write phase.
        study.validate().map_err(|e| {
            usage(format!(
                "{e} (with the command line's{}{}); run it with --backend cpu, or fix the study file",
                a.backend
                    .map(|b| format!(" --backend {}", serde_json::to_string(&b).unwrap_or_default().trim_matches('"')))
                    .unwrap_or_default(),
                a.precision.map(|p| format!(" --precision {}", p.name())).unwrap_or_default()
                    + &a.cpu_precision.map(|p| format!(" --cpu-precision {}", p.name())).unwrap_or_default()
            ))
        })?;
    }
    let count = a.shard.map_or(study.len(), |s| s.count(study.len()));
    if count == 0 {
        return Err(usage(format!("`--shard {}`: the study has only {} instances, so this shard has none; use at most {} shards", a.shard.unwrap(), study.len(), study.len())));
    }
    if a.dry_run {
        return dry_run(&study, a.shard, count, &a.out);
    }
    let mode = if a.force {
        Mode::Force
    } else if a.resume {
        Mode::Resume { repair: a.repair }
    } else {
        Mode::Fresh
    };
    execute(Request {
        file: a.file,
        study,
        out: a.out,
        mode,
        shard: a.shard,
        chunk_size: a.chunk_size.map(|c| c as usize),
        quiet: a.quiet,
    })
}

/// Run `r` to the end, printing as `vibromap study` does; a signal exits the process with
/// 128 + its number after saying how to resume.
pub fn execute(r: Request) -> anyhow::Result<()> {
    let resume_cmd = resume_command(&r);
    let say = &mut |line: &str| eprintln!("{line}");
    crate::study::report::check_study_copy(&r.out, r.file.as_deref())?;
    let dir = OutputDir::open(
        &r.out,
        r.mode,
        &r.study,
        r.shard,
        r.chunk_size,
        super::STUDY_DERIVED,
        say,
    )?;
    if let Some(j) = dir.finished() {
        eprintln!(
            "nothing to do: {} holds the finished study `{}` ({} instances); --force computes it again",
            r.out.display(),
            j.study.name,
            j.instances
        );
        return Ok(());
    }

    // Signals only set a flag; the run notices within a tenth of a second. A second signal
    // exits at once: every file on disk is complete at any instant, so that is safe too.
    let signal = Arc::new(AtomicUsize::new(0));
    let signalled = Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register_conditional_shutdown(sig, 128 + sig, signalled.clone())
            .and_then(|_| signal_hook::flag::register(sig, signalled.clone()))
            .and_then(|_| signal_hook::flag::register_usize(sig, signal.clone(), sig as usize))
            .context("installing signal handlers")?;
    }

    let run = Run::new(r.study.clone(), dir, r.shard, r.chunk_size, say)?;
    crate::study::report::keep_study_file(&r.out, r.file.as_deref())?;
    let study = &r.study;
    let steps = study.timing.total_steps();
    let left = run.left();
    let info = run.info.clone();
    let what = match r.shard {
        Some(s) => format!(
            "shard {s} of study `{}`: {} of its {} instances",
            study.name,
            run.journal.instances,
            study.len()
        ),
        None => format!(
            "study `{}`: {} instances",
            study.name, run.journal.instances
        ),
    };
    eprintln!(
        "{what} × {steps} steps on {} ({}, {})",
        info.backend,
        info.adapter,
        info.precision.name()
    );
    if run.journal.instances_done() > 0 {
        eprintln!(
            "resuming: {} of {} instances already done, {left} to go",
            run.journal.instances_done(),
            run.journal.instances
        );
    }
    let bar = if r.quiet || left == 0 {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(left as u64 * steps)
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {percent:>3}% {msg} ETA {eta}")
            .unwrap()
            .progress_chars("=> "),
    );
    let progress_bar = bar.clone();
    let out = r.out.display();
    let outcome = run.execute(signal.clone(), Arc::new(move |s| progress_bar.inc(s)), &mut |ev| match ev {
        Event::FellBack { chunk, reason, precision } => bar.suspend(|| eprintln!("warning: the GPU failed at chunk {chunk} ({reason}); running this chunk and the rest on the CPU in {}", precision.name())),
        Event::Computed => bar.finish_and_clear(),
    });
    let outcome = outcome.map_err(|e| {
        bar.abandon();
        match e {
            RunError::Gpu { chunk, error, done, total } => anyhow::anyhow!(
                "the GPU failed on chunk {chunk} ({error}); {done} of {total} instances are saved in {out}; resume on the CPU with `{resume_cmd} --backend cpu`, or with `{resume_cmd}` once the GPU works again"
            ),
            RunError::Write { error, done, total } => {
                write_failure(&error, &r.out, done, total, &resume_cmd).into()
            }
            RunError::WorkerStopped => anyhow::anyhow!(
                "the study's worker thread stopped before every chunk was done; resume with `{resume_cmd}`"
            ),
            RunError::Other(e) => e,
        }
    })?;
    match outcome {
        Outcome::Interrupted {
            signal: sig,
            at,
            done,
            total,
        } => {
            bar.abandon();
            let name = if sig == signal_hook::consts::SIGINT as usize {
                "SIGINT"
            } else {
                "SIGTERM"
            };
            match at {
                Stopped::Computing => eprintln!(
                    "interrupted by {name}: {done} of {total} instances are saved in {out} (the chunk in flight was dropped); resume with `{resume_cmd}`"
                ),
                Stopped::Writing => eprintln!(
                    "interrupted by {name} while writing the outputs: all {done} instances are saved in {out}, and every file there is complete; write the outputs with `{resume_cmd}`"
                ),
                Stopped::Written => eprintln!(
                    "interrupted by {name} after the outputs were written: the study is complete in {out}"
                ),
            }
            std::process::exit(128 + sig as i32);
        }
        Outcome::Finished {
            files,
            status_counts,
            instances,
            wall_time_s: wall,
        } => {
            eprintln!(
                "done: {} instances, {wall:.1} s of compute ({:.3e} instance-steps/s): {}",
                instances,
                (instances as u64 * steps) as f64 / wall.max(1e-9),
                status_counts
                    .iter()
                    .map(|(k, v)| format!("{v} {k}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            for f in files {
                println!("{}", r.out.join(f).display());
            }
            Ok(())
        }
    }
}

/// The command that continues this run, for messages.
fn resume_command(a: &Request) -> String {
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

/// `--dry-run`: print the size of the work and its estimated wall time (see `study::estimate`).
fn dry_run(
    study: &Study,
    shard: Option<ShardSpec>,
    count: usize,
    out: &std::path::Path,
) -> anyhow::Result<()> {
    let e = estimate(study, shard, count, &mut |e| {
        println!(
            "study `{}`: {} instances × {} steps = {:.3e} instance-steps",
            study.name, e.instances, e.steps, e.instance_steps
        );
        println!(
            "engine: {} ({}, {})",
            e.info.backend,
            e.info.adapter,
            e.info.precision.name()
        );
    })?;
    let wall = e.seconds + e.bookkeeping_s;
    println!(
        "measured {:.3e} instance-steps/s on {} instances × {} steps; estimated wall time {:.0} s ({:.1} h): compute {:.0} s, bookkeeping {:.0} s ({:.1} %, {} chunks)",
        e.rate,
        e.sample,
        e.probe_steps,
        wall,
        wall / 3600.0,
        e.seconds,
        e.bookkeeping_s,
        100.0 * e.bookkeeping_s / wall.max(1e-9),
        e.chunks
    );
    let gb = |b: f64| b / 1e9;
    match crate::study::estimate::free_bytes(out) {
        Some(free) if e.output_bytes > free as f64 => {
            return Err(usage(format!(
                "`--out`: the study would write about {:.2} GB into {}, whose file system has {:.2} GB free; make room, write elsewhere, or split the study with --shard",
                gb(e.output_bytes),
                out.display(),
                gb(free as f64)
            )))
        }
        Some(free) => {
            println!(
                "output: about {:.2} GB in {} ({:.2} GB free there)",
                gb(e.output_bytes),
                out.display(),
                gb(free as f64)
            );
            if e.output_bytes > 0.8 * free as f64 {
                eprintln!(
                    "warning: the outputs would fill {:.0} % of the free space in {}",
                    100.0 * e.output_bytes / free as f64,
                    out.display()
                );
            }
        }
        None => println!(
            "output: about {:.2} GB (free space in {} unknown)",
            gb(e.output_bytes),
            out.display()
        ),
    }
    Ok(())
}
