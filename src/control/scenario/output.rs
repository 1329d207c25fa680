//! A scenario's output directory: `prepare_dir` refuses one that holds a study's or merge's
//! outputs (the two would mix in `plots/`), creates it and sweeps a killed run's temporaries;
//! `write_outputs` writes series.csv, summary.json and the figures of Figs. 12–14, and removes
//! the plots of its own naming that this run no longer draws (`forces_zoomN` beyond its zoom
//! windows), so a rerun into the same directory replaces the scenario's files.

use super::file::Scenario;
use super::run::ScenarioRun;
use super::summary::Summary;
use crate::control::plots::scenario_plots;
use crate::output::fs::write_atomic;
use crate::output::own;
use crate::output::results::csv_bytes;
use anyhow::Context;
use std::path::{Path, PathBuf};

/// Why `--out` cannot take a scenario (exit status 2 in the CLI).
#[derive(Debug, thiserror::Error)]
pub enum OutDirError {
    #[error("`--out`: {} holds the outputs of a study ({file}); give the scenario an output directory of its own", dir.display())]
    StudyOutputs { dir: PathBuf, file: &'static str },
    #[error("`--out`: cannot create {}: {err}", dir.display())]
    Create { dir: PathBuf, err: std::io::Error },
    /// Another kind of vibromap output, or the root (`output::own::claim`'s message).
    #[error("{0}")]
    Other(String),
    #[error("`--out`: cannot remove leftover temporary files in {}: {err}", dir.display())]
    Sweep { dir: PathBuf, err: std::io::Error },
}

/// Make `out` ready for a scenario run (see the module comment).
pub fn prepare_dir(out: &Path) -> Result<(), OutDirError> {
    if let Some(f) = ["journal.json", "merge.json", "results.csv", "points.csv"]
        .into_iter()
        .find(|f| out.join(f).exists())
    {
        return Err(OutDirError::StudyOutputs {
            dir: out.to_path_buf(),
            file: f,
        });
    }
    own::claim(out, own::OutputKind::Scenario).map_err(OutDirError::Other)?;
    std::fs::create_dir_all(out).map_err(|err| OutDirError::Create {
        dir: out.to_path_buf(),
        err,
    })?;
    own::sweep_leftovers(out).map_err(|err| OutDirError::Sweep {
        dir: out.to_path_buf(),
        err,
    })?;
    Ok(())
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
    own::remove_stale_plots(&out.join("plots"), &files, own::is_scenario_plot)
        .context("removing the plots of an earlier run")?;
    Ok(files)
}
