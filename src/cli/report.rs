//! `vibromap report DIR`: write report.html again for a finished output directory of `study`,
//! `merge`, `lookup` or `scenario` (after an upgrade, or after deleting it), verifying the
//! directory's checksums first where it keeps them (study, shard, merge).

use super::usage;
use crate::study::record::manifest::MANIFEST_FILE;
use crate::study::report::regenerate;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The output directory (`--out`) of a finished `vibromap study`, `merge`, `lookup` or
    /// `scenario`
    pub dir: PathBuf,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    use crate::control::report::{write_lookup, write_scenario, LOOKUP_FILES, SCENARIO_FILES};
    let dir = &a.dir;
    if !dir.is_dir() {
        return Err(usage(format!(
            "`DIR`: {} is not a directory; give the `--out` folder of a finished `vibromap study`, `merge`, `lookup` or `scenario`",
            dir.display()
        )));
    }
    let has = |files: &[&str]| files.iter().all(|f| dir.join(f).is_file());
    if dir.join("conveying_chart.csv").is_file() {
        return Err(usage(format!(
            "`DIR`: {} holds a conveying chart, which has no report page: its results are conveying_chart.csv and the figures in plots/",
            dir.display()
        )));
    }
    if dir.join(MANIFEST_FILE).is_file() {
        regenerate(dir)?;
    } else if has(&LOOKUP_FILES) {
        write_lookup(dir).map_err(|e| {
            usage(format!(
                "`DIR`: {e:#}; run `vibromap lookup MAP --targets … --out {} --force` to write it afresh",
                dir.display()
            ))
        })?;
    } else if has(&SCENARIO_FILES) {
        write_scenario(dir).map_err(|e| {
            usage(format!(
                "`DIR`: {e:#}; run `vibromap scenario FILE --out {} --force` to write it afresh",
                dir.display()
            ))
        })?;
    } else if let Ok(Some(j)) = crate::study::record::journal::Journal::load(dir) {
        // A study still running (or stopped): its page comes with its outputs.
        return Err(usage(format!(
            "`DIR`: {} holds an unfinished study (`{}`, {} of {} instances done), whose report.html is written with its outputs; finish it with `vibromap study STUDY --out {}{} --resume`",
            dir.display(),
            j.study.name,
            j.instances_done(),
            j.instances,
            dir.display(),
            j.shard.map(|s| format!(" --shard {s}")).unwrap_or_default()
        )));
    } else {
        return Err(usage(format!(
            "`DIR`: {} holds no finished run: a study or merge has {MANIFEST_FILE}, a lookup {}, a scenario {}; give the `--out` folder of one of those",
            dir.display(),
            LOOKUP_FILES.join(" and "),
            SCENARIO_FILES.join(" and ")
        )));
    }
    println!("{}", dir.join(crate::output::own::REPORT_FILE).display());
    Ok(())
}
