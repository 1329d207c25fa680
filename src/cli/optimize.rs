//! `vibromap optimize FILE --out DIR [--resume | --force]`: search the machine design that
//! maximises (or minimises) an objective of the design metrics under constraints, by CMA-ES,
//! one generation per engine batch.
//!
//! Each generation is a study of its own, `DIR/gen-NNNN/` (its `study.toml` lists the
//! candidates as design points): it runs through `vibromap study --resume`, so it has the study
//! record's journal, chunks, checksums and kill safety, and a killed optimisation resumes inside
//! the generation it was in. The search state is not stored: it is replayed from the seed and the
//! finished generations' points.csv, so a resumed run reaches the same designs as an
//! uninterrupted one. `history.csv` (every candidate, its values, metrics and verdict) is written
//! again after each generation; at the end `best/` (the best design's own study over the
//! operating set, at `best_omega`), `start/` (the same for the machine the search started from),
//! report.html (convergence, the best against the start, constraint margins) and last
//! `best.toml` (the best feasible design as a `--config` parameter file), the folder's mark of a
//! finished optimisation.

use super::study::{execute, Request};
use super::usage;
use crate::engine::protocol::replica_phase;
use crate::optimize::bracket::{self, Bracket};
use crate::optimize::report::{self, Evaluation, Judged};
use crate::optimize::{rank, Metrics, Optimize, Score, METRICS};
use crate::output::fs::write_atomic;
use crate::output::own::{self, OutputKind, Owned};
use crate::output::results::{combine_points, read_results, results_csv, PointRow, ResultRow};
use crate::study::compute::run::{choose_engine, run_instances, Engine};
use crate::study::figures::designs;
use crate::study::finish as files;
use crate::study::report::STUDY_COPY;
use crate::study::{Instance, Study};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Optimisation file (TOML), e.g. studies/optimize/bands.toml.
    pub file: PathBuf,
    /// Output folder: optimize.toml (the file as given), gen-NNNN/ (one study per generation),
    /// bracket-NNNN/ (its bracketing rounds, with [bracket]), history.csv, best.toml, best/,
    /// start/, report.html.
    #[arg(long)]
    pub out: PathBuf,
    /// Continue the optimisation in --out (after an interruption).
    #[arg(long, conflicts_with = "force")]
    pub resume: bool,
    /// Replace an optimisation already in --out (its files only).
    #[arg(long)]
    pub force: bool,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// The optimisation's copy of its file: its marker, and what a resume is checked against.
pub const COPY: &str = "optimize.toml";

fn is_generation_dir(d: &str) -> bool {
    own::is_numbered(d, "gen-", 4, "")
}

/// A study directory the optimisation made (a generation, or `best/`): the study's files and
/// the study file it was run from.
static STUDY_DIR: Owned = Owned {
    files: |n| files::is_top_file(n) || n == STUDY_COPY,
    dirs: |d| (files::OUTPUTS.dirs)(d),
};

/// A generation's bracketing rounds (`bracket-NNNN/round-RR.csv`, each a results table).
static BRACKET_DIR: Owned = Owned {
    files: |n| own::is_numbered(n, "round-", 2, ".csv"),
    dirs: own::no_dirs,
};

fn is_bracket_dir(d: &str) -> bool {
    own::is_numbered(d, "bracket-", 4, "")
}

/// What `vibromap optimize` writes into its directory.
pub static OUTPUTS: Owned = Owned {
    files: |n| matches!(n, COPY | "history.csv" | "best.toml" | "report.html"),
    dirs: |d| {
        if is_bracket_dir(d) {
            return Some(&BRACKET_DIR);
        }
        (is_generation_dir(d) || d == "best" || d == "start").then_some(&STUDY_DIR)
    },
};

/// One row of history.csv.
struct Row {
    generation: u32,
    candidate: usize,
    values: Vec<f64>,
    score: Score,
    metrics: Metrics,
}

fn history_csv(opt: &Optimize, rows: &[Row]) -> anyhow::Result<Vec<u8>> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header = vec!["generation".to_string(), "candidate".to_string()];
    header.extend(opt.variables.iter().map(|(k, _)| k.clone()));
    header.extend(
        [
            "feasible",
            "objective",
            "violation",
            "points",
            "unsettled",
            "diverged",
        ]
        .map(String::from),
    );
    header.extend(METRICS.iter().map(|(k, _)| k.to_string()));
    w.write_record(&header)?;
    for r in rows {
        let mut rec = vec![r.generation.to_string(), r.candidate.to_string()];
        rec.extend(r.values.iter().map(|v| v.to_string()));
        rec.push(r.score.feasible.to_string());
        rec.push(r.score.objective.to_string());
        rec.push(r.score.violation.to_string());
        rec.push(r.metrics.points.to_string());
        rec.push(r.metrics.unsettled.to_string());
        rec.push(r.metrics.diverged.to_string());
        rec.extend(METRICS.iter().map(|(k, _)| r.metrics.values[k].to_string()));
        w.write_record(&rec)?;
    }
    w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))
}

/// The ownership rule for the optimisation's folder, and the check that a resume continues the
/// same optimisation. Returns whether the folder already holds this optimisation, finished.
fn prepare(a: &Args, text: &str) -> anyhow::Result<bool> {
    own::claim(&a.out, OutputKind::Optimize)?;
    let shown = a.out.display();
    let copy = a.out.join(COPY);
    match std::fs::read_to_string(&copy) {
        Ok(old) if !a.force => {
            if old != text {
                return Err(usage(format!(
                    "`--out`: {shown} holds another optimisation (its {COPY} differs from {}); use --force to replace its files, or choose another --out",
                    a.file.display()
                )));
            }
            let finished = a.out.join("best.toml").is_file();
            if !a.resume && !finished {
                return Err(usage(format!(
                    "`--out`: {shown} holds this optimisation, unfinished; use --resume to continue it or --force to start over"
                )));
            }
            return Ok(finished && !a.resume);
        }
        _ => {}
    }
    own::prepare(&a.out, OutputKind::Optimize, &OUTPUTS, a.force)?;
    write_atomic(&copy, text.as_bytes())?;
    Ok(false)
}

/// Where a generation's bracketing rounds go, and the engine that runs them: chosen at the
/// optimisation's first round and kept for the rest, so that a GPU is opened and its pipeline
/// compiled once, not once a generation.
struct Bracketing<'a> {
    settings: Bracket,
    dir: PathBuf,
    engine: &'a mut Option<Engine>,
}

/// Run (or continue) the generation's study in `dir` and judge its candidates; `engine` is the
/// bracketing rounds' (see [`Bracketing`]).
fn generation(
    opt: &Optimize,
    g: u32,
    designs: &[Vec<f64>],
    dir: &Path,
    quiet: bool,
    engine: &mut Option<Engine>,
) -> anyhow::Result<Vec<(Score, Metrics)>> {
    let name = format!("{}-gen-{g:04}", opt.name);
    // Candidates clamped onto the same face or corner of the box are one design: it is run
    // once (a study's points must differ) and judged for each of them.
    let mut distinct: Vec<Vec<f64>> = Vec::new();
    let slot: Vec<usize> = designs
        .iter()
        .map(|d| {
            distinct.iter().position(|x| x == d).unwrap_or_else(|| {
                distinct.push(d.clone());
                distinct.len() - 1
            })
        })
        .collect();
    let text = opt.generation_study(&name, &distinct);
    let bracket = opt.bracket.map(|settings| Bracketing {
        settings,
        dir: dir
            .parent()
            .unwrap_or(Path::new("."))
            .join(format!("bracket-{g:04}")),
        engine,
    });
    let (judged, _, _) = run_and_judge(opt, &name, &text, dir, distinct.len(), quiet, bracket)?;
    Ok(slot.iter().map(|&i| judged[i].clone()).collect())
}

/// Run (or continue) the study `text` (named `name`) in `dir` through `vibromap study
/// --resume`, keeping its file there as the study's copy, then the bracketing rounds into their
/// folder where `bracket` asks for them, and judge its `n` design points.
fn run_and_judge(
    opt: &Optimize,
    name: &str,
    text: &str,
    dir: &Path,
    n: usize,
    quiet: bool,
    bracket: Option<Bracketing>,
) -> anyhow::Result<(Vec<(Score, Metrics)>, Vec<PointRow>, Study)> {
    std::fs::create_dir_all(dir)
        .map_err(|e| usage(format!("`--out`: cannot create {}: {e}", dir.display())))?;
    let file = dir.join(STUDY_COPY);
    if std::fs::read_to_string(&file).ok().as_deref() != Some(text) {
        write_atomic(&file, text.as_bytes())?;
    }
    let study = Study::from_toml_str(text, name)
        .map_err(|e| anyhow::anyhow!("internal: the study {name} does not resolve: {e}"))?;
    execute(Request::resume(&file, study.clone(), dir, quiet))?;
    let mut rows = read_results(&dir.join("results.csv"))?;
    if let Some(b) = bracket {
        bracket_rounds(&study, &mut rows, b, quiet)?;
    }
    let (judged, points) = judge(opt, &study, &rows, n);
    Ok((judged, points, study))
}

/// The bracketing search's rounds (`optimize::bracket`) after a generation's study, its rows
/// `rows` extended with each round's. A round is one batch on the study's engine over every
/// design, written to `DIR/round-RR.csv` before the next is planned; a finished round is read
/// back, not run again, so a killed optimisation resumes at its last finished round and judges
/// the same points. The search stops early when every bracket is closed.
fn bracket_rounds(
    study: &Study,
    rows: &mut Vec<ResultRow>,
    bracketing: Bracketing,
    quiet: bool,
) -> anyhow::Result<()> {
    let threshold = designs::threshold_of(study);
    let Bracketing {
        settings: b,
        dir: bdir,
        engine,
    } = bracketing;
    let bdir = bdir.as_path();
    for r in 1..=b.rounds {
        let path = bdir.join(format!("round-{r:02}.csv"));
        if !path.is_file() {
            let insts = bracket_instances(study, rows, threshold, b.tolerance);
            if insts.is_empty() {
                break;
            }
            if engine.is_none() {
                *engine = Some(choose_engine(study)?.0);
            }
            let engine = engine.as_ref().expect("chosen above");
            if !quiet {
                eprintln!(
                    "  bracketing round {r}/{}: {} instances",
                    b.rounds,
                    insts.len()
                );
            }
            let mut new = Vec::with_capacity(insts.len());
            run_instances(
                study,
                engine,
                study.precision,
                &insts,
                &|_| {},
                &mut |chunk, stats| {
                    new.extend(chunk.iter().zip(stats).map(|(i, s)| study.result_row(i, s)));
                    Ok(())
                },
            )?;
            std::fs::create_dir_all(bdir)
                .map_err(|e| usage(format!("`--out`: cannot create {}: {e}", bdir.display())))?;
            write_atomic(&path, &results_csv(study.design_keys(), &new)?)?;
        }
        rows.extend(read_results(&path)?);
    }
    Ok(())
}

/// The next round's instances: for each curve (design, feed mass, eccentricity) of `rows`, the
/// ω that `bracket::next_omegas` asks for around the band edges and the reversal that the
/// metrics find on the curve so far, with every replica; numbered after the rows so far.
fn bracket_instances(
    study: &Study,
    rows: &[ResultRow],
    threshold: f64,
    tolerance: f64,
) -> Vec<Instance> {
    let points = combine_points(rows);
    let mut out = Vec::new();
    for m in designs::metrics(study, &points, threshold) {
        let mut curve: Vec<&PointRow> = points
            .iter()
            .filter(|p| {
                p.design.as_slice() == m.design.as_slice()
                    && p.feed_mass == m.feed_mass
                    && p.eccentricity == m.eccentricity
            })
            .collect();
        curve.sort_by(|a, b| a.omega_ss.total_cmp(&b.omega_ss));
        let roots: Vec<f64> = [m.right, m.left]
            .into_iter()
            .flatten()
            .flat_map(|b| [b.from, b.to])
            .chain(m.reversal_omega)
            .collect();
        for omega_ss in bracket::next_omegas(&curve, threshold, tolerance, &roots) {
            for replica in 0..study.replicas {
                out.push(Instance {
                    index: rows.len() + out.len(),
                    omega_ss,
                    feed_mass: m.feed_mass,
                    eccentricity: m.eccentricity,
                    replica,
                    phi0: replica_phase(replica, study.replicas),
                    design: m.design_point,
                });
            }
        }
    }
    out
}

/// The score and metrics of each of a finished study's `n` design points (one point, `n = 1`,
/// for a study without design axes) from its `rows`, and its points. The rows are always read
/// from the files, so that a resumed run judges exactly what a fresh one did.
fn judge(
    opt: &Optimize,
    study: &Study,
    rows: &[ResultRow],
    n: usize,
) -> (Vec<(Score, Metrics)>, Vec<PointRow>) {
    let points = combine_points(rows);
    let metrics = designs::metrics(study, &points, designs::threshold_of(study));
    let judged = (0..n)
        .map(|d| {
            let mine: Vec<_> = metrics.iter().filter(|m| m.design_point == d).collect();
            let m = Metrics::of(&mine, opt.objective.reversal_target);
            (opt.score(&m), m)
        })
        .collect();
    (judged, points)
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&a.file)
        .map_err(|e| usage(format!("cannot read {}: {e}", a.file.display())))?;
    let hint = a
        .file
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("optimize")
        .to_string();
    let opt = Optimize::from_toml_str(&text, &hint)
        .map_err(|e| usage(format!("{}: {e}", a.file.display())))?;
    let finished = prepare(&a, &text)?;
    if finished {
        eprintln!(
            "nothing to do: {} holds the finished optimisation `{}`; --force runs it again",
            a.out.display(),
            opt.name
        );
        return Ok(());
    }
    let (generations, lambda) = (opt.algorithm.generations, opt.population());
    eprintln!(
        "optimisation `{}`: {} over {} variables, {generations} generations × {lambda} designs × {} operating instances each",
        opt.name,
        opt.algorithm.name.label(),
        opt.variables.len(),
        opt.base.len()
    );
    let mut es = opt.search();
    let mut history: Vec<Row> = Vec::new();
    let mut bracket_engine: Option<Engine> = None;
    for g in 0..generations {
        let cands = es.ask();
        let designs: Vec<Vec<f64>> = cands.iter().map(|c| opt.values(&c.x)).collect();
        let judged = generation(
            &opt,
            g,
            &designs,
            &a.out.join(format!("gen-{g:04}")),
            a.quiet,
            &mut bracket_engine,
        )?;
        let scores: Vec<Score> = judged.iter().map(|(s, _)| *s).collect();
        let repairs: Vec<f64> = cands.iter().map(|c| c.repair).collect();
        let order = rank(&scores, &repairs);
        es.tell(&order.iter().map(|&i| &cands[i]).collect::<Vec<_>>());
        for (i, (score, metrics)) in judged.into_iter().enumerate() {
            history.push(Row {
                generation: g,
                candidate: i,
                values: designs[i].clone(),
                score,
                metrics,
            });
        }
        write_atomic(&a.out.join("history.csv"), &history_csv(&opt, &history)?)?;
        let feasible = scores.iter().filter(|s| s.feasible).count();
        let best = best_row(&history);
        eprintln!(
            "generation {}/{generations}: {feasible} of {lambda} feasible; best so far: {}",
            g + 1,
            best.map_or("none feasible".to_string(), |r| format!(
                "objective {:.6} at {}",
                r.score.objective,
                describe(&opt, &r.values)
            ))
        );
    }
    let Some(best) = best_row(&history) else {
        return Err(anyhow::anyhow!(
            "no feasible design in {} evaluations (see the violation column of {}); widen the bounds, relax the constraints, or run more generations",
            history.len(),
            a.out.join("history.csv").display()
        ));
    };
    let name = format!("{}-best", opt.name);
    let dir = a.out.join("best");
    let (best_score, best_metrics, best_points, best_study) =
        final_map(&opt, &dir, &name, &best.values, a.quiet)?;
    let params = super::params::to_commented_toml(&best_study.params)?;
    let header = format!(
        "# The best feasible design of optimisation `{}` (generation {}, candidate {}; objective {}), as a\n# parameter file for `vibromap study --config` or `vibromap simulate --config`.\n",
        opt.name, best.generation, best.candidate, best.score.objective
    );
    // The machine the search started from, on the same operating set, for the report.
    let start_values: Vec<f64> = opt
        .variables
        .iter()
        .map(|(k, _)| opt.base.params.numeric(k).unwrap_or(f64::NAN))
        .collect();
    let (start_score, start_metrics, start_points, _) = final_map(
        &opt,
        &a.out.join("start"),
        &format!("{}-start", opt.name),
        &start_values,
        a.quiet,
    )?;
    let evaluations: Vec<Evaluation> = history
        .iter()
        .map(|r| Evaluation {
            generation: r.generation,
            score: r.score,
        })
        .collect();
    let html = report::render(
        &opt,
        &evaluations,
        &Judged {
            values: &best.values,
            metrics: &best_metrics,
            score: best_score,
            points: &best_points,
        },
        &Judged {
            values: &start_values,
            metrics: &start_metrics,
            score: start_score,
            points: &start_points,
        },
    )?;
    write_atomic(&a.out.join("report.html"), html.as_bytes())?;
    write_atomic(
        &a.out.join("best.toml"),
        format!("{header}{params}").as_bytes(),
    )?;
    println!("{}", a.out.join("history.csv").display());
    println!("{}", a.out.join("best.toml").display());
    println!("{}", dir.join("results.csv").display());
    println!("{}", a.out.join("report.html").display());
    eprintln!(
        "best: {} (objective {})",
        describe(&opt, &best.values),
        best.score.objective
    );
    Ok(())
}

/// Run (or continue) the study of one design (`values`) over the operating set at the best
/// map's resolution in `dir`, and judge it as a generation's candidates are judged.
fn final_map(
    opt: &Optimize,
    dir: &Path,
    name: &str,
    values: &[f64],
    quiet: bool,
) -> anyhow::Result<(Score, Metrics, Vec<PointRow>, Study)> {
    let text = opt.best_study(name, values);
    let (mut judged, points, study) = run_and_judge(opt, name, &text, dir, 1, quiet, None)?;
    let (score, metrics) = judged.remove(0);
    Ok((score, metrics, points, study))
}

/// The best feasible row: the largest objective, the earliest on a tie.
fn best_row(history: &[Row]) -> Option<&Row> {
    history
        .iter()
        .filter(|r| r.score.feasible)
        .fold(None, |best: Option<&Row>, r| match best {
            Some(b) if b.score.objective >= r.score.objective => Some(b),
            _ => Some(r),
        })
}

fn describe(opt: &Optimize, values: &[f64]) -> String {
    opt.variables
        .iter()
        .zip(values)
        .map(|((k, _), v)| format!("{k} = {v}"))
        .collect::<Vec<_>>()
        .join(", ")
}
