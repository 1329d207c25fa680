//! The physics in f64, one module per physical piece; nothing here knows about batches, files or GPUs.

pub mod body;
pub mod column_solve;
pub mod conveyor;
pub mod eliminators;
pub mod error;
pub mod feed;
pub mod lane;
pub mod motor;
pub mod param_keys;
pub mod params;
#[cfg(test)]
mod test_rng;
pub mod vibration;

pub use conveyor::{Conveyor, DriveInput, Scheme, State};

/// A number as a message shows it: plainly where that is short (`15`, `0.02`), in exponent form
/// where plain digits would run long (`1e300` printed 301 digits, `1e-12` as `0.000000000001`).
pub fn shown(v: impl std::borrow::Borrow<f64>) -> String {
    let v = *v.borrow();
    if v == 0.0 || !v.is_finite() || (1e-4..1e6).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}
pub use params::{ContactLaw, DriveKind, Params, VibrationParams};
