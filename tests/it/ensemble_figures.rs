//! An ensemble's figures (issue 34): plots/ holds the certainty map, every run by attractor and
//! the basin shares, as PNG and SVG; report.html has an Attractors section whose runs figure
//! titles every run and whose table holds attractors.csv's rows; a study that is not an ensemble
//! draws none of it, and `--force` into an ensemble's directory leaves none of its figures.

use crate::common;
use common::{ok, run, TINY};
use scraper::{Html, Selector};
use std::path::Path;

/// 3 ω × 1 mass × 8 runs on TINY's short protocol: the figures, not the physics.
const ENSEMBLE: &str = r#"
name = "tiny-ensemble"
runs = 8
sampler = "phase"
dt = 1e-5
t_settle = 0.02
t_average = 0.02
contact = "spring-dashpot"
backend = "cpu"

[axes]
omega = [133.2, 136.0, 138.0]
feed_mass = [10.0]
"#;

const ENSEMBLE_STEMS: [&str; 3] = ["certainty_map", "runs_by_attractor_m10", "basin_shares_m10"];

fn sel(s: &str) -> Selector {
    Selector::parse(s).unwrap()
}

fn plot_names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir.join("plots"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    names
}

fn is_ensemble_figure(name: &str) -> bool {
    ["certainty_map", "runs_by_attractor", "basin_shares"]
        .iter()
        .any(|p| name.starts_with(p))
}

fn study(tmp: &Path, file: &str, text: &str, extra: &[&str]) {
    std::fs::write(tmp.join(file), text).unwrap();
    let mut args = vec!["study", file, "--out", "out", "--quiet"];
    args.extend(extra);
    ok(&run(&args, tmp));
}

#[test]
fn an_ensemble_draws_its_attractors_in_plots_and_in_the_report() {
    let tmp = tempfile::tempdir().unwrap();
    study(tmp.path(), "ens.toml", ENSEMBLE, &[]);
    let dir = tmp.path().join("out");
    let names = plot_names(&dir);
    for stem in ENSEMBLE_STEMS {
        for ext in ["png", "svg"] {
            let f = dir.join("plots").join(format!("{stem}.{ext}"));
            let len = std::fs::metadata(&f).map_or(0, |m| m.len());
            assert!(len > 0, "{} is missing or empty: {names:?}", f.display());
        }
    }
    let manifest = std::fs::read_to_string(dir.join("manifest.json")).unwrap();
    for stem in ENSEMBLE_STEMS {
        assert!(
            manifest.contains(&format!("\"plots/{stem}.svg\"")),
            "the manifest lists plots/{stem}.svg"
        );
    }

    let doc = Html::parse_document(&std::fs::read_to_string(dir.join("report.html")).unwrap());
    assert_eq!(
        doc.select(&sel("h2#attractors")).count(),
        1,
        "one Attractors section"
    );
    // One hover title per run, each naming its run; the runs are the rows of results.csv.
    let results = csv::Reader::from_path(dir.join("results.csv"))
        .unwrap()
        .records()
        .count();
    assert_eq!(results, 3 * 8);
    let titles: Vec<String> = doc
        .select(&sel("svg[id^=\"runs-\"] g.point > title"))
        .map(|t| t.text().collect())
        .collect();
    assert_eq!(titles.len(), results, "one title per run dot: {titles:?}");
    for replica in 0..8 {
        let named = format!("run {replica} at ω_ss = ");
        assert_eq!(
            titles.iter().filter(|t| t.starts_with(&named)).count(),
            3,
            "run {replica} at each of the 3 ω"
        );
    }
    assert!(titles
        .iter()
        .all(|t| t.contains("attractor") && t.contains(" m/s") || t.contains("no velocity")));
    // The certainty map: one cell per point, each with its certainty and interval.
    let cells: Vec<String> = doc
        .select(&sel("svg#certainty-0 g.point > title"))
        .map(|t| t.text().collect())
        .collect();
    assert_eq!(cells.len(), 3, "{cells:?}");
    assert!(
        cells
            .iter()
            .all(|c| c.contains("direction certainty") && c.contains("95 %")),
        "{cells:?}"
    );
    // The attractors table holds attractors.csv's rows (fewer than the page's limit here).
    let attractors = csv::Reader::from_path(dir.join("attractors.csv"))
        .unwrap()
        .records()
        .count();
    assert!(attractors >= 3);
    assert_eq!(
        doc.select(&sel("table#attractors-table tbody tr")).count(),
        attractors
    );
}

#[test]
fn a_study_that_is_no_ensemble_draws_no_attractors_and_force_clears_an_ensembles() {
    let tmp = tempfile::tempdir().unwrap();
    study(tmp.path(), "ens.toml", ENSEMBLE, &[]);
    let dir = tmp.path().join("out");
    assert!(plot_names(&dir).iter().any(|n| is_ensemble_figure(n)));
    std::fs::write(dir.join("plots").join("notes.txt"), "mine").unwrap();
    study(tmp.path(), "tiny.toml", TINY, &["--force"]);
    let names = plot_names(&dir);
    assert!(
        !names.iter().any(|n| is_ensemble_figure(n)),
        "no ensemble figure after a study that is none: {names:?}"
    );
    assert!(names.iter().any(|n| n == "velocity_map.svg"), "{names:?}");
    assert!(
        names.iter().any(|n| n == "notes.txt"),
        "a user's file stays"
    );
    let raw = std::fs::read_to_string(dir.join("report.html")).unwrap();
    let doc = Html::parse_document(&raw);
    assert_eq!(doc.select(&sel("h2#attractors")).count(), 0);
    assert_eq!(
        doc.select(&sel("svg[id^=\"runs-\"], svg[id^=\"certainty-\"]"))
            .count(),
        0
    );
    assert!(!raw.contains("attractors-table") && !raw.contains("Direction certainty"));
}

/// attractors.csv's branches: id → (ω of each of its attractors, their runs' replicas).
fn branches_of(dir: &Path) -> std::collections::BTreeMap<u32, Vec<(f64, Vec<u32>)>> {
    let mut r = csv::Reader::from_path(dir.join("attractors.csv")).unwrap();
    let head = r.headers().unwrap().clone();
    let col = |name: &str| head.iter().position(|h| h == name).unwrap();
    let (w, b, runs) = (col("omega_ss"), col("branch"), col("run_list"));
    let mut out: std::collections::BTreeMap<u32, Vec<(f64, Vec<u32>)>> = Default::default();
    for rec in r.records() {
        let rec = rec.unwrap();
        out.entry(rec[b].parse().unwrap()).or_default().push((
            rec[w].parse().unwrap(),
            rec[runs]
                .split_whitespace()
                .map(|s| s.parse().unwrap())
                .collect(),
        ));
    }
    out
}

#[test]
fn the_runs_figures_draw_every_branch_of_two_points_and_the_dots_name_their_branch() {
    let tmp = tempfile::tempdir().unwrap();
    study(tmp.path(), "ens.toml", ENSEMBLE, &[]);
    let dir = tmp.path().join("out");
    let branches = branches_of(&dir);
    let lines: Vec<(u32, usize)> = branches
        .iter()
        .filter(|(_, p)| p.len() >= 2)
        .map(|(&id, p)| (id, p.len()))
        .collect();
    assert!(
        !lines.is_empty(),
        "the study must continue some branch over ω for this test to mean anything: {branches:?}"
    );

    let doc = Html::parse_document(&std::fs::read_to_string(dir.join("report.html")).unwrap());
    let traces: Vec<String> = doc
        .select(&sel("svg[id^=\"runs-\"] g.trace > title"))
        .map(|t| t.text().collect())
        .collect();
    assert_eq!(
        traces.len(),
        lines.len(),
        "one line per branch of two points or more: {traces:?} vs {lines:?}"
    );
    for (id, k) in &lines {
        let named = format!("branch {id}: ω_ss ");
        let t = traces.iter().find(|t| t.starts_with(&named));
        assert!(
            t.is_some_and(|t| t.ends_with(&format!(" rad/s, {k} points"))),
            "branch {id} with {k} points: {traces:?}"
        );
    }

    // Every run dot names the branch of the attractor that holds it at its point.
    let mut expected: std::collections::HashMap<(u64, u32), u32> = Default::default();
    for (&id, rows) in &branches {
        for (w, runs) in rows {
            for &r in runs {
                expected.insert((w.to_bits(), r), id);
            }
        }
    }
    let dots: Vec<String> = doc
        .select(&sel("svg[id^=\"runs-\"] g.point > title"))
        .map(|t| t.text().collect())
        .collect();
    let mut named = 0;
    for t in &dots {
        let rest = t.strip_prefix("run ").unwrap();
        let (replica, rest) = rest.split_once(" at ω_ss = ").unwrap();
        let (w, _) = rest.split_once(" rad/s").unwrap();
        let key = (
            w.parse::<f64>().unwrap().to_bits(),
            replica.parse().unwrap(),
        );
        match expected.get(&key) {
            Some(b) => {
                assert!(t.contains(&format!(", branch {b}, ")), "{t}: branch {b}");
                named += 1;
            }
            None => assert!(!t.contains("branch"), "{t}: in no attractor"),
        }
    }
    assert_eq!(
        named,
        expected.len(),
        "every run of an attractor has its dot"
    );

    let heads: Vec<String> = doc
        .select(&sel("table#attractors-table thead th"))
        .map(|t| t.text().collect())
        .collect();
    assert!(heads.iter().any(|h| h == "branch"), "{heads:?}");

    // plots/ draws the same lines, each labelled with its id.
    for ext in ["png", "svg"] {
        let f = dir
            .join("plots")
            .join(format!("runs_by_attractor_m10.{ext}"));
        assert!(
            std::fs::metadata(&f).is_ok_and(|m| m.len() > 0),
            "{}",
            f.display()
        );
    }
    let svg = std::fs::read_to_string(dir.join("plots/runs_by_attractor_m10.svg")).unwrap();
    let mut labels: Vec<u32> = svg
        .lines()
        .filter_map(|l| l.trim().strip_prefix('b')?.parse().ok())
        .collect();
    labels.sort();
    assert_eq!(
        labels,
        lines.iter().map(|l| l.0).collect::<Vec<_>>(),
        "one labelled line per branch in plots/"
    );
}
