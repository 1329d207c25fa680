//! `vibromap settle`: how long a map point must settle, measured. For each operating point of a
//! study (optionally every k-th ω), a long cold start (from rest, the reference) and a warm start
//! are run with the velocity recorded in short blocks; the table gives, for each start, the
//! earliest settling time after which a t_average window's mean velocity stays within the
//! tolerance of the reference's, and what the default protocol (warm start + steady-state
//! detection) settled for and measured.

use super::usage;
use crate::engine::cpu::{run_instance, RunSpec, Timing};
use crate::linear::warm_start::Start;
use crate::study::Study;
use anyhow::Context;
use rayon::prelude::*;
use serde::Serialize;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Study file whose operating points (ω_ss × feed mass, first eccentricity) are measured.
    pub study: PathBuf,
    /// Use every k-th ω of the study's axis.
    #[arg(long, default_value_t = 1)]
    pub every: usize,
    /// Settling time of the cold-start reference (s).
    #[arg(long, default_value_t = 30.0, allow_hyphen_values = true)]
    pub reference_settle: f64,
    /// Latest settling time examined for the warm start (s).
    #[arg(long, default_value_t = 10.0, allow_hyphen_values = true)]
    pub max_settle: f64,
    /// Block length of the recorded velocity (s): the resolution of the table.
    #[arg(long, default_value_t = 0.25, allow_hyphen_values = true)]
    pub block: f64,
    /// Tolerance on the velocity against the reference (m/s).
    #[arg(long, default_value_t = 0.003, allow_hyphen_values = true)]
    pub tolerance: f64,
    /// Write the table as CSV here as well.
    #[arg(long)]
    pub csv: Option<PathBuf>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub omega_ss: f64,
    pub feed_mass: f64,
    /// Reference velocity: cold start, `reference_settle` s, then t_average (m/s).
    pub v_reference: f64,
    pub stderr_reference: f64,
    /// Earliest settling time after which the cold start stays within tolerance (s; NaN: never).
    pub cold_needed: f64,
    /// The same for the warm start.
    pub warm_needed: f64,
    /// What the default protocol (warm start + detection) settled for (s) and measured (m/s).
    pub protocol_settle: f64,
    pub protocol_velocity: f64,
    pub protocol_error: f64,
}

/// Per-block mean velocities of one run of `blocks` blocks of `block_steps` steps.
fn block_velocities(
    study: &Study,
    inst: &crate::study::Instance,
    start: Start,
    block_steps: u64,
    blocks: usize,
) -> Vec<f64> {
    let params = study.params_for(inst);
    let timing = Timing {
        t_settle: 0.0,
        t_average: study.timing.dt * (block_steps * blocks as u64) as f64,
        start,
        settle_window: 0.0,
        averaging: Default::default(),
        ..study.timing
    };
    let mut sums = vec![0.0; blocks];
    let mut observe = |step: u64, _t: f64, c: &crate::model::Conveyor, s: &crate::model::State| {
        let b = ((step - 1) / block_steps) as usize;
        if b < blocks {
            sums[b] += c.feed_mean_velocity(s);
        }
    };
    run_instance(
        &params,
        &RunSpec::new(inst.omega_ss, timing),
        inst.phi0,
        Some(&mut observe),
    );
    sums.into_iter().map(|s| s / block_steps as f64).collect()
}

/// Earliest settling time (in blocks) from which every later window of `window` blocks has a
/// mean within `tol` of `reference`, among the start blocks 0..=last.
fn needed(blocks: &[f64], window: usize, last: usize, reference: f64, tol: f64) -> Option<usize> {
    let mean = |s: usize| blocks[s..s + window].iter().sum::<f64>() / window as f64;
    let ok: Vec<bool> = (0..=last)
        .map(|s| s + window <= blocks.len() && (mean(s) - reference).abs() <= tol)
        .collect();
    (0..=last).find(|&s| ok[s..].iter().all(|&b| b))
}

/// The arguments against the study, before anything is allocated or run: every time finite and
/// positive, a block no longer than the averaging window it resolves, and runs within the
/// protocol's step bound (`--max-settle inf` overflowed a capacity, `--reference-settle 1e12`
/// asked for terabytes).
fn check_args(a: &Args, study: &Study) -> Result<(), String> {
    use crate::engine::cpu::MAX_STEPS_PER_INSTANCE;
    if a.every == 0 {
        return Err("`--every`: must be at least 1 (every k-th ω), got 0".into());
    }
    for (name, v) in [
        ("--block", a.block),
        ("--max-settle", a.max_settle),
        ("--reference-settle", a.reference_settle),
        ("--tolerance", a.tolerance),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(format!("`{name}`: must be a finite number > 0, got {v}"));
        }
    }
    let t_average = study.timing.t_average;
    if a.block > t_average {
        return Err(format!(
            "`--block`: {} s is longer than the study's t_average = {t_average} s, the window it resolves; use a block of at most {t_average} s (default 0.25 s)",
            a.block
        ));
    }
    let dt = study.timing.dt;
    for (name, settle) in [
        ("--reference-settle", a.reference_settle),
        ("--max-settle", a.max_settle),
    ] {
        let steps = (settle + t_average) / dt;
        if steps > MAX_STEPS_PER_INSTANCE {
            return Err(format!(
                "`{name}`: {settle} s + t_average = {t_average} s at dt = {dt} s is {steps:.3e} steps, beyond the bound of {MAX_STEPS_PER_INSTANCE} steps per run; use a shorter time"
            ));
        }
    }
    Ok(())
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let study = Study::from_file(&a.study)?;
    check_args(&a, &study).map_err(usage)?;
    let dt = study.timing.dt;
    let block_steps = ((a.block / dt).round() as u64).max(1);
    let block = block_steps as f64 * dt;
    let window = ((study.timing.t_average / block).round() as usize).max(1);
    let cold_last = (a.reference_settle / block).round() as usize;
    let warm_last = (a.max_settle / block).round() as usize;
    let points: Vec<_> = study
        .instances()
        .into_iter()
        .filter(|i| i.replica == 0 && i.eccentricity == study.eccentricity[0])
        .filter(|i| {
            let k = study
                .omega
                .iter()
                .position(|w| *w == i.omega_ss)
                .unwrap_or(0);
            k % a.every == 0
        })
        .collect();
    eprintln!(
        "{} points: cold start {} s + {} s, warm start up to {} s + {} s, blocks of {block} s",
        points.len(),
        a.reference_settle,
        study.timing.t_average,
        a.max_settle,
        study.timing.t_average
    );
    let rows: Vec<Row> = points
        .par_iter()
        .map(|inst| {
            let cold = block_velocities(&study, inst, Start::Rest, block_steps, cold_last + window);
            let warm = block_velocities(&study, inst, Start::Warm, block_steps, warm_last + window);
            let tail = &cold[cold_last..cold_last + window];
            let v_ref = tail.iter().sum::<f64>() / window as f64;
            let var =
                tail.iter().map(|v| (v - v_ref).powi(2)).sum::<f64>() / (window.max(2) - 1) as f64;
            let protocol = study.run_on_cpu(inst);
            let at = |n: Option<usize>| n.map_or(f64::NAN, |n| n as f64 * block);
            Row {
                omega_ss: inst.omega_ss,
                feed_mass: inst.feed_mass,
                v_reference: v_ref,
                stderr_reference: (var / window as f64).sqrt(),
                cold_needed: at(needed(&cold, window, cold_last, v_ref, a.tolerance)),
                warm_needed: at(needed(&warm, window, warm_last, v_ref, a.tolerance)),
                protocol_settle: protocol.settle_time,
                protocol_velocity: protocol.velocity_mean,
                protocol_error: protocol.velocity_mean - v_ref,
            }
        })
        .collect();
    println!("| ω_ss (rad/s) | m (kg) | v ref (m/s) | ± | cold needs (s) | warm needs (s) | protocol settled (s) | protocol v (m/s) | error (m/s) |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let fmt = |x: f64| {
        if x.is_nan() {
            "never".to_string()
        } else {
            format!("{x:.2}")
        }
    };
    for r in &rows {
        println!(
            "| {} | {} | {:+.4} | {:.4} | {} | {} | {:.2} | {:+.4} | {:+.4} |",
            r.omega_ss,
            r.feed_mass,
            r.v_reference,
            r.stderr_reference,
            fmt(r.cold_needed),
            fmt(r.warm_needed),
            r.protocol_settle,
            r.protocol_velocity,
            r.protocol_error
        );
    }
    let within = rows
        .iter()
        .filter(|r| r.protocol_error.abs() <= a.tolerance)
        .count();
    let quantile = |f: fn(&Row) -> f64, q: f64| {
        let mut v: Vec<f64> = rows.iter().map(f).filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        v.get(((v.len() as f64 - 1.0) * q).round() as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    println!(
        "\nprotocol within ±{} m/s of the reference at {within}/{} points; settle needed (median / 90 % / max): cold {} / {} / {} s, warm {} / {} / {} s; protocol settled {} / {} / {} s",
        a.tolerance,
        rows.len(),
        fmt(quantile(|r| r.cold_needed, 0.5)),
        fmt(quantile(|r| r.cold_needed, 0.9)),
        fmt(quantile(|r| r.cold_needed, 1.0)),
        fmt(quantile(|r| r.warm_needed, 0.5)),
        fmt(quantile(|r| r.warm_needed, 0.9)),
        fmt(quantile(|r| r.warm_needed, 1.0)),
        fmt(quantile(|r| r.protocol_settle, 0.5)),
        fmt(quantile(|r| r.protocol_settle, 0.9)),
        fmt(quantile(|r| r.protocol_settle, 1.0)),
    );
    if let Some(path) = &a.csv {
        let mut w = csv::Writer::from_path(path)
            .with_context(|| format!("cannot write {}", path.display()))?;
        for r in &rows {
            w.serialize(r)?;
        }
        w.flush()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::needed;

    #[test]
    fn needed_is_the_first_start_after_which_every_window_stays_within_tolerance() {
        // Blocks drift down to 1.0 and stay; windows of 2 blocks.
        let b = [3.0, 2.0, 1.2, 1.0, 1.0, 1.0, 1.0];
        assert_eq!(needed(&b, 2, 4, 1.0, 0.15), Some(2));
        assert_eq!(needed(&b, 2, 4, 1.0, 0.05), Some(3));
        assert_eq!(needed(&b, 2, 4, 5.0, 0.05), None);
    }
}
