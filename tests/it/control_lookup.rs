//! The lookup: roots on synthetic velocity maps with known roots (refinement, several roots, the
//! band next to the reversal, the guard band, unreachable targets), and `vibromap lookup` end to
//! end (exit status 2 on unreachable targets, the law and surface files, a study file's map kept
//! for reuse).

use std::process::Command;
use vibromap::control::law::{ControlLaw, Direction, FitMethod};
use vibromap::control::lookup::{build_law, find_root, BandRule, MapPoint, Refine, VelocityOracle};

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
                certain: true,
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
                certain: true,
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
            certain: true,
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
            certain: true,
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
    let run_with = |input: &std::path::Path, out: &str, extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_vibromap"))
            .arg("lookup")
            .args(extra)
            .args([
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
    let run = |input: &std::path::Path, out: &str| run_with(input, out, &[]);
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
    // Run again on the study file: its law is replaced only under --force (issue 20 item 1),
    // and the finished map is reused, not recomputed.
    let map_before = std::fs::read(dir.path().join("a/map/results.csv")).unwrap();
    let again = run(&study, "a");
    assert_eq!(again.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&again.stderr).contains("already holds a control law"),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    let third = run_with(&study, "a", &["--force"]);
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

#[test]
fn lookup_solves_only_between_certain_points_and_names_the_roots_it_leaves() {
    // The same left band, but the ensemble is uncertain at 137.75 rad/s (runs on both
    // directions there): the −0.1 root bracketed by 137.75–138.0 is not solved on and is named;
    // the root of the 137.5–138.0 gap would interpolate across the uncertain point and is not
    // taken either.
    let v = [
        (137.0, 0.211, true),
        (137.25, 0.143, true),
        (137.5, 0.043, true),
        (137.75, -0.094, false),
        (138.0, -0.258, true),
        (138.5, -0.392, true),
        (139.0, -0.240, true),
    ];
    let map: Vec<MapPoint> = v
        .iter()
        .map(|&(w, v, certain)| MapPoint {
            omega: w,
            velocity: v,
            stderr: 1e-3,
            certain,
        })
        .collect();
    let r = find_root(10.0, &map, -0.1, &band(), MAP_ONLY, None);
    assert_eq!(r.status, "no-root", "{r:?}");
    assert_eq!(r.uncertain_roots.split(';').count(), 1, "{r:?}");
    let named: f64 = r.uncertain_roots.parse().unwrap();
    assert!(named > 137.75 && named < 138.0, "{named}");
    // Everything certain: the same map solves there, and names nothing.
    let certain: Vec<MapPoint> = map
        .iter()
        .map(|p| MapPoint {
            certain: true,
            ..*p
        })
        .collect();
    let r = find_root(10.0, &certain, -0.1, &band(), MAP_ONLY, None);
    assert_eq!(r.status, "ok", "{r:?}");
    assert!(r.uncertain_roots.is_empty());
}
