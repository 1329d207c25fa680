//! Command-line parsing and dispatch only: each subcommand lives in its own module.

use clap::{Parser, Subcommand};

pub mod bench;
pub mod calibrate;
pub mod chart;
pub mod check;
pub mod compare;
pub mod converge;
pub mod designs;
pub mod frf;
pub mod lookup;
pub mod merge;
pub mod modes;
pub mod optimize;
pub mod params;
pub mod plot;
pub mod report;
pub mod scenario;
pub mod settle;
pub mod simulate;
pub mod slurm;
pub mod study;
mod value_enums;

/// What commands above the study derive from a study or merge directory by default into its
/// sub-directories, cleared with it by `study --force` and `merge --force` (`designs/` and
/// `slices/` are the study layer's own and `study::finish` declares them).
pub(crate) const STUDY_DERIVED: crate::study::dir::Derived =
    &[("lookup", &crate::control::lookup::OUTPUTS)];

#[derive(Parser, Debug)]
#[command(
    name = "vibromap",
    version,
    about = "Maps how a two-way reversible vibratory conveyor behaves across its design and operating space"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run one operating point through the measuring protocol on the CPU reference integrator.
    Simulate(simulate::Args),
    /// Tuned, simplified and full linearised natural frequencies and mode shapes.
    Modes(modes::Args),
    /// Steady amplitude–frequency response of the linear body (no feed), in the frequency domain.
    Frf(frf::Args),
    /// Step-halving convergence study at one operating point.
    Converge(converge::Args),
    /// Run a parameter study (TOML) and write results.csv, points.csv, manifest.json and plots.
    Study(study::Args),
    /// Combine the shard directories of one study into the results of a single run.
    Merge(merge::Args),
    /// Write (and optionally submit) a Slurm job array running a study's shards, and its merge job.
    Slurm(slurm::Args),
    /// Compare a sample of a study between the CPU reference and the GPU.
    Check(check::Args),
    /// Compare two finished runs of one study (e.g. GPU against CPU) with the check tolerance.
    Compare(compare::Args),
    /// Instance-steps per second of each backend over a range of batch sizes.
    Bench(bench::Args),
    /// Print the parameter set (defaults, or a --config file resolved against them) as TOML.
    Params(params::Args),
    /// Design metrics of a finished study (bands, reversal, resonance margin per design point),
    /// recomputed, e.g. with another band threshold.
    Designs(designs::Args),
    /// Another figure of a finished study from its tables: any column against any other, a heat
    /// map when both are axes, with --where to fix the rest.
    Plot(plot::Args),
    /// Control law from a velocity map: ω_ss per feed mass and target velocity (Table 1, Fig. 11).
    Lookup(lookup::Args),
    /// Run a time-varying scenario (schedules or the feed-forward controller; Figs. 12–14).
    Scenario(scenario::Args),
    /// Search the machine design (any numeric parameters, within bounds) that maximises or
    /// minimises an objective of the design metrics under constraints: CMA-ES, one study per
    /// generation, resumable.
    Optimize(optimize::Args),
    /// Measure the settling time a study's points need, cold and warm start, against a long
    /// cold-start reference, and what the default protocol settles for.
    Settle(settle::Args),
    /// Whether the stated error of velocity_mean covers the error: every averaging rule (batch
    /// means, flat and tapered cells, the precision target) replayed on long runs of a study's
    /// points against their long means.
    Calibrate(calibrate::Args),
    /// The conveying chart: K_v over the throw number Γ per vibration angle β, for the layered
    /// feed on a prescribed vibration and for the point-mass theory (studies/charts/conveying-chart.toml).
    ConveyingChart(chart::Args),
    /// Write report.html again for a finished output directory, after verifying its checksums.
    Report(report::Args),
}

/// An error the user can fix: printed as one message, exit status 2.
#[derive(Debug)]
pub struct UsageError(pub String);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

pub fn main() -> i32 {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(a) => simulate::run(a),
        Command::Modes(a) => modes::run(a),
        Command::Frf(a) => frf::run(a),
        Command::Converge(a) => converge::run(a),
        Command::Study(a) => study::run(a),
        Command::Merge(a) => merge::run(a),
        Command::Slurm(a) => slurm::run(a),
        Command::Check(a) => check::run(a),
        Command::Compare(a) => compare::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Params(a) => params::run(a),
        Command::Lookup(a) => lookup::run(a),
        Command::Designs(a) => designs::run(a),
        Command::Plot(a) => plot::run(a),
        Command::Scenario(a) => scenario::run(a),
        Command::Optimize(a) => optimize::run(a),
        Command::Settle(a) => settle::run(a),
        Command::Calibrate(a) => calibrate::run(a),
        Command::ConveyingChart(a) => chart::run(a),
        Command::Report(a) => report::run(a),
    };
    match result {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {e:#}");
            exit_code(&e)
        }
    }
}

/// The exit status of a failed command, decided here once: 2 for the command line's own checks
/// ([`UsageError`]), else the status the first cause in the chain that belongs to a layer asks
/// for (each layer's `Error::exit_code_of` knows its own kinds and asks the layers below), else
/// status 1. Context added on the way up has no class, so it does not change the status. The
/// top layers are asked here; `conveying_theory`, their neighbour, has no error of its own.
pub fn exit_code(e: &anyhow::Error) -> i32 {
    for cause in e.chain() {
        if cause.is::<UsageError>() {
            return 2;
        }
        let code = crate::control::error::Error::exit_code_of(cause)
            .or_else(|| crate::optimize::error::Error::exit_code_of(cause));
        if let Some(code) = code {
            return code;
        }
    }
    1
}

/// Shorthand for a user-fixable error.
pub fn usage(msg: impl std::fmt::Display) -> anyhow::Error {
    anyhow::Error::new(UsageError(msg.to_string()))
}

#[cfg(test)]
mod tests {
    use super::exit_code;
    use anyhow::Context;

    fn io() -> std::io::Error {
        std::io::Error::other("disk full")
    }

    /// Every layer's kinds reach the status their layer gives them through `cli::exit_code`,
    /// under context and inside the layers above, so the CLI needs to know none of them.
    #[test]
    fn each_layer_decides_the_status_of_its_own_errors() {
        use crate::engine::error::{GpuError, TimingError};
        use crate::model::error::ParamError;
        use crate::output::error::{Refused, TableError, WriteError};
        let param = || ParamError {
            key: "body.m".into(),
            message: "must be > 0".into(),
        };
        let cases: Vec<(anyhow::Error, i32, &str)> = vec![
            (
                anyhow::Error::new(param()).context("reading x"),
                2,
                "model kind under context",
            ),
            (
                crate::study::Error::from(crate::model::error::Error::from(param())).into(),
                2,
                "model inside study",
            ),
            (
                anyhow::Error::new(TimingError::Step(-1.0)),
                2,
                "engine timing",
            ),
            (
                anyhow::Error::new(GpuError::NoAdapter("none".into())),
                2,
                "no adapter",
            ),
            (
                anyhow::Error::new(GpuError::Device("lost".into())),
                1,
                "device lost",
            ),
            (
                anyhow::Error::new(Refused("in the way".into())),
                2,
                "output refusal",
            ),
            (
                anyhow::Error::new(TableError::NotACondition("x".into())),
                2,
                "a table condition the user gave",
            ),
            (
                anyhow::Error::new(TableError::NoAnchor("omega".into())),
                1,
                "a table the program built",
            ),
            (
                anyhow::Error::new(WriteError {
                    path: "a".into(),
                    err: io(),
                }),
                1,
                "a failed write",
            ),
            (
                anyhow::Error::new(crate::study::Refusal("damaged".into())),
                2,
                "study refusal",
            ),
            (
                anyhow::Error::new(crate::study::Error::Failure(anyhow::anyhow!("bug"))),
                1,
                "study failure",
            ),
            (
                anyhow::Error::new(crate::control::error::ScheduleError::At {
                    key: "feed_mass".into(),
                    at: -1.0,
                }),
                2,
                "control schedule",
            ),
            (
                anyhow::Error::new(crate::control::error::Error::from(
                    crate::study::Error::Failure(anyhow::anyhow!("bug")),
                )),
                1,
                "study failure inside control",
            ),
            (
                anyhow::Error::new(crate::optimize::OptimizeError {
                    key: "`variables`".into(),
                    message: "empty".into(),
                }),
                2,
                "optimize refusal",
            ),
            (
                Err::<(), _>(io()).context("plain context").unwrap_err(),
                1,
                "no layer's",
            ),
            (super::usage("--out is missing"), 2, "usage"),
        ];
        for (e, want, what) in cases {
            assert_eq!(exit_code(&e), want, "{what}: {e:#}");
        }
    }
}
