//! `manifest.json`, the record of how a run's rows came to be: the schema ([`Manifest`],
//! [`ShardRecord`]), written by the final write phase ([`write_outputs`], shared by `study` and
//! `merge`) and read back typed ([`Manifest::load`]) by every command that looks at a finished run
//! (`compare`, `lookup`). The field order is the file's: changing it changes every manifest.

use super::assemble::{assemble, RowSource};
use super::journal::{FileSum, OutputSum, Session};
use super::run::EngineInfo;
use super::shard::ShardSpec;
use super::Study;
use crate::engine::gpu::AdapterInfo;
use crate::output::fs::write_atomic;
use crate::output::own;

use anyhow::Context;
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
    pub fn load_study(dir: &Path) -> Result<Option<Study>, String> {
        #[derive(Deserialize)]
        struct StudyOnly {
            study: Study,
        }
        let path = dir.join(MANIFEST_FILE);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(format!("cannot read {}: {e}", path.display())),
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
    pub fn load(dir: &Path) -> Result<Option<Manifest>, String> {
        let path = dir.join(MANIFEST_FILE);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(format!("cannot read {}: {e}", path.display())),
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

/// Written outputs: the files (relative to the directory), results.csv's sum, the sums of the
/// other files, and the rows per status.
pub struct Written {
    pub files: Vec<String>,
    pub results: FileSum,
    pub outputs: Vec<OutputSum>,
    pub status_counts: BTreeMap<String, usize>,
}

/// results.csv, then (for a whole study, not a shard) points.csv, the designs tables and plots,
/// then manifest.json (last but the report, so its presence means a complete run), all from one
/// pass over `rows` (`study::assemble`) in bounded memory. Every file is put in place atomically;
/// study plots of an earlier run that this one does not draw are removed. `stop()` is asked
/// before each step: when it holds, the phase ends there with an error and every file on disk
/// is complete. Returns the files written, results.csv's sum and the sums of the others.
pub fn write_outputs(
    dir: &Path,
    study: &Study,
    rows: &mut RowSource,
    record: RunRecord,
    stop: &dyn Fn() -> bool,
) -> anyhow::Result<Written> {
    let check = || -> anyhow::Result<()> {
        anyhow::ensure!(!stop(), "interrupted while writing the outputs");
        Ok(())
    };
    let whole = record.shard.is_none();
    let done = assemble(dir, study, whole, rows, stop)?;
    let mut files = vec!["results.csv".to_string()];
    let mut sums = Vec::new();
    if let Some(points) = &done.points {
        files.push("points.csv".into());
        sums.push(OutputSum {
            file: "points.csv".into(),
            sum: points.clone(),
        });
        check()?;
        for (file, bytes) in design_tables(study, &done.metrics)? {
            match bytes {
                Some(bytes) => {
                    write_atomic(&dir.join(file), &bytes)?;
                    files.push(file.into());
                    sums.push(OutputSum {
                        file: file.into(),
                        sum: FileSum::of(&bytes),
                    });
                }
                // A map without bands (no ω axis) leaves no designs table of an earlier run.
                None => match std::fs::remove_file(dir.join(file)) {
                    Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                        return Err(anyhow::Error::new(e)
                            .context(format!("removing the {file} of an earlier run")))
                    }
                    _ => {}
                },
            }
        }
        check()?;
        let plots = super::plots::write(dir, &done.view.study, &done.view.points)
            .context("writing plots")?;
        super::files::PLOTS
            .remove_stale(&dir.join("plots"), &own::under("plots", &plots))
            .context("removing the plots of an earlier run")?;
        for p in &plots {
            sums.push(OutputSum::of_file(dir, p)?);
        }
        files.extend(plots);
    }
    check()?;
    files.push(MANIFEST_FILE.into());
    let manifest = Manifest {
        program: "vibromap".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        study: study.clone(),
        instances: done.rows,
        engine: record.engine,
        wall_time_s: record.wall_time_s,
        instance_steps: done.steps,
        instance_steps_per_s: done.steps as f64 / record.wall_time_s.max(1e-9),
        status_counts: done.status_counts.clone(),
        files: files.clone(),
        shard: record.shard,
        sessions: record.sessions,
        shards: record.shards,
        adapter: record.adapter,
    };
    let manifest = serde_json::to_string_pretty(&manifest)?;
    write_atomic(&dir.join(MANIFEST_FILE), manifest.as_bytes())?;
    sums.push(OutputSum {
        file: MANIFEST_FILE.into(),
        sum: FileSum::of(manifest.as_bytes()),
    });
    super::report::write_into(dir, &mut files, &mut sums)?;
    Ok(Written {
        files,
        results: done.results,
        outputs: sums,
        status_counts: done.status_counts,
    })
}

/// designs.csv and designs_by_mass.csv (`None` where the map has no ω axis to find bands on).
fn design_tables(
    study: &Study,
    metrics: &[super::designs::MassMetrics],
) -> anyhow::Result<[(&'static str, Option<Vec<u8>>); 2]> {
    use super::designs;
    if !designs::applies(study) {
        return Ok([("designs.csv", None), ("designs_by_mass.csv", None)]);
    }
    let threshold = designs::threshold_of(study);
    let (per_design, by_mass) = designs::tables(study, metrics, threshold)?;
    Ok([
        ("designs.csv", Some(per_design)),
        ("designs_by_mass.csv", Some(by_mass)),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::gpu::Precision;
    use crate::engine::Stats;
    use crate::output::results::ResultRow;

    /// What `write_outputs` writes is read back typed, and writing the value read gives the same
    /// bytes: the schema has one definition for both directions.
    fn text_of(d: &Path) -> String {
        std::fs::read_to_string(d.join(MANIFEST_FILE)).unwrap()
    }

    #[test]
    fn a_written_manifest_reads_back_typed_and_writes_the_same_bytes() {
        let d = tempfile::tempdir().unwrap();
        let study = Study::from_toml_str(
            "name = \"t\"\n[axes]\nomega = [130.0, 131.0]\nfeed_mass = [10.0]\n",
            "t",
        )
        .unwrap();
        let bad = Stats::diverged();
        let mut ok = Stats::diverged();
        ok.diverged = false;
        ok.settled = true;
        let rows: Vec<ResultRow> = study
            .instances()
            .iter()
            .enumerate()
            .map(|(k, i)| ResultRow::new(i, if k == 0 { &ok } else { &bad }))
            .collect();
        let engine = EngineInfo {
            backend: "cpu".into(),
            adapter: "test".into(),
            precision: Precision::F64,
            fallback_reason: None,
        };
        let session = Session {
            started_unix_s: 7,
            engine: engine.clone(),
        };
        let record = RunRecord {
            engine,
            wall_time_s: 2.0,
            shard: Some(ShardSpec { k: 1, n: 1 }),
            sessions: vec![session],
            shards: Vec::new(),
            adapter: None,
        };
        let Written {
            files,
            outputs: sums,
            ..
        } = write_outputs(
            d.path(),
            &study,
            &mut |sink| sink(rows.clone()),
            record,
            &|| false,
        )
        .unwrap();
        assert_eq!(files, ["results.csv", "manifest.json", "report.html"]);
        let m = Manifest::load(d.path()).unwrap().expect("a manifest");
        assert_eq!(m.study, study);
        assert_eq!(m.instances, rows.len());
        assert_eq!(m.shard, Some(ShardSpec { k: 1, n: 1 }));
        assert_eq!(m.status_counts.get("diverged"), Some(&(rows.len() - 1)));
        assert_eq!(m.status_counts.get("ok"), Some(&1));
        assert_eq!(m.sessions[0].started_unix_s, 7);
        assert_eq!(m.adapter, None);
        let v: serde_json::Value = serde_json::from_str(&text_of(d.path())).unwrap();
        assert!(
            v.get("adapter").is_none(),
            "no top-level adapter key for a CPU run"
        );
        assert_eq!(v["engine"]["adapter"], "test");
        let text = std::fs::read_to_string(d.path().join(MANIFEST_FILE)).unwrap();
        assert_eq!(serde_json::to_string_pretty(&m).unwrap(), text);
        let manifest_sum = sums.iter().find(|s| s.file == MANIFEST_FILE).unwrap();
        assert_eq!(manifest_sum.sum, FileSum::of(text.as_bytes()));
        // No manifest: None; a damaged one: an error naming the file.
        let e = tempfile::tempdir().unwrap();
        assert_eq!(Manifest::load(e.path()), Ok(None));
        std::fs::write(e.path().join(MANIFEST_FILE), "{\"program\": 1").unwrap();
        assert!(Manifest::load(e.path())
            .unwrap_err()
            .contains("manifest.json"));
    }
}
