//! One rule for every command that writes (issue 20 item 1, in part): an `--out` that holds
//! another kind of vibromap output is refused with the fix, before anything is written, and
//! nothing there is replaced; the root of the file system is never an output directory.

mod common;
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
}
