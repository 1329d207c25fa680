//! The final write phase of a study or merge (`write_outputs`: results, points, design tables,
//! figures, manifest, report, their sums), and the files a study (and a merge of one) holds in
//! its output directory, declared for the ownership rule of `output::own`: what `--force`
//! removes, what a rerun replaces, whose leftovers a resume sweeps. Each writer below declares
//! its own names (`record::chunks::CHUNKS`, `figures::plots::PLOTS`, `report::STUDY_COPY`);
//! `OUTPUTS` puts them together. The figures and tables other commands derive from a study by
//! default into its sub-directories (`designs/`, `slices/`) are declared by their writers and
//! cleared with it.

use crate::output::fs::write_atomic;
use crate::output::own::{self, Owned, REPORT_FILE};
use crate::study::figures::assemble::{assemble, RowSource, ATTRACTORS_FILE};
use crate::study::figures::plots::PLOTS;
use crate::study::record::chunks::CHUNKS;
use crate::study::record::manifest::{Manifest, RunRecord, MANIFEST_FILE};
use crate::study::record::sums::{FileSum, OutputSum};
use crate::study::Study;
use anyhow::Context;
use std::collections::BTreeMap;
use std::path::Path;

/// Files a finished study writes besides the journal and chunks (cleared by `--force`).
pub const OUTPUT_FILES: [&str; 8] = [
    "results.csv",
    "points.csv",
    ATTRACTORS_FILE,
    "designs.csv",
    "designs_by_mass.csv",
    "manifest.json",
    "plots",
    REPORT_FILE,
];

/// The top-level files of a study or merge directory.
pub fn is_top_file(name: &str) -> bool {
    matches!(
        name,
        "results.csv"
            | "points.csv"
            | ATTRACTORS_FILE
            | "designs.csv"
            | "designs_by_mass.csv"
            | "manifest.json"
            | "journal.json"
            | "journal.log"
            | "merge.json"
            | REPORT_FILE
    )
}

/// A study or merge directory: its record, results, plots and report, and what `designs DIR`
/// and `plot DIR` derive from them by default (their tables and figures must not stand beside
/// another study's results).
pub static OUTPUTS: Owned = Owned {
    files: is_top_file,
    dirs: |d| match d {
        "chunks" => Some(&CHUNKS),
        "plots" => Some(&PLOTS),
        "designs" => Some(&crate::study::figures::designs::OUTPUTS),
        "slices" => Some(&crate::study::figures::slice::OUTPUTS),
        _ => None,
    },
};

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
        match &done.attractors {
            Some(sum) => {
                files.push(ATTRACTORS_FILE.into());
                sums.push(OutputSum {
                    file: ATTRACTORS_FILE.into(),
                    sum: sum.clone(),
                });
            }
            // A study that is no longer an ensemble leaves no attractors of an earlier run.
            None => match std::fs::remove_file(dir.join(ATTRACTORS_FILE)) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    return Err(anyhow::Error::new(e)
                        .context(format!("removing the {ATTRACTORS_FILE} of an earlier run")))
                }
                _ => {}
            },
        }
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
        let plots =
            crate::study::figures::plots::write(dir, &done.view).context("writing plots")?;
        crate::study::figures::plots::PLOTS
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
    crate::study::report::write_into(dir, &mut files, &mut sums)?;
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
    metrics: &[crate::study::figures::designs::MassMetrics],
) -> anyhow::Result<[(&'static str, Option<Vec<u8>>); 2]> {
    use crate::study::figures::designs;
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
    use crate::study::figures::plots::is_study_plot;
    use crate::study::record::chunks::is_chunk_file;
    use crate::study::report::STUDY_COPY;

    #[test]
    fn a_studys_names_are_recognised_and_others_are_not() {
        assert!(OUTPUTS.claims(".results.csv.tmp") && OUTPUTS.claims(".report.html.tmp"));
        assert!(is_top_file("report.html") && !is_top_file(STUDY_COPY));
        assert!(CHUNKS.claims(".chunk-000005.csv.tmp"));
        assert!(is_chunk_file("chunk-000123.csv") && !is_chunk_file("chunk-1.csv"));
        assert!(is_study_plot("velocity_map_e0.086.svg") && !is_study_plot("notes.txt"));
        assert!(is_study_plot("velocity_by_eccentricity_m20.png"));
        assert!(!is_study_plot("velocity_map.partial-12.svg"));
        assert!(PLOTS.claims("velocity_map.partial-12.svg"));
        assert!(!is_study_plot("velocity_map_notes.svg"));
        assert!(is_study_plot("certainty_map.svg") && is_study_plot("certainty_map_e0.1.png"));
        assert!(is_study_plot("runs_by_attractor_m10.svg"));
        assert!(is_study_plot("basin_shares_m0.5_e0.086.png"));
        assert!(PLOTS.claims("basin_shares_m20.partial-7.png"));
        assert!(
            !is_study_plot("runs_by_attractor_m.svg")
                && !is_study_plot("basin_shares_m10_notes.svg")
        );
    }

    #[test]
    fn clearing_keeps_a_users_files() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path();
        for f in ["chunks", "plots", "designs", "slices"] {
            std::fs::create_dir_all(p.join(f)).unwrap();
        }
        for f in [
            "results.csv",
            "journal.json",
            "notes.txt",
            STUDY_COPY,
            "chunks/chunk-000000.csv",
            "chunks/README",
            "plots/velocity_map.svg",
            "plots/velocity_map.partial-9.png",
            "designs/designs.csv",
            "slices/velocity_mean_vs_omega_ss.svg",
        ] {
            std::fs::write(p.join(f), "x").unwrap();
        }
        OUTPUTS.clear(p).unwrap();
        let left = |sub: &str| {
            let mut v: Vec<String> = std::fs::read_dir(p.join(sub))
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            v.sort();
            v
        };
        assert_eq!(left(""), vec!["chunks", "notes.txt", STUDY_COPY]);
        assert_eq!(left("chunks"), vec!["README"]);
        for gone in ["plots", "designs", "slices"] {
            assert!(!p.join(gone).exists(), "{gone}");
        }
    }
}

#[cfg(test)]
mod write_tests {
    use super::*;
    use crate::engine::gpu::Precision;
    use crate::engine::Stats;
    use crate::output::results::ResultRow;
    use crate::study::compute::run::EngineInfo;
    use crate::study::definition::shard::ShardSpec;
    use crate::study::record::journal::Session;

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
            .0
            .contains("manifest.json"));
    }
}
