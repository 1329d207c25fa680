//! `vibromap modes`: tuned, simplified (paper's (13), (18), (19)) and full linearised natural
//! frequencies with mode shapes, as a table or one JSON object.

use super::usage;
use crate::linear::modes::{modal_report, ModalReport, COORD_NAMES};
use crate::model::Params;
use serde_json::json;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Parameter overrides (TOML; any subset of the keys of the parameters).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Vibrator eccentricity e (m); overrides vibrator.eccentricity of --config. Accepted for
    /// symmetry with the other commands: at constant speed e does not enter the natural frequencies.
    #[arg(long)]
    pub eccentricity: Option<f64>,
    /// Print one JSON object instead of tables.
    #[arg(long)]
    pub json: bool,
}

/// Defaults, then --config, then --eccentricity; validated. Shared with `frf`.
pub fn load_params(
    config: Option<&std::path::Path>,
    eccentricity: Option<f64>,
) -> anyhow::Result<Params> {
    let mut p = match config {
        Some(path) => Params::from_toml_file(path)?,
        None => Params::default(),
    };
    if let Some(e) = eccentricity {
        p.vibrator.eccentricity = e;
    }
    p.validate()
        .map_err(|e| usage(format!("{e} (from --eccentricity or --config)")))?;
    Ok(p)
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let p = load_params(a.config.as_deref(), a.eccentricity)?;
    let r = modal_report(&p);
    if a.json {
        println!("{}", serde_json::to_string(&to_json(&r))?);
    } else {
        print_tables(&r);
    }
    Ok(())
}

/// The JSON object: `tuned`, `simplified` and `full` are plain lists in rad/s, ascending within
/// each (tuned in eliminator order); the other keys describe them.
pub fn to_json(r: &ModalReport) -> serde_json::Value {
    json!({
        "units": "rad/s",
        "tuned": r.tuned,
        "tuned_labels": ["sqrt(k_f1/m1)", "sqrt(k_f2/m2)"],
        "simplified": r.simplified.iter().map(|s| s.omega).collect::<Vec<_>>(),
        "simplified_labels": r.simplified.iter().map(|s| s.label.clone()).collect::<Vec<_>>(),
        "simplified_formulas": r.simplified.iter().map(|s| s.formula.clone()).collect::<Vec<_>>(),
        "omega3_paper_printed": r.omega3_paper_printed,
        "full": r.full.iter().map(|m| m.omega).collect::<Vec<_>>(),
        "full_modes": r.full.iter().map(|m| json!({
            "omega": m.omega,
            "dominant": m.dominant_name(),
            "body_direction_deg": m.body_direction_deg(),
            "shape": COORD_NAMES.iter().zip(m.shape).map(|(n, v)| ((*n).to_string(), json!(v))).collect::<serde_json::Map<_, _>>(),
        })).collect::<Vec<_>>(),
        "shape_coordinates": COORD_NAMES,
        "shape_normalisation": "v^T M v = 1 (m or rad per sqrt(kg)), dominant component positive",
    })
}

fn print_tables(r: &ModalReport) {
    println!("Tuned eliminator frequencies (rad/s)");
    println!("  √(k_f1/m1)   {:9.2}", r.tuned[0]);
    println!("  √(k_f2/m2)   {:9.2}", r.tuned[1]);
    println!();
    println!("Simplified natural frequencies, paper (13), (18), (19) with k = k_x (rad/s)");
    for s in &r.simplified {
        println!("  {:<4} {:9.2}   {}", s.label, s.omega, s.formula);
    }
    println!(
        "  (paper prints ω3 = {:.2} in (20); (13) with the Nomenclature gives the value above)",
        r.omega3_paper_printed
    );
    println!();
    println!("Full linearised body (x, y, α, f1, f2), vibrator lumped into the body, undamped");
    print!(
        "  {:<4} {:>9}  {:<8} {:>8}",
        "mode", "ω (rad/s)", "dominant", "x–y dir"
    );
    for n in COORD_NAMES {
        print!(" {n:>11}");
    }
    println!();
    for (i, m) in r.full.iter().enumerate() {
        let dir = m
            .body_direction_deg()
            .map_or("—".to_string(), |d| format!("{d:.1}°"));
        print!(
            "  {:<4} {:9.2}  {:<8} {:>8}",
            i + 1,
            m.omega,
            m.dominant_name(),
            dir
        );
        // Round-off in decoupled components (1e-16 of the mode) would read as motion.
        let biggest = m.shape.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for v in m.shape {
            let v = if v.abs() < 1e-12 * biggest { 0.0 } else { v };
            print!(" {v:>11.4e}");
        }
        println!();
    }
    println!("  (shapes mass-normalised, vᵀ M v = 1, in m or rad per √kg;");
    println!("   x–y dir: direction of the body's translation from the horizontal)");
}
