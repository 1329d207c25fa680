//! The files a study (and a merge of one) writes into its output directory, declared for the
//! ownership rule of `output::own`: what `--force` removes, what a rerun replaces, whose
//! leftovers a resume sweeps. The figures and tables other commands derive from a study by
//! default into its sub-directories (`designs/`, `slices/`) are declared by their writers and
//! cleared with it.

use crate::output::own::{is_figure, no_dirs, Owned, REPORT_FILE};

/// The study file as given, kept verbatim beside a study's outputs for the report (the manifest
/// holds the study resolved, not its text). Not among the files `--force` clears: `vibromap
/// slurm` keeps the copy its shards run from under the same name in the directory the merge
/// writes into, and a study rewrites its own copy on every run anyway.
pub const STUDY_COPY: &str = "study.toml";

/// The top-level files of a study or merge directory.
pub fn is_top_file(name: &str) -> bool {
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

/// `chunk-NNNNNN.csv` ([`crate::study::journal::chunk_file`]).
pub fn is_chunk_file(name: &str) -> bool {
    name.strip_prefix("chunk-")
        .and_then(|n| n.strip_suffix(".csv"))
        .is_some_and(|n| n.len() >= 6 && n.bytes().all(|b| b.is_ascii_digit()))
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

/// `chunks/`.
pub static CHUNKS: Owned = Owned {
    files: is_chunk_file,
    dirs: no_dirs,
};

/// `plots/`.
pub static PLOTS: Owned = Owned {
    files: is_study_plot,
    dirs: no_dirs,
};

/// A study or merge directory: its record, results, plots and report, and what `designs DIR`
/// and `plot DIR` derive from them by default (their tables and figures must not stand beside
/// another study's results).
pub static OUTPUTS: Owned = Owned {
    files: is_top_file,
    dirs: |d| match d {
        "chunks" => Some(&CHUNKS),
        "plots" => Some(&PLOTS),
        "designs" => Some(&super::designs::OUTPUTS),
        "slices" => Some(&super::slice::OUTPUTS),
        _ => None,
    },
};

#[cfg(test)]
mod tests {
    use super::*;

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
