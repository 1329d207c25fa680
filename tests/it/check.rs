//! `vibromap check` end to end: a tiny study on both backends passes the tolerance, and without
//! an adapter the command refuses with a clear message. GPU parts skip without an adapter unless
//! VIBROMAP_REQUIRE_GPU=1 (CI).

use crate::common;
use common::{gpu_available, vibromap, NO_GPU};

/// A study `check` can judge: the paper's contact law and 0.3 s + 0.2 s windows, so that the
/// statistics `check` compares have settled (`common::TINY`'s 0.02 s would not).
const CHECKED: &str = r#"
name = "tiny-check"
replicas = 2
t_settle = 0.3
t_average = 0.2
contact = "paper"

[axes]
omega = [133.2, 138.0]
feed_mass = [10.0, 30.0]
"#;

#[test]
fn a_tiny_study_matches_on_both_backends_at_both_precisions() {
    if !gpu_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), CHECKED).unwrap();
    let f64_supported = vibromap::engine::gpu::GpuEngine::new()
        .unwrap()
        .supports_f64();
    let precisions: &[&str] = if f64_supported {
        &["f32", "f64"]
    } else {
        &["f32"]
    };
    for precision in precisions {
        let out = vibromap(
            &[
                "check",
                "tiny.toml",
                "--sample",
                "8",
                "--precision",
                precision,
                "--json",
            ],
            dir.path(),
            &[],
        );
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{precision}: {}\n{stdout}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
        let rows = v["rows"].as_array().unwrap();
        assert_eq!(rows.len(), 8, "the whole 2 × 2 × 2 grid is compared");
        assert_eq!(v["failed"], 0);
        for r in rows {
            let (c, g) = (
                r["cpu"]["velocity_mean"].as_f64().unwrap(),
                r["gpu"]["velocity_mean"].as_f64().unwrap(),
            );
            assert!(
                c.is_finite() && g.is_finite() && c != 0.0,
                "{precision}: {r}"
            );
            assert!(r["ok"].as_bool().unwrap());
        }
    }
}

#[test]
fn check_without_an_adapter_is_a_clear_usage_error() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), CHECKED).unwrap();
    let out = vibromap(&["check", "tiny.toml"], dir.path(), &NO_GPU);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("check needs a GPU adapter"), "{stderr}");
    assert_eq!(
        stderr.lines().filter(|l| l.starts_with("error:")).count(),
        1,
        "one error line: {stderr}"
    );
}
