//! `vibromap simulate`: one operating point on the CPU reference integrator, with replicas, an
//! optional decimated time series and a JSON or human-readable summary.

use super::usage;
use crate::engine::cpu::{replica_phase, run_instance_from, RunSpec, Timing};
use crate::engine::Stats;
use crate::linear::sampler::{Ensemble, PerturbationBounds, Sampler};
use crate::linear::warm_start::Start;
use crate::model::body::{ALPHA, F1, F2, PHI, X, Y};
use crate::model::{ContactLaw, Conveyor, DriveKind, Params, Scheme, State};
use crate::output::attractors::{attractor_rows, attractors_of, AttractorRow};
use crate::output::results::ResultRow;
use crate::study::Instance;
use rayon::prelude::*;
use std::path::PathBuf;

use crate::engine::averaging::{Averaging, Window, DEFAULT_CELL_TURNS, DEFAULT_T_AVERAGE_MIN};
use crate::engine::cpu::{default_dt, DEFAULT_SETTLE_WINDOW, DEFAULT_T_AVERAGE, DEFAULT_T_SETTLE};

/// Flags that set the machine and its operating point, shared by every single-point command.
#[derive(clap::Args, Debug, Clone)]
pub struct PointArgs {
    /// Synchronous motor frequency ω_ss, the control value (rad/s).
    #[arg(long, default_value_t = 133.2)]
    pub omega: f64,
    /// Feed mass (kg); overrides feed.mass of --config.
    #[arg(long)]
    pub feed_mass: Option<f64>,
    /// Vibrator eccentricity e (m); overrides vibrator.eccentricity of --config.
    #[arg(long)]
    pub eccentricity: Option<f64>,
    /// Normal-force law of the feed contacts.
    #[arg(long, value_enum)]
    pub contact: Option<ContactLaw>,
    /// Motor (Kloss) or kinematic (φ̇ = ω_ss) drive.
    #[arg(long, value_enum)]
    pub drive: Option<DriveKind>,
    /// Parameter overrides (TOML; any subset of the keys of the parameters).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Time before averaging starts (s).
    #[arg(long, default_value_t = DEFAULT_T_SETTLE)]
    pub t_settle: f64,
    /// Length of the averaging window (s).
    #[arg(long, default_value_t = DEFAULT_T_AVERAGE)]
    pub t_average: f64,
    /// Initial state: the linear body's periodic steady state with the feed resting on it
    /// (warm), or everything at rest (rest).
    #[arg(long, value_enum, default_value_t = Start::Warm)]
    pub start: Start,
    /// Steady-state detection window (s): averaging starts once two consecutive windows agree,
    /// at the latest after --t-settle; 0 settles for exactly --t-settle.
    #[arg(long, default_value_t = DEFAULT_SETTLE_WINDOW)]
    pub settle_window: f64,
}

impl PointArgs {
    /// The parameters: defaults, then --config, then the individual flags; validated.
    pub fn params(&self) -> anyhow::Result<Params> {
        let mut p = match &self.config {
            Some(path) => Params::from_toml_file(path)?,
            None => Params::default(),
        };
        if let Some(m) = self.feed_mass {
            p.feed.mass = m;
        }
        if let Some(e) = self.eccentricity {
            p.vibrator.eccentricity = e;
        }
        if let Some(c) = self.contact {
            p.feed.contact = c;
        }
        if let Some(d) = self.drive {
            p.motor.drive = d;
        }
        p.validate()
            .map_err(|e| usage(format!("{e} (from --feed-mass/--eccentricity or --config)")))?;
        if !(self.omega.is_finite() && self.omega > 0.0) {
            return Err(usage(format!(
                "`--omega`: must be a frequency > 0 rad/s, got {}",
                self.omega
            )));
        }
        Ok(p)
    }
}

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub point: PointArgs,
    /// Time step (s); default from the convergence study for the contact law.
    #[arg(long)]
    pub dt: Option<f64>,
    /// Number of runs with the initial vibrator angle spread evenly over one turn.
    #[arg(long, default_value_t = 1)]
    pub replicas: u32,
    /// Start the replicas as an initial-condition ensemble and group them into attractors
    /// (printed, and `attractors` in --json): `rest` overrides --start.
    #[arg(long, value_enum)]
    pub sampler: Option<Sampler>,
    /// The seed of the `perturbed` sampler's draws.
    #[arg(long, default_value_t = 1)]
    pub sampler_seed: u64,
    /// Write a decimated time series of the first replica to this CSV file.
    #[arg(long)]
    pub series: Option<PathBuf>,
    /// Keep every N-th step in the time series.
    #[arg(long, default_value_t = 10)]
    pub series_every: u64,
    /// Time-stepping scheme (implicit is the default; explicit is the old symplectic Euler,
    /// implicit-coupled and RK4 are for comparison).
    #[arg(long, value_enum, default_value_t = Scheme::Implicit)]
    pub scheme: Scheme,
    /// Print one JSON object instead of a summary.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub averaging: AveragingArgs,
}

/// Flags of the averaging window's rule (`engine::averaging`; the study keys of the same names).
#[derive(clap::Args, Debug, Clone)]
pub struct AveragingArgs {
    /// Precision target of velocity_mean (m/s, its calibrated standard error): the averaging
    /// window ends once it is met, between --t-average-min and --t-average (the maximum); 0: the
    /// fixed window.
    #[arg(long, default_value_t = 0.0)]
    pub average_tolerance: f64,
    /// The same target relative to |velocity_mean| (the larger of the two applies).
    #[arg(long, default_value_t = 0.0)]
    pub average_rel_tolerance: f64,
    /// The shortest averaging window under a target (s).
    #[arg(long, default_value_t = DEFAULT_T_AVERAGE_MIN)]
    pub t_average_min: f64,
    /// The averaging window's weight over each cell of whole rotor turns.
    #[arg(long, value_enum, default_value_t = Window::Flat)]
    pub window: Window,
    /// Rotor turns per cell of the averaging window.
    #[arg(long, default_value_t = DEFAULT_CELL_TURNS)]
    pub average_cell_turns: u32,
}

impl AveragingArgs {
    pub fn averaging(&self) -> Averaging {
        Averaging {
            window: self.window,
            tolerance: self.average_tolerance,
            rel_tolerance: self.average_rel_tolerance,
            t_min: self.t_average_min,
            cell_turns: self.average_cell_turns,
        }
    }
}

/// Columns of the `--series` CSV.
pub const SERIES_HEADER: [&str; 17] = [
    "t",
    "x",
    "y",
    "alpha",
    "phi",
    "f1",
    "f2",
    "vx",
    "vy",
    "valpha",
    "phidot",
    "vf1",
    "vf2",
    "feed_velocity_mean",
    "feed_displacement_mean",
    "foundation_fx",
    "foundation_fy",
];

pub fn series_row(t: f64, c: &Conveyor, s: &State) -> [f64; 17] {
    let b = &s.body;
    let f = c.body.foundation_force(b);
    [
        t,
        b.q[X],
        b.q[Y],
        b.q[ALPHA],
        b.q[PHI],
        b.q[F1],
        b.q[F2],
        b.v[X],
        b.v[Y],
        b.v[ALPHA],
        b.v[PHI],
        b.v[F1],
        b.v[F2],
        c.feed_mean_velocity(s),
        c.feed_mean_displacement(s),
        f[0],
        f[1],
    ]
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let params = a.point.params()?;
    let dt = a.dt.unwrap_or(default_dt(params.feed.contact, a.scheme));
    let ensemble = a.sampler.map(|sampler| Ensemble {
        sampler,
        seed: a.sampler_seed,
        perturbation: (sampler == Sampler::Perturbed).then(PerturbationBounds::default),
    });
    let perturbation = |r: u32| ensemble.and_then(|e| e.perturbation(0, r));
    let timing = Timing {
        dt,
        t_settle: a.point.t_settle,
        t_average: a.point.t_average,
        scheme: a.scheme,
        start: if a.sampler == Some(Sampler::Rest) {
            Start::Rest
        } else {
            a.point.start
        },
        settle_window: a.point.settle_window,
        averaging: a.averaging.averaging(),
    };
    timing.validate(&params)?;
    if a.replicas == 0 {
        return Err(usage("`--replicas`: must be at least 1"));
    }
    if a.series_every == 0 {
        return Err(usage("`--series-every`: must be at least 1"));
    }
    if a.replicas > MAX_REPLICAS {
        return Err(usage(format!(
            "`--replicas`: {} is beyond the limit of {MAX_REPLICAS} replicas for one point; use a study (`replicas` there) for more runs",
            a.replicas
        )));
    }
    // The series target is checked before minutes of computing, not after.
    let series_tmp = match &a.series {
        Some(path) => Some(check_series_target(path)?),
        None => None,
    };
    let spec = RunSpec::new(a.point.omega, timing);
    let started = std::time::Instant::now();
    let bar = progress_bar(timing.total_steps() * a.replicas as u64);
    let done = std::sync::atomic::AtomicU64::new(0);
    let tick = |step: u64| {
        if step.is_multiple_of(PROGRESS_EVERY) {
            let n = done.fetch_add(PROGRESS_EVERY, std::sync::atomic::Ordering::Relaxed);
            bar.set_position(n + PROGRESS_EVERY);
        }
    };

    let mut runs: Vec<Stats> = Vec::with_capacity(a.replicas as usize);
    let first = if let (Some(path), Some(tmp)) = (&a.series, &series_tmp) {
        let result = (|| -> anyhow::Result<Stats> {
            let mut w = csv::Writer::from_path(tmp)
                .map_err(|e| usage(format!("`--series`: cannot write {}: {e}", tmp.display())))?;
            w.write_record(SERIES_HEADER)?;
            let mut err: Option<csv::Error> = None;
            let every = a.series_every;
            let mut observe = |step: u64, t: f64, c: &Conveyor, s: &State| {
                if step.is_multiple_of(every) && err.is_none() {
                    if let Err(e) = w.serialize(series_row(t, c, s)) {
                        err = Some(e);
                    }
                }
                tick(step);
            };
            let st = run_instance_from(
                &params,
                &spec,
                replica_phase(0, a.replicas),
                perturbation(0).as_ref(),
                Some(&mut observe),
            );
            if let Some(e) = err {
                return Err(usage(format!(
                    "`--series`: cannot write {}: {e}",
                    tmp.display()
                )));
            }
            w.flush()
                .map_err(|e| usage(format!("`--series`: cannot write {}: {e}", tmp.display())))?;
            drop(w);
            crate::output::fs::publish(tmp, path).map_err(|e| {
                usage(format!(
                    "`--series`: cannot move the series into {}: {e}",
                    path.display()
                ))
            })?;
            Ok(st)
        })();
        if result.is_err() {
            let _ = std::fs::remove_file(tmp);
        }
        Some(result?)
    } else {
        None
    };
    let start = usize::from(first.is_some()) as u32;
    runs.extend(first);
    runs.extend(
        (start..a.replicas)
            .into_par_iter()
            .map(|r| {
                let mut observe = |step: u64, _: f64, _: &Conveyor, _: &State| tick(step);
                run_instance_from(
                    &params,
                    &spec,
                    replica_phase(r, a.replicas),
                    perturbation(r).as_ref(),
                    Some(&mut observe),
                )
            })
            .collect::<Vec<_>>(),
    );
    bar.finish_and_clear();
    let stats = Stats::combine(&runs);
    let found = ensemble.map(|_| {
        let rows: Vec<ResultRow> = runs
            .iter()
            .enumerate()
            .map(|(r, st)| {
                let inst = Instance {
                    index: r,
                    omega_ss: a.point.omega,
                    feed_mass: params.feed.mass,
                    eccentricity: params.vibrator.eccentricity,
                    replica: r as u32,
                    phi0: replica_phase(r as u32, a.replicas),
                    design: 0,
                };
                ResultRow::new(&inst, st)
            })
            .collect();
        attractor_rows(&rows, &attractors_of(&rows))
    });
    let wall = started.elapsed().as_secs_f64();
    if a.json {
        let mut obj = serde_json::to_value(&stats)?;
        let m = obj.as_object_mut().unwrap();
        m.insert("omega_ss".into(), a.point.omega.into());
        m.insert("feed_mass".into(), params.feed.mass.into());
        m.insert("eccentricity".into(), params.vibrator.eccentricity.into());
        m.insert("dt".into(), dt.into());
        m.insert("t_settle".into(), timing.t_settle.into());
        m.insert("t_average".into(), timing.t_average.into());
        m.insert("contact".into(), params.feed.contact.name().into());
        m.insert("drive".into(), params.motor.drive.name().into());
        m.insert("scheme".into(), timing.scheme.name().into());
        m.insert("start".into(), timing.start.name().into());
        m.insert("settle_window".into(), timing.settle_window.into());
        m.insert("window".into(), timing.averaging.window.name().into());
        m.insert(
            "average_tolerance".into(),
            timing.averaging.tolerance.into(),
        );
        m.insert(
            "average_rel_tolerance".into(),
            timing.averaging.rel_tolerance.into(),
        );
        m.insert(
            "replica_average_times".into(),
            runs.iter()
                .map(|r| r.average_time)
                .collect::<Vec<_>>()
                .into(),
        );
        // Steps each replica took: its settling (detected or capped) plus the window.
        let steps: Vec<u64> = runs.iter().map(|r| steps_taken(&timing, r)).collect();
        m.insert(
            "steps_per_instance".into(),
            steps.iter().copied().max().unwrap_or(0).into(),
        );
        m.insert("replica_steps".into(), steps.into());
        m.insert(
            "replica_velocities".into(),
            runs.iter()
                .map(|r| r.velocity_mean)
                .collect::<Vec<_>>()
                .into(),
        );
        if let (Some(e), Some(found)) = (&ensemble, &found) {
            m.insert("sampler".into(), e.sampler.name().into());
            m.insert("attractors".into(), serde_json::to_value(found)?);
        }
        m.insert("wall_time_s".into(), wall.into());
        println!("{}", serde_json::to_string(&obj)?);
    } else {
        print_summary(&params, &spec, &stats, wall);
        if let Some(found) = &found {
            print_attractors(found);
        }
    }
    Ok(())
}

/// The most replicas `simulate` runs for one point (each a full protocol run, all held in memory).
pub const MAX_REPLICAS: u32 = 100_000;

/// Steps between progress updates.
const PROGRESS_EVERY: u64 = 16_384;

/// A progress bar with ETA on a terminal for runs long enough to need one (over about 10⁷
/// instance-steps, several seconds); hidden otherwise and when stderr is not a terminal.
fn progress_bar(total_steps: u64) -> indicatif::ProgressBar {
    if total_steps < 10_000_000 {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(total_steps);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {percent:>3}% of at most {len} steps, ETA {eta}",
        )
        .unwrap()
        .progress_chars("=> "),
    );
    bar
}

/// Check that `--series` names a file that can be written, before anything is computed, and
/// return the temporary name it is written under (renamed into place at the end, removed on
/// failure).
pub fn check_series_target(path: &std::path::Path) -> anyhow::Result<PathBuf> {
    if path.is_dir() {
        return Err(usage(format!(
            "`--series`: {} is a directory; give a file name such as {}",
            path.display(),
            path.join("series.csv").display()
        )));
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => std::path::Path::new("."),
    };
    if !parent.is_dir() {
        return Err(usage(format!(
            "`--series`: cannot write {}: the folder {} does not exist",
            path.display(),
            parent.display()
        )));
    }
    let name = path
        .file_name()
        .ok_or_else(|| usage(format!("`--series`: {} is not a file name", path.display())))?;
    // Only a time series this command wrote is replaced: any other file (the study file itself,
    // a results table, a user's notes) is refused.
    if path.exists() {
        let first_line = std::fs::File::open(path)
            .ok()
            .and_then(|f| {
                use std::io::{BufRead, Read};
                let mut line = String::new();
                std::io::BufReader::new(f.take(4096))
                    .read_line(&mut line)
                    .ok()?;
                Some(line.trim_end().to_string())
            })
            .unwrap_or_default();
        if first_line != SERIES_HEADER.join(",") {
            return Err(usage(format!(
                "`--series`: {} exists and is not a time series written by `vibromap simulate` (its first line is not the series header), so it is not replaced; give another file name, or move the file away",
                path.display()
            )));
        }
    }
    let tmp = parent.join(format!(
        ".{}.partial-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    // Create and remove the temporary file now: a read-only folder fails here, not at the end.
    std::fs::File::create(&tmp)
        .map_err(|e| usage(format!("`--series`: cannot write {}: {e}", path.display())))?;
    let _ = std::fs::remove_file(&tmp);
    Ok(tmp)
}

/// Steps a finished run took: its settling and its averaging (a diverged run: the most it could
/// have taken).
pub fn steps_taken(timing: &Timing, s: &Stats) -> u64 {
    if s.settle_time.is_finite() && s.average_time.is_finite() {
        ((s.settle_time + s.average_time) / timing.dt).round() as u64
    } else {
        timing.total_steps()
    }
}

fn print_attractors(found: &[AttractorRow]) {
    println!("attractors          {}", found.len());
    for a in found {
        println!(
            "  {}: {:+.5} ± {:.5} m/s ({:.4} … {:.4}), {} run(s), share {:.3} [{:.3}, {:.3}], {}",
            a.attractor,
            a.velocity_mean,
            a.velocity_stderr,
            a.velocity_min,
            a.velocity_max,
            a.runs,
            a.share,
            a.share_low,
            a.share_high,
            if a.irregular { "irregular" } else { "regular" }
        );
    }
}

fn print_summary(p: &Params, spec: &RunSpec, s: &Stats, wall: f64) {
    println!(
        "ω_ss = {} rad/s, feed {} kg, e = {} m, contact {}, drive {}, scheme {}, {} start, dt = {:e} s, settled {:.2} s (cap {} s) + average {:.3} s (max {} s) = {} steps, {} replica(s)",
        spec.omega_ss,
        p.feed.mass,
        p.vibrator.eccentricity,
        p.feed.contact.name(),
        p.motor.drive.name(),
        spec.timing.scheme.name(),
        spec.timing.start.name(),
        spec.timing.dt,
        s.settle_time,
        spec.timing.t_settle,
        s.average_time,
        spec.timing.t_average,
        steps_taken(&spec.timing, s),
        s.replicas
    );
    if s.diverged {
        println!("DIVERGED: the state became non-finite or ran away; try a smaller --dt");
        return;
    }
    let dir = if s.velocity_mean > 0.0 {
        "right"
    } else {
        "left"
    };
    println!(
        "transport velocity  {:+.5} ± {:.5} m/s ({dir}); replicas {:+.5} … {:+.5}",
        s.velocity_mean, s.velocity_stderr, s.velocity_replica_min, s.velocity_replica_max
    );
    println!(
        "mean φ̇               {:.3} rad/s (slip {:.2} %)",
        s.phidot_mean,
        100.0 * (1.0 - s.phidot_mean / spec.omega_ss)
    );
    println!(
        "trough amplitude    x {:.3} mm, y {:.3} mm, vibration angle {:.1}°",
        s.amp_x * 1e3,
        s.amp_y * 1e3,
        s.vibration_angle_deg
    );
    println!(
        "eliminators         f1 {:.3} mm, f2 {:.3} mm",
        s.elim1_amp * 1e3,
        s.elim2_amp * 1e3
    );
    let a = &spec.timing.averaging;
    if a.uses_cells() {
        let target = match s.target_met {
            None => "no target".to_string(),
            Some(met) => format!(
                "target {} m/s{} {}",
                a.tolerance,
                if a.rel_tolerance > 0.0 {
                    format!(" or {} of |v|", a.rel_tolerance)
                } else {
                    String::new()
                },
                if met { "met" } else { "NOT met by t_average" }
            ),
        };
        println!(
            "averaging           {} cells of {} turns, {target}",
            a.window.name(),
            a.cell_turns
        );
    }
    println!("throw coefficient   {:.3}", s.throw_coefficient);
    println!("foundation force    {:.1} N peak", s.foundation_force_peak);
    println!(
        "settled             {}",
        if s.settled {
            "yes"
        } else {
            "NO (lengthen --t-settle)"
        }
    );
    println!("wall time           {wall:.2} s");
}
