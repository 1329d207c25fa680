//! Integrating instances: the CPU reference integrator and the statistics both engines return.

pub mod agreement;
pub mod averaging;
pub mod cpu;
pub mod error;
pub mod gpu;
pub mod lanes;
pub mod protocol;
pub mod stats;
pub mod status;

pub use cpu::{run_instance, run_replicas, RunSpec, Timing};
pub use stats::{Stats, StatsAccumulator};
pub use status::Status;
