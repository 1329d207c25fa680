//! Issue 12 part B: input validation, size limits and messages, through the CLI and the library.
//! Every refusal exits with status 2 and one `error:` line naming the key, the value and the fix
//! (docs/BAD-INPUT.md, "Input limits and messages"). Cases that used to hang or abort run under a
//! timeout, so a regression fails instead of stalling the suite.

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::common;
use common::TINY;
use common::{ok, refused_in_one_line as refused, run as vibromap};
use vibromap::study::Study;

/// Run the binary with a wall-clock limit: a hang or an abort becomes a test failure.
fn run_limited(args: &[&str], dir: &Path, limit: Duration) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_vibromap"))
        .args(args)
        .current_dir(dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if started.elapsed() > limit {
            child.kill().unwrap();
            let o = child.wait_with_output().unwrap();
            panic!(
                "`vibromap {}` still running after {:?}: {}",
                args.join(" "),
                limit,
                String::from_utf8_lossy(&o.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A study file written into `d` as `bad.toml`, run with `extra` flags, must be refused.
fn study_refused(d: &Path, text: &str, extra: &[&str], must: &[&str]) -> String {
    std::fs::write(d.join("bad.toml"), text).unwrap();
    let mut args = vec!["study", "bad.toml", "--out", "res", "--quiet"];
    args.extend_from_slice(extra);
    let e = refused(&run_limited(&args, d, Duration::from_secs(60)), must);
    assert!(
        !d.join("res").exists(),
        "a refused study created its output directory"
    );
    e
}

/// The study's message, which is what these tests check.
fn parse(text: &str) -> Result<Study, String> {
    Study::from_toml_str(text, "t").map_err(|e| e.to_string())
}

#[test]
fn duplicated_axis_values_are_refused_with_the_value_and_axis_named() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let e = study_refused(
        d,
        &TINY.replace("[133.2, 138.0]", "[133.0, 133.0]"),
        &[],
        &["`axes.omega`", "133", "2 times", "replicas"],
    );
    eprintln!("{e}");
    study_refused(
        d,
        &TINY.replace("[133.2, 138.0]", "{ from = 130, to = 130, steps = 3 }"),
        &[],
        &["`axes.omega`", "130", "3 times"],
    );
    study_refused(
        d,
        &TINY.replace("[10.0, 20.0, 30.0]", "[10.0, 20.0, 10.0]"),
        &[],
        &["`axes.feed_mass`", "10", "2 times"],
    );
    // -0 and 0 are the same mass.
    assert!(parse("[axes]\nfeed_mass = [0.0, -0.0]\n")
        .unwrap_err()
        .contains("`axes.feed_mass`"));
    // Distinct values, and one value given once, stay fine.
    parse("[axes]\nomega = [133.0, 133.5]\n").unwrap();
    parse("[axes]\nomega = { from = 130, to = 130, steps = 1 }\n").unwrap();
}

#[test]
fn axis_tables_refuse_unknown_keys_and_say_what_was_meant() {
    let typo =
        parse("[axes]\nomega = { from = 130, to = 140, steps = 3, typo = \"x\" }\n").unwrap_err();
    assert!(
        typo.contains("`axes.omega`") && typo.contains("`typo`"),
        "{typo}"
    );
    assert!(typo.contains("`from`, `to` and `steps`"), "{typo}");
    let step = parse("[axes]\nomega = { from = 130, to = 140, step = 0.5 }\n").unwrap_err();
    assert!(
        step.contains("`axes.omega`") && step.contains("did you mean `steps`"),
        "{step}"
    );
    let missing = parse("[axes]\nfeed_mass = { from = 10, steps = 3 }\n").unwrap_err();
    assert!(
        missing.contains("`axes.feed_mass`") && missing.contains("missing `to`"),
        "{missing}"
    );
    // steps = 1 keeps one value; `to` must then equal `from` instead of being dropped unseen.
    let one = parse("[axes]\nomega = { from = 130, to = 140, steps = 1 }\n").unwrap_err();
    assert!(
        one.contains("`axes.omega`") && one.contains("steps = 1") && one.contains("140"),
        "{one}"
    );
    let ty = parse("[axes]\nomega = \"fast\"\n").unwrap_err();
    assert!(ty.contains("a list of numbers or { from"), "{ty}");
    // Through the CLI: exit 2, one line, nothing created.
    let dir = tempfile::tempdir().unwrap();
    study_refused(
        dir.path(),
        &TINY.replace(
            "[133.2, 138.0]",
            "{ from = 133.2, to = 138.0, steps = 2, typo = \"x\" }",
        ),
        &[],
        &["`typo`", "`axes.omega`"],
    );
    // The shipped range form still parses to the same grid.
    let s = parse("[axes]\nomega = { from = 128.0, to = 141.0, steps = 53 }\n").unwrap();
    assert_eq!(s.omega.len(), 53);
    assert_eq!((s.omega[0], s.omega[52]), (128.0, 141.0));
}

#[test]
fn study_names_must_be_plain_file_names() {
    for bad in ["../../../x", "a/b", "..", ".", "", "a\\b", "x\0y"] {
        let text = format!("name = {}\n", toml::Value::String(bad.into()));
        let e = parse(&text).unwrap_err();
        assert!(
            e.contains("`name`") && e.contains("plain file name"),
            "{bad:?}: {e}"
        );
    }
    parse("name = \"my-map_2.v1\"\n").unwrap();
    // lookup would have written `lookup-../../../x` outside the working directory.
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("work");
    std::fs::create_dir(&d).unwrap();
    std::fs::write(
        d.join("s.toml"),
        TINY.replace("name = \"tiny\"", "name = \"../../esc\""),
    )
    .unwrap();
    refused(
        &vibromap(&["lookup", "s.toml", "--targets", "0.1"], &d),
        &["`name`", "plain file name"],
    );
    assert!(!dir.path().join("esc").exists() && !dir.path().join("lookup-..").exists());
}

#[test]
fn studies_beyond_the_size_limit_are_refused_up_front() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let huge = TINY.replace(
        "[133.2, 138.0]",
        "{ from = 100.0, to = 150.0, steps = 1000000000 }",
    );
    for extra in [&[][..], &["--dry-run"][..]] {
        let e = study_refused(
            d,
            &huge,
            extra,
            &["6000000000 instances", "10000000", "limit"],
        );
        eprintln!("{e}");
    }
    study_refused(
        d,
        &TINY.replace("replicas = 2", "replicas = 4000000000"),
        &[],
        &["`replicas`", "24000000000 instances", "10000000"],
    );
    // A large study within the limit: the dry run sizes it without building its grid.
    std::fs::write(
        d.join("big.toml"),
        TINY.replace(
            "[133.2, 138.0]",
            "{ from = 100.0, to = 150.0, steps = 1000000 }",
        ),
    )
    .unwrap();
    let o = run_limited(
        &[
            "study",
            "big.toml",
            "--out",
            "big",
            "--dry-run",
            "--shard",
            "2/3",
        ],
        d,
        Duration::from_secs(120),
    );
    ok(&o);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("2000000 instances"), "{out}");
    assert!(!d.join("big").exists());
}

#[test]
fn other_commands_refuse_sizes_beyond_their_limits() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let lim = Duration::from_secs(30);
    refused(
        &run_limited(&["frf", "--steps", "1000000000", "--out", "f"], d, lim),
        &["`--steps`", "1000000000", "1000000"],
    );
    assert!(!d.join("f").exists());
    refused(
        &run_limited(
            &[
                "simulate",
                "--replicas",
                "4000000000",
                "--t-settle",
                "0",
                "--t-average",
                "0.01",
            ],
            d,
            lim,
        ),
        &["`--replicas`", "4000000000", "100000"],
    );
}

#[test]
fn step_counts_beyond_the_bound_are_refused_with_the_count() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let lim = Duration::from_secs(30);
    let e = refused(
        &run_limited(&["simulate", "--dt", "1e-300"], d, lim),
        &["`dt`", "steps per instance", "1e10", "t_settle"],
    );
    eprintln!("{e}");
    study_refused(
        d,
        &TINY.replace("dt = 1e-5", "dt = 1e-300"),
        &["--dry-run"],
        &["`dt`", "steps per instance", "1e10"],
    );
    study_refused(
        d,
        &TINY.replace("t_settle = 0.02", "t_settle = 1e9"),
        &[],
        &["`t_settle`", "steps per instance"],
    );
}

#[test]
fn simulate_series_target_is_checked_before_computing_and_leaves_no_partial() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::create_dir(d.join("s")).unwrap();
    let lim = Duration::from_secs(30);
    // An existing directory: refused at once (the run would take minutes), nothing left.
    let started = Instant::now();
    refused(
        &run_limited(&["simulate", "--series", "s"], d, lim),
        &["`--series`", "is a directory"],
    );
    assert!(started.elapsed() < Duration::from_secs(10));
    // A folder that does not exist, or a file where a folder should be.
    std::fs::write(d.join("file"), "x").unwrap();
    refused(
        &run_limited(&["simulate", "--series", "file/s.csv"], d, lim),
        &["`--series`", "file/s.csv"],
    );
    refused(
        &run_limited(&["simulate", "--series", "nodir/s.csv"], d, lim),
        &["`--series`", "nodir/s.csv"],
    );
    let names: Vec<_> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        names.iter().all(|n| !n.contains("partial")),
        "left behind: {names:?}"
    );
    // frf's unusable --out is bad input too (2), as for every command.
    refused(
        &run_limited(&["frf", "--out", "file"], d, lim),
        &["`--out`", "file"],
    );
    // A good series still works and leaves only the file.
    ok(&run_limited(
        &[
            "simulate",
            "--series",
            "ok.csv",
            "--t-settle",
            "0",
            "--t-average",
            "0.01",
            "--settle-window",
            "0",
        ],
        d,
        lim,
    ));
    assert!(d.join("ok.csv").is_file());
    assert!(std::fs::read_dir(d).unwrap().all(|e| !e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .contains("partial")));
}

#[test]
fn bench_refuses_infinite_seconds_and_an_empty_batch_range() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let lim = Duration::from_secs(30);
    refused(
        &run_limited(&["bench", "--backend", "cpu", "--seconds", "inf"], d, lim),
        &["`--seconds`", "finite"],
    );
    refused(
        &run_limited(&["bench", "--backend", "cpu", "--seconds", "1e12"], d, lim),
        &["`--seconds`", "at most 3600 s"],
    );
    refused(
        &run_limited(&["bench", "--backend", "cpu", "--max-batch", "0"], d, lim),
        &["`--max-batch`", "at least 1"],
    );
}

#[test]
fn lookup_on_a_one_mass_map_names_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("one.toml"),
        TINY.replace("[10.0, 20.0, 30.0]", "[20.0]"),
    )
    .unwrap();
    let o = vibromap(&["lookup", "one.toml", "--targets", "0.1", "--quiet"], d);
    let e = refused(&o, &["2 feed masses", "axes.feed_mass"]);
    assert!(!e.contains("unreachable"), "{e}");
}

#[test]
fn scenarios_beyond_the_step_and_record_bounds_are_refused() {
    // The fuzzer's find: `duration = 1e300` parsed and would have run for ever.
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("studies/scenarios");
    let text = std::fs::read_to_string(base.join("direction-left-to-right.toml")).unwrap();
    let parse = |t: &str| vibromap::control::scenario::Scenario::from_toml_str(t, "s", &base, None);
    parse(&text).unwrap();
    let long = format!(
        "duration = 1e300\n{}",
        text.lines()
            .filter(|l| !l.starts_with("duration"))
            .collect::<Vec<_>>()
            .join("\n")
    );
    let e = parse(&long).unwrap_err().to_string();
    assert!(e.contains("`dt`") && e.contains("steps per run"), "{e}");
    let dense = format!(
        "duration = 1e5\nrecord_every = 1e-4\n{}",
        text.lines()
            .filter(|l| !l.starts_with("duration") && !l.starts_with("record_every"))
            .collect::<Vec<_>>()
            .join("\n")
    );
    let e = parse(&dense).unwrap_err().to_string();
    assert!(
        e.contains("`record_every`") && e.contains("10000000 records"),
        "{e}"
    );
}

/// Issue 20 item 9: a top-level `contact`/`drive` silently beat `[params]`; where the two
/// disagree (and the table's value is not the default) the study is refused.
#[test]
fn a_shorthand_that_disagrees_with_its_params_key_is_refused() {
    for (text, must) in [
        (
            "contact = \"paper\"\n[params.feed]\ncontact = \"spring-dashpot\"\n",
            "`contact` = \"paper\" and `params.feed.contact` = \"spring-dashpot\" disagree",
        ),
        (
            "drive = \"motor\"\n[params.motor]\ndrive = \"kinematic\"\n",
            "`drive` = \"motor\" and `params.motor.drive` = \"kinematic\" disagree",
        ),
    ] {
        let e = vibromap::study::Study::from_toml_str(text, "t")
            .unwrap_err()
            .to_string();
        assert!(e.contains(must), "{e}");
    }
    // Agreeing, or the shorthand alone, is fine.
    assert!(vibromap::study::Study::from_toml_str(
        "contact = \"spring-dashpot\"\n[params.feed]\ncontact = \"spring-dashpot\"\n",
        "t"
    )
    .is_ok());
}
