//! report.html, read with a real HTML parser (scraper, html5ever's tree builder): the provenance
//! fields equal the manifest's, every figure of `plots/` is embedded, every point carries a hover
//! `<title>` with its values and its status mark, the page names no external URL; `vibromap
//! report DIR` gives the same bytes again and refuses a tampered directory. TINY studies only.

use crate::common;
use common::{ok, refused_in_one_line, run, TINY};
use scraper::{ElementRef, Html, Selector};
use std::path::Path;
use vibromap::output::html::number;
use vibromap::output::results::{combine_points, read_results};

fn sel(s: &str) -> Selector {
    Selector::parse(s).unwrap()
}

fn text(e: ElementRef) -> String {
    e.text().collect::<String>()
}

fn page_of(dir: &Path) -> Html {
    Html::parse_document(&std::fs::read_to_string(dir.join("report.html")).unwrap())
}

/// The value of the provenance row `key`.
fn field(doc: &Html, key: &str) -> String {
    let s = sel(&format!("table.kv tr[data-key=\"{key}\"] td"));
    let found: Vec<String> = doc.select(&s).map(text).collect();
    assert_eq!(found.len(), 1, "one provenance row `{key}`: {found:?}");
    found[0].clone()
}

/// No `<link>`, no `<script src>`, no `src`/`href` to another host, and no URL in the text:
/// the page opens from disk with no network.
fn assert_self_contained(raw: &str, doc: &Html) {
    assert_eq!(doc.select(&sel("link")).count(), 0, "no <link>");
    assert_eq!(
        doc.select(&sel("script[src]")).count(),
        0,
        "no <script src>"
    );
    for e in doc.select(&sel("[src], [href]")) {
        for a in ["src", "href"] {
            if let Some(v) = e.value().attr(a) {
                let v = v.trim().to_ascii_lowercase();
                assert!(
                    !(v.starts_with("http:")
                        || v.starts_with("https:")
                        || v.starts_with("//")
                        || v.starts_with("file:")
                        || v.starts_with("data:")),
                    "{a}=\"{v}\" reaches outside the directory"
                );
            }
        }
    }
    for url in ["http://", "https://"] {
        assert!(!raw.contains(url), "the page names a URL ({url})");
    }
}

/// Every `plots/*.svg` of `dir` is inline, and linked with its PNG twin.
fn assert_every_plot_embedded(dir: &Path, doc: &Html) -> usize {
    let mut n = 0;
    for e in std::fs::read_dir(dir.join("plots")).unwrap() {
        let name = e.unwrap().file_name().into_string().unwrap();
        let Some(stem) = name.strip_suffix(".svg") else {
            continue;
        };
        let figure = sel(&format!("figure[data-source=\"plots/{name}\"]"));
        let found: Vec<ElementRef> = doc.select(&figure).collect();
        assert_eq!(found.len(), 1, "plots/{name} is embedded once");
        assert_eq!(
            found[0].select(&sel("svg")).count(),
            1,
            "plots/{name} is inline SVG"
        );
        // The inline copy holds the file's own drawing (its first text, the title).
        let file = std::fs::read_to_string(dir.join("plots").join(&name)).unwrap();
        let first_text = Html::parse_fragment(&file)
            .select(&sel("text"))
            .next()
            .map(text)
            .unwrap();
        assert!(
            found[0].select(&sel("text")).any(|t| text(t) == first_text),
            "plots/{name}: `{}` not in the inline copy",
            first_text.trim()
        );
        let png = sel(&format!("a[href=\"./plots/{stem}.png\"]"));
        assert_eq!(doc.select(&png).count(), 1, "plots/{stem}.png is linked");
        n += 1;
    }
    n
}

#[test]
fn a_study_report_holds_its_provenance_every_plot_and_every_point() {
    let tmp = tempfile::tempdir().unwrap();
    // Two eccentricities; 20 m shakes the machine far beyond the runaway bound, so those points
    // diverge, and TINY's 0.02 s protocol leaves most of the others unsettled.
    let study = TINY.replace(
        "feed_mass = [10.0, 20.0, 30.0]",
        "feed_mass = [10.0, 20.0, 30.0]\neccentricity = [0.086, 20.0]",
    );
    assert_ne!(study, TINY);
    std::fs::write(tmp.path().join("tiny.toml"), &study).unwrap();
    ok(&run(
        &["study", "tiny.toml", "--out", "out", "--quiet"],
        tmp.path(),
    ));
    let dir = tmp.path().join("out");
    let raw = std::fs::read_to_string(dir.join("report.html")).unwrap();
    let doc = Html::parse_document(&raw);
    assert_self_contained(&raw, &doc);

    // Provenance, against the manifest.
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).unwrap()).unwrap();
    assert!(
        field(&doc, "version").starts_with(&format!("vibromap {}", m["version"].as_str().unwrap()))
    );
    assert_eq!(
        field(&doc, "engine"),
        m["engine"]["backend"].as_str().unwrap()
    );
    assert_eq!(field(&doc, "engine"), "cpu");
    assert_eq!(
        field(&doc, "adapter"),
        m["engine"]["adapter"].as_str().unwrap()
    );
    assert_eq!(field(&doc, "precision"), "f64");
    assert_eq!(
        field(&doc, "scheme"),
        m["study"]["timing"]["scheme"].as_str().unwrap()
    );
    assert_eq!(field(&doc, "dt"), "0.00001 s");
    let protocol = field(&doc, "protocol");
    assert!(
        protocol.contains("t_settle = 0.02 s")
            && protocol.contains("t_average = 0.02 s")
            && protocol.contains("2 replicas"),
        "{protocol}"
    );
    assert!(field(&doc, "model").contains("spring-dashpot"));
    assert!(field(&doc, "grid").contains("= 24 instances"));
    let rate: f64 = field(&doc, "steps_per_s").parse().unwrap();
    let recorded = m["instance_steps_per_s"].as_f64().unwrap();
    assert!((rate / recorded - 1.0).abs() < 1e-4, "{rate} vs {recorded}");
    assert_eq!(
        field(&doc, "instance_steps"),
        m["instance_steps"].as_u64().unwrap().to_string()
    );
    let sessions: Vec<String> = doc.select(&sel("#sessions tbody tr")).map(text).collect();
    assert_eq!(sessions.len(), 1, "{sessions:?}");
    assert!(
        sessions[0].contains("cpu") && sessions[0].contains("UTC"),
        "{sessions:?}"
    );
    // The study file verbatim.
    let shown = doc.select(&sel("pre#study-file")).map(text).next().unwrap();
    assert_eq!(shown, study);

    // Counts by status, and the points that need attention listed.
    let rows = read_results(&dir.join("results.csv")).unwrap();
    let points = combine_points(&rows);
    for status in ["ok", "unsettled", "diverged"] {
        let expect = m["status_counts"][status].as_u64().unwrap_or(0);
        let s = sel(&format!("#status-counts tr[data-status=\"{status}\"] td"));
        assert_eq!(
            doc.select(&s).map(text).next().unwrap(),
            expect.to_string(),
            "{status}"
        );
    }
    let bad: Vec<_> = points.iter().filter(|p| p.status.name() != "ok").collect();
    let diverged = bad.iter().filter(|p| p.status.name() == "diverged").count();
    let unsettled = bad
        .iter()
        .filter(|p| p.status.name() == "unsettled")
        .count();
    assert_eq!(diverged, 6, "the 20 m points diverge");
    assert!(unsettled > 0, "TINY leaves points unsettled");
    assert_eq!(doc.select(&sel("#attention tbody tr")).count(), bad.len());

    // Every point has a hover title with its values on the map and on the line plot, and its
    // status marked there (the effort map's cells, checked below, are a third figure).
    let with_title = sel("svg:not([id^=\"effort-\"]) g.point");
    let marks: Vec<ElementRef> = doc.select(&with_title).collect();
    for p in &points {
        let at: Vec<&ElementRef> = marks
            .iter()
            .filter(|g| {
                let t = g.select(&sel("title")).next().map(text).unwrap_or_default();
                t.contains(&format!("ω_ss = {} rad/s", number(p.omega_ss, 8)))
                    && t.contains(&format!("m = {} kg", number(p.feed_mass, 6)))
                    && t.contains(&format!("e = {} m", number(p.eccentricity, 6)))
            })
            .collect();
        assert_eq!(at.len(), 2, "heat map cell and line marker of {p:?}");
        for g in at {
            let t = g.select(&sel("title")).next().map(text).unwrap();
            assert!(
                t.contains(&format!("{} replicas, {}", p.replicas, p.status.name())),
                "{t}"
            );
            if p.velocity_mean.is_finite() {
                let v = format!(
                    "v = {} ± {} m/s",
                    number(p.velocity_mean, 4),
                    number(p.velocity_stderr, 2)
                );
                assert!(t.contains(&v), "`{v}` in `{t}`");
            } else {
                assert!(t.contains("no velocity"), "{t}");
            }
            assert_eq!(g.value().attr("data-status"), Some(p.status.name()));
            let mark = g.select(&sel(".mark")).count();
            match p.status.name() {
                "unsettled" => assert_eq!(g.select(&sel(".mark.unsettled")).count(), 1, "{t}"),
                "diverged" => assert_eq!(g.select(&sel(".mark.diverged")).count(), 1, "{t}"),
                _ => assert_eq!(mark, 0, "{t}"),
            }
        }
    }
    assert_eq!(marks.len(), 2 * points.len(), "no title without a point");
    // The effort map: one cell per point, titled with the time it integrated.
    let effort: Vec<ElementRef> = doc.select(&sel("svg[id^=\"effort-\"] g.point")).collect();
    assert!(!effort.is_empty(), "the report draws the effort map");
    for g in &effort {
        let t = g.select(&sel("title")).next().map(text).unwrap_or_default();
        assert!(t.contains("s integrated over"), "{t}");
    }

    // Every plot file inline, the CSVs and the manifest linked, the points table complete.
    assert!(assert_every_plot_embedded(&dir, &doc) >= 2);
    for f in [
        "results.csv",
        "points.csv",
        "manifest.json",
        "journal.json",
        "study.toml",
    ] {
        assert_eq!(
            doc.select(&sel(&format!("a[href=\"./{f}\"]"))).count(),
            1,
            "{f}"
        );
    }
    let table_rows: Vec<ElementRef> = doc.select(&sel("#points-table tbody tr")).collect();
    assert_eq!(table_rows.len(), points.len());
    assert_eq!(
        table_rows
            .iter()
            .filter(|r| r.value().attr("class") == Some("diverged"))
            .count(),
        diverged
    );

    // The journal vouches for the page like for the other outputs.
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("journal.json")).unwrap()).unwrap();
    let entry = j["outputs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|o| o["file"] == "report.html")
        .expect("report.html in the journal's outputs");
    assert_eq!(entry["bytes"].as_u64().unwrap(), raw.len() as u64);
}

#[test]
fn vibromap_report_writes_the_same_page_again_and_refuses_a_tampered_directory() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("tiny.toml"), TINY).unwrap();
    ok(&run(
        &["study", "tiny.toml", "--out", "out", "--quiet"],
        tmp.path(),
    ));
    let dir = tmp.path().join("out");
    let first = std::fs::read(dir.join("report.html")).unwrap();
    std::fs::remove_file(dir.join("report.html")).unwrap();
    let o = run(&["report", "out"], tmp.path());
    ok(&o);
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "out/report.html");
    assert_eq!(
        std::fs::read(dir.join("report.html")).unwrap(),
        first,
        "same bytes"
    );
    // The page it wrote verifies, so a resume finds nothing damaged.
    ok(&run(
        &["study", "tiny.toml", "--out", "out", "--resume", "--quiet"],
        tmp.path(),
    ));

    // A changed output: refused, the file and the repair named, the page left alone.
    let mut points = std::fs::read(dir.join("points.csv")).unwrap();
    points.extend_from_slice(b"1,2,3\n");
    std::fs::write(dir.join("points.csv"), points).unwrap();
    std::fs::write(dir.join("report.html"), "stale").unwrap();
    refused_in_one_line(
        &run(&["report", "out"], tmp.path()),
        &["out/points.csv", "does not match", "--resume --repair"],
    );
    assert_eq!(std::fs::read(dir.join("report.html")).unwrap(), b"stale");
    // Shards and their merge: each directory gets its page, the merge's sum is in merge.json,
    // and `vibromap report` gives the merge's page again byte for byte.
    for k in ["1/2", "2/2"] {
        let out = format!("s{}", &k[..1]);
        ok(&run(
            &["study", "tiny.toml", "--out", &out, "--shard", k, "--quiet"],
            tmp.path(),
        ));
        assert!(field(&page_of(&tmp.path().join(&out)), "shard").contains(k));
    }
    ok(&run(&["merge", "s1", "s2", "--out", "m"], tmp.path()));
    let m = tmp.path().join("m");
    let merged = std::fs::read(m.join("report.html")).unwrap();
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(m.join("merge.json")).unwrap()).unwrap();
    assert!(record["outputs"]
        .as_array()
        .unwrap()
        .iter()
        .any(|o| o["file"] == "report.html" && o["bytes"].as_u64() == Some(merged.len() as u64)));
    let doc = page_of(&m);
    assert_eq!(
        doc.select(&sel("#sessions tbody tr")).count(),
        2,
        "one session per shard"
    );
    assert_eq!(doc.select(&sel("a[href=\"./merge.json\"]")).count(), 1);
    std::fs::remove_file(m.join("report.html")).unwrap();
    ok(&run(&["report", "m"], tmp.path()));
    assert_eq!(std::fs::read(m.join("report.html")).unwrap(), merged);

    // Not an output directory, or not a directory at all.
    std::fs::create_dir(tmp.path().join("empty")).unwrap();
    refused_in_one_line(
        &run(&["report", "empty"], tmp.path()),
        &["holds no finished run"],
    );
    refused_in_one_line(
        &run(&["report", "tiny.toml"], tmp.path()),
        &["is not a directory"],
    );
}

#[test]
fn lookup_and_scenario_directories_get_their_reports() {
    use vibromap::engine::Stats;
    use vibromap::output::results::{csv_bytes, ResultRow};
    use vibromap::study::{Instance, Study};
    let tmp = tempfile::tempdir().unwrap();
    // A synthetic map with a known reversal at 135 rad/s, as tests/control.rs builds it.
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
    std::fs::write(tmp.path().join("results.csv"), csv_bytes(&rows).unwrap()).unwrap();
    std::fs::write(
        tmp.path().join("manifest.json"),
        serde_json::json!({ "study": study }).to_string(),
    )
    .unwrap();
    ok(&run(
        &[
            "lookup",
            "--targets",
            "0.01,0.02,-0.02",
            "--refine",
            "0",
            "--quiet",
            "--out",
            "law",
            ".",
        ],
        tmp.path(),
    ));
    let dir = tmp.path().join("law");
    let raw = std::fs::read_to_string(dir.join("report.html")).unwrap();
    let doc = Html::parse_document(&raw);
    assert_self_contained(&raw, &doc);
    assert_eq!(
        assert_every_plot_embedded(&dir, &doc),
        4,
        "three law plots and a surface"
    );
    // Table 1: one row per mass, ω ± its uncertainty per target.
    let t1: Vec<String> = doc.select(&sel("#table1 tbody tr")).map(text).collect();
    assert_eq!(t1.len(), 2, "{t1:?}");
    assert!(t1.iter().all(|r| r.matches(" ± ").count() == 3), "{t1:?}");
    assert_eq!(doc.select(&sel("#fits tbody tr")).count(), 3);
    let titles: Vec<String> = doc
        .select(&sel("#surface-right g.point title"))
        .map(text)
        .collect();
    assert_eq!(titles.len(), 4, "2 masses × 2 speeds: {titles:?}");
    assert!(titles.iter().all(|t| t.contains("ω_ss = 13")), "{titles:?}");
    assert_eq!(
        doc.select(&sel("#law g.point title")).count(),
        6,
        "3 curves × 2 masses"
    );
    // `vibromap report` writes it again, byte for byte.
    std::fs::remove_file(dir.join("report.html")).unwrap();
    ok(&run(&["report", "law"], tmp.path()));
    assert_eq!(
        std::fs::read_to_string(dir.join("report.html")).unwrap(),
        raw
    );

    // A scenario: the summary, the events and every time series.
    std::fs::write(
        tmp.path().join("short.toml"),
        "duration = 0.05\ndt = 1e-5\ncontact = \"spring-dashpot\"\ndrive = \"kinematic\"\nrecord_every = 1e-4\n[params.feed]\nmass = 10.0\ncolumns = 2\nlayers = 2\n[omega]\ninitial = 133.1\nchanges = [{ at = 0.01, to = 138.04, over = 0.02 }, { at = 0.04, to = 135.0 }]\n",
    )
    .unwrap();
    ok(&run(
        &["scenario", "short.toml", "--out", "sc", "--quiet"],
        tmp.path(),
    ));
    let dir = tmp.path().join("sc");
    let raw = std::fs::read_to_string(dir.join("report.html")).unwrap();
    let doc = Html::parse_document(&raw);
    assert_self_contained(&raw, &doc);
    assert!(assert_every_plot_embedded(&dir, &doc) >= 6);
    assert_eq!(
        doc.select(&sel("#events tbody tr")).count(),
        2,
        "two ω changes"
    );
    assert_eq!(field(&doc, "dt"), "0.00001 s");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert!(field(&doc, "velocity_last_window").starts_with(&number(
        summary["velocity_last_window"].as_f64().unwrap(),
        5
    )));
    // A summary.json emptied to `{}` was reported as "The run finished without diverging."
    std::fs::write(dir.join("summary.json"), "{}").unwrap();
    refused_in_one_line(
        &run(&["report", "sc"], tmp.path()),
        &[
            "summary.json is not a scenario summary: it has no `name`",
            "--out sc --force",
        ],
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("report.html")).unwrap(),
        raw,
        "kept"
    );
}

/// Issue 20 item 13: `report` on a study still running (journal, no manifest yet) said "no
/// finished run" as if the directory were not a study's; it now names the study and how to
/// finish it.
#[test]
fn report_on_an_unfinished_study_says_how_to_finish_it() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("t.toml"), TINY).unwrap();
    ok(&run(
        &[
            "study",
            "t.toml",
            "--out",
            "r",
            "--quiet",
            "--chunk-size",
            "4",
        ],
        d,
    ));
    common::forget_last_chunk(&d.join("r"));
    for f in ["manifest.json", "report.html", "results.csv", "points.csv"] {
        let _ = std::fs::remove_file(d.join("r").join(f));
    }
    refused_in_one_line(
        &run(&["report", "r"], d),
        &[
            "r holds an unfinished study (`tiny`, 8 of 12 instances done)",
            "vibromap study STUDY --out r --resume",
        ],
    );
}
