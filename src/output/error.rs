//! The output layer's one error type, [`Error`]: an output directory refused ([`Refused`]), a
//! table that does not read ([`TableError`]), a file or figure that could not be put in place
//! ([`WriteError`], [`PlotError`]), a directory that would not clear ([`ClearError`]) and,
//! through `#[from]`, the engine's.

pub use super::fs::WriteError;
pub use super::own::{ClearError, Refused};
pub use super::plot::PlotError;
pub use super::table::TableError;

/// Every error the output layer returns.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Refused(#[from] Refused),
    #[error(transparent)]
    Table(#[from] TableError),
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error(transparent)]
    Plot(#[from] PlotError),
    #[error(transparent)]
    Clear(#[from] ClearError),
    #[error(transparent)]
    Engine(#[from] crate::engine::error::Error),
}

impl Error {
    /// The process exit status this error asks for: 2 for a refused directory and for a table
    /// the user gave that does not read or has no such column or row; 1 for a write, a figure or
    /// a clear that failed (the machine's, whatever the cause beneath).
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Refused(_) => 2,
            Error::Table(e) => table_exit_code(e),
            Error::Write(_) | Error::Plot(_) | Error::Clear(_) => 1,
            Error::Engine(e) => e.exit_code(),
        }
    }

    /// The status `cause` asks for if it is this layer's error, one of its kinds or a layer's
    /// below; `None` for an error of a layer above.
    pub fn exit_code_of(cause: &(dyn std::error::Error + 'static)) -> Option<i32> {
        if let Some(e) = cause.downcast_ref::<Error>() {
            return Some(e.exit_code());
        }
        if cause.is::<Refused>() {
            return Some(2);
        }
        if let Some(e) = cause.downcast_ref::<TableError>() {
            return Some(table_exit_code(e));
        }
        if cause.is::<WriteError>() || cause.is::<PlotError>() || cause.is::<ClearError>() {
            return Some(1);
        }
        crate::engine::error::Error::exit_code_of(cause)
    }
}

fn table_exit_code(e: &TableError) -> i32 {
    match e {
        TableError::Open { .. }
        | TableError::Header { .. }
        | TableError::Row { .. }
        | TableError::DesignValue { .. }
        | TableError::NoColumn { .. }
        | TableError::NoMatch { .. }
        | TableError::NotACondition(_)
        | TableError::ConditionValue { .. } => 2,
        TableError::Csv(_)
        | TableError::Io(_)
        | TableError::NoAnchor(_)
        | TableError::DesignCount { .. } => 1,
    }
}
