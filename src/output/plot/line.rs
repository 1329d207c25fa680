//! Line plots: series with optional error bars, labelled vertical markers, horizontal reference
//! lines, a linear or log10 y axis and a legend beside the plot.

use super::{PlotError, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

use super::emit::{plot_err, write_both};
use super::ticks::{log_tick, tick_formatter};
use super::{draw_markers, nondegenerate, text, VMarker, LOG_DECADES, PALETTE, SIZE};

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeriesStyle {
    Line,
    Points,
    LineWithPoints,
}

/// One curve of a [`LinePlot`]. Non-finite points are skipped (a line breaks there).
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text; empty for no legend entry.
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub style: SeriesStyle,
    /// Half-lengths of vertical error bars, one per point.
    pub y_err: Option<Vec<f64>>,
    /// Error bars as intervals (low, high), one per point: for an interval that is not
    /// symmetric about its point (a Wilson interval of a share). Drawn instead of `y_err`.
    pub y_bounds: Option<Vec<(f64, f64)>>,
    /// Its colour instead of the palette's by its place: for series that share one colour (the
    /// branches of a runs figure) without shifting the palette of the others.
    pub colour: Option<RGBColor>,
    /// The label is written on the line, at its middle, instead of in the legend: for many
    /// series of one colour that a legend could not tell apart.
    pub label_on_line: bool,
}

impl Series {
    pub fn new(label: impl Into<String>, points: Vec<(f64, f64)>, style: SeriesStyle) -> Self {
        Self {
            label: label.into(),
            points,
            style,
            y_err: None,
            y_bounds: None,
            colour: None,
            label_on_line: false,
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

    pub fn with_bounds(mut self, y_bounds: Vec<(f64, f64)>) -> Self {
        self.y_bounds = Some(y_bounds);
        self
    }

    pub fn with_colour(mut self, colour: RGBColor) -> Self {
        self.colour = Some(colour);
        self
    }

    pub fn labelled_on_line(mut self) -> Self {
        self.label_on_line = true;
        self
    }

    fn colour_at(&self, i: usize) -> RGBColor {
        self.colour.unwrap_or(PALETTE[i % PALETTE.len()])
    }

    /// Each point's error bar as (low, high): its bounds, else ± its error; `None` for a point
    /// without one.
    fn bar(&self, k: usize) -> Option<(f64, f64)> {
        let (_, y) = self.points[k];
        if let Some(b) = &self.y_bounds {
            return Some(b[k]).filter(|(lo, hi)| lo.is_finite() && hi.is_finite());
        }
        let e = self.y_err.as_ref()?[k];
        e.is_finite().then(|| (y - e.abs(), y + e.abs()))
    }
}

/// A line plot with legend, vertical dashed `markers` (labelled, close ones sharing one label),
/// horizontal reference lines `hlines` (y, label) and a linear or logarithmic y axis. Fill the
/// fields that matter and leave the rest to `..Default::default()`; [`LinePlot::write`] draws it.
#[derive(Debug, Clone, Copy, Default)]
pub struct LinePlot<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub series: &'a [Series],
    pub markers: &'a [VMarker],
    /// (y, label); an empty label draws the line alone.
    pub hlines: &'a [(f64, String)],
    pub log_y: bool,
}

impl LinePlot<'_> {
    /// Writes `path_stem.svg` and `path_stem.png` and returns their paths. Errors if no series
    /// has a point that can be drawn (finite, and positive for a log axis).
    pub fn write(&self, path_stem: &Path) -> Result<[PathBuf; 2]> {
        let LinePlot {
            title,
            x_label,
            y_label,
            series,
            markers,
            hlines,
            log_y,
        } = *self;
        let usable = |&(x, y): &(f64, f64)| x.is_finite() && y.is_finite() && (!log_y || y > 0.0);
        let pts = || {
            series
                .iter()
                .flat_map(|s| s.points.iter().copied())
                .filter(usable)
        };
        if pts().next().is_none() {
            return Err(PlotError::Nothing {
                title: title.to_string(),
                why: format!(
                    "no series has a finite{} point",
                    if log_y { ", positive" } else { "" }
                ),
            });
        }
        if let Some(s) = series.iter().find(|s| {
            s.y_err.as_ref().is_some_and(|e| e.len() != s.points.len())
                || s.y_bounds
                    .as_ref()
                    .is_some_and(|b| b.len() != s.points.len())
        }) {
            return Err(PlotError::ErrorBars {
                label: s.label.to_string(),
                points: s.points.len(),
            });
        }
        let (x0, x1) = pts().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (x, _)| {
            (a.min(x), b.max(x))
        });
        let (mut y0, mut y1) = pts().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (_, y)| {
            (a.min(y), b.max(y))
        });
        for s in series {
            for (k, &p) in s.points.iter().enumerate() {
                if let (true, Some((lo, hi))) = (usable(&p), s.bar(k)) {
                    y1 = y1.max(hi);
                    if !log_y || lo > 0.0 {
                        y0 = y0.min(lo);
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
        let colour = series.colour_at(i);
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
        for (k, &(x, _)) in series.points.iter().enumerate() {
            let Some((lo, hi)) = series.bar(k) else {
                continue;
            };
            let (Some(lo), Some(hi)) = (s.map_y(lo).or(s.map_y(s.y_floor)), s.map_y(hi)) else {
                continue;
            };
            if !x.is_finite() {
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
            if series.label_on_line && !series.label.is_empty() {
                // Between the middle two points, so the label lies on the line and inside
                // the plot even when the line ends at the axis.
                let drawn: Vec<(f64, f64)> = mapped.iter().flatten().copied().collect();
                if drawn.len() >= 2 {
                    let k = drawn.len() / 2;
                    let (a, b) = (drawn[k - 1], drawn[k]);
                    let (px, py) = chart.backend_coord(&(0.5 * (a.0 + b.0), 0.5 * (a.1 + b.1)));
                    root.draw(&Text::new(
                        series.label.clone(),
                        (px + 3, py - 16),
                        text(13).color(&colour),
                    ))
                    .map_err(plot_err)?;
                }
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

/// The legend, outside the plotting area so it never hides data.
fn draw_legend<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, series: &[Series]) -> Result<()> {
    let style = text(14);
    let mut y = 70;
    for (i, s) in series.iter().enumerate() {
        if s.label.is_empty() || s.label_on_line {
            continue;
        }
        let colour = s.colour_at(i);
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

#[cfg(test)]
mod tests {
    use super::super::test_dir::{non_empty, tmpdir};
    use super::*;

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
            let [svg, png] = LinePlot {
                title: "test",
                x_label: "x",
                y_label: "y",
                series: &series,
                markers: &markers,
                hlines: &[(1.0, "one".into())],
                log_y,
            }
            .write(&stem)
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
        let plot = |series: &[Series], log_y: bool| {
            LinePlot {
                title: "t",
                series,
                log_y,
                ..Default::default()
            }
            .write(&stem)
        };
        assert!(plot(&[], false).is_err());
        let nan = [Series::line("nan", vec![(f64::NAN, 1.0), (1.0, f64::NAN)])];
        assert!(plot(&nan, false).is_err());
        let neg = [Series::line("neg", vec![(0.0, -1.0), (1.0, 0.0)])];
        assert!(plot(&neg, true).is_err());
        let short = [Series::points("short", vec![(0.0, 1.0), (1.0, 2.0)]).with_errors(vec![0.1])];
        assert!(plot(&short, false).is_err());
        assert!(!stem.with_extension("svg").exists());
        // A single point is drawable.
        let [svg, png] = plot(&[Series::points("one", vec![(1.0, 1.0)])], true).unwrap();
        assert!(non_empty(&svg) && non_empty(&png));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
