//! `report.html` of a `vibromap lookup` directory (Table 1 with its uncertainties, the law's two
//! fits per curve, the ω surface and every figure) and of a `vibromap scenario` directory (the
//! summary, its events and the time-series figures), composed from the files the command wrote:
//! `control-law.toml`, `table.csv`, `surface_*.csv`; `summary.json`, `series.csv`; `plots/`.
//! Like the study's report (`study::report`) it reads only files, so `vibromap report` gives
//! the same bytes again.

use super::law::{ControlLaw, ControlLawFile};
use crate::output::fs::write_atomic;
use crate::output::html::{number, Page};
use crate::output::own::REPORT_FILE;
use crate::output::report_svg::{Cell, Curve, HeatFigure, LineFigure, Marker};
use anyhow::Context;
use std::path::Path;

/// The files that make a directory a lookup's.
pub const LOOKUP_FILES: [&str; 2] = ["control-law.toml", "table.csv"];
/// The files that make a directory a scenario's.
pub const SCENARIO_FILES: [&str; 2] = ["summary.json", "series.csv"];

/// The columns of table.csv the report reads (the file has more).
#[derive(Debug, serde::Deserialize)]
struct TableRow {
    feed_mass: f64,
    target_velocity: f64,
    status: String,
    omega: f64,
    omega_uncertainty: f64,
}

/// The columns of series.csv the interactive time series reads.
#[derive(Debug, serde::Deserialize)]
struct SeriesRow {
    t: f64,
    omega_cmd: f64,
    feed_velocity_interval: f64,
    feed_velocity_avg: f64,
    mass_true: f64,
}

/// At most this many markers per curve of the interactive time series: each carries a title,
/// and ten thousand of them would make the page slow to open for nothing a reader can hover.
const SERIES_MARKERS: usize = 150;

#[derive(Debug, serde::Deserialize)]
struct SurfaceRow {
    feed_mass: f64,
    velocity: f64,
    omega: f64,
}

fn read_csv<T: serde::de::DeserializeOwned>(path: &Path) -> anyhow::Result<Vec<T>> {
    let mut r =
        csv::Reader::from_path(path).with_context(|| format!("cannot read {}", path.display()))?;
    r.deserialize()
        .collect::<Result<Vec<T>, _>>()
        .with_context(|| format!("{} is not a table this vibromap wrote", path.display()))
}

fn read_text(dir: &Path, file: &str) -> anyhow::Result<String> {
    let p = dir.join(file);
    std::fs::read_to_string(&p).with_context(|| format!("cannot read {}", p.display()))
}

fn write(dir: &Path, html: String) -> anyhow::Result<String> {
    write_atomic(&dir.join(REPORT_FILE), html.as_bytes()).context("writing report.html")?;
    Ok(REPORT_FILE.to_string())
}

/// Write the lookup report into `dir`; returns its name (for the list of files written).
pub fn write_lookup(dir: &Path) -> anyhow::Result<String> {
    write(dir, render_lookup(dir)?)
}

/// Write the scenario report into `dir`; returns its name.
pub fn write_scenario(dir: &Path) -> anyhow::Result<String> {
    write(dir, render_scenario(dir)?)
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v.dedup();
    v
}

pub fn render_lookup(dir: &Path) -> anyhow::Result<String> {
    let law_text = read_text(dir, "control-law.toml")?;
    let law_file: ControlLawFile = toml::from_str(&law_text).with_context(|| {
        format!(
            "{} is not a control law",
            dir.join("control-law.toml").display()
        )
    })?;
    ControlLaw::new(law_file.clone())
        .map_err(|e| anyhow::anyhow!("{}: {e}", dir.join("control-law.toml").display()))?;
    let table: Vec<TableRow> = read_csv(&dir.join("table.csv"))?;
    let mut page = Page::new(&format!(
        "vibromap report: control law from {}",
        law_file.source
    ));

    lookup_summary(&mut page, &law_file, &law_text, &table);
    lookup_table1(&mut page, dir, &table)?;
    lookup_fits(&mut page, &law_file);
    lookup_surfaces(&mut page, dir)?;
    lookup_plots_and_files(&mut page, dir)?;
    Ok(page.finish())
}

/// The summary (how many entries are not ok) and the provenance, with the law file verbatim.
fn lookup_summary(page: &mut Page, law_file: &ControlLawFile, law_text: &str, table: &[TableRow]) {
    page.section("summary", "Summary");
    let bad: Vec<&TableRow> = table.iter().filter(|r| r.status != "ok").collect();
    page.note(
        if bad.is_empty() { "ok" } else { "warn" },
        &format!(
            "{} table entries ({} feed masses × {} targets), {} not ok.",
            table.len(),
            sorted(table.iter().map(|r| r.feed_mass).collect()).len(),
            sorted(table.iter().map(|r| r.target_velocity).collect()).len(),
            bad.len()
        ),
    );
    page.section("provenance", "Provenance");
    page.key_values(&[
        ("version", "vibromap", env!("CARGO_PKG_VERSION").to_string()),
        ("source", "map", law_file.source.clone()),
        (
            "eccentricity",
            "eccentricity",
            format!("{} m", law_file.eccentricity),
        ),
        ("contact", "contact law", law_file.contact.clone()),
        ("dt", "dt", format!("{} s", law_file.dt)),
        (
            "outside_table",
            "outside the table",
            law_file.outside_table.clone(),
        ),
    ]);
    page.subheading("control-law.toml");
    page.preformatted("law-file", law_text);
}

/// Table 1: ω_ss per feed mass and target, with its standard error, and table.csv.
fn lookup_table1(page: &mut Page, dir: &Path, table: &[TableRow]) -> anyhow::Result<()> {
    page.section("table1", "Table 1: ω_ss per feed mass and target velocity");
    let masses = sorted(table.iter().map(|r| r.feed_mass).collect());
    let targets = sorted(table.iter().map(|r| r.target_velocity).collect());
    let mut headers = vec!["feed mass (kg)".to_string()];
    headers.extend(
        targets
            .iter()
            .map(|t| format!("ω_ss for {} m/s (rad/s)", number(*t, 4))),
    );
    let rows: Vec<(String, Vec<String>)> = masses
        .iter()
        .map(|&m| {
            let mut cells = vec![number(m, 6)];
            let mut class = String::new();
            for &t in &targets {
                cells.push(
                    match table
                        .iter()
                        .find(|r| r.feed_mass == m && r.target_velocity == t)
                    {
                        Some(r) => {
                            if r.status != "ok" {
                                class = r.status.clone();
                            }
                            let mark = if r.status == "ok" {
                                String::new()
                            } else {
                                format!(" ({})", r.status)
                            };
                            format!(
                                "{} ± {}{mark}",
                                number(r.omega, 8),
                                number(r.omega_uncertainty, 2)
                            )
                        }
                        None => "–".into(),
                    },
                );
            }
            (class, cells)
        })
        .collect();
    page.table("table1", &headers, &rows, false);
    page.note(
        "note",
        "± one standard error of ω, from the velocity's batch-means error and the local slope dv/dω.",
    );
    page.subheading("table.csv");
    page.csv_table("table-csv", &read_text(dir, "table.csv")?, Some("status"))?;

    Ok(())
}

/// Both fits per curve and the table points against feed mass.
fn lookup_fits(page: &mut Page, law_file: &ControlLawFile) {
    page.section("fits", "The law's fits");
    let fit_rows: Vec<(String, Vec<String>)> = law_file
        .curves
        .iter()
        .map(|c| {
            (
                String::new(),
                vec![
                    c.direction.name().to_string(),
                    number(c.velocity, 4),
                    c.feed_mass.len().to_string(),
                    number(c.linear.slope, 6),
                    number(c.linear.intercept, 8),
                    number(c.linear.r_squared, 6),
                    number(c.linear.rms_residual, 3),
                ],
            )
        })
        .collect();
    page.table(
        "fits",
        &[
            "direction",
            "velocity (m/s)",
            "table points (PCHIP nodes)",
            "slope (rad/s per kg)",
            "intercept (rad/s)",
            "R²",
            "rms residual (rad/s)",
        ]
        .map(String::from),
        &fit_rows,
        false,
    );
    page.paragraph("The law evaluates the PCHIP through the table points (the paper's choice) or the least-squares line ω = intercept + slope · m.");
    let curves: Vec<Curve> = law_file
        .curves
        .iter()
        .map(|c| Curve {
            label: format!("{} m/s", number(c.velocity, 4)),
            markers: c
                .feed_mass
                .iter()
                .zip(&c.omega)
                .zip(&c.omega_uncertainty)
                .map(|((&m, &w), &u)| Marker {
                    x: m,
                    y: w,
                    err: u,
                    title: format!(
                        "m = {} kg, v = {} m/s ({}): ω_ss = {} ± {} rad/s",
                        number(m, 6),
                        number(c.velocity, 4),
                        c.direction.name(),
                        number(w, 8),
                        number(u, 2)
                    ),
                    status: None,
                })
                .collect(),
            line: true,
        })
        .collect();
    if let Some(svg) = (LineFigure {
        id: "law",
        title: "Table 1: ω_ss against feed mass per target",
        x_label: "feed mass (kg)",
        y_label: "ω_ss (rad/s)",
        curves: &curves,
        hlines: &[],
        vlines: &[],
    })
    .svg()
    {
        page.figure(
            &svg,
            "The table points with their uncertainty; hover a marker for its values.",
            None,
        );
    }
}

/// The ω surfaces over (feed mass, velocity), one per direction that has one.
fn lookup_surfaces(page: &mut Page, dir: &Path) -> anyhow::Result<()> {
    page.section("surface", "ω surfaces");
    let mut any = false;
    for side in ["right", "left"] {
        let file = format!("surface_{side}.csv");
        if !dir.join(&file).exists() {
            continue;
        }
        let rows: Vec<SurfaceRow> = read_csv(&dir.join(&file))?;
        let ms = sorted(rows.iter().map(|r| r.feed_mass).collect());
        let vs = sorted(rows.iter().map(|r| r.velocity).collect());
        let finite: Vec<f64> = rows
            .iter()
            .map(|r| r.omega)
            .filter(|w| w.is_finite())
            .collect();
        let mean = finite.iter().sum::<f64>() / finite.len().max(1) as f64;
        let cells: Vec<Vec<Cell>> = ms
            .iter()
            .map(|&m| {
                vs.iter()
                    .map(|&v| {
                        let w = rows
                            .iter()
                            .find(|r| r.feed_mass == m && r.velocity == v)
                            .map_or(f64::NAN, |r| r.omega);
                        Cell {
                            value: w - mean,
                            title: format!(
                                "m = {} kg, v = {} m/s: ω_ss = {} rad/s",
                                number(m, 6),
                                number(v, 4),
                                number(w, 8)
                            ),
                            status: None,
                        }
                    })
                    .collect()
            })
            .collect();
        if let Some(svg) = (HeatFigure {
            id: &format!("surface-{side}"),
            title: &format!(
                "ω_ss(feed mass, velocity), to the {side}; colour: ω − {mean:.3} rad/s"
            ),
            x_label: "target velocity (m/s)",
            y_label: "feed mass (kg)",
            colorbar_label: &format!("ω − {mean:.2} (rad/s)"),
            xs: &vs,
            ys: &ms,
            cells: &cells,
            contour: None,
            centre: 0.0,
            range: None,
        })
        .svg()
        {
            page.figure(
                &svg,
                &format!("From {file}; hover a cell for its ω."),
                Some(&file),
            );
            any = true;
        }
    }
    if !any {
        page.paragraph("No surface: a surface needs at least two target speeds in one direction.");
    }

    Ok(())
}

/// The figures of plots/ as written, and the list of files.
fn lookup_plots_and_files(page: &mut Page, dir: &Path) -> anyhow::Result<()> {
    page.section("plots", "Plots");
    let embedded = page
        .svg_files(dir, "plots", |n| format!("{n}, as written"))
        .context("reading plots/")?;
    page.section("files", "Files");
    let mut files: Vec<(String, String)> = vec![
        (
            "control-law.toml".into(),
            "the law: tables and both fits".into(),
        ),
        (
            "table.csv".into(),
            "Table 1 with brackets, slopes and flags".into(),
        ),
    ];
    for side in ["right", "left"] {
        let f = format!("surface_{side}.csv");
        if dir.join(&f).exists() {
            files.push((f, "ω over (feed mass, velocity)".into()));
        }
    }
    for f in embedded {
        let png = f.replace(".svg", ".png");
        files.push((f, "figure (SVG)".into()));
        if dir.join(&png).exists() {
            files.push((png, "figure (PNG)".into()));
        }
    }
    page.file_links(&files);
    Ok(())
}

fn json_number(v: &serde_json::Value, sig: usize) -> String {
    match v {
        serde_json::Value::Number(n) => number(n.as_f64().unwrap_or(f64::NAN), sig),
        serde_json::Value::Null => "–".into(),
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

pub fn render_scenario(dir: &Path) -> anyhow::Result<String> {
    let text = read_text(dir, "summary.json")?;
    let s: serde_json::Value = serde_json::from_str(&text).with_context(|| {
        format!(
            "{} is not a scenario summary",
            dir.join("summary.json").display()
        )
    })?;
    // Every key a scenario's summary has (a value may be null: NaN is written as null), so that
    // an edited or foreign summary.json is not reported as a run that went well.
    if let Some(k) = [
        "name",
        "mode",
        "duration",
        "dt",
        "steps",
        "diverged_at",
        "events",
    ]
    .into_iter()
    .find(|k| s.get(k).is_none())
    {
        anyhow::bail!(
            "{} is not a scenario summary: it has no `{k}` (edited, or written by another program)",
            dir.join("summary.json").display()
        );
    }
    let field = |k: &str| s.get(k).unwrap_or(&serde_json::Value::Null);
    let name = field("name").as_str().unwrap_or("scenario");
    let mut page = Page::new(&format!("vibromap report: scenario `{name}`"));
    if let Some(d) = field("description").as_str() {
        page.paragraph(d);
    }
    page.section("summary", "Summary");
    match field("diverged_at") {
        serde_json::Value::Null => page.note("ok", "The run finished without diverging."),
        t => page.note(
            "bad",
            &format!(
                "DIVERGED at t = {} s: the state became non-finite or ran away; try a smaller dt.",
                json_number(t, 9)
            ),
        ),
    }
    let window = json_number(field("summary_window"), 6);
    page.key_values(&[
        (
            "velocity_first_window",
            "mean feed velocity, first window",
            format!(
                "{} m/s (first {window} s)",
                json_number(field("velocity_first_window"), 5)
            ),
        ),
        (
            "velocity_last_window",
            "mean feed velocity, last window",
            format!(
                "{} m/s (last {window} s)",
                json_number(field("velocity_last_window"), 5)
            ),
        ),
        (
            "force_estimate_error_last_window",
            "mass estimate error (foundation force), last window",
            format!(
                "{} kg",
                json_number(field("force_estimate_error_last_window"), 4)
            ),
        ),
    ]);
    page.section("provenance", "Provenance");
    // Provenance shows the values as recorded (every digit), not rounded for reading.
    let kv = |key: &'static str, label: &'static str, unit: &str| {
        let v = match field(key) {
            serde_json::Value::String(s) => s.clone(),
            serde_json::Value::Null => "–".into(),
            serde_json::Value::Number(n) => match n.as_f64() {
                Some(x) if !n.is_u64() => format!("{x}"),
                _ => n.to_string(),
            },
            other => other.to_string(),
        };
        (key, label, format!("{v}{unit}"))
    };
    page.key_values(&[
        ("version", "vibromap", env!("CARGO_PKG_VERSION").to_string()),
        kv("mode", "mode", ""),
        kv("law", "control law", ""),
        kv("duration", "recorded", " s"),
        kv("warmup", "warm-up", " s"),
        kv("dt", "dt", " s"),
        kv("scheme", "scheme", ""),
        kv("contact", "contact law", ""),
        kv("drive", "drive", ""),
        kv("steps", "steps", ""),
        kv("wall_time_s", "wall time", " s"),
        kv("velocity_filter_tau", "velocity filter τ", " s"),
    ]);

    page.section("events", "Events");
    let events = field("events").as_array().cloned().unwrap_or_default();
    if events.is_empty() {
        page.paragraph("No scheduled change in this scenario.");
    } else {
        let cols = [
            ("start", "t (s)"),
            ("description", "event"),
            ("velocity_before", "v before (m/s)"),
            ("velocity_after", "v after (m/s)"),
            ("target_before", "target before"),
            ("target_after", "target after"),
            ("error_after", "error after (m/s)"),
            ("time_to_reverse", "reversed after (s)"),
            ("time_to_90pct", "90 % after (s)"),
            ("amp_x_ratio", "peak x amplitude ×"),
            ("amp_y_ratio", "peak y amplitude ×"),
        ];
        let rows: Vec<(String, Vec<String>)> = events
            .iter()
            .map(|e| {
                (
                    String::new(),
                    cols.iter()
                        .map(|(k, _)| json_number(e.get(*k).unwrap_or(&serde_json::Value::Null), 5))
                        .collect(),
                )
            })
            .collect();
        page.table("events", &cols.map(|(_, h)| h.to_string()), &rows, false);
    }
    page.subheading("summary.json");
    page.preformatted("summary-json", &text);

    page.section("plots", "Time series");
    let series: Vec<SeriesRow> = read_csv(&dir.join("series.csv"))?;
    let every = series.len().div_ceil(SERIES_MARKERS).max(1);
    let picked: Vec<&SeriesRow> = series.iter().step_by(every).collect();
    let curve = |label: &str, value: fn(&SeriesRow) -> f64| Curve {
        label: label.to_string(),
        markers: picked
            .iter()
            .map(|r| Marker {
                x: r.t,
                y: value(r),
                err: f64::NAN,
                title: format!(
                    "t = {} s: {label} {} m/s, ω_ss = {} rad/s, feed {} kg",
                    number(r.t, 6),
                    number(value(r), 4),
                    number(r.omega_cmd, 6),
                    number(r.mass_true, 4)
                ),
                status: None,
            })
            .collect(),
        line: true,
    };
    let curves = [
        curve("interval mean", |r| r.feed_velocity_interval),
        curve("filtered", |r| r.feed_velocity_avg),
    ];
    if let Some(svg) = (LineFigure {
        id: "feed-velocity",
        title: "Feed velocity",
        x_label: "t (s)",
        y_label: "feed velocity (m/s)",
        curves: &curves,
        hlines: &[0.0],
        vlines: &[],
    })
    .svg()
    {
        page.figure(
            &svg,
            &format!("One sample in {every} of series.csv; hover a marker for its values. The full-resolution figures follow."),
            None,
        );
    }
    let embedded = page
        .svg_files(dir, "plots", |n| format!("{n}, as written"))
        .context("reading plots/")?;
    if embedded.is_empty() {
        page.paragraph("No plots (the run recorded fewer than two samples).");
    }
    page.section("files", "Files");
    let mut files: Vec<(String, String)> = vec![
        ("series.csv".into(), "the recorded time series".into()),
        ("summary.json".into(), "the summary and events".into()),
    ];
    for f in embedded {
        let png = f.replace(".svg", ".png");
        files.push((f, "figure (SVG)".into()));
        if dir.join(&png).exists() {
            files.push((png, "figure (PNG)".into()));
        }
    }
    page.file_links(&files);
    Ok(page.finish())
}
