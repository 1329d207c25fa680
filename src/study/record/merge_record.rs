//! `merge.json`, the record `vibromap merge` writes beside its outputs in place of a journal.

use super::sums::{check_file, verify_outputs, Damage, FileSum, OutputSum};
use crate::output::fs::write_atomic;
use crate::study::Refusal;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The format of `merge.json`.
pub const MERGE_FORMAT: u32 = 1;

/// The record `vibromap merge` writes beside its outputs (a merged directory has no journal):
/// which study, from which shards, and the sum of every file it wrote, so that a later merge
/// knows its own files and `lookup` can verify results.csv.
pub const MERGE_FILE: &str = "merge.json";

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MergeRecord {
    pub format: u32,
    pub program: String,
    pub version: String,
    pub fingerprint: String,
    pub study: String,
    pub instances: usize,
    pub shards: Vec<String>,
    pub results: FileSum,
    pub outputs: Vec<OutputSum>,
}

impl MergeRecord {
    /// The record in `dir`, `Ok(None)` when there is none, `Err` when it is unreadable.
    pub fn load(dir: &Path) -> Result<Option<MergeRecord>, Refusal> {
        let path = dir.join(MERGE_FILE);
        match std::fs::read(&path) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(Refusal(format!("cannot read {}: {e}", path.display()))),
            Ok(b) => serde_json::from_slice(&b)
                .map(Some)
                .map_err(|e| Refusal(format!("{} is damaged ({e})", path.display()))),
        }
    }

    pub fn save(&self, dir: &Path) -> anyhow::Result<()> {
        write_atomic(
            &dir.join(MERGE_FILE),
            serde_json::to_string_pretty(self)?.as_bytes(),
        )
        .map_err(Into::into)
    }

    /// Every file the record vouches for that is missing or fails its checksum.
    pub fn verify(&self, dir: &Path) -> Vec<Damage> {
        let mut out = Vec::new();
        if let Some(what) = check_file(&dir.join("results.csv"), &self.results) {
            out.push(Damage {
                file: "results.csv".into(),
                what,
                chunk: None,
            });
        }
        out.extend(verify_outputs(dir, &self.outputs));
        for d in &mut out {
            d.what = d.what.replace("the journal", MERGE_FILE);
        }
        out
    }
}
