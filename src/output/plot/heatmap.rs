//! Heat maps: cells at sample centres coloured on a diverging map centred on 0 (or on a chosen
//! level), missing cells grey, a colour bar, optionally the level set of the centre
//! ([`crate::output::contour`]) and vertical markers.

use super::{PlotError, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

use super::emit::{plot_err, write_both};
use super::ticks::tick_formatter;
use super::{draw_markers, nondegenerate, text, VMarker, SIZE};
use crate::output::contour::zero_contour_segments;

/// A heat map of `values[iy][ix]` at cell centres (`xs[ix]`, `ys[iy]`) with a diverging colour map
/// centred on `centre` (0 unless set; symmetric, ± the largest |value − centre|), NaN cells grey,
/// a colour bar, optionally the level set `value = centre` as a black line, and vertical
/// `markers`. [`HeatMap::write`] draws it.
#[derive(Debug, Clone, Copy, Default)]
pub struct HeatMap<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub xs: &'a [f64],
    pub ys: &'a [f64],
    /// One row per y, one entry per x.
    pub values: &'a [Vec<f64>],
    pub colorbar_label: &'a str,
    /// Draw the level set `value = centre` (v = 0 for a velocity map) as a black line.
    pub zero_contour: bool,
    /// Further level sets drawn as thin grey lines (e.g. ± a band threshold).
    pub level_contours: &'a [f64],
    pub markers: &'a [VMarker],
    /// The value drawn white, where the colours turn (0 for a velocity; 0.99 for a direction
    /// certainty, so that the uncertain cells are the blue ones and the contour outlines them).
    pub centre: f64,
    /// The colour bar's ends, for a quantity with known bounds (a share in [0.5, 1]); `None`:
    /// centre ± the largest |value − centre|. Colours keep one scale on both sides of the
    /// centre either way, so equal distances from it look alike.
    pub range: Option<(f64, f64)>,
}

impl HeatMap<'_> {
    /// Writes `path_stem.svg` and `path_stem.png` and returns their paths. Errors on empty axes,
    /// non-finite coordinates or a `values` shape that does not match `xs` × `ys`.
    pub fn write(&self, path_stem: &Path) -> Result<[PathBuf; 2]> {
        let HeatMap {
            title,
            x_label,
            y_label,
            xs,
            ys,
            values,
            colorbar_label,
            zero_contour,
            level_contours,
            markers,
            centre,
            range,
        } = *self;
        if xs.is_empty() || ys.is_empty() {
            return Err(PlotError::Nothing {
                title: title.to_string(),
                why: "the heat map has no cells".into(),
            });
        }
        if xs.iter().chain(ys).any(|v| !v.is_finite()) {
            return Err(PlotError::BadHeatMap {
                title: title.to_string(),
                why: "cell coordinates must be finite".into(),
            });
        }
        if values.len() != ys.len() || values.iter().any(|r| r.len() != xs.len()) {
            return Err(PlotError::BadHeatMap {
                title: title.to_string(),
                why: format!("values must have {} rows of {} entries", ys.len(), xs.len()),
            });
        }
        let half = match range {
            Some((lo, hi)) => (lo - centre).abs().max((hi - centre).abs()),
            None => values
                .iter()
                .flatten()
                .filter(|v| v.is_finite())
                .fold(0.0f64, |m, v| m.max((v - centre).abs())),
        };
        let half = if half > 0.0 && half.is_finite() {
            half
        } else {
            1.0
        };
        let spec = HeatSpec {
            title,
            x_label,
            y_label,
            xs,
            ys,
            values,
            colorbar_label,
            zero_contour,
            level_contours,
            markers,
            centre,
            half,
            bar: range.unwrap_or((centre - half, centre + half)),
        };
        write_both(path_stem, |a| draw_heat(a, &spec), |a| draw_heat(a, &spec))
    }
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

/// Cell edges around sample centres: midpoints inside, half a spacing beyond the ends.
pub fn cell_edges(c: &[f64]) -> Vec<f64> {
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
    level_contours: &'a [f64],
    markers: &'a [VMarker],
    /// Colours run from centre − half (full blue) to centre + half (full red).
    centre: f64,
    half: f64,
    /// The colour bar's ends.
    bar: (f64, f64),
}

impl HeatSpec<'_> {
    fn colour(&self, v: f64) -> RGBColor {
        diverging_colour((v - self.centre) / self.half)
    }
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
            let colour = if v.is_finite() { s.colour(v) } else { MISSING };
            Rectangle::new([(xe[i], ye[j]), (xe[i + 1], ye[j + 1])], colour.filled())
        }))
        .map_err(plot_err)?;
    for level in s.level_contours {
        let shifted: Vec<Vec<f64>> = s
            .values
            .iter()
            .map(|row| row.iter().map(|v| v - level).collect())
            .collect();
        let segments = zero_contour_segments(s.xs, s.ys, &shifted);
        chart
            .draw_series(
                segments.into_iter().map(|[a, b]| {
                    PathElement::new(vec![a, b], RGBColor(90, 90, 90).stroke_width(1))
                }),
            )
            .map_err(plot_err)?;
    }
    if s.zero_contour {
        let shifted: Vec<Vec<f64>> = s
            .values
            .iter()
            .map(|row| row.iter().map(|v| v - s.centre).collect())
            .collect();
        let segments = zero_contour_segments(s.xs, s.ys, &shifted);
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
        .build_cartesian_2d(0.0..1.0, s.bar.0..s.bar.1)
        .map_err(plot_err)?;
    let bar_fmt = tick_formatter(s.bar.1 - s.bar.0);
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
    let step = (s.bar.1 - s.bar.0) / levels as f64;
    cb.draw_series((0..levels).map(|k| {
        let lo = s.bar.0 + k as f64 * step;
        Rectangle::new(
            [(0.0, lo), (1.0, lo + step)],
            s.colour(lo + 0.5 * step).filled(),
        )
    }))
    .map_err(plot_err)?;
    root.present().map_err(plot_err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::test_dir::{non_empty, tmpdir};
    use super::*;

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
        let [svg, png] = HeatMap {
            title: "map",
            x_label: "x",
            y_label: "y",
            xs: &xs,
            ys: &ys,
            values: &values,
            colorbar_label: "v (m/s)",
            zero_contour: true,
            markers: &[VMarker::new(12.0, "m")],
            level_contours: &[],
            ..Default::default()
        }
        .write(&dir.join("map"))
        .unwrap();
        assert!(non_empty(&svg) && non_empty(&png));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_malformed_map_is_an_error_and_an_all_missing_one_is_drawn() {
        let dir = tmpdir("heat-empty");
        let stem = dir.join("fig");
        let map = |xs: &[f64], ys: &[f64], values: &[Vec<f64>]| {
            HeatMap {
                title: "t",
                xs,
                ys,
                values,
                zero_contour: true,
                ..Default::default()
            }
            .write(&stem)
        };
        assert!(map(&[], &[], &[]).is_err());
        assert!(map(&[1.0, 2.0], &[1.0], &[vec![1.0]]).is_err());
        assert!(map(&[f64::NAN], &[1.0], &[vec![1.0]]).is_err());
        assert!(!stem.with_extension("svg").exists());
        let [svg, png] = map(&[1.0, 2.0], &[3.0], &[vec![f64::NAN, f64::NAN]]).unwrap();
        assert!(non_empty(&svg) && non_empty(&png));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn cell_edges_lie_halfway_between_centres() {
        assert_eq!(cell_edges(&[1.0, 2.0, 4.0]), vec![0.5, 1.5, 3.0, 5.0]);
        assert_eq!(cell_edges(&[10.0]), vec![9.5, 10.5]);
        assert_eq!(cell_edges(&[0.0]), vec![-0.5, 0.5]);
    }

    #[test]
    fn the_colour_map_is_white_at_zero_and_ordered() {
        assert_eq!(diverging_colour(0.0), RGBColor(247, 247, 247));
        let (neg, pos) = (diverging_colour(-1.0), diverging_colour(1.0));
        assert!(neg.2 > neg.0 && pos.0 > pos.2);
        assert_eq!(diverging_colour(f64::NAN), diverging_colour(0.0));
    }
}
