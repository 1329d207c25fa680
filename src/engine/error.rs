//! The engine layer's one error type, [`Error`]: time settings the integrator cannot survive
//! ([`TimingError`]), a GPU that cannot run the batch ([`GpuError`]) and, through `#[from]`, the
//! model's. A CPU/GPU disagreement ([`Mismatch`]) is a verdict more than a failure, but it is a
//! `Result`'s error too and so one of the kinds.

pub use super::agreement::Mismatch;
pub use super::gpu::GpuError;
pub use super::protocol::TimingError;

/// Every error the engine layer returns.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Timing(#[from] TimingError),
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error(transparent)]
    Mismatch(#[from] Mismatch),
    #[error(transparent)]
    Model(#[from] crate::model::error::Error),
}

impl Error {
    /// The process exit status this error asks for: 2 where the user can fix the input (a time
    /// step, no adapter or no f64 for `--backend gpu`: another backend or precision does), 1 for a
    /// device that failed and for two runs that disagree.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Timing(_) => 2,
            Error::Gpu(e) => gpu_exit_code(e),
            Error::Mismatch(_) => 1,
            Error::Model(e) => e.exit_code(),
        }
    }

    /// The status `cause` asks for if it is this layer's error, one of its kinds or the model's;
    /// `None` for an error of another layer.
    pub fn exit_code_of(cause: &(dyn std::error::Error + 'static)) -> Option<i32> {
        if let Some(e) = cause.downcast_ref::<Error>() {
            return Some(e.exit_code());
        }
        if cause.is::<TimingError>() {
            return Some(2);
        }
        if let Some(e) = cause.downcast_ref::<GpuError>() {
            return Some(gpu_exit_code(e));
        }
        if cause.is::<Mismatch>() {
            return Some(1);
        }
        crate::model::error::Error::exit_code_of(cause)
    }
}

fn gpu_exit_code(e: &GpuError) -> i32 {
    match e {
        GpuError::NoAdapter(_) | GpuError::NoF64(_) => 2,
        GpuError::Device(_) | GpuError::Mismatch(_) | GpuError::Invalid(_) => 1,
    }
}
