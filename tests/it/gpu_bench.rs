//! `vibromap bench` on the GPU (issue 9 item 4/5): one JSON line per measurement, each naming
//! the adapter, its driver and device type, settle and average steps apart, batches up to
//! `--max-batch` exactly; a software adapter only with `--allow-software`. Skips without an
//! adapter unless VIBROMAP_REQUIRE_GPU=1 (the one GPU harness, tests/common/gpu.rs).

use crate::common::gpu as gpu_harness;

use gpu_harness::engine;
use std::process::Command;

fn bench(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_vibromap"))
        .arg("bench")
        .args(args)
        .env(
            "XDG_RUNTIME_DIR",
            std::env::var("XDG_RUNTIME_DIR").unwrap_or("/tmp".into()),
        )
        .output()
        .unwrap()
}

#[test]
fn bench_writes_one_json_line_per_measurement_naming_the_adapter() {
    let Some(e) = engine() else { return };
    let info = e.adapter_info();
    let out = bench(&[
        "--backend",
        "gpu",
        "--seconds",
        "0.05",
        "--max-batch",
        "6",
        "--all-batches",
        "--scheme",
        "explicit",
        "--precision",
        "f32",
        "--json",
        "--allow-software",
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| {
            serde_json::from_str(l)
                .unwrap_or_else(|e| panic!("not one JSON object per line ({e}): {l}"))
        })
        .collect();
    // The pipelines' first use (phase `compile`), then batches 1, 4 and the --max-batch 6
    // itself, for each phase.
    let got: Vec<(String, u64)> = lines
        .iter()
        .map(|m| {
            (
                m["phase"].as_str().unwrap().to_string(),
                m["batch"].as_u64().unwrap(),
            )
        })
        .collect();
    let want: Vec<(String, u64)> = std::iter::once(("compile".to_string(), 1))
        .chain(
            ["settle", "average"]
                .iter()
                .flat_map(|p| [1u64, 4, 6].map(|b| (p.to_string(), b))),
        )
        .collect();
    assert_eq!(got, want);
    let kernel = if e.unrolled() { "unrolled" } else { "rolled" };
    for m in &lines {
        assert_eq!(m["kernel"], kernel, "{m}");
        assert_eq!(m["adapter"], info.name.as_str(), "{m}");
        assert_eq!(m["driver"], info.driver.as_str(), "{m}");
        assert_eq!(m["device_type"], info.device_type.as_str(), "{m}");
        let rate = m["instance_steps_per_s"].as_f64().unwrap();
        let wall_rate = m["wall_instance_steps_per_s"].as_f64().unwrap();
        assert!(rate > 0.0 && rate.is_finite() && wall_rate > 0.0, "{m}");
        assert!(m["steps"].as_u64().unwrap() >= 16, "{m}");
    }
}

/// Issue 21: `--batches` replaces the ×4 ladder (every batch measured, in the order given) and
/// `--kernel` switches the kernel's form away from the adapter's default, named in each line.
#[test]
fn bench_measures_the_batches_given_with_the_kernel_asked_for() {
    let Some(e) = engine() else { return };
    let other = if e.unrolled() { "rolled" } else { "unrolled" };
    let out = bench(&[
        "--backend",
        "gpu",
        "--seconds",
        "0.02",
        "--batches",
        "3,2",
        "--scheme",
        "explicit",
        "--phase",
        "settle",
        "--precision",
        "f32",
        "--kernel",
        other,
        "--json",
        "--allow-software",
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let got: Vec<(&str, u64, &str)> = lines
        .iter()
        .map(|m| {
            (
                m["phase"].as_str().unwrap(),
                m["batch"].as_u64().unwrap(),
                m["kernel"].as_str().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        got,
        vec![
            ("compile", 1, other),
            ("settle", 3, other),
            ("settle", 2, other)
        ]
    );
    let refused = bench(&["--backend", "gpu", "--batches", "0", "--allow-software"]);
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("`--batches`"));
}

#[test]
fn bench_refuses_a_software_adapter_without_allow_software() {
    let Some(e) = engine() else { return };
    if !e.is_software() {
        eprintln!("skipping: {} is hardware", e.adapter_name());
        return;
    }
    let out = bench(&[
        "--backend",
        "gpu",
        "--seconds",
        "0.05",
        "--max-batch",
        "1",
        "--json",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--allow-software") && err.contains(&e.adapter_info().name),
        "{err}"
    );
    assert!(out.stdout.is_empty(), "nothing measured, nothing printed");
    let out = bench(&[
        "--backend",
        "gpu",
        "--adapter",
        "no-such-card",
        "--max-batch",
        "1",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("`no-such-card` (--adapter)"), "{err}");
}
