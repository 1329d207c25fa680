//! `vibromap merge`: combine the shard directories of one study (`vibromap study --shard K/N`)
//! into the results.csv, points.csv, manifest.json and plots a single run would have written,
//! after checking that the shards belong to one study and program version, are finished and
//! intact, and cover the grid exactly once.
//!
//! `--out` is refused when it already holds outputs, unless they are this same merge, intact
//! (nothing to do), or `--force` is given, which replaces only vibromap's own files there (see
//! `output::own`). The merge records its files and their sums in `merge.json`.

use super::usage;
use crate::output::own;
use crate::output::results::ResultRow;
use crate::study::journal::{Journal, MergeRecord, JOURNAL_FILE, JOURNAL_FORMAT, MERGE_FILE};
use crate::study::manifest::{write_outputs, RunRecord, ShardRecord};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Shard directories (the `--out` of each `vibromap study --shard K/N`).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Where the merged results go (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace the outputs already in `--out` (vibromap's own files only: results.csv,
    /// points.csv, manifest.json, merge.json, the study plots); other files stay.
    #[arg(long)]
    pub force: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let mut shards: Vec<(PathBuf, Journal)> = Vec::new();
    for d in &a.dirs {
        let shown = d.display();
        if !d.is_dir() {
            return Err(usage(format!(
                "{shown} is not a directory: give the `--out` directories of the shards"
            )));
        }
        let j = Journal::load(d)
            .map_err(|e| usage(format!("{shown}: {e}")))?
            .ok_or_else(|| {
                usage(format!(
                    "{shown} holds no {JOURNAL_FILE}: not the output directory of `vibromap study`"
                ))
            })?;
        let name = j
            .shard
            .map(|s| format!("shard {s}"))
            .unwrap_or_else(|| "the whole study".into());
        if !(j.all_chunks_done() && j.results.is_some()) {
            return Err(usage(format!(
                "{shown} ({name}) is not finished: {} of {} instances done; finish it with `vibromap study STUDY --out {shown}{} --resume`",
                j.instances_done(),
                j.instances,
                j.shard.map(|s| format!(" --shard {s}")).unwrap_or_default()
            )));
        }
        if let Some(d0) = j.verify(d).first() {
            return Err(usage(format!(
                "{shown} ({name}): {}/{} is {}; repair it with `vibromap study STUDY --out {shown}{} --resume --repair`",
                shown,
                d0.file,
                d0.what,
                j.shard.map(|s| format!(" --shard {s}")).unwrap_or_default()
            )));
        }
        if j.version != env!("CARGO_PKG_VERSION") {
            return Err(usage(format!(
                "{shown} was computed by vibromap {}, this is {}; merge it with that version",
                j.version,
                env!("CARGO_PKG_VERSION")
            )));
        }
        if let Some((d1, j1)) = shards.first() {
            if j.fingerprint != j1.fingerprint {
                return Err(usage(format!(
                    "{shown} holds study `{}` and {} holds study `{}`, which differ (fingerprints {} and {}); merge shards of one study only",
                    j.study.name,
                    d1.display(),
                    j1.study.name,
                    j.fingerprint,
                    j1.fingerprint
                )));
            }
        }
        shards.push((d.clone(), j));
    }
    let study = shards[0].1.study.clone();
    let expected = study.instances();

    // Exactly once: every grid index from exactly one directory.
    let mut owner: Vec<Option<usize>> = vec![None; expected.len()];
    let mut rows: Vec<ResultRow> = Vec::with_capacity(expected.len());
    for (s, (d, j)) in shards.iter().enumerate() {
        for r in j.read_rows(d)? {
            let Some(inst) = expected.get(r.index) else {
                return Err(usage(format!(
                    "{}: row index {} is outside the study's {} instances",
                    d.display(),
                    r.index,
                    expected.len()
                )));
            };
            if (r.omega_ss, r.feed_mass, r.eccentricity, r.replica)
                != (
                    inst.omega_ss,
                    inst.feed_mass,
                    inst.eccentricity,
                    inst.replica,
                )
            {
                return Err(usage(format!(
                    "{}: row {} does not match the study's instance {} (edited by hand?)",
                    d.display(),
                    r.index,
                    r.index
                )));
            }
            if let Some(o) = owner[r.index] {
                return Err(usage(format!(
                    "{} and {} overlap: both hold instance {} (shards {} and {}); give each shard once",
                    shards[o].0.display(),
                    d.display(),
                    r.index,
                    describe(&shards[o].1),
                    describe(j)
                )));
            }
            owner[r.index] = Some(s);
            rows.push(r);
        }
    }
    let gaps: Vec<usize> = owner
        .iter()
        .enumerate()
        .filter(|(_, o)| o.is_none())
        .map(|(i, _)| i)
        .collect();
    if !gaps.is_empty() {
        let n = shards.iter().find_map(|(_, j)| j.shard.map(|s| s.n));
        let missing_shards: Vec<String> = match n {
            Some(n) => (1..=n)
                .filter(|k| !shards.iter().any(|(_, j)| j.shard.map(|s| s.k) == Some(*k)))
                .map(|k| format!("{k}/{n}"))
                .collect(),
            None => vec![],
        };
        let first: Vec<String> = gaps.iter().take(5).map(|i| i.to_string()).collect();
        return Err(usage(format!(
            "the shards leave a gap: {} of {} instances are in no directory given (indices {}{}){}",
            gaps.len(),
            expected.len(),
            first.join(", "),
            if gaps.len() > 5 { ", …" } else { "" },
            if missing_shards.is_empty() {
                String::new()
            } else {
                format!("; missing shard(s) {}", missing_shards.join(", "))
            }
        )));
    }
    rows.sort_by_key(|r| r.index);

    std::fs::create_dir_all(&a.out)
        .map_err(|e| usage(format!("`--out`: cannot create {}: {e}", a.out.display())))?;
    if a.out.join(JOURNAL_FILE).exists() {
        return Err(usage(format!(
            "`--out`: {} holds a study's journal; merge into a directory of its own",
            a.out.display()
        )));
    }
    let fingerprint = shards[0].1.fingerprint.clone();
    let dirs: Vec<String> = shards
        .iter()
        .map(|(d, _)| d.display().to_string())
        .collect();
    if a.force {
        own::clear_study_outputs(&a.out)
            .map_err(|e| usage(format!("`--force`: cannot clear {}: {e}", a.out.display())))?;
    } else if let Some(msg) = occupied(&a.out, &fingerprint, &study.name, rows.len())? {
        return msg;
    }
    own::sweep_leftovers(&a.out).map_err(|e| {
        usage(format!(
            "`--out`: cannot remove leftover temporary files in {}: {e}",
            a.out.display()
        ))
    })?;
    let records: Vec<ShardRecord> = shards
        .iter()
        .map(|(d, j)| ShardRecord {
            dir: d.display().to_string(),
            shard: j
                .shard
                .unwrap_or(crate::study::shard::ShardSpec { k: 1, n: 1 }),
            instances: j.instances,
            wall_time_s: j.chunks.iter().map(|c| c.wall_s).sum(),
            sessions: j.sessions.clone(),
        })
        .collect();
    // `Journal::load` refuses a finished journal without sessions; this names the file rather
    // than panic should one get through.
    let engine = match shards[0].1.sessions.last() {
        Some(s) => s.engine.clone(),
        None => {
            return Err(usage(format!(
                "{}: {}/{JOURNAL_FILE} has `sessions: []`: it was edited or damaged",
                shards[0].0.display(),
                shards[0].0.display()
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
        usage(format!(
            "`--out`: cannot write into {}: {e:#}",
            a.out.display()
        ))
    };
    let (files, results, outputs) =
        write_outputs(&a.out, &study, &rows, record, &|| false).map_err(cannot)?;
    MergeRecord {
        format: JOURNAL_FORMAT,
        program: "vibromap".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        fingerprint,
        study: study.name.clone(),
        instances: rows.len(),
        shards: dirs,
        results,
        outputs,
    }
    .save(&a.out)
    .map_err(cannot)?;
    eprintln!(
        "merged {} shard(s) of study `{}`: {} instances",
        shards.len(),
        study.name,
        rows.len()
    );
    for f in files {
        println!("{}", a.out.join(f).display());
    }
    Ok(())
}

/// Whether `out` may take the merge: `Ok(None)` when it holds no outputs; `Ok(Some(Ok(())))`
/// ("nothing to do") when it holds this same merge, intact; `Ok(Some(Err(refusal)))` otherwise.
fn occupied(
    out: &std::path::Path,
    fingerprint: &str,
    name: &str,
    instances: usize,
) -> anyhow::Result<Option<anyhow::Result<()>>> {
    let shown = out.display();
    let record = MergeRecord::load(out);
    if let Ok(Some(r)) = &record {
        if r.fingerprint == fingerprint {
            let damage = r.verify(out);
            if damage.is_empty() {
                eprintln!("nothing to do: {shown} holds the merge of study `{name}` ({instances} instances), intact; --force merges again");
                return Ok(Some(Ok(())));
            }
            let list: Vec<String> = damage
                .iter()
                .map(|d| format!("{} ({})", d.file, d.what))
                .collect();
            return Ok(Some(Err(usage(format!(
                "`--out`: {shown} already holds the merge of study `{name}`, with damaged files: {}; use --force to merge it again",
                list.join(", ")
            )))));
        }
        return Ok(Some(Err(usage(format!(
            "`--out`: {shown} already holds the merge of another study (study `{}`, {} instances); use --force to replace vibromap's files there (other files stay), or choose another --out",
            r.study, r.instances
        )))));
    }
    if let Err(e) = &record {
        return Ok(Some(Err(usage(format!(
            "`--out`: {e}; use --force to replace vibromap's files in {shown}, or choose another --out"
        )))));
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
            .filter(|n| own::is_study_plot(n))
            .map(|n| format!("plots/{n}"))
            .collect();
        plots.sort();
        found.extend(plots);
    }
    if found.is_empty() {
        return Ok(None);
    }
    Ok(Some(Err(usage(format!(
        "`--out`: {shown} already holds {} (not from a `vibromap merge` of this study: no {MERGE_FILE} vouches for it); use --force to replace it, or choose another --out",
        found.join(", ")
    )))))
}

fn describe(j: &Journal) -> String {
    j.shard
        .map(|s| s.to_string())
        .unwrap_or_else(|| "(whole study)".into())
}
