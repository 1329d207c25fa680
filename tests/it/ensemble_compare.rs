//! Two runs of an ensemble compared in distribution (issue 34 item 4, `output::attractor_match`):
//! the rule on hand-made points (shares that differ, shares within their intervals, one chaotic
//! attractor, a bias), `vibromap compare` on two tiny ensemble runs and an edited copy, and CPU
//! f64 against GPU f32 (`check` and `compare`; skipped without an adapter unless
//! VIBROMAP_REQUIRE_GPU=1).

use crate::common;
use common::{gpu_available, vibromap};
use std::path::Path;
use vibromap::engine::agreement::Tolerance;
use vibromap::engine::gpu::Precision;
use vibromap::engine::Status;
use vibromap::output::attractor_match::{match_point, shares_agree, PointMatch};
use vibromap::output::attractors::attractors_of;
use vibromap::output::results::ResultRow;

/// A run at velocity `v` with standard error `se` and a trough velocity amplitude of about
/// 0.3 m/s on a 5 s window (regular below se ≈ 2.7e-4).
fn run(replica: u32, v: f64, se: f64) -> ResultRow {
    ResultRow {
        index: replica as usize,
        omega_ss: 139.0,
        feed_mass: 10.0,
        eccentricity: 0.086,
        replica,
        phi0: 0.0,
        status: Status::Ok,
        velocity_mean: v,
        velocity_stderr: se,
        velocity_first_half: v,
        velocity_second_half: v,
        phidot_mean: 139.0,
        amp_x: 0.0015,
        amp_y: 0.0015,
        vibration_angle_deg: 45.0,
        elim1_amp: 0.001,
        elim2_amp: 0.001,
        throw_coefficient: 1.0,
        foundation_force_peak: 100.0,
        settled: true,
        settle_time: 2.0,
        average_time: 5.0,
        average_target_met: None,
        design: vec![],
    }
}

/// `counts[i]` runs at `velocities[i]` (sharp: se 1e-4), replicas numbered in order.
fn point(counts: &[usize], velocities: &[f64]) -> Vec<ResultRow> {
    let mut rows = Vec::new();
    for (&k, &v) in counts.iter().zip(velocities) {
        for _ in 0..k {
            let i = rows.len() as u32;
            rows.push(run(i, v + 1e-6 * i as f64, 1e-4));
        }
    }
    rows
}

fn verdict(a: &[ResultRow], b: &[ResultRow]) -> PointMatch {
    match_point(
        &attractors_of(a),
        &attractors_of(b),
        &Tolerance::for_precision(Precision::F32),
    )
}

#[test]
fn halves_against_nine_tenths_at_32_runs_differ() {
    let v = [0.10, 0.20];
    let m = verdict(&point(&[16, 16], &v), &point(&[29, 3], &v));
    assert!(!m.agrees, "{m:?}");
    assert_eq!(m.groups.len(), 2, "the same two attractors, matched");
    let g = &m.groups[0];
    assert_eq!((g.reference.runs, g.candidate.runs), (16, 29));
    assert!(
        !g.agrees && g.difference > 0.40 && g.allowed < 0.23,
        "{g:?}"
    );
    // 0.9/0.1 of 32 is 28.8: the rounding the other way differs too.
    assert!(!shares_agree(16, 32, 28, 32).2);
}

#[test]
fn thirty_one_of_32_against_all_32_agree() {
    let m = verdict(&point(&[31, 1], &[0.10, 0.20]), &point(&[32], &[0.10]));
    assert!(m.agrees, "{m:?}");
    assert_eq!(m.groups.len(), 2);
    let lone = &m.groups[1];
    assert_eq!(
        (lone.reference.runs, lone.candidate.runs),
        (1, 0),
        "the attractor the candidate never reached is share 0 there: {lone:?}"
    );
    assert!(lone.agrees && lone.allowed > 0.1);
}

#[test]
fn one_chaotic_attractor_spread_over_two_tenths_agrees() {
    // Irregular runs (se 0.01 on 5 s, sub-window spread 0.045) spread over 0.2 m/s, at
    // different places on the two sides.
    let a: Vec<ResultRow> = (0..32)
        .map(|i| run(i, -0.30 + 0.2 * i as f64 / 31.0, 0.01))
        .collect();
    let b: Vec<ResultRow> = (0..32)
        .map(|i| run(i, -0.31 + 0.2 * ((i * 7) % 32) as f64 / 31.0, 0.012))
        .collect();
    let (fa, fb) = (attractors_of(&a), attractors_of(&b));
    assert_eq!((fa.attractors.len(), fb.attractors.len()), (1, 1));
    assert!(fa.attractors[0].irregular && fb.attractors[0].irregular);
    let m = verdict(&a, &b);
    assert!(m.agrees && m.groups.len() == 1, "{m:?}");
}

#[test]
fn a_chaotic_attractor_split_on_one_side_is_compared_with_its_sum() {
    let a: Vec<ResultRow> = (0..32)
        .map(|i| run(i, -0.30 + 0.2 * i as f64 / 31.0, 0.01))
        .collect();
    // The same spread with a gap of 0.2 m/s in the middle, wider than the grouping joins:
    // two attractors on the candidate's side, both within the reference's one.
    let b: Vec<ResultRow> = (0..32)
        .map(|i| {
            let v = if i < 16 { -0.30 } else { -0.12 };
            run(i, v + 0.001 * i as f64, 0.002)
        })
        .collect();
    assert_eq!(attractors_of(&b).attractors.len(), 2);
    let m = verdict(&a, &b);
    assert!(m.agrees && m.groups.len() == 1, "{m:?}");
    assert_eq!(m.groups[0].candidate.attractors.len(), 2);
}

#[test]
fn a_bias_beyond_the_tolerance_floor_leaves_the_attractors_unmatched() {
    // f32 floor: 5e-3 + 3 % of 0.10 m/s = 8e-3.
    let a = point(&[32], &[0.10]);
    assert!(verdict(&a, &point(&[32], &[0.106])).agrees);
    let m = verdict(&a, &point(&[32], &[0.12]));
    assert!(!m.agrees, "{m:?}");
    assert_eq!(m.groups.len(), 2, "one attractor on each side only");
}

#[test]
fn runs_that_diverge_on_one_side_only_are_a_group_of_their_own() {
    let a = point(&[32], &[0.10]);
    let mut b = point(&[32], &[0.10]);
    for r in b.iter_mut().take(12) {
        r.status = Status::Diverged;
        r.velocity_mean = f64::NAN;
    }
    let m = verdict(&a, &b);
    assert!(!m.agrees);
    let d = m.groups.last().unwrap();
    assert!(d.diverged && d.candidate.runs == 12 && d.reference.runs == 0 && !d.agrees);
    for r in b.iter_mut().take(12).skip(1) {
        r.status = Status::Ok;
        r.velocity_mean = 0.10;
    }
    assert!(
        verdict(&a, &b).agrees,
        "1 of 32 diverged is within the interval"
    );
}

/// A tiny ensemble on `common::TINY`'s machine: 4 points × 8 runs from rest, 0.05 s windows.
const ENSEMBLE: &str = r#"
name = "tiny-ensemble"
runs = 8
sampler = "rest"
dt = 1e-5
t_settle = 0.05
t_average = 0.05
contact = "spring-dashpot"
backend = "cpu"

[axes]
omega = [133.2, 139.5]
feed_mass = [10.0, 30.0]
"#;

fn run_study(dir: &Path, text: &str, out: &str, extra: &[&str]) {
    std::fs::write(dir.join("s.toml"), text).unwrap();
    let mut args = vec!["study", "s.toml", "--out", out, "--quiet"];
    args.extend_from_slice(extra);
    let o = vibromap(&args, dir, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn compare_takes_an_ensemble_point_by_point_in_distribution() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run_study(d, ENSEMBLE, "a", &[]);
    run_study(d, ENSEMBLE, "b", &[]);
    let o = vibromap(&["compare", "a", "b", "--json"], d, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        (v["points"].as_u64(), v["agreeing"].as_u64()),
        (Some(4), Some(4))
    );
    assert_eq!(v["target"], 0.99);

    // All eight runs of point 1 moved to one sharp motion at 0.6 m/s, which no run of the
    // reference reaches: 8/8 against 0/8. (Moving only some runs is not enough at K = 8: the
    // tiny runs scatter over several attractors of 1–3 runs each, and a share of 3/8 against
    // 0/8 is within its interval.) A loose copy is compared against `a`, whose manifest says the
    // study is an ensemble.
    std::fs::create_dir_all(d.join("loose")).unwrap();
    let csv = std::fs::read_to_string(d.join("b/results.csv")).unwrap();
    let mut lines: Vec<String> = csv.lines().map(String::from).collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (v_col, se_col) = (col("velocity_mean"), col("velocity_stderr"));
    for (i, line) in lines.iter_mut().skip(1 + 8).take(8).enumerate() {
        let mut fields: Vec<String> = line.split(',').map(String::from).collect();
        fields[v_col] = format!("{}", 0.6 + 1e-4 * i as f64);
        fields[se_col] = "1e-4".to_string();
        *line = fields.join(",");
    }
    std::fs::write(d.join("loose/results.csv"), lines.join("\n") + "\n").unwrap();
    let o = vibromap(&["compare", "a", "loose/results.csv"], d, &[]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{stdout}");
    assert!(
        stdout.contains("3 of 4 points agree in distribution (75.00 %; target ≥ 99 %)"),
        "{stdout}"
    );
    assert!(
        stdout.contains("| 1 | 139.5 | 10 |") && stdout.contains("| 8/8 |"),
        "the disagreeing point's attractors are listed: {stdout}"
    );
    let o = vibromap(
        &["compare", "a", "loose/results.csv", "--min-fraction", "0.7"],
        d,
        &[],
    );
    assert!(o.status.success(), "3/4 ≥ 0.7");
}

#[test]
fn an_ensemble_agrees_in_distribution_on_cpu_f64_and_gpu_f32() {
    if !gpu_available() {
        return;
    }
    // The paper's contact law and 0.3 s + 0.2 s windows (as tests/it/check.rs), 8 runs from
    // rest at a point with one attractor and one between the direction change and the
    // resonance.
    let study = r#"
name = "tiny-ensemble-gpu"
runs = 8
sampler = "rest"
t_settle = 0.3
t_average = 0.2
contact = "paper"

[axes]
omega = [133.2, 139.5]
feed_mass = [10.0, 30.0]
"#;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run_study(d, study, "cpu", &["--backend", "cpu"]);
    run_study(d, study, "gpu", &["--backend", "gpu", "--precision", "f32"]);
    let o = vibromap(&["compare", "cpu", "gpu"], d, &[]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && stdout.contains("4 of 4 points agree in distribution"),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains("under the f32 tolerance"), "{stdout}");

    // `check` samples whole points: 2 points × 8 runs.
    let o = vibromap(&["check", "s.toml", "--sample", "2", "--json"], d, &[]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["in_distribution"]["points"], 2);
    assert_eq!(v["in_distribution"]["agreeing"], 2);
}
