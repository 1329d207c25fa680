//! Durable progress: a study killed with SIGKILL at random moments, or stopped by SIGTERM, resumes
//! to a results.csv byte-identical to an uninterrupted run; results do not depend on chunk size
//! or thread count; a GPU that fails mid-study stops resumably, or hands over to the CPU under
//! `backend = "auto"` with one warning.

use std::path::Path;
use std::process::Stdio;

use crate::common;
use common::TINY;
use common::{command as cmd, ok, send_signal, vibromap, wait_for};
use std::time::Instant;
use vibromap::study::record::journal::Journal;

/// 32 instances of 40 000 steps: long enough (a second or so) to be killed mid-way.
const MEDIUM: &str = r#"
name = "medium"
replicas = 2
dt = 1e-5
t_settle = 0.2
t_average = 0.2
contact = "spring-dashpot"
backend = "cpu"

[axes]
omega = [130.0, 133.2, 136.0, 139.0]
feed_mass = [10.0, 20.0, 30.0, 40.0]
"#;

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// A small deterministic generator, seeded from the clock and printed so a failure can be replayed.
struct Lcg(u64);

impl Lcg {
    fn unit(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[test]
fn a_study_killed_at_random_moments_resumes_to_identical_results() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("m.toml"), MEDIUM).unwrap();
    let started = Instant::now();
    ok(&vibromap(
        &[
            "study",
            "m.toml",
            "--out",
            "ref",
            "--quiet",
            "--chunk-size",
            "2",
        ],
        dir.path(),
        &[],
    ));
    let full = started.elapsed();
    let reference = read(&dir.path().join("ref/results.csv"));

    let seed = std::env::var("VIBROMAP_TEST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos() as u64
        });
    eprintln!("kill moments from seed {seed} (VIBROMAP_TEST_SEED replays them); full run {full:?}");
    let mut rng = Lcg(seed);
    let mut done_before = Vec::new();
    for _ in 0..5 {
        let mut child = cmd(
            &[
                "study",
                "m.toml",
                "--out",
                "k",
                "--quiet",
                "--resume",
                "--chunk-size",
                "2",
            ],
            dir.path(),
            &[],
        )
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
        let at = full.mul_f64(0.9 * rng.unit());
        std::thread::sleep(at);
        let _ = child.kill(); // SIGKILL
        let _ = child.wait();
        // Whatever the moment, what is on disk is a consistent journal with intact chunks.
        if let Some(j) =
            Journal::load(&dir.path().join("k")).expect("the journal is never half-written")
        {
            assert_eq!(
                j.verify(&dir.path().join("k")),
                vec![],
                "a journalled chunk is damaged after a kill at {at:?}"
            );
            done_before.push(j.instances_done());
        }
    }
    eprintln!("instances saved after each kill: {done_before:?}");
    ok(&vibromap(
        &[
            "study",
            "m.toml",
            "--out",
            "k",
            "--quiet",
            "--resume",
            "--chunk-size",
            "2",
        ],
        dir.path(),
        &[],
    ));
    assert!(
        read(&dir.path().join("k/results.csv")) == reference,
        "resumed results.csv differs from the uninterrupted run"
    );
    assert_eq!(
        read(&dir.path().join("k/points.csv")),
        read(&dir.path().join("ref/points.csv"))
    );
}

/// Files under `dir` whose names say they are temporary or partial (vibromap's `.NAME.tmp` and
/// `*.partial-PID.*`).
fn strays(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let n = p.file_name().unwrap().to_string_lossy().into_owned();
                if n.ends_with(".tmp") || n.contains(".partial") {
                    out.push(p.display().to_string());
                }
            }
        }
    }
    out.sort();
    out
}

/// The crash-consistency test: SIGKILL at randomised durable steps of a run (every write of a
/// chunk, of the journal, of each output in the final write phase, and inside plot drawing
/// between the temporary figure files and their renames, placed by the
/// `VIBROMAP_TEST_KILL_AT_WRITE` hook so that no kill depends on timing), each followed by a
/// resume. After every kill the journal is whole and every final-named file on disk is complete
/// (equal to the uninterrupted run's); every run that then finishes has results.csv, points.csv
/// and plots byte-identical to the uninterrupted run and no temporary or partial file left.
#[test]
fn kills_at_randomised_write_steps_resume_byte_for_byte_with_no_leftovers() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    let args = [
        "study",
        "t.toml",
        "--out",
        "k",
        "--quiet",
        "--resume",
        "--chunk-size",
        "2",
    ];
    ok(&vibromap(
        &[
            "study",
            "t.toml",
            "--out",
            "ref",
            "--quiet",
            "--chunk-size",
            "2",
        ],
        d,
        &[],
    ));
    let reference = d.join("ref");
    let finals = [
        "results.csv",
        "points.csv",
        "plots/velocity_vs_omega.svg",
        "plots/velocity_vs_omega.png",
        "plots/velocity_map.svg",
        "plots/velocity_map.png",
    ];
    let seed = std::env::var("VIBROMAP_TEST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos() as u64
        });
    eprintln!("kill steps from seed {seed} (VIBROMAP_TEST_SEED replays them)");
    let mut rng = Lcg(seed);
    let out = d.join("k");
    let (mut kills, mut in_final_phase, mut in_plots, mut finished_after_kills) = (0, 0, 0, 0);
    let mut killed_since_start = false;
    let check_finished = |killed: bool| {
        for f in finals {
            assert!(
                read(&out.join(f)) == read(&reference.join(f)),
                "{f} differs from the uninterrupted run's (killed before: {killed})"
            );
        }
        assert_eq!(strays(&out), Vec::<String>::new());
        let j = Journal::load(&out).unwrap().unwrap();
        assert_eq!(j.verify(&out), vec![]);
        assert!(j.results.is_some() && !j.outputs.is_empty());
    };
    for round in 0..300 {
        if kills >= 60 && in_final_phase >= 10 && in_plots >= 3 {
            break;
        }
        // A fresh run has about 40 steps; a resumed one fewer.
        let at = 1 + (rng.unit() * 44.0) as u64;
        let at_s = at.to_string();
        let o = vibromap(&args, d, &[("VIBROMAP_TEST_KILL_AT_WRITE", &at_s)]);
        if o.status.success() {
            check_finished(killed_since_start);
            finished_after_kills += usize::from(killed_since_start);
            std::fs::remove_dir_all(&out).unwrap();
            killed_since_start = false;
            continue;
        }
        use std::os::unix::process::ExitStatusExt;
        assert_eq!(
            o.status.signal(),
            Some(9),
            "round {round}, step {at}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        kills += 1;
        killed_since_start = true;
        let Some(j) = Journal::load(&out).expect("the journal is never half-written") else {
            continue;
        };
        assert_eq!(j.verify(&out), vec![], "after a kill at step {at}");
        if j.all_chunks_done() && j.results.is_none() {
            in_final_phase += 1;
        }
        if std::fs::read_dir(out.join("plots")).is_ok_and(|rd| {
            rd.filter_map(|e| e.ok())
                .any(|e| e.file_name().to_string_lossy().contains(".partial-"))
        }) {
            in_plots += 1;
        }
        for f in finals {
            if out.join(f).exists() {
                assert!(
                    read(&out.join(f)) == read(&reference.join(f)),
                    "{f} is on disk but incomplete after a kill at step {at}"
                );
            }
        }
        if out.join("manifest.json").exists() {
            serde_json::from_slice::<serde_json::Value>(&read(&out.join("manifest.json")))
                .expect("manifest.json is whole");
        }
    }
    eprintln!("{kills} kills ({in_final_phase} in the final write phase, {in_plots} while drawing plots), {finished_after_kills} interrupted runs finished");
    assert!(
        kills >= 60 && in_final_phase >= 10 && in_plots >= 3,
        "the kills did not cover the write phase: {kills} kills, {in_final_phase} in the final phase, {in_plots} in plots (seed {seed})"
    );
    ok(&vibromap(&args, d, &[]));
    check_finished(killed_since_start);
}

#[test]
fn sigterm_stops_between_chunks_keeps_the_journal_and_says_how_to_resume() {
    let dir = tempfile::tempdir().unwrap();
    // Longer instances on one thread: seconds of work left when the signal comes, even on a
    // loaded machine.
    let long = MEDIUM
        .replace("t_settle = 0.2", "t_settle = 1.0")
        .replace("t_average = 0.2", "t_average = 0.5");
    std::fs::write(dir.path().join("m.toml"), long).unwrap();
    let child = cmd(
        &[
            "study",
            "m.toml",
            "--out",
            "s",
            "--quiet",
            "--chunk-size",
            "1",
        ],
        dir.path(),
        &[("RAYON_NUM_THREADS", "1")],
    )
    .stdout(Stdio::null())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    let out = dir.path().join("s");
    wait_for("a first finished chunk", || {
        Journal::load(&out)
            .ok()
            .flatten()
            .is_some_and(|j| !j.chunks.is_empty())
    });
    send_signal(&child, "TERM");
    let o = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(128 + 15), "{stderr}");
    assert!(
        stderr.contains("interrupted by SIGTERM")
            && stderr.contains("vibromap study m.toml --out s --resume"),
        "{stderr}"
    );
    let j = Journal::load(&out).unwrap().unwrap();
    assert!(
        !j.all_chunks_done(),
        "SIGTERM came too late to test anything: {stderr}"
    );
    assert_eq!(j.verify(&out), vec![]);
    assert!(!out.join("results.csv").exists());

    ok(&vibromap(
        &["study", "m.toml", "--out", "s", "--quiet", "--resume"],
        dir.path(),
        &[],
    ));
    ok(&vibromap(
        &[
            "study",
            "m.toml",
            "--out",
            "ref",
            "--quiet",
            "--chunk-size",
            "5",
        ],
        dir.path(),
        &[],
    ));
    assert!(read(&out.join("results.csv")) == read(&dir.path().join("ref/results.csv")));
}

#[test]
fn results_do_not_depend_on_chunk_size_or_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("t.toml"), TINY).unwrap();
    let layouts: [(&str, &str, &[(&str, &str)]); 3] = [
        ("a", "1", &[("RAYON_NUM_THREADS", "1")]),
        ("b", "5", &[("RAYON_NUM_THREADS", "2")]),
        ("c", "12", &[("RAYON_NUM_THREADS", "3")]),
    ];
    for (out, chunk, env) in layouts {
        ok(&vibromap(
            &[
                "study",
                "t.toml",
                "--out",
                out,
                "--quiet",
                "--chunk-size",
                chunk,
            ],
            dir.path(),
            env,
        ));
    }
    let a = read(&dir.path().join("a/results.csv"));
    assert!(
        a == read(&dir.path().join("b/results.csv"))
            && a == read(&dir.path().join("c/results.csv"))
    );
    // And an instance alone gives the same row as inside the grid: the last instance as shard 12/12.
    ok(&vibromap(
        &[
            "study", "t.toml", "--out", "alone", "--quiet", "--shard", "12/12",
        ],
        dir.path(),
        &[],
    ));
    let alone = String::from_utf8(read(&dir.path().join("alone/results.csv"))).unwrap();
    let grid = String::from_utf8(a).unwrap();
    assert_eq!(alone.lines().nth(1), grid.lines().nth(12));
}

fn gpu_available() -> bool {
    match vibromap::engine::gpu::GpuEngine::new() {
        Ok(_) => true,
        Err(e) if std::env::var("VIBROMAP_REQUIRE_GPU").as_deref() == Ok("1") => {
            panic!("VIBROMAP_REQUIRE_GPU=1 but no GPU engine: {e}")
        }
        Err(e) => {
            eprintln!("skipping: no GPU engine ({e})");
            false
        }
    }
}

#[test]
fn a_gpu_failing_mid_study_stops_resumably_and_auto_continues_on_the_cpu() {
    if !gpu_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("t.toml"), TINY).unwrap();
    let fail = [("VIBROMAP_FAIL_GPU_AFTER_CHUNKS", "1")];
    let args = |out: &'static str, backend: &'static str| {
        [
            "study",
            "t.toml",
            "--out",
            out,
            "--quiet",
            "--chunk-size",
            "4",
            "--backend",
            backend,
        ]
    };

    // backend = "gpu": stop after the one good chunk, journal intact, resumable.
    let o = vibromap(&args("g", "gpu"), dir.path(), &fail);
    let stderr = String::from_utf8_lossy(&o.stderr);
    // The status itself in the message: a run ended by a signal shows which one.
    assert_eq!(o.status.code(), Some(1), "{}: {stderr}", o.status);
    assert!(
        stderr.contains("the GPU failed on chunk 1") && stderr.contains("--resume --backend cpu"),
        "{stderr}"
    );
    let out = dir.path().join("g");
    let j = Journal::load(&out).unwrap().unwrap();
    assert_eq!((j.instances_done(), j.verify(&out)), (4, vec![]));
    let mut resume = args("g", "gpu").to_vec();
    resume.push("--resume");
    ok(&vibromap(&resume, dir.path(), &[]));
    ok(&vibromap(&args("gref", "gpu"), dir.path(), &[]));
    assert!(
        read(&out.join("results.csv")) == read(&dir.path().join("gref/results.csv")),
        "GPU run resumed after a failure differs"
    );

    // backend = "auto": one warning line, the failed chunk and the rest on the CPU.
    let o = vibromap(&args("a", "auto"), dir.path(), &fail);
    ok(&o);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(stderr.matches("warning:").count(), 1, "{stderr}");
    assert!(
        stderr.contains("the GPU failed at chunk 1") && stderr.contains("the rest on the CPU"),
        "{stderr}"
    );
    let m: serde_json::Value =
        serde_json::from_slice(&read(&dir.path().join("a/manifest.json"))).unwrap();
    let sessions = m["sessions"].as_array().unwrap();
    assert_eq!(sessions.len(), 2);
    assert_eq!(
        (
            sessions[0]["engine"]["backend"].as_str(),
            sessions[1]["engine"]["backend"].as_str()
        ),
        (Some("gpu"), Some("cpu"))
    );
    assert!(sessions[1]["engine"]["fallback_reason"]
        .as_str()
        .unwrap()
        .contains("device lost"));
    // Rows 4.. came from the CPU: equal to a CPU run's.
    ok(&vibromap(&args("cref", "cpu"), dir.path(), &[]));
    let auto = String::from_utf8(read(&dir.path().join("a/results.csv"))).unwrap();
    let cpu = String::from_utf8(read(&dir.path().join("cref/results.csv"))).unwrap();
    assert_eq!(
        auto.lines().skip(5).collect::<Vec<_>>(),
        cpu.lines().skip(5).collect::<Vec<_>>()
    );
}

#[test]
fn sigint_stops_with_status_130() {
    let dir = tempfile::tempdir().unwrap();
    let slow = TINY.replace("t_settle = 0.02", "t_settle = 30.0");
    std::fs::write(dir.path().join("slow.toml"), slow).unwrap();
    let child = cmd(
        &["study", "slow.toml", "--out", "i", "--quiet"],
        dir.path(),
        &[],
    )
    .stdout(Stdio::null())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    wait_for("the study starting", || {
        dir.path().join("i/journal.json").exists()
    });
    send_signal(&child, "INT");
    let o = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(128 + 2), "{stderr}");
    assert!(
        stderr.contains("interrupted by SIGINT") && stderr.contains("--resume"),
        "{stderr}"
    );
    assert!(Journal::load(&dir.path().join("i")).unwrap().is_some());
}

/// The same crash consistency with chunks sized by work (no `--chunk-size`, the default): a
/// study big enough for several chunks of different sizes, killed at seeded durable steps and
/// resumed each time, ends with results.csv and points.csv byte-identical to an uninterrupted
/// run's, a journal.log of whole lines and no stray file.
#[test]
fn kills_with_chunks_sized_by_work_resume_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let study = TINY.replace(
        "omega = [133.2, 138.0]",
        "omega = { from = 130.0, to = 140.0, steps = 30 }",
    );
    std::fs::write(d.join("t.toml"), study).unwrap();
    ok(&vibromap(
        &["study", "t.toml", "--out", "ref", "--quiet"],
        d,
        &[],
    ));
    let reference = d.join("ref");
    let j = Journal::load(&reference).unwrap().unwrap();
    assert!(
        j.chunks.len() >= 2 && j.chunk_size.is_none(),
        "chunks sized by work: {:?}",
        j.chunks.iter().map(|c| c.count).collect::<Vec<_>>()
    );
    let args = ["study", "t.toml", "--out", "k", "--quiet", "--resume"];
    let out = d.join("k");
    let mut rng = Lcg(std::env::var("VIBROMAP_TEST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(7));
    let check_finished = |kills: usize| {
        for f in ["results.csv", "points.csv"] {
            assert!(
                read(&out.join(f)) == read(&reference.join(f)),
                "{f} differs from the uninterrupted run's after {kills} kills"
            );
        }
        assert_eq!(strays(&out), Vec::<String>::new());
        let log = std::fs::read_to_string(out.join("journal.log")).unwrap();
        assert!(log.ends_with('\n') && log.lines().all(|l| l.starts_with('{') && l.ends_with('}')));
    };
    let (mut kills, mut finished_after_kills, mut killed) = (0, 0, false);
    for _ in 0..80 {
        if kills >= 12 && finished_after_kills >= 3 {
            break;
        }
        let at = (1 + (rng.unit() * 30.0) as u64).to_string();
        let o = vibromap(&args, d, &[("VIBROMAP_TEST_KILL_AT_WRITE", &at)]);
        if o.status.success() {
            check_finished(kills);
            finished_after_kills += usize::from(killed);
            killed = false;
            std::fs::remove_dir_all(&out).unwrap();
            continue;
        }
        kills += 1;
        killed = true;
        if let Some(j) = Journal::load(&out).expect("the journal is never half-written") {
            assert_eq!(j.verify(&out), vec![], "after a kill at step {at}");
        }
    }
    assert!(
        kills >= 12 && finished_after_kills >= 3,
        "{kills} kills, {finished_after_kills} interrupted runs finished"
    );
    ok(&vibromap(&args, d, &[]));
    check_finished(kills);
}
