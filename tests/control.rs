//! The control pieces: PCHIP against hand-computed values, the regression line, the lookup on
//! synthetic velocity maps with known roots, the law file and the controller's filter, dead zone
//! and rate limit; `vibromap lookup` failing with exit status 2 on unreachable targets.

use std::process::Command;
use vibromap::control::controller::{
    dead_zone, rate_limit, ControllerConfig, FeedForwardController, FirstOrderFilter, MassSource,
};
use vibromap::control::law::{
    ControlLaw, ControlLawFile, Direction, FitMethod, LawCurve, LAW_FORMAT,
};
use vibromap::control::lookup::{build_law, find_root, BandRule, MapPoint, Refine, VelocityOracle};
use vibromap::control::pchip::Pchip;
use vibromap::control::regression::LinearFit;

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

// Hand computation, equal steps h = 1, secants δ = (1, 0, 1): the interior knots touch a flat
// piece, so d1 = d2 = 0; the ends use d = ((2h0 + h1)δ0 − h0 δ1)/(h0 + h1) = 3/2.
// At x = 0.5: h10·d0 + h01·y1 = 0.125·1.5 + 0.5·1 = 0.6875; at 2.5: 0.5·1 + 0.5·2 − 0.125·1.5 = 1.3125.
#[test]
fn pchip_matches_hand_values_on_monotone_data_with_a_flat_piece() {
    let p = Pchip::new(&[0.0, 1.0, 2.0, 3.0], &[0.0, 1.0, 1.0, 2.0]).unwrap();
    assert_eq!(p.derivatives(), &[1.5, 0.0, 0.0, 1.5]);
    assert!(close(p.eval(0.5), 0.6875, 1e-15), "{}", p.eval(0.5));
    assert!(
        close(p.eval(1.5), 1.0, 1e-15),
        "flat piece stays flat: {}",
        p.eval(1.5)
    );
    assert!(close(p.eval(2.5), 1.3125, 1e-15), "{}", p.eval(2.5));
    // Monotone data give a monotone curve.
    let mut prev = f64::NEG_INFINITY;
    for i in 0..=300 {
        let v = p.eval(i as f64 * 0.01);
        assert!(v >= prev - 1e-15, "not monotone at {}", i as f64 * 0.01);
        prev = v;
    }
}

// δ = (2, −1, 2): both interior knots are extrema, d1 = d2 = 0; ends (3·2 + 1)/2 = 3.5 each.
// x = 0.5: 0.125·3.5 + 0.5·2 = 1.4375; x = 1.5: (2 + 1)/2 = 1.5; x = 2.5: 0.5 + 1.5 − 0.4375 = 1.5625.
#[test]
fn pchip_matches_hand_values_on_non_monotone_data_without_overshoot() {
    let x = [0.0, 1.0, 2.0, 3.0];
    let y = [0.0, 2.0, 1.0, 3.0];
    let p = Pchip::new(&x, &y).unwrap();
    assert_eq!(p.derivatives(), &[3.5, 0.0, 0.0, 3.5]);
    assert!(close(p.eval(0.5), 1.4375, 1e-15));
    assert!(close(p.eval(1.5), 1.5, 1e-15));
    assert!(close(p.eval(2.5), 1.5625, 1e-15));
    for k in 0..3 {
        let (lo, hi) = (y[k].min(y[k + 1]), y[k].max(y[k + 1]));
        for i in 0..=100 {
            let v = p.eval(x[k] + i as f64 * 0.01);
            assert!(
                v >= lo - 1e-12 && v <= hi + 1e-12,
                "overshoot {v} outside [{lo}, {hi}] in interval {k}"
            );
        }
    }
}

// Unequal steps h = (1, 2), δ = (1, 1.5): w1 = 2h1 + h0 = 5, w2 = h1 + 2h0 = 4,
// d1 = 9 / (5/1 + 4/1.5) = 27/23; d0 = ((2 + 2)·1 − 1.5)/3 = 5/6; d2 = ((4 + 1)·1.5 − 2)/3 = 11/6.
// At x = 2 (s = 1/2 of [1, 3]): 2.5 + (27/23 − 11/6)/4 = 2.5 − 91/552.
#[test]
fn pchip_uses_the_weighted_harmonic_mean_on_unequal_steps() {
    let p = Pchip::new(&[0.0, 1.0, 3.0], &[0.0, 1.0, 4.0]).unwrap();
    let d = p.derivatives();
    assert!(
        close(d[0], 5.0 / 6.0, 1e-15)
            && close(d[1], 27.0 / 23.0, 1e-15)
            && close(d[2], 11.0 / 6.0, 1e-15),
        "{d:?}"
    );
    assert!(
        close(p.eval(2.0), 2.5 - 91.0 / 552.0, 1e-14),
        "{}",
        p.eval(2.0)
    );
}

// δ = (1, −10): the three-point end value (3·1 + 10)/2 = 6.5 exceeds 3δ0 where the data turn,
// so it is limited to 3; at the other end ((2+1)(−10) − 1)/2 = −15.5 keeps its sign and is not limited
// (|−15.5| ≤ 30).
#[test]
fn pchip_limits_the_end_slope_where_the_data_turn() {
    let p = Pchip::new(&[0.0, 1.0, 2.0], &[0.0, 1.0, -9.0]).unwrap();
    assert_eq!(p.derivatives()[0], 3.0);
    assert_eq!(p.derivatives()[1], 0.0);
    assert_eq!(p.derivatives()[2], -15.5);
}

// x = (1, 2, 3), y = (1, 2, 2): slope Sxy/Sxx = 1/2, intercept 5/3 − 1 = 2/3; residuals
// (−1/6, 1/3, −1/6), SSE = 1/6, SST = 2/3, R² = 3/4.
#[test]
fn regression_matches_the_hand_fit() {
    let f = LinearFit::fit(&[1.0, 2.0, 3.0], &[1.0, 2.0, 2.0]).unwrap();
    assert!(
        close(f.slope, 0.5, 1e-15) && close(f.intercept, 2.0 / 3.0, 1e-15),
        "{f:?}"
    );
    assert!(close(f.r_squared, 0.75, 1e-14), "{}", f.r_squared);
    assert!(close(f.rms_residual, (1.0f64 / 18.0).sqrt(), 1e-15));
    assert!(LinearFit::fit(&[2.0, 2.0], &[1.0, 3.0]).is_err());
}

/// v(ω) = 0.5 sin((135 − ω)/4) + noise-free, stderr `se`: target 0.1 has its root at 135 − 4 asin(0.2).
struct Sine {
    se: f64,
}

impl VelocityOracle for Sine {
    fn velocity(&self, _m: f64, w: f64) -> (f64, f64) {
        (0.5 * ((135.0 - w) / 4.0).sin(), self.se)
    }
}

/// Interpolate on the map only, no refining simulations.
const MAP_ONLY: Refine = Refine {
    max_iterations: 0,
    omega_tol: 1e-3,
};

fn band() -> BandRule {
    BandRule {
        resonance: 142.11,
        natural_frequencies: vec![30.43, 38.73, 142.11],
        guard: 2.0,
    }
}

fn sine_map(from: f64, to: f64, step: f64) -> Vec<MapPoint> {
    let n = ((to - from) / step).round() as usize;
    (0..=n)
        .map(|i| {
            let w = from + step * i as f64;
            MapPoint {
                omega: w,
                velocity: Sine { se: 0.0 }.velocity(0.0, w).0,
                stderr: 1e-3,
            }
        })
        .collect()
}

#[test]
fn lookup_finds_the_known_root_and_refinement_sharpens_it() {
    let exact = 135.0 - 4.0 * 0.2f64.asin();
    let map = sine_map(128.0, 141.0, 0.5);
    let coarse = find_root(
        20.0,
        &map,
        0.1,
        &band(),
        Refine {
            max_iterations: 0,
            omega_tol: 1e-6,
        },
        None,
    );
    assert_eq!(coarse.status, "ok");
    assert!(coarse.omega.is_finite() && coarse.bracket_lo <= exact && exact <= coarse.bracket_hi);
    let coarse_err = (coarse.omega - exact).abs();
    assert!(
        coarse_err > 1e-4,
        "the map alone should be visibly off: {coarse_err}"
    );
    let oracle = Sine { se: 1e-9 };
    let fine = find_root(
        20.0,
        &map,
        0.1,
        &band(),
        Refine {
            max_iterations: 20,
            omega_tol: 1e-7,
        },
        Some(&oracle),
    );
    assert!(
        (fine.omega - exact).abs() < 1e-6,
        "{} vs {exact}",
        fine.omega
    );
    assert!(fine.refinements >= 1);
    // Uncertainty = stderr / |slope|; here slope = −0.125 cos(asin 0.2).
    let slope = -0.125 * (0.2f64.asin()).cos();
    assert!(
        (fine.omega_uncertainty - 1e-9 / slope.abs()).abs() < 1e-10,
        "{}",
        fine.omega_uncertainty
    );
}

#[test]
fn lookup_flags_several_roots_and_no_root() {
    // A hump 0.2 − 0.01(ω − 133)² crosses 0.1 twice in the band.
    let map: Vec<MapPoint> = (0..=26)
        .map(|i| {
            let w = 128.0 + 0.5 * i as f64;
            MapPoint {
                omega: w,
                velocity: 0.2 - 0.01 * (w - 133.0).powi(2),
                stderr: 1e-3,
            }
        })
        .collect();
    let r = find_root(10.0, &map, 0.1, &band(), MAP_ONLY, None);
    assert_eq!(r.status, "not-unique");
    assert_eq!(r.map_roots.split(';').count(), 2, "{}", r.map_roots);
    // The one nearer the reversal to the other band (v = 0 at 133 + √20 ≈ 137.47) is taken.
    assert!(
        (r.omega - (133.0 + 10f64.sqrt())).abs() < 0.05,
        "{}",
        r.omega
    );
    let r = find_root(10.0, &map, 0.5, &band(), MAP_ONLY, None);
    assert_eq!(r.status, "no-root");
    assert!((r.best_velocity_in_band - 0.2).abs() < 1e-12);
}

#[test]
fn lookup_takes_the_root_in_the_widest_band_next_to_the_reversal() {
    // The shape of this model's map at 10 kg: right-moving up to 137.5, left-moving 137.75–139,
    // then an irregular blip to the right at 139.25 before the resonance.
    let v = [
        (137.0, 0.211),
        (137.25, 0.143),
        (137.5, 0.043),
        (137.75, -0.094),
        (138.0, -0.258),
        (138.5, -0.392),
        (139.0, -0.240),
        (139.25, 0.202),
        (139.5, -0.3),
    ];
    let map: Vec<MapPoint> = v
        .iter()
        .map(|&(w, v)| MapPoint {
            omega: w,
            velocity: v,
            stderr: 1e-3,
        })
        .collect();
    let r = find_root(10.0, &map, -0.1, &band(), MAP_ONLY, None);
    assert_eq!(r.status, "not-unique", "{r:?}");
    assert!(r.omega > 137.75 && r.omega < 138.0, "{}", r.omega);
    assert_eq!((r.band_lo, r.band_hi), (137.75, 139.0));
    let r = find_root(10.0, &map, 0.1, &band(), MAP_ONLY, None);
    assert_eq!(
        r.status, "ok",
        "the blip at 139.25 is not the right-moving band: {r:?}"
    );
    assert!(r.omega > 137.25 && r.omega < 137.5, "{}", r.omega);
}

#[test]
fn lookup_ignores_a_crossing_inside_the_guard_band() {
    // Falls through −0.1 only at 140.8 rad/s, inside the guard below the 142.11 resonance.
    let map: Vec<MapPoint> = (0..=26)
        .map(|i| 128.0 + 0.5 * i as f64)
        .map(|w| MapPoint {
            omega: w,
            velocity: -0.1 * (w - 130.0) / 10.8,
            stderr: 1e-3,
        })
        .collect();
    let r = find_root(10.0, &map, -0.1, &band(), MAP_ONLY, None);
    assert_eq!(r.status, "no-root", "{r:?}");
    let mut wide = band();
    wide.guard = 0.5;
    assert_eq!(
        find_root(10.0, &map, -0.1, &wide, MAP_ONLY, None).status,
        "ok"
    );
}

#[test]
fn unreachable_targets_fail_the_law_with_a_message_naming_them() {
    let map = sine_map(128.0, 141.0, 0.5);
    let rows: Vec<_> = [10.0, 20.0]
        .iter()
        .map(|&m| find_root(m, &map, 0.9, &band(), MAP_ONLY, None))
        .collect();
    let e = build_law(&rows, &[0.9], "test", 0.086, "paper", 1e-6).unwrap_err();
    assert!(
        e.0.contains("target 0.9 m/s is unreachable") && e.0.contains("0 of 2"),
        "{}",
        e.0
    );
}

fn synthetic_law() -> ControlLaw {
    let curve = |v: f64, w: [f64; 3]| LawCurve {
        direction: Direction::of_velocity(v),
        velocity: v,
        feed_mass: vec![10.0, 30.0, 50.0],
        omega: w.to_vec(),
        omega_uncertainty: vec![0.01; 3],
        linear: LinearFit::fit(&[10.0, 30.0, 50.0], &w).unwrap(),
    };
    ControlLaw::new(ControlLawFile {
        format: LAW_FORMAT,
        source: "synthetic".into(),
        eccentricity: 0.086,
        contact: "spring-dashpot".into(),
        dt: 1e-5,
        outside_table: "held".into(),
        curves: vec![
            curve(0.1, [133.2, 132.6, 131.7]),
            curve(0.2, [132.2, 131.6, 130.7]),
            curve(-0.1, [138.0, 138.1, 138.3]),
        ],
    })
    .unwrap()
}

#[test]
fn the_law_interpolates_between_speeds_clamps_masses_and_refuses_other_speeds() {
    let law = synthetic_law();
    assert_eq!(
        law.omega(Direction::Right, 0.1, 30.0, FitMethod::Pchip)
            .unwrap(),
        132.6
    );
    assert!(close(
        law.omega(Direction::Right, 0.15, 30.0, FitMethod::Pchip)
            .unwrap(),
        132.1,
        1e-12
    ));
    assert_eq!(
        law.omega(Direction::Right, 0.1, 80.0, FitMethod::Pchip)
            .unwrap(),
        131.7,
        "held at the last table mass"
    );
    let lin = law
        .omega(Direction::Left, 0.1, 10.0, FitMethod::Linear)
        .unwrap();
    assert!(close(lin, law.file.curves[2].linear.eval(10.0), 1e-12));
    let e = law
        .omega(Direction::Left, 0.3, 10.0, FitMethod::Pchip)
        .unwrap_err();
    assert!(e.contains("outside"), "{e}");
    // The file round-trips.
    let again = ControlLaw::from_toml_str(&law.to_toml_string()).unwrap();
    assert_eq!(again.file, law.file);
    let e = ControlLaw::from_toml_str(
        &law.to_toml_string()
            .replace("format = 1", "format = 1\nextra = 2"),
    )
    .unwrap_err();
    assert!(e.contains("extra"), "{e}");
}

#[test]
fn filter_dead_zone_and_rate_limit_do_what_they_say() {
    let mut f = FirstOrderFilter::new(0.1, 0.0);
    for _ in 0..100 {
        f.update(1.0, 1e-3);
    }
    assert!(
        close(f.value, 1.0 - (-1.0f64).exp(), 1e-12),
        "after one τ: {}",
        f.value
    );
    assert_eq!(
        FirstOrderFilter::new(0.0, 5.0).update(2.0, 1e-3),
        2.0,
        "τ = 0 passes the input"
    );
    assert_eq!(dead_zone(10.0, 10.4, 0.5), 10.0);
    assert_eq!(dead_zone(10.0, 10.6, 0.5), 10.6);
    assert_eq!(dead_zone(10.0, 9.4, 0.5), 9.4);
    assert_eq!(rate_limit(133.0, 140.0, 0.01), 133.01);
    assert_eq!(rate_limit(133.0, 132.995, 0.01), 132.995);
}

fn config(noise: f64, dead: f64) -> ControllerConfig {
    ControllerConfig {
        law: "unused".into(),
        method: FitMethod::Pchip,
        velocity: 0.1,
        direction: Direction::Right,
        setpoint_changes: vec![],
        mass_filter_tau: 0.1,
        dead_zone: dead,
        rate_limit: 10.0,
        period: 1e-3,
        mass_source: MassSource::Measured,
        measurement_noise: noise,
        force_filter_tau: 0.5,
    }
}

#[test]
fn the_controller_follows_a_mass_step_at_the_rate_limit() {
    let law = synthetic_law();
    let mut c = FeedForwardController::new(config(0.0, 0.5), law.clone(), 10.0, 9.81).unwrap();
    assert_eq!(c.out.omega_cmd, 133.2, "starts on the law");
    let mut prev = c.out.omega_cmd;
    let mut t = 0.0;
    let mut max_step: f64 = 0.0;
    for _ in 0..2000 {
        let w = c.sample(t, 50.0);
        max_step = max_step.max((w - prev).abs());
        prev = w;
        t += 1e-3;
    }
    assert!(
        max_step <= 10.0 * 1e-3 + 1e-12,
        "rate limit broken: {max_step}"
    );
    // The dead zone leaves the law's input up to its width short of the filtered mass.
    assert!(
        c.out.mass_used <= 50.0 && c.out.mass_used >= 49.5,
        "{}",
        c.out.mass_used
    );
    assert_eq!(
        prev,
        law.omega(Direction::Right, 0.1, c.out.mass_used, FitMethod::Pchip)
            .unwrap(),
        "ends on the law"
    );
    assert!(close(prev, 131.7, 0.03), "{prev}");
    assert!(close(c.out.mass_filtered, 50.0, 1e-6));
}

#[test]
fn the_dead_zone_stops_noise_from_moving_the_command() {
    let law = synthetic_law();
    let run = |dead: f64| {
        let mut c = FeedForwardController::new(config(0.3, dead), law.clone(), 30.0, 9.81).unwrap();
        let mut moves = 0;
        let mut prev = c.out.omega_cmd;
        for i in 0..3000 {
            let w = c.sample(i as f64 * 1e-3, 30.0);
            if w != prev {
                moves += 1;
            }
            prev = w;
        }
        moves
    };
    assert_eq!(run(0.5), 0, "noise inside the dead zone must not move ω_ss");
    assert!(run(0.0) > 100, "without a dead zone the noise moves ω_ss");
}

#[test]
fn a_setpoint_the_law_lacks_is_refused_when_the_controller_is_built() {
    let mut cfg = config(0.0, 0.5);
    cfg.velocity = 0.5;
    let e = FeedForwardController::new(cfg, synthetic_law(), 10.0, 9.81).unwrap_err();
    assert!(e.contains("controller.velocity"), "{e}");
}

#[test]
fn lookup_exits_with_status_2_when_the_targets_are_unreachable() {
    use vibromap::engine::Stats;
    use vibromap::output::results::{csv_bytes, ResultRow};
    use vibromap::study::{Instance, Study};
    let dir = tempfile::tempdir().unwrap();
    let study = Study::from_toml_str("replicas = 1\ncontact = \"spring-dashpot\"\n[axes]\nomega = { from = 130.0, to = 140.0, steps = 11 }\nfeed_mass = [10.0, 20.0]\n", "synthetic").unwrap();
    let rows: Vec<ResultRow> = study
        .instances()
        .iter()
        .map(|i: &Instance| {
            let mut s = Stats::diverged();
            s.diverged = false;
            s.settled = true;
            s.velocity_mean = 0.05 * ((135.0 - i.omega_ss) / 3.0).tanh();
            s.velocity_stderr = 1e-3;
            ResultRow::new(i, &s)
        })
        .collect();
    std::fs::write(dir.path().join("results.csv"), csv_bytes(&rows).unwrap()).unwrap();
    std::fs::write(
        dir.path().join("manifest.json"),
        serde_json::json!({ "study": study }).to_string(),
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_vibromap"))
        .args([
            "lookup",
            "--targets",
            "0.2,-0.02",
            "--refine",
            "0",
            "--quiet",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("target 0.2 m/s is unreachable") && err.contains("0.0466"),
        "{err}"
    );
    // The same map reaches ±0.02 m/s: the lookup succeeds and writes the law.
    let out = Command::new(env!("CARGO_BIN_EXE_vibromap"))
        .args([
            "lookup",
            "--targets",
            "0.02,-0.02",
            "--refine",
            "0",
            "--quiet",
            "--out",
        ])
        .arg(dir.path().join("law"))
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let law = ControlLaw::from_file(&dir.path().join("law/control-law.toml")).unwrap();
    let w = law
        .omega(Direction::Right, 0.02, 15.0, FitMethod::Pchip)
        .unwrap();
    let exact = 135.0 - 3.0 * 0.4f64.atanh();
    assert!((w - exact).abs() < 0.05, "{w} vs {exact}");
    assert!(dir.path().join("law/table.csv").is_file());
    assert!(dir.path().join("law/plots/law_right_0.02.png").is_file());
    // Two speeds to the right: the ω(mass, velocity) surface of that direction is written too.
    let out = Command::new(env!("CARGO_BIN_EXE_vibromap"))
        .args([
            "lookup",
            "--targets",
            "0.01,0.02,-0.02",
            "--refine",
            "0",
            "--quiet",
            "--out",
        ])
        .arg(dir.path().join("surface"))
        .arg(dir.path().join("results.csv"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let surface = std::fs::read_to_string(dir.path().join("surface/surface_right.csv")).unwrap();
    assert_eq!(surface.lines().count(), 1 + 2 * 2, "{surface}");
    assert!(dir.path().join("surface/plots/surface_right.png").is_file());
    assert!(
        !dir.path().join("surface/surface_left.csv").exists(),
        "one speed to the left makes no surface"
    );
    let law = ControlLaw::from_file(&dir.path().join("surface/control-law.toml")).unwrap();
    let mid = law
        .omega(Direction::Right, 0.015, 15.0, FitMethod::Pchip)
        .unwrap();
    let (lo, hi) = (
        law.omega(Direction::Right, 0.02, 15.0, FitMethod::Pchip)
            .unwrap(),
        law.omega(Direction::Right, 0.01, 15.0, FitMethod::Pchip)
            .unwrap(),
    );
    assert!(mid > lo && mid < hi, "{lo} < {mid} < {hi}");
}

#[test]
fn lookup_runs_a_study_file_and_keeps_its_map_for_reuse() {
    let dir = tempfile::tempdir().unwrap();
    let study = dir.path().join("tiny.toml");
    std::fs::write(
        &study,
        "name = \"tiny\"\nreplicas = 1\ncontact = \"spring-dashpot\"\nt_settle = 0.05\nt_average = 0.05\n[params.feed]\ncolumns = 2\nlayers = 2\n[axes]\nomega = { from = 133.0, to = 138.0, steps = 3 }\nfeed_mass = [10.0, 20.0]\n",
    )
    .unwrap();
    let run = |input: &std::path::Path, out: &str| {
        Command::new(env!("CARGO_BIN_EXE_vibromap"))
            .args([
                "lookup",
                "--targets",
                "0.05,-0.05",
                "--refine",
                "0",
                "--quiet",
                "--out",
            ])
            .arg(dir.path().join(out))
            .arg(input)
            .output()
            .unwrap()
    };
    let first = run(&study, "a");
    for f in [
        "map/results.csv",
        "map/points.csv",
        "map/manifest.json",
        "map/journal.json",
        "table.csv",
    ] {
        assert!(
            dir.path().join("a").join(f).is_file(),
            "{f} missing: {}",
            String::from_utf8_lossy(&first.stderr)
        );
    }
    // The saved map is a valid input and gives the same table without running anything.
    let second = run(&dir.path().join("a/map"), "b");
    assert_eq!(
        first.status.code(),
        second.status.code(),
        "{}",
        String::from_utf8_lossy(&second.stderr)
    );
    assert_eq!(
        std::fs::read_to_string(dir.path().join("a/table.csv")).unwrap(),
        std::fs::read_to_string(dir.path().join("b/table.csv")).unwrap()
    );
    // Run again on the study file: the finished map is reused, not recomputed.
    let map_before = std::fs::read(dir.path().join("a/map/results.csv")).unwrap();
    let third = run(&study, "a");
    assert_eq!(
        first.status.code(),
        third.status.code(),
        "{}",
        String::from_utf8_lossy(&third.stderr)
    );
    assert!(
        String::from_utf8_lossy(&third.stderr).contains("nothing to do"),
        "{}",
        String::from_utf8_lossy(&third.stderr)
    );
    assert_eq!(
        std::fs::read(dir.path().join("a/map/results.csv")).unwrap(),
        map_before
    );
}
