//! The one error type of the study layer, on its bottom floor so that every floor returns it:
//! what went wrong and the exit status it asks for. A [`Refusal`] is something the user can fix
//! (a study file, a directory in the way, a damaged record, a full disk): status 2; a failure of
//! the program or the machine is status 1. The CLI reads the status from here
//! (`cli::exit_code`), not from each call site. [`RunError`] (a durable run that did not
//! complete) and [`EstimateError`] (`--dry-run`) are the kinds of the floors above; the layers
//! below come in through `#[from]` ([`Error::Output`], which holds the engine's and the model's).

use super::definition::StudyError;

/// A reason not to go on that the user can fix, in one message.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct Refusal(pub String);

impl From<String> for Refusal {
    fn from(msg: String) -> Refusal {
        Refusal(msg)
    }
}

impl From<&str> for Refusal {
    fn from(msg: &str) -> Refusal {
        Refusal(msg.to_string())
    }
}

impl From<crate::output::own::Refused> for Refusal {
    fn from(r: crate::output::own::Refused) -> Refusal {
        Refusal(r.0)
    }
}

/// Every error the study layer returns, each kind with its exit status.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Refusal(#[from] Refusal),
    #[error(transparent)]
    Definition(#[from] StudyError),
    #[error(transparent)]
    Run(#[from] RunError),
    #[error(transparent)]
    Estimate(#[from] EstimateError),
    #[error(transparent)]
    Output(#[from] crate::output::error::Error),
    /// A failure that is not the user's to fix (I/O on the program's own temporaries, a bug).
    #[error(transparent)]
    Failure(#[from] anyhow::Error),
}

impl Error {
    /// The process exit status this error asks for: 2 where the user can fix the input, 1 for a
    /// failure.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Refusal(_) | Error::Definition(_) => 2,
            Error::Run(e) => e.exit_code(),
            Error::Estimate(e) => e.exit_code(),
            Error::Output(e) => e.exit_code(),
            Error::Failure(_) => 1,
        }
    }

    /// The status `cause` asks for if it is this layer's error, one of its kinds or a layer's
    /// below; `None` for an error of a layer above. `cli::exit_code` asks the top layers, which
    /// ask this one for what they do not know.
    pub fn exit_code_of(cause: &(dyn std::error::Error + 'static)) -> Option<i32> {
        if let Some(e) = cause.downcast_ref::<Error>() {
            return Some(e.exit_code());
        }
        if let Some(e) = cause.downcast_ref::<RunError>() {
            return Some(e.exit_code());
        }
        if let Some(e) = cause.downcast_ref::<EstimateError>() {
            return Some(e.exit_code());
        }
        if cause.is::<Refusal>() || cause.is::<StudyError>() {
            return Some(2);
        }
        crate::output::error::Error::exit_code_of(cause)
    }
}

impl From<crate::engine::error::Error> for Error {
    fn from(e: crate::engine::error::Error) -> Error {
        Error::Output(e.into())
    }
}

impl From<crate::model::error::Error> for Error {
    fn from(e: crate::model::error::Error) -> Error {
        Error::Output(crate::engine::error::Error::from(e).into())
    }
}

/// Why a run did not complete; `done` of `total` instances are saved either way.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("the GPU failed on chunk {chunk} ({error})")]
    Gpu {
        chunk: usize,
        error: String,
        done: usize,
        total: usize,
    },
    #[error("{error:#}")]
    Write {
        error: anyhow::Error,
        done: usize,
        total: usize,
    },
    #[error("the study's worker thread stopped before every chunk was done")]
    WorkerStopped,
    #[error("{0:#}")]
    Other(anyhow::Error),
}

impl RunError {
    /// A failed write into `--out` is the user's to fix (room, rights): 2; the rest is 1.
    pub fn exit_code(&self) -> i32 {
        match self {
            RunError::Write { .. } => 2,
            RunError::Gpu { .. } | RunError::WorkerStopped | RunError::Other(_) => 1,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum EstimateError {
    /// The engine cannot be used (the user's to fix).
    #[error("{0}")]
    Engine(String),
    #[error("{0:#}")]
    Run(anyhow::Error),
}

impl EstimateError {
    /// An engine that cannot be used is the user's to fix (another backend): 2.
    pub fn exit_code(&self) -> i32 {
        match self {
            EstimateError::Engine(_) => 2,
            EstimateError::Run(_) => 1,
        }
    }
}
