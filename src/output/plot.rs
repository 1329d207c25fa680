//! Reusable figures: line plots (with error bars, labelled vertical markers and horizontal
//! reference lines, linear or log y) and diverging heat maps (with a colour bar and the zero level
//! set). Every figure is written twice, as `STEM.svg` and `STEM.png`, each atomically (a temporary
//! name in the same folder, then a rename), so a reader never sees half a figure.
//!
//! Text in the PNG is rasterised with DejaVu Sans, embedded in the binary, so figures look the
//! same on machines without system fonts; the SVG names the generic `sans-serif` family.

use anyhow::{anyhow, bail, Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Size of every figure in pixels (SVG user units).
pub const SIZE: (u32, u32) = (1000, 700);

/// A log y axis shows at most this many decades below its largest value: a series that is zero
/// up to round-off would otherwise stretch the axis over twenty decades and flatten the rest.
pub const LOG_DECADES: f64 = 8.0;

const FONT: &str = "sans-serif";

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeriesStyle {
    Line,
    Points,
    LineWithPoints,
}

/// One curve of a [`line_plot`]. Non-finite points are skipped (a line breaks there).
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text; empty for no legend entry.
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub style: SeriesStyle,
    /// Half-lengths of vertical error bars, one per point.
    pub y_err: Option<Vec<f64>>,
}

impl Series {
    pub fn new(label: impl Into<String>, points: Vec<(f64, f64)>, style: SeriesStyle) -> Self {
        Self {
            label: label.into(),
            points,
            style,
            y_err: None,
        }
    }

    pub fn line(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self::new(label, points, SeriesStyle::Line)
    }

    pub fn points(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self::new(label, points, SeriesStyle::Points)
    }

    pub fn with_errors(mut self, y_err: Vec<f64>) -> Self {
        self.y_err = Some(y_err);
        self
    }
}

/// A labelled vertical dashed line, e.g. at a natural frequency.
#[derive(Debug, Clone, PartialEq)]
pub struct VMarker {
    pub x: f64,
    pub label: String,
}

impl VMarker {
    pub fn new(x: f64, label: impl Into<String>) -> Self {
        Self {
            x,
            label: label.into(),
        }
    }
}

/// Register DejaVu Sans for the bitmap backend; the first call does it, later calls reuse the
/// outcome. Text layout needs it for the SVG too (legend boxes, label offsets).
fn ensure_font() -> Result<()> {
    static REGISTERED: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
                .and_then(|_| register_font(FONT, FontStyle::Bold, dejavu::sans::bold()))
                .map_err(|_| "the embedded DejaVu Sans font could not be parsed".to_string())
        })
        .clone()
        .map_err(|e| anyhow!(e))
}

/// `stem` + `suffix`, keeping any dots already in the stem's file name.
fn with_suffix(stem: &Path, suffix: &str) -> PathBuf {
    let mut s: OsString = stem.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

fn plot_err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("drawing failed: {}", readable_plot_error(&e.to_string()))
}

/// plotters' bitmap backend error displays as its Debug form (`ImageError(IoError(Os { code:
/// 28, kind: StorageFull, message: "No space left on device" }))`); say what the I/O error says
/// instead, with the kind, and leave any other message as it is.
fn readable_plot_error(text: &str) -> String {
    let quoted = |key: &str| {
        let start = text.find(key)? + key.len();
        let end = text[start..].find('"')?;
        Some(text[start..start + end].to_string())
    };
    let kind = text.find("kind: ").map(|i| {
        text[i + 6..]
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric())
            .collect::<String>()
    });
    match (quoted("message: \""), quoted("error: \""), kind) {
        (Some(m), _, Some(k)) | (None, Some(m), Some(k)) => format!("{m} ({k})"),
        (Some(m), _, None) | (None, Some(m), None) => m,
        (None, None, Some(k)) if text.contains("IoError(") || text.contains("IOError(") => {
            format!("I/O error ({k})")
        }
        _ => text.to_string(),
    }
}

/// Render `draw` to STEM.svg and STEM.png via temporary files and renames. The temporary names
/// keep the real extension because the bitmap backend picks its encoder from it.
fn write_both<FS, FB>(stem: &Path, draw_svg: FS, draw_png: FB) -> Result<[PathBuf; 2]>
where
    FS: FnOnce(DrawingArea<SVGBackend, Shift>) -> Result<()>,
    FB: FnOnce(DrawingArea<BitMapBackend, Shift>) -> Result<()>,
{
    ensure_font()?;
    if let Some(dir) = stem.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let tag = format!(".partial-{}", std::process::id());
    let svg = with_suffix(stem, ".svg");
    let png = with_suffix(stem, ".png");
    let svg_tmp = with_suffix(stem, &format!("{tag}.svg"));
    let png_tmp = with_suffix(stem, &format!("{tag}.png"));
    let result = (|| -> Result<()> {
        draw_svg(SVGBackend::new(&svg_tmp, SIZE).into_drawing_area())
            .with_context(|| format!("writing {}", svg.display()))?;
        crate::output::fs::crash_point();
        draw_png(BitMapBackend::new(&png_tmp, SIZE).into_drawing_area())
            .with_context(|| format!("writing {}", png.display()))?;
        crate::output::fs::crash_point();
        crate::output::fs::publish(&svg_tmp, &svg)
            .with_context(|| format!("cannot move the figure into {}", svg.display()))?;
        crate::output::fs::crash_point();
        crate::output::fs::publish(&png_tmp, &png)
            .with_context(|| format!("cannot move the figure into {}", png.display()))?;
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&svg_tmp);
        let _ = std::fs::remove_file(&png_tmp);
    }
    result.map(|_| [svg, png])
}

/// Ten colours that stay distinguishable on white (the "tab10" set).
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

fn text(size: u32) -> TextStyle<'static> {
    TextStyle::from((FONT, size).into_font()).color(&BLACK)
}

/// Everything one line plot needs, shared by its two renderings.
struct LineSpec<'a> {
    title: &'a str,
    x_label: &'a str,
    y_label: &'a str,
    series: &'a [Series],
    markers: &'a [VMarker],
    hlines: &'a [(f64, String)],
    log_y: bool,
    x_range: (f64, f64),
    /// In plotted units (log10 of the value when `log_y`).
    y_range: (f64, f64),
    /// Smallest plotted value when `log_y`: lower values are drawn at the axis floor.
    y_floor: f64,
}

impl LineSpec<'_> {
    /// Map a data y to plot coordinates; `None` if it cannot be shown.
    fn map_y(&self, y: f64) -> Option<f64> {
        if !y.is_finite() {
            return None;
        }
        if self.log_y {
            (y > 0.0).then(|| y.max(self.y_floor).log10())
        } else {
            Some(y)
        }
    }
}

/// Widen a degenerate range so the axes can still be drawn.
fn nondegenerate(lo: f64, hi: f64) -> (f64, f64) {
    if hi > lo {
        (lo, hi)
    } else {
        let pad = if lo.abs() > 0.0 { 0.05 * lo.abs() } else { 0.5 };
        (lo - pad, hi + pad)
    }
}

/// A line plot with legend, vertical dashed `markers` (labelled, close ones sharing one label),
/// horizontal reference lines `hlines` (y, label) and a linear or logarithmic y axis. Writes
/// `path_stem.svg` and `path_stem.png` and returns their paths. Errors if no series has a point
/// that can be drawn (finite, and positive for a log axis).
#[allow(clippy::too_many_arguments)]
pub fn line_plot(
    path_stem: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    markers: &[VMarker],
    hlines: &[(f64, String)],
    log_y: bool,
) -> Result<[PathBuf; 2]> {
    let usable = |&(x, y): &(f64, f64)| x.is_finite() && y.is_finite() && (!log_y || y > 0.0);
    let pts = || {
        series
            .iter()
            .flat_map(|s| s.points.iter().copied())
            .filter(usable)
    };
    if pts().next().is_none() {
        bail!(
            "nothing to plot in `{title}`: no series has a finite{} point",
            if log_y { ", positive" } else { "" }
        );
    }
    if let Some(s) = series
        .iter()
        .find(|s| s.y_err.as_ref().is_some_and(|e| e.len() != s.points.len()))
    {
        bail!(
            "series `{}` has {} points but a different number of error bars",
            s.label,
            s.points.len()
        );
    }
    let (x0, x1) = pts().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (x, _)| {
        (a.min(x), b.max(x))
    });
    let (mut y0, mut y1) = pts().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (_, y)| {
        (a.min(y), b.max(y))
    });
    for s in series {
        if let Some(err) = &s.y_err {
            for (&(x, y), &e) in s.points.iter().zip(err) {
                if usable(&(x, y)) && e.is_finite() {
                    y1 = y1.max(y + e.abs());
                    if !log_y || y - e.abs() > 0.0 {
                        y0 = y0.min(y - e.abs());
                    }
                }
            }
        }
    }
    for &(y, _) in hlines {
        if y.is_finite() && (!log_y || y > 0.0) {
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    let (y_floor, y_range) = if log_y {
        let floor = y0.max(y1 * 10f64.powf(-LOG_DECADES));
        let (lo, hi) = nondegenerate(floor.log10(), y1.log10());
        (floor, (lo - 0.05 * (hi - lo), hi + 0.15 * (hi - lo)))
    } else {
        let (lo, hi) = nondegenerate(y0, y1);
        (0.0, (lo - 0.05 * (hi - lo), hi + 0.15 * (hi - lo)))
    };
    let spec = LineSpec {
        title,
        x_label,
        y_label,
        series,
        markers,
        hlines,
        log_y,
        x_range: nondegenerate(x0, x1),
        y_range,
        y_floor,
    };
    write_both(
        path_stem,
        |a| draw_lines(a, &spec),
        |a| draw_lines(a, &spec),
    )
}

/// Tick labels of a linear axis spanning `range`: as many decimals as a tenth of the range needs,
/// and no "-0" from a tick that is zero up to round-off.
fn tick_formatter(range: f64) -> impl Fn(&f64) -> String {
    let step = range.abs() / 10.0;
    let decimals = if step > 0.0 && step.is_finite() {
        (-step.log10()).ceil().clamp(0.0, 12.0) as usize
    } else {
        1
    };
    move |v: &f64| {
        let s = format!("{v:.decimals$}");
        if s.trim_start_matches('-')
            .chars()
            .all(|c| c == '0' || c == '.')
        {
            s.trim_start_matches('-').to_string()
        } else {
            s
        }
    }
}

/// Tick labels of a log10 axis (the axis carries log10 of the value): decades from 0.001 to 1000
/// in plain notation, further ones as 1e-5, ticks between decades with one significant digit.
pub fn log_tick(v: &f64) -> String {
    let value = 10f64.powf(*v);
    let decade = v.round();
    if (v - decade).abs() < 1e-9 {
        match decade as i64 {
            d @ -3..=-1 => format!("{:.*}", (-d) as usize, value),
            d @ 0..=3 => format!("{}", 10i64.pow(d as u32)),
            d => format!("1e{d}"),
        }
    } else {
        format!("{value:.0e}")
    }
}

fn draw_lines<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, s: &LineSpec) -> Result<()> {
    root.fill(&WHITE).map_err(plot_err)?;
    let (plot_area, legend_area) = root.split_horizontally(SIZE.0 - 190);
    let (x0, x1) = s.x_range;
    let (y0, y1) = s.y_range;
    let mut chart = ChartBuilder::on(&plot_area)
        .caption(s.title, text(22))
        .margin(15)
        .x_label_area_size(55)
        .y_label_area_size(85)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(plot_err)?;
    let x_fmt = tick_formatter(x1 - x0);
    let y_fmt = tick_formatter(y1 - y0);
    let mut mesh = chart.configure_mesh();
    mesh.x_label_formatter(&x_fmt)
        .x_desc(s.x_label)
        .y_desc(s.y_label)
        .label_style(text(14))
        .axis_desc_style(text(17))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(200, 200, 200));
    if s.log_y {
        mesh.y_label_formatter(&log_tick);
    } else {
        mesh.y_label_formatter(&y_fmt);
    }
    mesh.draw().map_err(plot_err)?;

    let grey = RGBColor(90, 90, 90);
    for (y, label) in s.hlines {
        let Some(py) = s.map_y(*y) else { continue };
        if py < y0 || py > y1 {
            continue;
        }
        chart
            .draw_series(LineSeries::new([(x0, py), (x1, py)], grey.stroke_width(1)))
            .map_err(plot_err)?;
        if !label.is_empty() {
            let (px, ppy) = chart.backend_coord(&(x0, py));
            root.draw(&Text::new(
                label.clone(),
                (px + 6, ppy - 17),
                text(13).color(&grey),
            ))
            .map_err(plot_err)?;
        }
    }

    for (i, series) in s.series.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        let mapped: Vec<Option<(f64, f64)>> = series
            .points
            .iter()
            .map(|&(x, y)| {
                if x.is_finite() {
                    s.map_y(y).map(|py| (x, py))
                } else {
                    None
                }
            })
            .collect();
        if let Some(err) = &series.y_err {
            for (&(x, y), &e) in series.points.iter().zip(err) {
                let (Some(lo), Some(hi)) = (
                    s.map_y(y - e.abs()).or(s.map_y(s.y_floor)),
                    s.map_y(y + e.abs()),
                ) else {
                    continue;
                };
                if !x.is_finite() || !e.is_finite() {
                    continue;
                }
                let cap = 0.004 * (x1 - x0);
                let style = colour.stroke_width(1);
                chart
                    .draw_series([
                        PathElement::new(vec![(x, lo), (x, hi)], style),
                        PathElement::new(vec![(x - cap, lo), (x + cap, lo)], style),
                        PathElement::new(vec![(x - cap, hi), (x + cap, hi)], style),
                    ])
                    .map_err(plot_err)?;
            }
        }
        if matches!(
            series.style,
            SeriesStyle::Line | SeriesStyle::LineWithPoints
        ) {
            // A non-finite point breaks the line instead of being bridged.
            for run in mapped.split(|p| p.is_none()).filter(|r| !r.is_empty()) {
                let run: Vec<(f64, f64)> = run.iter().flatten().copied().collect();
                chart
                    .draw_series(LineSeries::new(run, colour.stroke_width(2)))
                    .map_err(plot_err)?;
            }
        }
        if matches!(
            series.style,
            SeriesStyle::Points | SeriesStyle::LineWithPoints
        ) {
            chart
                .draw_series(
                    mapped
                        .iter()
                        .flatten()
                        .map(|&p| Circle::new(p, 4, colour.filled())),
                )
                .map_err(plot_err)?;
        }
    }

    draw_markers(
        &root,
        s.markers,
        (x0, x1),
        |p| chart.backend_coord(&p),
        (y0, y1),
    )?;
    draw_legend(&legend_area, s.series)?;
    root.present().map_err(plot_err)?;
    Ok(())
}

/// Dashed vertical lines with labels stacked in rows near the top of the plot, so that labels of
/// neighbouring markers never overlap; markers closer than a few pixels share one label.
fn draw_markers<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    markers: &[VMarker],
    (x0, x1): (f64, f64),
    to_px: impl Fn((f64, f64)) -> (i32, i32),
    (y0, y1): (f64, f64),
) -> Result<()> {
    let mut shown: Vec<&VMarker> = markers
        .iter()
        .filter(|m| m.x.is_finite() && m.x >= x0 && m.x <= x1)
        .collect();
    shown.sort_by(|a, b| a.x.total_cmp(&b.x));
    let colour = RGBColor(60, 60, 60);
    let mut groups: Vec<(i32, Vec<&str>)> = Vec::new();
    for m in shown {
        let (px, top) = to_px((m.x, y1));
        let (_, bottom) = to_px((m.x, y0));
        root.draw(&plotters::element::DashedPathElement::new(
            vec![(px, top), (px, bottom)],
            6,
            4,
            colour.stroke_width(1),
        ))
        .map_err(plot_err)?;
        match groups.last_mut() {
            Some((last_px, labels)) if px - *last_px < 6 => {
                if !m.label.is_empty() {
                    labels.push(&m.label);
                }
            }
            _ => groups.push((
                px,
                if m.label.is_empty() {
                    vec![]
                } else {
                    vec![&m.label]
                },
            )),
        }
    }
    let style = text(13).color(&colour);
    let (_, top) = to_px((x0, y1));
    let mut row_ends: Vec<i32> = Vec::new();
    for (px, labels) in groups.iter().filter(|(_, l)| !l.is_empty()) {
        let label = labels.join(", ");
        let (w, h) = root.estimate_text_size(&label, &style).map_err(plot_err)?;
        let left = px + 3;
        let row = match row_ends.iter().position(|&end| end < left - 4) {
            Some(r) => r,
            None => {
                row_ends.push(i32::MIN);
                row_ends.len() - 1
            }
        };
        row_ends[row] = left + w as i32;
        let y = top + 4 + row as i32 * (h as i32 + 6);
        root.draw(&Rectangle::new(
            [(left - 1, y - 1), (left + w as i32 + 1, y + h as i32 + 1)],
            WHITE.mix(0.85).filled(),
        ))
        .map_err(plot_err)?;
        root.draw(&Text::new(label, (left, y), style.clone()))
            .map_err(plot_err)?;
    }
    Ok(())
}

/// The legend, outside the plotting area so it never hides data.
fn draw_legend<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, series: &[Series]) -> Result<()> {
    let style = text(14);
    let mut y = 70;
    for (i, s) in series.iter().enumerate() {
        if s.label.is_empty() {
            continue;
        }
        let colour = PALETTE[i % PALETTE.len()];
        if matches!(s.style, SeriesStyle::Line | SeriesStyle::LineWithPoints) {
            area.draw(&PathElement::new(
                vec![(8, y + 8), (36, y + 8)],
                colour.stroke_width(2),
            ))
            .map_err(plot_err)?;
        }
        if matches!(s.style, SeriesStyle::Points | SeriesStyle::LineWithPoints) {
            area.draw(&Circle::new((22, y + 8), 4, colour.filled()))
                .map_err(plot_err)?;
        }
        area.draw(&Text::new(s.label.clone(), (44, y), style.clone()))
            .map_err(plot_err)?;
        y += 24;
    }
    Ok(())
}

/// A diverging colour map on t ∈ [−1, 1]: blue for negative, near-white at 0, red for positive.
pub fn diverging_colour(t: f64) -> RGBColor {
    const STOPS: [(f64, [f64; 3]); 5] = [
        (-1.0, [33.0, 102.0, 172.0]),
        (-0.5, [103.0, 169.0, 207.0]),
        (0.0, [247.0, 247.0, 247.0]),
        (0.5, [239.0, 138.0, 98.0]),
        (1.0, [178.0, 24.0, 43.0]),
    ];
    let t = if t.is_finite() {
        t.clamp(-1.0, 1.0)
    } else {
        0.0
    };
    let i = STOPS
        .windows(2)
        .position(|w| t <= w[1].0)
        .unwrap_or(STOPS.len() - 2);
    let (ta, a) = STOPS[i];
    let (tb, b) = STOPS[i + 1];
    let u = (t - ta) / (tb - ta);
    let c = |k: usize| (a[k] + u * (b[k] - a[k])).round() as u8;
    RGBColor(c(0), c(1), c(2))
}

/// Colour of a missing (NaN) heat-map cell.
pub const MISSING: RGBColor = RGBColor(170, 170, 170);

/// Segments of the zero level set of values[iy][ix] sampled at (xs[ix], ys[iy]), by marching
/// squares with linear interpolation along cell edges. A cell with a NaN corner contributes
/// nothing; v ≥ 0 counts as the positive side; saddle cells are resolved by the cell's mean.
pub fn zero_contour_segments(xs: &[f64], ys: &[f64], values: &[Vec<f64>]) -> Vec<[(f64, f64); 2]> {
    let mut out = Vec::new();
    if xs.len() < 2
        || ys.len() < 2
        || values.len() != ys.len()
        || values.iter().any(|r| r.len() != xs.len())
    {
        return out;
    }
    let cross =
        |(xa, ya, va): (f64, f64, f64), (xb, yb, vb): (f64, f64, f64)| -> Option<(f64, f64)> {
            if (va >= 0.0) == (vb >= 0.0) {
                return None;
            }
            let t = va / (va - vb);
            Some((xa + t * (xb - xa), ya + t * (yb - ya)))
        };
    for j in 0..ys.len() - 1 {
        for i in 0..xs.len() - 1 {
            let c00 = (xs[i], ys[j], values[j][i]);
            let c10 = (xs[i + 1], ys[j], values[j][i + 1]);
            let c11 = (xs[i + 1], ys[j + 1], values[j + 1][i + 1]);
            let c01 = (xs[i], ys[j + 1], values[j + 1][i]);
            if [c00, c10, c11, c01].iter().any(|c| !c.2.is_finite()) {
                continue;
            }
            // Edges in order around the cell: bottom, right, top, left.
            let e = [
                cross(c00, c10),
                cross(c10, c11),
                cross(c11, c01),
                cross(c01, c00),
            ];
            let hits: Vec<(f64, f64)> = e.iter().flatten().copied().collect();
            match hits.len() {
                2 => out.push([hits[0], hits[1]]),
                4 => {
                    let centre = 0.25 * (c00.2 + c10.2 + c11.2 + c01.2);
                    let (e0, e1, e2, e3) =
                        (e[0].unwrap(), e[1].unwrap(), e[2].unwrap(), e[3].unwrap());
                    if (centre >= 0.0) == (c00.2 >= 0.0) {
                        // c00 and c11 connect through the centre: cut off corners c10 and c01.
                        out.push([e0, e1]);
                        out.push([e2, e3]);
                    } else {
                        out.push([e3, e0]);
                        out.push([e1, e2]);
                    }
                }
                _ => {}
            }
        }
    }
    out
}

/// Cell edges around sample centres: midpoints inside, half a spacing beyond the ends.
fn cell_edges(c: &[f64]) -> Vec<f64> {
    if c.len() == 1 {
        let pad = if c[0] != 0.0 { 0.05 * c[0].abs() } else { 0.5 };
        return vec![c[0] - pad, c[0] + pad];
    }
    let n = c.len();
    let mut e = Vec::with_capacity(n + 1);
    e.push(c[0] - 0.5 * (c[1] - c[0]));
    e.extend(c.windows(2).map(|w| 0.5 * (w[0] + w[1])));
    e.push(c[n - 1] + 0.5 * (c[n - 1] - c[n - 2]));
    e
}

struct HeatSpec<'a> {
    title: &'a str,
    x_label: &'a str,
    y_label: &'a str,
    xs: &'a [f64],
    ys: &'a [f64],
    values: &'a [Vec<f64>],
    colorbar_label: &'a str,
    zero_contour: bool,
    markers: &'a [VMarker],
    /// Colour scale ±vmax.
    vmax: f64,
}

/// A heat map of values[iy][ix] at cell centres (xs[ix], ys[iy]) with a diverging colour map
/// centred on 0 (symmetric, ± the largest |value|), NaN cells grey, a colour bar, optionally the
/// zero level set as a black line, and vertical `markers`. Errors on empty axes, non-finite
/// coordinates or a `values` shape that does not match `xs` × `ys`.
#[allow(clippy::too_many_arguments)]
pub fn heatmap(
    path_stem: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    xs: &[f64],
    ys: &[f64],
    values: &[Vec<f64>],
    colorbar_label: &str,
    zero_contour: bool,
    markers: &[VMarker],
) -> Result<[PathBuf; 2]> {
    if xs.is_empty() || ys.is_empty() {
        bail!("nothing to plot in `{title}`: the heat map has no cells");
    }
    if xs.iter().chain(ys).any(|v| !v.is_finite()) {
        bail!("heat map `{title}`: cell coordinates must be finite");
    }
    if values.len() != ys.len() || values.iter().any(|r| r.len() != xs.len()) {
        bail!(
            "heat map `{title}`: values must have {} rows of {} entries",
            ys.len(),
            xs.len()
        );
    }
    let vmax = values
        .iter()
        .flatten()
        .filter(|v| v.is_finite())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    let spec = HeatSpec {
        title,
        x_label,
        y_label,
        xs,
        ys,
        values,
        colorbar_label,
        zero_contour,
        markers,
        vmax: if vmax > 0.0 { vmax } else { 1.0 },
    };
    write_both(path_stem, |a| draw_heat(a, &spec), |a| draw_heat(a, &spec))
}

fn draw_heat<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, s: &HeatSpec) -> Result<()> {
    root.fill(&WHITE).map_err(plot_err)?;
    let (main, bar) = root.split_horizontally(SIZE.0 - 175);
    let xe = cell_edges(s.xs);
    let ye = cell_edges(s.ys);
    let range = |e: &[f64]| {
        e.iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            })
    };
    let (x0, x1) = nondegenerate(range(&xe).0, range(&xe).1);
    let (y0, y1) = nondegenerate(range(&ye).0, range(&ye).1);
    let mut chart = ChartBuilder::on(&main)
        .caption(s.title, text(22))
        .margin(15)
        .x_label_area_size(55)
        .y_label_area_size(85)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(plot_err)?;
    let (x_fmt, y_fmt) = (tick_formatter(x1 - x0), tick_formatter(y1 - y0));
    chart
        .configure_mesh()
        .disable_mesh()
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .x_desc(s.x_label)
        .y_desc(s.y_label)
        .label_style(text(14))
        .axis_desc_style(text(17))
        .draw()
        .map_err(plot_err)?;
    let cells = (0..s.ys.len()).flat_map(|j| (0..s.xs.len()).map(move |i| (i, j)));
    chart
        .draw_series(cells.map(|(i, j)| {
            let v = s.values[j][i];
            let colour = if v.is_finite() {
                diverging_colour(v / s.vmax)
            } else {
                MISSING
            };
            Rectangle::new([(xe[i], ye[j]), (xe[i + 1], ye[j + 1])], colour.filled())
        }))
        .map_err(plot_err)?;
    if s.zero_contour {
        let segments = zero_contour_segments(s.xs, s.ys, s.values);
        chart
            .draw_series(
                segments
                    .into_iter()
                    .map(|[a, b]| PathElement::new(vec![a, b], BLACK.stroke_width(2))),
            )
            .map_err(plot_err)?;
    }
    draw_markers(
        &root,
        s.markers,
        (x0, x1),
        |p| chart.backend_coord(&p),
        (y0, y1),
    )?;

    let mut cb = ChartBuilder::on(&bar)
        .margin_top(60)
        .margin_bottom(70)
        .margin_left(15)
        .margin_right(25)
        .right_y_label_area_size(85)
        .build_cartesian_2d(0.0..1.0, -s.vmax..s.vmax)
        .map_err(plot_err)?;
    let bar_fmt = tick_formatter(2.0 * s.vmax);
    cb.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_label_formatter(&bar_fmt)
        .y_desc(s.colorbar_label)
        .label_style(text(13))
        .axis_desc_style(text(15))
        .draw()
        .map_err(plot_err)?;
    let levels = 200;
    let step = 2.0 * s.vmax / levels as f64;
    cb.draw_series((0..levels).map(|k| {
        let lo = -s.vmax + k as f64 * step;
        Rectangle::new(
            [(0.0, lo), (1.0, lo + step)],
            diverging_colour((lo + 0.5 * step) / s.vmax).filled(),
        )
    }))
    .map_err(plot_err)?;
    root.present().map_err(plot_err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn bitmap_io_errors_are_said_in_words_not_as_a_debug_dump() {
        let dump = r#"ImageError(IoError(Os { code: 28, kind: StorageFull, message: "No space left on device" }))"#;
        assert_eq!(
            super::readable_plot_error(dump),
            "No space left on device (StorageFull)"
        );
        let custom = r#"ImageError(IoError(Custom { kind: StorageFull, error: "write zero" }))"#;
        assert_eq!(
            super::readable_plot_error(custom),
            "write zero (StorageFull)"
        );
        assert_eq!(super::readable_plot_error("font missing"), "font missing");
    }

    use super::*;

    fn tmpdir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("vibromap-plot-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn non_empty(p: &Path) -> bool {
        std::fs::metadata(p).map(|m| m.len() > 0).unwrap_or(false)
    }

    #[test]
    fn a_line_plot_writes_both_files() {
        let dir = tmpdir("line");
        let pts: Vec<(f64, f64)> = (0..50)
            .map(|i| (i as f64, (i as f64 * 0.2).exp()))
            .collect();
        let errs = vec![0.5; pts.len()];
        let series = [
            Series::line("exp", pts.clone()),
            Series::new(
                "exp/2",
                pts.iter().map(|&(x, y)| (x, y / 2.0)).collect(),
                SeriesStyle::Points,
            )
            .with_errors(errs),
            Series::new(
                "zero",
                pts.iter().map(|&(x, _)| (x, 0.0)).collect(),
                SeriesStyle::LineWithPoints,
            ),
        ];
        let markers = [
            VMarker::new(10.0, "ω₁"),
            VMarker::new(10.1, "ω₂"),
            VMarker::new(30.0, "ω₃"),
        ];
        for log_y in [false, true] {
            let stem = dir.join(format!("fig.v{}", u8::from(log_y)));
            let [svg, png] = line_plot(
                &stem,
                "test",
                "x",
                "y",
                &series,
                &markers,
                &[(1.0, "one".into())],
                log_y,
            )
            .unwrap();
            assert!(
                svg.ends_with(format!("fig.v{}.svg", u8::from(log_y))),
                "{}",
                svg.display()
            );
            assert!(non_empty(&svg) && non_empty(&png));
        }
        let left: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(left.len(), 4, "no temporary files may remain: {left:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn unplottable_data_is_an_error_not_a_panic() {
        let dir = tmpdir("empty");
        let stem = dir.join("fig");
        assert!(line_plot(&stem, "t", "x", "y", &[], &[], &[], false).is_err());
        let nan = [Series::line("nan", vec![(f64::NAN, 1.0), (1.0, f64::NAN)])];
        assert!(line_plot(&stem, "t", "x", "y", &nan, &[], &[], false).is_err());
        let neg = [Series::line("neg", vec![(0.0, -1.0), (1.0, 0.0)])];
        assert!(line_plot(&stem, "t", "x", "y", &neg, &[], &[], true).is_err());
        assert!(heatmap(&stem, "t", "x", "y", &[], &[], &[], "v", true, &[]).is_err());
        assert!(heatmap(
            &stem,
            "t",
            "x",
            "y",
            &[1.0, 2.0],
            &[1.0],
            &[vec![1.0]],
            "v",
            true,
            &[]
        )
        .is_err());
        assert!(!stem.with_extension("svg").exists());
        // All-NaN cells and a single point are drawable.
        let [svg, png] = heatmap(
            &stem,
            "t",
            "x",
            "y",
            &[1.0, 2.0],
            &[3.0],
            &[vec![f64::NAN, f64::NAN]],
            "v",
            true,
            &[],
        )
        .unwrap();
        assert!(non_empty(&svg) && non_empty(&png));
        line_plot(
            &stem,
            "t",
            "x",
            "y",
            &[Series::points("one", vec![(1.0, 1.0)])],
            &[],
            &[],
            true,
        )
        .unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_heatmap_writes_both_files() {
        let dir = tmpdir("heat");
        let xs: Vec<f64> = (0..30).map(|i| i as f64).collect();
        let ys: Vec<f64> = (0..20).map(|j| j as f64 * 0.1).collect();
        let values: Vec<Vec<f64>> = ys
            .iter()
            .map(|&y| {
                xs.iter()
                    .map(|&x| {
                        if x == 3.0 {
                            f64::NAN
                        } else {
                            x - 10.0 * y - 5.0
                        }
                    })
                    .collect()
            })
            .collect();
        let [svg, png] = heatmap(
            &dir.join("map"),
            "map",
            "x",
            "y",
            &xs,
            &ys,
            &values,
            "v (m/s)",
            true,
            &[VMarker::new(12.0, "m")],
        )
        .unwrap();
        assert!(non_empty(&svg) && non_empty(&png));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_zero_contour_crosses_where_the_linear_interpolant_vanishes() {
        // v = x − 0.25 on a 3×2 grid: a vertical line at x = 0.25 through the first column of cells.
        let xs = [0.0, 1.0, 2.0];
        let ys = [0.0, 1.0];
        let values = vec![vec![-0.25, 0.75, 1.75], vec![-0.25, 0.75, 1.75]];
        let segs = zero_contour_segments(&xs, &ys, &values);
        assert_eq!(segs.len(), 1);
        for (x, y) in segs[0] {
            assert!((x - 0.25).abs() < 1e-12, "{x}");
            assert!(y == 0.0 || y == 1.0);
        }
        // A NaN corner removes that cell only.
        let with_nan = vec![vec![-0.25, 0.75, 1.75], vec![f64::NAN, 0.75, 1.75]];
        assert!(zero_contour_segments(&xs, &ys, &with_nan).is_empty());
        // A saddle gives two segments, each cutting off one corner.
        let saddle = vec![vec![1.0, -1.0], vec![-1.0, 1.0]];
        let segs = zero_contour_segments(&[0.0, 1.0], &[0.0, 1.0], &saddle);
        assert_eq!(segs.len(), 2);
        for s in &segs {
            for (x, y) in s {
                assert!(((x - 0.5).abs() < 1e-12) != ((y - 0.5).abs() < 1e-12));
            }
        }
    }

    #[test]
    fn linear_ticks_have_the_decimals_the_range_needs() {
        let f = tick_formatter(0.26);
        assert_eq!(f(&0.05), "0.05");
        assert_eq!(f(&-1e-17), "0.00");
        assert_eq!(tick_formatter(190.0)(&120.0), "120");
    }

    #[test]
    fn log_ticks_read_as_numbers() {
        assert_eq!(log_tick(&0.0), "1");
        assert_eq!(log_tick(&2.0), "100");
        assert_eq!(log_tick(&-3.0), "0.001");
        assert_eq!(log_tick(&-5.0), "1e-5");
        assert_eq!(log_tick(&0.5), "3e0");
    }

    #[test]
    fn the_colour_map_is_white_at_zero_and_ordered() {
        assert_eq!(diverging_colour(0.0), RGBColor(247, 247, 247));
        let (neg, pos) = (diverging_colour(-1.0), diverging_colour(1.0));
        assert!(neg.2 > neg.0 && pos.0 > pos.2);
        assert_eq!(diverging_colour(f64::NAN), diverging_colour(0.0));
    }
}
