//! Initial-condition ensembles and their attractors (issue 34) end to end: study keys refused
//! with their fixes, a point with two attractors found from the model and a point with one
//! irregular attractor, on the CPU reference and on the GPU (lavapipe in CI: the GPU part skips
//! without an adapter unless VIBROMAP_REQUIRE_GPU=1), and the `perturbed` sampler's results
//! independent of how the study is cut into chunks.
//!
//! The known answers come from the model run long (docs/VALIDATION.md "Attractors"): 16 cold
//! starts (rotor angle 2πr/16) averaged for 40 s after settling.
//! - ω 140.25 rad/s, 20 kg: runs 7, 8, 9 stay at −0.2319 m/s, the other 13 at −0.627…−0.639
//!   (12 of them within −0.6272…−0.6311): two motions 0.4 m/s apart that persist.
//! - ω 138.75 rad/s, 10 kg: the 16 runs' 40 s means lie within −0.349…−0.344 m/s while their
//!   5 s means spread over 0.03 m/s: one irregular attractor sampled by short windows.

use crate::common::{gpu_available, ok, refused, run};
use vibromap::output::attractors::AttractorRow;

const KNOWN: &str = r#"
name = "known-attractors"
runs = 16
sampler = "rest"

[axes]
omega = [138.75, 140.25]
feed_mass = [10.0, 20.0]
"#;

fn attractors(dir: &std::path::Path) -> Vec<AttractorRow> {
    csv::Reader::from_path(dir.join("attractors.csv"))
        .unwrap()
        .deserialize()
        .collect::<Result<_, _>>()
        .unwrap()
}

fn at(rows: &[AttractorRow], omega: f64, mass: f64) -> Vec<AttractorRow> {
    rows.iter()
        .filter(|r| r.omega_ss == omega && r.feed_mass == mass)
        .cloned()
        .collect()
}

/// The known answers above, on the attractors one backend found.
fn assert_known_answers(rows: &[AttractorRow], backend: &str) {
    let two = at(rows, 140.25, 20.0);
    assert!(two.len() >= 2, "{backend}: {two:#?}");
    let main = &two[0];
    assert!(
        (main.velocity_mean + 0.629).abs() < 0.005,
        "{backend}: {main:?}"
    );
    let slow = two
        .iter()
        .find(|a| (a.velocity_mean + 0.2319).abs() < 0.003)
        .unwrap_or_else(|| panic!("{backend}: no attractor at −0.232 m/s: {two:#?}"));
    // The long runs' share, 3 of 16, inside the interval of the share this ensemble found.
    assert!(
        slow.share_low <= 3.0 / 16.0 && 3.0 / 16.0 <= slow.share_high,
        "{backend}: {slow:?}"
    );
    assert!(
        main.share_low <= 12.0 / 16.0 && 12.0 / 16.0 <= main.share_high,
        "{backend}: {main:?}"
    );
    let one = at(rows, 138.75, 10.0);
    assert_eq!(
        one.len(),
        1,
        "{backend}: one irregular attractor, not split: {one:#?}"
    );
    assert!(one[0].irregular, "{backend}: {:?}", one[0]);
    assert_eq!(one[0].runs, 16);
    assert!(
        one[0].velocity_max - one[0].velocity_min > 0.005,
        "{backend}: the runs' window means spread: {:?}",
        one[0]
    );
    assert!(
        (one[0].velocity_mean + 0.347).abs() < 0.01,
        "{backend}: {:?}",
        one[0]
    );
}

#[test]
fn the_cpu_finds_the_two_attractors_and_the_irregular_one_that_the_long_runs_show() {
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("known.toml"), KNOWN).unwrap();
    ok(&run(
        &["study", "known.toml", "--backend", "cpu", "--out", "cpu"],
        d.path(),
    ));
    let rows = attractors(&d.path().join("cpu"));
    assert_known_answers(&rows, "cpu");
    // The slow motion's runs are the ones the long runs put there (the CPU is deterministic).
    let slow = at(&rows, 140.25, 20.0)
        .into_iter()
        .find(|a| (a.velocity_mean + 0.2319).abs() < 0.003)
        .unwrap();
    assert_eq!(slow.run_list, "7 8 9");
    // points.csv carries the ensemble's columns.
    let points = std::fs::read_to_string(d.path().join("cpu/points.csv")).unwrap();
    let header = points.lines().next().unwrap();
    assert!(
        header.ends_with(
            "attractors,main_share,main_velocity,direction_certainty,direction_certainty_low,direction_certainty_high,attractor_velocity_min,attractor_velocity_max"
        ),
        "{header}"
    );
}

#[test]
fn the_gpu_finds_the_same_attractors_with_shares_within_their_intervals() {
    if !gpu_available() {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("known.toml"), KNOWN).unwrap();
    ok(&run(
        &["study", "known.toml", "--backend", "gpu", "--out", "gpu"],
        d.path(),
    ));
    assert_known_answers(&attractors(&d.path().join("gpu")), "gpu");
}

const PERTURBED: &str = r#"
name = "perturbed"
runs = 4
sampler = "perturbed"
sampler_seed = 7
t_settle = 0.2
t_average = 0.1
settle_window = 0

[perturbation]
body_scale = 0.3

[axes]
omega = [133.2, 139.0]
feed_mass = [10.0, 30.0]
"#;

#[test]
fn perturbed_runs_are_a_function_of_the_seed_point_and_run_not_of_the_chunking() {
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("p.toml"), PERTURBED).unwrap();
    ok(&run(
        &["study", "p.toml", "--backend", "cpu", "--out", "a"],
        d.path(),
    ));
    ok(&run(
        &[
            "study",
            "p.toml",
            "--backend",
            "cpu",
            "--out",
            "b",
            "--chunk-size",
            "3",
        ],
        d.path(),
    ));
    let read = |dir: &str, f: &str| std::fs::read(d.path().join(dir).join(f)).unwrap();
    for f in ["results.csv", "points.csv", "attractors.csv"] {
        assert_eq!(read("a", f), read("b", f), "{f}");
    }
    // Another seed starts the runs elsewhere: the rows change.
    std::fs::write(
        d.path().join("q.toml"),
        PERTURBED.replace("sampler_seed = 7", "sampler_seed = 8"),
    )
    .unwrap();
    ok(&run(
        &["study", "q.toml", "--backend", "cpu", "--out", "c"],
        d.path(),
    ));
    assert_ne!(read("a", "results.csv"), read("c", "results.csv"));
}

#[test]
fn a_study_without_ensemble_keys_writes_no_attractors_and_its_points_as_before() {
    let d = tempfile::tempdir().unwrap();
    let plain = PERTURBED
        .replace(
            "runs = 4\nsampler = \"perturbed\"\nsampler_seed = 7\n",
            "replicas = 2\n",
        )
        .replace("[perturbation]\nbody_scale = 0.3\n", "");
    std::fs::write(d.path().join("plain.toml"), plain).unwrap();
    ok(&run(
        &["study", "plain.toml", "--backend", "cpu", "--out", "o"],
        d.path(),
    ));
    assert!(!d.path().join("o/attractors.csv").exists());
    let points = std::fs::read_to_string(d.path().join("o/points.csv")).unwrap();
    assert!(!points
        .lines()
        .next()
        .unwrap()
        .contains("direction_certainty"));
}

#[test]
fn bad_ensemble_keys_are_refused_with_their_fix() {
    let d = tempfile::tempdir().unwrap();
    let base = "name = \"bad\"\nt_settle = 0.1\nt_average = 0.1\n";
    let cases: [(&str, &[&str]); 5] = [
        ("runs = 4\nreplicas = 2\n", &["`runs`", "give one"]),
        ("runs = 0\n", &["`runs`", "at least 1"]),
        (
            "sampler = \"rest\"\nstart = \"warm\"\n",
            &["`start`", "cold"],
        ),
        (
            "sampler = \"phase\"\n[perturbation]\nlayer_lift = 1e-3\n",
            &["`perturbation`", "sampler = \"perturbed\""],
        ),
        (
            "sampler = \"perturbed\"\n[perturbation]\nlayer_velocity = -1.0\n",
            &["perturbation.layer_velocity", "[0, 5] m/s"],
        ),
    ];
    for (i, (keys, must)) in cases.iter().enumerate() {
        let f = format!("bad{i}.toml");
        std::fs::write(d.path().join(&f), format!("{base}{keys}")).unwrap();
        refused(
            &run(&["study", &f, "--backend", "cpu", "--out", "o"], d.path()),
            must,
        );
        assert!(!d.path().join("o").exists(), "{keys}: nothing written");
    }
}
