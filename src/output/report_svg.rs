//! The report's interactive figures, written as SVG text by hand because plotters' SVG cannot
//! carry a `<title>` per element: a heat map ([`HeatFigure`]) and a line plot ([`LineFigure`])
//! whose every cell or marker holds a `<title>` (the browser shows it under the cursor, no
//! script needed) and a `data-status`, with unsettled and diverged points marked on the figure
//! itself. Colours, ticks and the zero contour are the plotters figures' own
//! ([`crate::output::plot`], [`crate::output::contour`]) so both read alike; knows nothing of
//! studies.

use super::contour::zero_contour_segments;
use super::html::escape;
use super::plot::heatmap::cell_edges;
use super::plot::ticks::{nice_ticks, tick_formatter};
use super::plot::{diverging_colour, MISSING, PALETTE};
use crate::engine::Status;
use std::fmt::Write;

const W: f64 = 960.0;
const H: f64 = 560.0;
const LEFT: f64 = 90.0;
const TOP: f64 = 46.0;
const BOTTOM: f64 = H - 78.0;

/// One cell of a [`HeatFigure`]: its value (NaN: none), what its tooltip says, its status.
#[derive(Debug, Clone)]
pub struct Cell {
    pub value: f64,
    pub title: String,
    pub status: Option<Status>,
}

/// A heat map of `cells[iy][ix]` at centres (`xs[ix]`, `ys[iy]`) on the diverging colour map
/// centred on `centre`, each cell with its tooltip; unsettled cells carry a ring, diverged ones a
/// cross. The centre, the bar's range and the contour mean what they mean in
/// [`crate::output::plot::HeatMap`].
pub struct HeatFigure<'a> {
    pub id: &'a str,
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub colorbar_label: &'a str,
    pub xs: &'a [f64],
    pub ys: &'a [f64],
    pub cells: &'a [Vec<Cell>],
    /// The level set `value = centre`, drawn black with this hover text; `None`: no contour.
    pub contour: Option<&'a str>,
    pub centre: f64,
    pub range: Option<(f64, f64)>,
}

/// The contour of a velocity map (v = 0 is where the feed changes direction).
pub const REVERSAL: Option<&str> = Some("v = 0 (the reversal)");

/// One marker of a [`Curve`]: position, half-length of its error bar (NaN: none), tooltip and
/// status. A marker with no finite y (a diverged point) is drawn as a cross on the x axis.
#[derive(Debug, Clone)]
pub struct Marker {
    pub x: f64,
    pub y: f64,
    pub err: f64,
    pub title: String,
    pub status: Option<Status>,
}

/// A series of markers, joined by a line when `line` holds (broken at markers with no value).
#[derive(Debug, Clone)]
pub struct Curve {
    pub label: String,
    pub markers: Vec<Marker>,
    pub line: bool,
}

/// A grey line under a [`LineFigure`]'s markers with its own hover text (a branch through the
/// dots of the runs it joins); `label` is written on it, at its middle.
#[derive(Debug, Clone)]
pub struct Trace {
    pub label: String,
    pub title: String,
    pub points: Vec<(f64, f64)>,
}

/// The traces' colour and legend text, neutral so the markers keep their colours.
const TRACE_GREY: &str = "#969696";

/// A line plot of [`Curve`]s with a legend, horizontal reference lines and labelled vertical
/// markers (natural frequencies, say).
pub struct LineFigure<'a> {
    pub id: &'a str,
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub curves: &'a [Curve],
    pub hlines: &'a [f64],
    pub vlines: &'a [(f64, String)],
}

fn hex(c: plotters::style::RGBColor) -> String {
    format!("#{:02x}{:02x}{:02x}", c.0, c.1, c.2)
}

fn f(v: f64) -> String {
    format!("{v:.2}")
}

fn status_name(s: Option<Status>) -> &'static str {
    s.map_or("none", |s| s.name())
}

/// A linear map from data to pixels.
#[derive(Clone, Copy)]
struct Scale {
    d0: f64,
    d1: f64,
    p0: f64,
    p1: f64,
}

impl Scale {
    fn new((d0, d1): (f64, f64), p0: f64, p1: f64) -> Scale {
        Scale { d0, d1, p0, p1 }
    }
    fn at(&self, v: f64) -> f64 {
        self.p0 + (v - self.d0) / (self.d1 - self.d0) * (self.p1 - self.p0)
    }
}

fn span(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if lo > hi {
        None
    } else if hi > lo {
        Some((lo, hi))
    } else {
        let pad = if lo != 0.0 { 0.05 * lo.abs() } else { 0.5 };
        Some((lo - pad, hi + pad))
    }
}

fn open(out: &mut String, id: &str, title: &str) {
    let _ = writeln!(
        out,
        "<svg class=\"figure report-figure\" id=\"{}\" width=\"{W}\" height=\"{H}\" viewBox=\"0 0 {W} {H}\" font-family=\"sans-serif\">",
        escape(id)
    );
    let _ = writeln!(
        out,
        "<rect width=\"{W}\" height=\"{H}\" fill=\"#ffffff\"/><text x=\"{}\" y=\"26\" font-size=\"18\" text-anchor=\"middle\">{}</text>",
        W / 2.0,
        escape(title)
    );
}

/// Frame, ticks with labels and axis titles of the plot area.
fn axes(out: &mut String, sx: Scale, sy: Scale, xt: &[f64], yt: &[f64], xl: &str, yl: &str) {
    let (x0, x1, y0, y1) = (sx.p0, sx.p1, sy.p0, sy.p1);
    let _ = writeln!(
        out,
        "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#444\"/>",
        f(x0),
        f(y1),
        f(x1 - x0),
        f(y0 - y1)
    );
    let fx = tick_formatter(sx.d1 - sx.d0);
    let fy = tick_formatter(sy.d1 - sy.d0);
    out.push_str("<g font-size=\"13\" fill=\"#222\">\n");
    for &t in xt {
        let p = sx.at(t);
        let _ = writeln!(
            out,
            "<line x1=\"{p:.2}\" y1=\"{y0:.2}\" x2=\"{p:.2}\" y2=\"{:.2}\" stroke=\"#444\"/><text x=\"{p:.2}\" y=\"{:.2}\" text-anchor=\"middle\">{}</text>",
            y0 + 5.0,
            y0 + 20.0,
            escape(&fx(&t).replace('-', "−"))
        );
    }
    for &t in yt {
        let p = sy.at(t);
        let _ = writeln!(
            out,
            "<line x1=\"{:.2}\" y1=\"{p:.2}\" x2=\"{x0:.2}\" y2=\"{p:.2}\" stroke=\"#444\"/><text x=\"{:.2}\" y=\"{:.2}\" text-anchor=\"end\">{}</text>",
            x0 - 5.0,
            x0 - 8.0,
            p + 4.5,
            escape(&fy(&t).replace('-', "−"))
        );
    }
    out.push_str("</g>\n");
    let _ = writeln!(
        out,
        "<text x=\"{:.2}\" y=\"{:.2}\" font-size=\"15\" text-anchor=\"middle\">{}</text>",
        0.5 * (x0 + x1),
        y0 + 44.0,
        escape(xl)
    );
    let (cx, cy) = (22.0, 0.5 * (y0 + y1));
    let _ = writeln!(
        out,
        "<text x=\"{cx}\" y=\"{cy:.2}\" font-size=\"15\" text-anchor=\"middle\" transform=\"rotate(-90 {cx} {cy:.2})\">{}</text>",
        escape(yl)
    );
}

/// The key to the marks, under the x axis title.
fn mark_key(out: &mut String, unsettled: bool, diverged: bool, missing: bool) {
    let mut x = LEFT;
    let y = H - 12.0;
    out.push_str("<g font-size=\"13\" fill=\"#222\" class=\"mark-key\">\n");
    if unsettled {
        let _ = writeln!(
            out,
            "<circle cx=\"{:.2}\" cy=\"{:.2}\" r=\"5\" fill=\"none\" stroke=\"#000\" stroke-width=\"2\"/><text x=\"{:.2}\" y=\"{:.2}\">unsettled (no steady state within t_settle)</text>",
            x + 5.0,
            y - 4.0,
            x + 15.0,
            y
        );
        x += 320.0;
    }
    if diverged {
        cross(out, x + 5.0, y - 4.0, 5.0, "#000");
        let _ = writeln!(
            out,
            "<text x=\"{:.2}\" y=\"{y:.2}\">diverged (no value)</text>",
            x + 15.0
        );
        x += 170.0;
    }
    if missing {
        let _ = writeln!(
            out,
            "<rect x=\"{x:.2}\" y=\"{:.2}\" width=\"10\" height=\"10\" fill=\"{}\"/><text x=\"{:.2}\" y=\"{y:.2}\">no value</text>",
            y - 9.0,
            hex(MISSING),
            x + 15.0
        );
    }
    out.push_str("</g>\n");
}

fn cross(out: &mut String, cx: f64, cy: f64, r: f64, colour: &str) {
    let _ = writeln!(
        out,
        "<path d=\"M{:.2} {:.2}L{:.2} {:.2}M{:.2} {:.2}L{:.2} {:.2}\" stroke=\"{colour}\" stroke-width=\"2\" fill=\"none\"/>",
        cx - r,
        cy - r,
        cx + r,
        cy + r,
        cx - r,
        cy + r,
        cx + r,
        cy - r
    );
}

/// Ticks at the centres when there are few (a feed-mass axis of three values), else round ones.
fn centre_or_nice_ticks(centres: &[f64], (lo, hi): (f64, f64), target: usize) -> Vec<f64> {
    if centres.len() <= 12 {
        centres.to_vec()
    } else {
        nice_ticks(lo, hi, target)
    }
}

impl HeatFigure<'_> {
    /// The figure's SVG text, or `None` when it has no cells or a shape that does not match.
    pub fn svg(&self) -> Option<String> {
        let (xs, ys) = (self.xs, self.ys);
        if xs.is_empty()
            || ys.is_empty()
            || xs.iter().chain(ys).any(|v| !v.is_finite())
            || self.cells.len() != ys.len()
            || self.cells.iter().any(|r| r.len() != xs.len())
        {
            return None;
        }
        let (xe, ye) = (cell_edges(xs), cell_edges(ys));
        let sx = Scale::new(span(xe.iter().copied())?, LEFT, W - 170.0);
        let sy = Scale::new(span(ye.iter().copied())?, BOTTOM, TOP);
        let centre = self.centre;
        let half = match self.range {
            Some((lo, hi)) => (lo - centre).abs().max((hi - centre).abs()),
            None => self
                .cells
                .iter()
                .flatten()
                .map(|c| c.value)
                .filter(|v| v.is_finite())
                .fold(0.0f64, |m, v| m.max((v - centre).abs())),
        };
        let half = if half > 0.0 && half.is_finite() {
            half
        } else {
            1.0
        };
        let colour = |v: f64| hex(diverging_colour((v - centre) / half));
        let mut out = String::new();
        open(&mut out, self.id, self.title);
        let (mut any_unsettled, mut any_diverged, mut any_missing) = (false, false, false);
        out.push_str("<g class=\"cells\">\n");
        for (j, row) in self.cells.iter().enumerate() {
            for (i, c) in row.iter().enumerate() {
                let (px0, px1) = (sx.at(xe[i]), sx.at(xe[i + 1]));
                let (py0, py1) = (sy.at(ye[j + 1]), sy.at(ye[j]));
                let fill = if c.value.is_finite() {
                    colour(c.value)
                } else {
                    any_missing |= c.status != Some(Status::Diverged);
                    hex(MISSING)
                };
                let _ = write!(
                    out,
                    "<g class=\"point\" data-status=\"{}\" data-x=\"{}\" data-y=\"{}\"><title>{}</title><rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"{fill}\" stroke=\"#ffffff\" stroke-width=\"0.5\"/>",
                    status_name(c.status),
                    xs[i],
                    ys[j],
                    escape(&c.title),
                    f(px0),
                    f(py0),
                    f(px1 - px0),
                    f(py1 - py0)
                );
                let (cx, cy) = (0.5 * (px0 + px1), 0.5 * (py0 + py1));
                let r = (0.3 * (px1 - px0).min(py1 - py0)).clamp(3.0, 9.0);
                match c.status {
                    Some(Status::Unsettled) => {
                        any_unsettled = true;
                        let _ = write!(
                            out,
                            "<circle class=\"mark unsettled\" cx=\"{}\" cy=\"{}\" r=\"{}\" fill=\"none\" stroke=\"#000\" stroke-width=\"2\"/>",
                            f(cx),
                            f(cy),
                            f(r)
                        );
                    }
                    Some(Status::Diverged) => {
                        any_diverged = true;
                        out.push_str("<g class=\"mark diverged\">");
                        cross(&mut out, cx, cy, r, "#000");
                        out.push_str("</g>");
                    }
                    _ => {}
                }
                out.push_str("</g>\n");
            }
        }
        out.push_str("</g>\n");
        if let Some(contour_title) = self.contour {
            let values: Vec<Vec<f64>> = self
                .cells
                .iter()
                .map(|r| r.iter().map(|c| c.value - centre).collect())
                .collect();
            let segs = zero_contour_segments(xs, ys, &values);
            if !segs.is_empty() {
                out.push_str("<path class=\"contour\" pointer-events=\"none\" stroke=\"#000\" stroke-width=\"2\" fill=\"none\" d=\"");
                for [a, b] in segs {
                    let _ = write!(
                        out,
                        "M{} {}L{} {}",
                        f(sx.at(a.0)),
                        f(sy.at(a.1)),
                        f(sx.at(b.0)),
                        f(sy.at(b.1))
                    );
                }
                let _ = writeln!(out, "\"><title>{}</title></path>", escape(contour_title));
            }
        }
        let xt = centre_or_nice_ticks(xs, (sx.d0, sx.d1), 8);
        let yt = centre_or_nice_ticks(ys, (sy.d0, sy.d1), 6);
        axes(&mut out, sx, sy, &xt, &yt, self.x_label, self.y_label);
        // The colour bar.
        let (bx, bw) = (W - 130.0, 22.0);
        let (bar_lo, bar_hi) = self.range.unwrap_or((centre - half, centre + half));
        let bar = Scale::new((bar_lo, bar_hi), BOTTOM, TOP);
        let levels = 64;
        out.push_str("<g class=\"colorbar\">\n");
        for k in 0..levels {
            let lo = bar_lo + (bar_hi - bar_lo) * k as f64 / levels as f64;
            let hi = bar_lo + (bar_hi - bar_lo) * (k + 1) as f64 / levels as f64;
            let _ = writeln!(
                out,
                "<rect x=\"{bx}\" y=\"{}\" width=\"{bw}\" height=\"{}\" fill=\"{}\"/>",
                f(bar.at(hi)),
                f(bar.at(lo) - bar.at(hi) + 0.3),
                colour(0.5 * (lo + hi))
            );
        }
        let fb = tick_formatter(bar_hi - bar_lo);
        let bar_ticks = match self.range {
            None => [
                centre - half,
                centre - 0.5 * half,
                centre,
                centre + 0.5 * half,
                centre + half,
            ],
            Some(_) => [0.0, 0.25, 0.5, 0.75, 1.0].map(|u| bar_lo + u * (bar_hi - bar_lo)),
        };
        for t in bar_ticks {
            let _ = writeln!(
                out,
                "<text x=\"{}\" y=\"{}\" font-size=\"12\">{}</text>",
                bx + bw + 5.0,
                f(bar.at(t) + 4.0),
                escape(&fb(&t).replace('-', "−"))
            );
        }
        let (cx, cy) = (bx + bw + 62.0, 0.5 * (TOP + BOTTOM));
        let _ = writeln!(
            out,
            "<text x=\"{cx}\" y=\"{cy}\" font-size=\"14\" text-anchor=\"middle\" transform=\"rotate(-90 {cx} {cy})\">{}</text>\n</g>",
            escape(self.colorbar_label)
        );
        mark_key(&mut out, any_unsettled, any_diverged, any_missing);
        out.push_str("</svg>");
        Some(out)
    }
}

impl LineFigure<'_> {
    /// The figure's SVG text, or `None` when no marker has a finite position.
    pub fn svg(&self) -> Option<String> {
        self.svg_with(&[], "")
    }

    /// As [`svg`](Self::svg), with `traces` drawn under the markers (each a `g.trace` with its
    /// `<title>`) and, when there are any, one legend entry `trace_legend` for them all.
    pub fn svg_with(&self, traces: &[Trace], trace_legend: &str) -> Option<String> {
        let all = || self.curves.iter().flat_map(|c| c.markers.iter());
        let (x0, x1) = span(all().map(|m| m.x))?;
        let has_value = |m: &&Marker| m.x.is_finite() && m.y.is_finite();
        let ys = all()
            .filter(has_value)
            .flat_map(|m| {
                let e = if m.err.is_finite() { m.err.abs() } else { 0.0 };
                [m.y - e, m.y + e]
            })
            .chain(self.hlines.iter().copied())
            .chain(traces.iter().flat_map(|t| t.points.iter().map(|p| p.1)));
        let (y0, y1) = span(ys).unwrap_or((-0.5, 0.5));
        let pad_x = 0.03 * (x1 - x0);
        let pad_y = 0.06 * (y1 - y0);
        let right = W - 230.0;
        let sx = Scale::new((x0 - pad_x, x1 + pad_x), LEFT, right);
        let sy = Scale::new((y0 - pad_y, y1 + pad_y), BOTTOM, TOP);
        let mut out = String::new();
        open(&mut out, self.id, self.title);
        let xt = nice_ticks(sx.d0, sx.d1, 8);
        let yt = nice_ticks(sy.d0, sy.d1, 6);
        out.push_str("<g stroke=\"#e6e6e6\">\n");
        for &t in &yt {
            let _ = writeln!(
                out,
                "<line x1=\"{}\" x2=\"{}\" y1=\"{p}\" y2=\"{p}\"/>",
                f(LEFT),
                f(right),
                p = f(sy.at(t))
            );
        }
        out.push_str("</g>\n");
        for &h in self.hlines {
            if h.is_finite() && h >= sy.d0 && h <= sy.d1 {
                let _ = writeln!(
                    out,
                    "<line x1=\"{}\" x2=\"{}\" y1=\"{p}\" y2=\"{p}\" stroke=\"#5a5a5a\"/>",
                    f(LEFT),
                    f(right),
                    p = f(sy.at(h))
                );
            }
        }
        let mut label_row = 0;
        for (x, label) in self.vlines {
            if !(x.is_finite() && *x >= sx.d0 && *x <= sx.d1) {
                continue;
            }
            let p = f(sx.at(*x));
            let _ = writeln!(
                out,
                "<line x1=\"{p}\" x2=\"{p}\" y1=\"{}\" y2=\"{}\" stroke=\"#3c3c3c\" stroke-dasharray=\"6 4\"><title>{}</title></line><text x=\"{}\" y=\"{}\" font-size=\"12\" fill=\"#3c3c3c\">{}</text>",
                f(TOP),
                f(BOTTOM),
                escape(label),
                f(sx.at(*x) + 3.0),
                f(TOP + 14.0 + 15.0 * (label_row % 3) as f64),
                escape(label)
            );
            label_row += 1;
        }
        for t in traces {
            let drawn: Vec<(f64, f64)> = t
                .points
                .iter()
                .filter(|p| p.0.is_finite() && p.1.is_finite())
                .map(|&(x, y)| (sx.at(x), sy.at(y)))
                .collect();
            if drawn.len() < 2 {
                continue;
            }
            let d: String = drawn
                .iter()
                .enumerate()
                .map(|(i, (x, y))| format!("{}{} {}", if i == 0 { "M" } else { "L" }, f(*x), f(*y)))
                .collect();
            let k = drawn.len() / 2;
            let (lx, ly) = (
                0.5 * (drawn[k - 1].0 + drawn[k].0),
                0.5 * (drawn[k - 1].1 + drawn[k].1),
            );
            // A wide transparent stroke under the thin one makes the line easy to hover.
            let _ = writeln!(
                out,
                "<g class=\"trace\"><title>{}</title><path d=\"{d}\" stroke=\"#000\" stroke-opacity=\"0\" stroke-width=\"9\" fill=\"none\"/><path d=\"{d}\" stroke=\"{TRACE_GREY}\" stroke-width=\"1.5\" fill=\"none\"/><text x=\"{}\" y=\"{}\" font-size=\"11\" fill=\"#6e6e6e\">{}</text></g>",
                escape(&t.title),
                f(lx + 3.0),
                f(ly - 5.0),
                escape(&t.label)
            );
        }
        let (mut any_unsettled, mut any_diverged) = (false, false);
        for (k, c) in self.curves.iter().enumerate() {
            let colour = hex(PALETTE[k % PALETTE.len()]);
            if c.line {
                let mut d = String::new();
                let mut pen_down = false;
                for m in &c.markers {
                    if has_value(&m) {
                        let _ = write!(
                            d,
                            "{}{} {}",
                            if pen_down { "L" } else { "M" },
                            f(sx.at(m.x)),
                            f(sy.at(m.y))
                        );
                        pen_down = true;
                    } else {
                        pen_down = false;
                    }
                }
                if !d.is_empty() {
                    let _ = writeln!(
                        out,
                        "<path d=\"{d}\" stroke=\"{colour}\" stroke-width=\"2\" fill=\"none\" pointer-events=\"none\"/>"
                    );
                }
            }
            let _ = writeln!(
                out,
                "<g class=\"curve\" data-label=\"{}\">",
                escape(&c.label)
            );
            for m in &c.markers {
                let _ = write!(
                    out,
                    "<g class=\"point\" data-status=\"{}\" data-x=\"{}\" data-y=\"{}\"><title>{}</title>",
                    status_name(m.status),
                    m.x,
                    m.y,
                    escape(&m.title)
                );
                if has_value(&m) {
                    let (px, py) = (sx.at(m.x), sy.at(m.y));
                    if m.err.is_finite() && m.err > 0.0 {
                        let (lo, hi) = (sy.at(m.y - m.err.abs()), sy.at(m.y + m.err.abs()));
                        let _ = write!(
                            out,
                            "<path d=\"M{px:.2} {lo:.2}L{px:.2} {hi:.2}M{:.2} {lo:.2}L{:.2} {lo:.2}M{:.2} {hi:.2}L{:.2} {hi:.2}\" stroke=\"{colour}\"/>",
                            px - 3.0,
                            px + 3.0,
                            px - 3.0,
                            px + 3.0
                        );
                    }
                    if m.status == Some(Status::Unsettled) {
                        any_unsettled = true;
                        let _ = write!(
                            out,
                            "<circle class=\"mark unsettled\" cx=\"{px:.2}\" cy=\"{py:.2}\" r=\"7\" fill=\"#ffffff\" stroke=\"#000\" stroke-width=\"2\"/><circle cx=\"{px:.2}\" cy=\"{py:.2}\" r=\"3\" fill=\"{colour}\"/>"
                        );
                    } else {
                        let _ = write!(
                            out,
                            "<circle cx=\"{px:.2}\" cy=\"{py:.2}\" r=\"5\" fill=\"{colour}\"/>"
                        );
                    }
                } else if m.x.is_finite() {
                    any_diverged |= m.status == Some(Status::Diverged);
                    out.push_str("<g class=\"mark diverged\">");
                    cross(&mut out, sx.at(m.x), BOTTOM - 8.0, 6.0, &colour);
                    out.push_str("</g>");
                }
                out.push_str("</g>\n");
            }
            out.push_str("</g>\n");
            let ly = TOP + 10.0 + 24.0 * k as f64;
            let _ = writeln!(
                out,
                "<line x1=\"{}\" x2=\"{}\" y1=\"{ly}\" y2=\"{ly}\" stroke=\"{colour}\" stroke-width=\"2\"/><circle cx=\"{}\" cy=\"{ly}\" r=\"4\" fill=\"{colour}\"/><text x=\"{}\" y=\"{}\" font-size=\"14\">{}</text>",
                right + 16.0,
                right + 44.0,
                right + 30.0,
                right + 52.0,
                ly + 5.0,
                escape(&c.label)
            );
        }
        if traces.iter().any(|t| t.points.len() >= 2) && !trace_legend.is_empty() {
            let ly = TOP + 10.0 + 24.0 * self.curves.len() as f64;
            let _ = writeln!(
                out,
                "<line x1=\"{}\" x2=\"{}\" y1=\"{ly}\" y2=\"{ly}\" stroke=\"{TRACE_GREY}\" stroke-width=\"1.5\"/><text x=\"{}\" y=\"{}\" font-size=\"14\">{}</text>",
                right + 16.0,
                right + 44.0,
                right + 52.0,
                ly + 5.0,
                escape(trace_legend)
            );
        }
        axes(&mut out, sx, sy, &xt, &yt, self.x_label, self.y_label);
        mark_key(&mut out, any_unsettled, any_diverged, false);
        out.push_str("</svg>");
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(value: f64, status: Status) -> Cell {
        Cell {
            value,
            title: format!("v = {value} <{}>", status.name()),
            status: Some(status),
        }
    }

    #[test]
    fn every_cell_has_its_title_and_marks_follow_the_status() {
        // The left column of cells crosses zero; the right one has a missing corner.
        let cells = vec![
            vec![
                cell(-1.0, Status::Ok),
                cell(1.0, Status::Unsettled),
                cell(2.0, Status::Ok),
            ],
            vec![
                cell(-1.0, Status::Ok),
                cell(1.0, Status::Ok),
                cell(f64::NAN, Status::Diverged),
            ],
        ];
        let svg = HeatFigure {
            id: "m",
            title: "t",
            x_label: "x",
            y_label: "y",
            colorbar_label: "v",
            xs: &[1.0, 2.0, 3.0],
            ys: &[10.0, 20.0],
            cells: &cells,
            contour: REVERSAL,
            centre: 0.0,
            range: None,
        }
        .svg()
        .unwrap();
        assert_eq!(svg.matches("<g class=\"point\"").count(), 6);
        assert!(svg.contains("<title>v = 1 &lt;unsettled&gt;</title>"));
        assert_eq!(svg.matches("class=\"mark unsettled\"").count(), 1);
        assert_eq!(svg.matches("class=\"mark diverged\"").count(), 1);
        assert!(svg.contains("class=\"contour\""));
        assert!(!svg.contains("http"));
        let bad = HeatFigure {
            cells: &cells[..1],
            ..HeatFigure {
                id: "m",
                title: "t",
                x_label: "x",
                y_label: "y",
                colorbar_label: "v",
                xs: &[1.0, 2.0, 3.0],
                ys: &[10.0, 20.0],
                cells: &cells,
                contour: None,
                centre: 0.0,
                range: None,
            }
        };
        assert!(
            bad.svg().is_none(),
            "a shape that does not match is refused"
        );
    }

    #[test]
    fn a_line_figure_titles_every_marker_and_crosses_a_diverged_one() {
        let m = |x: f64, y: f64, status| Marker {
            x,
            y,
            err: 0.1,
            title: format!("x = {x}"),
            status: Some(status),
        };
        let curves = [Curve {
            label: "a".into(),
            markers: vec![
                m(1.0, 0.5, Status::Ok),
                m(2.0, f64::NAN, Status::Diverged),
                m(3.0, -0.5, Status::Unsettled),
            ],
            line: true,
        }];
        let svg = LineFigure {
            id: "l",
            title: "t",
            x_label: "x",
            y_label: "y",
            curves: &curves,
            hlines: &[0.0],
            vlines: &[(2.5, "ω₁".into())],
        }
        .svg()
        .unwrap();
        for x in [1, 2, 3] {
            assert!(svg.contains(&format!("<title>x = {x}</title>")), "{x}");
        }
        assert_eq!(svg.matches("class=\"mark diverged\"").count(), 1);
        assert_eq!(svg.matches("class=\"mark unsettled\"").count(), 1);
        // The line breaks at the diverged marker: two moves, no line across it.
        let path = svg.split("<path d=\"").nth(1).unwrap();
        assert_eq!(path.split('"').next().unwrap().matches('M').count(), 2);
        let empty: [Curve; 0] = [];
        assert!(LineFigure {
            curves: &empty,
            ..LineFigure {
                id: "l",
                title: "t",
                x_label: "x",
                y_label: "y",
                curves: &curves,
                hlines: &[],
                vlines: &[],
            }
        }
        .svg()
        .is_none());
    }

    #[test]
    fn traces_lie_under_the_markers_with_their_titles_and_one_legend_entry() {
        let curves = [Curve {
            label: "a".into(),
            markers: vec![Marker {
                x: 1.0,
                y: 0.5,
                err: f64::NAN,
                title: "dot".into(),
                status: Some(Status::Ok),
            }],
            line: false,
        }];
        let trace = |label: &str, points: Vec<(f64, f64)>| Trace {
            label: label.into(),
            title: format!("{label} <hover>"),
            points,
        };
        let traces = [
            trace("b0", vec![(0.0, 0.0), (1.0, 0.5), (2.0, 2.0)]),
            trace("b1", vec![(1.0, 1.0)]),
        ];
        let svg = LineFigure {
            id: "l",
            title: "t",
            x_label: "x",
            y_label: "y",
            curves: &curves,
            hlines: &[],
            vlines: &[],
        }
        .svg_with(&traces, "branch")
        .unwrap();
        assert_eq!(svg.matches("<g class=\"trace\">").count(), 1, "{svg}");
        assert!(svg.contains("<title>b0 &lt;hover&gt;</title>"));
        assert!(svg.find("class=\"trace\"").unwrap() < svg.find("<title>dot</title>").unwrap());
        assert_eq!(svg.matches(">branch</text>").count(), 1);
        // The trace's top, beyond every marker, is inside the y axis.
        assert!(
            svg.contains(">2</text>") || svg.contains(">2.0</text>"),
            "{svg}"
        );
    }
}
