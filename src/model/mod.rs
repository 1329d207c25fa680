//! The physics in f64, one module per physical piece; nothing here knows about batches, files or GPUs.

pub mod body;
pub mod column_solve;
pub mod conveyor;
pub mod eliminators;
pub mod feed;
pub mod lane;
pub mod motor;
pub mod param_keys;
pub mod params;
#[cfg(test)]
mod test_rng;
pub mod vibration;

pub use conveyor::{Conveyor, DriveInput, Scheme, State};
pub use params::{ContactLaw, DriveKind, Params, VibrationParams};
