//! `vibromap frf`: the steady amplitude–frequency response of the linear body (no feed) over a
//! range of vibrator speeds, as a CSV table and a figure like the paper's Fig. 8.

use super::modes::load_params;
use super::usage;
use crate::linear::frf::{frf, FrfPoint};
use crate::linear::modes::modal_report;
use crate::output::plot::{LinePlot, Series, VMarker};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Lowest vibrator speed ω (rad/s).
    #[arg(long, default_value_t = 10.0)]
    pub from: f64,
    /// Highest vibrator speed ω (rad/s).
    #[arg(long, default_value_t = 200.0)]
    pub to: f64,
    /// Number of evenly spaced speeds, both ends included.
    #[arg(long, default_value_t = 1000)]
    pub steps: usize,
    /// Folder for frf.csv, frf.svg and frf.png (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Parameter overrides (TOML; any subset of the keys of the parameters).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Vibrator eccentricity e (m); overrides vibrator.eccentricity of --config.
    #[arg(long)]
    pub eccentricity: Option<f64>,
}

/// Columns of frf.csv (SI: rad/s, m, rad; the angle in degrees).
pub const HEADER: [&str; 7] = [
    "omega",
    "amp_x",
    "amp_y",
    "amp_alpha",
    "amp_f1",
    "amp_f2",
    "vibration_angle_deg",
];

/// The most speeds one `frf` computes (each a complex linear solve, all held for the table).
pub const MAX_STEPS: usize = 1_000_000;

/// `steps` evenly spaced values from `from` to `to`, both included.
pub fn grid(from: f64, to: f64, steps: usize) -> Vec<f64> {
    (0..steps)
        .map(|i| {
            if i + 1 == steps {
                to
            } else {
                from + (to - from) * i as f64 / (steps - 1) as f64
            }
        })
        .collect()
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if !(a.from.is_finite() && a.from > 0.0) {
        return Err(usage(format!(
            "`--from`: must be a frequency > 0 rad/s, got {}",
            a.from
        )));
    }
    if !(a.to.is_finite() && a.to > a.from) {
        return Err(usage(format!(
            "`--to`: must be a frequency above --from ({}), got {}",
            a.from, a.to
        )));
    }
    if a.steps < 2 {
        return Err(usage(format!(
            "`--steps`: must be at least 2, got {}",
            a.steps
        )));
    }
    if a.steps > MAX_STEPS {
        return Err(usage(format!(
            "`--steps`: {} speeds is beyond the limit of {MAX_STEPS} (a plot shows a few thousand); use fewer, or several ranges",
            a.steps
        )));
    }
    let p = load_params(a.config.as_deref(), a.eccentricity)?;
    // An unusable output folder is bad input (exit 2), as for every command.
    std::fs::create_dir_all(&a.out)
        .map_err(|e| usage(format!("`--out`: cannot create {}: {e}", a.out.display())))?;

    let points = frf(&p, &grid(a.from, a.to, a.steps));
    let csv_path = a.out.join("frf.csv");
    write_csv(&csv_path, &points).map_err(|e| usage(format!("`--out`: {e:#}")))?;

    let report = modal_report(&p);
    let mut markers: Vec<VMarker> = report
        .full
        .iter()
        .enumerate()
        .map(|(i, m)| VMarker::new(m.omega, format!("ω{} {:.1}", i + 1, m.omega)))
        .collect();
    markers.push(VMarker::new(
        report.tuned[0],
        format!("tuned f1 {:.1}", report.tuned[0]),
    ));
    markers.push(VMarker::new(
        report.tuned[1],
        format!("tuned f2 {:.1}", report.tuned[1]),
    ));

    // Millimetres and milliradians keep the tick labels short; the CSV stays in SI.
    let names = ["x (mm)", "y (mm)", "α (mrad)", "f1 (mm)", "f2 (mm)"];
    let peak = points
        .iter()
        .flat_map(|pt| pt.amp)
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    let mut series = Vec::new();
    let mut quiet = Vec::new();
    for (k, name) in names.iter().enumerate() {
        let max_k = points
            .iter()
            .map(|pt| pt.amp[k])
            .filter(|v| v.is_finite())
            .fold(0.0f64, f64::max);
        // A coordinate the unbalance does not excite (α for a symmetric suspension) is zero up
        // to round-off; on a log axis it would only add noise.
        if max_k <= 1e-9 * peak {
            quiet.push(format!(
                "{} (max {:.1e})",
                name.split(' ').next().unwrap_or(name),
                max_k
            ));
            continue;
        }
        series.push(Series::line(
            *name,
            points
                .iter()
                .map(|pt| (pt.omega, pt.amp[k] * 1e3))
                .collect(),
        ));
    }
    let stem = a.out.join("frf");
    let title = format!(
        "Steady response to the unbalance (m_w e = {:.3} kg·m), no feed",
        p.vibrator.mass * p.vibrator.eccentricity
    );
    let [svg, png] = LinePlot {
        title: &title,
        x_label: "ω (rad/s)",
        y_label: "amplitude (mm, mrad)",
        series: &series,
        markers: &markers,
        log_y: true,
        ..Default::default()
    }
    .write(&stem)?;

    println!(
        "wrote {} ({} speeds, {} to {} rad/s)",
        csv_path.display(),
        a.steps,
        a.from,
        a.to
    );
    println!("wrote {}", svg.display());
    println!("wrote {}", png.display());
    if !quiet.is_empty() {
        println!(
            "not plotted, not excited by the unbalance: {}",
            quiet.join(", ")
        );
    }
    Ok(())
}

fn write_csv(path: &Path, points: &[FrfPoint]) -> anyhow::Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(HEADER)?;
    for pt in points {
        let row = [
            pt.omega,
            pt.amp[0],
            pt.amp[1],
            pt.amp[2],
            pt.amp[3],
            pt.amp[4],
            pt.vibration_angle_deg,
        ];
        w.write_record(row.iter().map(|v| v.to_string()))?;
    }
    let bytes = w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(crate::output::fs::write_atomic(path, &bytes)?)
}
