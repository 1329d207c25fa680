//! Issue 12 part A: nothing lost, nothing silently wrong. `merge` refuses an occupied `--out`;
//! damaged derived files of a finished study are caught and rebuilt; `lookup` verifies the
//! journal's checksum; a journal's coverage is validated on load; a lost journal is rebuilt from
//! the chunk files' own headers; stale partial files are swept; `--force` touches only
//! vibromap's own files; SIGTERM during the final write phase exits 143.

use std::path::Path;
use std::process::Stdio;

use crate::common;
use common::TINY;
use common::{command as cmd, forget_last_chunk, ok, refused, send_signal, vibromap, wait_for};
use vibromap::study::record::journal::Journal;

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn study(d: &Path, file: &str, out: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec!["study", file, "--out", out, "--quiet"];
    args.extend_from_slice(extra);
    vibromap(&args, d, &[])
}

/// Every file under `dir` whose name says it is a temporary or partial file.
fn strays(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
                continue;
            }
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            if name.ends_with(".tmp") || name.contains(".partial") {
                out.push(p.display().to_string());
            }
        }
    }
    out
}

fn shards(d: &Path, file: &str, prefix: &str) {
    for k in 1..=2 {
        let shard = format!("{k}/2");
        ok(&study(
            d,
            file,
            &format!("{prefix}{k}"),
            &["--shard", &shard],
        ));
    }
}

#[test]
fn merge_refuses_an_occupied_out_and_force_replaces_only_its_own_files() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    std::fs::write(
        d.join("one.toml"),
        TINY.replace("feed_mass = [10.0, 20.0, 30.0]", "feed_mass = [10.0]")
            .replace("\"tiny\"", "\"one\""),
    )
    .unwrap();
    shards(d, "t.toml", "s");
    shards(d, "one.toml", "o");

    // A user's own results.csv is not overwritten.
    std::fs::create_dir_all(d.join("mine")).unwrap();
    std::fs::write(d.join("mine/results.csv"), "my,own\n1,2\n").unwrap();
    refused(
        &vibromap(&["merge", "s1", "s2", "--out", "mine"], d, &[]),
        &["mine already holds", "results.csv", "--force"],
    );
    assert_eq!(read(&d.join("mine/results.csv")), b"my,own\n1,2\n");

    // A merge of the same study again is a no-op; another study over it is refused.
    ok(&vibromap(&["merge", "s1", "s2", "--out", "m"], d, &[]));
    let o = vibromap(&["merge", "s1", "s2", "--out", "m"], d, &[]);
    ok(&o);
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("nothing to do"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(d.join("m/plots/velocity_map.svg").exists());
    std::fs::write(d.join("m/notes.txt"), "keep").unwrap();
    std::fs::write(d.join("m/plots/notes.txt"), "keep").unwrap();
    refused(
        &vibromap(&["merge", "o1", "o2", "--out", "m"], d, &[]),
        &["m already holds", "study `tiny`", "--force"],
    );
    // --force: the one-mass merge has no velocity map, and the old one must not survive.
    ok(&vibromap(
        &["merge", "o1", "o2", "--out", "m", "--force"],
        d,
        &[],
    ));
    assert!(!d.join("m/plots/velocity_map.svg").exists());
    assert!(!d.join("m/plots/velocity_map.png").exists());
    assert!(d.join("m/plots/velocity_vs_omega.svg").exists());
    assert_eq!(read(&d.join("m/notes.txt")), b"keep");
    assert_eq!(read(&d.join("m/plots/notes.txt")), b"keep");
    ok(&study(d, "one.toml", "single", &[]));
    assert!(read(&d.join("m/results.csv")) == read(&d.join("single/results.csv")));

    // The repair hint of a damaged shard names its --shard.
    std::fs::write(d.join("s2/results.csv"), "index\n").unwrap();
    refused(
        &vibromap(&["merge", "s1", "s2", "--out", "m3"], d, &[]),
        &["s2/results.csv", "--out s2 --shard 2/2 --resume --repair"],
    );
}

#[test]
fn damaged_derived_files_of_a_finished_study_are_caught_and_rebuilt() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    ok(&study(d, "t.toml", "ref", &[]));
    ok(&study(d, "t.toml", "r", &[]));
    let r = d.join("r");
    std::fs::remove_file(r.join("points.csv")).unwrap();
    std::fs::write(r.join("manifest.json"), "{}").unwrap();
    std::fs::remove_file(r.join("plots/velocity_map.png")).unwrap();
    for extra in [&[][..], &["--resume"][..]] {
        let stderr = refused(
            &study(d, "t.toml", "r", extra),
            &[
                "points.csv (missing)",
                "manifest.json",
                "plots/velocity_map.png (missing)",
            ],
        );
        assert!(!stderr.contains("nothing to do"), "{stderr}");
    }
    assert!(!r.join("points.csv").exists(), "a refusal changes nothing");
    let o = study(d, "t.toml", "r", &["--resume", "--repair"]);
    ok(&o);
    assert!(read(&r.join("points.csv")) == read(&d.join("ref/points.csv")));
    assert!(read(&r.join("plots/velocity_map.png")) == read(&d.join("ref/plots/velocity_map.png")));
    assert!(read(&r.join("manifest.json")).len() > 100);
    // And now it is whole again.
    let o = study(d, "t.toml", "r", &[]);
    ok(&o);
    assert!(String::from_utf8_lossy(&o.stderr).contains("nothing to do"));
}

#[test]
fn lookup_refuses_a_results_file_its_journal_does_not_vouch_for() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    ok(&study(d, "t.toml", "r", &[]));
    // Same length, one digit changed: only the checksum can tell.
    let text = String::from_utf8(read(&d.join("r/results.csv"))).unwrap();
    let at = text.find(",-0.0").or_else(|| text.find(",0.0")).unwrap() + 4;
    let mut bytes = text.into_bytes();
    bytes[at] = if bytes[at] == b'9' { b'8' } else { b'9' };
    std::fs::write(d.join("r/results.csv"), &bytes).unwrap();
    for input in ["r", "r/results.csv"] {
        refused(
            &vibromap(
                &["lookup", input, "--targets", "0.1", "--out", "law"],
                d,
                &[],
            ),
            &[
                "r/results.csv",
                "checksum differs from the journal's",
                "--resume --repair",
            ],
        );
    }
    assert!(!d.join("law/control-law.toml").exists());
}

/// Issue 20 item 4: deleting the record must not turn the integrity checks off. A study
/// directory without journal.json (its chunks still there) and a merge directory without
/// merge.json (a merge killed before its record) are refused by `lookup`, `designs` and `plot`
/// with the command that restores the record; a results.csv standing alone is still taken as
/// given.
/// A deleted (or edited) report.html made `lookup` distrust the map and name `--resume
/// --repair` as the fix; the page is not part of the map (issue 20 item 13).
#[test]
fn a_deleted_report_does_not_block_the_map() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    ok(&study(d, "t.toml", "r", &[]));
    std::fs::remove_file(d.join("r/report.html")).unwrap();
    let o = vibromap(&["lookup", "r", "--targets", "0.1", "--out", "law"], d, &[]);
    let e = String::from_utf8_lossy(&o.stderr);
    // The tiny map has no root for the target: that refusal is about the map's contents.
    assert!(
        e.contains("lookup: 3 feed masses") && !e.contains("does not match"),
        "{e}"
    );
    // The damage that matters is still found.
    std::fs::write(d.join("r/points.csv"), "edited").unwrap();
    refused(
        &vibromap(&["lookup", "r", "--targets", "0.1", "--out", "law"], d, &[]),
        &["r/points.csv", "does not match the study's journal"],
    );
}

#[test]
fn a_directory_whose_record_was_deleted_is_not_trusted() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    ok(&study(d, "t.toml", "r", &[]));
    std::fs::remove_file(d.join("r/journal.json")).unwrap();
    for args in [
        vec!["lookup", "r", "--targets", "0.1", "--out", "law"],
        vec!["designs", "r", "--out", "des"],
        vec![
            "plot",
            "r",
            "--x",
            "omega_ss",
            "--y",
            "velocity_mean",
            "--out",
            "p",
        ],
    ] {
        refused(
            &vibromap(&args, d, &[]),
            &["no journal.json", "cannot be verified", "--resume --repair"],
        );
    }
    // What `lookup` says once the map is trusted (the tiny map has no root for the target:
    // that refusal is about the map's contents, not its record).
    let trusted = |o: std::process::Output| {
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(
            e.contains("lookup: 3 feed masses") && !e.contains("cannot be verified"),
            "{e}"
        );
    };
    // The repair named restores the record, and the map is usable again.
    ok(&study(d, "t.toml", "r", &["--resume", "--repair"]));
    trusted(vibromap(
        &["lookup", "r", "--targets", "0.1", "--out", "law"],
        d,
        &[],
    ));
    // A merge without its merge.json.
    ok(&study(d, "t.toml", "s1", &["--shard", "1/2"]));
    ok(&study(d, "t.toml", "s2", &["--shard", "2/2"]));
    ok(&vibromap(&["merge", "s1", "s2", "--out", "m"], d, &[]));
    std::fs::remove_file(d.join("m/merge.json")).unwrap();
    refused(
        &vibromap(
            &["lookup", "m", "--targets", "0.1", "--out", "law2"],
            d,
            &[],
        ),
        &["neither journal.json nor merge.json", "vibromap merge"],
    );
    // Issue 20 item 3: refining a map with another machine is refused, by the map's
    // fingerprint where it has a manifest, by its rows where it stands alone.
    std::fs::write(
        d.join("other.toml"),
        format!("{TINY}\n[params.feed]\nfriction = 0.1\n"),
    )
    .unwrap();
    refused(
        &vibromap(
            &[
                "lookup",
                "r",
                "--study",
                "other.toml",
                "--targets",
                "0.1",
                "--out",
                "law4",
            ],
            d,
            &[],
        ),
        &[
            "`--study`: other.toml is not the study the map was made with",
            "fingerprint",
        ],
    );
    std::fs::write(
        d.join("grid.toml"),
        TINY.replace("omega = [133.2, 138.0]", "omega = [133.2, 139.0]"),
    )
    .unwrap();
    // A results.csv on its own (another tool's, or copied out) is taken as given.
    std::fs::create_dir_all(d.join("alone")).unwrap();
    std::fs::copy(d.join("r/results.csv"), d.join("alone/results.csv")).unwrap();
    trusted(vibromap(
        &[
            "lookup",
            "alone/results.csv",
            "--study",
            "t.toml",
            "--targets",
            "0.1",
            "--out",
            "law3",
        ],
        d,
        &[],
    ));
    refused(
        &vibromap(
            &[
                "lookup",
                "alone/results.csv",
                "--study",
                "grid.toml",
                "--targets",
                "0.1",
                "--out",
                "law5",
            ],
            d,
            &[],
        ),
        &["`--study`: row 2", "is not instance 2 of study `tiny`"],
    );
}

fn edit_journal(out: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let p = out.join("journal.json");
    let mut v: serde_json::Value = serde_json::from_slice(&read(&p)).unwrap();
    f(&mut v);
    std::fs::write(&p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
}

#[test]
fn a_duplicated_chunk_entry_is_a_named_error_and_repair_rebuilds_the_journal() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    ok(&study(d, "t.toml", "ref", &[]));
    ok(&study(d, "t.toml", "r", &["--chunk-size", "2"]));
    let r = d.join("r");
    std::fs::remove_file(r.join("results.csv")).unwrap();
    edit_journal(&r, |v| {
        v["results"] = serde_json::Value::Null;
    });
    let log = String::from_utf8(read(&r.join("journal.log"))).unwrap();
    let first = log.lines().next().unwrap().to_string();
    std::fs::write(r.join("journal.log"), format!("{first}\n{log}")).unwrap();
    let err = Journal::load(&r).unwrap_err();
    assert!(err.0.contains("chunk 0 twice"), "{err}");
    refused(
        &study(d, "t.toml", "r", &["--resume"]),
        &["journal.log", "lists chunk 0 twice", "--resume --repair"],
    );
    let o = study(d, "t.toml", "r", &["--resume", "--repair"]);
    ok(&o);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("recovered 6 of 6 chunk files"), "{stderr}");
    assert!(read(&r.join("results.csv")) == read(&d.join("ref/results.csv")));
    let j = Journal::load(&r).unwrap().unwrap();
    assert_eq!((j.chunks.len(), j.instances_done()), (6, 12));
}

#[test]
fn a_lost_or_damaged_journal_is_rebuilt_from_the_chunks_it_can_verify() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    std::fs::write(d.join("other.toml"), TINY.replace("138.0", "139.0")).unwrap();
    ok(&study(d, "t.toml", "ref", &[]));
    ok(&study(d, "other.toml", "other", &["--chunk-size", "2"]));
    ok(&study(d, "t.toml", "r", &["--chunk-size", "2"]));
    let r = d.join("r");

    // Lost: refused with the repair named, then rebuilt from all six chunks.
    std::fs::remove_file(r.join("journal.json")).unwrap();
    refused(
        &study(d, "t.toml", "r", &["--resume"]),
        &["no journal.json", "--resume --repair"],
    );
    let o = study(d, "t.toml", "r", &["--resume", "--repair"]);
    ok(&o);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("recovered 6 of 6 chunk files (12 of 12 instances)"),
        "{stderr}"
    );
    assert!(read(&r.join("results.csv")) == read(&d.join("ref/results.csv")));

    // Damaged, with one chunk edited and one from another study: those two are computed again.
    std::fs::write(r.join("journal.json"), "{\"format\": 1, \"chun").unwrap();
    let c1 = r.join("chunks/chunk-000001.csv");
    let text = String::from_utf8(read(&c1)).unwrap();
    std::fs::write(&c1, text.replacen("unsettled", "ok", 1)).unwrap();
    std::fs::copy(
        d.join("other/chunks/chunk-000004.csv"),
        r.join("chunks/chunk-000004.csv"),
    )
    .unwrap();
    refused(
        &study(d, "t.toml", "r", &["--resume"]),
        &["journal.json is damaged", "--resume --repair"],
    );
    let o = study(d, "t.toml", "r", &["--resume", "--repair"]);
    ok(&o);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("recovered 4 of 6 chunk files (8 of 12 instances)")
            && stderr
                .contains("chunks/chunk-000001.csv (its rows do not match its header's checksum")
            && stderr.contains("chunks/chunk-000004.csv (written for another study"),
        "{stderr}"
    );
    assert!(read(&r.join("results.csv")) == read(&d.join("ref/results.csv")));
    assert!(read(&r.join("points.csv")) == read(&d.join("ref/points.csv")));
}

#[test]
fn chunk_files_without_a_header_are_still_read_and_refused_for_recovery() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    ok(&study(d, "t.toml", "ref", &[]));
    ok(&study(d, "t.toml", "r", &["--chunk-size", "4"]));
    let r = d.join("r");
    // Make every chunk look like an older vibromap's: no header line, journal sums to match.
    let mut j = Journal::load(&r).unwrap().unwrap();
    for c in &mut j.chunks {
        let p = r.join(&c.file);
        let text = String::from_utf8(read(&p)).unwrap();
        assert!(
            text.starts_with('#'),
            "a chunk starts with its header: {text}"
        );
        let body = text.split_once('\n').unwrap().1.to_string();
        std::fs::write(&p, &body).unwrap();
        c.sum = vibromap::study::record::sums::FileSum::of(body.as_bytes());
    }
    j.results = None;
    j.save(&r).unwrap();
    j.rewrite_log(&r).unwrap();
    std::fs::remove_file(r.join("results.csv")).unwrap();
    ok(&study(d, "t.toml", "r", &["--resume"]));
    assert!(read(&r.join("results.csv")) == read(&d.join("ref/results.csv")));
    // Without their journal, such chunks cannot be verified: named and computed again.
    std::fs::remove_file(r.join("journal.json")).unwrap();
    let o = study(d, "t.toml", "r", &["--resume", "--repair"]);
    ok(&o);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("recovered 0 of 3 chunk files")
            && stderr.contains("chunks/chunk-000000.csv (no header: written by an older vibromap"),
        "{stderr}"
    );
    assert!(read(&r.join("results.csv")) == read(&d.join("ref/results.csv")));
}

#[test]
fn stale_partial_and_temporary_files_are_removed_by_the_next_run() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    ok(&study(d, "t.toml", "r", &["--chunk-size", "2"]));
    let r = d.join("r");
    forget_last_chunk(&r);
    for f in [
        "plots/velocity_map.partial-4242.svg",
        "plots/velocity_vs_omega.partial-77.png",
        ".results.csv.tmp",
        ".journal.json.tmp",
        "chunks/.chunk-000005.csv.tmp",
    ] {
        std::fs::write(r.join(f), "half").unwrap();
    }
    // Not of vibromap's naming: stays.
    std::fs::write(r.join("plots/my.partial-notes.svg"), "mine").unwrap();
    std::fs::write(r.join(".my.tmp"), "mine").unwrap();
    ok(&study(d, "t.toml", "r", &["--resume"]));
    let mut left = strays(&r);
    left.sort();
    assert_eq!(
        left,
        vec![
            r.join(".my.tmp").display().to_string(),
            r.join("plots/my.partial-notes.svg").display().to_string()
        ]
    );
}

#[test]
fn force_keeps_user_files_in_plots_and_chunks() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    ok(&study(d, "t.toml", "r", &[]));
    let r = d.join("r");
    std::fs::write(r.join("plots/notes.txt"), "mine").unwrap();
    std::fs::write(r.join("chunks/README"), "mine").unwrap();
    std::fs::write(r.join("notes.txt"), "mine").unwrap();
    ok(&study(d, "t.toml", "r", &["--force"]));
    for f in ["plots/notes.txt", "chunks/README", "notes.txt"] {
        assert_eq!(read(&r.join(f)), b"mine", "{f}");
    }
    assert!(r.join("results.csv").exists() && r.join("plots/velocity_map.svg").exists());
}

const SCENARIO: &str = r#"
duration = 0.05
dt = 1e-5
contact = "spring-dashpot"
drive = "kinematic"
record_every = 1e-4
zoom = [[0.01, 0.02], [0.03, 0.04]]
[params.feed]
mass = 10.0
columns = 2
layers = 2
[omega]
initial = 133.1
changes = [{ at = 0.01, to = 138.04, over = 0.02 }]
"#;

#[test]
fn a_scenario_rerun_removes_its_stale_plots_and_stays_out_of_study_directories() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("sc.toml"), SCENARIO).unwrap();
    let one = SCENARIO.replace(
        "zoom = [[0.01, 0.02], [0.03, 0.04]]",
        "zoom = [[0.01, 0.02]]",
    );
    std::fs::write(d.join("sc1.toml"), one).unwrap();
    ok(&vibromap(
        &["scenario", "sc.toml", "--out", "s", "--quiet"],
        d,
        &[],
    ));
    assert!(d.join("s/plots/forces_zoom2.svg").exists());
    // Another scenario over it: refused, then under --force the old one's files all go first.
    refused(
        &vibromap(&["scenario", "sc1.toml", "--out", "s", "--quiet"], d, &[]),
        &["s already holds a scenario", "--force"],
    );
    ok(&vibromap(
        &["scenario", "sc1.toml", "--out", "s", "--quiet", "--force"],
        d,
        &[],
    ));
    assert!(d.join("s/plots/forces_zoom1.svg").exists());
    assert!(!d.join("s/plots/forces_zoom2.svg").exists());
    assert!(!d.join("s/plots/forces_zoom2.png").exists());

    std::fs::write(d.join("t.toml"), TINY).unwrap();
    ok(&study(d, "t.toml", "r", &[]));
    refused(
        &vibromap(&["scenario", "sc.toml", "--out", "r", "--quiet"], d, &[]),
        &["r holds the outputs of a study", "--out"],
    );
    assert!(!d.join("r/series.csv").exists());
}

#[test]
fn sigterm_during_the_final_write_phase_exits_143_and_leaves_no_half_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    ok(&study(d, "t.toml", "ref", &[]));
    let child = cmd(
        &["study", "t.toml", "--out", "s", "--quiet"],
        d,
        &[("VIBROMAP_TEST_WRITE_DELAY_MS", "150")],
    )
    .stdout(Stdio::null())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    let s = d.join("s");
    wait_for("results.csv written", || s.join("results.csv").exists());
    send_signal(&child, "TERM");
    let o = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(128 + 15), "{stderr}");
    assert!(
        stderr.contains("interrupted by SIGTERM while writing the outputs")
            && stderr.contains("vibromap study t.toml --out s --resume"),
        "{stderr}"
    );
    assert_eq!(strays(&s), Vec::<String>::new());
    assert!(
        !s.join("manifest.json").exists(),
        "stopped before the manifest"
    );
    let j = Journal::load(&s).unwrap().unwrap();
    assert!(j.all_chunks_done() && j.results.is_none());
    ok(&study(d, "t.toml", "s", &["--resume"]));
    assert!(read(&s.join("results.csv")) == read(&d.join("ref/results.csv")));
    assert!(read(&s.join("points.csv")) == read(&d.join("ref/points.csv")));
}
