//! `vibromap converge`: run one operating point with the step halved repeatedly and report the
//! statistics per step, the observed order of convergence and a Richardson estimate of the limit.

use super::simulate::PointArgs;
use super::usage;
use crate::engine::cpu::{run_replicas, RunSpec, Timing};
use crate::engine::Stats;
use crate::model::Scheme;
use serde::Serialize;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub point: PointArgs,
    /// Coarsest time step (s).
    #[arg(long, default_value_t = 4e-5)]
    pub dt: f64,
    /// Number of step sizes (each half the previous).
    #[arg(long, default_value_t = 5)]
    pub levels: u32,
    /// Replicas per step size (initial vibrator angle spread over a turn).
    #[arg(long, default_value_t = 4)]
    pub replicas: u32,
    #[arg(long, value_enum, default_value_t = Scheme::Implicit)]
    pub scheme: Scheme,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// One row of the table.
#[derive(Debug, Clone, Serialize)]
pub struct Level {
    pub dt: f64,
    pub velocity_mean: f64,
    pub velocity_stderr: f64,
    pub amp_x: f64,
    pub amp_y: f64,
    pub elim2_amp: f64,
    pub phidot_mean: f64,
    pub wall_time_s: f64,
    pub diverged: bool,
}

/// Observed order p and Richardson limit from three values at steps h, h/2, h/4.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Extrapolation {
    pub order: f64,
    pub limit: f64,
}

/// p = log2(|a − b| / |b − c|); limit = c + (c − b)/(2^p − 1). None when the differences do not
/// shrink (noise-dominated) or vanish.
pub fn richardson(a: f64, b: f64, c: f64) -> Option<Extrapolation> {
    let d1 = a - b;
    let d2 = b - c;
    if d1 == 0.0 || d2 == 0.0 || !(d1 / d2).is_finite() || d1.signum() != d2.signum() {
        return None;
    }
    let order = (d1 / d2).abs().log2();
    if order <= 0.0 {
        return None;
    }
    Some(Extrapolation {
        order,
        limit: c + (c - b) / (2f64.powf(order) - 1.0),
    })
}

#[derive(Debug, Serialize)]
struct Report {
    omega_ss: f64,
    feed_mass: f64,
    contact: &'static str,
    scheme: Scheme,
    levels: Vec<Level>,
    velocity: Vec<Option<Extrapolation>>,
    amp_y: Vec<Option<Extrapolation>>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let params = a.point.params()?;
    if a.levels < 1 || a.levels > 12 {
        return Err(usage("`--levels`: must lie in 1..=12"));
    }
    if a.replicas == 0 {
        return Err(usage("`--replicas`: must be at least 1"));
    }
    let mut levels = Vec::new();
    for l in 0..a.levels {
        let dt = a.dt / 2f64.powi(l as i32);
        let timing = Timing {
            dt,
            t_settle: a.point.t_settle,
            t_average: a.point.t_average,
            scheme: a.scheme,
            start: a.point.start,
            settle_window: a.point.settle_window,
            averaging: Default::default(),
        };
        timing.validate(&params)?;
        let spec = RunSpec::new(a.point.omega, timing);
        let t0 = std::time::Instant::now();
        let (s, _): (Stats, _) = run_replicas(&params, &spec, a.replicas);
        levels.push(Level {
            dt,
            velocity_mean: s.velocity_mean,
            velocity_stderr: s.velocity_stderr,
            amp_x: s.amp_x,
            amp_y: s.amp_y,
            elim2_amp: s.elim2_amp,
            phidot_mean: s.phidot_mean,
            wall_time_s: t0.elapsed().as_secs_f64(),
            diverged: s.diverged,
        });
        if !a.json {
            eprintln!(
                "dt = {dt:.3e} s done in {:.1} s",
                t0.elapsed().as_secs_f64()
            );
        }
    }
    let extrap = |f: fn(&Level) -> f64| -> Vec<Option<Extrapolation>> {
        levels
            .windows(3)
            .map(|w| richardson(f(&w[0]), f(&w[1]), f(&w[2])))
            .collect()
    };
    let report = Report {
        omega_ss: a.point.omega,
        feed_mass: params.feed.mass,
        contact: params.feed.contact.name(),
        scheme: a.scheme,
        velocity: extrap(|l| l.velocity_mean),
        amp_y: extrap(|l| l.amp_y),
        levels,
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!(
        "ω_ss = {} rad/s, feed {} kg, contact {}, scheme {}, {} start, {} replicas, settle {} + average {} s",
        report.omega_ss,
        report.feed_mass,
        report.contact,
        a.scheme.name(),
        a.point.start.name(),
        a.replicas,
        if a.point.settle_window > 0.0 {
            format!("until steady ({} s windows, at most {} s)", a.point.settle_window, a.point.t_settle)
        } else {
            format!("{} s", a.point.t_settle)
        },
        a.point.t_average
    );
    println!("| dt (s) | velocity (m/s) | ± stderr | amp_x (mm) | amp_y (mm) | f2 amp (mm) | mean φ̇ (rad/s) | order p (v) | Richardson v (m/s) | wall (s) |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (i, l) in report.levels.iter().enumerate() {
        let ex = if i >= 2 { report.velocity[i - 2] } else { None };
        let (p, lim) = match ex {
            Some(e) => (format!("{:.2}", e.order), format!("{:+.5}", e.limit)),
            None if i >= 2 => ("noise".into(), "—".into()),
            None => ("".into(), "".into()),
        };
        println!(
            "| {:.3e} | {:+.5} | {:.5} | {:.4} | {:.4} | {:.4} | {:.3} | {} | {} | {:.1} |",
            l.dt,
            l.velocity_mean,
            l.velocity_stderr,
            l.amp_x * 1e3,
            l.amp_y * 1e3,
            l.elim2_amp * 1e3,
            l.phidot_mean,
            p,
            lim,
            l.wall_time_s
        );
    }
    println!("order p from three successive steps; 'noise' = the differences do not shrink as the step halves (below the statistical noise of the mean)");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn richardson_recovers_order_and_limit_of_a_power_law() {
        let f = |h: f64| 2.0 + 3.0 * h * h;
        let e = richardson(f(0.4), f(0.2), f(0.1)).unwrap();
        assert!((e.order - 2.0).abs() < 1e-9);
        assert!((e.limit - 2.0).abs() < 1e-9);
        assert!(
            richardson(1.0, 2.0, 1.5).is_none(),
            "oscillating differences are noise"
        );
    }
}
