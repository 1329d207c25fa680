//! `vibromap compare`: two runs of one study agree row by row; a perturbed row is found and
//! counted against `--min-fraction`; runs of different studies are refused.

use crate::common;
use std::path::Path;

/// The study both sides of a comparison run: `common::TINY`'s machine with two masses and
/// 0.05 s windows, long enough that the combined standard errors `compare` weighs are small.
const COMPARED: &str = r#"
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
    run_study(d, COMPARED, "a");
    run_study(d, COMPARED, "b");
    let o = common::vibromap(&["compare", "a", "b", "--json"], d, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["rows"], 8);
    assert_eq!(v["agreeing"], 8);
    assert_eq!(
        v["max_velocity_difference"], 0.0,
        "the CPU reference is deterministic"
    );

    // Move one row's velocity by 0.05 m/s: far beyond the tolerance. Inside b, the edit is
    // caught by b's journal before anything is compared; a copy standing alone is compared.
    std::fs::create_dir_all(d.join("loose")).unwrap();
    std::fs::copy(d.join("b/results.csv"), d.join("loose/results.csv")).unwrap();
    let csv = std::fs::read_to_string(d.join("b/results.csv")).unwrap();
    let mut lines: Vec<String> = csv.lines().map(String::from).collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    let col = header.iter().position(|h| *h == "velocity_mean").unwrap();
    let mut fields: Vec<String> = lines[3].split(',').map(String::from).collect();
    let v0: f64 = fields[col].parse().unwrap();
    fields[col] = format!("{}", v0 + 0.05);
    lines[3] = fields.join(",");
    std::fs::write(d.join("b/results.csv"), lines.join("\n") + "\n").unwrap();
    std::fs::write(d.join("loose/results.csv"), lines.join("\n") + "\n").unwrap();
    let o = common::vibromap(&["compare", "a", "b"], d, &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("b/results.csv") && stderr.contains("does not match the study's journal"),
        "{stderr}"
    );

    let o = common::vibromap(&["compare", "a", "loose/results.csv"], d, &[]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{stdout}");
    assert!(
        stdout.contains("7 of 8 rows agree") && stdout.contains("index 2"),
        "{stdout}"
    );
    let o = common::vibromap(&["compare", "a", "loose", "--min-fraction", "0.85"], d, &[]);
    assert!(o.status.success(), "7/8 = 0.875 ≥ 0.85");
}

/// Issue 20 item 2: one replica edited to 5 m/s inflated its point's standard error, and so its
/// own tolerance, until `--points` passed it at 100 %. The tolerance is now the other run's.
#[test]
fn an_outlier_cannot_widen_its_own_tolerance() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run_study(d, COMPARED, "a");
    std::fs::create_dir_all(d.join("loose")).unwrap();
    let csv = std::fs::read_to_string(d.join("a/results.csv")).unwrap();
    let mut lines: Vec<String> = csv.lines().map(String::from).collect();
    let col = lines[0]
        .split(',')
        .position(|h| h == "velocity_mean")
        .unwrap();
    let mut fields: Vec<String> = lines[1].split(',').map(String::from).collect();
    fields[col] = "5.0".into();
    lines[1] = fields.join(",");
    std::fs::write(d.join("loose/results.csv"), lines.join("\n") + "\n").unwrap();
    let o = common::vibromap(&["compare", "a", "loose", "--points"], d, &[]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{stdout}");
    assert!(stdout.contains("3 of 4 points agree"), "{stdout}");
}

/// Issue 20 item 2: the same grid with another friction is another study, not "16.67 % agree";
/// header-only tables are nothing to compare, not "0 of 0 rows agree (100.00 %)".
#[test]
fn other_studies_on_one_grid_and_empty_tables_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run_study(d, COMPARED, "a");
    run_study(
        d,
        &format!("{COMPARED}\n[params.feed]\nfriction = 0.1\n"),
        "b",
    );
    let o = common::vibromap(&["compare", "a", "b"], d, &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("are not the same study"), "{stderr}");
    for t in ["e1", "e2"] {
        std::fs::create_dir_all(d.join(t)).unwrap();
        let header = std::fs::read_to_string(d.join("a/results.csv")).unwrap();
        std::fs::write(
            d.join(t).join("results.csv"),
            header.lines().next().unwrap().to_string() + "\n",
        )
        .unwrap();
    }
    let o = common::vibromap(&["compare", "e1", "e2"], d, &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("nothing to compare"), "{stderr}");
}

#[test]
fn runs_of_different_studies_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run_study(d, COMPARED, "a");
    run_study(d, &COMPARED.replace("[10.0, 30.0]", "[10.0, 20.0]"), "b");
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
    run_study(d, COMPARED, "a");
    run_study(d, COMPARED, "b");
    let o = common::vibromap(&["compare", "a", "b", "--points", "--json"], d, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["rows"], 4, "2 ω × 2 masses, replicas combined");
    assert_eq!(v["agreeing"], 4);
}
