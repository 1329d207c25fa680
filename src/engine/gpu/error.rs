//! The errors of the GPU path, every one a single line ([`one_line`]): the lowest module of
//! `engine::gpu` with [`super::state`], used by every other.

/// What can go wrong on the GPU path; every message is one line.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error("no GPU adapter: {0}")]
    NoAdapter(String),
    #[error("f64 not supported: {0}")]
    NoF64(String),
    #[error("GPU device error: {0}")]
    Device(String),
    #[error("instances do not fit one batch: {0}")]
    Mismatch(String),
    #[error("invalid GPU run: {0}")]
    Invalid(String),
}

/// Collapse a (possibly multi-line) message into one line.
pub(super) fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

pub(super) fn poisoned() -> GpuError {
    GpuError::Device("a GPU engine lock was poisoned by a panic in another thread".into())
}
