//! A study's output directory as a lifecycle: the exclusive lock, the policy of `--force`,
//! `--resume` and `--resume --repair` (what may be continued, what is refused and with which
//! message, the journal rebuilt from its chunks), the sweep of a killed run's temporaries, the
//! creation of a fresh journal, and the message for a write that failed (errno in words). Every
//! refusal is a [`Refusal`]: one message the user can act on (the CLI exits with status 2). The
//! files and their naming are `study::record`'s and `output::own`'s.

use crate::output::own;
use crate::study::definition::shard::ShardSpec;
use crate::study::finish::OUTPUTS;
use crate::study::finish::OUTPUT_FILES;
use crate::study::record::chunks::{has_chunk_files, recover, CHUNK_DIR};
use crate::study::record::journal::{fingerprint, Journal, JOURNAL_FILE, JOURNAL_LOG};
use crate::study::record::lock::lock_directory;
use crate::study::record::sums::Damage;
use crate::study::Refusal;
use crate::study::Study;
use std::path::{Path, PathBuf};

fn refuse(msg: impl Into<String>) -> Refusal {
    Refusal(msg.into())
}

/// What the command asks of the directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// No flag: start a study in an empty (or study-free) directory; a finished run of the same
    /// study is "nothing to do", anything else is refused with the flag that would help.
    Fresh,
    /// `--resume` (`repair`: `--resume --repair`): continue the study in the directory.
    Resume { repair: bool },
    /// `--force`: delete vibromap's study files there and start over.
    Force,
}

/// The request as the policy below reads it.
struct Want<'a> {
    dir: &'a Path,
    force: bool,
    resume: bool,
    repair: bool,
    shard: Option<ShardSpec>,
    chunk_size: Option<usize>,
    derived: Derived<'a>,
}

/// The sub-directories where commands of higher layers write what they derive from a study by
/// default (`lookup DIR` into `DIR/lookup`), with what each owns there: `--force` clears them
/// with the study, since an old control law must not stand beside new results.
pub type Derived<'a> = &'a [(&'a str, &'static own::Owned)];

/// Clear `dir`'s study outputs and what was derived from them; the error names the file.
pub fn clear_with_derived(dir: &Path, derived: Derived) -> Result<(), own::ClearError> {
    for (sub, owned) in derived {
        owned.clear(&dir.join(sub))?;
        let d = dir.join(sub);
        if std::fs::read_dir(&d).is_ok_and(|mut r| r.next().is_none()) {
            std::fs::remove_dir(&d).map_err(|err| own::ClearError { path: d, err })?;
        }
    }
    OUTPUTS.clear(dir)?;
    Ok(())
}

/// An output directory held for one run: locked for the life of this value, approved for the
/// study (continued from `journal`, or to be started when it is `None`).
pub struct OutputDir {
    pub path: PathBuf,
    /// The journal to continue; `None`: a fresh start.
    pub journal: Option<Journal>,
    _lock: std::fs::File,
}

impl OutputDir {
    /// Create `path` if needed, lock it, decide under `mode` what it may be used for (clearing
    /// it under `Force`, rebuilding or repairing under `Resume { repair: true }`), then sweep the
    /// temporaries a killed run left. `chunk_size` is the one asked for (used for a rebuilt
    /// journal). `derived`: what `--force` clears besides the study's own files. `note` gets the
    /// lines that say what a repair did. Nothing is modified unless the run may go ahead.
    pub fn open(
        path: &Path,
        mode: Mode,
        study: &Study,
        shard: Option<ShardSpec>,
        chunk_size: Option<usize>,
        derived: Derived,
        note: &mut dyn FnMut(&str),
    ) -> Result<OutputDir, Refusal> {
        own::claim(path, own::OutputKind::Study)?;
        std::fs::create_dir_all(path)
            .map_err(|e| refuse(format!("`--out`: cannot create {}: {e}", path.display())))?;
        let lock = lock_directory(path)?;
        let want = Want {
            dir: path,
            force: mode == Mode::Force,
            resume: matches!(mode, Mode::Resume { .. }),
            repair: mode == (Mode::Resume { repair: true }),
            shard,
            chunk_size,
            derived,
        };
        let journal = open_existing(&want, study, note)?;
        // The directory is ours now (locked, and approved above): a kill -9 may have left
        // temporary and partial files of our naming in it, which no later step would replace.
        OUTPUTS.sweep(path).map_err(|e| {
            refuse(format!(
                "`--out`: cannot remove leftover temporary files in {}: {e}",
                path.display()
            ))
        })?;
        Ok(OutputDir {
            path: path.to_path_buf(),
            journal,
            _lock: lock,
        })
    }

    /// The directory already holds this study, finished and intact: nothing to compute or write.
    pub fn finished(&self) -> Option<&Journal> {
        self.journal
            .as_ref()
            .filter(|j| j.all_chunks_done() && j.results.is_some())
    }
}

/// Decide what `--out` may be used for: the journal to continue, `None` to start afresh (after
/// clearing it under `--force`), or a refusal that names the flag that would help. Nothing is
/// modified unless the run may go ahead.
fn open_existing(
    a: &Want,
    study: &Study,
    note: &mut dyn FnMut(&str),
) -> Result<Option<Journal>, Refusal> {
    let dir = a.dir;
    let shown = dir.display();
    if a.force {
        clear_with_derived(dir, a.derived).map_err(|e| {
            refuse(format!(
                "`--force`: cannot clear {shown}: {e}; make it writable, or choose another --out"
            ))
        })?;
        return Ok(None);
    }
    let has_chunks = has_chunk_files(dir);
    let journal = match Journal::load(dir) {
        Ok(j) => j,
        Err(e) if a.repair => return rebuild_journal(a, study, &e.0, note).map(Some),
        Err(e) => {
            return Err(refuse(format!(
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
                    &format!("{shown}/{JOURNAL_FILE} is missing"),
                    note,
                )
                .map(Some);
            }
            return Err(refuse(format!(
                "`--out`: {shown} holds chunk files but no {JOURNAL_FILE}; rerun with --resume --repair to rebuild the journal from the chunk files that verify against the study, or use --force to start over"
            )));
        }
        if let Some(f) = OUTPUT_FILES
            .iter()
            .chain(&[CHUNK_DIR, JOURNAL_LOG])
            .find(|f| dir.join(f).exists() && !is_empty_dir(&dir.join(f)))
        {
            return Err(refuse(format!(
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
        && j.fingerprint == fingerprint(study)
        && j.shard == a.shard;
    if !a.resume {
        // Running a finished study again into its own directory is a no-op, not an error, so
        // that the README's command can be repeated.
        if same && j.all_chunks_done() && j.results.is_some() {
            let damage = j.verify(dir);
            if damage.is_empty() {
                return Ok(Some(j));
            }
            return Err(refuse(damage_message(dir, &j, &damage).replacen(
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
        return Err(refuse(msg));
    }
    if j.version != env!("CARGO_PKG_VERSION") {
        return Err(refuse(format!(
            "`--resume`: {shown} holds {held} started by vibromap {}, this is {}; finish it with that version, or use --force to start over",
            j.version,
            env!("CARGO_PKG_VERSION")
        )));
    }
    if j.fingerprint != fingerprint(study) {
        return Err(refuse(format!(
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
        return Err(refuse(format!(
            "`--resume`: {shown} holds {held}, but the command has {given}; resume it with {want}"
        )));
    }
    let damage = j.verify(dir);
    if !damage.is_empty() {
        if !a.repair {
            return Err(refuse(damage_message(dir, &j, &damage)));
        }
        let lost = j.instances_in(&damage);
        note(&format!("repairing: {} damaged file(s); computing {lost} instances again and writing results.csv and the other outputs again", damage.len()));
        j.drop_damaged(&damage);
        // The header first (no results any more), then the log without the damaged chunks: a
        // kill between the two finds the same damage again.
        j.save(dir)
            .and_then(|_| j.rewrite_log(dir))
            .map_err(|e| refuse(format!("`--out`: cannot write into {shown}: {e:#}")))?;
        for d in damage.iter().filter(|d| d.chunk.is_some()) {
            // A damaged chunk's file is vibromap's own and no longer named by the log.
            let _ = std::fs::remove_file(dir.join(&d.file));
        }
    }
    Ok(Some(j))
}

/// `--resume --repair` on a directory whose journal is missing (with chunk files beside it) or
/// unusable: a journal rebuilt from the chunk files that verify against `study`, saved, and a
/// report of what was recovered. Refused when no chunk file verifies and some were written for
/// another study, so that a wrong study file does not overwrite another study's chunks.
fn rebuild_journal(
    a: &Want,
    study: &Study,
    why: &str,
    note: &mut dyn FnMut(&str),
) -> Result<Journal, Refusal> {
    let dir = a.dir;
    let len = study.len();
    let instances = a.shard.map_or(len, |s| s.count(len));
    let r = recover(dir, study, a.shard, instances, a.chunk_size);
    if r.recovered == 0 && r.foreign {
        return Err(refuse(format!(
            "`--repair`: {why}, and none of the {} chunk files in {} belongs to this study ({}); rerun with that study's own file and --shard, or use --force to start over",
            r.files,
            dir.display(),
            r.rejected
                .first()
                .map(|(f, w)| format!("{f}: {w}"))
                .unwrap_or_default()
        )));
    }
    let mut j = r.journal;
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
    note(&msg);
    // The log first: a header without it would lose the recovered chunks again.
    j.rewrite_log(dir).and_then(|_| j.save(dir)).map_err(|e| {
        refuse(format!(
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
    let lost = j.instances_in(damage);
    let fix = if lost > 0 {
        format!("rerun with --resume --repair to compute those {lost} instances again and keep the other {}", j.instances_done() - lost)
    } else if damage.len() == 1 {
        "rerun with --resume --repair to assemble it again from the chunks (nothing needs computing)".to_string()
    } else {
        "rerun with --resume --repair to assemble them again from the chunks (nothing needs computing)".to_string()
    };
    format!("`--resume`: {} holds damaged files: {}; nothing was changed; {fix}, or use --force to start over", dir.display(), list.join(", "))
}

/// Create the journal and the chunk directory of a fresh study; failures here mean `--out`
/// cannot be written.
pub(crate) fn start_directory(dir: &Path, j: &mut Journal) -> Result<(), Refusal> {
    let cannot = |e: &dyn std::fmt::Display| {
        refuse(format!("`--out`: cannot write into {}: {e}", dir.display()))
    };
    // The journal first: a kill right after it leaves a directory that `--resume` continues,
    // where a kill after creating chunks/ alone would leave outputs without a journal.
    j.save(dir).map_err(|e| cannot(&format!("{e:#}")))?;
    ensure_chunk_dir(dir).map_err(|e| cannot(&e))
}

/// chunks/ exists (and its creation is durable) before the first chunk is written into it.
pub(crate) fn ensure_chunk_dir(dir: &Path) -> std::io::Result<()> {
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

/// A failed write into the output directory, in words: whether the disk is full (the errno of the
/// first I/O error in `e`'s chain), what is saved (`done` of `total` instances) and how to go on
/// (`resume_cmd`, the command that continues the run). A refusal: the user can fix it.
pub fn write_failure(
    e: &anyhow::Error,
    dir: &Path,
    done: usize,
    total: usize,
    resume_cmd: &str,
) -> Refusal {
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
    refuse(format!(
        "`--out`: cannot write into {}: {why} ({e:#}); {} of {} instances are saved there; {fix} and resume with `{resume_cmd}`",
        dir.display(),
        done,
        total
    ))
}
