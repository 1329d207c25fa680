//! Shards and merge: shards merged give the single run's results.csv byte for byte, points.csv and
//! plots; merge refuses gaps, overlaps, unfinished shards and shards of different studies.

use std::path::Path;

use crate::common;
use crate::common::TINY;
use common::{forget_last_chunk, ok, refused, run as vibromap};

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn merged_shards_equal_a_single_run_and_merge_checks_coverage() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    std::fs::write(d.join("other.toml"), TINY.replace("138.0", "139.0")).unwrap();
    ok(&vibromap(
        &["study", "t.toml", "--out", "single", "--quiet"],
        d,
    ));
    for k in 1..=3 {
        // Different chunk sizes per shard: the layout must not matter either.
        let (shard, out, chunk) = (format!("{k}/3"), format!("s{k}"), format!("{k}"));
        ok(&vibromap(
            &[
                "study",
                "t.toml",
                "--out",
                &out,
                "--quiet",
                "--shard",
                &shard,
                "--chunk-size",
                &chunk,
            ],
            d,
        ));
    }
    let shard_rows = String::from_utf8(read(&d.join("s2/results.csv"))).unwrap();
    assert_eq!(
        shard_rows.lines().count(),
        1 + 4,
        "shard 2/3 of 12 instances holds 4"
    );

    ok(&vibromap(
        &["merge", "s3", "s1", "s2", "--out", "merged"],
        d,
    ));
    assert!(
        read(&d.join("merged/results.csv")) == read(&d.join("single/results.csv")),
        "merged results.csv differs from the single run"
    );
    assert_eq!(
        read(&d.join("merged/points.csv")),
        read(&d.join("single/points.csv"))
    );
    assert_eq!(
        read(&d.join("merged/plots/velocity_map.svg")),
        read(&d.join("single/plots/velocity_map.svg"))
    );
    let m: serde_json::Value =
        serde_json::from_slice(&read(&d.join("merged/manifest.json"))).unwrap();
    assert_eq!(m["instances"], 12);
    assert_eq!(m["shards"].as_array().unwrap().len(), 3);
    assert!(m["shards"][0]["wall_time_s"].as_f64().unwrap() >= 0.0);

    refused(
        &vibromap(&["merge", "s1", "s3", "--out", "m2"], d),
        &["gap", "4 of 12", "missing shard(s) 2/3"],
    );
    refused(
        &vibromap(&["merge", "s1", "s2", "s3", "s2", "--out", "m2"], d),
        &["overlap", "s2"],
    );
    refused(
        &vibromap(&["merge", "single", "s1", "--out", "m2"], d),
        &["overlap"],
    );
    ok(&vibromap(
        &[
            "study",
            "other.toml",
            "--out",
            "o1",
            "--quiet",
            "--shard",
            "1/3",
        ],
        d,
    ));
    refused(
        &vibromap(&["merge", "s2", "s3", "o1", "--out", "m2"], d),
        &["differ", "o1"],
    );
    refused(
        &vibromap(&["merge", "t.toml", "--out", "m2"], d),
        &["not a directory"],
    );
    std::fs::create_dir(d.join("empty")).unwrap();
    refused(
        &vibromap(&["merge", "empty", "--out", "m2"], d),
        &["no journal.json"],
    );
    refused(
        &vibromap(&["merge", "s1", "s2", "s3", "--out", "s1"], d),
        &["journal"],
    );
}

#[test]
fn an_unfinished_shard_is_not_merged() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    ok(&vibromap(
        &[
            "study", "t.toml", "--out", "s1", "--quiet", "--shard", "1/2",
        ],
        d,
    ));
    ok(&vibromap(
        &[
            "study",
            "t.toml",
            "--out",
            "s2",
            "--quiet",
            "--shard",
            "2/2",
            "--chunk-size",
            "2",
        ],
        d,
    ));
    // Forget its last chunk, as a kill before the journal named it would.
    forget_last_chunk(&d.join("s2"));
    refused(
        &vibromap(&["merge", "s1", "s2", "--out", "m"], d),
        &["not finished", "4 of 6", "--shard 2/2 --resume"],
    );
    ok(&vibromap(
        &[
            "study", "t.toml", "--out", "s2", "--quiet", "--shard", "2/2", "--resume",
        ],
        d,
    ));
    ok(&vibromap(&["merge", "s1", "s2", "--out", "m"], d));
    ok(&vibromap(
        &["study", "t.toml", "--out", "single", "--quiet"],
        d,
    ));
    assert!(read(&d.join("m/results.csv")) == read(&d.join("single/results.csv")));
    // A damaged shard file is named in a sentence (it read "results.csv is checksum differs").
    let mut bytes = read(&d.join("s1/results.csv"));
    let last = bytes.len() - 2;
    bytes[last] = if bytes[last] == b'1' { b'2' } else { b'1' };
    std::fs::write(d.join("s1/results.csv"), bytes).unwrap();
    refused(
        &vibromap(&["merge", "s1", "s2", "--out", "m3"], d),
        &["s1/results.csv does not match its journal (checksum differs"],
    );
}

/// Edit `dir/journal.json` as JSON.
fn edit_journal(dir: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let path = dir.join("journal.json");
    let mut j: serde_json::Value = serde_json::from_slice(&read(&path)).unwrap();
    edit(&mut j);
    std::fs::write(&path, serde_json::to_string_pretty(&j).unwrap()).unwrap();
}

#[test]
fn a_hand_edited_journal_without_sessions_is_a_named_error_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    ok(&vibromap(
        &["study", "t.toml", "--out", "single", "--quiet"],
        d,
    ));
    // `sessions: []` in a finished study.
    std::fs::create_dir(d.join("a")).unwrap();
    for f in ["journal.json", "results.csv"] {
        std::fs::copy(d.join("single").join(f), d.join("a").join(f)).unwrap();
    }
    std::fs::create_dir(d.join("a/chunks")).unwrap();
    for e in std::fs::read_dir(d.join("single/chunks")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), d.join("a/chunks").join(e.file_name())).unwrap();
    }
    edit_journal(&d.join("a"), |j| j["sessions"] = serde_json::json!([]));
    refused(
        &vibromap(&["merge", "a", "--out", "m"], d),
        &["a/journal.json", "`sessions: []`", "edited or damaged"],
    );
    // Before: a journal with no sessions and nothing in it (a shard that owns no instance, no
    // chunks) passed every check and `merge` panicked ("a finished shard has a session").
    std::fs::create_dir(d.join("empty")).unwrap();
    std::fs::copy(d.join("single/journal.json"), d.join("empty/journal.json")).unwrap();
    edit_journal(&d.join("empty"), |j| {
        j["shard"] = serde_json::json!({"k": 13, "n": 13});
        j["instances"] = 0.into();
        j["chunks"] = serde_json::json!([]);
        j["sessions"] = serde_json::json!([]);
    });
    refused(
        &vibromap(&["merge", "empty", "single", "--out", "m"], d),
        &[
            "empty/journal.json",
            "`shard` 13/13",
            "owns none",
            "edited or damaged",
        ],
    );
    assert!(!d.join("m/results.csv").exists());
}
