//! Design axes end to end: any numeric parameter as an axis (quoted or nested dotted keys),
//! columns of results.csv and points.csv, sampled design spaces (Sobol', Latin hypercube) that
//! shards, resumes and merges reproduce byte for byte, designs.csv and `vibromap designs`, the
//! refusals of bad axes, `lookup` on a study of several designs, and the CPU/GPU check on a
//! design-axis study (lavapipe in CI).

use crate::common;
use common::{forget_last_chunk, gpu_available, ok, refused_in_one_line, run, vibromap};
use std::path::Path;
use vibromap::study::Study;

/// Two designs of eliminator 2 × two friction coefficients, nested and quoted keys mixed.
const DESIGN: &str = r#"
name = "design"
replicas = 2
dt = 1e-5
t_settle = 0.02
t_average = 0.02
contact = "spring-dashpot"
backend = "cpu"

[axes]
omega = [133.2, 136.0, 138.0]
feed_mass = [20.0]
"eliminators.k_f2" = [300000.0, 330000.0]
feed.friction = [0.3, 0.5]
"#;

const SOBOL: &str = r#"
name = "sobol"
replicas = 1
dt = 1e-5
t_settle = 0.02
t_average = 0.02
contact = "spring-dashpot"
backend = "cpu"
sampling = "sobol"
samples = 8
seed = 42

[axes]
omega = [133.2, 138.0]
"eliminators.k_f2" = { from = 290000.0, to = 350000.0 }
"eliminators.beta1_deg" = { from = 40.0, to = 50.0 }
"body.k_x" = { from = 60000.0, to = 90000.0 }
"#;

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn write_study(dir: &Path, name: &str, text: &str) {
    std::fs::write(dir.join(name), text).unwrap();
}

#[test]
fn design_axes_set_their_parameters_and_become_columns() {
    let s = Study::from_toml_str(DESIGN, "design").unwrap();
    assert_eq!(s.design_keys(), ["eliminators.k_f2", "feed.friction"]);
    assert_eq!(s.len(), 4 * 3 * 2, "4 designs × 3 ω × 2 replicas");
    // Design outermost: the first 6 instances are design 0, the last 6 design 3.
    let p0 = s.params_for(&s.instance(0));
    assert_eq!((p0.eliminators.k_f2, p0.feed.friction), (3.0e5, 0.3));
    let p3 = s.params_for(&s.instance(23));
    assert_eq!((p3.eliminators.k_f2, p3.feed.friction), (3.3e5, 0.5));
    assert_eq!(s.instance(6).design, 1);

    let d = tempfile::tempdir().unwrap();
    write_study(d.path(), "design.toml", DESIGN);
    ok(&run(&["study", "design.toml", "--out", "out"], d.path()));
    let results = String::from_utf8(read(&d.path().join("out/results.csv"))).unwrap();
    let header: Vec<&str> = results.lines().next().unwrap().split(',').collect();
    assert_eq!(
        header[..6],
        [
            "index",
            "omega_ss",
            "feed_mass",
            "eccentricity",
            "eliminators.k_f2",
            "feed.friction"
        ]
    );
    // Each row is the instance run with its own design (the CPU reference is deterministic).
    let rows = vibromap::output::results::read_results(&d.path().join("out/results.csv")).unwrap();
    for i in [0, 13, 23] {
        let inst = s.instance(i);
        assert_eq!(rows[i].design, s.design.point(inst.design));
        assert_eq!(
            rows[i].velocity_mean,
            s.run_on_cpu(&inst).velocity_mean,
            "row {i}"
        );
    }
    assert_ne!(
        rows[0].velocity_mean, rows[18].velocity_mean,
        "another design gives another velocity at the same operating point"
    );
    let points = String::from_utf8(read(&d.path().join("out/points.csv"))).unwrap();
    assert!(points
        .lines()
        .next()
        .unwrap()
        .starts_with("omega_ss,feed_mass,eccentricity,eliminators.k_f2,feed.friction,replicas"));
    assert_eq!(points.lines().count(), 1 + 4 * 3);
    // designs.csv: one row per design point (3 ω are enough to look for bands).
    let designs = String::from_utf8(read(&d.path().join("out/designs.csv"))).unwrap();
    assert!(designs
        .lines()
        .next()
        .unwrap()
        .starts_with("design_point,eliminators.k_f2,feed.friction,eccentricity"));
    assert_eq!(designs.lines().count(), 1 + 4);
    assert_eq!(
        read(&d.path().join("out/designs_by_mass.csv"))
            .split(|b| *b == b'\n')
            .filter(|l| !l.is_empty())
            .count(),
        1 + 4
    );
}

#[test]
fn designs_recomputes_the_table_the_study_wrote_and_another_threshold_moves_the_bands() {
    let d = tempfile::tempdir().unwrap();
    write_study(d.path(), "design.toml", DESIGN);
    ok(&run(&["study", "design.toml", "--out", "out"], d.path()));
    ok(&run(&["designs", "out"], d.path()));
    assert_eq!(
        read(&d.path().join("out/designs/designs.csv")),
        read(&d.path().join("out/designs.csv")),
        "the same threshold gives the study's own table"
    );
    // A threshold above every |v| leaves no band anywhere.
    let o = run(
        &["designs", "out", "--threshold", "100", "--out", "high"],
        d.path(),
    );
    ok(&o);
    let high = String::from_utf8(read(&d.path().join("high/designs_by_mass.csv"))).unwrap();
    let header: Vec<&str> = high.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    for line in high.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f[col("right_band_width")], "0.0", "{line}");
        assert_eq!(f[col("left_band_width")], "0.0", "{line}");
        assert_eq!(f[col("reversal_omega")], "", "{line}");
    }
    // A negative threshold is refused by its own check, not by the parser as an unknown
    // "-0" argument (issue 20 item 13).
    refused_in_one_line(
        &run(&["designs", "out", "--threshold", "-0.1"], d.path()),
        &["--threshold", "-0.1"],
    );
    // A tampered results.csv is refused before anything is computed.
    let csv = d.path().join("out/results.csv");
    let mut bytes = read(&csv);
    let at = bytes.len() - 5;
    bytes[at] = if bytes[at] == b'1' { b'2' } else { b'1' };
    std::fs::write(&csv, bytes).unwrap();
    refused_in_one_line(
        &run(&["designs", "out"], d.path()),
        &[
            "results.csv",
            "does not match",
            "no design table is computed",
        ],
    );
}

#[test]
fn a_sobol_design_is_fixed_by_its_seed_and_shards_merge_to_the_single_run() {
    let s = Study::from_toml_str(SOBOL, "sobol").unwrap();
    assert_eq!(s.design.points.len(), 8);
    assert!(s
        .design
        .points
        .iter()
        .all(|p| (2.9e5..3.5e5).contains(&p[0])
            && (40.0..50.0).contains(&p[1])
            && (6.0e4..9.0e4).contains(&p[2])));
    let again = Study::from_toml_str(SOBOL, "sobol").unwrap();
    assert_eq!(again.design.points, s.design.points);
    let other = Study::from_toml_str(&SOBOL.replace("seed = 42", "seed = 43"), "sobol").unwrap();
    assert_ne!(other.design.points, s.design.points);
    // Issue 20 item 7: a seed past 32 bits would fold onto a smaller one's samples (4294967338
    // onto 42's): refused, naming the range; the Latin hypercube takes all 64 bits.
    let e = Study::from_toml_str(&SOBOL.replace("seed = 42", "seed = 4294967338"), "sobol")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("`seed`") && e.contains("0..=4294967295") && e.contains("4294967338"),
        "{e}"
    );
    let wide = SOBOL
        .replace("\"sobol\"", "\"latin-hypercube\"")
        .replace("seed = 42", "seed = 4294967338");
    let narrow = SOBOL.replace("\"sobol\"", "\"latin-hypercube\"");
    assert_ne!(
        Study::from_toml_str(&wide, "lhs").unwrap().design.points,
        Study::from_toml_str(&narrow, "lhs").unwrap().design.points
    );
    let lhs =
        Study::from_toml_str(&SOBOL.replace("\"sobol\"", "\"latin-hypercube\""), "lhs").unwrap();
    assert_eq!(lhs.design.points.len(), 8);
    assert_ne!(lhs.design.points, s.design.points);

    let d = tempfile::tempdir().unwrap();
    let d = d.path();
    write_study(d, "sobol.toml", SOBOL);
    ok(&run(&["study", "sobol.toml", "--out", "single"], d));
    for k in 1..=2 {
        let (shard, out) = (format!("{k}/2"), format!("s{k}"));
        ok(&run(
            &[
                "study",
                "sobol.toml",
                "--out",
                &out,
                "--shard",
                &shard,
                "--chunk-size",
                "3",
            ],
            d,
        ));
    }
    ok(&run(&["merge", "s1", "s2", "--out", "merged"], d));
    for f in ["results.csv", "points.csv"] {
        assert!(
            read(&d.join("merged").join(f)) == read(&d.join("single").join(f)),
            "merged {f} differs from the single run"
        );
    }
    // A run that lost its last chunk continues to the same bytes.
    forget_last_chunk(&d.join("single"));
    let before = read(&d.join("merged/results.csv"));
    ok(&run(
        &["study", "sobol.toml", "--out", "single", "--resume"],
        d,
    ));
    assert!(read(&d.join("single/results.csv")) == before);
    // The manifest's study reads back and validates, design points included.
    let m = vibromap::study::record::manifest::Manifest::load_study(&d.join("single"))
        .unwrap()
        .unwrap();
    assert_eq!(m.design.points, s.design.points);
}

#[test]
fn bad_design_axes_are_refused_naming_the_key_and_the_fix() {
    let d = tempfile::tempdir().unwrap();
    let cases: [(&str, &[&str]); 7] = [
        (
            "\"eliminators.kf2\" = [300000.0]",
            &["`axes.eliminators.kf2`: unknown axis", "did you mean"],
        ),
        (
            "\"feed.contact\" = [1.0]",
            &[
                "`axes.feed.contact`: not a numeric parameter",
                "one study per law",
            ],
        ),
        (
            "\"eliminators.k_f2\" = [-1.0]",
            &["`axes.eliminators.k_f2`: must be > 0"],
        ),
        (
            "\"feed.friction\" = { from = 0.3, to = 0.5 }",
            &[
                "`axes.feed.friction`: a grid axis needs `steps`",
                "sampling",
            ],
        ),
        (
            "\"feed.friction\" = [0.3, 0.3]",
            &["`axes.feed.friction`: the value 0.3 appears 2 times"],
        ),
        (
            "\"feed.friction\" = [0.3]\nfeed.friction = [0.4]",
            &["`axes.feed.friction`", "given twice"],
        ),
        (
            "\"feed.mass\" = [10.0]\nfeed_mass = [20.0]",
            &["given twice"],
        ),
    ];
    for (i, (axis, must)) in cases.iter().enumerate() {
        let text = format!("name = \"bad\"\nbackend = \"cpu\"\n[axes]\nomega = [133.2]\n{axis}\n");
        let file = format!("bad{i}.toml");
        write_study(d.path(), &file, &text);
        refused_in_one_line(
            &run(&["study", &file, "--out", "o", "--dry-run"], d.path()),
            must,
        );
    }
    // The feed's shape varies on the CPU only.
    write_study(
        d.path(),
        "shape.toml",
        "name = \"shape\"\n[axes]\nomega = [133.2]\n\"feed.layers\" = [2.0, 4.0]\n",
    );
    refused_in_one_line(
        &run(
            &["study", "shape.toml", "--out", "o", "--dry-run"],
            d.path(),
        ),
        &["`axes.feed.layers`", "GPU batch", "backend = \"cpu\""],
    );
    // A CPU study may vary it, but `check` cannot put two shapes in one GPU batch.
    write_study(
        d.path(),
        "shape-cpu.toml",
        "name = \"shape\"\nbackend = \"cpu\"\n[axes]\nomega = [133.2]\n\"feed.layers\" = [2.0, 4.0]\n",
    );
    refused_in_one_line(
        &run(&["check", "shape-cpu.toml", "--sample", "2"], d.path()),
        &[
            "varies the feed's shape (feed.layers)",
            "one shape at a time",
        ],
    );
    write_study(
        d.path(),
        "sampled-list.toml",
        "name = \"s\"\nbackend = \"cpu\"\nsampling = \"sobol\"\nsamples = 4\n[axes]\n\"feed.friction\" = [0.3, 0.5]\n",
    );
    refused_in_one_line(
        &run(
            &["study", "sampled-list.toml", "--out", "o", "--dry-run"],
            d.path(),
        ),
        &[
            "`axes.feed.friction`",
            "samples a range",
            "{ from = …, to = … }",
        ],
    );
}

/// A control law is for one machine: a map of two designs gives two laws, each from its own
/// rows. The synthetic map reverses at 133 rad/s for k_f2 = 3.0e5 and at 135 for 3.2e5, so the
/// law for −0.02 m/s must sit 2 rad/s higher in the second.
#[test]
fn lookup_builds_one_law_per_design_point() {
    use vibromap::engine::Stats;
    let d = tempfile::tempdir().unwrap();
    let study = Study::from_toml_str(
        "replicas = 1\ncontact = \"spring-dashpot\"\n[axes]\nomega = { from = 130.0, to = 142.0, steps = 13 }\nfeed_mass = [10.0, 20.0]\n\"eliminators.k_f2\" = [300000.0, 320000.0, 340000.0]\n",
        "two-designs",
    )
    .unwrap();
    let rows: Vec<_> = study
        .instances()
        .iter()
        .map(|i| {
            let mut s = Stats::diverged();
            s.diverged = false;
            s.settled = true;
            let reversal = 133.0 + 2.0 * i.design as f64;
            // The third design never moves left: no root for a negative target.
            s.velocity_mean = if i.design == 2 {
                0.05
            } else {
                0.05 * ((reversal - i.omega_ss) / 3.0).tanh()
            };
            s.velocity_stderr = 1e-3;
            study.result_row(i, &s)
        })
        .collect();
    let csv = vibromap::output::results::results_csv(study.design_keys(), &rows).unwrap();
    std::fs::write(d.path().join("results.csv"), csv).unwrap();
    std::fs::write(
        d.path().join("manifest.json"),
        serde_json::json!({ "study": study }).to_string(),
    )
    .unwrap();
    let o = run(
        &[
            "lookup",
            ".",
            "--targets",
            "-0.02",
            "--refine",
            "0",
            "--quiet",
            "--out",
            "law",
        ],
        d.path(),
    );
    // Issue 20 item 12: the design without a root no longer stops the others; it is named.
    ok(&o);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("design point 2 has no control law")
            && stderr.contains("2 design points have a law; 1 have none (design points 2)"),
        "{stderr}"
    );
    let index = std::fs::read_to_string(d.path().join("law/designs.csv")).unwrap();
    let lines: Vec<&str> = index.lines().collect();
    assert_eq!(
        lines[..3],
        [
            "design_point,eliminators.k_f2,law,no_law_because",
            "0,300000,design-0/control-law.toml,",
            "1,320000,design-1/control-law.toml,"
        ]
    );
    assert!(
        lines[3].starts_with("2,340000,,") && lines[3].len() > 12,
        "{}",
        lines[3]
    );
    let omega_of = |k: usize| -> f64 {
        let table =
            std::fs::read_to_string(d.path().join(format!("law/design-{k}/table.csv"))).unwrap();
        let mut lines = table.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let col = header.iter().position(|h| *h == "omega").unwrap();
        lines
            .next()
            .unwrap()
            .split(',')
            .nth(col)
            .unwrap()
            .parse()
            .unwrap()
    };
    let (w0, w1) = (omega_of(0), omega_of(1));
    assert!((w1 - w0 - 2.0).abs() < 0.05, "laws at {w0} and {w1} rad/s");
}

/// The GPU takes each instance's own parameters, so a design-axis study agrees with the CPU.
#[test]
fn check_passes_on_a_study_with_design_axes() {
    if !gpu_available() {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let text = r#"
name = "design-check"
replicas = 1
t_settle = 0.3
t_average = 0.2
contact = "paper"

[axes]
omega = [133.2, 138.0]
"eliminators.k_f2" = [300000.0, 340000.0]
"eliminators.beta1_deg" = [40.0, 50.0]
"body.trough_height" = [0.05]
"#;
    write_study(d.path(), "dc.toml", text);
    let o = vibromap(
        &["check", "dc.toml", "--sample", "8", "--json"],
        d.path(),
        &[],
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{}\n{stdout}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 8, "all 4 designs × 2 ω");
    assert_eq!(v["failed"], 0);
    // The designs differ, so the check compared different machines, not one machine 8 times.
    let mut velocities: Vec<f64> = rows
        .iter()
        .map(|r| r["cpu"]["velocity_mean"].as_f64().unwrap())
        .collect();
    velocities.sort_by(f64::total_cmp);
    velocities.dedup();
    assert_eq!(velocities.len(), 8);
}

#[test]
fn design_studies_draw_design_figures_and_plot_draws_any_slice() {
    let d = tempfile::tempdir().unwrap();
    let d = d.path();
    write_study(d, "design.toml", DESIGN);
    ok(&run(&["study", "design.toml", "--out", "out"], d));
    let plots = d.join("out/plots");
    for f in [
        "design_velocity_map_eliminators-k_f2_m20.svg",
        "design_velocity_map_feed-friction_m20.svg",
        "design_reversal_vs_eliminators-k_f2.svg",
        "design_bands_vs_feed-friction.png",
    ] {
        assert!(plots.join(f).is_file(), "{f} missing");
    }
    // The operating-space figures would draw four machines as one curve.
    assert!(!plots.join("velocity_vs_omega.svg").exists());

    let o = run(
        &[
            "plot",
            "out",
            "--x",
            "omega",
            "--y",
            "eliminators.k_f2",
            "--where",
            "feed.friction=0.3",
        ],
        d,
    );
    ok(&o);
    let heat = d.join("out/slices/eliminators-k_f2_vs_omega_ss_feed-friction0.3_velocity_mean.svg");
    assert!(heat.is_file(), "{}", String::from_utf8_lossy(&o.stdout));
    refused_in_one_line(
        &run(
            &["plot", "out", "--x", "omega", "--y", "eliminators.k_f2"],
            d,
        ),
        &[
            "`--where`: `feed.friction` has 2 values",
            "--where feed.friction=0.3",
        ],
    );
    ok(&run(
        &[
            "plot",
            "out",
            "--x",
            "omega",
            "--y",
            "velocity_mean",
            "--where",
            "feed.friction=0.5",
        ],
        d,
    ));
    let line = std::fs::read_to_string(
        d.join("out/slices/velocity_mean_vs_omega_ss_feed-friction0.5.svg"),
    )
    .unwrap();
    for label in ["eliminators.k_f2 = 300000", "eliminators.k_f2 = 330000"] {
        assert!(
            line.contains(label),
            "series `{label}` missing from the line plot"
        );
    }
    refused_in_one_line(
        &run(&["plot", "out", "--x", "omega", "--y", "speed"], d),
        &["`--y`: no column `speed`", "`velocity_mean`"],
    );
    refused_in_one_line(
        &run(
            &[
                "plot",
                "out",
                "--x",
                "omega",
                "--y",
                "velocity_mean",
                "--where",
                "feed_mass=30",
            ],
            d,
        ),
        &[
            "`--where`: `feed_mass=30` matches no row",
            "`feed_mass` has 20",
        ],
    );
    ok(&run(
        &[
            "plot",
            "out",
            "--table",
            "designs",
            "--x",
            "eliminators.k_f2",
            "--y",
            "right_band_width_max",
        ],
        d,
    ));
}

#[test]
fn the_report_of_a_design_study_titles_every_point_with_its_design() {
    let d = tempfile::tempdir().unwrap();
    write_study(d.path(), "design.toml", DESIGN);
    ok(&run(&["study", "design.toml", "--out", "out"], d.path()));
    let page = std::fs::read_to_string(d.path().join("out/report.html")).unwrap();
    let titles: Vec<&str> = page
        .split("<title>")
        .skip(1)
        .map(|t| t.split("</title>").next().unwrap())
        .filter(|t| t.contains("ω_ss = "))
        .collect();
    // Every one of the 4 designs × 3 ω points has a marker titled with its design values.
    for k_f2 in ["300000", "330000"] {
        for mu in ["0.3", "0.5"] {
            for w in ["133.2", "136", "138"] {
                let want =
                    format!("eliminators.k_f2 = {k_f2}, feed.friction = {mu}, ω_ss = {w} rad/s");
                assert!(
                    titles.iter().any(|t| t.starts_with(&want)),
                    "no title `{want}…` in {titles:?}"
                );
            }
        }
    }
    assert!(page.contains("designs.csv"), "the page links designs.csv");
}

/// Issue 20 item 8: a shape axis is a CPU-only axis; `--backend auto` (or `gpu`) on the command
/// line computed the whole study, then failed in the write phase, and `--resume` failed forever.
/// The override is checked like the study file, before anything is computed.
#[test]
fn a_backend_override_that_a_shape_axis_forbids_is_refused_before_computing() {
    let d = tempfile::tempdir().unwrap();
    std::fs::write(
        d.path().join("shape.toml"),
        "name = \"shape\"\nbackend = \"cpu\"\ndt = 1e-5\nt_settle = 0.002\nt_average = 0.002\nsettle_window = 0.0\n[axes]\nomega = [133.2]\n\"feed.layers\" = [2, 4]\n",
    )
    .unwrap();
    for backend in ["auto", "gpu"] {
        let o = run(
            &["study", "shape.toml", "--out", "o", "--backend", backend],
            d.path(),
        );
        refused_in_one_line(
            &o,
            &[
                "feed.layers",
                &format!("--backend {backend}"),
                "--backend cpu",
            ],
        );
        assert!(!d.path().join("o").exists(), "nothing computed or written");
    }
}

/// Issue 20 item 6: an axis the drive ignores gave "designs" with identical results; refused,
/// naming the setting that would use it.
#[test]
fn design_axes_that_the_drive_ignores_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let base = "name = \"idle\"\nbackend = \"cpu\"\n";
    for (params, axis, must) in [
        ("", "\"vibration.amplitude\" = [0.001, 0.002]", "used only by `motor.drive = \"prescribed\"`"),
        ("", "\"vibration.phase_deg\" = [0.0, 90.0]", "this study's drive is \"motor\""),
        ("[params.motor]\ndrive = \"kinematic\"\n", "\"motor.breakover_slip\" = [0.1, 0.2]", "drops the motor equation"),
        ("[params.motor]\ndrive = \"prescribed\"\n[params.vibration]\namplitude = 0.002\nangle_deg = 30.0\n", "\"eliminators.k_f2\" = [300000.0, 320000.0]", "the machine (body, vibrator, eliminators, motor) drops out"),
    ] {
        std::fs::write(
            d.path().join("idle.toml"),
            format!("{base}{params}[axes]\nomega = [133.2]\n{axis}\n"),
        )
        .unwrap();
        let o = run(&["study", "idle.toml", "--out", "o", "--dry-run"], d.path());
        refused_in_one_line(&o, &[must]);
    }
    // The same axis under the drive that uses it is accepted.
    std::fs::write(
        d.path().join("used.toml"),
        format!("{base}[params.motor]\ndrive = \"prescribed\"\n[params.vibration]\namplitude = 0.002\nangle_deg = 30.0\n[axes]\nomega = [133.2]\n\"vibration.amplitude\" = [0.001, 0.002]\n"),
    )
    .unwrap();
    let s = vibromap::study::Study::from_file(&d.path().join("used.toml"));
    assert!(s.is_ok(), "{:?}", s.err());
}
