//! `vibromap conveying-chart`: the classical conveying chart — the conveying coefficient
//! K_v = v / (A ω cos β) over the throw number Γ = A ω² sin β / g for several vibration angles β
//! and friction coefficients μ — for the layered feed on a prescribed straight-line vibration
//! (`motor.drive = "prescribed"`) and for the point-mass theory (`crate::conveying_theory`),
//! side by side. The chart file (studies/charts/conveying-chart.toml) gives the grid; until any
//! parameter can be a study axis (issue 11) this command is how the chart is run.

use super::usage;
use crate::conveying_theory;
use crate::engine::cpu::{default_dt, run_instance, RunSpec, Timing};
use crate::linear::warm_start::Start;
use crate::model::{DriveKind, Params, Scheme};
use crate::output::fs::write_atomic;
use crate::output::plot::{LinePlot, Series};
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The chart's figures in `plots/`.
static PLOTS: crate::output::own::Owned = crate::output::own::Owned {
    files: |n| crate::output::own::is_figure(n, |s| s.starts_with("conveying_chart_mu")),
    dirs: crate::output::own::no_dirs,
};

/// What `vibromap conveying-chart` writes into its directory.
pub static OUTPUTS: crate::output::own::Owned = crate::output::own::Owned {
    files: |n| matches!(n, "conveying_chart.csv" | "manifest.json"),
    dirs: |d| (d == "plots").then_some(&PLOTS),
};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Chart file (TOML): name, omega, gamma = { from, to, steps }, beta_deg, friction, feeds,
    /// t_settle, t_average (studies/charts/conveying-chart.toml).
    pub chart: PathBuf,
    /// Output directory: conveying_chart.csv, manifest.json, plots/conveying_chart_mu*.svg|png.
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an earlier chart in --out (only the files this command writes).
    #[arg(long)]
    pub force: bool,
}

/// The chart file.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Chart {
    pub name: String,
    /// Vibration frequency (rad/s).
    pub omega: f64,
    pub gamma: GammaRange,
    pub beta_deg: Vec<f64>,
    pub friction: Vec<f64>,
    /// Layered feeds as [columns, layers].
    pub feeds: Vec<[u32; 2]>,
    /// Settling and averaging time of each layered run (s).
    pub t_settle: f64,
    pub t_average: f64,
    /// Restitution coefficient of the layered feed (default: the parameter default).
    #[serde(default)]
    pub restitution: Option<f64>,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(
    deny_unknown_fields,
    expecting = "a range table such as gamma = { from = 0.5, to = 4.0, steps = 36 }"
)]
pub struct GammaRange {
    pub from: f64,
    pub to: f64,
    pub steps: usize,
}

/// Most points (Γ × β × μ × models) one chart may hold.
const MAX_POINTS: usize = 100_000;
/// Point-mass theory: periods integrated from rest and the last ones averaged.
const THEORY_PERIODS: usize = 60;
const THEORY_AVERAGE: usize = 20;

impl Chart {
    pub fn gammas(&self) -> Vec<f64> {
        let g = &self.gamma;
        if g.steps == 1 {
            return vec![g.from];
        }
        // Rounded to 12 digits so that 0.6 + 1.4 · 0.5 is written 1.3, not 1.2999999999999998.
        (0..g.steps)
            .map(|i| g.from + (g.to - g.from) * i as f64 / (g.steps - 1) as f64)
            .map(|x| (x * 1e12).round() / 1e12)
            .collect()
    }

    /// Every value checked, the message naming the key and the fix.
    pub fn validate(&self) -> Result<(), String> {
        let finite_pos = |v: f64| v.is_finite() && v > 0.0;
        if !finite_pos(self.omega) {
            return Err(format!(
                "`omega`: must be a finite frequency > 0 rad/s, got {}",
                self.omega
            ));
        }
        let g = &self.gamma;
        if g.steps == 0 || (g.steps == 1 && g.from != g.to) {
            return Err(format!(
                "`gamma.steps`: must be ≥ 2 (or 1 with from = to), got {}",
                g.steps
            ));
        }
        if !(finite_pos(g.from) && finite_pos(g.to) && g.to >= g.from) {
            return Err(format!(
                "`gamma`: from and to must be finite throw numbers > 0 with to ≥ from, got {} .. {}",
                g.from, g.to
            ));
        }
        if self.beta_deg.is_empty()
            || self
                .beta_deg
                .iter()
                .any(|b| !(b.is_finite() && *b > 0.0 && *b < 90.0))
        {
            return Err(format!(
                "`beta_deg`: give one or more vibration angles strictly between 0° and 90°, got {:?}",
                self.beta_deg
            ));
        }
        if self.friction.is_empty() || self.friction.iter().any(|m| !(m.is_finite() && *m >= 0.0)) {
            return Err(format!(
                "`friction`: give one or more friction coefficients ≥ 0, got {:?}",
                self.friction
            ));
        }
        if self
            .feeds
            .iter()
            .any(|[c, l]| *c == 0 || *l == 0 || *c > 64 || *l > 64)
        {
            return Err(format!(
                "`feeds`: each feed is [columns, layers] with 1 to 64 of each, got {:?}",
                self.feeds
            ));
        }
        if !(finite_pos(self.t_settle) || self.t_settle == 0.0) || !finite_pos(self.t_average) {
            return Err(format!(
                "`t_settle` ≥ 0 and `t_average` > 0 must be finite seconds, got {} and {}",
                self.t_settle, self.t_average
            ));
        }
        // A value twice computes its series twice and draws two identical curves.
        for (key, values) in [("beta_deg", &self.beta_deg), ("friction", &self.friction)] {
            if let Some(v) = values
                .iter()
                .enumerate()
                .find_map(|(i, v)| values[..i].contains(v).then_some(v))
            {
                return Err(format!(
                    "`{key}`: {v} is given twice, got {values:?}; give each value once"
                ));
            }
        }
        if let Some(f) = self
            .feeds
            .iter()
            .enumerate()
            .find_map(|(i, f)| self.feeds[..i].contains(f).then_some(f))
        {
            return Err(format!(
                "`feeds`: [{}, {}] is given twice; give each feed once",
                f[0], f[1]
            ));
        }
        if let Some(r) = self.restitution {
            if !(r.is_finite() && (0.0..=1.0).contains(&r)) {
                return Err(format!("`restitution`: must be in [0, 1], got {r}"));
            }
        }
        // Checked: `steps = 2^62` times four angles wrapped to 0 and passed the limit.
        let points = [
            self.beta_deg.len(),
            self.friction.len(),
            self.feeds.len() + 1,
        ]
        .iter()
        .try_fold(g.steps, |acc, &n| acc.checked_mul(n));
        match points {
            Some(p) if p <= MAX_POINTS => {}
            Some(p) => {
                return Err(format!(
                    "the chart has {p} points, more than the limit of {MAX_POINTS}; use fewer gamma steps, angles or friction values"
                ))
            }
            None => {
                return Err(format!(
                    "the chart has {} gamma steps × {} angles × {} friction values × {} feeds, more points than can be counted (the limit is {MAX_POINTS}); use fewer gamma steps, angles or friction values",
                    g.steps,
                    self.beta_deg.len(),
                    self.friction.len(),
                    self.feeds.len() + 1
                ))
            }
        }
        Ok(())
    }
}

/// One point of the chart.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ChartRow {
    pub gamma: f64,
    pub beta_deg: f64,
    pub friction: f64,
    /// "point-mass" or "layered CxL".
    pub model: String,
    pub amplitude_m: f64,
    pub velocity_m_s: f64,
    /// Batch-means standard error (layered feed; 0 for the theory).
    pub velocity_stderr_m_s: f64,
    pub kv: f64,
    /// ok | diverged
    pub status: String,
}

#[derive(Clone, Copy)]
enum Model {
    PointMass,
    Layered(u32, u32),
}

impl Model {
    /// The point mass first, then the chart's layered feeds.
    fn all(chart: &Chart) -> Vec<Model> {
        let mut models = vec![Model::PointMass];
        models.extend(chart.feeds.iter().map(|&[c, l]| Model::Layered(c, l)));
        models
    }

    /// The `model` column of the chart's rows.
    fn label(self) -> String {
        match self {
            Model::PointMass => "point-mass".to_string(),
            Model::Layered(c, l) => format!("layered {c}x{l}"),
        }
    }
}

/// The prescribed-vibration parameters of a layered feed on a straight-line vibration of
/// amplitude `amplitude` at `beta`.
fn layered_params(
    chart: &Chart,
    amplitude: f64,
    beta: f64,
    mu: f64,
    columns: u32,
    layers: u32,
) -> Params {
    let mut p = Params::default();
    p.motor.drive = DriveKind::Prescribed;
    p.vibration.amplitude = amplitude;
    p.vibration.angle_deg = beta;
    p.feed.columns = columns;
    p.feed.layers = layers;
    p.feed.friction = mu;
    if let Some(r) = chart.restitution {
        p.feed.restitution = r;
    }
    p
}

fn compute(
    chart: &Chart,
    gamma: f64,
    beta: f64,
    mu: f64,
    model: Model,
) -> anyhow::Result<ChartRow> {
    let g = Params::default().gravity;
    let a = conveying_theory::amplitude_for_throw(gamma, beta, chart.omega, g);
    let scale = a * chart.omega * beta.to_radians().cos();
    let (v, se, status) = match model {
        Model::PointMass => {
            let tr = conveying_theory::linear(a, beta, chart.omega, mu, g);
            let out = conveying_theory::run(&tr, THEORY_PERIODS, THEORY_AVERAGE);
            (out.velocity, 0.0, "ok")
        }
        Model::Layered(c, l) => {
            let p = layered_params(chart, a, beta, mu, c, l);
            p.validate().map_err(|e| {
                usage(format!(
                    "chart point Γ = {gamma}, β = {beta}°, μ = {mu}: {e}"
                ))
            })?;
            let timing = Timing {
                dt: default_dt(p.feed.contact, Scheme::Implicit),
                t_settle: chart.t_settle,
                t_average: chart.t_average,
                scheme: Scheme::Implicit,
                start: Start::Warm,
                settle_window: 0.0,
                averaging: Default::default(),
            };
            timing.validate(&p)?;
            let s = run_instance(&p, &RunSpec::new(chart.omega, timing), 0.0, None);
            let status = if s.diverged { "diverged" } else { "ok" };
            (s.velocity_mean, s.velocity_stderr, status)
        }
    };
    Ok(ChartRow {
        gamma,
        beta_deg: beta,
        friction: mu,
        model: model.label(),
        amplitude_m: a,
        velocity_m_s: v,
        velocity_stderr_m_s: se,
        kv: v / scale,
        status: status.to_string(),
    })
}

/// Every point of the chart, in grid order (μ, β, model, Γ), computed in parallel.
pub fn run_chart(chart: &Chart, progress: &ProgressBar) -> anyhow::Result<Vec<ChartRow>> {
    let models = Model::all(chart);
    let gammas = chart.gammas();
    let mut tasks = Vec::new();
    for &mu in &chart.friction {
        for &beta in &chart.beta_deg {
            for &model in &models {
                for &gamma in &gammas {
                    tasks.push((gamma, beta, mu, model));
                }
            }
        }
    }
    progress.set_length(tasks.len() as u64);
    tasks
        .par_iter()
        .map(|&(gamma, beta, mu, model)| {
            let row = compute(chart, gamma, beta, mu, model);
            progress.inc(1);
            row
        })
        .collect()
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&a.chart).map_err(|e| {
        usage(format!(
            "cannot read the chart file {}: {e}",
            a.chart.display()
        ))
    })?;
    let chart: Chart = toml::from_str(&text).map_err(|e| {
        usage(format!(
            "{}: {}",
            a.chart.display(),
            crate::model::params::format_toml_error(&e)
        ))
    })?;
    chart
        .validate()
        .map_err(|e| usage(format!("{}: {e}", a.chart.display())))?;
    let csv_path = a.out.join("conveying_chart.csv");
    // The chart's csv is written first and its manifest last: a csv without a manifest is a
    // chart killed while writing, which the same command simply replaces.
    let unfinished = csv_path.is_file() && !a.out.join("manifest.json").exists();
    if unfinished {
        eprintln!(
            "conveying chart: {} holds an unfinished chart (no manifest.json); replacing it",
            a.out.display()
        );
    }
    crate::output::own::prepare(
        &a.out,
        crate::output::own::OutputKind::Chart,
        &OUTPUTS,
        a.force || unfinished,
    )?;
    std::fs::create_dir_all(a.out.join("plots"))
        .with_context(|| format!("creating {}", a.out.display()))?;
    let started = Instant::now();
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} points, ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let rows = run_chart(&chart, &bar)?;
    bar.finish_and_clear();
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in &rows {
        w.serialize(r)?;
    }
    write_atomic(
        &csv_path,
        &w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?,
    )?;
    let mut plots = Vec::new();
    for &mu in &chart.friction {
        plots.extend(plot_chart(&a.out, &chart, &rows, mu)?);
    }
    let manifest = serde_json::json!({
        "program": "vibromap",
        "version": env!("CARGO_PKG_VERSION"),
        "command": "conveying-chart",
        "chart": chart,
        "points": rows.len(),
        "diverged": rows.iter().filter(|r| r.status != "ok").count(),
        "wall_time_s": started.elapsed().as_secs_f64(),
        "plots": plots.iter().map(|p| p.strip_prefix(&a.out).unwrap_or(p).display().to_string()).collect::<Vec<_>>(),
    });
    write_atomic(
        &a.out.join("manifest.json"),
        serde_json::to_string_pretty(&manifest)?.as_bytes(),
    )?;
    eprintln!(
        "conveying chart `{}`: {} points in {:.1} s -> {}",
        chart.name,
        rows.len(),
        started.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

/// K_v over Γ for friction μ: the theory as lines, each layered feed as points, per β.
fn plot_chart(
    out: &Path,
    chart: &Chart,
    rows: &[ChartRow],
    mu: f64,
) -> anyhow::Result<[PathBuf; 2]> {
    let models = Model::all(chart);
    let mut series = Vec::new();
    for &beta in &chart.beta_deg {
        for &model in &models {
            let name = model.label();
            let points: Vec<(f64, f64)> = rows
                .iter()
                .filter(|r| {
                    r.friction == mu && r.beta_deg == beta && r.model == name && r.status == "ok"
                })
                .map(|r| (r.gamma, r.kv))
                .collect();
            let label = format!("β = {beta}°, {name}");
            series.push(match model {
                Model::PointMass => Series::line(label, points),
                Model::Layered(..) => Series::points(label, points),
            });
        }
    }
    LinePlot {
        title: &format!("Conveying chart, μ = {mu}, ω = {} rad/s", chart.omega),
        x_label: "throw number Γ = A ω² sin β / g",
        y_label: "K_v = v / (A ω cos β)",
        series: &series,
        ..Default::default()
    }
    .write(&out.join("plots").join(format!("conveying_chart_mu{mu}")))
    .map_err(Into::into)
}
