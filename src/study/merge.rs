//! Merging the shard directories of one study (`vibromap study --shard K/N`) into the outputs a
//! single run would have written: the checks that the shards belong to one study and program
//! version, are finished and intact (`load_shards`), that they cover the grid exactly once
//! (`coverage`), the policy for an occupied `--out` (this same merge intact: nothing to do;
//! `force`: vibromap's own files replaced), and the write (`write_outputs`, then `merge.json`
//! with the files' sums). Every refusal is a [`Refusal`] whose message says what to do. The
//! coverage is decided from the shards' specifications alone, and the rows are streamed from the
//! shards' chunk files in grid order (`ShardRows`), so a merge of any size runs in bounded
//! memory.

use crate::output::own;
use crate::output::results::ResultRow;
use crate::study::definition::shard::ShardSpec;
use crate::study::finish::write_outputs;
use crate::study::record::journal::{Journal, JOURNAL_FILE};
use crate::study::record::manifest::{RunRecord, ShardRecord};
use crate::study::record::merge_record::{MergeRecord, MERGE_FILE, MERGE_FORMAT};
use crate::study::Refusal;
use std::path::{Path, PathBuf};

/// One shard directory and its journal, checked.
pub struct Shard {
    pub dir: PathBuf,
    pub journal: Journal,
}

/// What a merge did.
#[derive(Debug, Clone, PartialEq)]
pub enum Merged {
    /// `--out` already holds this same merge, intact.
    NothingToDo { study: String, instances: usize },
    /// The outputs were written; `files` relative to `--out`.
    Written {
        shards: usize,
        study: String,
        instances: usize,
        files: Vec<String>,
    },
}

fn refuse(msg: String) -> Refusal {
    Refusal(msg)
}

/// Merge the shards in `dirs` into `out`; `force` replaces vibromap's own files there.
pub fn merge(
    dirs: &[PathBuf],
    out: &Path,
    force: bool,
    derived: crate::study::dir::Derived,
) -> Result<Merged, Refusal> {
    let shards = load_shards(dirs)?;
    let instances = coverage(&shards)?;
    let study = &shards[0].journal.study;
    if let Some(done) = prepare_out(out, &shards, instances, force, derived)? {
        return Ok(done);
    }
    let files = write(out, &shards, instances)?;
    Ok(Merged::Written {
        shards: shards.len(),
        study: study.name.clone(),
        instances,
        files,
    })
}

/// Load each directory's journal and check that it is a finished, intact shard computed by this
/// version, of the same study as the first.
pub fn load_shards(dirs: &[PathBuf]) -> Result<Vec<Shard>, Refusal> {
    let mut shards: Vec<Shard> = Vec::new();
    for d in dirs {
        let shown = d.display();
        if !d.is_dir() {
            return Err(refuse(format!(
                "{shown} is not a directory: give the `--out` directories of the shards"
            )));
        }
        let j = Journal::load(d)
            .map_err(|e| refuse(format!("{shown}: {e}")))?
            .ok_or_else(|| {
                refuse(format!(
                    "{shown} holds no {JOURNAL_FILE}: not the output directory of `vibromap study`"
                ))
            })?;
        let name = j
            .shard
            .map(|s| format!("shard {s}"))
            .unwrap_or_else(|| "the whole study".into());
        if !(j.all_chunks_done() && j.results.is_some()) {
            return Err(refuse(format!(
                "{shown} ({name}) is not finished: {} of {} instances done; finish it with `vibromap study STUDY --out {shown}{} --resume`",
                j.instances_done(),
                j.instances,
                j.shard.map(|s| format!(" --shard {s}")).unwrap_or_default()
            )));
        }
        if let Some(d0) = j.verify(d).first() {
            return Err(refuse(format!(
                "{shown} ({name}): {}/{} does not match its journal ({}); repair it with `vibromap study STUDY --out {shown}{} --resume --repair`",
                shown,
                d0.file,
                d0.what,
                j.shard.map(|s| format!(" --shard {s}")).unwrap_or_default()
            )));
        }
        if j.version != env!("CARGO_PKG_VERSION") {
            return Err(refuse(format!(
                "{shown} was computed by vibromap {}, this is {}; merge it with that version",
                j.version,
                env!("CARGO_PKG_VERSION")
            )));
        }
        if let Some(first) = shards.first() {
            let j1 = &first.journal;
            if j.fingerprint != j1.fingerprint {
                return Err(refuse(format!(
                    "{shown} holds study `{}` and {} holds study `{}`, which differ (fingerprints {} and {}); merge shards of one study only",
                    j.study.name,
                    first.dir.display(),
                    j1.study.name,
                    j.fingerprint,
                    j1.fingerprint
                )));
            }
        }
        shards.push(Shard {
            dir: d.clone(),
            journal: j,
        });
    }
    Ok(shards)
}

/// Which shard owns each grid index, from the shards' specifications alone: every index of the
/// study exactly once, or a refusal naming the overlap or the gap. Returns the instance count.
pub fn coverage(shards: &[Shard]) -> Result<usize, Refusal> {
    let len = shards[0].journal.study.len();
    let owns = |s: &Shard, i: usize| s.journal.shard.is_none_or(|spec| spec.owns(i));
    let mut gaps = 0usize;
    let mut first_gaps: Vec<usize> = Vec::new();
    for i in 0..len {
        let mut owner: Option<usize> = None;
        for (k, s) in shards.iter().enumerate() {
            if !owns(s, i) {
                continue;
            }
            if let Some(o) = owner {
                return Err(refuse(format!(
                    "{} and {} overlap: both hold instance {i} (shards {} and {}); give each shard once",
                    shards[o].dir.display(),
                    s.dir.display(),
                    describe(&shards[o].journal),
                    describe(&s.journal)
                ))
                );
            }
            owner = Some(k);
        }
        if owner.is_none() {
            gaps += 1;
            if first_gaps.len() < 5 {
                first_gaps.push(i);
            }
        }
    }
    if gaps > 0 {
        let n = shards.iter().find_map(|s| s.journal.shard.map(|s| s.n));
        let missing_shards: Vec<String> = match n {
            Some(n) => (1..=n)
                .filter(|k| {
                    !shards
                        .iter()
                        .any(|s| s.journal.shard.map(|s| s.k) == Some(*k))
                })
                .map(|k| format!("{k}/{n}"))
                .collect(),
            None => vec![],
        };
        let first: Vec<String> = first_gaps.iter().map(|i| i.to_string()).collect();
        return Err(refuse(format!(
            "the shards leave a gap: {gaps} of {len} instances are in no directory given (indices {}{}){}",
            first.join(", "),
            if gaps > 5 { ", …" } else { "" },
            if missing_shards.is_empty() {
                String::new()
            } else {
                format!("; missing shard(s) {}", missing_shards.join(", "))
            }
        ))
        );
    }
    Ok(len)
}

/// The shards' rows in grid order, one chunk of each shard in memory at a time, each row checked
/// against the study's instance of its index.
struct ShardRows<'a> {
    shards: &'a [Shard],
    /// Per shard: its next chunk and the rows left of the current one (reversed, to pop).
    cursors: Vec<(usize, Vec<ResultRow>)>,
}

impl<'a> ShardRows<'a> {
    fn new(shards: &'a [Shard]) -> Self {
        ShardRows {
            shards,
            cursors: shards.iter().map(|_| (0, Vec::new())).collect(),
        }
    }

    /// The row of grid index `i`, from the shard that owns it.
    fn row(&mut self, i: usize) -> anyhow::Result<ResultRow> {
        let k = self
            .shards
            .iter()
            .position(|s| s.journal.shard.is_none_or(|spec| spec.owns(i)))
            .expect("coverage checked");
        let shard = &self.shards[k];
        let (next, rows) = &mut self.cursors[k];
        if rows.is_empty() {
            let c = shard.journal.chunks.get(*next).ok_or_else(|| {
                anyhow::anyhow!(
                    "{}: its chunks end before instance {i}",
                    shard.dir.display()
                )
            })?;
            *rows = shard.journal.read_chunk(&shard.dir, c)?;
            rows.reverse();
            *next += 1;
        }
        let r = rows.pop().expect("a chunk has rows");
        let inst = shard.journal.study.instance(i);
        anyhow::ensure!(
            r.index == i
                && (r.omega_ss, r.feed_mass, r.eccentricity, r.replica)
                    == (
                        inst.omega_ss,
                        inst.feed_mass,
                        inst.eccentricity,
                        inst.replica
                    ),
            "{}: row {} does not match the study's instance {i} (edited by hand?)",
            shard.dir.display(),
            r.index
        );
        Ok(r)
    }
}

/// Rows per batch handed to the write phase.
const MERGE_BATCH: usize = 4096;

/// Make `out` ready for the merge: created, not a study's own directory, cleared under `force`
/// or else free of outputs other than this same merge, and swept of a killed run's temporaries.
/// `Some(NothingToDo)` when it already holds this merge, intact.
fn prepare_out(
    out: &Path,
    shards: &[Shard],
    instances: usize,
    force: bool,
    derived: crate::study::dir::Derived,
) -> Result<Option<Merged>, Refusal> {
    if out.join(JOURNAL_FILE).exists() {
        return Err(refuse(format!(
            "`--out`: {} holds a study's journal; merge into a directory of its own",
            out.display()
        )));
    }
    own::claim(out, own::OutputKind::Merge)?;
    std::fs::create_dir_all(out)
        .map_err(|e| refuse(format!("`--out`: cannot create {}: {e}", out.display())))?;
    if out.join(JOURNAL_FILE).exists() {
        return Err(refuse(format!(
            "`--out`: {} holds a study's journal; merge into a directory of its own",
            out.display()
        )));
    }
    let j = &shards[0].journal;
    if force {
        crate::study::dir::clear_with_derived(out, derived).map_err(|e| {
            refuse(format!(
                "`--force`: cannot clear {}: {e}; make it writable, or choose another --out",
                out.display()
            ))
        })?;
    } else if occupied(out, &j.fingerprint, &j.study.name)? {
        return Ok(Some(Merged::NothingToDo {
            study: j.study.name.clone(),
            instances,
        }));
    }
    crate::study::finish::OUTPUTS.sweep(out).map_err(|e| {
        refuse(format!(
            "`--out`: cannot remove leftover temporary files in {}: {e}",
            out.display()
        ))
    })?;
    Ok(None)
}

/// Write results.csv, points.csv, manifest.json and the plots, then merge.json; returns the
/// files written, relative to `out`.
fn write(out: &Path, shards: &[Shard], instances: usize) -> Result<Vec<String>, Refusal> {
    let first = &shards[0];
    let study = &first.journal.study;
    let records: Vec<ShardRecord> = shards
        .iter()
        .map(|s| ShardRecord {
            dir: s.dir.display().to_string(),
            shard: s.journal.shard.unwrap_or(ShardSpec { k: 1, n: 1 }),
            instances: s.journal.instances,
            wall_time_s: s.journal.wall_s(),
            sessions: s.journal.sessions.clone(),
        })
        .collect();
    // `Journal::load` refuses a finished journal without sessions; this names the file rather
    // than panic should one get through.
    let engine = match first.journal.sessions.last() {
        Some(s) => s.engine.clone(),
        None => {
            return Err(refuse(format!(
                "{}: {}/{JOURNAL_FILE} has `sessions: []`: it was edited or damaged",
                first.dir.display(),
                first.dir.display()
            )))
        }
    };
    let record = RunRecord {
        engine,
        wall_time_s: records.iter().map(|r| r.wall_time_s).sum(),
        shard: None,
        sessions: Vec::new(),
        shards: records,
        adapter: None,
    };
    let cannot = |e: anyhow::Error| {
        refuse(format!(
            "`--out`: cannot write into {}: {e:#}",
            out.display()
        ))
    };
    let mut source = |sink: &mut dyn FnMut(Vec<ResultRow>) -> anyhow::Result<()>| {
        let mut rows = ShardRows::new(shards);
        let mut batch = Vec::with_capacity(MERGE_BATCH);
        for i in 0..instances {
            batch.push(rows.row(i)?);
            if batch.len() == MERGE_BATCH {
                sink(std::mem::take(&mut batch))?;
            }
        }
        if !batch.is_empty() {
            sink(batch)?;
        }
        Ok(())
    };
    let written = write_outputs(out, study, &mut source, record, &|| false).map_err(cannot)?;
    MergeRecord {
        format: MERGE_FORMAT,
        program: "vibromap".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        fingerprint: first.journal.fingerprint.clone(),
        study: study.name.clone(),
        instances,
        shards: shards.iter().map(|s| s.dir.display().to_string()).collect(),
        results: written.results,
        outputs: written.outputs,
    }
    .save(out)
    .map_err(cannot)?;
    Ok(written.files)
}

/// Whether `out` may take the merge: `Ok(false)` when it holds no outputs, `Ok(true)` ("nothing
/// to do") when it holds this same merge, intact; a refusal otherwise.
fn occupied(out: &Path, fingerprint: &str, name: &str) -> Result<bool, Refusal> {
    let shown = out.display();
    let record = MergeRecord::load(out);
    if let Ok(Some(r)) = &record {
        if r.fingerprint == fingerprint {
            let damage = r.verify(out);
            if damage.is_empty() {
                return Ok(true);
            }
            let list: Vec<String> = damage
                .iter()
                .map(|d| format!("{} ({})", d.file, d.what))
                .collect();
            return Err(refuse(format!(
                "`--out`: {shown} already holds the merge of study `{name}`, with damaged files: {}; use --force to merge it again",
                list.join(", ")
            )));
        }
        return Err(refuse(format!(
            "`--out`: {shown} already holds the merge of another study (study `{}`, {} instances); use --force to replace vibromap's files there (other files stay), or choose another --out",
            r.study, r.instances
        )));
    }
    if let Err(e) = &record {
        return Err(refuse(format!(
            "`--out`: {e}; use --force to replace vibromap's files in {shown}, or choose another --out"
        )));
    }
    let mut found: Vec<String> = ["results.csv", "points.csv", "manifest.json", MERGE_FILE]
        .iter()
        .filter(|f| out.join(f).exists())
        .map(|f| f.to_string())
        .collect();
    if let Ok(rd) = std::fs::read_dir(out.join("plots")) {
        let mut plots: Vec<String> = rd
            .filter_map(|e| e.ok())
            .filter_map(|e| e.file_name().to_str().map(str::to_string))
            .filter(|n| crate::study::figures::plots::is_study_plot(n))
            .map(|n| format!("plots/{n}"))
            .collect();
        plots.sort();
        found.extend(plots);
    }
    if found.is_empty() {
        return Ok(false);
    }
    // A merge killed before its record leaves its manifest: the same study's is this merge's
    // own unfinished output, which the merge writes again from the shards.
    if let Ok(Some(s)) = crate::study::record::manifest::Manifest::load_study(out) {
        if crate::study::record::journal::fingerprint(&s) == fingerprint {
            eprintln!(
                "merge: {shown} holds an unfinished merge of study `{name}` (no {MERGE_FILE}: killed while writing?); writing it again"
            );
            return Ok(false);
        }
    }
    Err(refuse(format!(
        "`--out`: {shown} already holds {} but no {MERGE_FILE} (a merge killed before its manifest, or files from elsewhere), so nothing says they are this merge's; use --force to replace them, or choose another --out",
        found.join(", ")
    )))
}

fn describe(j: &Journal) -> String {
    j.shard
        .map(|s| s.to_string())
        .unwrap_or_else(|| "(whole study)".into())
}
