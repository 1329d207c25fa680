//! Whether a directory holds a finished, intact study or merge: its results.csv and outputs
//! against the journal's (or merge.json's) sizes and SHA-256, and the study its manifest names.
//! What `lookup`, `designs` and `plot` check before they read a map.

use crate::study::record::journal::Journal;
use crate::study::Refusal;

use crate::study::record::merge_record::MergeRecord;
use crate::study::Study;
use std::path::Path;

/// The study of a finished study or merge directory `dir`, once its results.csv is verified
/// ([`finished_map`]); `purpose` says in the refusal what is not done with a damaged directory.
pub fn finished_study(dir: &Path, purpose: &str) -> Result<Study, Refusal> {
    let csv = dir.join("results.csv");
    if !csv.is_file() {
        return Err(Refusal(format!(
            "`DIR`: {} has no results.csv; give the output directory of a finished `vibromap study` or `vibromap merge`",
            dir.display()
        )));
    }
    finished_map(&csv, dir, purpose)?;
    match crate::study::record::manifest::Manifest::load_study(dir) {
        Ok(Some(s)) => Ok(s),
        Ok(None) => Err(Refusal(format!(
            "`DIR`: {} has no manifest.json, so the study behind its results is unknown",
            dir.display()
        ))),
        Err(e) => Err(e),
    }
}

/// A control law drives a machine (and a design table or figure informs one), so the map it is
/// built from must be the one computed: when `csv` is the results.csv of a study directory (its
/// journal) or of a merge (merge.json), its size and SHA-256 must be the ones recorded, and the
/// study must be finished. A results.csv with no such record beside it is taken as given (it may
/// come from elsewhere, with `lookup --study`).
pub fn finished_map(csv: &Path, dir: &Path, purpose: &str) -> Result<(), Refusal> {
    if csv.file_name().is_none_or(|n| n != "results.csv") {
        return Ok(());
    }
    let shown = dir.display();
    let named = |file: &str| {
        if dir.as_os_str().is_empty() {
            file.to_string()
        } else {
            format!("{shown}/{file}")
        }
    };
    match Journal::load(dir) {
        Err(e) => {
            return Err(Refusal(format!(
                "`INPUT`: {e}, so {} cannot be verified; repair the study with `vibromap study STUDY --out {shown} --resume --repair`",
                named("results.csv")
            )))
        }
        Ok(Some(j)) => {
            let shard = j.shard.map(|s| format!(" --shard {s}")).unwrap_or_default();
            if j.results.is_none() {
                return Err(Refusal(format!(
                    "`INPUT`: {shown} holds an unfinished study ({} of {} instances done); finish it with `vibromap study STUDY --out {shown}{shard} --resume`",
                    j.instances_done(),
                    j.instances
                )));
            }
            let damage = crate::study::record::sums::damage_but_the_page(j.verify(dir));
            if let Some(d) = damage.iter().find(|d| d.file == "results.csv" || d.file == "manifest.json").or(damage.first()) {
                return Err(Refusal(format!(
                    "`INPUT`: {} ({}) does not match the study's journal, so {purpose}; repair it with `vibromap study STUDY --out {shown}{shard} --resume --repair`",
                    named(&d.file),
                    d.what
                )));
            }
        }
        Ok(None) => match MergeRecord::load(dir) {
            Err(e) => {
                return Err(Refusal(format!(
                    "`INPUT`: {e}, so {} cannot be verified; merge the shards again with `vibromap merge SHARDS… --out {shown} --force`",
                    named("results.csv")
                )))
            }
            Ok(Some(r)) => {
                if let Some(d) = crate::study::record::sums::damage_but_the_page(r.verify(dir)).first() {
                    return Err(Refusal(format!(
                        "`INPUT`: {} ({}) does not match the merge record, so {purpose}; merge the shards again with `vibromap merge SHARDS… --out {shown} --force`",
                        named(&d.file),
                        d.what
                    )));
                }
            }
            Ok(None) => {
                // No record, but vibromap's own files beside results.csv: the record was
                // deleted (or a merge was killed before writing it), and an edited table would
                // pass unseen. Only a results.csv that stands alone is taken as given.
                let has_chunks = crate::study::record::chunks::has_chunk_files(dir);
                if has_chunks || dir.join(crate::study::record::journal::JOURNAL_LOG).exists() {
                    return Err(Refusal(format!(
                        "`INPUT`: {shown} holds a study's chunk files but no journal.json, so {} cannot be verified and {purpose}; rebuild the journal from the chunks with `vibromap study STUDY --out {shown} --resume --repair`",
                        named("results.csv")
                    )));
                }
                // A manifest vibromap wrote (not one written by hand, holding only `study`).
                let written_by_vibromap = std::fs::read(dir.join(crate::study::record::manifest::MANIFEST_FILE))
                    .ok()
                    .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
                    .is_some_and(|v| v.get("program").is_some_and(|p| p == "vibromap"));
                if written_by_vibromap {
                    return Err(Refusal(format!(
                        "`INPUT`: {shown} holds a manifest.json but neither journal.json nor merge.json (a merge stopped before its record, or a record deleted), so {} cannot be verified and {purpose}; merge the shards again with `vibromap merge SHARDS… --out {shown} --force`, or run the study again",
                        named("results.csv")
                    )));
                }
            }
        },
    }
    Ok(())
}
