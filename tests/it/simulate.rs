//! `vibromap simulate` end to end.

use std::process::Command;

const FIELDS: [&str; 13] = [
    "velocity_mean",
    "velocity_stderr",
    "velocity_replica_min",
    "velocity_replica_max",
    "phidot_mean",
    "amp_x",
    "amp_y",
    "vibration_angle_deg",
    "elim1_amp",
    "elim2_amp",
    "throw_coefficient",
    "foundation_force_peak",
    "settled",
];

#[test]
fn simulate_json_returns_every_field_finite() {
    let dir = tempfile::tempdir().unwrap();
    let series = dir.path().join("series.csv");
    let out = Command::new(env!("CARGO_BIN_EXE_vibromap"))
        .args([
            "simulate",
            "--omega",
            "133.2",
            "--feed-mass",
            "20",
            "--t-settle",
            "0.3",
            "--t-average",
            "0.2",
            "--replicas",
            "3",
            "--dt",
            "1e-5",
            "--json",
            "--series",
        ])
        .arg(&series)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for f in FIELDS {
        let x = &v[f];
        if f == "settled" {
            assert!(x.is_boolean(), "{f}: {x}");
        } else {
            assert!(x.as_f64().is_some_and(f64::is_finite), "{f}: {x}");
        }
    }
    let (lo, hi, mean) = (
        v["velocity_replica_min"].as_f64().unwrap(),
        v["velocity_replica_max"].as_f64().unwrap(),
        v["velocity_mean"].as_f64().unwrap(),
    );
    assert!(lo <= mean && mean <= hi);
    assert_eq!(v["replica_velocities"].as_array().unwrap().len(), 3);
    // 0.5 s at dt = 1e-5 s, every 10th step.
    let text = std::fs::read_to_string(&series).unwrap();
    let mut lines = text.lines();
    assert!(lines.next().unwrap().starts_with("t,x,y,alpha,phi,f1,f2"));
    assert_eq!(lines.count(), 5000);
}

#[test]
fn simulate_prints_a_readable_summary() {
    let out = Command::new(env!("CARGO_BIN_EXE_vibromap"))
        .args([
            "simulate",
            "--omega",
            "138",
            "--t-settle",
            "0.2",
            "--t-average",
            "0.1",
            "--contact",
            "spring-dashpot",
            "--drive",
            "kinematic",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("transport velocity")
            && text.contains("spring-dashpot")
            && text.contains("kinematic"),
        "{text}"
    );
}

/// Issue 20 item 1: `simulate --series FILE` replaced any file, even the study file itself; it
/// now replaces only a series it wrote, and refuses anything else before computing.
#[test]
fn simulate_series_replaces_only_its_own_series() {
    let dir = tempfile::tempdir().unwrap();
    let run = |target: &std::path::Path| {
        Command::new(env!("CARGO_BIN_EXE_vibromap"))
            .args([
                "simulate",
                "--omega",
                "133.2",
                "--feed-mass",
                "20",
                "--t-settle",
                "0.01",
                "--t-average",
                "0.01",
                "--dt",
                "1e-5",
                "--series",
            ])
            .arg(target)
            .output()
            .unwrap()
    };
    let study = dir.path().join("study.toml");
    std::fs::write(&study, "name = \"mine\"\n").unwrap();
    let o = run(&study);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("exists and is not a time series written by `vibromap simulate`"),
        "{stderr}"
    );
    assert_eq!(
        std::fs::read_to_string(&study).unwrap(),
        "name = \"mine\"\n"
    );
    // Its own series is replaced by a rerun.
    let series = dir.path().join("s.csv");
    assert!(run(&series).status.success());
    let o = run(&series);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
