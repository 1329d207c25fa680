//! `vibromap compare`: two runs of one study agree row by row; a perturbed row is found and
//! counted against `--min-fraction`; runs of different studies are refused.

mod common;
use std::path::Path;

const TINY: &str = r#"
name = "tiny-compare"
replicas = 2
dt = 1e-5
t_settle = 0.05
t_average = 0.05
contact = "spring-dashpot"
backend = "cpu"

[axes]
omega = [133.2, 138.0]
feed_mass = [10.0, 30.0]
"#;

fn run_study(dir: &Path, text: &str, out: &str) {
    std::fs::write(dir.join("s.toml"), text).unwrap();
    let o = common::vibromap(&["study", "s.toml", "--out", out, "--quiet"], dir, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn identical_runs_agree_and_a_perturbed_row_is_caught() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run_study(d, TINY, "a");
    run_study(d, TINY, "b");
    let o = common::vibromap(&["compare", "a", "b", "--json"], d, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["rows"], 8);
    assert_eq!(v["agreeing"], 8);
    assert_eq!(
        v["max_velocity_difference"], 0.0,
        "the CPU reference is deterministic"
    );

    // Move one row's velocity by 0.05 m/s: far beyond the tolerance.
    let csv = std::fs::read_to_string(d.join("b/results.csv")).unwrap();
    let mut lines: Vec<String> = csv.lines().map(String::from).collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    let col = header.iter().position(|h| *h == "velocity_mean").unwrap();
    let mut fields: Vec<String> = lines[3].split(',').map(String::from).collect();
    let v0: f64 = fields[col].parse().unwrap();
    fields[col] = format!("{}", v0 + 0.05);
    lines[3] = fields.join(",");
    std::fs::write(d.join("b/results.csv"), lines.join("\n") + "\n").unwrap();

    let o = common::vibromap(&["compare", "a", "b/results.csv"], d, &[]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{stdout}");
    assert!(
        stdout.contains("7 of 8 rows agree") && stdout.contains("index 2"),
        "{stdout}"
    );
    let o = common::vibromap(&["compare", "a", "b", "--min-fraction", "0.85"], d, &[]);
    assert!(o.status.success(), "7/8 = 0.875 ≥ 0.85");
}

#[test]
fn runs_of_different_studies_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run_study(d, TINY, "a");
    run_study(d, &TINY.replace("[10.0, 30.0]", "[10.0, 20.0]"), "b");
    let o = common::vibromap(&["compare", "a", "b"], d, &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("not the same study"), "{stderr}");
    let o = common::vibromap(&["compare", "a", "missing"], d, &[]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn points_mode_compares_replica_combined_points() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run_study(d, TINY, "a");
    run_study(d, TINY, "b");
    let o = common::vibromap(&["compare", "a", "b", "--points", "--json"], d, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["rows"], 4, "2 ω × 2 masses, replicas combined");
    assert_eq!(v["agreeing"], 4);
}
