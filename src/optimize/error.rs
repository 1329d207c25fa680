//! The optimize layer's one error type, [`Error`]: an optimisation file refused
//! ([`OptimizeError`], the key at fault) and, through `#[from]`, the study layer's (and so every
//! layer's below).

pub use super::OptimizeError;

/// Every error the optimize layer returns.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Refused(#[from] OptimizeError),
    #[error(transparent)]
    Study(#[from] crate::study::Error),
    /// A failure that is not the user's to fix (the report page could not be written).
    #[error(transparent)]
    Failure(#[from] anyhow::Error),
}

impl Error {
    /// The process exit status this error asks for: 2 for a refused file, the study layer's own
    /// status, 1 for a failure.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Refused(_) => 2,
            Error::Study(e) => e.exit_code(),
            Error::Failure(_) => 1,
        }
    }

    /// The status `cause` asks for if it is this layer's error, one of its kinds or a layer's
    /// below; `None` for an error of a layer above or beside (control).
    pub fn exit_code_of(cause: &(dyn std::error::Error + 'static)) -> Option<i32> {
        if let Some(e) = cause.downcast_ref::<Error>() {
            return Some(e.exit_code());
        }
        if cause.is::<OptimizeError>() {
            return Some(2);
        }
        crate::study::Error::exit_code_of(cause)
    }
}
