//! A scenario's output directory: `prepare_dir` applies the ownership rule of `output::own`
//! (another kind's outputs are refused, a finished scenario is replaced only under `--force`),
//! creates it and sweeps a killed run's temporaries;
//! `write_outputs` writes series.csv, summary.json and the figures of Figs. 12–14 into a
//! directory that `prepare_dir` left without any file of a scenario's (so an earlier run's
//! `forces_zoomN` beyond this run's zoom windows cannot stay).

use super::file::Scenario;
use super::run::ScenarioRun;
use super::summary::Summary;
use crate::control::plots::scenario_plots;
use crate::output::fs::write_atomic;
use crate::output::own;
use crate::output::results::csv_bytes;
use anyhow::Context;
use std::path::{Path, PathBuf};

/// The figures of Figs. 12–14 in `plots/` ([`crate::control::plots::scenario_plots`]).
pub static PLOTS: own::Owned = own::Owned {
    files: |n| {
        own::is_figure(n, |s| {
            matches!(
                s,
                "feed_velocity"
                    | "omega"
                    | "feed_displacement"
                    | "feed_mass"
                    | "trough_velocity"
                    | "forces"
            ) || own::is_numbered(s, "forces_zoom", 1, "")
        })
    },
    dirs: own::no_dirs,
};

/// What `vibromap scenario` writes into its directory.
pub static OUTPUTS: own::Owned = own::Owned {
    files: |n| matches!(n, "series.csv" | "summary.json" | own::REPORT_FILE),
    dirs: |d| (d == "plots").then_some(&PLOTS),
};

/// Why `--out` cannot take a scenario (exit status 2 in the CLI).
#[derive(Debug, thiserror::Error)]
pub enum OutDirError {
    #[error("`--out`: {} holds the outputs of a study ({file}); give the scenario an output directory of its own", dir.display())]
    StudyOutputs { dir: PathBuf, file: &'static str },
    /// Another kind of vibromap output, the root, a finished scenario without `--force`, a file
    /// in the way, or a directory that cannot be created or cleared (`output::own::prepare`).
    #[error("{0}")]
    Other(#[from] own::Refused),
}

/// Make `out` ready for a scenario run (see the module comment); `force` replaces a scenario's
/// files there.
pub fn prepare_dir(out: &Path, force: bool) -> Result<(), OutDirError> {
    if let Some(f) = ["journal.json", "merge.json", "results.csv", "points.csv"]
        .into_iter()
        .find(|f| out.join(f).exists())
    {
        return Err(OutDirError::StudyOutputs {
            dir: out.to_path_buf(),
            file: f,
        });
    }
    Ok(own::prepare(
        out,
        own::OutputKind::Scenario,
        &OUTPUTS,
        force,
    )?)
}

/// Write the run's files into `out`; returns their paths relative to `out`, in writing order.
pub fn write_outputs(
    out: &Path,
    sc: &Scenario,
    run: &ScenarioRun,
    summary: &Summary,
) -> anyhow::Result<Vec<String>> {
    write_atomic(&out.join("series.csv"), &csv_bytes(&run.records)?)?;
    write_atomic(
        &out.join("summary.json"),
        serde_json::to_string_pretty(summary)?.as_bytes(),
    )?;
    let mut files = vec!["series.csv".to_string(), "summary.json".to_string()];
    if run.records.len() >= 2 {
        files.extend(scenario_plots(out, sc, &run.records).context("writing the scenario plots")?);
    }
    Ok(files)
}
