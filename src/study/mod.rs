//! Parameter studies, in floors (bottom to top; a floor names only floors below it, checked by
//! `tests/it/layers.rs`):
//! 1. `definition` and `error`: the study file, its axes and design space, the grid of instances, shards;
//! 2. `compute`: choosing the engine and computing chunks of instances (`run`, `chunking`);
//! 3. `record`: the durable record of an output directory (journal, chunk files, sums, lock,
//!    `merge.json`, the manifest's schema) and whether a directory holds a finished, intact run;
//! 4. `figures`: the analysis of a run's rows (`assemble`, `designs`) and its figures (`plots`,
//!    `design_plots`, `slice`);
//! 5. `report`: report.html, from the record and the figures;
//! 6. `finish`: the final write phase (results, tables, figures, manifest, report) and the files
//!    a study directory holds;
//! 7. `dir`: the output directory's lifecycle (`--force`, `--resume`, `--repair`);
//! 8. `session`, `merge`, `estimate`: one durable run, a merge of shards, `--dry-run`.
//!
//! [`Error`] (`error.rs`, on the bottom floor) is the one error type of the layer, with the exit
//! status each kind asks for.

pub mod compute;
pub mod definition;
pub mod dir;
pub mod error;
pub mod estimate;
pub mod figures;
pub mod finish;
pub mod merge;
pub mod record;
pub mod report;
pub mod session;

pub use definition::*;
pub use error::{Error, Refusal};
