//! Scenarios: time-varying runs of the CPU reference integrator (`studies/scenarios/*.toml`),
//! open-loop schedules or the feed-forward controller. The file format and its checks are
//! `file`, the time-stepping loop and the recorded series `run`, the per-event summary
//! `summary`, the output directory and its files `output`; their items are re-exported here, so
//! callers name `control::scenario::…`.

mod file;
mod output;
mod run;
mod summary;

pub use file::{Input, Scenario, ScenarioError, ScenarioFile, MAX_RECORDS};
pub use output::{prepare_dir, write_outputs, OutDirError};
pub use run::{apply_feed_mass, run, Record, ScenarioRun};
pub use summary::{events, summarise, EventSummary, Summary};
