//! The layered feed on a prescribed trough vibration (`motor.drive = "prescribed"`) against the
//! point-mass theory of vibratory conveying (issue 14; docs/VALIDATION.md §7). The reference,
//! `conveying_theory`, is an event-driven integrator of rest, slide and flight with plastic
//! impacts and the friction impulse μP on landing, written without the layered feed's code.

use vibromap::conveying_theory;

use conveying_theory::{amplitude_for_throw, linear, run};
use std::process::Command;
use vibromap::engine::cpu::{default_dt, run_instance, RunSpec, Timing};
use vibromap::engine::Stats;
use vibromap::linear::warm_start::Start;
use vibromap::model::{ContactLaw, DriveKind, Params, Scheme};

const OMEGA: f64 = 133.2;
const G: f64 = 9.81;
const MU: f64 = 0.4;

/// The stated tolerance of the comparison, in K_v = v / (A ω cos β): the largest difference
/// measured over the grid below is 0.024 (Γ = 2, β = 30°, where K_v rises steeply with Γ and
/// the residual restitution R = 0.01 matters most; docs/VALIDATION.md §7).
const KV_TOLERANCE: f64 = 0.03;

/// A 1 × 1 feed (one layer of the default 20 kg) on a straight-line prescribed vibration of
/// throw number Γ at β.
fn prescribed(gamma: f64, beta_deg: f64, restitution: f64) -> Params {
    let mut p = Params::default();
    p.motor.drive = DriveKind::Prescribed;
    p.vibration.amplitude = amplitude_for_throw(gamma, beta_deg, OMEGA, G);
    p.vibration.angle_deg = beta_deg;
    p.feed.columns = 1;
    p.feed.layers = 1;
    p.feed.friction = MU;
    p.feed.restitution = restitution;
    p.gravity = G;
    p.validate().unwrap();
    p
}

/// 2 s settling + 2 s averaging (≈ 90 periods) at the default step of the contact law.
fn layered(p: &Params, scheme: Scheme) -> Stats {
    let timing = Timing {
        dt: default_dt(p.feed.contact, scheme),
        t_settle: 2.0,
        t_average: 2.0,
        scheme,
        start: Start::Warm,
        settle_window: 0.0,
        averaging: Default::default(),
    };
    timing.validate(p).unwrap();
    run_instance(p, &RunSpec::new(OMEGA, timing), 0.0, None)
}

fn kv_scale(p: &Params) -> f64 {
    p.vibration.amplitude * OMEGA * p.vibration.angle_deg.to_radians().cos()
}

/// K_v of the point-mass theory: 60 periods from rest, the last 20 averaged.
fn theory_kv(p: &Params) -> f64 {
    let a = p.vibration.amplitude;
    let out = run(&linear(a, p.vibration.angle_deg, OMEGA, MU, G), 60, 20);
    assert!(
        (out.velocity_halves[0] - out.velocity_halves[1]).abs() < 1e-6 * kv_scale(p),
        "the point-mass motion is not periodic: {out:?}"
    );
    out.velocity / kv_scale(p)
}

#[test]
fn layered_1x1_feed_conveys_as_the_point_mass_theory_in_the_sliding_and_hopping_regimes() {
    let mut worst: (f64, f64, f64) = (0.0, 0.0, 0.0);
    for &beta in &[30.0, 45.0] {
        for &gamma in &[0.4, 0.7, 0.9, 1.2, 1.6, 2.0, 2.5, 3.0] {
            let p = prescribed(gamma, beta, 0.01);
            let theory = theory_kv(&p);
            let st = layered(&p, Scheme::Implicit);
            assert!(!st.diverged && st.settled, "Γ {gamma}, β {beta}: {st:?}");
            // The statistic is exactly the throw number of the prescribed motion.
            assert!(
                (st.throw_coefficient - gamma).abs() < 1e-6 * gamma,
                "Γ {gamma}: throw coefficient {}",
                st.throw_coefficient
            );
            assert!((st.vibration_angle_deg - beta).abs() < 1e-6);
            let kv = st.velocity_mean / kv_scale(&p);
            let diff = kv - theory;
            println!("β {beta}° Γ {gamma}: K_v theory {theory:.4}, layered {kv:.4}, difference {diff:+.4}");
            assert!(
                diff.abs() <= KV_TOLERANCE,
                "Γ {gamma}, β {beta}°: K_v {kv:.4} against the point-mass theory's {theory:.4}"
            );
            if diff.abs() > worst.0.abs() {
                worst = (diff, gamma, beta);
            }
        }
    }
    println!(
        "largest difference {:+.4} at Γ {}, β {}°",
        worst.0, worst.1, worst.2
    );
}

#[test]
fn the_remaining_difference_shrinks_with_the_restitution() {
    // Γ = 2, β = 30°: the largest difference of the grid. A layer that bounces (R > 0) lands
    // later and conveys faster than the plastic point mass; R → 0 approaches the theory.
    let theory = theory_kv(&prescribed(2.0, 30.0, 0.05));
    let diff = |r: f64| {
        layered(&prescribed(2.0, 30.0, r), Scheme::Implicit).velocity_mean
            / kv_scale(&prescribed(2.0, 30.0, r))
            - theory
    };
    let (d05, d01) = (diff(0.05), diff(0.01));
    println!("R 0.05: {d05:+.4}, R 0.01: {d01:+.4}");
    assert!(d05 > 0.05, "{d05}");
    assert!(d01.abs() < 0.5 * d05.abs(), "{d01} vs {d05}");
}

#[test]
fn both_contact_laws_and_both_feed_schemes_run_on_a_prescribed_vibration() {
    // The spring-dashpot law and the explicit scheme on the same motion: same regime, same
    // throw number; the explicit step is at the explicit default.
    for (law, scheme) in [
        (ContactLaw::SpringDashpot, Scheme::Implicit),
        (ContactLaw::Paper, Scheme::Explicit),
    ] {
        for &gamma in &[0.7, 1.6] {
            let mut p = prescribed(gamma, 45.0, 0.01);
            p.feed.contact = law;
            let theory = theory_kv(&p);
            let st = layered(&p, scheme);
            let kv = st.velocity_mean / kv_scale(&p);
            println!("{law:?} {scheme:?} Γ {gamma}: K_v {kv:.4} (theory {theory:.4})");
            assert!(!st.diverged);
            assert!((st.throw_coefficient - gamma).abs() < 1e-6 * gamma);
            assert!(
                (kv - theory).abs() <= 2.0 * KV_TOLERANCE,
                "{law:?} {scheme:?} Γ {gamma}: {kv} vs {theory}"
            );
        }
    }
}

#[test]
fn point_mass_theory_checks() {
    // Vertical vibration conveys nothing, in either regime.
    for &gamma in &[0.5, 2.0] {
        let a = amplitude_for_throw(gamma, 90.0, OMEGA, G);
        assert!(run(&linear(a, 90.0, OMEGA, MU, G), 30, 10).velocity.abs() < 1e-9);
    }
    // Below Γ = 1 nothing flies; above, the mass flies for part of each period.
    let a = amplitude_for_throw(0.9, 30.0, OMEGA, G);
    assert_eq!(
        run(&linear(a, 30.0, OMEGA, MU, G), 30, 10).flight_fraction,
        0.0
    );
    let a = amplitude_for_throw(1.5, 30.0, OMEGA, G);
    let o = run(&linear(a, 30.0, OMEGA, MU, G), 30, 10);
    assert!(o.flight_fraction > 0.3 && o.flight_fraction < 0.8, "{o:?}");
    // Friction that always holds (μ above the horizontal/normal acceleration ratio): the mass
    // sticks and does not move on average.
    let a = amplitude_for_throw(0.3, 30.0, OMEGA, G);
    let o = run(&linear(a, 30.0, OMEGA, 2.0, G), 30, 10);
    assert!(
        o.velocity.abs() < 1e-12 && o.stick_fraction > 0.999,
        "{o:?}"
    );
    // Mirroring the direction (β → 180° − β) mirrors the velocity.
    let a = amplitude_for_throw(1.6, 30.0, OMEGA, G);
    let right = run(&linear(a, 30.0, OMEGA, MU, G), 40, 10).velocity;
    let left = run(&linear(a, 150.0, OMEGA, MU, G), 40, 10).velocity;
    assert!(
        right > 0.0 && (right + left).abs() < 1e-9 * right,
        "{right} {left}"
    );
}

fn simulate(config: &str, extra: &[&str]) -> std::process::Output {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("vib.toml");
    std::fs::write(&path, config).unwrap();
    let mut args = vec![
        "simulate",
        "--omega",
        "133.2",
        "--config",
        path.to_str().unwrap(),
        "--t-settle",
        "0.5",
        "--t-average",
        "0.5",
        "--json",
    ];
    args.extend_from_slice(extra);
    Command::new(env!("CARGO_BIN_EXE_vibromap"))
        .args(&args)
        .output()
        .unwrap()
}

#[test]
fn simulate_runs_a_prescribed_vibration_with_the_default_feed_and_reports_its_throw_number() {
    // Γ = 1.5e-3 · sin 30° · 133.2² / 9.81 = 1.3564 on the default 5 × 4 feed, and an ellipse.
    for (extra, gamma) in [
        ("", 1.5e-3 * 0.5 * OMEGA * OMEGA / G),
        (
            "amplitude_normal = 0.5e-3\nphase_deg = 0\n",
            (1.5e-3 * 0.5 + 0.5e-3 * 30f64.to_radians().cos()) * OMEGA * OMEGA / G,
        ),
    ] {
        let out = simulate(
            &format!("[motor]\ndrive = \"prescribed\"\n[vibration]\namplitude = 1.5e-3\nangle_deg = 30\n{extra}"),
            &[],
        );
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["drive"], "prescribed");
        let throw = v["throw_coefficient"].as_f64().unwrap();
        assert!((throw - gamma).abs() < 1e-6 * gamma, "{throw} vs {gamma}");
        assert_eq!(v["foundation_force_peak"].as_f64().unwrap(), 0.0);
        assert_eq!(v["elim1_amp"].as_f64().unwrap(), 0.0);
        let vel = v["velocity_mean"].as_f64().unwrap();
        assert!(vel > 0.02 && vel < 0.3, "{vel}");
    }
}

#[test]
fn bad_prescribed_vibrations_are_refused_with_the_key_named() {
    for (config, extra, needle) in [
        (
            "[motor]\ndrive = \"prescribed\"\n",
            vec![],
            "`vibration.amplitude`: the prescribed drive",
        ),
        (
            "[motor]\ndrive = \"prescribed\"\n[vibration]\namplitude = -1e-3\n",
            vec![],
            "`vibration.amplitude`: must be >= 0",
        ),
        (
            "[motor]\ndrive = \"prescribed\"\n[vibration]\namplitude = 1e-3\nangle_deg = -10\n",
            vec![],
            "`vibration.angle_deg`: must lie in [0, 180]",
        ),
        (
            "[motor]\ndrive = \"prescribed\"\n[vibration]\namplitude = 2.0\n",
            vec![],
            "`vibration.amplitude`: amplitude + amplitude_normal must stay below 0.5 m",
        ),
        (
            "[vibration]\namplitud = 1e-3\n",
            vec![],
            "unknown field `amplitud`",
        ),
        (
            "[motor]\ndrive = \"prescribed\"\n[vibration]\namplitude = 1e-3\n",
            vec!["--scheme", "rk4"],
            "`scheme`: rk4 is not available with the prescribed drive",
        ),
    ] {
        let out = simulate(config, &extra);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{config}: {err}");
        assert!(err.contains(needle), "{config}: {err}");
    }
}

/// The bridge of docs/VALIDATION.md §7: the point-mass theory on the machine's own trough orbit
/// at 133.2 rad/s, 20 kg (a = 2.179 mm along 33.47°, b = 0.229 mm normal to it, turning as
/// ψ = +90°; fitted from `vibromap simulate --series`) conveys at the table's 0.167 m/s (ellipse)
/// and 0.208 m/s (its major axis only). It only printed them; now it holds them to the table's
/// three digits.
#[test]
fn bridge_point_mass_on_the_machines_orbit() {
    let (a, b, beta) = (
        2.178788142288828e-3,
        2.2902800480201717e-4,
        33.47418466869109f64,
    );
    let (sb, cb) = beta.to_radians().sin_cos();
    for (name, normal, table) in [("ellipse", b, 0.167), ("line", 0.0, 0.208)] {
        let tr = conveying_theory::Trough {
            coefficients: [a * cb, -normal * sb, a * sb, normal * cb],
            omega: OMEGA,
            friction: MU,
            gravity: G,
        };
        let o = run(&tr, 80, 20);
        assert!(
            (o.velocity - table).abs() < 0.0006,
            "{name}: point-mass v = {:.4} m/s, VALIDATION §7 says {table} ({o:?})",
            o.velocity
        );
    }
}

/// `vibromap conveying-chart` on a tiny chart file: one row per (Γ, β, μ, model) with the point
/// mass and the layered 1 × 1 feed side by side and within the stated tolerance of each other,
/// the plot and the manifest written; a second run into the same directory needs --force; a bad
/// chart file is refused with the key named.
#[test]
fn the_conveying_chart_command_writes_both_models_side_by_side() {
    let dir = tempfile::tempdir().unwrap();
    let chart = dir.path().join("chart.toml");
    std::fs::write(
        &chart,
        "name = \"tiny\"\nomega = 133.2\ngamma = { from = 0.6, to = 2.0, steps = 3 }\n\
         beta_deg = [30.0]\nfriction = [0.4]\nfeeds = [[1, 1]]\nt_settle = 1.0\nt_average = 1.0\n\
         restitution = 0.01\n",
    )
    .unwrap();
    let out = dir.path().join("out");
    let run = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_vibromap"))
            .arg("conveying-chart")
            .arg(&chart)
            .arg("--out")
            .arg(&out)
            .args(extra)
            .output()
            .unwrap()
    };
    let o = run(&[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut rdr = csv::Reader::from_path(out.join("conveying_chart.csv")).unwrap();
    let rows: Vec<csv::StringRecord> = rdr.records().map(|r| r.unwrap()).collect();
    assert_eq!(rows.len(), 6, "3 Γ × (point mass + 1 × 1)");
    let kv = |model: &str, gamma: &str| -> f64 {
        rows.iter()
            .find(|r| &r[3] == model && &r[0] == gamma)
            .unwrap_or_else(|| panic!("no row {model} at Γ = {gamma}"))[7]
            .parse()
            .unwrap()
    };
    for gamma in ["0.6", "1.3", "2.0"] {
        let (theory, layered) = (kv("point-mass", gamma), kv("layered 1x1", gamma));
        assert!(
            (theory - layered).abs() <= KV_TOLERANCE && theory > 0.1,
            "Γ = {gamma}: K_v theory {theory} vs layered {layered}"
        );
    }
    assert!(
        kv("point-mass", "2.0") > kv("point-mass", "0.6"),
        "K_v rises with Γ"
    );
    for f in [
        "plots/conveying_chart_mu0.4.svg",
        "plots/conveying_chart_mu0.4.png",
        "manifest.json",
    ] {
        assert!(out.join(f).is_file(), "{f} written");
    }
    let again = run(&[]);
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));
    assert!(run(&["--force"]).status.success());
    std::fs::write(
        &chart,
        "name = \"bad\"\nomega = 133.2\ngamma = { from = 0.6, to = 2.0, steps = 3 }\n\
         beta_deg = [95.0]\nfriction = [0.4]\nfeeds = [[1, 1]]\nt_settle = 1.0\nt_average = 1.0\n",
    )
    .unwrap();
    let bad = run(&["--force"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("`beta_deg`"));
}

/// The shipped chart file parses and validates (it is a chart file, kept apart from the study
/// files in studies/charts/).
#[test]
fn the_shipped_conveying_chart_file_is_valid() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("studies/charts/conveying-chart.toml");
    let chart: vibromap::cli::chart::Chart =
        toml::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    chart.validate().unwrap();
    assert_eq!(chart.gammas().len(), 32);
    assert_eq!(chart.gammas()[0], 0.2);
    assert_eq!(*chart.gammas().last().unwrap(), 3.3);
}

/// Issue 20 item 11: a point count that overflows (2⁶² Γ steps × 4 angles wrapped to 0 and
/// passed the limit, then panicked with exit 101) is refused up front with exit 2.
#[test]
fn a_chart_whose_point_count_overflows_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let chart = dir.path().join("chart.toml");
    std::fs::write(
        &chart,
        "name = \"huge\"\nomega = 133.2\ngamma = { from = 0.6, to = 2.0, steps = 4611686018427387904 }\n\
         beta_deg = [20.0, 30.0, 40.0, 50.0]\nfriction = [0.4]\nfeeds = [[1, 1]]\nt_settle = 1.0\nt_average = 1.0\n",
    )
    .unwrap();
    let o = chart_into(&chart, &dir.path().join("out"));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("more points than can be counted") && stderr.contains("limit is 100000"),
        "{stderr}"
    );
    assert!(!dir.path().join("out").exists());
}

/// Issue 20 item 9: a β or μ (or a feed) given twice in a chart file ran its series twice; it
/// is refused, naming the key.
#[test]
fn a_chart_with_a_value_given_twice_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let chart = dir.path().join("chart.toml");
    for (line, must) in [
        (
            "beta_deg = [30.0, 30.0]\nfriction = [0.4]\nfeeds = [[1, 1]]",
            "`beta_deg`: 30 is given twice",
        ),
        (
            "beta_deg = [30.0]\nfriction = [0.4, 0.2, 0.4]\nfeeds = [[1, 1]]",
            "`friction`: 0.4 is given twice",
        ),
        (
            "beta_deg = [30.0]\nfriction = [0.4]\nfeeds = [[1, 1], [1, 1]]",
            "`feeds`: [1, 1] is given twice",
        ),
    ] {
        std::fs::write(
            &chart,
            format!("name = \"twice\"\nomega = 133.2\ngamma = {{ from = 0.6, to = 2.0, steps = 3 }}\n{line}\nt_settle = 1.0\nt_average = 1.0\n"),
        )
        .unwrap();
        let o = chart_into(&chart, &dir.path().join("out"));
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{stderr}");
        assert!(stderr.contains(must), "{stderr}");
    }
}

/// `vibromap conveying-chart CHART --out OUT`.
fn chart_into(chart: &std::path::Path, out: &std::path::Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_vibromap"))
        .arg("conveying-chart")
        .arg(chart)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}
