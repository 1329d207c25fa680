//! Computing a study's instances: the engine chosen (`run`, the worker thread that computes the
//! planned chunks) and how much work a chunk holds (`chunking`). Above the definition, below
//! the record: nothing here writes a file.

pub mod chunking;
pub mod run;
