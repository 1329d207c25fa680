//! `vibromap scenario`: run a time-varying scenario (open-loop schedules or the feed-forward
//! controller) and write series.csv, summary.json and the plots of the paper's Figs. 12–14.
//! The arguments, the progress bar and the messages; the directory's policy and the files are
//! `control::scenario`'s (`prepare_dir`, `write_outputs`).

use crate::control::scenario::{
    prepare_dir, run as run_scenario, summarise, write_outputs, Input, Scenario,
};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario file (TOML), e.g. studies/scenarios/direction-right-to-left.toml.
    pub file: PathBuf,
    /// Output folder (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Control law to use instead of the one the scenario's `controller.law` names.
    #[arg(long)]
    pub law: Option<PathBuf>,
    /// Replace the scenario's files already in `--out` (and nothing else there).
    #[arg(long)]
    pub force: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let sc = Scenario::from_file(&a.file, a.law.as_deref())?;
    if let Input::Controlled { law, law_path, .. } = &sc.input {
        if law.file.contact != sc.params.feed.contact.name() || law.file.dt != sc.dt {
            eprintln!(
                "warning: the control law {} was made with contact `{}` and dt = {} s; this scenario runs `{}` with dt = {} s",
                law_path.display(),
                law.file.contact,
                law.file.dt,
                sc.params.feed.contact.name(),
                sc.dt
            );
        }
    }
    prepare_dir(&a.out, a.force)?;
    let total = sc.steps() + sc.warmup_steps();
    eprintln!(
        "scenario `{}`: {} s warm-up + {} s recorded, dt = {} s ({} steps)",
        sc.name, sc.warmup, sc.duration, sc.dt, total
    );
    let bar = if a.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total)
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {percent:>3}% ETA {eta}")
            .unwrap()
            .progress_chars("=> "),
    );
    let started = std::time::Instant::now();
    let result = run_scenario(&sc, &|n| bar.inc(n))?;
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    let summary = summarise(&sc, &result, wall);
    let mut files = write_outputs(&a.out, &sc, &result, &summary)?;
    files.push(crate::control::report::write_scenario(&a.out)?);
    if let Some(t) = result.diverged_at {
        eprintln!(
            "DIVERGED at t = {} s: the state became non-finite or ran away; try a smaller dt",
            // Rounded to the step's resolution: t is a sum of steps (0.30000000000000004 s).
            format!("{t:.9}")
                .trim_end_matches('0')
                .trim_end_matches('.')
        );
    }
    eprintln!("done in {wall:.1} s; mean feed velocity {:+.4} m/s over the first and {:+.4} m/s over the last {} s", summary.velocity_first_window, summary.velocity_last_window, sc.summary_window);
    for e in &summary.events {
        eprintln!(
            "  t = {} s, {}: velocity {:+.4} → {:+.4} m/s{}{}, peak amplitude x {:.2}×, y {:.2}× the larger steady one",
            e.start,
            e.description,
            e.velocity_before,
            e.velocity_after,
            e.error_after.map(|x| format!(" (error after {x:+.4})")).unwrap_or_default(),
            e.time_to_reverse.map(|x| format!(", reversed after {x:.3} s")).unwrap_or_default(),
            e.amp_x_ratio,
            e.amp_y_ratio
        );
    }
    for f in files {
        println!("{}", a.out.join(f).display());
    }
    if result.diverged_at.is_some() {
        anyhow::bail!("the scenario diverged");
    }
    Ok(())
}
