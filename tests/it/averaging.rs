//! The averaging window under a precision target (issue 33, `engine::averaging`): a run stops
//! early where its target is met and runs to `t_average` where it cannot be; the CPU lanes stop
//! where the reference stops, bit for bit; a study records what each run averaged.

use crate::common::{ok, run};
use vibromap::engine::averaging::{Averaging, Window};
use vibromap::engine::cpu::{run_batch, CpuJob};
use vibromap::engine::{run_instance, RunSpec, Timing};
use vibromap::linear::warm_start::Start;
use vibromap::model::{Params, Scheme};

const DT: f64 = 3.2e-5;

fn timing(averaging: Averaging) -> Timing {
    Timing {
        dt: DT,
        // The default detection of the steady state (about 3 s here): a run that averages
        // a transient still decaying sees its cells drift and does not stop early.
        t_settle: 6.0,
        t_average: 3.0,
        scheme: Scheme::Implicit,
        start: Start::Warm,
        settle_window: 0.5,
        averaging,
    }
}

fn target(tolerance: f64) -> Averaging {
    Averaging {
        tolerance,
        t_min: 0.3,
        ..Averaging::default()
    }
}

fn params(feed_mass: f64) -> Params {
    let mut p = Params::default();
    p.feed.mass = feed_mass;
    p
}

#[test]
fn a_reachable_target_ends_the_window_early_and_an_unreachable_one_runs_it_full() {
    let p = params(20.0);
    // The right band's regular sliding motion: its cells agree to ~1e-5 m/s within a second.
    let early = run_instance(&p, &RunSpec::new(133.2, timing(target(2e-4))), 0.0, None);
    assert_eq!(early.target_met, Some(true), "{early:?}");
    assert!(
        early.average_time >= 0.3 && early.average_time < 1.0,
        "stopped after {} s",
        early.average_time
    );
    assert!(early.velocity_stderr <= 2e-4, "{early:?}");
    // A target no finite window meets: the window runs to t_average and says so.
    let full = run_instance(&p, &RunSpec::new(133.2, timing(target(1e-12))), 0.0, None);
    assert_eq!(full.target_met, Some(false), "{full:?}");
    assert!(
        (full.average_time - 3.0).abs() < 1.5 * DT,
        "{}",
        full.average_time
    );
    // Both start from the same settled state: the early mean agrees with the full window's within
    // their combined errors, and the full window's error is the smaller.
    let combined = (early.velocity_stderr.powi(2) + full.velocity_stderr.powi(2)).sqrt();
    assert!(
        (early.velocity_mean - full.velocity_mean).abs() <= 3.0 * combined,
        "{} against {} (± {combined})",
        early.velocity_mean,
        full.velocity_mean
    );
    assert!(full.velocity_stderr < early.velocity_stderr);
    // Without a target the protocol is the fixed window: no target recorded, the whole window.
    let fixed = run_instance(
        &p,
        &RunSpec::new(133.2, timing(Averaging::default())),
        0.0,
        None,
    );
    assert_eq!(fixed.target_met, None);
    assert!((fixed.average_time - 3.0).abs() < 1.5 * DT);
    assert!((fixed.instance_time - fixed.settle_time - 3.0).abs() < 3.0 * DT);
}

#[test]
fn the_cpu_lanes_stop_where_the_reference_stops() {
    // Four operating points that meet the target at different cells, and one that cannot, in one
    // lane group: each lane ends its window at its own step and the freed lane takes the next.
    let points = [
        (133.2, 20.0, 2e-4),
        (133.6, 30.0, 2e-4),
        (134.0, 40.0, 5e-5),
        (132.8, 10.0, 1e-12),
        (133.4, 50.0, 2e-4),
    ];
    let jobs: Vec<CpuJob> = points
        .iter()
        .map(|&(omega, mass, tol)| CpuJob {
            params: params(mass),
            spec: RunSpec::new(omega, timing(target(tol))),
            phi0: 0.0,
            perturbation: None,
        })
        .collect();
    let lanes = run_batch(&jobs, None);
    for (job, lane) in jobs.iter().zip(&lanes) {
        let reference = run_instance(&job.params, &job.spec, job.phi0, None);
        assert_eq!(lane, &reference, "ω = {}", job.spec.omega_ss);
    }
    let times: Vec<f64> = lanes.iter().map(|s| s.average_time).collect();
    assert!(times[3] > 2.9 && times[0] < 1.0, "{times:?}");
}

#[test]
fn the_taper_without_a_target_averages_the_whole_window_with_its_cells() {
    let p = params(20.0);
    let taper = Averaging {
        window: Window::Taper,
        cell_turns: 8,
        ..Averaging::default()
    };
    let tapered = run_instance(&p, &RunSpec::new(133.2, timing(taper)), 0.0, None);
    let flat = run_instance(
        &p,
        &RunSpec::new(133.2, timing(Averaging::default())),
        0.0,
        None,
    );
    assert_eq!(tapered.target_met, None);
    assert!((tapered.average_time - 3.0).abs() < 1.5 * DT);
    // The same motion, another weighting: the means agree within both errors.
    let combined = (tapered.velocity_stderr.powi(2) + flat.velocity_stderr.powi(2)).sqrt();
    assert!(
        (tapered.velocity_mean - flat.velocity_mean).abs() <= 3.0 * combined,
        "{tapered:?} {flat:?}"
    );
    assert_ne!(
        tapered.velocity_mean, flat.velocity_mean,
        "the taper changed nothing"
    );
}

#[test]
fn a_study_with_a_target_records_what_each_run_averaged() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("target.toml");
    std::fs::write(
        &file,
        "t_settle = 6.0\nt_average = 3.0\naverage_tolerance = 2e-4\nt_average_min = 0.3\nbackend = \"cpu\"\n[axes]\nomega = [133.2, 133.6]\nfeed_mass = [20.0, 30.0]\n",
    )
    .unwrap();
    let out = dir.path().join("out");
    ok(&run(
        &[
            "study",
            file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        dir.path(),
    ));
    let rows = vibromap::output::results::read_results(&out.join("results.csv")).unwrap();
    assert_eq!(rows.len(), 4);
    for r in &rows {
        assert_eq!(r.average_target_met, Some(true), "{r:?}");
        assert!(r.average_time < 1.0 && r.average_time >= 0.3, "{r:?}");
        assert!(r.velocity_stderr <= 2e-4, "{r:?}");
    }
    let header = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let header = header.lines().next().unwrap();
    assert!(
        header.ends_with("settle_time,average_time,average_target_met"),
        "{header}"
    );
    let points = std::fs::read_to_string(out.join("points.csv")).unwrap();
    assert!(points.lines().next().unwrap().ends_with("instance_time"));
    // The manifest's study reads back with its averaging rule, which `validate` accepts.
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
    let averaging = &manifest["study"]["timing"]["averaging"];
    assert_eq!(averaging["tolerance"], 2e-4, "{manifest}");
    let report = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        report.contains("Effort map"),
        "the report draws the effort map"
    );
}

#[test]
fn a_bad_averaging_key_is_refused_with_its_name() {
    let dir = tempfile::tempdir().unwrap();
    for (line, key) in [
        ("average_tolerance = -1e-4", "`average_tolerance`"),
        ("average_rel_tolerance = -0.1", "`average_rel_tolerance`"),
        (
            "average_tolerance = 1e-4\nt_average_min = 9.0",
            "`t_average_min`",
        ),
        ("average_cell_turns = 0", "`average_cell_turns`"),
        ("window = \"hann\"", "window"),
    ] {
        let file = dir.path().join("bad.toml");
        std::fs::write(
            &file,
            format!("t_average = 5.0\n{line}\n[axes]\nomega = [133.2]\n"),
        )
        .unwrap();
        let out = dir.path().join("out");
        let o = run(
            &[
                "study",
                file.to_str().unwrap(),
                "--dry-run",
                "--out",
                out.to_str().unwrap(),
            ],
            dir.path(),
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{line}: {err}");
        assert!(err.contains(key), "{line}: {err}");
    }
}

#[test]
fn a_target_stops_at_the_same_step_whatever_the_chunks_and_after_a_resume() {
    // Stopping is a function of the run alone: one chunk per instance and one chunk for all give
    // the same bytes.
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("target.toml");
    std::fs::write(
        &file,
        "t_settle = 6.0\nt_average = 3.0\naverage_tolerance = 2e-4\nt_average_min = 0.3\nsettle_window = 0.25\nbackend = \"cpu\"\n[axes]\nomega = [133.2, 133.6, 138.0]\nfeed_mass = [20.0]\n",
    )
    .unwrap();
    let mut tables = Vec::new();
    for (name, chunk) in [("one", "1"), ("all", "64")] {
        let out = dir.path().join(name);
        ok(&run(
            &[
                "study",
                file.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--chunk-size",
                chunk,
            ],
            dir.path(),
        ));
        tables.push(std::fs::read(out.join("results.csv")).unwrap());
    }
    assert_eq!(tables[0], tables[1]);
    // A run that lost its last chunk (a kill before its journal line) resumes to the same bytes.
    let one = dir.path().join("one");
    crate::common::forget_last_chunk(&one);
    ok(&run(
        &[
            "study",
            file.to_str().unwrap(),
            "--out",
            one.to_str().unwrap(),
            "--resume",
        ],
        dir.path(),
    ));
    assert_eq!(std::fs::read(one.join("results.csv")).unwrap(), tables[1]);
    let text = String::from_utf8(tables.remove(0)).unwrap();
    assert!(text.contains(",true\n"), "a run met its target:\n{text}");
    let report = std::fs::read_to_string(dir.path().join("one/report.html")).unwrap();
    assert!(report.contains("until the calibrated error of velocity_mean is 0.0002 m/s"));
}

#[test]
fn calibrate_replays_every_rule_on_long_runs_and_counts_their_coverage() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("cal.toml");
    std::fs::write(
        &file,
        "t_settle = 6.0\nt_average = 2.0\n[axes]\nomega = [133.2, 134.0, 135.0]\nfeed_mass = [20.0]\n",
    )
    .unwrap();
    let csv = dir.path().join("cal.csv");
    let args = |extra: &[&str]| {
        let mut a = vec![
            "calibrate",
            file.to_str().unwrap(),
            "--points",
            "2",
            "--reference",
            "4",
            "--windows",
            "1",
            "--cell-turns",
            "4,8",
        ];
        a.extend_from_slice(extra);
        a.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let argv = args(&["--csv", csv.to_str().unwrap()]);
    let argv: Vec<&str> = argv.iter().map(String::as_str).collect();
    let o = run(&argv, dir.path());
    ok(&o);
    let table = String::from_utf8_lossy(&o.stdout);
    // One row per rule: the batch means and four cell rules over the 1 s window, four targets.
    for rule in [
        "batch@1",
        "flat/4@1",
        "taper/8@1",
        "flat/4-target",
        "taper/8-target",
    ] {
        let row = table
            .lines()
            .find(|l| l.starts_with(&format!("| {rule} |")))
            .unwrap_or_else(|| panic!("no row {rule}:\n{table}"));
        assert!(row.contains("/2 |"), "{row}");
    }
    let rows = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(rows.lines().count(), 1 + 2 * 9, "{rows}");
    assert!(rows.starts_with("omega_ss,feed_mass,settle_time,v_reference,stderr_reference,rule,"));
    // The regular right band: the fixed flat cells' 95 % interval covers the 4 s mean.
    for line in rows.lines().filter(|l| l.contains(",flat/4@1,")) {
        assert!(line.contains(",true,"), "{line}");
    }
    // An existing --csv is not overwritten; a zero count is refused with its flag.
    let again = run(&argv, dir.path());
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("`--csv`"));
    let o = run(
        &["calibrate", file.to_str().unwrap(), "--points", "0"],
        dir.path(),
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("`--points`"));
}
