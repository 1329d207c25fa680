//! `vibromap calibrate`: whether the stated error of `velocity_mean` is what the error is. For
//! points spread over a study's grid, one long run each (the study's start and settling, then a
//! reference window of `--reference` s) is recorded step by step; every averaging rule is then
//! replayed on the same trajectory from the same settled step: today's 16 batch means and the
//! cells (flat and tapered) over fixed windows, and both windows under the precision target.
//! The table gives each rule's error against the reference's mean, its stated standard error and
//! whether the 95 % interval (±1.96 stated errors) covers the reference (docs/VALIDATION.md
//! "Averaging to a precision").

use super::usage;
use crate::engine::averaging::{Averaging, Cells, Window};
use crate::engine::cpu::{run_instance, RunSpec, Timing, MAX_STEPS_PER_INSTANCE};
use crate::engine::stats::{Sample, SettleTolerance, StatsAccumulator};
use crate::model::body::{PHI, Y};
use crate::output::fs::write_atomic;
use crate::study::Study;
use rayon::prelude::*;
use serde::Serialize;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Study file whose operating points (ω_ss × feed mass, first eccentricity, replica 0) are
    /// sampled; its dt, start, settling and averaging keys are the protocol measured.
    pub study: PathBuf,
    /// How many points, spread evenly over the study's grid.
    #[arg(long, default_value_t = 30)]
    pub points: usize,
    /// Length of the reference window after settling (s).
    #[arg(long, default_value_t = 60.0, allow_hyphen_values = true)]
    pub reference: f64,
    /// Precision target of the target rules (m/s); default: the study's `average_tolerance`, or
    /// 2e-4 where it has none.
    #[arg(long, allow_hyphen_values = true)]
    pub tolerance: Option<f64>,
    /// Fixed windows measured for the batch means and the cells (s), comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [1.5, 5.0])]
    pub windows: Vec<f64>,
    /// Cell lengths measured (rotor turns), comma-separated; default: the study's
    /// `average_cell_turns`.
    #[arg(long, value_delimiter = ',')]
    pub cell_turns: Vec<u32>,
    /// Write every point's rows as CSV here as well (refused if the file exists).
    #[arg(long)]
    pub csv: Option<PathBuf>,
}

/// One averaging rule at one point.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub omega_ss: f64,
    pub feed_mass: f64,
    pub settle_time: f64,
    pub v_reference: f64,
    pub stderr_reference: f64,
    /// `batch@T`, `flat/C@T`, `taper/C@T` (cells of C turns over a fixed window of T s),
    /// `flat/C-target`, `taper/C-target`.
    pub rule: String,
    pub average_time: f64,
    pub velocity_mean: f64,
    pub velocity_stderr: f64,
    pub error: f64,
    /// |error| / stated standard error.
    pub ratio: f64,
    pub covered: bool,
    /// Whether the target was met (target rules only).
    pub target_met: Option<bool>,
}

/// One rule: how its accumulator is made (`None`: the 16 batch means) and the most samples it
/// takes.
struct Rule {
    name: String,
    averaging: Option<Averaging>,
    steps: u64,
}

/// The accumulator of a rule: cells always where `averaging` is given (also flat without a
/// target, which a protocol runs as the batch means).
fn accumulator(averaging: Option<&Averaging>, steps: u64, dt: f64) -> StatsAccumulator {
    match averaging {
        Some(av) => {
            let mut acc = StatsAccumulator::with_averaging(steps, av, dt);
            acc.cells = Some(Cells::new(av.window, av.cell_turns));
            acc
        }
        None => StatsAccumulator::new(steps),
    }
}

fn check_args(a: &Args, study: &Study) -> Result<(), String> {
    if a.points == 0 {
        return Err("`--points`: must be at least 1".into());
    }
    if !(a.reference.is_finite() && a.reference > 0.0) {
        return Err(format!(
            "`--reference`: must be a finite time > 0 s, got {}",
            a.reference
        ));
    }
    if let Some(c) = a.cell_turns.iter().find(|c| !(1..=1000).contains(*c)) {
        return Err(format!(
            "`--cell-turns`: each must be a whole number of turns from 1 to 1000, got {c}"
        ));
    }
    if let Some(t) = a.tolerance {
        if !(t.is_finite() && t > 0.0) {
            return Err(format!(
                "`--tolerance`: must be a finite speed > 0 m/s, got {t}"
            ));
        }
    }
    let longest = a
        .windows
        .iter()
        .copied()
        .fold(study.timing.t_average, f64::max);
    if let Some(w) = a
        .windows
        .iter()
        .find(|w| !(w.is_finite() && **w > 0.0 && **w <= a.reference))
    {
        return Err(format!(
            "`--windows`: each window must be a time > 0 s and at most --reference = {} s, got {w}",
            a.reference
        ));
    }
    if longest > a.reference {
        return Err(format!(
            "`--reference`: {} s is shorter than the study's t_average = {} s; use a longer reference",
            a.reference, study.timing.t_average
        ));
    }
    let steps = (study.timing.t_settle + a.reference) / study.timing.dt;
    if steps > MAX_STEPS_PER_INSTANCE {
        return Err(format!(
            "`--reference`: t_settle + {} s at dt = {} s is {steps:.3e} steps, beyond the bound of {MAX_STEPS_PER_INSTANCE} steps per run",
            a.reference, study.timing.dt
        ));
    }
    Ok(())
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let study = Study::from_file(&a.study)?;
    check_args(&a, &study).map_err(usage)?;
    if let Some(path) = &a.csv {
        if path.exists() {
            return Err(usage(format!(
                "`--csv`: {} exists; name a new file",
                path.display()
            )));
        }
    }
    let timing = study.timing;
    let dt = timing.dt;
    let steps = |t: f64| (t / dt).round() as u64;
    let tolerance = a.tolerance.unwrap_or(if timing.averaging.tolerance > 0.0 {
        timing.averaging.tolerance
    } else {
        2e-4
    });
    let base = timing.averaging;
    let turns = if a.cell_turns.is_empty() {
        vec![base.cell_turns]
    } else {
        a.cell_turns.clone()
    };
    let mut rules = Vec::new();
    for &w in &a.windows {
        rules.push(Rule {
            name: format!("batch@{w}"),
            averaging: None,
            steps: steps(w),
        });
        for window in [Window::Flat, Window::Taper] {
            for &cell_turns in &turns {
                rules.push(Rule {
                    name: format!("{}/{cell_turns}@{w}", window.name()),
                    averaging: Some(Averaging {
                        window,
                        tolerance: 0.0,
                        rel_tolerance: 0.0,
                        cell_turns,
                        ..base
                    }),
                    steps: steps(w),
                });
            }
        }
    }
    for window in [Window::Flat, Window::Taper] {
        for &cell_turns in &turns {
            rules.push(Rule {
                name: format!("{}/{cell_turns}-target", window.name()),
                averaging: Some(Averaging {
                    window,
                    tolerance,
                    cell_turns,
                    ..base
                }),
                steps: timing.average_steps(),
            });
        }
    }
    let all: Vec<_> = study
        .instances()
        .into_iter()
        .filter(|i| i.replica == 0 && i.eccentricity == study.eccentricity[0] && i.design == 0)
        .collect();
    let n = a.points.min(all.len());
    // Evenly spread over the grid's order (mass outer, ω inner): every mass and the whole ω range.
    let points: Vec<_> = (0..n)
        .map(|k| all[(k * all.len()) / n + all.len() / (2 * n)])
        .collect();
    eprintln!(
        "{n} points: settle as the study does, then {} s recorded; target {tolerance} m/s",
        a.reference
    );
    let reference = Timing {
        t_average: a.reference,
        averaging: Default::default(),
        ..timing
    };
    let rows: Vec<Vec<Row>> = points
        .par_iter()
        .map(|inst| {
            let params = study.params_for(inst);
            // Settled as the study's own protocol settles (under a target, the detector of
            // `Timing::steady_tolerance`), however long the reference window.
            let mut spec = RunSpec::new(inst.omega_ss, reference);
            spec.steady_tol = timing.steady_tolerance();
            let mut trace: Vec<[f64; 3]> = Vec::new();
            let mut observe =
                |_: u64, _: f64, c: &crate::model::Conveyor, s: &crate::model::State| {
                    trace.push([c.feed_mean_velocity(s), s.body.q[Y], s.body.q[PHI]]);
                };
            let long = run_instance(&params, &spec, inst.phi0, Some(&mut observe));
            let settled = if long.diverged {
                trace.len()
            } else {
                (long.settle_time / dt).round() as usize
            };
            let window = &trace[settled.min(trace.len())..];
            let replay = |averaging: Option<&Averaging>, max: u64| {
                let mut acc = accumulator(averaging, max, dt);
                for s in window.iter().take(max as usize) {
                    acc.push(&Sample {
                        feed_velocity: s[0],
                        y: s[1],
                        phi: s[2],
                        ..Default::default()
                    });
                    if acc.done() {
                        break;
                    }
                }
                let st = acc.finish(params.gravity, SettleTolerance::default());
                (st, acc.count as f64 * dt)
            };
            let flat = Averaging {
                window: Window::Flat,
                tolerance: 0.0,
                rel_tolerance: 0.0,
                ..base
            };
            let (r, _) = replay(Some(&flat), window.len() as u64);
            rules
                .iter()
                .map(|rule| {
                    let (st, time) = replay(rule.averaging.as_ref(), rule.steps);
                    let error = st.velocity_mean - r.velocity_mean;
                    Row {
                        omega_ss: inst.omega_ss,
                        feed_mass: inst.feed_mass,
                        settle_time: long.settle_time,
                        v_reference: r.velocity_mean,
                        stderr_reference: r.velocity_stderr,
                        rule: rule.name.clone(),
                        average_time: time,
                        velocity_mean: st.velocity_mean,
                        velocity_stderr: st.velocity_stderr,
                        error,
                        ratio: error.abs() / st.velocity_stderr,
                        covered: error.abs() <= 1.96 * st.velocity_stderr,
                        target_met: st.target_met,
                    }
                })
                .collect()
        })
        .collect();
    println!("| rule | covered (95 %) | median |error|/stderr | max |error|/stderr | median |error| (m/s) | median stderr (m/s) | mean time (s) |");
    println!("|---|---|---|---|---|---|---|");
    for (k, rule) in rules.iter().enumerate() {
        let of: Vec<&Row> = rows.iter().map(|r| &r[k]).collect();
        let covered = of.iter().filter(|r| r.covered).count();
        let median = |f: &dyn Fn(&Row) -> f64| {
            let mut v: Vec<f64> = of.iter().map(|r| f(r)).filter(|x| x.is_finite()).collect();
            v.sort_by(f64::total_cmp);
            (
                v.get(v.len() / 2).copied().unwrap_or(f64::NAN),
                v.last().copied().unwrap_or(f64::NAN),
            )
        };
        let (ratio, max_ratio) = median(&|r| r.ratio);
        let (err, _) = median(&|r| r.error.abs());
        let (se, _) = median(&|r| r.velocity_stderr);
        let time = of.iter().map(|r| r.average_time).sum::<f64>() / of.len().max(1) as f64;
        println!(
            "| {} | {covered}/{} | {ratio:.2} | {max_ratio:.2} | {err:.1e} | {se:.1e} | {time:.2} |",
            rule.name,
            of.len()
        );
    }
    if let Some(path) = &a.csv {
        let mut w = csv::Writer::from_writer(Vec::new());
        for r in rows.iter().flatten() {
            w.serialize(r)?;
        }
        let bytes = w.into_inner().map_err(|e| e.into_error())?;
        write_atomic(path, &bytes)?;
    }
    Ok(())
}
