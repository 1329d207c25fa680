//! Regression (golden) table of the CPU reference: twelve operating points through a short
//! protocol with every other setting at its default (scheme, step, start, detection), compared
//! with a stored table. A silent change of a sign, a default or the scheme moves these numbers far
//! beyond the tolerance; round-off differences between machines do not.
//!
//! When the physics or a default changes on purpose, re-bless the table and say why in the commit:
//!
//!     VIBROMAP_BLESS=1 cargo test --release --test it golden::
//!
//! then review `git diff tests/golden/short_protocol.csv`.

use std::path::PathBuf;
use vibromap::study::Study;

/// Relative tolerance of every compared statistic (plus a small absolute floor).
const REL_TOL: f64 = 1e-6;
const ABS_TOL: f64 = 1e-9;

const COLUMNS: [&str; 9] = [
    "velocity_mean",
    "phidot_mean",
    "amp_x",
    "amp_y",
    "vibration_angle_deg",
    "elim1_amp",
    "elim2_amp",
    "foundation_force_peak",
    "settle_time",
];

/// (label, ω_ss, feed mass, extra study keys)
fn points() -> Vec<(String, f64, f64, String)> {
    let mut v = Vec::new();
    for contact in ["paper", "spring-dashpot"] {
        for omega in [133.2, 138.0] {
            for mass in [10.0, 20.0] {
                v.push((
                    contact.to_string(),
                    omega,
                    mass,
                    format!("contact = \"{contact}\"\n"),
                ));
            }
        }
    }
    v.push((
        "explicit".into(),
        133.2,
        20.0,
        "scheme = \"explicit\"\n".into(),
    ));
    v.push((
        "rest-start".into(),
        138.0,
        20.0,
        "start = \"rest\"\n".into(),
    ));
    v.push((
        "kinematic".into(),
        133.2,
        20.0,
        "drive = \"kinematic\"\n".into(),
    ));
    v.push((
        "h-H-l2-beta1".into(),
        136.0,
        20.0,
        "[params.body]\ntrough_height = 0.1\nhitch_height = -0.05\nsupport_right = 0.4\n[params.eliminators]\nbeta1_deg = 40.0\n".into(),
    ));
    // Steady-state detection pinned: short windows under a 2 s cap, so that these rows settle
    // when their detector says so, at different times (the rows above all run to the 0.5 s
    // cap, which left the detector unchecked).
    for (omega, mass) in [(133.2, 20.0), (138.0, 10.0), (136.0, 30.0)] {
        v.push((
            "detect".into(),
            omega,
            mass,
            format!("settle_window = {DETECT_WINDOW}\n"),
        ));
    }
    v
}

/// The detection window of the `detect` rows (s) and their cap on settling.
const DETECT_WINDOW: f64 = 0.05;
const DETECT_CAP: f64 = 2.0;

fn run(omega: f64, mass: f64, extra: &str) -> Vec<f64> {
    // Top-level keys must come before any table.
    let (top, tables) = match extra.find('[') {
        Some(i) => extra.split_at(i),
        None => (extra, ""),
    };
    let cap = if top.contains("settle_window") {
        DETECT_CAP
    } else {
        0.5
    };
    let text = format!(
        "t_settle = {cap}\nt_average = 0.5\n{top}\n[axes]\nomega = [{omega}]\nfeed_mass = [{mass}]\n{tables}"
    );
    let study = Study::from_toml_str(&text, "golden").unwrap_or_else(|e| panic!("{e}\n{text}"));
    let inst = study.instances()[0];
    let s = study.run_on_cpu(&inst);
    assert!(!s.diverged, "{text}");
    vec![
        s.velocity_mean,
        s.phidot_mean,
        s.amp_x,
        s.amp_y,
        s.vibration_angle_deg,
        s.elim1_amp,
        s.elim2_amp,
        s.foundation_force_peak,
        s.settle_time,
    ]
}

fn table_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden/short_protocol.csv")
}

#[test]
fn the_cpu_reference_reproduces_its_golden_table() {
    let pts = points();
    let got: Vec<Vec<f64>> = std::thread::scope(|s| {
        let handles: Vec<_> = pts
            .iter()
            .map(|(_, w, m, extra)| s.spawn(move || run(*w, *m, extra)))
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    // The detect rows settle before their cap, and not all at one time: otherwise they pin
    // nothing.
    let settle: Vec<f64> = pts
        .iter()
        .zip(&got)
        .filter(|((l, ..), _)| l == "detect")
        .map(|(_, row)| row[8])
        .collect();
    assert!(settle.iter().all(|t| *t < DETECT_CAP), "{settle:?}");
    assert!(
        settle.windows(2).any(|w| w[0] != w[1]),
        "the detect rows all settle at {settle:?}"
    );
    let path = table_path();
    if std::env::var("VIBROMAP_BLESS").as_deref() == Ok("1") {
        let mut w = csv::Writer::from_path(&path).unwrap();
        let mut header = vec!["label", "omega_ss", "feed_mass"];
        header.extend(COLUMNS);
        w.write_record(&header).unwrap();
        for ((label, omega, mass, _), row) in pts.iter().zip(&got) {
            let mut rec = vec![label.clone(), omega.to_string(), mass.to_string()];
            rec.extend(row.iter().map(|x| format!("{x:e}")));
            w.write_record(&rec).unwrap();
        }
        w.flush().unwrap();
        eprintln!("blessed {}", path.display());
        return;
    }
    let mut r = csv::Reader::from_path(&path)
        .unwrap_or_else(|e| panic!("{}: {e}; bless it with VIBROMAP_BLESS=1", path.display()));
    let stored: Vec<csv::StringRecord> = r.records().map(|x| x.unwrap()).collect();
    assert_eq!(stored.len(), pts.len(), "the table has a row per point");
    let mut failures = Vec::new();
    for (i, ((label, omega, mass, _), row)) in pts.iter().zip(&got).enumerate() {
        let rec = &stored[i];
        assert_eq!(&rec[0], label);
        assert_eq!(rec[1].parse::<f64>().unwrap(), *omega);
        assert_eq!(rec[2].parse::<f64>().unwrap(), *mass);
        for (c, name) in COLUMNS.iter().enumerate() {
            let want: f64 = rec[3 + c].parse().unwrap();
            let have = row[c];
            if (have - want).abs() > ABS_TOL + REL_TOL * want.abs() {
                failures.push(format!(
                    "{label} ω = {omega}, m = {mass}: {name} = {have:e}, golden {want:e}"
                ));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} values moved (re-bless only if the change is intended):\n{}",
        failures.len(),
        failures.join("\n")
    );
}
