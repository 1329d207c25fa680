//! `vibromap lookup`: turn a velocity map into the control law — the table of ω_ss per feed mass
//! and target velocity (the paper's Table 1), its two fits (control-law.toml), the Fig. 11 plots
//! and, with several targets per direction, the ω(mass, velocity) surfaces.

use super::usage;
use crate::control::law::{ControlLaw, Direction};
use crate::control::lookup::{
    build_law, find_root, BandRule, MapPoint, Refine, TableRow, VelocityOracle,
};
use crate::control::plots::{lookup_plots, surface_plot};
use crate::engine::cpu::{run_replicas, RunSpec};
use crate::output::attractors::point_of;
use crate::output::results::{csv_bytes, read_results, write_atomic, ResultRow};
use crate::study::Study;
use anyhow::Context;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// A study file (TOML), which is run first, or the output folder / results.csv of `vibromap study`.
    pub input: PathBuf,
    /// Target velocities (m/s), comma-separated; the sign is the direction (+ to the right).
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        required = true
    )]
    pub targets: Vec<f64>,
    /// Output folder; default `lookup-<study name>` for a study file, `<results folder>/lookup` otherwise.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Half-width of the band excluded around each natural frequency and below the resonance (rad/s).
    #[arg(long, default_value_t = 2.0)]
    pub guard: f64,
    /// Simulations per root to refine the map's bracket (0: interpolate the map only).
    #[arg(long, default_value_t = 3)]
    pub refine: u32,
    /// Stop refining once the bracket is narrower than this (rad/s).
    #[arg(long, default_value_t = 0.005)]
    pub omega_tol: f64,
    /// Study file with the parameters of a results.csv that has no manifest.json beside it.
    #[arg(long)]
    pub study: Option<PathBuf>,
    /// Use this eccentricity of a map that has several (m).
    #[arg(long)]
    pub eccentricity: Option<f64>,
    /// Replace a control law already in the output folder (the lookup's own files only; a
    /// study file's map in `map/` is kept and reused).
    #[arg(long)]
    pub force: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Fresh replicas of the study's protocol at one operating point.
struct CpuOracle<'a> {
    study: &'a Study,
    eccentricity: f64,
}

impl VelocityOracle for CpuOracle<'_> {
    fn velocity(&self, feed_mass: f64, omega: f64) -> (f64, f64) {
        let mut p = self.study.params.clone();
        p.feed.mass = feed_mass;
        p.vibrator.eccentricity = self.eccentricity;
        let (s, _) = run_replicas(
            &p,
            &RunSpec::new(omega, self.study.timing),
            self.study.replicas,
        );
        (s.velocity_mean, s.velocity_stderr)
    }
}

/// [`crate::study::record::verify::finished_map`] as a usage error (exit 2).
pub(crate) fn verify_map(csv: &Path, dir: &Path, purpose: &str) -> anyhow::Result<()> {
    Ok(crate::study::record::verify::finished_map(
        csv, dir, purpose,
    )?)
}

/// [`crate::study::record::verify::finished_study`] as a usage error (exit 2).
pub(crate) fn finished_study(dir: &Path, purpose: &str) -> anyhow::Result<Study> {
    Ok(crate::study::record::verify::finished_study(dir, purpose)?)
}

fn study_from_manifest(path: &Path) -> anyhow::Result<Study> {
    let dir = path.parent().unwrap_or(Path::new("."));
    match crate::study::record::manifest::Manifest::load_study(dir) {
        Ok(Some(s)) => Ok(s),
        Ok(None) => Err(usage(format!(
            "cannot read {}: no such file",
            path.display()
        ))),
        Err(e) => Err(usage(e)),
    }
}

/// Run the study file into `out/map` through `vibromap study --resume`: the map gets the study's
/// journal, chunked progress, signal handling and outputs, so an interrupted lookup continues its
/// map when run again and a finished map is reused. Returns the map's rows.
fn run_study(input: &Path, out: &Path, quiet: bool) -> anyhow::Result<Vec<ResultRow>> {
    let map = out.join("map");
    eprintln!(
        "lookup: the velocity map goes to {} (run the same command again to continue it after an interruption)",
        map.display()
    );
    let study = Study::from_file(input)?;
    super::study::execute(super::study::Request::resume(input, study, &map, quiet))?;
    Ok(read_results(&map.join("results.csv"))?)
}

/// The ownership rule of `output::own` for a lookup's folder.
fn prepare_out(out: &Path, force: bool) -> anyhow::Result<()> {
    crate::output::own::prepare(
        out,
        crate::output::own::OutputKind::Lookup,
        &crate::control::lookup::OUTPUTS,
        force,
    )?;
    Ok(())
}

/// A control law maps (feed mass, target) to ω_ss for one machine, so a study with design axes
/// gives one law per design point: the study narrowed to that design (its values folded into the
/// parameters, the design axes gone) and the rows of that design.
fn per_design(study: &Study, rows: &[ResultRow]) -> Vec<(usize, Study, Vec<ResultRow>)> {
    if study.design.is_empty() {
        return vec![(0, study.clone(), rows.to_vec())];
    }
    (0..study.design.len())
        .map(|d| {
            let point = study.design.point(d);
            let mut one = study.clone();
            one.params = study.design.apply(&study.params, d);
            one.design = Default::default();
            let mine = rows
                .iter()
                .filter(|r| r.design == point)
                .map(|r| ResultRow {
                    design: Vec::new(),
                    ..r.clone()
                })
                .collect();
            (d, one, mine)
        })
        .collect()
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if let Some(bad) = a.targets.iter().find(|t| !t.is_finite() || **t == 0.0) {
        return Err(usage(format!("`--targets`: every target must be a non-zero velocity in m/s (its sign is the direction), got {bad}")));
    }
    if !(a.guard.is_finite() && a.guard >= 0.0) {
        return Err(usage(format!(
            "`--guard`: must be >= 0 rad/s, got {}",
            a.guard
        )));
    }
    if !(a.omega_tol.is_finite() && a.omega_tol > 0.0) {
        return Err(usage(format!(
            "`--omega-tol`: must be > 0 rad/s, got {}",
            a.omega_tol
        )));
    }
    let mut targets = a.targets.clone();
    targets.sort_by(f64::total_cmp);
    targets.dedup();
    let is_study = a.input.is_file() && a.input.extension().is_some_and(|e| e == "toml");
    let (study, rows, out) = if is_study {
        let study = Study::from_file(&a.input)?;
        let out = a
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from(format!("lookup-{}", study.name)));
        prepare_out(&out, a.force)?;
        let rows = run_study(&a.input, &out, a.quiet)?;
        (study, rows, out)
    } else {
        let (csv, dir) = if a.input.is_dir() {
            (a.input.join("results.csv"), a.input.clone())
        } else if a.input.is_file() {
            (
                a.input.clone(),
                a.input.parent().map(Path::to_path_buf).unwrap_or_default(),
            )
        } else {
            return Err(usage(format!(
                "`INPUT`: {} is neither a study file (.toml) nor a results folder or results.csv",
                a.input.display()
            )));
        };
        if !csv.is_file() {
            return Err(usage(format!(
                "`INPUT`: {} has no results.csv",
                dir.display()
            )));
        }
        verify_map(&csv, &dir, "no control law is built from it")?;
        let study = match &a.study {
            Some(p) => {
                let given = Study::from_file(p)?;
                // The refinement reruns the machine: it must be the map's own machine.
                let m = dir.join("manifest.json");
                if m.is_file() {
                    let own = study_from_manifest(&m)?;
                    let (fp_given, fp_own) = (
                        crate::study::record::journal::fingerprint(&given),
                        crate::study::record::journal::fingerprint(&own),
                    );
                    if fp_given != fp_own {
                        return Err(usage(format!(
                            "`--study`: {} is not the study the map was made with (its fingerprint is {fp_given}, the map's `{}` is {fp_own}), so the refinement would run another machine; leave out --study to use the map's own study, or pass the study file the map was computed from",
                            p.display(),
                            own.name
                        )));
                    }
                }
                given
            }
            None => {
                let m = dir.join("manifest.json");
                if !m.is_file() {
                    return Err(usage(format!(
                        "`INPUT`: no manifest.json beside {}; pass the study file with --study",
                        csv.display()
                    )));
                }
                study_from_manifest(&m)?
            }
        };
        let rows = read_results(&csv)?;
        // A results.csv with no manifest cannot be fingerprinted: its rows must at least be the
        // study's instances.
        if let Some(r) = rows.iter().find(|r| {
            r.index >= study.len() || {
                let i = study.instance(r.index);
                (r.omega_ss, r.feed_mass, r.eccentricity, r.replica)
                    != (i.omega_ss, i.feed_mass, i.eccentricity, i.replica)
            }
        }) {
            return Err(usage(format!(
                "`{}`: row {} of {} (ω_ss = {}, feed mass = {}) is not instance {} of study `{}`, so the map was not made with this study; pass the study file the map was computed from",
                if a.study.is_some() { "--study" } else { "INPUT" },
                r.index,
                csv.display(),
                r.omega_ss,
                r.feed_mass,
                r.index,
                study.name
            )));
        }
        let out = a.out.clone().unwrap_or_else(|| dir.join("lookup"));
        (study, rows, out)
    };
    if !is_study {
        prepare_out(&out, a.force)?;
    }
    // Each law creates its folder (a design's below `out`).
    let designs = per_design(&study, &rows);
    if designs.len() == 1 {
        let (_, study, rows) = designs.into_iter().next().expect("one design");
        return law_for_one_machine(&a, &targets, study, rows, out);
    }
    // One law per design point, each in its own folder, and an index naming them.
    let mut index = csv::Writer::from_writer(Vec::new());
    let mut header = vec!["design_point".to_string()];
    header.extend(study.design_keys().iter().cloned());
    header.push("law".into());
    header.push("no_law_because".into());
    index.write_record(&header)?;
    // A design without a law (no root for a target, too few masses in its band) is reported in
    // the index and on stderr, and the other designs still get theirs.
    let (mut made, mut failed) = (0usize, Vec::new());
    for (d, one, mine) in designs {
        let folder = format!("design-{d}");
        eprintln!(
            "lookup: design point {d} ({}) → {folder}/",
            study.design.describe(d)
        );
        let mut record = vec![d.to_string()];
        record.extend(study.design.point(d).iter().map(|v| v.to_string()));
        match law_for_one_machine(&a, &targets, one, mine, out.join(&folder)) {
            Ok(()) => {
                made += 1;
                record.push(format!("{folder}/control-law.toml"));
                record.push(String::new());
            }
            Err(e) => {
                let why = format!("{e:#}").replace("error: ", "");
                eprintln!("warning: design point {d} has no control law: {why}");
                record.push(String::new());
                record.push(why);
                failed.push(d);
            }
        }
        index.write_record(&record)?;
    }
    let bytes = index.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?;
    write_atomic(&out.join("designs.csv"), &bytes)?;
    println!("{}", out.join("designs.csv").display());
    if made == 0 {
        return Err(usage(format!(
            "no design point has a control law (see the `no_law_because` column of {})",
            out.join("designs.csv").display()
        )));
    }
    if !failed.is_empty() {
        eprintln!(
            "lookup: {made} design points have a law; {} have none (design points {}): see {}",
            failed.len(),
            failed
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", "),
            out.join("designs.csv").display()
        );
    }
    Ok(())
}

/// The law of one machine: the table, both fits, the plots and the page, into `out`.
fn law_for_one_machine(
    a: &Args,
    targets: &[f64],
    study: Study,
    rows: Vec<ResultRow>,
    out: PathBuf,
) -> anyhow::Result<()> {
    crate::output::own::claim(&out, crate::output::own::OutputKind::Lookup)?;
    std::fs::create_dir_all(&out)
        .map_err(|e| usage(format!("`--out`: cannot create {}: {e}", out.display())))?;

    let mut ecc: Vec<f64> = rows.iter().map(|r| r.eccentricity).collect();
    ecc.sort_by(f64::total_cmp);
    ecc.dedup();
    let e = match (a.eccentricity, ecc.as_slice()) {
        (Some(e), _) if ecc.contains(&e) => e,
        (Some(e), _) => {
            return Err(usage(format!(
                "`--eccentricity`: the map has no eccentricity {e}; it has {ecc:?}"
            )))
        }
        (None, [one]) => *one,
        (None, []) => return Err(usage("`INPUT`: results.csv has no rows")),
        (None, _) => {
            return Err(usage(format!(
                "`--eccentricity`: the map has several eccentricities {ecc:?}; choose one"
            )))
        }
    };
    // An ensemble's points carry their direction certainty, from their runs' attractors.
    let points: Vec<_> = crate::output::results::group_points(&rows)
        .into_iter()
        .filter(|g| g[0].eccentricity == e)
        .map(|g| point_of(g, study.ensemble.is_some()).0)
        .collect();
    let certainty_of =
        |p: &crate::output::results::PointRow| p.ensemble.map(|c| c.direction_certainty);
    let level = crate::study::figures::designs::certainty_level_of(&study);
    let uncertain: Vec<String> = points
        .iter()
        .filter(|p| certainty_of(p).is_some_and(|c| c < level))
        .map(|p| format!("{} kg at {} rad/s", p.feed_mass, p.omega_ss))
        .collect();
    if !uncertain.is_empty() {
        eprintln!(
            "lookup: {} point(s) whose direction certainty is below {level} are not solved on: {}",
            uncertain.len(),
            uncertain.join(", ")
        );
    }
    let mut masses: Vec<f64> = points.iter().map(|p| p.feed_mass).collect();
    masses.sort_by(f64::total_cmp);
    masses.dedup();
    if masses.len() < 2 {
        return Err(usage(format!(
            "`INPUT`: the map has {} feed mass{} ({}), but a control law interpolates ω_ss over the feed mass and needs at least 2 feed masses; add values to `axes.feed_mass` of the study",
            masses.len(),
            if masses.len() == 1 { "" } else { "es" },
            masses.iter().map(|m| format!("{m} kg")).collect::<Vec<_>>().join(", ")
        )));
    }
    let mut params = study.params.clone();
    params.vibrator.eccentricity = e;
    let band = BandRule::for_params(&params, a.guard);
    eprintln!(
        "lookup: {} feed masses, targets {:?} m/s; band: ω < {:.3} rad/s (resonance {:.3} − guard {}), ±{} rad/s around each natural frequency",
        masses.len(),
        targets,
        band.resonance - band.guard,
        band.resonance,
        band.guard,
        band.guard
    );
    let oracle = CpuOracle {
        study: &study,
        eccentricity: e,
    };
    let refine = Refine {
        max_iterations: a.refine,
        omega_tol: a.omega_tol,
    };
    let jobs: Vec<(f64, f64)> = targets
        .iter()
        .flat_map(|&t| masses.iter().map(move |&m| (m, t)))
        .collect();
    if a.refine > 0 {
        eprintln!(
            "lookup: refining {} roots with up to {} simulations each ({} replicas × {} steps)",
            jobs.len(),
            a.refine,
            study.replicas,
            study.timing.total_steps()
        );
    }
    let table: Vec<TableRow> = jobs
        .par_iter()
        .map(|&(m, t)| {
            let map: Vec<MapPoint> = points
                .iter()
                .filter(|p| p.feed_mass == m && p.status != "diverged")
                .map(|p| MapPoint {
                    omega: p.omega_ss,
                    velocity: p.velocity_mean,
                    stderr: p.velocity_stderr,
                    certain: certainty_of(p).is_none_or(|c| c >= level),
                })
                .collect();
            let row = find_root(m, &map, t, &band, refine, Some(&oracle));
            if !a.quiet {
                eprintln!(
                    "  {m} kg, {t:+} m/s: {} ω = {:.4} ± {:.4} rad/s ({} simulations)",
                    row.status, row.omega, row.omega_uncertainty, row.refinements
                );
            }
            row
        })
        .collect();
    write_atomic(&out.join("table.csv"), &csv_bytes(&table)?)?;
    print_table(&table, targets);
    let law_file = match build_law(
        &table,
        targets,
        &format!("{} ({})", study.name, a.input.display()),
        e,
        params.feed.contact.name(),
        study.timing.dt,
    ) {
        Ok(l) => l,
        Err(u) => {
            return Err(usage(format!(
                "{}; table written to {}",
                u.0,
                out.join("table.csv").display()
            )))
        }
    };
    let law = ControlLaw::new(law_file.clone())
        .map_err(|e| anyhow::anyhow!("internal: the law just built does not load: {e}"))?;
    write_atomic(
        &out.join("control-law.toml"),
        law.to_toml_string().as_bytes(),
    )?;
    let mut files = vec!["table.csv".to_string(), "control-law.toml".to_string()];
    files.extend(lookup_plots(&out, &law_file, &table).context("writing the law plots")?);
    for dir in [Direction::Right, Direction::Left] {
        let speeds: Vec<f64> = targets
            .iter()
            .filter(|t| Direction::of_velocity(**t) == dir)
            .map(|t| t.abs())
            .collect();
        if speeds.len() < 2 {
            continue;
        }
        let mut speeds = speeds;
        speeds.sort_by(f64::total_cmp);
        let omega: Vec<Vec<f64>> = masses
            .iter()
            .map(|&m| {
                speeds
                    .iter()
                    .map(|&s| {
                        table
                            .iter()
                            .find(|r| r.feed_mass == m && r.target_velocity == dir.sign() * s)
                            .map(|r| r.omega)
                            .unwrap_or(f64::NAN)
                    })
                    .collect()
            })
            .collect();
        let mut rows_csv = Vec::new();
        for (i, &m) in masses.iter().enumerate() {
            for (j, &s) in speeds.iter().enumerate() {
                rows_csv.push(SurfaceRow {
                    feed_mass: m,
                    velocity: dir.sign() * s,
                    omega: omega[i][j],
                });
            }
        }
        let name = format!("surface_{}.csv", dir.name());
        write_atomic(&out.join(&name), &csv_bytes(&rows_csv)?)?;
        files.push(name);
        files.extend(
            surface_plot(&out, dir.name(), &masses, &speeds, &omega)
                .context("writing the surface plot")?,
        );
    }
    files.push(crate::control::report::write_lookup(&out)?);
    for f in files {
        println!("{}", out.join(f).display());
    }
    Ok(())
}

#[derive(serde::Serialize)]
struct SurfaceRow {
    feed_mass: f64,
    velocity: f64,
    omega: f64,
}

fn print_table(table: &[TableRow], targets: &[f64]) {
    println!(
        "{:>10}  {}",
        "mass (kg)",
        targets
            .iter()
            .map(|t| format!("{:>28}", format!("ω for {t:+} m/s (rad/s)")))
            .collect::<String>()
    );
    let mut masses: Vec<f64> = table.iter().map(|r| r.feed_mass).collect();
    masses.sort_by(f64::total_cmp);
    masses.dedup();
    for m in masses {
        let cells: String = targets
            .iter()
            .map(|t| {
                match table
                    .iter()
                    .find(|r| r.feed_mass == m && r.target_velocity == *t)
                {
                    Some(r) if r.omega.is_finite() => format!(
                        "{:>28}",
                        format!(
                            "{:.4} ± {:.4}{}",
                            r.omega,
                            r.omega_uncertainty,
                            if r.status == "ok" { "" } else { " *" }
                        )
                    ),
                    Some(r) => format!("{:>28}", r.status),
                    None => format!("{:>28}", "-"),
                }
            })
            .collect();
        println!("{m:>10}  {cells}");
    }
    if table.iter().any(|r| r.status == "not-unique") {
        println!("  * several roots in the band; the one nearest the reversal to the other direction was taken (see table.csv)");
    }
}
