//! Another figure of a finished study without running it again (`vibromap plot`): any column of
//! points.csv, designs.csv or designs_by_mass.csv against any other. When `y` is one of the
//! table's axes the figure is a heat map of `z` over (x, y) — for the velocity with its zero
//! contour (the reversal) and the band threshold's level sets; otherwise a line plot with one
//! series per combination of the axes left free. Axes not on the figure must be fixed by
//! `--where` (a heat map) or become series (a line plot).

use crate::output::plot::{HeatMap, LinePlot, Series, SeriesStyle};
use crate::output::table::{Condition, Table};
use crate::study::figures::designs;
use crate::study::Refusal;
use crate::study::{Sampling, Study};
use std::path::{Path, PathBuf};

/// The figures `vibromap plot DIR` writes (`Y_vs_X….svg` / `.png`, into `DIR/slices` by
/// default).
pub static OUTPUTS: crate::output::own::Owned = crate::output::own::Owned {
    files: |n| (n.ends_with(".svg") || n.ends_with(".png")) && n.contains("_vs_"),
    dirs: crate::output::own::no_dirs,
};

/// Which table of the study directory a figure reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    Points,
    Designs,
    DesignsByMass,
}

impl Source {
    pub fn file(self) -> &'static str {
        match self {
            Source::Points => "points.csv",
            Source::Designs => "designs.csv",
            Source::DesignsByMass => "designs_by_mass.csv",
        }
    }

    /// The columns of this table that say where a row is (the rest are what was measured).
    pub fn axes(self, study: &Study) -> Vec<String> {
        let mut out: Vec<String> = match self {
            Source::Points => vec!["omega_ss".into(), "feed_mass".into(), "eccentricity".into()],
            Source::Designs => vec!["eccentricity".into()],
            Source::DesignsByMass => vec!["eccentricity".into(), "feed_mass".into()],
        };
        out.extend(study.design_keys().iter().cloned());
        out
    }
}

/// The most series one line plot draws; beyond it the legend is unreadable.
pub const MAX_SERIES: usize = 16;

/// What to draw.
#[derive(Debug, Clone)]
pub struct Request {
    pub source: Source,
    pub x: String,
    pub y: String,
    /// The coloured quantity of a heat map (default: `velocity_mean` for points).
    pub z: Option<String>,
    pub conditions: Vec<Condition>,
}

/// `omega` is the study file's name for the column `omega_ss`.
fn column_name(key: &str) -> String {
    if key == "omega" {
        "omega_ss".into()
    } else {
        key.to_string()
    }
}

fn file_part(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '-'
            }
        })
        .collect()
}

/// Draw the figure into `out` (`<stem>.svg` and `.png`); returns the two paths. `Err` is a
/// message for the user naming the flag to change.
pub fn draw(
    study: &Study,
    table: &Table,
    req: &Request,
    out: &Path,
) -> Result<[PathBuf; 2], Refusal> {
    let axes = req.source.axes(study);
    let x = column_name(&req.x);
    let y = column_name(&req.y);
    // A text column (`status`) has no number to place or colour by: it drew an all-grey map.
    let numeric = |flag: &str, key: &str| -> Result<usize, Refusal> {
        let c = table.column(key).map_err(|e| format!("`{flag}`: {e}"))?;
        match table.text_values(c) {
            Some(texts) => Err(Refusal(format!(
                "`{flag}`: `{key}` is a text column ({}), not a number to draw; choose a numeric column, e.g. velocity_mean",
                texts.iter().take(4).cloned().collect::<Vec<_>>().join(", ")
            ))),
            None => Ok(c),
        }
    };
    let cx = numeric("--x", &x)?;
    let cy = numeric("--y", &y)?;
    let mut conditions = req.conditions.clone();
    for c in &mut conditions {
        c.key = column_name(&c.key);
    }
    let rows = table
        .select(&conditions)
        .map_err(|e| format!("`--where`: {e}"))?;
    let mut stem = format!("{}_vs_{}", file_part(&y), file_part(&x));
    for c in &conditions {
        stem += &format!("_{}{}", file_part(&c.key), c.value);
    }
    let fixed = |k: &str| conditions.iter().any(|c| c.key == k);
    let threshold = designs::threshold_of(study);
    if axes.contains(&y) {
        // A heat map of z over (x, y): every other axis must hold one value.
        let z = match (&req.z, req.source) {
            (Some(z), _) => column_name(z),
            (None, Source::Points) => "velocity_mean".into(),
            (None, _) => {
                return Err(Refusal(format!(
                    "`--z`: `{y}` is an axis of {}, so the figure is a heat map; name the quantity to colour it by, e.g. --z right_band_width_min",
                    req.source.file()
                )))
            }
        };
        let cz = numeric("--z", &z)?;
        for a in axes.iter().filter(|a| **a != x && **a != y && !fixed(a)) {
            let c = table.column(a).expect("an axis of the table");
            let values = table.distinct(&rows, c);
            if values.len() > 1 {
                let shown: Vec<String> = values.iter().take(8).map(|v| v.to_string()).collect();
                return Err(Refusal(format!(
                    "`--where`: `{a}` has {} values here ({}{}); a heat map over ({x}, {y}) needs one: add --where {a}={}",
                    values.len(),
                    shown.join(", "),
                    if values.len() > 8 { ", …" } else { "" },
                    values[0]
                )));
            }
        }
        let xs = table.distinct(&rows, cx);
        let ys = table.distinct(&rows, cy);
        if xs.len() < 2 || ys.len() < 2 {
            return Err(Refusal(format!(
                "`--x`/`--y`: a heat map needs at least 2 values of each; `{x}` has {}, `{y}` has {}",
                xs.len(),
                ys.len()
            )));
        }
        let mut cells = vec![vec![f64::NAN; xs.len()]; ys.len()];
        let mut filled = 0;
        for &r in &rows {
            let (vx, vy) = (table.number(r, cx), table.number(r, cy));
            let (Some(i), Some(j)) = (
                xs.iter().position(|v| *v == vx),
                ys.iter().position(|v| *v == vy),
            ) else {
                continue;
            };
            cells[j][i] = table.number(r, cz);
            filled += 1;
        }
        if filled < xs.len() * ys.len() / 2 {
            return Err(Refusal(format!(
                "`--x`/`--y`: the points do not lie on a ({x}, {y}) grid (a sampled design?): {filled} of {} cells hold a value; draw a line plot instead, e.g. --y {z}",
                xs.len() * ys.len()
            )));
        }
        let velocity = z == "velocity_mean";
        let title = format!("{z} over ({x}, {y}) — {}", study.name);
        let levels = [threshold, -threshold];
        HeatMap {
            title: &title,
            x_label: &x,
            y_label: &y,
            xs: &xs,
            ys: &ys,
            values: &cells,
            colorbar_label: &z,
            zero_contour: velocity,
            level_contours: if velocity { &levels } else { &[] },
            ..Default::default()
        }
        .write(&out.join(format!("{stem}_{}", file_part(&z))))
        .map_err(|e| Refusal(e.with_causes()))
    } else {
        // A line plot: one series per combination of the free axes other than x; a sampled
        // design's keys are not grouped (each point is its own design), they scatter.
        let sampled = study.design.sampling != Sampling::Grid;
        let free: Vec<usize> = axes
            .iter()
            .filter(|a| **a != x && !fixed(a))
            .filter(|a| !(sampled && study.design_keys().contains(a)))
            .map(|a| table.column(a).expect("an axis of the table"))
            .filter(|&c| table.distinct(&rows, c).len() > 1)
            .collect();
        let groups = table.groups(&rows, &free);
        if groups.len() > MAX_SERIES {
            let names: Vec<&str> = free.iter().map(|&c| table.headers[c].as_str()).collect();
            return Err(Refusal(format!(
                "`--where`: the free axes ({}) give {} series, more than the {MAX_SERIES} one plot can tell apart; fix some with --where KEY=VALUE",
                names.join(", "),
                groups.len()
            )));
        }
        let err_col = (y == "velocity_mean")
            .then(|| table.column("velocity_stderr").ok())
            .flatten();
        let style = if sampled && study.design_keys().contains(&x) {
            SeriesStyle::Points
        } else {
            SeriesStyle::LineWithPoints
        };
        let series: Vec<Series> = groups
            .iter()
            .map(|(key, members)| {
                let label = free
                    .iter()
                    .zip(key)
                    .map(|(&c, v)| format!("{} = {v}", table.headers[c]))
                    .collect::<Vec<_>>()
                    .join(", ");
                let mut m = members.clone();
                m.sort_by(|a, b| table.number(*a, cx).total_cmp(&table.number(*b, cx)));
                let pts = m
                    .iter()
                    .map(|&r| (table.number(r, cx), table.number(r, cy)))
                    .collect();
                let s = Series::new(label, pts, style);
                match err_col {
                    Some(c) => s.with_errors(m.iter().map(|&r| table.number(r, c)).collect()),
                    None => s,
                }
            })
            .collect();
        if series.iter().all(|s| {
            s.points
                .iter()
                .all(|(a, b)| !(a.is_finite() && b.is_finite()))
        }) {
            return Err(Refusal(format!(
                "`--y`: `{y}` holds no number in the rows selected"
            )));
        }
        let zero = vec![(0.0, String::new())];
        let title = format!("{y} against {x} — {}", study.name);
        LinePlot {
            title: &title,
            x_label: &x,
            y_label: &y,
            series: &series,
            hlines: if y == "velocity_mean" { &zero } else { &[] },
            ..Default::default()
        }
        .write(&out.join(stem))
        .map_err(|e| Refusal(e.with_causes()))
    }
}
