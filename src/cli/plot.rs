//! `vibromap plot`: another slice of a finished study, drawn from its tables without running
//! anything (`study::figures::slice` assembles the figure). Arguments, the directory check and messages.

use super::usage;
use crate::output::table::{Condition, Table};
use crate::study::figures::slice::{self, Request, Source};
use clap::Parser;
use std::path::PathBuf;

#[derive(Parser, Debug)]
pub struct Args {
    /// A finished study or merge directory (its results.csv is verified first).
    pub dir: PathBuf,
    /// Column on the x axis (`omega` or `omega_ss`, `feed_mass`, a design key such as
    /// `eliminators.k_f2`, or any column of the table).
    #[arg(long)]
    pub x: String,
    /// Column on the y axis: an axis of the table (a heat map of --z over x and y) or a
    /// measured column (a line plot, one series per free axis value).
    #[arg(long)]
    pub y: String,
    /// What colours a heat map [default: velocity_mean, for points].
    #[arg(long)]
    pub z: Option<String>,
    /// Keep only rows with KEY=VALUE (repeatable), e.g. --where feed_mass=20.
    #[arg(long = "where", value_name = "KEY=VALUE")]
    pub conditions: Vec<Condition>,
    /// Which table: `points` (default), `designs` or `designs-by-mass`.
    #[arg(long, default_value = "points", value_parser = ["points", "designs", "designs-by-mass"])]
    pub table: String,
    /// Folder for the figure [default: DIR/slices].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let study = super::lookup::finished_study(&a.dir, "no figure is drawn from it")?;
    let source = match a.table.as_str() {
        "designs" => Source::Designs,
        "designs-by-mass" => Source::DesignsByMass,
        _ => Source::Points,
    };
    let path = a.dir.join(source.file());
    if !path.is_file() {
        return Err(usage(format!(
            "`--table`: {} has no {} (design tables are written for studies with an `omega` axis of at least 3 values)",
            a.dir.display(),
            source.file()
        )));
    }
    let table = Table::read(&path)?;
    let out = a.out.clone().unwrap_or_else(|| a.dir.join("slices"));
    crate::output::own::claim(&out, crate::output::own::OutputKind::Slices)?;
    std::fs::create_dir_all(&out)
        .map_err(|e| usage(format!("`--out`: cannot create {}: {e}", out.display())))?;
    let req = Request {
        source,
        x: a.x.clone(),
        y: a.y.clone(),
        z: a.z.clone(),
        conditions: a.conditions.clone(),
    };
    for p in slice::draw(&study, &table, &req, &out)? {
        println!("{}", p.display());
    }
    Ok(())
}
