//! End to end on a real Slurm: `vibromap slurm --submit` puts a study's shards on a job array and
//! the merge behind it; the merged results.csv equals a single-process run byte for byte.
//!
//! Needs a running Slurm (`.ci/run` starts a single-node one). Without `sbatch`, or with a
//! cluster that does not answer, the test prints a note and passes, unless
//! VIBROMAP_REQUIRE_SLURM=1 (CI), where it fails.

use std::path::Path;
use std::process::Command;

use crate::common;
use common::{ok, run as vibromap, TINY};
use std::time::{Duration, Instant};

/// Why Slurm cannot be used here, if it cannot.
fn slurm_missing() -> Option<String> {
    match Command::new("sinfo").args(["-h", "-o", "%T"]).output() {
        Err(e) => Some(format!("no `sinfo` ({e})")),
        Ok(o) if !o.status.success() => Some(format!(
            "the cluster does not answer: {}",
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Ok(o) => {
            let states = String::from_utf8_lossy(&o.stdout).into_owned();
            if states
                .lines()
                .any(|s| s.starts_with("idle") || s.starts_with("mix") || s.starts_with("alloc"))
            {
                None
            } else {
                Some(format!("no node is up (states: {})", states.trim()))
            }
        }
    }
}

/// Whether `job` is still pending or running (finished jobs linger in slurmctld for MinJobAge).
fn squeue_has(job: &str) -> bool {
    let o = Command::new("squeue")
        .args(["-h", "-j", job, "-t", "PD,CF,R,CG,S", "-o", "%i %T"])
        .output()
        .unwrap();
    !String::from_utf8_lossy(&o.stdout).trim().is_empty()
}

#[test]
fn a_job_array_of_shards_and_its_merge_job_reproduce_a_single_run() {
    if let Some(why) = slurm_missing() {
        if std::env::var("VIBROMAP_REQUIRE_SLURM").as_deref() == Ok("1") {
            panic!("VIBROMAP_REQUIRE_SLURM=1 but Slurm cannot be used: {why}");
        }
        eprintln!("skipping the Slurm test: {why} (.ci/run starts a single-node Slurm)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    ok(&vibromap(
        &["study", "t.toml", "--out", "single", "--quiet"],
        d,
    ));

    let o = vibromap(
        &[
            "slurm",
            "t.toml",
            "--shards",
            "3",
            "--out",
            "cluster",
            "--cpus-per-task",
            "1",
            "--time",
            "5:00",
            "--submit",
        ],
        d,
    );
    ok(&o);
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    let script = std::fs::read_to_string(d.join("cluster/slurm/array.sbatch")).unwrap();
    assert!(
        script.contains("#SBATCH --array=0-2")
            && script.contains("--shard $K/3")
            && script.contains("--resume"),
        "{script}"
    );
    let line = stdout
        .lines()
        .find(|l| l.starts_with("array job"))
        .unwrap_or_else(|| panic!("no job ids in: {stdout}"));
    // "array job A (3 shards), merge job M; results in …"
    let ids: Vec<&str> = line
        .split(|c: char| !c.is_ascii_digit())
        .filter(|w| !w.is_empty())
        .collect();
    let (array, merge) = (ids[0], ids[2]);

    let deadline = Instant::now() + Duration::from_secs(60);
    while squeue_has(array) || squeue_has(merge) {
        if Instant::now() > deadline {
            let _ = Command::new("scancel").args([array, merge]).status();
            panic!(
                "the jobs did not finish in 60 s: {}",
                logs(&d.join("cluster/slurm"))
            );
        }
        std::thread::sleep(Duration::from_millis(250));
    }
    let merged = d.join("cluster/results.csv");
    assert!(
        merged.exists(),
        "no merged results: {}",
        logs(&d.join("cluster/slurm"))
    );
    assert!(
        std::fs::read(&merged).unwrap() == std::fs::read(d.join("single/results.csv")).unwrap(),
        "merged results differ from the single run"
    );
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("cluster/manifest.json")).unwrap()).unwrap();
    assert_eq!(m["shards"].as_array().unwrap().len(), 3);
}

fn logs(dir: &Path) -> String {
    let mut s = String::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        if e.path().extension().is_some_and(|x| x == "log") {
            s += &format!(
                "\n--- {}\n{}",
                e.path().display(),
                std::fs::read_to_string(e.path()).unwrap_or_default()
            );
        }
    }
    s
}
