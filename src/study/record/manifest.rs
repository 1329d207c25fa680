//! `manifest.json`, the record of how a run's rows came to be: the schema ([`Manifest`],
//! [`ShardRecord`]), written by the final write phase (`study::finish::write_outputs`, shared by
//! `study` and `merge`) and read back typed ([`Manifest::load`]) by every command that looks at a finished run
//! (`compare`, `lookup`). The field order is the file's: changing it changes every manifest.

use crate::engine::gpu::AdapterInfo;
use crate::study::compute::run::EngineInfo;
use crate::study::definition::shard::ShardSpec;
use crate::study::record::journal::Session;
use crate::study::Refusal;
use crate::study::Study;

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// The name of the manifest in an output directory.
pub const MANIFEST_FILE: &str = "manifest.json";

/// The manifest written next to the results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub program: String,
    pub version: String,
    pub study: Study,
    pub instances: usize,
    pub engine: EngineInfo,
    /// Compute time summed over chunks (and shards): what the rows cost, whatever the
    /// interruptions.
    pub wall_time_s: f64,
    pub instance_steps: u64,
    pub instance_steps_per_s: f64,
    /// Rows per status name (`ok`, `unsettled`, `diverged`), in the order of the names.
    pub status_counts: BTreeMap<String, usize>,
    pub files: Vec<String>,
    /// Set when this directory holds one shard of the study.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<ShardSpec>,
    /// Each invocation that worked on this directory and its engine.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sessions: Vec<Session>,
    /// Set by `vibromap merge`: the shards combined.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub shards: Vec<ShardRecord>,
    /// The GPU adapter (name, driver, device type) the last invocation ran on; absent for a run
    /// on the CPU and for a merge (each shard's sessions name their engines).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adapter: Option<AdapterInfo>,
}

/// One shard as the merged manifest records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    /// The GPU adapter that computed this invocation's chunks, if any.
    pub adapter: Option<AdapterInfo>,
}

impl Manifest {
    /// The study recorded in `dir`'s manifest (all `lookup` needs of it: a manifest written by
    /// hand or by another tool may hold only `study`). `Ok(None)` when there is no manifest.
    pub fn load_study(dir: &Path) -> Result<Option<Study>, Refusal> {
        #[derive(Deserialize)]
        struct StudyOnly {
            study: Study,
        }
        let path = dir.join(MANIFEST_FILE);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(Refusal(format!("cannot read {}: {e}", path.display()))),
        };
        let study = serde_json::from_str::<StudyOnly>(&text)
            .map(|m| m.study)
            .map_err(|e| {
                format!(
                    "{}: `study` is not a study this vibromap reads: {e}",
                    path.display()
                )
            })?;
        study.validate().map_err(|e| {
            format!(
                "{}: `study` is not a valid study ({e}): it was edited or damaged",
                path.display()
            )
        })?;
        Ok(Some(study))
    }

    /// The manifest of `dir` (a study's or a merge's output directory): `Ok(None)` when there is
    /// none, an error naming the file when it cannot be read as one.
    pub fn load(dir: &Path) -> Result<Option<Manifest>, Refusal> {
        let path = dir.join(MANIFEST_FILE);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(Refusal(format!("cannot read {}: {e}", path.display()))),
        };
        let m: Manifest = serde_json::from_str(&text).map_err(|e| {
            format!(
                "{}: not a manifest this vibromap reads: {e}",
                path.display()
            )
        })?;
        m.study.validate().map_err(|e| {
            format!(
                "{}: `study` is not a valid study ({e}): it was edited or damaged",
                path.display()
            )
        })?;
        Ok(Some(m))
    }
}
