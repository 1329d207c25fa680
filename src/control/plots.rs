//! The figures of `vibromap lookup` (the paper's Fig. 11 and the ω(mass, velocity) surfaces) and
//! of `vibromap scenario` (Figs. 12–14), drawn with the shared plotting helpers.

use super::law::{ControlLaw, ControlLawFile, FitMethod};
use super::lookup::TableRow;
use super::scenario::{Record, Scenario};
use crate::output::plot::{HeatMap, LinePlot, Series, SeriesStyle};
use std::path::{Path, PathBuf};

fn relative(dir: &Path, paths: [PathBuf; 2], into: &mut Vec<String>) {
    for p in paths {
        into.push(
            p.strip_prefix(dir)
                .unwrap_or(&p)
                .to_string_lossy()
                .into_owned(),
        );
    }
}

fn tag(v: f64) -> String {
    format!("{}{}", if v < 0.0 { "m" } else { "" }, v.abs())
}

/// Fig. 11: ω against feed mass for each target, table points with error bars, the PCHIP curve
/// and the regression line.
pub fn lookup_plots(
    dir: &Path,
    law_file: &ControlLawFile,
    rows: &[TableRow],
) -> anyhow::Result<Vec<String>> {
    let plots = dir.join("plots");
    std::fs::create_dir_all(&plots)?;
    let law = ControlLaw::new(law_file.clone()).map_err(anyhow::Error::msg)?;
    let mut files = Vec::new();
    for c in &law_file.curves {
        let (lo, hi) = (c.feed_mass[0], *c.feed_mass.last().unwrap());
        let fine: Vec<f64> = (0..=200)
            .map(|i| lo + (hi - lo) * i as f64 / 200.0)
            .collect();
        let curve = |m: FitMethod| -> Vec<(f64, f64)> {
            fine.iter()
                .map(|&x| {
                    (
                        x,
                        law.omega(c.direction, c.velocity.abs(), x, m)
                            .unwrap_or(f64::NAN),
                    )
                })
                .collect()
        };
        let flagged: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.target_velocity == c.velocity && r.status == "not-unique")
            .map(|r| (r.feed_mass, r.omega))
            .collect();
        let mut series = vec![
            Series::points(
                "table (lookup)",
                c.feed_mass
                    .iter()
                    .cloned()
                    .zip(c.omega.iter().cloned())
                    .collect(),
            )
            .with_errors(c.omega_uncertainty.clone()),
            Series::line("PCHIP (law)", curve(FitMethod::Pchip)),
            Series::line(
                format!("linear fit, R² = {:.3}", c.linear.r_squared),
                curve(FitMethod::Linear),
            ),
        ];
        if !flagged.is_empty() {
            series.push(Series::points("root not unique", flagged));
        }
        relative(
            dir,
            LinePlot {
                title: &format!(
                    "ω_ss giving {} m/s (to the {}) against feed mass",
                    c.velocity,
                    c.direction.name()
                ),
                x_label: "feed mass (kg)",
                y_label: "ω_ss (rad/s)",
                series: &series,
                ..Default::default()
            }
            .write(&plots.join(format!(
                "law_{}_{}",
                c.direction.name(),
                tag(c.velocity)
            )))?,
            &mut files,
        );
    }
    Ok(files)
}

/// The ω(mass, velocity) surface of one direction as a heat map of ω minus its mean (the shared
/// heat map is diverging, centred on 0).
pub fn surface_plot(
    dir: &Path,
    name: &str,
    masses: &[f64],
    speeds: &[f64],
    omega: &[Vec<f64>],
) -> anyhow::Result<Vec<String>> {
    let plots = dir.join("plots");
    std::fs::create_dir_all(&plots)?;
    let finite: Vec<f64> = omega
        .iter()
        .flatten()
        .cloned()
        .filter(|v| v.is_finite())
        .collect();
    let mean = finite.iter().sum::<f64>() / finite.len().max(1) as f64;
    let values: Vec<Vec<f64>> = omega
        .iter()
        .map(|row| row.iter().map(|v| v - mean).collect())
        .collect();
    let mut files = Vec::new();
    relative(
        dir,
        HeatMap {
            title: &format!(
                "ω_ss(feed mass, velocity), transport to the {name}; colour: ω − {mean:.3} rad/s"
            ),
            x_label: "target velocity (m/s)",
            y_label: "feed mass (kg)",
            xs: speeds,
            ys: masses,
            values: &values,
            colorbar_label: &format!("ω − {mean:.2} (rad/s)"),
            ..Default::default()
        }
        .write(&plots.join(format!("surface_{name}")))?,
        &mut files,
    );
    Ok(files)
}

/// Figs. 12–14 for a scenario run.
pub fn scenario_plots(dir: &Path, sc: &Scenario, r: &[Record]) -> anyhow::Result<Vec<String>> {
    let plots = dir.join("plots");
    std::fs::create_dir_all(&plots)?;
    let mut files = Vec::new();
    let col =
        |f: fn(&Record) -> f64| -> Vec<(f64, f64)> { r.iter().map(|x| (x.t, f(x))).collect() };
    let title = |what: &str| format!("{} — {what}", sc.name);
    let targets: Vec<(f64, String)> = sc
        .target_levels()
        .into_iter()
        .map(|t| (t, format!("target {t} m/s")))
        .collect();
    let mut hl = targets.clone();
    hl.push((0.0, String::new()));
    relative(
        dir,
        LinePlot {
            title: &title("feed velocity (Figs. 12a, 13a)"),
            x_label: "t (s)",
            y_label: "feed velocity (m/s)",
            series: &[
                Series::line(
                    format!("{} ms means", sc.record_every * 1e3),
                    col(|x| x.feed_velocity_interval),
                ),
                Series::line(
                    format!("average, τ = {} s", sc.velocity_filter_tau),
                    col(|x| x.feed_velocity_avg),
                ),
            ],
            hlines: &hl,
            ..Default::default()
        }
        .write(&plots.join("feed_velocity"))?,
        &mut files,
    );
    relative(
        dir,
        LinePlot {
            title: &title("ω_ss (Fig. 12b)"),
            x_label: "t (s)",
            y_label: "rad/s",
            series: &[
                Series::line("ω_ss command", col(|x| x.omega_cmd)),
                Series::line("φ̇", col(|x| x.phidot)),
            ],
            ..Default::default()
        }
        .write(&plots.join("omega"))?,
        &mut files,
    );
    relative(
        dir,
        LinePlot {
            title: &title("feed displacement (Fig. 12b, 13b)"),
            x_label: "t (s)",
            y_label: "mean ξ (m)",
            series: &[Series::line(
                "feed displacement",
                col(|x| x.feed_displacement),
            )],
            ..Default::default()
        }
        .write(&plots.join("feed_displacement"))?,
        &mut files,
    );
    let mut mass = vec![
        Series::line("true", col(|x| x.mass_true)),
        Series::line("from foundation force", col(|x| x.mass_from_force)),
    ];
    if r.iter().any(|x| x.mass_used.is_finite()) {
        mass.push(Series::line("controller signal", col(|x| x.mass_measured)));
        mass.push(Series::line("law input", col(|x| x.mass_used)));
    }
    relative(
        dir,
        LinePlot {
            title: &title("feed mass (Fig. 13b)"),
            x_label: "t (s)",
            y_label: "kg",
            series: &mass,
            ..Default::default()
        }
        .write(&plots.join("feed_mass"))?,
        &mut files,
    );
    let half = 0.5 * sc.duration;
    let orbit = |first: bool| -> Vec<(f64, f64)> {
        r.iter()
            .filter(|x| (x.t < half) == first)
            .map(|x| (x.vx, x.vy))
            .collect()
    };
    relative(
        dir,
        LinePlot {
            title: &title("trough velocity (Fig. 12c)"),
            x_label: "ẋ (m/s)",
            y_label: "ẏ (m/s)",
            series: &[
                Series::new(format!("0 – {half} s"), orbit(true), SeriesStyle::Line),
                Series::new(
                    format!("{half} – {} s", sc.duration),
                    orbit(false),
                    SeriesStyle::Line,
                ),
            ],
            ..Default::default()
        }
        .write(&plots.join("trough_velocity"))?,
        &mut files,
    );
    let forces = |from: f64, to: f64| -> Vec<Series> {
        let pick = |f: fn(&Record) -> f64| -> Vec<(f64, f64)> {
            r.iter()
                .filter(|x| x.t >= from && x.t <= to)
                .map(|x| (x.t, f(x)))
                .collect()
        };
        vec![
            Series::line("F_s2 on trough", pick(|x| x.f_s2)),
            Series::line("F_f2 unbalance", pick(|x| x.f_f2)),
        ]
    };
    relative(
        dir,
        LinePlot {
            title: &title("forces along u2 (Fig. 14a)"),
            x_label: "t (s)",
            y_label: "N",
            series: &forces(0.0, sc.duration),
            ..Default::default()
        }
        .write(&plots.join("forces"))?,
        &mut files,
    );
    for (i, z) in sc.zoom.iter().enumerate() {
        let s = forces(z[0], z[1]);
        if s.iter().all(|x| x.points.is_empty()) {
            continue;
        }
        relative(
            dir,
            LinePlot {
                title: &title(&format!(
                    "forces along u2, {} – {} s (Fig. 14{})",
                    z[0],
                    z[1],
                    ['b', 'c', 'd', 'e'][i.min(3)]
                )),
                x_label: "t (s)",
                y_label: "N",
                series: &s,
                ..Default::default()
            }
            .write(&plots.join(format!("forces_zoom{}", i + 1)))?,
            &mut files,
        );
    }
    Ok(files)
}
