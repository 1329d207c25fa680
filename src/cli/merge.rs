//! `vibromap merge`: combine the shard directories of one study (`vibromap study --shard K/N`)
//! into the results.csv, points.csv, manifest.json and plots a single run would have written,
//! after checking that the shards belong to one study and program version, are finished and
//! intact, and cover the grid exactly once.
//!
//! `--out` is refused when it already holds outputs, unless they are this same merge, intact
//! (nothing to do), or `--force` is given, which replaces only vibromap's own files there (see
//! `output::own`). The merge records its files and their sums in `merge.json`.
//!
//! The checks, the policy and the writing are `study::merge`'s; this holds the arguments, the
//! messages and the exit status (2 for every refusal).

use crate::study::merge::{merge, Merged};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Shard directories (the `--out` of each `vibromap study --shard K/N`).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Where the merged results go (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace the outputs already in `--out` (vibromap's own files only: results.csv,
    /// points.csv, manifest.json, merge.json, the study plots); other files stay.
    #[arg(long)]
    pub force: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let merged = merge(&a.dirs, &a.out, a.force, super::STUDY_DERIVED)?;
    match merged {
        Merged::NothingToDo { study, instances } => eprintln!(
            "nothing to do: {} holds the merge of study `{study}` ({instances} instances), intact; --force merges again",
            a.out.display()
        ),
        Merged::Written {
            shards,
            study,
            instances,
            files,
        } => {
            eprintln!("merged {shards} shard(s) of study `{study}`: {instances} instances");
            for f in files {
                println!("{}", a.out.join(f).display());
            }
        }
    }
    Ok(())
}
