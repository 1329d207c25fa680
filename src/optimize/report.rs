//! `report.html` of an optimisation folder: what was searched and how it converged (the best
//! objective per generation and so far), the best design against the machine it started from
//! (every metric, each constraint's margin for both, v(ω) per feed mass for both), and the files.
//! Rendered by `vibromap optimize` at the end of a run from what it judged, written before
//! `best.toml` (the folder's "finished" mark), so a finished folder always has its report.

use super::{Metrics, Optimize, Score, METRICS};
use crate::output::html::{number, Page};
use crate::output::report_svg::{Curve, LineFigure, Marker};
use crate::output::results::PointRow;

/// One judged design of the report: its variable values, metrics and verdict, and its map.
pub struct Judged<'a> {
    pub values: &'a [f64],
    pub metrics: &'a Metrics,
    pub score: Score,
    pub points: &'a [PointRow],
}

/// One candidate of the history, as the convergence figure needs it.
pub struct Evaluation {
    pub generation: u32,
    pub score: Score,
}

/// Per generation: the generation's best feasible objective and the best so far (NaN before the
/// first feasible design).
pub fn convergence(history: &[Evaluation]) -> Vec<(u32, f64, f64)> {
    let last = history.iter().map(|e| e.generation).max();
    let mut so_far = f64::NAN;
    (0..last.map_or(0, |g| g + 1))
        .map(|g| {
            let this = history
                .iter()
                .filter(|e| e.generation == g && e.score.feasible)
                .map(|e| e.score.objective)
                .fold(f64::NAN, f64::max);
            so_far = so_far.max(this);
            (g, this, so_far)
        })
        .collect()
}

/// How far `value` is inside `[min, max]` (positive) or outside it (negative), in the metric's
/// unit: the smaller of the two distances to the bounds given.
pub fn margin(value: f64, min: Option<f64>, max: Option<f64>) -> f64 {
    let lo = min.map_or(f64::INFINITY, |m| value - m);
    let hi = max.map_or(f64::INFINITY, |m| m - value);
    lo.min(hi)
}

fn shown(v: f64) -> String {
    if v.is_finite() {
        number(v, 6)
    } else {
        "–".into()
    }
}

pub fn render(
    opt: &Optimize,
    history: &[Evaluation],
    best: &Judged,
    start: &Judged,
) -> anyhow::Result<String> {
    let mut page = Page::new(&format!("vibromap report: optimisation `{}`", opt.name));
    summary(&mut page, opt, history, best);
    convergence_section(&mut page, history);
    against_the_start(&mut page, opt, best, start);
    velocity_maps(&mut page, best, start);
    page.section("files", "Files");
    page.file_links(&[
        (
            "optimize.toml".into(),
            "the optimisation file as given".into(),
        ),
        (
            "history.csv".into(),
            "every candidate: values, metrics, verdict".into(),
        ),
        (
            "best.toml".into(),
            "the best design as a parameter file (--config)".into(),
        ),
        (
            "best/report.html".into(),
            "the best design's map at full resolution".into(),
        ),
        (
            "start/report.html".into(),
            "the starting machine's map, for comparison".into(),
        ),
    ]);
    Ok(page.finish())
}

fn summary(page: &mut Page, opt: &Optimize, history: &[Evaluation], best: &Judged) {
    page.section("summary", "Summary");
    let feasible = history.iter().filter(|e| e.score.feasible).count();
    let mut rows: Vec<(&str, &str, String)> = vec![
        ("version", "vibromap", env!("CARGO_PKG_VERSION").to_string()),
        (
            "search",
            "search",
            format!(
                "{}, {} generations × {} designs, seed {}",
                opt.algorithm.name.label(),
                opt.algorithm.generations,
                opt.population(),
                opt.algorithm.seed
            ),
        ),
        (
            "evaluations",
            "designs judged",
            format!("{} ({feasible} feasible)", history.len()),
        ),
        (
            "objective",
            "best objective",
            format!(
                "{} (larger is better: a minimised metric is negated)",
                shown(best.score.objective)
            ),
        ),
    ];
    let values: Vec<String> = opt
        .variables
        .iter()
        .zip(best.values)
        .map(|((k, _), v)| format!("{k} = {}", number(*v, 8)))
        .collect();
    rows.push(("best", "best design", values.join(", ")));
    page.key_values(&rows);
}

fn convergence_section(page: &mut Page, history: &[Evaluation]) {
    page.section("convergence", "Convergence");
    let per_generation = convergence(history);
    let curve = |label: &str, pick: fn(&(u32, f64, f64)) -> f64| Curve {
        label: label.into(),
        markers: per_generation
            .iter()
            .map(|c| Marker {
                x: c.0 as f64,
                y: pick(c),
                err: 0.0,
                title: format!("generation {}: {}", c.0, shown(pick(c))),
                status: None,
            })
            .collect(),
        line: true,
    };
    let curves = [
        curve("best so far", |c| c.2),
        curve("best of the generation", |c| c.1),
    ];
    if let Some(svg) = (LineFigure {
        id: "convergence",
        title: "The objective of the best feasible design, per generation",
        x_label: "generation",
        y_label: "objective",
        curves: &curves,
        hlines: &[],
        vlines: &[],
    })
    .svg()
    {
        page.figure(
            &svg,
            "A generation with no feasible design has no marker.",
            Some("history.csv"),
        );
    } else {
        page.paragraph("No feasible design in any generation: nothing to draw.");
    }
}

fn against_the_start(page: &mut Page, opt: &Optimize, best: &Judged, start: &Judged) {
    page.section("against", "The best design against the starting machine");
    let mut headers = vec!["".to_string(), "best".to_string(), "start".to_string()];
    headers.extend(["constraint", "margin (best)", "margin (start)"].map(String::from));
    let mut rows: Vec<(String, Vec<String>)> = opt
        .variables
        .iter()
        .enumerate()
        .map(|(i, (k, _))| {
            (
                String::new(),
                vec![
                    k.clone(),
                    number(best.values[i], 8),
                    number(start.values[i], 8),
                    String::new(),
                    String::new(),
                    String::new(),
                ],
            )
        })
        .collect();
    for (k, what) in METRICS {
        let b = best.metrics.values[k];
        let s = start.metrics.values[k];
        let bound = opt.constraints.iter().find(|(c, _)| c == k).map(|(_, b)| b);
        let (text, mb, ms) = match bound {
            Some(bd) => (
                match (bd.min, bd.max) {
                    (Some(lo), Some(hi)) => format!("{} … {}", number(lo, 6), number(hi, 6)),
                    (Some(lo), None) => format!("≥ {}", number(lo, 6)),
                    (None, Some(hi)) => format!("≤ {}", number(hi, 6)),
                    (None, None) => String::new(),
                },
                shown(margin(b, bd.min, bd.max)),
                shown(margin(s, bd.min, bd.max)),
            ),
            None => (String::new(), String::new(), String::new()),
        };
        let class = match bound {
            Some(bd) if margin(b, bd.min, bd.max) < 0.0 || !b.is_finite() => "diverged",
            _ => "",
        };
        rows.push((
            class.into(),
            vec![format!("{k}: {what}"), shown(b), shown(s), text, mb, ms],
        ));
    }
    rows.push((
        String::new(),
        vec![
            "verdict".into(),
            if best.score.feasible {
                "feasible"
            } else {
                "infeasible"
            }
            .into(),
            if start.score.feasible {
                "feasible"
            } else {
                "infeasible"
            }
            .into(),
            String::new(),
            String::new(),
            String::new(),
        ],
    ));
    page.table("against", &headers, &rows, false);
    page.paragraph("Both machines judged on the same operating set at the best map's resolution (`best_omega`, else the operating grid); a margin is the distance inside the constraint's bounds, negative outside them.");
}

fn velocity_maps(page: &mut Page, best: &Judged, start: &Judged) {
    page.section("maps", "v(ω) per feed mass");
    let mut masses: Vec<f64> = best.points.iter().map(|p| p.feed_mass).collect();
    masses.sort_by(f64::total_cmp);
    masses.dedup();
    let curve = |label: &str, points: &[PointRow], m: f64| Curve {
        label: format!("{label}, {} kg", number(m, 6)),
        markers: points
            .iter()
            .filter(|p| p.feed_mass == m)
            .map(|p| Marker {
                x: p.omega_ss,
                y: p.velocity_mean,
                err: p.velocity_stderr,
                title: format!(
                    "{label}: m = {} kg, ω = {} rad/s: v = {} m/s",
                    number(m, 6),
                    number(p.omega_ss, 8),
                    number(p.velocity_mean, 4)
                ),
                status: Some(p.status),
            })
            .collect(),
        line: true,
    };
    let curves: Vec<Curve> = masses
        .iter()
        .flat_map(|&m| {
            [
                curve("best", best.points, m),
                curve("start", start.points, m),
            ]
        })
        .collect();
    if let Some(svg) = (LineFigure {
        id: "maps",
        title: "Transport velocity of the best design and of the starting machine",
        x_label: "ω_ss (rad/s)",
        y_label: "v (m/s)",
        curves: &curves,
        hlines: &[0.0],
        vlines: &[],
    })
    .svg()
    {
        page.figure(&svg, "From best/points.csv and start/points.csv.", None);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn eval(generation: u32, objective: f64, feasible: bool) -> Evaluation {
        Evaluation {
            generation,
            score: Score {
                objective,
                feasible,
                violation: if feasible { 0.0 } else { 1.0 },
            },
        }
    }

    #[test]
    fn convergence_keeps_the_best_so_far_and_skips_infeasible_designs() {
        let h = [
            eval(0, 5.0, false),
            eval(0, 1.0, true),
            eval(1, 0.5, true),
            eval(2, 9.0, false),
            eval(3, 2.0, true),
        ];
        let c = convergence(&h);
        assert_eq!(c.len(), 4);
        assert_eq!((c[0].1, c[0].2), (1.0, 1.0));
        assert_eq!((c[1].1, c[1].2), (0.5, 1.0));
        assert!(c[2].1.is_nan() && c[2].2 == 1.0);
        assert_eq!((c[3].1, c[3].2), (2.0, 2.0));
    }

    #[test]
    fn a_margin_is_the_distance_inside_the_nearer_bound() {
        assert_eq!(margin(2.0, Some(1.0), Some(5.0)), 1.0);
        assert_eq!(margin(4.5, Some(1.0), Some(5.0)), 0.5);
        assert_eq!(margin(6.0, None, Some(5.0)), -1.0);
        assert_eq!(margin(0.5, Some(1.0), None), -0.5);
    }
}
