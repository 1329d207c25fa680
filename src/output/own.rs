//! Which files in an output directory vibromap itself writes, so that `--force`, a rerun and the
//! sweep of leftovers touch those and nothing else: a user's notes in `plots/` or `chunks/`
//! stay where they are.
//!
//! - atomic writes ([`crate::output::results::write_atomic`]) go through `.NAME.tmp` beside the
//!   target;
//! - plots go through `STEM.partial-PID.svg|png` ([`crate::output::plot`]);
//! - each command has its own set of final names ([`is_study_plot`], [`is_scenario_plot`], …).
//!
//! A temporary or partial file of these namings outlives its process only when the process was
//! killed (SIGKILL, power loss) between writing it and renaming it; the next run that works on
//! the directory removes it ([`sweep_leftovers`]).

use std::path::Path;

/// The page `study`, `merge`, `lookup`, `scenario` and `vibromap report` write into an output
/// directory (one of its outputs: `--force` clears it, a rerun replaces it).
pub const REPORT_FILE: &str = "report.html";

/// The study file as given, kept verbatim beside a study's outputs for the report (the manifest
/// holds the study resolved, not its text). Not among the files `--force` clears: `vibromap
/// slurm` keeps the copy its shards run from under the same name in the directory the merge
/// writes into, and a study rewrites its own copy on every run anyway.
pub const STUDY_COPY: &str = "study.toml";

/// `STEM.partial-PID.svg` / `.png`: a plot being drawn by process PID.
pub fn is_partial_plot(name: &str) -> bool {
    let Some(stem) = name
        .strip_suffix(".svg")
        .or_else(|| name.strip_suffix(".png"))
    else {
        return false;
    };
    match stem.rsplit_once(".partial-") {
        Some((base, pid)) => {
            !base.is_empty() && !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit())
        }
        None => false,
    }
}

/// `.NAME.tmp` where `own(NAME)`: the temporary of an atomic write of one of our files.
pub fn is_atomic_tmp(name: &str, own: impl Fn(&str) -> bool) -> bool {
    name.strip_prefix('.')
        .and_then(|n| n.strip_suffix(".tmp"))
        .is_some_and(own)
}

/// A rendered figure (`.svg` or `.png`) whose stem satisfies `stem_ok`.
fn is_figure(name: &str, stem_ok: impl Fn(&str) -> bool) -> bool {
    name.strip_suffix(".svg")
        .or_else(|| name.strip_suffix(".png"))
        .is_some_and(stem_ok)
}

/// The plots `vibromap study` and `vibromap merge` write into `plots/`
/// ([`crate::study::plots::write`]).
pub fn is_study_plot(name: &str) -> bool {
    let number = |n: &str| {
        !n.is_empty()
            && n.bytes().any(|b| b.is_ascii_digit())
            && n.bytes()
                .all(|b| b.is_ascii_digit() || b"+-.eE".contains(&b))
    };
    let axis_suffix = |rest: &str| rest.is_empty() || rest.strip_prefix("_e").is_some_and(number);
    is_figure(name, |s| {
        s.strip_prefix("velocity_vs_omega").is_some_and(axis_suffix)
            || s.strip_prefix("velocity_map").is_some_and(axis_suffix)
            || s.strip_prefix("velocity_by_eccentricity_m")
                .is_some_and(number)
            || s.strip_prefix("design_").is_some_and(|rest| {
                ["velocity_map_", "reversal_vs_", "bands_vs_"]
                    .iter()
                    .any(|p| rest.strip_prefix(p).is_some_and(|k| !k.is_empty()))
            })
    })
}

/// The plots `vibromap scenario` writes into `plots/` ([`crate::control::plots::scenario_plots`]).
pub fn is_scenario_plot(name: &str) -> bool {
    is_figure(name, |s| {
        matches!(
            s,
            "feed_velocity"
                | "omega"
                | "feed_displacement"
                | "feed_mass"
                | "trough_velocity"
                | "forces"
        ) || s
            .strip_prefix("forces_zoom")
            .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
    })
}

/// `chunk-NNNNNN.csv` ([`crate::study::journal::chunk_file`]).
pub fn is_chunk_file(name: &str) -> bool {
    name.strip_prefix("chunk-")
        .and_then(|n| n.strip_suffix(".csv"))
        .is_some_and(|n| n.len() >= 6 && n.bytes().all(|b| b.is_ascii_digit()))
}

/// The tables `vibromap designs DIR` writes into `DIR/designs`.
pub fn is_designs_table(name: &str) -> bool {
    matches!(name, "designs.csv" | "designs_by_mass.csv")
}

/// A figure `vibromap plot DIR` writes into `DIR/slices` (`Y_vs_X….svg` / `.png`).
pub fn is_slice_figure(name: &str) -> bool {
    (name.ends_with(".svg") || name.ends_with(".png")) && name.contains("_vs_")
}

/// Top-level files of a study or merge directory.
pub fn is_study_top_file(name: &str) -> bool {
    matches!(
        name,
        "results.csv"
            | "points.csv"
            | "designs.csv"
            | "designs_by_mass.csv"
            | "manifest.json"
            | "journal.json"
            | "journal.log"
            | "merge.json"
            | REPORT_FILE
    )
}

fn file_names(dir: &Path) -> Vec<String> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    rd.filter_map(|e| e.ok())
        .filter(|e| e.file_type().is_ok_and(|t| t.is_file() || t.is_symlink()))
        .filter_map(|e| e.file_name().to_str().map(str::to_string))
        .collect()
}

fn remove_matching(dir: &Path, pred: impl Fn(&str) -> bool) -> std::io::Result<Vec<String>> {
    let mut removed = Vec::new();
    for n in file_names(dir) {
        if pred(&n) {
            match std::fs::remove_file(dir.join(&n)) {
                Ok(()) => removed.push(n),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(e),
            }
        }
    }
    Ok(removed)
}

/// Remove the leftovers of a killed vibromap in `dir` (a study, merge, scenario or lookup
/// directory): `.NAME.tmp` of its own files in `dir` and `chunks/`, and `plots/*.partial-PID.*`.
/// Call it only while holding the directory (its lock, or as the one command writing there).
/// Returns the paths removed, relative to `dir`.
pub fn sweep_leftovers(dir: &Path) -> std::io::Result<Vec<String>> {
    let mut out: Vec<String> = remove_matching(dir, |n| {
        is_atomic_tmp(n, |f| {
            is_study_top_file(f)
                || matches!(f, "series.csv" | "summary.json" | REPORT_FILE | STUDY_COPY)
        })
    })?;
    for (sub, pred) in [
        (
            "chunks",
            Box::new(|n: &str| is_atomic_tmp(n, is_chunk_file)) as Box<dyn Fn(&str) -> bool>,
        ),
        ("plots", Box::new(is_partial_plot)),
    ] {
        out.extend(
            remove_matching(&dir.join(sub), pred)?
                .into_iter()
                .map(|n| format!("{sub}/{n}")),
        );
    }
    Ok(out)
}

/// Remove the files in `plots` that `own` claims and that this run did not write (`written`,
/// relative to `plots`' parent as `plots/NAME`): a figure an earlier run drew for axes this run
/// does not have must not stand beside the new results.
pub fn remove_stale_plots(
    plots: &Path,
    written: &[String],
    own: impl Fn(&str) -> bool,
) -> std::io::Result<()> {
    remove_matching(plots, |n| {
        own(n) && !written.iter().any(|w| w == &format!("plots/{n}"))
    })?;
    Ok(())
}

/// Remove what a study (or merge) writes into `dir`, and nothing else: the top-level files, the
/// chunk files, the study plots and every leftover of these namings; `chunks/` and `plots/` go
/// only once nothing else is left in them.
pub fn clear_study_outputs(dir: &Path) -> std::io::Result<()> {
    sweep_leftovers(dir)?;
    remove_matching(dir, is_study_top_file)?;
    // Also what was derived from the old results: `designs DIR` and `plot DIR` write into
    // DIR/designs and DIR/slices by default, and their tables and figures must not stand
    // beside another study's results.
    for (sub, pred) in [
        ("chunks", is_chunk_file as fn(&str) -> bool),
        ("plots", is_study_plot),
        ("designs", is_designs_table),
        ("slices", is_slice_figure),
    ] {
        let d = dir.join(sub);
        remove_matching(&d, pred)?;
        if std::fs::read_dir(&d).is_ok_and(|mut r| r.next().is_none()) {
            std::fs::remove_dir(&d)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn own_names_are_recognised_and_others_are_not() {
        assert!(is_partial_plot("velocity_map.partial-4242.svg"));
        assert!(is_partial_plot("a.b.partial-1.png"));
        assert!(!is_partial_plot("my.partial-notes.svg"));
        assert!(!is_partial_plot(".partial-12.svg"));
        assert!(!is_partial_plot("velocity_map.partial-12.txt"));
        assert!(is_atomic_tmp(".results.csv.tmp", is_study_top_file));
        assert!(is_atomic_tmp(".report.html.tmp", is_study_top_file));
        assert!(is_study_top_file("report.html") && !is_study_top_file("study.toml"));
        assert!(!is_atomic_tmp(".my.tmp", is_study_top_file));
        assert!(is_atomic_tmp(".chunk-000005.csv.tmp", is_chunk_file));
        assert!(is_chunk_file("chunk-000123.csv") && !is_chunk_file("chunk-1.csv"));
        assert!(is_study_plot("velocity_map_e0.086.svg") && !is_study_plot("notes.txt"));
        assert!(is_study_plot("velocity_by_eccentricity_m20.png"));
        assert!(!is_study_plot("velocity_map.partial-12.svg"));
        assert!(!is_study_plot("velocity_map_notes.svg"));
        assert!(is_scenario_plot("forces_zoom12.png") && !is_scenario_plot("forces_zoom.png"));
        assert!(!is_scenario_plot("velocity_map.svg"));
    }

    #[test]
    fn clearing_keeps_a_users_files() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path();
        for f in ["chunks", "plots"] {
            std::fs::create_dir_all(p.join(f)).unwrap();
        }
        for f in [
            "results.csv",
            "journal.json",
            "notes.txt",
            "chunks/chunk-000000.csv",
            "chunks/README",
            "plots/velocity_map.svg",
            "plots/velocity_map.partial-9.png",
        ] {
            std::fs::write(p.join(f), "x").unwrap();
        }
        clear_study_outputs(p).unwrap();
        let left = |sub: &str| {
            let mut v = file_names(&p.join(sub));
            v.sort();
            v
        };
        assert_eq!(left(""), vec!["notes.txt"]);
        assert_eq!(left("chunks"), vec!["README"]);
        assert!(!p.join("plots").exists());
    }
}

/// The kinds of output directory vibromap writes, each known by a file only it writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputKind {
    Study,
    Merge,
    Lookup,
    Scenario,
    Chart,
    /// `vibromap designs --out`: tables only, no file of its own to be known by.
    Designs,
    /// `vibromap plot --out`: figures only.
    Slices,
}

impl OutputKind {
    pub const ALL: [OutputKind; 7] = [
        OutputKind::Study,
        OutputKind::Merge,
        OutputKind::Lookup,
        OutputKind::Scenario,
        OutputKind::Chart,
        OutputKind::Designs,
        OutputKind::Slices,
    ];

    pub fn name(self) -> &'static str {
        match self {
            OutputKind::Study => "study",
            OutputKind::Merge => "merge",
            OutputKind::Lookup => "control law",
            OutputKind::Scenario => "scenario",
            OutputKind::Chart => "conveying chart",
            OutputKind::Designs => "designs table",
            OutputKind::Slices => "plot",
        }
    }

    /// The files whose presence says a directory holds this kind's outputs.
    pub fn markers(self) -> &'static [&'static str] {
        match self {
            OutputKind::Study => &["journal.json", "journal.log"],
            OutputKind::Merge => &["merge.json"],
            OutputKind::Lookup => &["control-law.toml"],
            OutputKind::Scenario => &["summary.json"],
            OutputKind::Chart => &["conveying_chart.csv"],
            OutputKind::Designs | OutputKind::Slices => &[],
        }
    }
}

/// The one rule of an `--out` for the commands that write beside nothing else of vibromap's: a
/// directory that holds another kind's outputs (its marker file, or a study's results.csv) is
/// refused, since one command's files would replace or stand beside another's (a chart's
/// manifest.json over a study's, a designs table over the one a journal vouches for); the root
/// of the file system is never an output directory. `Err` is the message, with the fix.
pub fn claim(out: &Path, kind: OutputKind) -> Result<(), String> {
    let shown = out.display();
    let resolved = std::fs::canonicalize(out).unwrap_or_else(|_| out.to_path_buf());
    if resolved.parent().is_none() {
        return Err(format!(
            "`--out`: {shown} is the root of the file system; give the {} a directory of its own",
            kind.name()
        ));
    }
    for other in OutputKind::ALL.into_iter().filter(|&k| k != kind) {
        if let Some(m) = other.markers().iter().find(|m| out.join(m).exists()) {
            return Err(format!(
                "`--out`: {shown} holds the outputs of a {} ({m}); give the {} a directory of its own, e.g. {}",
                other.name(),
                kind.name(),
                out.join(kind.name().replace(' ', "-")).display()
            ));
        }
    }
    if !matches!(kind, OutputKind::Study | OutputKind::Merge) && out.join("results.csv").exists() {
        return Err(format!(
            "`--out`: {shown} holds a study's results.csv; give the {} a directory of its own, e.g. {}",
            kind.name(),
            out.join(kind.name().replace(' ', "-")).display()
        ));
    }
    Ok(())
}

#[cfg(test)]
mod claim_tests {
    use super::*;

    #[test]
    fn an_out_of_another_kind_or_the_root_is_refused_and_an_own_one_accepted() {
        let d = tempfile::tempdir().unwrap();
        assert_eq!(claim(d.path(), OutputKind::Chart), Ok(()), "empty");
        std::fs::write(d.path().join("conveying_chart.csv"), "x").unwrap();
        assert_eq!(claim(d.path(), OutputKind::Chart), Ok(()), "its own kind");
        let e = claim(d.path(), OutputKind::Scenario).unwrap_err();
        assert!(
            e.contains("holds the outputs of a conveying chart (conveying_chart.csv)"),
            "{e}"
        );
        std::fs::write(d.path().join("journal.json"), "{}").unwrap();
        let e = claim(d.path(), OutputKind::Chart).unwrap_err();
        assert!(e.contains("of a study (journal.json)"), "{e}");
        let e = claim(Path::new("/"), OutputKind::Lookup).unwrap_err();
        assert!(e.contains("the root of the file system"), "{e}");
        let r = tempfile::tempdir().unwrap();
        std::fs::write(r.path().join("results.csv"), "index\n").unwrap();
        let e = claim(r.path(), OutputKind::Designs).unwrap_err();
        assert!(e.contains("holds a study's results.csv"), "{e}");
    }
}
