//! One rule for every command that writes (issue 20 item 1, in part): an `--out` that holds
//! another kind of vibromap output is refused with the fix, before anything is written, and
//! nothing there is replaced; the root of the file system is never an output directory.

use crate::common;
use common::{ok, refused_in_one_line, run, TINY};

#[test]
fn commands_refuse_an_out_that_holds_another_kind_of_output() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let three = TINY.replace("omega = [133.2, 138.0]", "omega = [133.2, 135.0, 138.0]");
    std::fs::write(d.join("t.toml"), three).unwrap();
    ok(&run(&["study", "t.toml", "--out", "s", "--quiet"], d));
    let manifest = std::fs::read(d.join("s/manifest.json")).unwrap();
    std::fs::write(
        d.join("chart.toml"),
        "name = \"tiny\"\nomega = 133.2\ngamma = { from = 0.6, to = 2.0, steps = 3 }\nbeta_deg = [30.0]\nfriction = [0.4]\nfeeds = [[1, 1]]\nt_settle = 0.05\nt_average = 0.05\n",
    )
    .unwrap();
    // A chart over the study replaced its manifest.json; now refused.
    refused_in_one_line(
        &run(
            &["conveying-chart", "chart.toml", "--out", "s", "--force"],
            d,
        ),
        &[
            "`--out`: s holds the outputs of a study (journal.json)",
            "conveying chart",
        ],
    );
    // A designs table or a law over the study's own overwrote files its journal vouches for.
    refused_in_one_line(
        &run(&["designs", "s", "--out", "s"], d),
        &["`--out`: s holds the outputs of a study"],
    );
    refused_in_one_line(
        &run(&["lookup", "s", "--targets", "0.1", "--out", "s"], d),
        &["`--out`: s holds the outputs of a study"],
    );
    refused_in_one_line(
        &run(
            &[
                "plot",
                "s",
                "--x",
                "omega_ss",
                "--y",
                "velocity_mean",
                "--out",
                "s",
            ],
            d,
        ),
        &["`--out`: s holds the outputs of a study"],
    );
    assert_eq!(std::fs::read(d.join("s/manifest.json")).unwrap(), manifest);
    ok(&run(&["study", "t.toml", "--out", "s"], d));
    // A chart directory takes no study, no scenario; a chart may replace its own.
    ok(&run(&["conveying-chart", "chart.toml", "--out", "c"], d));
    refused_in_one_line(&run(&["study", "t.toml", "--out", "c"], d), &["`--out`: c"]);
    ok(&run(
        &["conveying-chart", "chart.toml", "--out", "c", "--force"],
        d,
    ));
    // The root is nobody's output directory.
    for args in [
        vec!["study", "t.toml", "--out", "/"],
        vec!["conveying-chart", "chart.toml", "--out", "/"],
        vec!["designs", "s", "--out", "/"],
    ] {
        refused_in_one_line(&run(&args, d), &["the root of the file system"]);
    }
}

/// `study --force` with another study removes what was derived from the old results (the
/// default `designs/` tables and `slices/` figures), and nothing else of the user's.
#[test]
fn force_removes_what_was_derived_from_the_old_results() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let three = TINY.replace("omega = [133.2, 138.0]", "omega = [133.2, 135.0, 138.0]");
    std::fs::write(d.join("t.toml"), &three).unwrap();
    std::fs::write(d.join("u.toml"), three.replace("135.0", "136.0")).unwrap();
    ok(&run(&["study", "t.toml", "--out", "s", "--quiet"], d));
    ok(&run(&["designs", "s"], d));
    ok(&run(
        &["plot", "s", "--x", "omega_ss", "--y", "velocity_mean"],
        d,
    ));
    assert!(d.join("s/designs/designs.csv").exists());
    let slices = || -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d.join("s/slices"))
            .map(|rd| {
                rd.map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                    .collect()
            })
            .unwrap_or_default();
        v.sort();
        v
    };
    assert!(
        slices().iter().any(|n| n.contains("_vs_")),
        "{:?}",
        slices()
    );
    std::fs::write(d.join("s/slices/notes.txt"), "mine").unwrap();
    // A law built from the old results (by `lookup s`, into s/lookup by default).
    std::fs::create_dir_all(d.join("s/lookup/plots")).unwrap();
    std::fs::create_dir_all(d.join("s/lookup/design-1")).unwrap();
    for f in [
        "control-law.toml",
        "table.csv",
        "report.html",
        "plots/law_right_0.1.svg",
        "design-1/control-law.toml",
        "notes.txt",
    ] {
        std::fs::write(d.join("s/lookup").join(f), "old").unwrap();
    }
    ok(&run(
        &["study", "u.toml", "--out", "s", "--quiet", "--force"],
        d,
    ));
    assert!(
        !d.join("s/designs").exists(),
        "the old designs tables are gone"
    );
    assert_eq!(
        slices(),
        vec!["notes.txt".to_string()],
        "only the user's file stays"
    );
    let lookup: Vec<String> = std::fs::read_dir(d.join("s/lookup"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        lookup,
        ["notes.txt"],
        "the old law is gone, the user's note stays"
    );
}

/// A user's `study.toml` in `--out` is not overwritten by the study's own copy (a user's
/// report.html there was already refused); the same text, or vibromap's own copy, is fine.
#[test]
fn a_users_study_toml_in_out_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    std::fs::create_dir(d.join("s")).unwrap();
    std::fs::write(d.join("s/study.toml"), "# my own notes\n").unwrap();
    for force in [false, true] {
        let mut args = vec!["study", "t.toml", "--out", "s", "--quiet"];
        if force {
            args.push("--force");
        }
        refused_in_one_line(
            &run(&args, d),
            &["s/study.toml is not a copy vibromap made", "move it away"],
        );
    }
    assert_eq!(
        std::fs::read_to_string(d.join("s/study.toml")).unwrap(),
        "# my own notes\n"
    );
    assert!(
        !d.join("s/journal.json").exists(),
        "refused before anything was written"
    );
    // The study file itself as --out's study.toml: the copy is the same text.
    std::fs::write(d.join("s/study.toml"), TINY).unwrap();
    ok(&run(&["study", "s/study.toml", "--out", "s", "--quiet"], d));
    // Its own copy, another study over it with --force: vibromap's file, replaced.
    let other = TINY.replace("133.2", "133.4");
    std::fs::write(d.join("u.toml"), &other).unwrap();
    ok(&run(
        &["study", "u.toml", "--out", "s", "--quiet", "--force"],
        d,
    ));
    assert_eq!(
        std::fs::read_to_string(d.join("s/study.toml")).unwrap(),
        other
    );
}

const SCENARIO: &str = "duration = 0.01\ndt = 1e-5\ncontact = \"spring-dashpot\"\ndrive = \"kinematic\"\nrecord_every = 1e-4\n[params.feed]\nmass = 10.0\ncolumns = 2\nlayers = 2\n[omega]\ninitial = 133.1\n";

/// A scenario replaces its own earlier outputs only under `--force`, and never a file of its
/// names that nothing says it wrote.
#[test]
fn a_scenario_replaces_its_own_outputs_only_with_force() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("sc.toml"), SCENARIO).unwrap();
    ok(&run(&["scenario", "sc.toml", "--out", "o", "--quiet"], d));
    let series = std::fs::read(d.join("o/series.csv")).unwrap();
    refused_in_one_line(
        &run(&["scenario", "sc.toml", "--out", "o", "--quiet"], d),
        &[
            "`--out`: o already holds a scenario (summary.json)",
            "--force",
        ],
    );
    std::fs::write(d.join("o/notes.txt"), "mine").unwrap();
    std::fs::write(d.join("o/plots/notes.svg"), "mine").unwrap();
    ok(&run(
        &["scenario", "sc.toml", "--out", "o", "--quiet", "--force"],
        d,
    ));
    assert_eq!(std::fs::read(d.join("o/series.csv")).unwrap(), series);
    assert!(d.join("o/notes.txt").exists() && d.join("o/plots/notes.svg").exists());
    // A user's series.csv, with no scenario's summary beside it.
    std::fs::create_dir(d.join("u")).unwrap();
    std::fs::write(d.join("u/series.csv"), "t,x\n0,1\n").unwrap();
    refused_in_one_line(
        &run(&["scenario", "sc.toml", "--out", "u", "--quiet"], d),
        &["u/series.csv is in the way", "--force"],
    );
    assert_eq!(
        std::fs::read_to_string(d.join("u/series.csv")).unwrap(),
        "t,x\n0,1\n"
    );
}

/// A conveying chart killed before its manifest is replaced by the same command (it was refused
/// as "already holds a chart"); a finished one needs `--force`.
#[test]
fn a_killed_chart_is_replaced_and_a_finished_one_needs_force() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("chart.toml"),
        "name = \"tiny\"\nomega = 133.2\ngamma = { from = 0.6, to = 2.0, steps = 2 }\nbeta_deg = [30.0]\nfriction = [0.4]\nfeeds = [[1, 1]]\nt_settle = 0.02\nt_average = 0.02\n",
    )
    .unwrap();
    ok(&run(&["conveying-chart", "chart.toml", "--out", "c"], d));
    refused_in_one_line(
        &run(&["conveying-chart", "chart.toml", "--out", "c"], d),
        &[
            "already holds a conveying chart (conveying_chart.csv)",
            "--force",
        ],
    );
    std::fs::remove_file(d.join("c/manifest.json")).unwrap();
    ok(&run(&["conveying-chart", "chart.toml", "--out", "c"], d));
    assert!(d.join("c/manifest.json").exists());
}
