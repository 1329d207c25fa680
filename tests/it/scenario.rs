//! Scenarios: the ω_ss schedule reaches the integrator exactly, a feed-mass step changes the
//! layers at its time and keeps their motion, the controller closes the loop through a law file,
//! and bad scenario files fail with the offending key named (exit status 2 from the CLI).

use std::path::Path;
use std::process::Command;
use vibromap::control::scenario::{run, summarise, Scenario};
use vibromap::control::schedule::{Change, Schedule};

const SHORT: &str = r#"
duration = 0.05
dt = 1e-5
contact = "spring-dashpot"
drive = "kinematic"
record_every = 1e-4
[params.feed]
mass = 10.0
columns = 2
layers = 2
[omega]
initial = 133.1
changes = [{ at = 0.01, to = 138.04, over = 0.02 }, { at = 0.04, to = 135.0 }]
"#;

#[test]
fn the_omega_schedule_is_applied_exactly() {
    let sc = Scenario::from_toml_str(SHORT, "short", Path::new("."), None).unwrap();
    let r = run(&sc, &|_| {}).unwrap();
    assert!(r.diverged_at.is_none());
    assert_eq!(r.records.len(), 501);
    let sched = Schedule {
        initial: 133.1,
        changes: vec![
            Change {
                at: 0.01,
                to: 138.04,
                over: 0.02,
            },
            Change {
                at: 0.04,
                to: 135.0,
                over: 0.0,
            },
        ],
    };
    for rec in &r.records {
        assert_eq!(
            rec.omega_cmd,
            sched.value(rec.t),
            "command at t = {}",
            rec.t
        );
        // Kinematic drive: φ̇ is the command itself.
        assert!(
            (rec.phidot - sched.value(rec.t)).abs() < 1e-9,
            "φ̇ at t = {}: {} vs {}",
            rec.t,
            rec.phidot,
            sched.value(rec.t)
        );
    }
    let mid = r
        .records
        .iter()
        .find(|x| (x.t - 0.02).abs() < 1e-9)
        .unwrap();
    assert!(
        (mid.omega_cmd - 0.5 * (133.1 + 138.04)).abs() < 1e-9,
        "half-way up the ramp: {}",
        mid.omega_cmd
    );
}

#[test]
fn a_feed_mass_step_happens_at_its_time_and_keeps_the_motion() {
    let text = SHORT.replace(
        "[omega]",
        "[feed_mass]\ninitial = 10.0\nchanges = [{ at = 0.025, to = 50.0 }]\n[omega]",
    );
    let sc = Scenario::from_toml_str(&text, "step", Path::new("."), None).unwrap();
    let r = run(&sc, &|_| {}).unwrap();
    for rec in &r.records {
        assert_eq!(
            rec.mass_true,
            if rec.t < 0.025 - 1e-12 { 10.0 } else { 50.0 },
            "t = {}",
            rec.t
        );
    }
    let i = r.records.iter().position(|x| x.t >= 0.025 - 1e-12).unwrap();
    let (a, b) = (&r.records[i - 1], &r.records[i]);
    // One record interval is 10 steps: the layer velocities change by bounded accelerations, not a jump.
    assert!(
        (a.feed_velocity - b.feed_velocity).abs() < 0.05,
        "{} → {}",
        a.feed_velocity,
        b.feed_velocity
    );
    let s = summarise(&sc, &r, 0.0);
    assert_eq!(s.events.len(), 3);
    assert_eq!(s.events.iter().filter(|e| e.kind == "feed-mass").count(), 1);
}

/// A change after the end of the run, and `--law` on an open-loop scenario, were silently
/// ignored (issue 20 item 9).
#[test]
fn a_change_after_the_end_and_a_law_without_controller_are_refused() {
    let base = Path::new(".");
    let e = Scenario::from_toml_str(
        &SHORT.replace("{ at = 0.04, to = 135.0 }", "{ at = 0.05, to = 135.0 }"),
        "x",
        base,
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains(
            "`omega.changes[1].at`: 0.05 s is not before the end of the run (duration = 0.05 s)"
        ),
        "{e}"
    );
    let e = Scenario::from_toml_str(
        &format!("{SHORT}\n[feed_mass]\ninitial = 10.0\nchanges = [{{ at = 0.2, to = 20.0 }}]\n"),
        "x",
        base,
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("`feed_mass.changes[0].at`"), "{e}");
    let e = Scenario::from_toml_str(SHORT, "x", base, Some(Path::new("law.toml")))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("`--law`") && e.contains("has no [controller]"),
        "{e}"
    );
}

#[test]
fn bad_scenarios_name_the_key() {
    let base = Path::new(".");
    let e = Scenario::from_toml_str(&SHORT.replace("duration", "durration"), "x", base, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("durration"), "{e}");
    let e = Scenario::from_toml_str(
        &SHORT.replace("over = 0.02", "over = 0.02, ovr = 1"),
        "x",
        base,
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("ovr"), "{e}");
    let e = Scenario::from_toml_str(
        &SHORT.replace("initial = 133.1", "initial = -1.0"),
        "x",
        base,
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("omega.initial"), "{e}");
    let e = Scenario::from_toml_str(
        &SHORT.replace("{ at = 0.04", "{ at = 0.02"),
        "x",
        base,
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("omega.changes[1].at"), "{e}");
    let e = Scenario::from_toml_str(
        &format!(
            "{SHORT}\n[controller]\nlaw = \"x.toml\"\nvelocity = 0.1\ndirection = \"right\"\n"
        ),
        "x",
        base,
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("not both"), "{e}");
    let e = Scenario::from_toml_str(
        &SHORT.replace("mass = 10.0", "mass = 10.0\nstiffness = 1e12"),
        "x",
        base,
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("`dt`") && e.contains("stability"), "{e}");
    // A step that holds for the initial 10 kg but not for the lightest mass the schedule reaches:
    // the protocol's check, with the mass that set the limit and a step that would do.
    let e = Scenario::from_toml_str(
        &format!("{SHORT}\n[feed_mass]\ninitial = 10.0\nchanges = [{{ at = 0.02, to = 0.01 }}]\n"),
        "x",
        base,
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("`dt`: 0.00001 s is beyond the stability limit")
            && e.contains("use dt <=")
            && e.contains("the lightest feed mass of the schedule, 0.01 kg"),
        "{e}"
    );
}

const LAW: &str = r#"format = 1
source = "synthetic"
eccentricity = 0.086
contact = "spring-dashpot"
dt = 1e-5
outside_table = "held at the nearest table mass"

[[curves]]
direction = "right"
velocity = 0.1
feed_mass = [10.0, 30.0, 50.0]
omega = [133.2, 132.6, 131.7]
omega_uncertainty = [0.01, 0.01, 0.01]
linear = { slope = -0.0375, intercept = 133.6, r_squared = 0.98, rms_residual = 0.05 }
"#;

#[test]
fn the_controller_scenario_follows_the_law_through_a_mass_step() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("law.toml"), LAW).unwrap();
    let text = r#"
duration = 0.4
contact = "spring-dashpot"
record_every = 1e-3
[params.feed]
columns = 2
layers = 2
[feed_mass]
initial = 10.0
changes = [{ at = 0.1, to = 50.0 }]
[controller]
law = "law.toml"
velocity = 0.1
direction = "right"
mass_filter_tau = 0.01
dead_zone = 0.1
rate_limit = 10.0
"#;
    let file = dir.path().join("ctl.toml");
    std::fs::write(&file, text).unwrap();
    let sc = Scenario::from_file(&file, None).unwrap();
    let r = run(&sc, &|_| {}).unwrap();
    let first = &r.records[0];
    assert_eq!(first.omega_cmd, 133.2);
    let last = r.records.last().unwrap();
    assert!((last.omega_cmd - 131.7).abs() < 0.01, "{}", last.omega_cmd);
    // Rate limit 10 rad/s² at 1 ms records: never more than 0.01 rad/s between records (+ one sample).
    let worst = r
        .records
        .windows(2)
        .map(|w| (w[1].omega_cmd - w[0].omega_cmd).abs())
        .fold(0.0, f64::max);
    assert!(worst <= 0.02 + 1e-9, "{worst}");
    // Takes ≥ 1.5/10 s to get there.
    let reached = r
        .records
        .iter()
        .find(|x| (x.omega_cmd - last.omega_cmd).abs() < 1e-9)
        .unwrap()
        .t;
    assert!(reached >= 0.1 + 0.14, "{reached}");

    // The CLI writes the series, the summary and the plots.
    let out = Command::new(env!("CARGO_BIN_EXE_vibromap"))
        .args(["scenario", "--quiet", "--out"])
        .arg(dir.path().join("out"))
        .arg(&file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "series.csv",
        "summary.json",
        "plots/feed_velocity.png",
        "plots/forces_zoom1.png",
        "plots/trough_velocity.svg",
    ] {
        assert!(dir.path().join("out").join(f).is_file(), "{f} missing");
    }
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("out/summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(summary["events"][0]["kind"], "feed-mass");
    assert_eq!(summary["events"][0]["target_after"], 0.1);

    // A setpoint the law does not cover, and an unknown key: exit status 2 naming them.
    std::fs::write(&file, text.replace("velocity = 0.1", "velocity = 0.3")).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_vibromap"))
        .args(["scenario", "--quiet", "--out"])
        .arg(dir.path().join("out2"))
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("controller.velocity"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::write(&file, text.replace("dead_zone", "deadzone")).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_vibromap"))
        .args(["scenario", "--quiet", "--out"])
        .arg(dir.path().join("out3"))
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("deadzone"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_shipped_scenarios_and_their_law_load() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("studies/scenarios");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if !name.ends_with(".toml") || name == "control-law.toml" {
            continue;
        }
        let sc = Scenario::from_file(&path, None).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(sc.duration, 10.0, "{name}");
        n += 1;
    }
    assert!(n >= 4, "the four paper scenarios are shipped, found {n}");
    let law = vibromap::control::law::ControlLaw::from_file(&dir.join("control-law.toml")).unwrap();
    assert_eq!(
        law.speeds(vibromap::control::law::Direction::Right),
        vec![0.1]
    );
    assert_eq!(
        law.speeds(vibromap::control::law::Direction::Left),
        vec![0.1]
    );
}

#[test]
fn the_summary_measures_reversal_time_velocities_and_amplitudes() {
    use vibromap::control::scenario::{Record, ScenarioRun};
    let text = "duration = 2.0\ncontact = \"spring-dashpot\"\nsummary_window = 0.5\n[omega]\ninitial = 133.1\nchanges = [{ at = 1.0, to = 138.04, over = 0.2 }]\n[target_velocity]\ninitial = 0.1\nchanges = [{ at = 1.0, to = -0.1, over = 0.2 }]\n";
    let sc = Scenario::from_toml_str(text, "synthetic", Path::new("."), None).unwrap();
    // Velocity +0.1 until 1 s, then linear to −0.1 at 1.4 s (zero at 1.2 s); x vibrates with
    // amplitude 1 mm, 3 mm for 0.1 s at 1.3 s, 2 mm after 1.5 s.
    let records: Vec<Record> = (0..=2000)
        .map(|i| {
            let t = i as f64 * 1e-3;
            let v = if t < 1.0 {
                0.1
            } else if t < 1.4 {
                0.1 - 0.5 * (t - 1.0)
            } else {
                -0.1
            };
            let amp = if (1.3..1.4).contains(&t) {
                3e-3
            } else if t >= 1.5 {
                2e-3
            } else {
                1e-3
            };
            Record {
                t,
                omega_cmd: 133.1,
                phidot: 133.1,
                feed_velocity: v,
                feed_velocity_interval: v,
                feed_velocity_avg: v,
                feed_displacement: 0.0,
                x: amp * (133.1 * t).sin(),
                y: 0.0,
                vx: 0.0,
                vy: 0.0,
                f_s2: 0.0,
                f_f2: 0.0,
                foundation_fy: 0.0,
                mass_true: 20.0,
                mass_measured: 20.0,
                mass_used: f64::NAN,
                mass_from_force: 20.0,
            }
        })
        .collect();
    let run = ScenarioRun {
        records,
        diverged_at: None,
        steps: 0,
    };
    let s = summarise(&sc, &run, 0.0);
    let e = &s.events[0];
    assert!(
        (e.velocity_before - 0.1).abs() < 1e-12 && (e.velocity_after + 0.1).abs() < 1e-12,
        "{e:?}"
    );
    assert!(e.reversed);
    let t_rev = e.time_to_reverse.unwrap();
    assert!((t_rev - 0.2).abs() <= 1.5e-3, "{t_rev}");
    assert_eq!(e.target_after, Some(-0.1));
    assert!(
        (e.amp_x_before - 1e-3).abs() < 2e-5 && (e.amp_x_after - 2e-3).abs() < 4e-5,
        "{e:?}"
    );
    assert!(
        (e.amp_x_ratio - 1.5).abs() < 0.03,
        "peak 3 mm over the larger steady 2 mm: {}",
        e.amp_x_ratio
    );
}

#[test]
fn the_foundation_force_gives_the_feed_mass_after_a_step() {
    let text = "duration = 4.0\nwarmup = 1.0\ncontact = \"spring-dashpot\"\nrecord_every = 1e-2\n[params.feed]\ncolumns = 2\nlayers = 2\n[feed_mass]\ninitial = 10.0\nchanges = [{ at = 0.5, to = 30.0 }]\n[omega]\ninitial = 133.2\n";
    let sc = Scenario::from_toml_str(text, "force", Path::new("."), None).unwrap();
    let r = run(&sc, &|_| {}).unwrap();
    let before: Vec<f64> = r
        .records
        .iter()
        .filter(|x| x.t > 0.2 && x.t < 0.5)
        .map(|x| x.mass_from_force)
        .collect();
    let late: Vec<f64> = r
        .records
        .iter()
        .filter(|x| x.t > 3.0)
        .map(|x| x.mass_from_force)
        .collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!((mean(&before) - 10.0).abs() < 1.0, "{}", mean(&before));
    assert!(
        (mean(&late) - 30.0).abs() < 1.0,
        "the estimate follows the step: {}",
        mean(&late)
    );
}
