//! Reusable figures written with plotters, each as `STEM.svg` and `STEM.png`: [`LinePlot`]
//! ([`line`](mod@line)) and [`HeatMap`] ([`heatmap`]), their tick labels ([`ticks`]) and the atomic
//! two-format write with the embedded font (`emit`). This file holds what both figure kinds
//! draw alike: size, palette, text style, vertical markers.
//!
//! Text in the PNG is rasterised with DejaVu Sans, embedded in the binary, so figures look the
//! same on machines without system fonts; the SVG names the generic `sans-serif` family.

mod emit;
pub mod heatmap;
pub mod line;
pub mod ticks;

pub use heatmap::{diverging_colour, HeatMap, MISSING};
pub use line::{LinePlot, Series, SeriesStyle};

use emit::plot_err;
use std::path::PathBuf;

/// Why a figure was not written. Like `output::fs::WriteError`, the variants that add a file to
/// a cause keep the cause as `#[source]`, out of their own message: an I/O error stays findable
/// in the chain (`study::dir::write_failure` names a full disk), and `{:#}` prints
/// "writing X: drawing failed: …" as the error contexts these replaced did.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("the embedded DejaVu Sans font could not be parsed")]
    Font,
    /// plotters' error, in words (see `emit::readable_plot_error`).
    #[error("drawing failed: {0}")]
    Draw(String),
    #[error("writing {}", path.display())]
    Writing {
        path: PathBuf,
        #[source]
        err: Box<PlotError>,
    },
    #[error("cannot create {}", path.display())]
    CreateDir {
        path: PathBuf,
        #[source]
        err: std::io::Error,
    },
    #[error("cannot move the figure into {}", path.display())]
    Publish {
        path: PathBuf,
        #[source]
        err: std::io::Error,
    },
    #[error("nothing to plot in `{title}`: {why}")]
    Nothing { title: String, why: String },
    /// A heat map whose cells do not make a grid (a caller's mistake, not the user's).
    #[error("heat map `{title}`: {why}")]
    BadHeatMap { title: String, why: String },
    #[error("series `{label}` has {points} points but a different number of error bars")]
    ErrorBars { label: String, points: usize },
}

impl PlotError {
    /// The message with its causes, "writing X: drawing failed: …", for a caller that keeps
    /// messages as text (what `{:#}` prints of the error in a chain).
    pub fn with_causes(&self) -> String {
        let mut text = self.to_string();
        let mut cause = std::error::Error::source(self);
        while let Some(c) = cause {
            text += &format!(": {c}");
            cause = c.source();
        }
        text
    }
}

type Result<T> = std::result::Result<T, PlotError>;
use plotters::coord::Shift;
use plotters::prelude::*;

/// Size of every figure in pixels (SVG user units).
pub const SIZE: (u32, u32) = (1000, 700);

/// A log y axis shows at most this many decades below its largest value: a series that is zero
/// up to round-off would otherwise stretch the axis over twenty decades and flatten the rest.
pub const LOG_DECADES: f64 = 8.0;

const FONT: &str = "sans-serif";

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

/// Ten colours that stay distinguishable on white (the "tab10" set).
pub(crate) const PALETTE: [RGBColor; 10] = [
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

/// Widen a degenerate range so the axes can still be drawn.
fn nondegenerate(lo: f64, hi: f64) -> (f64, f64) {
    if hi > lo {
        (lo, hi)
    } else {
        let pad = if lo.abs() > 0.0 { 0.05 * lo.abs() } else { 0.5 };
        (lo - pad, hi + pad)
    }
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

#[cfg(test)]
pub(super) mod test_dir {
    use std::path::{Path, PathBuf};

    pub fn tmpdir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("vibromap-plot-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    pub fn non_empty(p: &Path) -> bool {
        std::fs::metadata(p).map(|m| m.len() > 0).unwrap_or(false)
    }
}
