//! The bad-input table of docs/BAD-INPUT.md, through the CLI: every case exits with status 2 and a
//! message naming the problem and the way out, and leaves what was already computed untouched.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common;
use common::TINY;
use common::{forget_last_chunk, ok, refused_in_one_line as refused, run as vibromap, wait_for};

/// Every file under `dir` with its bytes: to show that a refused command changed nothing.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(
                    p.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

#[test]
fn bad_study_files_are_refused_and_leave_a_finished_study_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    ok(&vibromap(
        &["study", "t.toml", "--out", "res", "--quiet"],
        d,
    ));
    let before = snapshot(&d.join("res"));
    let cases: [(&str, String, &[&str]); 8] = [
        (
            "malformed TOML",
            TINY.replace("[axes]", "[axes"),
            &["line 10", "column"],
        ),
        (
            "unknown key",
            TINY.replace("replicas", "replica"),
            &["replica", "unknown field"],
        ),
        (
            "wrong type",
            TINY.replace("replicas = 2", "replicas = \"two\""),
            &["replicas", "line 3"],
        ),
        (
            "empty axis",
            TINY.replace("omega = [133.2, 138.0]", "omega = []"),
            &["axes.omega", "empty"],
        ),
        (
            "non-finite value",
            TINY.to_owned() + "[params.feed]\nstiffness = nan\n",
            &["params.feed.stiffness", "finite"],
        ),
        (
            "non-physical value",
            TINY.to_owned() + "[params.feed]\nrestitution = 1.5\n",
            &["params.feed.restitution", "(0, 1]"],
        ),
        (
            "negative axis value",
            TINY.replace("10.0, 20.0", "-10.0, 20.0"),
            &["axes.feed_mass", ">= 0"],
        ),
        (
            "step beyond the stability limit",
            TINY.replace("dt = 1e-5", "dt = 1e-3")
                .replace("t_average = 0.02", "t_average = 1.0"),
            &["`dt`", "stability limit", "k_s", "use dt <="],
        ),
    ];
    for (what, text, must) in cases {
        std::fs::write(d.join("bad.toml"), text).unwrap();
        let e = refused(
            &vibromap(
                &["study", "bad.toml", "--out", "res", "--quiet", "--resume"],
                d,
            ),
            must,
        );
        eprintln!("{what}: {e}");
        assert_eq!(
            snapshot(&d.join("res")),
            before,
            "{what} changed the finished study"
        );
    }
}

#[test]
fn output_directories_that_cannot_be_used_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    std::fs::write(d.join("other.toml"), TINY.replace("138.0", "139.0")).unwrap();
    std::fs::write(d.join("file"), "not a directory").unwrap();
    refused(
        &vibromap(&["study", "t.toml", "--out", "file/res", "--quiet"], d),
        &["`--out`", "file/res"],
    );

    ok(&vibromap(
        &["study", "t.toml", "--out", "res", "--quiet"],
        d,
    ));
    let before = snapshot(&d.join("res"));
    // The same finished study again is a no-op; another study is refused.
    let again = vibromap(&["study", "t.toml", "--out", "res", "--quiet"], d);
    ok(&again);
    assert!(String::from_utf8_lossy(&again.stderr).contains("nothing to do"));
    refused(
        &vibromap(&["study", "other.toml", "--out", "res", "--quiet"], d),
        &["already holds another study", "--resume", "--force"],
    );
    refused(
        &vibromap(
            &["study", "other.toml", "--out", "res", "--quiet", "--resume"],
            d,
        ),
        &["another study", "--force"],
    );
    refused(
        &vibromap(
            &[
                "study", "t.toml", "--out", "res", "--quiet", "--resume", "--shard", "1/2",
            ],
            d,
        ),
        &["no --shard"],
    );
    assert_eq!(snapshot(&d.join("res")), before);
    // The same study, unfinished, is continued only on request.
    ok(&vibromap(
        &[
            "study",
            "t.toml",
            "--out",
            "part",
            "--quiet",
            "--chunk-size",
            "4",
        ],
        d,
    ));
    forget_last_chunk(&d.join("part"));
    refused(
        &vibromap(&["study", "t.toml", "--out", "part", "--quiet"], d),
        &[
            "already holds study `tiny` (8 of 12 instances done)",
            "use --resume to continue it or --force",
        ],
    );
    // Outputs without a journal (an older run, or a merge) cannot be continued either.
    std::fs::create_dir(d.join("old")).unwrap();
    std::fs::write(d.join("old/results.csv"), "index\n").unwrap();
    refused(
        &vibromap(
            &["study", "t.toml", "--out", "old", "--quiet", "--resume"],
            d,
        ),
        &["no journal.json", "--force"],
    );
    // --force overwrites the study's files and nothing else.
    std::fs::write(d.join("res/notes.txt"), "mine").unwrap();
    ok(&vibromap(
        &["study", "other.toml", "--out", "res", "--quiet", "--force"],
        d,
    ));
    assert_eq!(
        std::fs::read_to_string(d.join("res/notes.txt")).unwrap(),
        "mine"
    );
}

#[test]
fn damaged_chunks_and_a_truncated_results_file_are_caught_before_resuming() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    ok(&vibromap(
        &["study", "t.toml", "--out", "ref", "--quiet"],
        d,
    ));
    let reference = std::fs::read(d.join("ref/results.csv")).unwrap();

    // A finished study whose results.csv was cut short by hand.
    ok(&vibromap(
        &[
            "study",
            "t.toml",
            "--out",
            "res",
            "--quiet",
            "--chunk-size",
            "4",
        ],
        d,
    ));
    let results = d.join("res/results.csv");
    let full = std::fs::read(&results).unwrap();
    std::fs::write(&results, &full[..full.len() / 2]).unwrap();
    let before = snapshot(&d.join("res"));
    refused(
        &vibromap(
            &["study", "t.toml", "--out", "res", "--quiet", "--resume"],
            d,
        ),
        &["damaged", "results.csv", "truncated", "--repair"],
    );
    assert_eq!(snapshot(&d.join("res")), before);
    ok(&vibromap(
        &[
            "study", "t.toml", "--out", "res", "--quiet", "--resume", "--repair",
        ],
        d,
    ));
    assert!(std::fs::read(&results).unwrap() == reference);

    // A chunk file edited: its checksum no longer matches.
    let chunk = d.join("res/chunks/chunk-000001.csv");
    let mut bytes = std::fs::read(&chunk).unwrap();
    let last = bytes.len() - 3;
    bytes[last] = if bytes[last] == b'1' { b'2' } else { b'1' };
    std::fs::write(&chunk, &bytes).unwrap();
    std::fs::remove_file(d.join("res/chunks/chunk-000002.csv")).unwrap();
    refused(
        &vibromap(
            &["study", "t.toml", "--out", "res", "--quiet", "--resume"],
            d,
        ),
        &[
            "chunks/chunk-000001.csv (checksum",
            "chunks/chunk-000002.csv (missing)",
            "compute those 8 instances again and keep the other 4",
        ],
    );
    ok(&vibromap(
        &[
            "study", "t.toml", "--out", "res", "--quiet", "--resume", "--repair",
        ],
        d,
    ));
    assert!(std::fs::read(&results).unwrap() == reference);
}

#[test]
fn a_disk_that_fills_up_mid_run_stops_with_the_work_saved() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Enough one-instance chunks that journal.log, the one file that grows with the run, ends
    // larger than every other file written before the outputs.
    let many = TINY.replace(
        "omega = [133.2, 138.0]",
        "omega = { from = 130.0, to = 140.0, steps = 12 }",
    );
    std::fs::write(d.join("t.toml"), many).unwrap();
    ok(&vibromap(
        &[
            "study",
            "t.toml",
            "--out",
            "ref",
            "--quiet",
            "--chunk-size",
            "1",
        ],
        d,
    ));
    let len = |f: &str| std::fs::metadata(d.join("ref").join(f)).unwrap().len();
    let (log_len, header_len) = (len("journal.log"), len("journal.json"));
    assert!(
        log_len > header_len + 2048,
        "log {log_len} B, header {header_len} B"
    );
    // A file-size limit past the header but halfway through the log's growth: the run writes a
    // few chunks, then an append fails with EFBIG as it would with ENOSPC on a full disk (SIGXFSZ
    // ignored, so the write returns the error instead of killing the process). ulimit -f counts
    // 512-byte blocks in dash; the `-f` value is the same in bash's POSIX mode.
    let blocks = ((header_len + 1024).max(log_len / 2) / 512).to_string();
    let bin = env!("CARGO_BIN_EXE_vibromap");
    let o = Command::new("sh")
        .args(["-c", &format!("trap '' XFSZ; ulimit -f {blocks}; exec \"{bin}\" study t.toml --out res --quiet --chunk-size 1")])
        .current_dir(d)
        .output()
        .unwrap();
    let e = refused(
        &o,
        &[
            "`--out`: cannot write into res",
            "a file-size limit was reached",
            "instances are saved there",
            "vibromap study t.toml --out res --resume",
        ],
    );
    let j = vibromap::study::record::journal::Journal::load(&d.join("res"))
        .unwrap()
        .unwrap();
    assert!(
        j.instances_done() > 0 && !j.all_chunks_done(),
        "the limit should hit mid-run: {e}"
    );
    assert_eq!(j.verify(&d.join("res")), vec![]);
    assert!(
        e.contains(&format!("{} of 72 instances are saved", j.instances_done())),
        "{e}"
    );
    ok(&vibromap(
        &["study", "t.toml", "--out", "res", "--quiet", "--resume"],
        d,
    ));
    assert!(
        std::fs::read(d.join("res/results.csv")).unwrap()
            == std::fs::read(d.join("ref/results.csv")).unwrap()
    );
}

#[test]
fn bad_shard_and_slurm_arguments_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    refused(
        &vibromap(&["study", "t.toml", "--out", "x", "--shard", "13/13"], d),
        &["has only 12 instances"],
    );
    let o = vibromap(&["study", "t.toml", "--out", "x", "--shard", "4/3"], d);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("K/N"));
    ok(&vibromap(
        &["slurm", "t.toml", "--shards", "2", "--out", "c"],
        d,
    ));
    ok(&vibromap(
        &["slurm", "t.toml", "--shards", "2", "--out", "c"],
        d,
    ));
    ok(&vibromap(
        &[
            "study",
            "c/study.toml",
            "--out",
            "c/shard-1",
            "--quiet",
            "--shard",
            "1/2",
        ],
        d,
    ));
    refused(
        &vibromap(&["slurm", "t.toml", "--shards", "3", "--out", "c"], d),
        &["shard 1/2 of a 2-way split", "--shards 2"],
    );
    std::fs::write(d.join("other.toml"), TINY.replace("138.0", "139.0")).unwrap();
    refused(
        &vibromap(&["slurm", "other.toml", "--shards", "2", "--out", "c"], d),
        &["was set up for another study", "study.toml differs"],
    );
    refused(
        &vibromap(&["slurm", "t.toml", "--shards", "20", "--out", "c"], d),
        &["--shards", "at most 12"],
    );
}

#[test]
fn a_directory_in_use_by_a_running_study_is_refused_and_freed_by_a_kill() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    std::fs::write(
        d.join("slow.toml"),
        TINY.replace("t_settle = 0.02", "t_settle = 30.0"),
    )
    .unwrap();
    let mut running = Command::new(env!("CARGO_BIN_EXE_vibromap"))
        .args([
            "study",
            "slow.toml",
            "--out",
            "res",
            "--quiet",
            "--chunk-size",
            "1",
        ])
        .env("RAYON_NUM_THREADS", "1")
        .current_dir(d)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    wait_for("the study starting", || d.join("res/journal.json").exists());
    refused(
        &vibromap(
            &["study", "slow.toml", "--out", "res", "--quiet", "--resume"],
            d,
        ),
        &["is in use by another running `vibromap study`"],
    );
    refused(
        &vibromap(
            &["study", "t.toml", "--out", "res", "--quiet", "--force"],
            d,
        ),
        &["in use"],
    );
    running.kill().unwrap(); // SIGKILL: the kernel drops the lock with the process
    running.wait().unwrap();
    ok(&vibromap(
        &["study", "t.toml", "--out", "res", "--quiet", "--force"],
        d,
    ));
}

/// Issue 20 item 10: `settle`'s times are checked before anything is allocated or run
/// (`--max-settle inf` exited 101, `--reference-settle 1e12` aborted on a 32 TB allocation,
/// `--tolerance -1`/NaN were accepted, `--block 100` ran 100-s blocks).
#[test]
fn settle_refuses_times_it_cannot_use() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("t.toml"),
        TINY.replace("t_average = 0.02", "t_average = 1.0"),
    )
    .unwrap();
    for (flag, value, must) in [
        (
            "--max-settle",
            "inf",
            "`--max-settle`: must be a finite number > 0, got inf",
        ),
        ("--reference-settle", "1e12", "beyond the bound of"),
        (
            "--tolerance",
            "-1",
            "`--tolerance`: must be a finite number > 0, got -1",
        ),
        (
            "--tolerance",
            "NaN",
            "`--tolerance`: must be a finite number > 0, got NaN",
        ),
        (
            "--block",
            "100",
            "`--block`: 100 s is longer than the study's t_average",
        ),
        ("--every", "0", "`--every`: must be at least 1"),
    ] {
        let o = vibromap(&["settle", "t.toml", flag, value], d);
        refused(&o, &[must]);
    }
}

/// Issue 20 item 13: messages that were wrong or missing, each through the CLI.
#[test]
fn the_second_list_of_messages_names_the_real_problem() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    ok(&vibromap(&["study", "t.toml", "--out", "s", "--quiet"], d));
    // A text column drew an all-grey map with a −1…1 colour bar.
    refused(
        &vibromap(
            &[
                "plot",
                "s",
                "--x",
                "omega_ss",
                "--y",
                "feed_mass",
                "--z",
                "status",
            ],
            d,
        ),
        &[
            "`--z`: `status` is a text column",
            "choose a numeric column",
        ],
    );
    // A light eliminator blamed the contact springs for its own limit.
    std::fs::write(
        d.join("m2.toml"),
        TINY.replace(
            "feed_mass = [10.0, 20.0, 30.0]",
            "\"eliminators.m2\" = [1e-6]",
        ),
    )
    .unwrap();
    let e = refused(
        &vibromap(&["study", "m2.toml", "--out", "m2", "--dry-run"], d),
        &["set by eliminator 2", "a heavier `eliminators.m2`"],
    );
    assert!(!e.contains("contact springs"), "{e}");
    // 1e300 printed as 301 digits.
    std::fs::write(
        d.join("big.toml"),
        TINY.replace("t_settle = 0.02", "t_settle = 1e300"),
    )
    .unwrap();
    let e = refused(
        &vibromap(&["study", "big.toml", "--out", "b", "--dry-run"], d),
        &["t_settle = 1e300 s"],
    );
    assert!(!e.contains("00000000000000000000"), "{e}");
    // A study file given to compare talked of a "design column".
    refused(
        &vibromap(&["compare", "t.toml", "s"], d),
        &["t.toml is not a results table"],
    );
    // A dangling symbolic link as --out said "File exists".
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(d.join("nowhere"), d.join("dangling")).unwrap();
        refused(
            &vibromap(&["study", "t.toml", "--out", "dangling", "--quiet"], d),
            &["is a symbolic link to", "which does not exist"],
        );
    }
    // A chart's gamma as a list gave serde's internal message with no line.
    std::fs::write(
        d.join("chart.toml"),
        "name = \"tiny\"\nomega = 133.2\ngamma = [0.6, 2.0]\nbeta_deg = [30.0]\nfriction = [0.4]\nfeeds = [[1, 1]]\nt_settle = 0.02\nt_average = 0.02\n",
    )
    .unwrap();
    let o = vibromap(&["conveying-chart", "chart.toml", "--out", "c"], d);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("line 3")
            && e.contains("a range table such as gamma = {")
            && !e.contains("GammaRange"),
        "{e}"
    );
    // `report` on a chart suggested `study --force`.
    std::fs::write(
        d.join("chart.toml"),
        "name = \"tiny\"\nomega = 133.2\ngamma = { from = 0.6, to = 2.0, steps = 2 }\nbeta_deg = [30.0]\nfriction = [0.4]\nfeeds = [[1, 1]]\nt_settle = 0.02\nt_average = 0.02\n",
    )
    .unwrap();
    ok(&vibromap(
        &["conveying-chart", "chart.toml", "--out", "c"],
        d,
    ));
    let e = refused(
        &vibromap(&["report", "c"], d),
        &["holds a conveying chart, which has no report page"],
    );
    assert!(!e.contains("study"), "{e}");
    // A merge killed before its record was refused on rerun as "not from a merge".
    ok(&vibromap(
        &[
            "study", "t.toml", "--out", "s1", "--shard", "1/2", "--quiet",
        ],
        d,
    ));
    ok(&vibromap(
        &[
            "study", "t.toml", "--out", "s2", "--shard", "2/2", "--quiet",
        ],
        d,
    ));
    ok(&vibromap(&["merge", "s1", "s2", "--out", "m"], d));
    let results = std::fs::read(d.join("m/results.csv")).unwrap();
    std::fs::remove_file(d.join("m/merge.json")).unwrap();
    let o = vibromap(&["merge", "s1", "s2", "--out", "m"], d);
    ok(&o);
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("holds an unfinished merge of study `tiny`")
    );
    assert!(d.join("m/merge.json").exists());
    assert_eq!(std::fs::read(d.join("m/results.csv")).unwrap(), results);
}
