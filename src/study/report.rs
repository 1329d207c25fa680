//! `report.html` of a study's (or a merge's, or a shard's) output directory, composed from what
//! the directory holds: `manifest.json` (engine, adapter, timing, counts), `journal.json` or the
//! merged manifest's shards (sessions and their wall times), `results.csv` (the points, combined
//! as in points.csv), `study.toml` (the study file verbatim, kept by `vibromap study`) and every
//! figure in `plots/`. Written as the last step of [`crate::study::finish::write_outputs`] and again
//! by `vibromap report`; it reads only files, so both give the same bytes for the same
//! directory (nothing in it depends on when it was written).

use crate::engine::Status;
use crate::output::attractors::AttractorRow;
use crate::output::fs::write_atomic;
use crate::output::html::{number, utc, Page};
use crate::output::own::REPORT_FILE;
use crate::output::report_svg::{Cell, Curve, HeatFigure, LineFigure, Marker, Trace, REVERSAL};
use crate::output::results::PointRow;
use crate::study::figures::assemble::{RunDot, View, TABLE_MAX_ROWS};
use crate::study::figures::ensemble_plots;
use crate::study::record::journal::{fingerprint, Journal};
use crate::study::record::manifest::{Manifest, MANIFEST_FILE};
use crate::study::record::sums::{FileSum, OutputSum};
use crate::study::Study;
use crate::study::{Error, Refusal};
use anyhow::Context;
use std::path::Path;

/// The study file as given, kept verbatim beside a study's outputs for the report (the manifest
/// holds the study resolved, not its text). Not among the files `--force` clears: `vibromap
/// slurm` keeps the copy its shards run from under the same name in the directory the merge
/// writes into, and a study rewrites its own copy on every run anyway.
pub const STUDY_COPY: &str = "study.toml";

fn study_text(file: Option<&Path>) -> anyhow::Result<Vec<u8>> {
    Ok(match file {
        Some(p) => std::fs::read(p).with_context(|| format!("cannot read {}", p.display()))?,
        None => crate::study::EMBEDDED_QUICK_STUDY.as_bytes().to_vec(),
    })
}

/// Keep the study file's text (the embedded quick study when there is none) as `study.toml`
/// in `dir`, for the report to show verbatim.
pub fn keep_study_file(dir: &Path, file: Option<&Path>) -> anyhow::Result<()> {
    Ok(write_atomic(&dir.join(STUDY_COPY), &study_text(file)?)?)
}

/// Refuse to run a study into `dir` when its `study.toml` is a user's file that
/// [`keep_study_file`] would overwrite: one that differs from the study's text in a directory
/// without a study's record (a directory with a journal holds vibromap's own copy).
pub fn check_study_copy(dir: &Path, file: Option<&Path>) -> Result<(), Refusal> {
    let copy = dir.join(STUDY_COPY);
    let Ok(there) = std::fs::read(&copy) else {
        return Ok(());
    };
    let ours = [
        crate::study::record::journal::JOURNAL_FILE,
        crate::study::record::journal::JOURNAL_LOG,
    ]
    .iter()
    .any(|f| dir.join(f).exists());
    if ours || study_text(file).is_ok_and(|t| t == there) {
        return Ok(());
    }
    Err(Refusal(format!(
        "`--out`: {} is not a copy vibromap made (no study record beside it) and the study would overwrite it with its own text; move it away, or choose another --out",
        copy.display()
    )))
}

/// Write `dir/report.html` and add it to the files written and their sums (the hook of
/// `write_outputs`).
pub fn write_into(
    dir: &Path,
    files: &mut Vec<String>,
    sums: &mut Vec<OutputSum>,
) -> anyhow::Result<()> {
    sums.push(write(dir).context("writing report.html")?);
    files.push(REPORT_FILE.into());
    Ok(())
}

/// Write `dir/report.html` from the directory's files; returns its sum.
pub fn write(dir: &Path) -> anyhow::Result<OutputSum> {
    let html = render(dir)?;
    write_atomic(&dir.join(REPORT_FILE), html.as_bytes())?;
    Ok(OutputSum {
        file: REPORT_FILE.into(),
        sum: FileSum::of(html.as_bytes()),
    })
}

/// "ω_ss = 137.25 rad/s, m = 20 kg: v = −0.056 ± 0.001 m/s, 2 replicas, ok": what a point's
/// tooltip and its row in the attention list say.
pub fn point_title(p: &PointRow, with_e: bool) -> String {
    point_title_in(p, with_e, &[])
}

/// [`point_title`] with the point's design values first ("eliminators.k_f2 = 300000, ω_ss = …")
/// for a study with design axes (`keys`, in the order of `p.design`).
pub fn point_title_in(p: &PointRow, with_e: bool, keys: &[String]) -> String {
    let design: String = keys
        .iter()
        .zip(&p.design)
        .map(|(k, v)| format!("{k} = {}, ", number(*v, 8)))
        .collect();
    let e = if with_e {
        format!(", e = {} m", number(p.eccentricity, 6))
    } else {
        String::new()
    };
    let v = if p.velocity_mean.is_finite() {
        format!(
            "v = {} ± {} m/s",
            number(p.velocity_mean, 4),
            number(p.velocity_stderr, 2)
        )
    } else {
        "no velocity".to_string()
    };
    format!(
        "{design}ω_ss = {} rad/s, m = {} kg{e}: {v}, {} replica{}, {}",
        number(p.omega_ss, 8),
        number(p.feed_mass, 6),
        p.replicas,
        if p.replicas == 1 { "" } else { "s" },
        p.status.name()
    )
}

fn class_of(s: Status) -> &'static str {
    match s {
        Status::Ok => "ok",
        Status::Unsettled => "warn",
        Status::Diverged => "bad",
    }
}

/// The most bytes of plots/ SVG the page inlines (in name order); the rest are linked. With the
/// bounded view's interactive figures and tables this keeps the page under 10 MB at any size.
const PLOTS_BUDGET: usize = 4_000_000;

/// The page of `dir`; errors name the file that is missing or unreadable.
pub fn render(dir: &Path) -> anyhow::Result<String> {
    let m = Manifest::load(dir)
        .map_err(anyhow::Error::msg)?
        .with_context(|| format!("{} has no {MANIFEST_FILE}", dir.display()))?;
    let journal = Journal::load(dir).map_err(anyhow::Error::msg)?;
    // Read one row at a time: the page draws a bounded view of a map of any size.
    let view = View::of_results(&dir.join("results.csv"), &m.study)?;
    let study = &m.study;
    let what = match (&m.shard, m.shards.is_empty()) {
        (Some(s), _) => format!("shard {s} of study `{}`", study.name),
        (None, false) => format!(
            "study `{}`, merged from {} shards",
            study.name,
            m.shards.len()
        ),
        (None, true) => format!("study `{}`", study.name),
    };
    let mut page = Page::new(&format!("vibromap report: {what}"));
    if !study.description.is_empty() {
        page.paragraph(&study.description);
    }

    summary_section(&mut page, &m, &view);
    provenance_section(&mut page, dir, &m, journal.as_ref());
    let (embedded, linked) = figures_section(&mut page, dir, &view)?;
    if view.study.ensemble.is_some() {
        attractors_section(&mut page, &view)?;
    }
    points_section(&mut page, &view)?;
    files_section(&mut page, dir, &m, &embedded, &linked);
    Ok(page.finish())
}

/// How the run ended: the status counts, and the unsettled and diverged points.
fn summary_section(page: &mut Page, m: &Manifest, view: &View) {
    let study = &m.study;
    page.section("summary", "Summary");
    let worst = view.worst;
    let counts: Vec<String> = m
        .status_counts
        .iter()
        .map(|(k, v)| format!("{v} {k}"))
        .collect();
    page.note(
        class_of(worst),
        &format!(
            "Finished: {} instances ({}), {} points with replicas combined.",
            m.instances,
            counts.join(", "),
            view.points_total
        ),
    );
    page.raw(&status_table(m));
    let attention = &view.attention;
    page.subheading("Unsettled and diverged points");
    if attention.is_empty() {
        page.paragraph("None: every point settled and none diverged.");
    } else {
        let with_e = study.eccentricity.len() > 1;
        let rows: Vec<(String, Vec<String>)> = attention
            .iter()
            .map(|p| {
                (
                    p.status.name().to_string(),
                    vec![
                        p.status.name().to_string(),
                        point_title_in(p, with_e, study.design_keys()),
                    ],
                )
            })
            .collect();
        page.table(
            "attention",
            &["status".into(), "point".into()],
            &rows,
            false,
        );
        if view.attention_total > attention.len() {
            page.note(
                "note",
                &format!(
                    "The first {} of {} such points; points.csv has them all (its `status` column).",
                    attention.len(),
                    view.attention_total
                ),
            );
        }
    }
}

/// The version, engine and sessions, and the study file (verbatim where it matches the run).
fn provenance_section(page: &mut Page, dir: &Path, m: &Manifest, journal: Option<&Journal>) {
    let study = &m.study;
    page.section("provenance", "Provenance");
    page.key_values(&provenance(m, journal));
    page.subheading("Sessions");
    page.raw(&sessions_table(m, journal));
    page.subheading("Study file");
    match std::fs::read_to_string(dir.join(STUDY_COPY)) {
        Ok(text) if matches_study(&text, study) => {
            page.note(
                "note",
                &format!("{STUDY_COPY}, verbatim as given to vibromap study:"),
            );
            page.preformatted("study-file", &text);
        }
        other => {
            page.note(
                "note",
                &match other {
                    Ok(_) => format!("{STUDY_COPY} does not describe this run's study (edited since?), so the study is shown as the manifest records it, every default resolved:"),
                    Err(_) => format!("no {STUDY_COPY} in this directory (a merge, or a run of an older vibromap), so the study is shown as the manifest records it, every default resolved:"),
                },
            );
            page.preformatted(
                "study-file",
                &toml::to_string(study).unwrap_or_else(|e| format!("(cannot show: {e})")),
            );
        }
    }
}

/// The cells of a heat map over (ω, feed mass): each point's value and title from `of`, a
/// grey cell for a grid point this directory does not hold.
fn grid_cells<'a>(
    study: &Study,
    find: impl Fn(f64, f64) -> Option<&'a PointRow>,
    of: impl Fn(&PointRow) -> (f64, String),
) -> Vec<Vec<Cell>> {
    study
        .feed_mass
        .iter()
        .map(|&mass| {
            study
                .omega
                .iter()
                .map(|&w| match find(w, mass) {
                    Some(p) => {
                        let (value, title) = of(p);
                        Cell {
                            value,
                            title,
                            status: Some(p.status),
                        }
                    }
                    None => Cell {
                        value: f64::NAN,
                        title: format!(
                            "ω_ss = {} rad/s, m = {} kg: not in this directory",
                            number(w, 8),
                            number(mass, 6)
                        ),
                        status: None,
                    },
                })
                .collect()
        })
        .collect()
}

/// How the protocol averages, in words: the fixed window, or the cells and the target.
fn averaging_description(t: &crate::engine::Timing) -> String {
    let a = &t.averaging;
    if a.is_fixed_flat() {
        return format!("over t_average = {} s", t.t_average);
    }
    let cells = format!("{} cells of {} rotor turns", a.window.name(), a.cell_turns);
    if !a.has_target() {
        return format!("over t_average = {} s in {cells}", t.t_average);
    }
    let target = match (a.tolerance > 0.0, a.rel_tolerance > 0.0) {
        (true, true) => format!("{} m/s or {} of |v|", a.tolerance, a.rel_tolerance),
        (true, false) => format!("{} m/s", a.tolerance),
        _ => format!("{} of |v|", a.rel_tolerance),
    };
    format!(
        "in {cells} until the calibrated error of velocity_mean is {target}, from t_average_min = {} s to t_average = {} s (average_time and average_target_met in results.csv)",
        a.t_min, t.t_average
    )
}

/// The interactive map and the figures of plots/ (inlined within the page's budget); returns
/// the figures embedded and those only linked.
fn figures_section(
    page: &mut Page,
    dir: &Path,
    view: &View,
) -> anyhow::Result<(Vec<String>, Vec<String>)> {
    page.section("figures", "Map (hover a point for its values)");
    if let Some(note) = view.thinning_note() {
        page.note("note", &note);
    }
    interactive_figures(page, &view.study, &view.points);

    page.section("plots", "Plots");
    let (embedded, linked) = page
        .svg_files_within(dir, "plots", |n| format!("{n}, as written"), PLOTS_BUDGET)
        .context("reading plots/")?;
    if embedded.is_empty() && linked.is_empty() {
        page.paragraph("This run wrote no plots (a shard, or a single ω).");
    }
    if !linked.is_empty() {
        page.note(
            "note",
            &format!(
                "{} more figures are not inlined, to keep this page under 10 MB; they are linked under Files.",
                linked.len()
            ),
        );
    }

    Ok((embedded, linked))
}

/// The most runs the Attractors section draws as hover markers, over all its figures: with
/// their titles about 250 bytes each, this keeps the section within 3 MB of the page's 10.
const RUN_DOTS_MAX: usize = 12_000;

/// "ω_ss = 139.5 rad/s, m = 10 kg: direction certainty 0.9375 (95 %: 0.717–0.989), 2
/// attractors, 16 runs, ok": a certainty cell's tooltip.
fn certainty_title(p: &PointRow, with_e: bool) -> String {
    let e = if with_e {
        format!(", e = {} m", number(p.eccentricity, 6))
    } else {
        String::new()
    };
    let what = match p.ensemble {
        Some(c) => format!(
            "direction certainty {} (95 %: {}–{}), {} attractor{}",
            number(c.direction_certainty, 4),
            number(c.direction_certainty_low, 3),
            number(c.direction_certainty_high, 3),
            c.attractors,
            if c.attractors == 1 { "" } else { "s" }
        ),
        None => "no attractors".to_string(),
    };
    format!(
        "ω_ss = {} rad/s, m = {} kg{e}: {what}, {} runs, {}",
        number(p.omega_ss, 8),
        number(p.feed_mass, 6),
        p.replicas,
        p.status.name()
    )
}

/// "run 3 at ω_ss = 139.5 rad/s: v = 0.1234 m/s, main attractor (0), branch 4, ok": a run dot's
/// tooltip; `branch` is its attractor's.
fn run_title(r: &RunDot, branch: Option<u32>) -> String {
    let v = if r.velocity.is_finite() {
        format!("v = {} m/s", number(r.velocity, 4))
    } else {
        "no velocity".to_string()
    };
    let attractor = match r.attractor {
        Some(a) => format!(
            "{} ({a})",
            ensemble_plots::CLASSES[ensemble_plots::class_of(a)].trim_end_matches('s')
        ),
        None => "in no attractor".to_string(),
    };
    let branch = branch.map_or(String::new(), |b| format!(", branch {b}"));
    format!(
        "run {} at ω_ss = {} rad/s: {v}, {attractor}{branch}, {}",
        r.replica,
        number(r.omega_ss, 8),
        r.status.name()
    )
}

/// "branch 4: ω_ss 139.5–141 rad/s, 7 points": a branch line's tooltip.
fn branch_title(b: &ensemble_plots::BranchLine) -> String {
    let (first, last) = (b.points[0].0, b.points[b.points.len() - 1].0);
    format!(
        "branch {}: ω_ss {}–{} rad/s, {} points",
        b.branch,
        number(first, 8),
        number(last, 8),
        b.points.len()
    )
}

/// An ensemble's attractors: the direction certainty over (ω, feed mass), every run's velocity
/// coloured by its attractor, and the first rows of the attractors table.
fn attractors_section(page: &mut Page, view: &View) -> anyhow::Result<()> {
    let study = &view.study;
    let with_e = study.eccentricity.len() > 1;
    page.section("attractors", "Attractors");
    page.note(
        "note",
        "Each point's runs grouped into attractors by their velocities and their own uncertainties (attractors.csv; 0 is the main attractor, the one most runs reach).",
    );
    for (k, &e) in study.eccentricity.iter().enumerate() {
        let cells = grid_cells(
            study,
            |w, m| ensemble_plots::point_at(&view.points, w, m, e),
            |p| {
                (
                    p.ensemble.map_or(f64::NAN, |c| c.direction_certainty),
                    certainty_title(p, with_e),
                )
            },
        );
        let level = format!(
            "direction certainty = {} (less inside: some runs convey the other way)",
            ensemble_plots::CERTAIN_AT
        );
        if let Some(svg) = (HeatFigure {
            id: &format!("certainty-{k}"),
            title: &format!("Direction certainty over (ω, feed mass), e = {e} m"),
            x_label: "ω_ss (rad/s)",
            y_label: "feed mass (kg)",
            colorbar_label: "share of runs conveying the majority's way",
            xs: &study.omega,
            ys: &study.feed_mass,
            cells: &cells,
            contour: Some(&level),
            centre: ensemble_plots::CERTAIN_AT,
            range: Some(ensemble_plots::CERTAINTY_RANGE),
        })
        .svg()
        .filter(|_| cells.iter().flatten().any(|c| c.value.is_finite()))
        {
            page.figure(
                &svg,
                &format!(
                    "The share of each point's runs that convey in the majority's direction; blue below {}, the black line encloses them. Hover a cell for its certainty, its 95 % Wilson interval and its attractors.",
                    ensemble_plots::CERTAIN_AT
                ),
                None,
            );
        }
    }
    let mut drawn = 0usize;
    let mut left_out = 0usize;
    for (k, &e) in study.eccentricity.iter().enumerate() {
        for (j, &mass) in study.feed_mass.iter().enumerate() {
            let here: Vec<&RunDot> = view
                .runs
                .iter()
                .filter(|r| r.feed_mass == mass && r.eccentricity == e)
                .collect();
            if here.is_empty() {
                continue;
            }
            if drawn + here.len() > RUN_DOTS_MAX {
                left_out += 1;
                continue;
            }
            // The runs look their attractors up among this figure's only, not the whole view's.
            let local: Vec<AttractorRow> = view
                .attractors
                .iter()
                .filter(|a| a.feed_mass == mass && a.eccentricity == e)
                .cloned()
                .collect();
            let marker = |r: &&RunDot| Marker {
                x: r.omega_ss,
                y: r.velocity,
                err: f64::NAN,
                title: run_title(r, ensemble_plots::branch_of(&local, r)),
                status: Some(r.status),
            };
            let mut curves: Vec<Curve> = ensemble_plots::CLASSES
                .iter()
                .enumerate()
                .map(|(c, label)| Curve {
                    label: label.to_string(),
                    markers: here
                        .iter()
                        .filter(|r| {
                            r.attractor
                                .is_some_and(|a| ensemble_plots::class_of(a) == c)
                        })
                        .map(marker)
                        .collect(),
                    line: false,
                })
                .collect();
            curves.push(Curve {
                label: "diverged".into(),
                markers: here
                    .iter()
                    .filter(|r| r.attractor.is_none())
                    .map(marker)
                    .collect(),
                line: false,
            });
            // Attractor ids are dense (no second without a main), so dropping the empty classes
            // keeps the colours of the others.
            curves.retain(|c| !c.markers.is_empty());
            let e_part = if with_e {
                format!(", e = {e} m")
            } else {
                String::new()
            };
            let traces: Vec<Trace> = ensemble_plots::branch_lines(&view.attractors, mass, e)
                .into_iter()
                .map(|b| Trace {
                    label: format!("b{}", b.branch),
                    title: branch_title(&b),
                    points: b.points,
                })
                .collect();
            if let Some(svg) = (LineFigure {
                id: &format!("runs-{k}-{j}"),
                title: &format!(
                    "Every run's velocity by attractor, {} kg{e_part}",
                    number(mass, 6)
                ),
                x_label: "ω_ss (rad/s)",
                y_label: "transport velocity (m/s)",
                curves: &curves,
                hlines: &[0.0],
                vlines: &[],
            })
            .svg_with(&traces, "branch")
            {
                page.figure(
                    &svg,
                    "One marker per run, coloured by its point's attractor that holds it; a grey line (bN) joins the mean velocities of branch N's attractors along ω (attractors.csv's branch). Hover a marker for the run, its velocity, its attractor, its branch and its status; hover a line for its branch.",
                    None,
                );
                drawn += here.len();
            }
        }
    }
    if left_out > 0 {
        page.note(
            "note",
            &format!(
                "{left_out} more figures of runs are left out to keep this page small (at most {RUN_DOTS_MAX} runs are drawn); plots/runs_by_attractor_m… and results.csv have them."
            ),
        );
    }
    page.subheading("Attractors table");
    let shown = &view.attractors[..view.attractors.len().min(TABLE_MAX_ROWS)];
    if view.attractors.len() > shown.len() {
        page.note(
            "note",
            &format!(
                "The first {} of the {} attractors of the points drawn, in grid order; attractors.csv has every point's.",
                shown.len(),
                view.attractors.len()
            ),
        );
    }
    let csv = crate::output::results::attractors_csv(study.design_keys(), shown)?;
    page.csv_table("attractors-table", &String::from_utf8_lossy(&csv), None)?;
    Ok(())
}

/// The points table (the first of them, replicas combined).
fn points_section(page: &mut Page, view: &View) -> anyhow::Result<()> {
    let study = &view.study;
    page.section("points", "Points");
    page.note(
        "note",
        "Replicas combined (as points.csv); click a column to sort. Rows: yellow unsettled, red diverged.",
    );
    if view.points_total > view.table.len() {
        page.note(
            "note",
            &format!(
                "The first {} of {} points, in grid order; points.csv has them all.",
                view.table.len(),
                view.points_total
            ),
        );
    }
    let csv = crate::output::results::points_csv(study.design_keys(), &view.table)?;
    page.csv_table(
        "points-table",
        &String::from_utf8_lossy(&csv),
        Some("status"),
    )?;

    Ok(())
}

/// The list of the directory's files, by what the directory is.
fn files_section(
    page: &mut Page,
    dir: &Path,
    m: &Manifest,
    embedded: &[String],
    linked: &[String],
) {
    page.section("files", "Files");
    let mut files: Vec<(String, String)> = Vec::new();
    let mut add = |f: &str, what: &str, always: bool| {
        if always || dir.join(f).exists() {
            files.push((f.to_string(), what.to_string()));
        }
    };
    add("results.csv", "one row per instance (replica)", false);
    add("points.csv", "one row per point, replicas combined", false);
    add(
        "designs.csv",
        "design metrics per design point: bands, reversal, margin to the resonance",
        false,
    );
    add(
        "designs_by_mass.csv",
        "the design metrics per design point and feed mass",
        false,
    );
    add(MANIFEST_FILE, "how the rows came to be", false);
    // By what the directory is, not by what is on disk yet: a merge writes merge.json after
    // this page, and `vibromap report` must give the same page later.
    if m.shards.is_empty() {
        add("journal.json", "chunks and checksums", true);
    } else {
        add("merge.json", "the merge's shards and checksums", true);
    }
    add(STUDY_COPY, "the study file as given", false);
    for f in embedded.iter().chain(linked) {
        add(f, "figure (SVG)", false);
        add(&f.replace(".svg", ".png"), "figure (PNG)", false);
    }
    page.file_links(&files);
}

/// Whether a study file's text resolves to `study` (the backend and precisions aside: a command
/// line may override them).
fn matches_study(text: &str, study: &Study) -> bool {
    Study::from_toml_str(text, &study.name)
        .map(|s| fingerprint(&s) == fingerprint(study))
        .unwrap_or(false)
}

fn status_table(m: &Manifest) -> String {
    let mut out = String::from("<table class=\"kv\" id=\"status-counts\">");
    for s in [Status::Ok, Status::Unsettled, Status::Diverged] {
        let n = m.status_counts.get(s.name()).copied().unwrap_or(0);
        out.push_str(&format!(
            "<tr data-status=\"{}\"><th>{}</th><td>{n}</td></tr>",
            s.name(),
            s.name()
        ));
    }
    out.push_str("</table>");
    out
}

fn provenance(m: &Manifest, j: Option<&Journal>) -> Vec<(&'static str, &'static str, String)> {
    let s = &m.study;
    let t = &s.timing;
    let mut rows = vec![
        (
            "version",
            "vibromap",
            format!(
                "{} {} (this page: {})",
                m.program,
                m.version,
                env!("CARGO_PKG_VERSION")
            ),
        ),
        ("study", "study", s.name.clone()),
        ("engine", "engine", m.engine.backend.clone()),
        ("adapter", "adapter", m.engine.adapter.clone()),
        (
            "precision",
            "precision",
            m.engine.precision.name().to_string(),
        ),
    ];
    if let Some(r) = &m.engine.fallback_reason {
        rows.push(("fallback", "fallback reason", r.clone()));
    }
    if let Some(a) = &m.adapter {
        rows.push((
            "gpu",
            "GPU adapter",
            format!(
                "{} ({}, {}, {})",
                a.name, a.device_type, a.driver, a.backend
            ),
        ));
    }
    rows.extend([
        (
            "requested",
            "requested",
            format!(
                "backend {:?}, GPU precision {}, CPU precision {}",
                s.backend,
                s.precision.name(),
                s.cpu_precision.name()
            )
            .to_lowercase(),
        ),
        ("scheme", "scheme", t.scheme.name().to_string()),
        ("dt", "dt", format!("{} s", t.dt)),
        (
            "protocol",
            "protocol",
            format!(
                "start {}, settle up to t_settle = {} s ({}), then average {}; {} replica{} per point",
                t.start.name(),
                t.t_settle,
                if t.settle_window > 0.0 {
                    format!("steady-state windows of {} s", t.settle_window)
                } else {
                    "fixed".to_string()
                },
                averaging_description(t),
                s.replicas,
                if s.replicas == 1 { "" } else { "s" }
            ),
        ),
        (
            "model",
            "model",
            format!(
                "contact {}, drive {}, feed {} columns × {} layers",
                s.params.feed.contact.name(),
                s.params.motor.drive.name(),
                s.params.feed.columns,
                s.params.feed.layers
            ),
        ),
        (
            "grid",
            "grid",
            format!(
                "{} ω_ss ({} – {} rad/s) × {} feed mass{} × {} eccentricit{} × {} replica{} = {} instances",
                s.omega.len(),
                number(s.omega.iter().cloned().fold(f64::INFINITY, f64::min), 8),
                number(s.omega.iter().cloned().fold(f64::NEG_INFINITY, f64::max), 8),
                s.feed_mass.len(),
                if s.feed_mass.len() == 1 { "" } else { "es" },
                s.eccentricity.len(),
                if s.eccentricity.len() == 1 { "y" } else { "ies" },
                s.replicas,
                if s.replicas == 1 { "" } else { "s" },
                s.len()
            ),
        ),
        ("wall_time", "compute time", format!("{:.1} s (summed over chunks and shards)", m.wall_time_s)),
        ("instance_steps", "instance-steps", m.instance_steps.to_string()),
        (
            "steps_per_s",
            "instance-steps/s",
            format!("{:.4e}", m.instance_steps_per_s),
        ),
    ]);
    if let Some(sh) = &m.shard {
        rows.push(("shard", "shard", sh.to_string()));
    }
    if let Some(j) = j {
        rows.push(("fingerprint", "study fingerprint", j.fingerprint.clone()));
    }
    rows
}

/// One row per session: when it started, its engine, the chunks it computed and their wall time
/// (from the journal; a merge lists each shard's sessions under the shard).
fn sessions_table(m: &Manifest, j: Option<&Journal>) -> String {
    let mut page = Page::new("");
    let headers: Vec<String> = [
        "shard",
        "session",
        "started",
        "engine",
        "adapter",
        "precision",
        "chunks",
        "instances",
        "wall time (s)",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let mut rows = Vec::new();
    let engine = |e: &crate::study::compute::run::EngineInfo| {
        (
            e.backend.clone(),
            e.adapter.clone(),
            e.precision.name().to_string(),
        )
    };
    if let Some(j) = j {
        for (k, s) in j.sessions.iter().enumerate() {
            let mine: Vec<_> = j.chunks.iter().filter(|c| c.session == k).collect();
            let (b, a, p) = engine(&s.engine);
            rows.push((
                String::new(),
                vec![
                    m.shard.map(|s| s.to_string()).unwrap_or("–".into()),
                    (k + 1).to_string(),
                    utc(s.started_unix_s),
                    b,
                    a,
                    p,
                    mine.len().to_string(),
                    mine.iter().map(|c| c.count).sum::<usize>().to_string(),
                    format!("{:.2}", mine.iter().map(|c| c.wall_s).sum::<f64>()),
                ],
            ));
        }
    } else {
        for sh in &m.shards {
            for (k, s) in sh.sessions.iter().enumerate() {
                let (b, a, p) = engine(&s.engine);
                rows.push((
                    String::new(),
                    vec![
                        format!("{} ({})", sh.shard, sh.dir),
                        (k + 1).to_string(),
                        utc(s.started_unix_s),
                        b,
                        a,
                        p,
                        "–".into(),
                        if k == 0 {
                            sh.instances.to_string()
                        } else {
                            "–".into()
                        },
                        if k == 0 {
                            format!("{:.2}", sh.wall_time_s)
                        } else {
                            "–".into()
                        },
                    ],
                ));
            }
        }
        if rows.is_empty() {
            for (k, s) in m.sessions.iter().enumerate() {
                let (b, a, p) = engine(&s.engine);
                rows.push((
                    String::new(),
                    vec![
                        "–".into(),
                        (k + 1).to_string(),
                        utc(s.started_unix_s),
                        b,
                        a,
                        p,
                        "–".into(),
                        "–".into(),
                        "–".into(),
                    ],
                ));
            }
        }
    }
    page.table("sessions", &headers, &rows, false);
    let html = page.finish();
    // Only the table: the page around it is a throwaway.
    let start = html.find("<div class=\"scroll\">").unwrap_or(0);
    let end = html
        .rfind("</div>")
        .map_or(html.len(), |i| i + "</div>".len());
    html[start..end].to_string()
}

/// The heat map of velocity over (ω, feed mass) and velocity against ω per feed mass, for each
/// eccentricity, drawn so that every point carries its tooltip and its status mark.
fn interactive_figures(page: &mut Page, study: &Study, points: &[PointRow]) {
    if !study.design.is_empty() {
        return design_figures(page, study, points);
    }
    let with_e = study.eccentricity.len() > 1;
    // By the axis values' bits: a lookup per cell, not a scan of every point.
    let by_key: std::collections::HashMap<(u64, u64, u64), &PointRow> = points
        .iter()
        .rev()
        .map(|p| {
            (
                (
                    p.omega_ss.to_bits(),
                    p.feed_mass.to_bits(),
                    p.eccentricity.to_bits(),
                ),
                p,
            )
        })
        .collect();
    let find = |w: f64, mass: f64, e: f64| {
        by_key
            .get(&(w.to_bits(), mass.to_bits(), e.to_bits()))
            .copied()
    };
    let lo = study.omega.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = study
        .omega
        .iter()
        .cloned()
        .fold(f64::NEG_INFINITY, f64::max);
    let vlines: Vec<(f64, String)> = crate::study::figures::plots::frequency_markers(study, lo, hi)
        .into_iter()
        .map(|v| (v.x, v.label))
        .collect();
    let mut drawn = false;
    for (k, &e) in study.eccentricity.iter().enumerate() {
        if study.feed_mass.len() > 1 && study.omega.len() > 1 {
            let cells = grid_cells(
                study,
                |w, mass| find(w, mass, e),
                |p| (p.velocity_mean, point_title(p, with_e)),
            );
            if let Some(svg) = (HeatFigure {
                id: &format!("map-{k}"),
                title: &format!("Transport velocity over (ω, feed mass), e = {e} m"),
                x_label: "ω_ss (rad/s)",
                y_label: "feed mass (kg)",
                colorbar_label: "velocity (m/s)",
                xs: &study.omega,
                ys: &study.feed_mass,
                cells: &cells,
                contour: REVERSAL,
                centre: 0.0,
                range: None,
            })
            .svg()
            {
                page.figure(
                    &svg,
                    "Velocity map; the black line is v = 0 (the direction change). Hover a cell for its point.",
                    None,
                );
                drawn = true;
            }
            // The effort map: what each point cost (settling + averaging over its runs), so that
            // where a precision target or the settling detector spent its time shows.
            let effort = grid_cells(
                study,
                |w, mass| find(w, mass, e),
                |p| {
                    (
                        p.instance_time,
                        format!(
                            "ω_ss = {} rad/s, m = {} kg: {} s integrated over {} run(s)",
                            number(p.omega_ss, 8),
                            number(p.feed_mass, 6),
                            number(p.instance_time, 4),
                            p.replicas
                        ),
                    )
                },
            );
            let recorded = effort.iter().flatten().any(|c| c.value > 0.0);
            if let Some(svg) = (HeatFigure {
                id: &format!("effort-{k}"),
                title: &format!("Effort: time integrated per point (settle + average), e = {e} m"),
                x_label: "ω_ss (rad/s)",
                y_label: "feed mass (kg)",
                colorbar_label: "instance time (s)",
                xs: &study.omega,
                ys: &study.feed_mass,
                cells: &effort,
                contour: None,
                centre: 0.0,
                range: None,
            })
            .svg()
            .filter(|_| recorded)
            {
                page.figure(
                    &svg,
                    "Effort map: seconds of model time integrated per point, settling plus averaging, summed over its runs (points.csv's instance_time). Hover a cell for its point.",
                    None,
                );
            }
        }
        let curves: Vec<Curve> = study
            .feed_mass
            .iter()
            .map(|&mass| Curve {
                label: format!("{} kg", number(mass, 6)),
                markers: study
                    .omega
                    .iter()
                    .filter_map(|&w| find(w, mass, e))
                    .map(|p| Marker {
                        x: p.omega_ss,
                        y: p.velocity_mean,
                        err: p.velocity_stderr,
                        title: point_title(p, with_e),
                        status: Some(p.status),
                    })
                    .collect(),
                line: true,
            })
            .collect();
        if let Some(svg) = (LineFigure {
            id: &format!("velocity-{k}"),
            title: &format!("Transport velocity against ω_ss, e = {e} m"),
            x_label: "ω_ss (rad/s)",
            y_label: "transport velocity (m/s)",
            curves: &curves,
            hlines: &[0.0],
            vlines: &vlines,
        })
        .svg()
        {
            page.figure(
                &svg,
                "Velocity against ω_ss per feed mass, batch-means error bars; dashed: natural and tuned frequencies. Hover a marker for its point.",
                None,
            );
            drawn = true;
        }
    }
    if !drawn {
        page.paragraph("No point to draw.");
    }
}

/// The most design points the page draws as curves of one figure; the rest are in the table.
const MAX_DESIGN_CURVES: usize = 12;

/// A design study's map: per feed mass (and eccentricity) the velocity against ω with one curve
/// per design point, each marker titled with its design values.
fn design_figures(page: &mut Page, study: &Study, points: &[PointRow]) {
    let with_e = study.eccentricity.len() > 1;
    let keys = study.design_keys();
    let shown = study.design.len().min(MAX_DESIGN_CURVES);
    let mut drawn = false;
    for (k, &e) in study.eccentricity.iter().enumerate() {
        for (j, &mass) in study.feed_mass.iter().enumerate() {
            let curves: Vec<Curve> = (0..shown)
                .map(|d| {
                    let values = study.design.point(d);
                    Curve {
                        label: study.design.describe(d),
                        markers: points
                            .iter()
                            .filter(|p| {
                                p.feed_mass == mass && p.eccentricity == e && p.design == values
                            })
                            .map(|p| Marker {
                                x: p.omega_ss,
                                y: p.velocity_mean,
                                err: p.velocity_stderr,
                                title: point_title_in(p, with_e, keys),
                                status: Some(p.status),
                            })
                            .collect(),
                        line: true,
                    }
                })
                .collect();
            let e_part = if with_e {
                format!(", e = {e} m")
            } else {
                String::new()
            };
            if let Some(svg) = (LineFigure {
                id: &format!("design-velocity-{k}-{j}"),
                title: &format!(
                    "Transport velocity against ω_ss per design point, {} kg{e_part}",
                    number(mass, 6)
                ),
                x_label: "ω_ss (rad/s)",
                y_label: "transport velocity (m/s)",
                curves: &curves,
                hlines: &[0.0],
                vlines: &[],
            })
            .svg()
            {
                let more = study.design.len() - shown;
                let note = if more > 0 {
                    format!("One curve per design point (the first {shown}; {more} more in the points table and designs.csv). Hover a marker for its point.")
                } else {
                    "One curve per design point. Hover a marker for its point.".to_string()
                };
                page.figure(&svg, &note, None);
                drawn = true;
            }
        }
    }
    if !drawn {
        page.paragraph("No point to draw.");
    }
}

/// `vibromap report DIR` for a study, shard or merge directory: hold the directory's lock,
/// verify every file its journal (or merge.json) vouches for — all but the report itself, which
/// is what is being replaced — write report.html from the verified files and record its sum
/// where the directory keeps its sums, so a later `--resume` or `lookup` verifies it too.
pub fn regenerate(dir: &Path) -> Result<OutputSum, Error> {
    use crate::study::record::journal::JOURNAL_FILE;
    use crate::study::record::merge_record::{MergeRecord, MERGE_FILE};
    use crate::study::record::sums::Damage;
    let shown = dir.display();
    let refused = |m: String| Error::Refusal(Refusal(m));
    let _lock = crate::study::record::lock::lock_directory(dir)
        .map_err(|r| refused(r.0.replacen("`--out`", "`DIR`", 1)))?;
    let first_damage = |damage: Vec<Damage>| {
        crate::study::record::sums::damage_but_the_page(damage)
            .into_iter()
            .next()
    };
    let record = |outputs: &mut Vec<OutputSum>, sum: &OutputSum| -> bool {
        match outputs.iter_mut().find(|o| o.file == REPORT_FILE) {
            Some(o) if o == sum => false,
            Some(o) => {
                *o = sum.clone();
                true
            }
            None => {
                outputs.push(sum.clone());
                true
            }
        }
    };
    match Journal::load(dir) {
        Err(e) => Err(refused(format!(
            "`DIR`: {e}, so the outputs cannot be verified; repair the study with `vibromap study STUDY --out {shown} --resume --repair`"
        ))),
        Ok(Some(mut j)) => {
            let shard = j.shard.map(|s| format!(" --shard {s}")).unwrap_or_default();
            if j.results.is_none() {
                return Err(refused(format!(
                    "`DIR`: {shown} holds an unfinished study ({} of {} instances done); finish it with `vibromap study STUDY --out {shown}{shard} --resume`, which writes the report",
                    j.instances_done(),
                    j.instances
                )));
            }
            if let Some(d) = first_damage(j.verify(dir)) {
                return Err(refused(format!(
                    "`DIR`: {shown}/{} ({}) does not match the study's {JOURNAL_FILE}, so no report is made from it; repair it with `vibromap study STUDY --out {shown}{shard} --resume --repair`",
                    d.file, d.what
                )));
            }
            let sum = write(dir).map_err(Error::Failure)?;
            if record(&mut j.outputs, &sum) {
                j.save(dir).map_err(Error::Failure)?;
            }
            Ok(sum)
        }
        Ok(None) => match MergeRecord::load(dir) {
            Err(e) => Err(refused(format!(
                "`DIR`: {e}, so the outputs cannot be verified; merge the shards again with `vibromap merge SHARDS… --out {shown} --force`"
            ))),
            Ok(Some(mut r)) => {
                if let Some(d) = first_damage(r.verify(dir)) {
                    return Err(refused(format!(
                        "`DIR`: {shown}/{} ({}) does not match {MERGE_FILE}, so no report is made from it; merge the shards again with `vibromap merge SHARDS… --out {shown} --force`",
                        d.file, d.what
                    )));
                }
                let sum = write(dir).map_err(Error::Failure)?;
                if record(&mut r.outputs, &sum) {
                    r.save(dir).map_err(Error::Failure)?;
                }
                Ok(sum)
            }
            Ok(None) => Err(refused(format!(
                "`DIR`: {shown} holds a {MANIFEST_FILE} but neither {JOURNAL_FILE} nor {MERGE_FILE}, so its files cannot be verified; if it is a merge (killed before its record), merge the shards again with `vibromap merge SHARDS… --out {shown}`, else run the study again with `vibromap study STUDY --out {shown} --force`"
            ))),
        },
    }
}
